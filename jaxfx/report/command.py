"""Running the report: the sweep on every scene, the timing, the ground truth's own curve, and the CLI.

:func:`run_report` renders every configuration of the sweep through
:func:`jaxfx.pipeline.render_frame` on every scene and measures it against the scene's
ray-traced ground-truth AO (:func:`jaxfx.scene.ambient_occlusion`, the scene's ``"ao"`` seed
and sample count) over the hit pixels, with its rays bounded at the scene's reach ``D``
(:func:`jaxfx.report.sweep.reach`: ``ao.max_distance``, else 0.15 x the median hit depth), the
same truth the fits are made against. Each configuration is timed per frame at 960x540 (``--quick``:
a smaller frame, stated in the report): the median of interleaved repeats after compilation
(all configurations take turns, so a slow phase of a shared machine slows them all), compile
time apart, batch size 1. ``jaxfx report`` is :func:`add_report_parser` / :func:`cmd_report`
(docs/design.md#reports).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxfx import pipeline
from jaxfx._checks import usage_error
from jaxfx.io import output_folder_problem
from jaxfx.report.machine import machine_info
from jaxfx.report.pareto import pareto_mask
from jaxfx.report.sweep import (
    SweepPoint,
    evaluate_point,
    fitted_denoiser,
    fitted_denoiser_source,
    point_params,
    reach,
    release_render_fns,
    render_fn,
    sweep,
)
from jaxfx.report.write import Report, write_report

__all__ = ["run_report", "add_report_parser", "cmd_report"]

TIME_SHAPE = (540, 960)
QUICK_TIME_SHAPE = (64, 64)


class _Progress:
    """A one-line progress bar on stderr (silent when disabled)."""

    def __init__(self, total: int, enabled: bool, label: str = "report") -> None:
        self.total, self.done, self.enabled, self.label = max(total, 1), 0, enabled, label
        self.t0 = time.perf_counter()

    def step(self, what: str = "") -> None:
        self.done += 1
        if not self.enabled:
            return
        frac = self.done / self.total
        bar = "#" * int(30 * frac)
        el = time.perf_counter() - self.t0
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {self.done}/{self.total} {el:5.0f} s {what[:40]:<40}")
        if self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


MAX_SAMPLES = 4096  # the estimators' largest sample count (crytek, hemisphere, sao)


def _check_size(size: int) -> None:
    """Raise ValueError unless ``size`` (the frames' width) is an even number of pixels >= 8: the
    half-resolution points need even frames (the height keeps the aspect, rounded to even)."""
    if isinstance(size, bool) or not isinstance(size, int) or size < 8 or size % 2:
        raise ValueError(f"jaxfx report: --size must be an even number of pixels >= 8, got {size!r}")


def _scene_at(name: str, width: int | None = None, height: int | None = None):
    """The scene ``name`` (built-in, ``random:N`` or JSON path) with its camera at ``width x height``
    (same eye, basis and vertical field of view; ``height`` defaults to keeping the aspect)."""
    from jaxfx.camera import camera_from_dict
    from jaxfx.scene import load_scene, scene_from_dict, scene_to_dict

    scene = load_scene(name)
    if not width:
        return scene
    if height is None:
        height = max(2, round(width * scene.camera.height / scene.camera.width / 2) * 2)
    d = scene_to_dict(scene)
    d["camera"]["width"], d["camera"]["height"] = int(width), int(height)
    return scene_from_dict({**d, "camera": camera_from_dict(d["camera"], dtype=scene.dtype)})


PROGRAM_CHUNK = 96
"""At most this many configurations' compiled programs are alive at once. Each compiled
pipeline program holds about 160 memory mappings of its own, and Linux's default limit is
65,530 per process (``vm.max_map_count``): the default sweep (222 configurations, two frame sizes)
holding all of them made LLVM fail with "Cannot allocate memory" and the process crash. So the
sweep is evaluated, and timed, chunk by chunk, releasing each chunk's compiled programs
(:func:`jaxfx.report.sweep.release_render_fns`) when it is done."""


def _chunks(seq: Sequence[Any], n: int) -> list[Sequence[Any]]:
    return [seq[i : i + n] for i in range(0, len(seq), n)] or [seq]


def _time_points(
    points, frame, *, rounds: int, progress: _Progress, known: dict[str, float], max_distance: float | None
) -> tuple[list[float], list[float]]:
    """Per point: (compile s, median ms per frame), interleaved rounds after compilation, chunk
    by chunk (:data:`PROGRAM_CHUNK` points take turns; the programs are dropped after each chunk).
    The first call at the timing shape compiles, unless the evaluation already compiled
    that shape: then ``known`` (label -> that first call's seconds) gives the compile time."""
    compile_s, ms = [], []
    for chunk in _chunks(list(points), PROGRAM_CHUNK):
        fns = []
        for p in chunk:
            cfg = p.config()
            params = point_params(p, cfg, frame, max_distance)
            f = render_fn(cfg)
            t0 = time.perf_counter()
            jax.block_until_ready(f(frame, params))
            compile_s.append(known.get(p.label, time.perf_counter() - t0))
            fns.append(lambda f=f, pr=params: f(frame, pr))
            progress.step(f"warm-up {p.label}")
        times: list[list[float]] = [[] for _ in chunk]
        for _ in range(rounds):
            for i, fn in enumerate(fns):
                t0 = time.perf_counter()
                jax.block_until_ready(fn())
                times[i].append(time.perf_counter() - t0)
            progress.step("timing round")
        ms += [statistics.median(t) * 1e3 for t in times]
        del fns
        release_render_fns([p.config() for p in chunk])
    return compile_s, ms


def _truth_curve(
    scene, name: str, spp_list: Sequence[int], ref_spp: int, progress: _Progress, *, max_distance: float
) -> list[dict[str, Any]]:
    """The ground truth's cost: every count is a mean of independent traces of the smallest
    count (other keys), so one compiled tracer serves them all; the time is the sum of those
    traces; the standard error of a mean of k traces is ``sqrt(sum se_i^2) / k``. Rays are
    bounded at ``max_distance`` (the reach D the report's errors use)."""
    from jaxfx.scene import ambient_occlusion, gbuffer

    gb = gbuffer(scene)
    ao = scene.ao
    base = int(min(spp_list))
    m = np.asarray(gb.mask)

    def trace(i: int) -> tuple[np.ndarray, np.ndarray, float]:
        key = jax.random.fold_in(jax.random.key(ao.seed), i)
        t0 = time.perf_counter()
        v, err = jax.block_until_ready(ambient_occlusion(key, scene, gb, samples=base, max_distance=max_distance))
        return np.asarray(v, np.float64), np.asarray(err, np.float64), time.perf_counter() - t0

    trace(0)  # compile
    n_ref = max(1, -(-int(ref_spp) // base))
    ref = np.mean([trace(10_000 + i)[0] for i in range(n_ref)], axis=0)  # other keys than the curve's
    progress.step(f"reference {n_ref * base} spp")
    out = []
    for spp in spp_list:
        k = max(1, round(spp / base))
        runs = [trace(i) for i in range(k)]
        v = np.mean([r[0] for r in runs], axis=0)
        se = np.sqrt(np.sum([r[1] ** 2 for r in runs], axis=0)) / k
        d = (v - ref)[m]
        out.append(
            {
                "scene": name,
                "spp": int(k * base),
                "stderr": float(se[m].mean()) if m.any() else float("nan"),
                "rmse_vs_reference": float(np.sqrt(np.mean(d * d))) if d.size else float("nan"),
                "reference_spp": int(n_ref * base),
                "reach": float(max_distance),
                "trace_ms": 1e3 * sum(r[2] for r in runs),
                "shape": list(scene.camera.shape),
            }
        )
        progress.step(f"truth {spp} spp")
    return out


def run_report(
    scenes: Sequence[str] | None = None,
    *,
    quick: bool = False,
    points: Sequence[SweepPoint] | None = None,
    size: int | None = None,
    time_shape: tuple[int, int] | None = None,
    truth_samples: int | None = None,
    rounds: int | None = None,
    truth_spp: Sequence[int] | None = None,
    progress: bool = True,
) -> Report:
    """Run the sweep on ``scenes`` and time it.

    Args:
      scenes: built-in scene names, ``random:N`` (``random:A-B`` a range) or scene JSON paths
        (default: every built-in scene; ``quick``: ``sphere_on_plane`` and ``corner``).
      quick: the small sweep (:func:`sweep`), scenes at 64 px wide, ground truth of 64
        rays, timing at 64x64, 3 rounds (its measured run time: docs/bench/README.md).
      points: the configurations (default :func:`sweep` of ``quick``).
      size: render every scene this many pixels wide (keeping its aspect; default the
        scene's own resolution, 64 with ``quick``).
      time_shape: ``(H, W)`` of the timing frame (default 540x960; 64x64 with ``quick``, the
        error frames, so nothing compiles twice).
      truth_samples: ground-truth rays per pixel (default the scene's, 64 with ``quick``).
      rounds: interleaved timing rounds (default 7, 3 with ``quick``).
      truth_spp: rays per pixel of the ground truth's own curve (default 4..1024 against
        4096; ``quick``: 4, 16, 64 against 256); each a mean of traces of the smallest count.
      progress: draw a progress bar on stderr.

    Returns:
      Report: rows, summary (Pareto marked), the ground truth's curve and metadata (the machine
      and its load average at the start and the end of the run among them).

    Raises:
      ValueError: an unknown scene name (:class:`jaxfx.scene.SceneError`, from ``load_scene``), a
        ``size`` that is not an even number >= 8, or a scene whose own width or height is odd
        where the sweep has half-resolution points (a ``SceneError``).
    """
    from jaxfx.scene import BUILTIN_SCENES, SceneError, ambient_occlusion, expand_scene_names, gbuffer

    load_start = list(os.getloadavg())  # the machine's load, recorded beside its timings
    names = expand_scene_names(scenes or (("sphere_on_plane", "corner") if quick else BUILTIN_SCENES))
    pts = list(points if points is not None else sweep(quick=quick))
    size = size if size is not None else (64 if quick else None)
    tshape = tuple(time_shape or (QUICK_TIME_SHAPE if quick else TIME_SHAPE))
    rounds = rounds or (3 if quick else 7)
    spp_list = tuple(truth_spp or ((4, 16, 64) if quick else (4, 16, 64, 256, 1024)))
    ref_spp = 4 * max(spp_list)
    n_chunks = len(_chunks(pts, PROGRAM_CHUNK))
    total = len(names) * (1 + len(pts)) + len(pts) + rounds * n_chunks + len(spp_list) + 1
    bar = _Progress(total, progress)
    frames = {}
    truths = {}
    first_call: dict[str, float] = {}
    if size is not None:
        _check_size(size)
    loaded = {name: _scene_at(name, size) for name in names}  # every scene checked before any work
    if any(p.half_resolution for p in pts):
        for name, sc in loaded.items():
            if sc.camera.width % 2 or sc.camera.height % 2:
                raise SceneError(
                    f"{name}: the sweep's half-resolution points need an even width and height, got "
                    f"{sc.camera.width}x{sc.camera.height} (render it at an even --size)"
                )
    for name in names:
        scene = loaded[name]
        gb = gbuffer(scene)
        ao_set = scene.ao
        spp = truth_samples or (64 if quick else ao_set.samples)
        frame = pipeline.frame_from_gbuffer(gb, scene.camera)
        d_reach = reach(frame, ao_set.max_distance)  # the fit's reach D: ao.max_distance, else 0.15 x median depth
        truth, err = ambient_occlusion(jax.random.key(ao_set.seed), scene, gb, samples=spp, max_distance=d_reach)
        frames[name] = (scene, frame, d_reach)
        truths[name] = (truth, float(np.asarray(err)[np.asarray(gb.mask)].mean()), spp)
        bar.step(f"truth {name}")
    by_key: dict[tuple[str, str], dict[str, Any]] = {}
    for chunk in _chunks(pts, PROGRAM_CHUNK):  # a chunk's programs serve every scene, then go
        for name in names:
            scene, frame, d_reach = frames[name]
            truth, stderr, spp = truths[name]
            for p in chunk:
                t0 = time.perf_counter()
                errs = evaluate_point(p, frame, truth, max_distance=d_reach)
                first_call.setdefault(p.label, time.perf_counter() - t0)
                by_key[(name, p.label)] = {
                    "label": p.label,
                    "estimator": p.estimator,
                    "samples": p.samples,
                    "half_resolution": p.half_resolution,
                    "denoise": p.denoise,
                    "params": p.params,
                    "scene": Path(name).stem,
                    "width": scene.camera.width,
                    "height": scene.camera.height,
                    "truth_spp": spp,
                    "reach": d_reach,
                    "truth_stderr": stderr,
                    **errs,
                }
                bar.step(f"{name} {p.label}")
        if n_chunks > 1:  # one chunk: the timing reuses these programs where its frame has their shape
            release_render_fns([p.config() for p in chunk])
    rows = [by_key[(name, p.label)] for name in names for p in pts]
    # timing: one frame at the timing size (the first scene re-rendered), all points interleaved
    first_scene, first_frame, first_reach = frames[names[0]]
    known: dict[str, float] = {}
    if tuple(first_scene.camera.shape) == tshape:
        tframe, known = first_frame, first_call
    else:
        tscene = _scene_at(names[0], tshape[1], tshape[0])
        tframe = pipeline.frame_from_gbuffer(gbuffer(tscene), tscene.camera)
    compile_s, ms = _time_points(pts, tframe, rounds=rounds, progress=bar, known=known, max_distance=first_reach)
    per = {p.label: (c, t) for p, c, t in zip(pts, compile_s, ms, strict=True)}
    for row in rows:
        row["compile_s"], row["ms"] = per[row["label"]]
    summary = []
    for p in pts:
        mine = [r for r in rows if r["label"] == p.label]
        summary.append(
            {
                **{k: mine[0][k] for k in ("label", "estimator", "samples", "half_resolution", "denoise", "params")},
                "rmse": float(np.mean([r["rmse"] for r in mine])),
                "mae": float(np.mean([r["mae"] for r in mine])),
                "bias": float(np.mean([r["bias"] for r in mine])),
                "ms": per[p.label][1],
                "compile_s": per[p.label][0],
            }
        )
    front = pareto_mask([s["ms"] for s in summary], [s["rmse"] for s in summary])
    for s, f in zip(summary, front, strict=True):
        s["pareto"] = bool(f)
    for row in rows:
        row["pareto"] = next(s["pareto"] for s in summary if s["label"] == row["label"])
    cscene, _, creach = frames[names[0]]
    curve = _truth_curve(cscene, Path(names[0]).stem, spp_list, ref_spp, bar, max_distance=creach)
    meta = {
        "scenes": [Path(n).stem for n in names],
        "quick": quick,
        "error_size": "each scene's own size" if size is None else f"{size} px wide",
        "time_shape": list(tshape),
        "time_note": (
            f"time per frame at {tshape[1]}x{tshape[0]}"
            + (" (--quick: smaller than the report's 960x540)" if tshape != TIME_SHAPE else "")
            + f", batch size 1, median of {rounds} interleaved rounds after compilation (compile apart), "
            "AO output only (ssao + denoise passes) on the first scene's G-buffer"
        ),
        "fitted_note": (
            "fitted params: jaxfx/data/fitted/<estimator>.json (reach units) scaled by each scene's reach D "
            "(ao.max_distance, else 0.15 x median hit depth), as the fit defines it; default params: the "
            "estimator's published defaults at the same reach (effective radius D; gtao's final power 1), "
            "the fits' baseline"
        ),
        "truth_note": (
            "ground truth: ray-traced AO (jaxfx.scene.ambient_occlusion) with rays bounded at each scene's reach D "
            "(ao.max_distance, else 0.15 x median hit depth; the 'reach' column), the target the fits use"
        ),
        "denoiser_note": _denoiser_note(pts),
        "batch_size": 1,
        "rounds": rounds,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": machine_info(),
        "load_average": {"start": load_start, "end": list(os.getloadavg())},
    }
    return Report(rows, summary, curve, meta)


# ---------------------------------------------------------------------------- writing


def add_report_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``jaxfx report [--scenes ...] [--quick] [--out DIR]`` on ``subparsers``.

    Args:
      subparsers: the ``jaxfx`` command's ``add_subparsers()`` object.

    Returns:
      argparse.ArgumentParser: the ``report`` subparser (its ``func`` is :func:`cmd_report`).
    """
    p = subparsers.add_parser(
        "report",
        help="AO error against time per frame over a sweep of pipeline configurations",
        description=(
            "Sweep estimator, samples per pixel (4-64), full/half resolution, denoiser and default/fitted params "
            "through the pipeline on every scene; write DIR/report.csv, report.json, report.md (Pareto-optimal "
            "configurations marked) and pareto.png. --quick: a small sweep at small sizes."
        ),
    )
    p.add_argument(
        "--scenes", nargs="*", default=None, metavar="SCENE", help="built-in names, random:N (random:A-B) or JSON paths"
    )
    p.add_argument("--quick", action="store_true", help="small sweep, small sizes, timing at 64x64")
    p.add_argument("--out", default="report", metavar="DIR", help="output folder (default ./report)")
    p.add_argument("--size", type=int, default=None, metavar="W", help="render scenes W pixels wide for the errors")
    p.add_argument(
        "--samples", type=int, nargs="+", default=None, metavar="N", help="sample counts (default 4 8 16 32 64)"
    )
    p.add_argument("--rounds", type=int, default=None, metavar="N", help="timing rounds (default 7, quick 3)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_report)
    return p


def cmd_report(args: argparse.Namespace) -> int:
    """Run ``jaxfx report`` from parsed arguments; prints the files written.

    Args:
      args: from :func:`add_report_parser`'s parser.

    Returns:
      int: exit status 0, or 2 on bad arguments or scenes (one line on stderr, nothing written).
    """
    rounds = getattr(args, "rounds", None)
    samples = getattr(args, "samples", None)
    from jaxfx.scene import SceneError, expand_scene_names

    try:
        problem = output_folder_problem(args.out)
        if problem is not None:  # before the sweep, not after it
            raise ValueError(f"--out {args.out} {problem}")
        if rounds is not None and rounds < 1:
            raise ValueError(f"jaxfx report: --rounds must be >= 1, got {rounds}")
        if samples is not None and not all(1 <= n <= MAX_SAMPLES for n in samples):
            raise ValueError(f"jaxfx report: --samples must be in [1, {MAX_SAMPLES}], got {samples}")
        if args.size is not None:
            _check_size(args.size)
        scenes = expand_scene_names(args.scenes) if args.scenes else None
        points = sweep(quick=args.quick, samples=samples) if samples else None
    except ValueError as e:
        return usage_error("jaxfx report", e)
    try:  # run_report loads every scene before it traces one: a bad scene fails before any work
        report = run_report(
            scenes, quick=args.quick, points=points, size=args.size, rounds=rounds, progress=not args.quiet
        )
    except SceneError as e:  # also a scene whose own size is odd where half-resolution points run
        return usage_error("jaxfx report", e)
    written = write_report(report, args.out)
    for name, path in written.items():
        print(f"{name}: {path if path is not None else 'skipped (matplotlib not installed)'}")
    best = [s for s in report.summary if s["pareto"]]
    print(f"{len(report.summary)} configurations, {len(best)} Pareto-optimal: " + ", ".join(s["label"] for s in best))
    return 0


def _denoiser_note(points: Sequence[SweepPoint]) -> str:
    """What the ``"fitted"`` denoiser of the sweep stands for, or that none was shipped."""
    used = sorted({p.estimator for p in points if p.denoise == "fitted"})
    if used:
        kinds = "; ".join(f"{e}: the {fitted_denoiser(e)[0]} of {fitted_denoiser_source(e)}" for e in used)
        return f"fitted denoiser: a shipped denoiser fit (jaxfx/data/fitted/) - {kinds}"
    ests = sorted({p.estimator for p in points})
    if any(fitted_denoiser(e) is not None for e in ests):
        return ""
    return (
        "no fitted denoiser was shipped: no fitted params file of these estimators carries ao_kernel or bilateral "
        "params and none has a denoiser fit (fitted:<estimator>_kernel / _bilateral), so the denoiser axis has no "
        "'fitted' entry"
    )
