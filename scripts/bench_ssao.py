"""Benchmark section: the SSAO estimators of jaxfx.effects.ssao.

See docs/performance.md#planes-not-channels and docs/performance.md#sample-loops.

Rows (float32, a G-buffer of a floor, a sphere and a wall traced analytically in numpy):

* ``ssao hemisphere 16spp 960x540``: jaxfx against the numpy reference of the same estimator
  (``tests/references/ssao.py``: the kernel, noise, bias, normal comparison and range check
  written from their documented formulas as a vectorised numpy loop over samples, run in
  float32 here) - the reference row.
* ``ssao <estimator> 960x540``: every estimator at its default counts (gtao 3 slices x 3
  steps per side), and ``<estimator> before (5dd3fc5)``: the same call with jaxfx as of
  :data:`BASELINE` (:func:`benchlib.baseline`; skipped outside a git checkout), interleaved.

Every jaxfx row is compiled with :data:`jaxfx.xla.COMPUTE_OPTIONS` (512-bit vectors on a CPU
with AVX-512, XLA's defaults elsewhere), as jaxfx's compute-bound entry points are; the ``XLA
default`` rows show the same programs with XLA's default 256-bit vectorisation (the same program
twice on an AVX2-only CPU).
* ``ssao scaling``: hemisphere at 4/8/16/32 spp (960x540) and at 16 spp on 240x135 /
  480x270 / 960x540: cost linear in samples and pixels (the driver fits the slopes).
* ``ssao batch``: every estimator on 480x270 frames at batch 1 and 16 (``jax.vmap``).

Throughput is in Msample/s (pixels x samples per pixel); the note gives samples per pixel,
so Mpixel/s = Msample/s / spp (the driver below prints both).

Alone: ``LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4 python scripts/bench_ssao.py [--quick]``
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from benchlib import SSAO_BASELINE, Case, baseline  # noqa: E402
from references.ssao import hemisphere as hemisphere_numpy  # noqa: E402

from jaxfx.camera import look_at, ray_directions, world_to_view_direction  # noqa: E402
from jaxfx.effects import ssao as S  # noqa: E402
from jaxfx.gbuffer import GBuffer  # noqa: E402
from jaxfx.xla import COMPUTE_OPTIONS  # noqa: E402

BASELINE = SSAO_BASELINE  # the ``before`` rows' jaxfx

# the test scene's camera
LOOK = {"eye": (3.0, -4.0, 2.5), "target": (0.0, 0.5, 0.6), "fov_y_deg": 55}

# samples per pixel of each estimator at its default options
SPP = {"crytek": 16, "hemisphere": 16, "sao": 11, "hbao": 8 * 6, "gtao": 2 * 3 * 3}


def test_gbuffer(width: int, height: int, dtype=np.float32, pkg=None):
    """(camera, GBuffer) of a floor z=0, a unit sphere on it and a wall x=-2, traced in numpy
    (``pkg``: a :func:`benchlib.baseline` package to build them with instead of jaxfx)."""
    if pkg is not None:
        _, gb = test_gbuffer(width, height, dtype)
        old_cam = importlib.import_module(f"{pkg.__name__}.camera").look_at(**LOOK, width=width, height=height)
        return old_cam, importlib.import_module(f"{pkg.__name__}.gbuffer").GBuffer(gb.depth, gb.normal)
    cam = look_at(**LOOK, width=width, height=height)
    d = np.asarray(ray_directions(cam), np.float64)
    eye = np.asarray(cam.eye, np.float64)
    t = np.full(d.shape[:2], np.inf)
    n = np.zeros(d.shape)
    for p0, nrm in (((0, 0, 0), (0, 0, 1)), ((-2, 0, 0), (1, 0, 0))):
        nrm = np.asarray(nrm, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            tp = ((np.asarray(p0, float) - eye) @ nrm) / (d @ nrm)
        hit = np.isfinite(tp) & (tp > 0) & (tp < t)
        t = np.where(hit, tp, t)
        n = np.where(hit[..., None], nrm, n)
    c = np.array([0.0, 0.5, 1.0])
    oc = eye - c
    b = d @ oc
    disc = b * b - (oc @ oc - 1.0)
    ts = -b - np.sqrt(np.maximum(disc, 0.0))
    hit = (disc > 0) & (ts > 0) & (ts < t)
    t = np.where(hit, ts, t)
    n = np.where(hit[..., None], (eye + ts[..., None] * d - c), n)
    depth = t * (d @ np.asarray(cam.forward, np.float64))
    nv = np.asarray(world_to_view_direction(cam, jnp.asarray(n, jnp.float32)), np.float64)
    nv[~np.isfinite(depth)] = (0.0, 0.0, 1.0)
    return cam, GBuffer(jnp.asarray(depth, dtype), jnp.asarray(nv, dtype))


def _jit(estimator: str, camera, batched: bool = False, compute: bool = True, pkg=None, **options):
    ssao = S if pkg is None else importlib.import_module(f"{pkg.__name__}.effects.ssao")

    def one(gb):
        return ssao.ssao(gb, camera, estimator=estimator, **options)

    # compute=True: jaxfx.xla's options (512-bit vectors where the CPU has AVX-512), as jaxfx's own entry points use
    return jax.jit(jax.vmap(one) if batched else one, compiler_options=COMPUTE_OPTIONS if compute else None)


def _case(group, name, estimator, camera, gb, spp, *, batch=1, reference=False, compute=True, pkg=None, **options):
    f = _jit(estimator, camera, batched=batch > 1, compute=compute, pkg=pkg, **options)
    if batch > 1:
        gb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), gb)
    pixels = camera.width * camera.height * batch
    return Case(
        group,
        name,
        lambda: f(gb),
        reference=reference,
        work=pixels * spp / 1e6,
        unit="Msample",
        note=f"{spp} spp, {pixels / 1e6:.3f} Mpix/call",
    )


def cases(quick: bool) -> list[Case]:
    w, h = (480, 270) if quick else (960, 540)
    cam, gb = test_gbuffer(w, h)
    depth, normal = np.asarray(gb.depth), np.asarray(gb.normal)
    tan = float(cam.tan_half_fov)
    g = f"ssao hemisphere 16spp {w}x{h}"
    out = [
        _case(g, "jaxfx hemisphere", "hemisphere", cam, gb, 16),
        _case(g, "jaxfx, XLA default", "hemisphere", cam, gb, 16, compute=False),
        Case(
            g,
            "numpy hemisphere",
            lambda: hemisphere_numpy(depth, normal, tan, dtype=np.float32),
            reference=True,
            work=w * h * 16 / 1e6,
            unit="Msample",
            note="16 spp",
        ),
    ]
    old = baseline(BASELINE)
    old_cam, old_gb = test_gbuffer(w, h, pkg=old) if old is not None else (None, None)
    for est in S.ESTIMATORS:
        g = f"ssao estimators {w}x{h}"
        out.append(_case(g, est, est, cam, gb, SPP[est]))
        out.append(_case(g, f"{est}, XLA default", est, cam, gb, SPP[est], compute=False))
        if old is not None:
            out.append(_case(g, f"{est} before ({BASELINE})", est, old_cam, old_gb, SPP[est], pkg=old))
    if not quick:
        for n in (4, 8, 16, 32):
            out.append(
                _case("ssao scaling: samples (hemisphere 960x540)", f"{n} spp", "hemisphere", cam, gb, n, samples=n)
            )
        for sw, sh in ((240, 135), (480, 270), (960, 540)):
            c2, g2 = test_gbuffer(sw, sh)
            out.append(_case("ssao scaling: pixels (hemisphere 16 spp)", f"{sw}x{sh}", "hemisphere", c2, g2, 16))
    bw, bh = (240, 135) if quick else (480, 270)
    cb, gbb = test_gbuffer(bw, bh)
    for est in S.ESTIMATORS:
        for batch in (1, 16):
            out.append(_case(f"ssao batch {bw}x{bh}", f"{est} batch {batch}", est, cb, gbb, SPP[est], batch=batch))
    return out


def _slope(xs, ys):
    """Least-squares line ys = a + b xs: (a, b, max relative residual)."""
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    b, a = np.polyfit(xs, ys, 1)
    return a, b, float(np.max(np.abs(a + b * xs - ys) / ys))


def main(argv: list[str] | None = None) -> int:
    import os

    from benchlib import machine_info, time_interleaved

    quick = "--quick" in (argv if argv is not None else sys.argv[1:])
    alloc = machine_info()["allocator"]
    print(f"# jax {jax.__version__}, {os.cpu_count()} cpus, allocator: {alloc}")
    rows, ref, groups = [], {}, {}
    for case in cases(quick):
        groups.setdefault(case.group, []).append(case)
    for group in groups.values():  # interleaved, as scripts/bench.py times a group
        for case, res in zip(group, time_interleaved([c.fn for c in group]), strict=False):
            if isinstance(res, BaseException):
                raise res
            first, med = res
            rows.append((case, first, med))
            if case.reference:
                ref[case.group] = med
    print(f"{'group':<44} {'impl':<22} {'ms':>9} {'first s':>8} {'ratio':>7} {'Mpix/s':>8} {'Msample/s':>10}")
    for case, first, med in rows:
        spp = float(case.note.split(" spp")[0])
        ratio = f"{med / ref[case.group]:.3f}" if case.group in ref else ""
        msps = case.work / med
        print(
            f"{case.group:<44} {case.name:<22} {med * 1e3:9.2f} {first:8.2f} {ratio:>7} {msps / spp:8.1f} {msps:10.1f}"
        )
    if not quick:
        for group, key in (("ssao scaling: samples", "samples"), ("ssao scaling: pixels", "pixels")):
            sel = [(c, m) for c, _, m in rows if c.group.startswith(group)]
            xs = [c.work for c, _ in sel] if key == "samples" else [c.work / 16 for c, _ in sel]
            a, b, res = _slope(xs, [m * 1e3 for _, m in sel])
            unit = "ms per Msample" if key == "samples" else "ms per Mpixel"
            print(f"# {group}: {b:.2f} {unit}, intercept {a:.2f} ms, max relative residual {res:.1%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
