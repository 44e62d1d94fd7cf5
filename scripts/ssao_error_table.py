"""Error of every SSAO estimator, default parameters, against ray-traced ground truth.

For each built-in scene (its own camera and ``"ao"`` settings: samples, max_distance, seed)
it traces the G-buffer and the ground-truth visibility with :mod:`jaxfx.scene`, runs every
estimator of :mod:`jaxfx.effects.ssao` with its default parameters and options through the
frame pipeline (:func:`jaxfx.pipeline.render_frame`, no denoiser, AO output only: the same
path ``jaxfx report`` sweeps, docs/design.md#reports), and reports
over the hit pixels: RMSE, mean absolute error, bias (mean of estimate - truth), and the RMSE
after a 4x4 box mean of both images (what remains once the 4x4 rotation noise is averaged,
as a denoiser would). The mean standard error of the ground truth is given per scene: errors
far above it are the estimator's, not the reference's. A second comparison is against the
ground truth with rays bounded by the estimator's own radius R (radius x radius_multiplier
for gtao): the quantity a screen-space estimator of that radius can reach at best (the
scenes' own truth is unbounded, except ``textured``).

Writes the Markdown table between the markers of ``docs/ssao.md`` (the rest of the file is
kept) and a PNG grid (rows: scenes; columns: ground truth and the estimators) to
``docs/images/ssao_error_grid.png``; prints the table. Nothing is asserted: it is the baseline
that fitting (``jaxfx.fit``) improves on.

Usage: ``python scripts/ssao_error_table.py [--size N] [--no-write]`` (``--size`` renders
every scene at N x N instead of its own resolution).
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from benchlib import write_between_markers  # noqa: E402

from jaxfx import pipeline  # noqa: E402
from jaxfx.camera import with_resolution  # noqa: E402
from jaxfx.effects import ssao as S  # noqa: E402
from jaxfx.io import atomic_write  # noqa: E402
from jaxfx.scene import BUILTIN_SCENES, ambient_occlusion, builtin_scene, gbuffer  # noqa: E402
from jaxfx.xla import COMPUTE_OPTIONS  # noqa: E402

DOC = ROOT / "docs" / "ssao.md"
GRID = ROOT / "docs" / "images" / "ssao_error_grid.png"
START, END = "<!-- ssao-error-table:start -->", "<!-- ssao-error-table:end -->"


def _box4(x: np.ndarray) -> np.ndarray:
    h, w = (x.shape[0] // 4) * 4, (x.shape[1] // 4) * 4
    return x[:h, :w].reshape(h // 4, 4, w // 4, 4).mean(axis=(1, 3))


def evaluate(size: int | None = None):
    """Per scene: (name, ground truth, stderr, mask, {estimator: (image, seconds)})."""
    out = []
    for name in BUILTIN_SCENES:
        scene = builtin_scene(name)
        if size:
            scene = eqx.tree_at(lambda s: s.camera, scene, with_resolution(scene.camera, size, size))
        cam = scene.camera
        gb = gbuffer(scene)
        ao = scene.ao
        truth, err = ambient_occlusion(
            jax.random.key(ao.seed), scene, gb, samples=ao.samples, max_distance=ao.max_distance
        )
        mask = np.asarray(gb.mask)
        # ground truth bounded at each estimator's own (effective) radius: the quantity a
        # screen-space estimator of that radius can see at best
        bounded = {}
        for e in S.ESTIMATORS:
            p = S.default_params(e)
            r = float(p.radius * getattr(p, "radius_multiplier", 1.0))
            if r not in bounded:
                bounded[r] = np.asarray(
                    ambient_occlusion(jax.random.key(ao.seed), scene, gb, samples=ao.samples, max_distance=r)[0]
                )
        frame = pipeline.frame_from_gbuffer(gb, cam)
        est = {}
        for e in S.ESTIMATORS:
            config = pipeline.PipelineConfig(estimator=e, denoise="none", outputs=("ao",))
            params = pipeline.default_params(config)
            f = jax.jit(
                lambda fr, pr, c=config: pipeline.render_frame(fr, c, pr)["ao"], compiler_options=COMPUTE_OPTIONS
            )
            jax.block_until_ready(f(frame, params))
            times = []
            for _ in range(5):  # the median of 5 runs: one run moves by up to 2x on a shared machine
                t0 = time.perf_counter()
                v = np.asarray(jax.block_until_ready(f(frame, params)))
                times.append(time.perf_counter() - t0)
            p = S.default_params(e)
            r = float(p.radius * getattr(p, "radius_multiplier", 1.0))
            est[e] = (v, float(np.median(times)), r, bounded[r])
        out.append((name, np.asarray(truth), np.asarray(err), mask, est, cam.shape, ao))
    return out


def table(results) -> str:
    lines = [
        "| scene | hit pixels | truth: mean V, mean stderr | estimator | RMSE | MAE | bias | RMSE 4x4 "
        "| R | RMSE vs truth bounded at R | bias vs it | ms |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    m4 = None
    for name, truth, err, mask, est, shape, ao in results:
        bound = "unbounded" if ao.max_distance is None else f"max_distance {ao.max_distance:g}"
        head = f"{name} ({shape[1]}x{shape[0]}, {ao.samples} rays, {bound})"
        tm = truth[mask]
        m4 = _box4(mask.astype(float)) == 1.0
        for i, (e, (v, sec, r, tb)) in enumerate(est.items()):
            d = v[mask] - tm
            d4 = (_box4(v) - _box4(truth))[m4]
            db = v[mask] - tb[mask]
            first = (head, f"{mask.sum()}", f"{tm.mean():.3f}, {err[mask].mean():.3f}") if i == 0 else ("", "", "")
            lines.append(
                f"| {first[0]} | {first[1]} | {first[2]} | {e} | {np.sqrt(np.mean(d * d)):.3f} | "
                f"{np.mean(np.abs(d)):.3f} | {d.mean():+.3f} | {np.sqrt(np.mean(d4 * d4)):.3f} | {r:.3g} | "
                f"{np.sqrt(np.mean(db * db)):.3f} | {db.mean():+.3f} | {sec * 1e3:.1f} |"
            )
    return "\n".join(lines)


def grid_png(results) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = ["ground truth"] + list(S.ESTIMATORS)
    fig, axes = plt.subplots(len(results), len(cols), figsize=(2.0 * len(cols), 2.1 * len(results)))
    for r, (name, truth, _, mask, est, _, _) in enumerate(results):
        for c, col in enumerate(cols):
            img = truth if c == 0 else est[col][0]
            ax = axes[r, c]
            ax.imshow(np.where(mask, img, 1.0), cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(name, fontsize=9)
                title = col
            else:
                d = img[mask] - truth[mask]
                title = f"{col}  rmse {np.sqrt(np.mean(d * d)):.3f}"
            ax.set_title(title, fontsize=8)
    fig.suptitle("SSAO estimators (default parameters) vs ray-traced ground truth", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()


def write_doc(md: str) -> None:
    write_between_markers(DOC, START, END, md, title="SSAO")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=None, help="render every scene at N x N")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    results = evaluate(args.size)
    md = table(results)
    print(md)
    if not args.no_write:
        write_doc(md)
        png = grid_png(results)
        atomic_write(GRID, lambda f: f.write(png))
        print(f"wrote {DOC.relative_to(ROOT)} and {GRID.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
