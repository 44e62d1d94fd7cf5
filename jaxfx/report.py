"""Error against run time: a sweep of pipeline configurations against ray-traced ground truth.

:func:`run_report` renders every configuration of the sweep (estimator, samples per pixel,
full or half resolution, denoiser, default or fitted params) through
:func:`jaxfx.pipeline.render_frame` on every scene, and measures against the scene's
ray-traced ground-truth AO (:func:`jaxfx.scene.ambient_occlusion`, the scene's own ``"ao"``
settings) over the hit pixels: RMSE, MAE and bias (mean of estimate - truth). Each
configuration is also timed per frame at 960x540 (``--quick``: a smaller frame, stated in the
report): the median of interleaved repeats after compilation (all configurations take turns,
so a slow phase of a shared machine slows them all), compile time apart, batch size 1.

:func:`write_report` writes ``report.csv`` (one row per configuration and scene),
``report.json`` (the rows, the per-configuration summary, the ground truth's own curve and
the machine), ``report.md`` (Pareto-optimal configurations marked) and ``pareto.png`` (error
against ms, log time axis, one colour per estimator, the front drawn, default and fitted
params told apart; skipped with a note when matplotlib is missing). The ground truth's curve
is its cost: the mean standard error of the ray-traced AO and its RMSE against a high-sample
reference, against rays per pixel and trace time (docs/design.md#reports).

The ``jaxfx report`` command is :func:`add_report_parser` / :func:`cmd_report`.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import metrics, pipeline
from jaxfx.effects import ssao as ssao_mod

__all__ = [
    "SweepPoint",
    "Report",
    "sweep",
    "ssao_options",
    "pareto_mask",
    "reach",
    "evaluate_point",
    "machine_info",
    "run_report",
    "write_report",
    "add_report_parser",
    "cmd_report",
]

SAMPLE_COUNTS = (4, 8, 16, 32, 64)
QUICK_SAMPLE_COUNTS = (4, 16)
REPORT_DENOISERS = ("none", "gaussian", "bilateral", "bilateral_2d")
TIME_SHAPE = (540, 960)
QUICK_TIME_SHAPE = (64, 64)


@dataclasses.dataclass(frozen=True)
class SweepPoint:
    """One configuration of the sweep.

    Attributes:
      estimator: SSAO estimator name (:data:`jaxfx.effects.ssao.ESTIMATORS`).
      samples: depth samples per pixel (4 to 64; :func:`ssao_options` maps it to the
        estimator's own options).
      half_resolution: SSAO at half resolution, jointly upsampled.
      denoise: the pipeline's denoiser (``"none"``, ``"gaussian"``, ``"bilateral"``,
        ``"bilateral_2d"``, ``"kernel"``).
      params: ``"default"`` or ``"fitted"`` (the fitted params file of the estimator).
    """

    estimator: str
    samples: int
    half_resolution: bool = False
    denoise: str = "bilateral"
    params: str = "default"

    @property
    def label(self) -> str:
        """A short unique name, e.g. ``gtao-16-full-bilateral-default``."""
        res = "half" if self.half_resolution else "full"
        return f"{self.estimator}-{self.samples}-{res}-{self.denoise}-{self.params}"

    def config(self, outputs: Sequence[str] = ("ao",)) -> pipeline.PipelineConfig:
        """The :class:`jaxfx.pipeline.PipelineConfig` of this point (AO output only by default)."""
        return pipeline.PipelineConfig(
            estimator=self.estimator,
            ssao_options=ssao_options(self.estimator, self.samples),
            half_resolution=self.half_resolution,
            denoise=self.denoise,
            outputs=tuple(outputs),
        )


def ssao_options(estimator: str, samples: int) -> tuple[tuple[str, Any], ...]:
    """The estimator's keyword options for about ``samples`` depth samples per pixel.

    crytek, hemisphere and sao take ``samples`` as it is; hbao ``directions x steps`` and
    gtao ``2 sides x slices x steps`` are the nearest factorisations (4 -> hbao 2x2, gtao
    1x2; 16 -> 4x4, 2x4; 64 -> 8x8, 4x8).

    Args:
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS`.
      samples: samples per pixel (>= 1).

    Returns:
      tuple: ``((name, value), ...)`` for :class:`jaxfx.pipeline.PipelineConfig`.

    Raises:
      ValueError: an unknown estimator or ``samples < 1``.
    """
    if estimator not in ssao_mod.ESTIMATORS:
        raise ValueError(f"ssao_options: estimator must be one of {ssao_mod.ESTIMATORS}, got {estimator!r}")
    if int(samples) < 1:
        raise ValueError(f"ssao_options: samples must be >= 1, got {samples!r}")
    n = int(samples)
    if estimator == "hbao":
        d = max(1, round(math.sqrt(n)))
        return (("directions", d), ("steps", max(1, round(n / d))))
    if estimator == "gtao":
        per_side = max(1, n // 2)
        slices = max(1, round(math.sqrt(per_side / 2)))
        return (("slices", slices), ("steps", max(1, round(per_side / slices))))
    return (("samples", n),)


def _fitted_available(estimator: str) -> bool:
    return _fitted_file(estimator) is not None


def _fitted_file(estimator: str) -> dict[str, Any] | None:
    """The shipped fitted params of ``estimator`` (``jaxfx.effects.paramfile.fitted_params``,
    reach units), or None where this installation has none."""
    try:
        from jaxfx.effects import paramfile  # the fit layer's params files, where present
    except ImportError:
        return None
    try:
        path = paramfile.fitted_path(estimator)
        return paramfile.fitted_params(estimator) if path.exists() else None
    except (FileNotFoundError, ValueError, OSError):
        return None


def reach(frame: pipeline.Frame, max_distance: float | None) -> float:
    """The reach ``D`` fitted params are scaled by (the fit's definition): the scene's
    ``ao.max_distance``, else 0.15 x the median depth of the hit pixels.

    Args:
      frame: the frame (depth and mask).
      max_distance: the scene's AO ray length, or None (unbounded).

    Returns:
      float: D in world units.
    """
    if max_distance is not None:
        return float(max_distance)
    d = np.asarray(frame.depth, np.float64)[np.asarray(frame.mask)]
    return 0.15 * float(np.median(d)) if d.size else 1.0


def sweep(
    *,
    quick: bool = False,
    estimators: Sequence[str] | None = None,
    samples: Sequence[int] | None = None,
    denoisers: Sequence[str] | None = None,
    fitted: bool = True,
) -> list[SweepPoint]:
    """The configurations of the report.

    Full: every estimator x samples (4, 8, 16, 32, 64) x full / half resolution x denoiser
    (none, gaussian, bilateral, bilateral_2d), and the fitted params at 16 samples with the
    bilateral denoiser where a fitted params file exists. Quick: samples 4 and 16, full
    resolution for all and half resolution at 16 samples with the bilateral denoiser,
    denoisers none and bilateral.

    Args:
      quick: the small sweep.
      estimators, samples, denoisers: replace the sweep's own lists.
      fitted: add the fitted-params points where fit results exist.

    Returns:
      list[SweepPoint]: in a stable order (estimator, samples, resolution, denoiser).

    Raises:
      ValueError: an unknown estimator or denoiser.
    """
    ests = tuple(estimators or ssao_mod.ESTIMATORS)
    for e in ests:
        if e not in ssao_mod.ESTIMATORS:
            raise ValueError(f"sweep: estimators must be from {ssao_mod.ESTIMATORS}, got {e!r}")
    dens = tuple(denoisers or (("none", "bilateral") if quick else REPORT_DENOISERS))
    for d in dens:
        if d not in pipeline.DENOISERS:
            raise ValueError(f"sweep: denoisers must be from {pipeline.DENOISERS}, got {d!r}")
    counts = tuple(samples or (QUICK_SAMPLE_COUNTS if quick else SAMPLE_COUNTS))
    out = []
    for e in ests:
        for n in counts:
            for half in (False, True):
                for d in dens:
                    if half and quick and (n != max(counts) or d != dens[-1]):
                        continue
                    out.append(SweepPoint(e, n, half, d))
        if fitted and _fitted_available(e):
            for d in dict.fromkeys(("bilateral", *dens[:1])):
                out.append(SweepPoint(e, 16 if 16 in counts else max(counts), False, d, "fitted"))
    return out


def pareto_mask(cost: Sequence[float], error: Sequence[float]) -> list[bool]:
    """Which points are Pareto-optimal when both ``cost`` and ``error`` are minimised.

    A point is on the front when no other point is at most as costly and at most as wrong
    and strictly better in one of them. Ties (equal cost and error) are all on the front.
    Non-finite points are never on it.

    Args:
      cost: (N,) e.g. ms per frame.
      error: (N,) e.g. RMSE.

    Returns:
      list[bool]: (N,) True on the front.

    Raises:
      ValueError: the two have different lengths.
    """
    c = np.asarray(cost, np.float64)
    e = np.asarray(error, np.float64)
    if c.shape != e.shape or c.ndim != 1:
        raise ValueError(f"pareto_mask: cost and error must be (N,) of one length, got {c.shape} and {e.shape}")
    ok = np.isfinite(c) & np.isfinite(e)
    order = np.lexsort((e, c))  # by cost, then error
    front = np.zeros(c.shape, bool)
    best = math.inf
    i = 0
    while i < len(order):
        j = i + 1  # a run of equal cost (a NaN cost is a run of its own)
        while j < len(order) and c[order[j]] == c[order[i]]:
            j += 1
        run = [k for k in order[i:j] if ok[k]]
        if run:
            low = min(e[k] for k in run)
            if low < best:
                for k in run:
                    front[k] = e[k] == low
                best = low
        i = j
    return front.tolist()


# ---------------------------------------------------------------------------- machine


_VECTOR_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_bf16", "amx_tile", "neon")


def _cpu_from_proc() -> dict[str, Any]:
    model, flags = platform.processor() or platform.machine(), set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("model name", "Model", "cpu model") and model in ("", platform.machine()):
                    model = value.strip()
                elif key in ("flags", "Features") and not flags:
                    flags = set(value.split())
    except OSError:  # not Linux: the model from platform, no flags
        pass
    return {
        "cpu_model": model,
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "vector_flags": [f for f in _VECTOR_FLAGS if f in flags],
        "avx512": "avx512f" in flags,
    }


def machine_info() -> dict[str, Any]:
    """The machine a measurement ran on.

    Returns:
      dict: ``cpu_model``, ``cores``, ``cores_usable``, ``vector_flags`` (the SIMD
      extensions found), ``avx512`` (bool), and whatever ``jaxfx.xla.cpu_info()`` adds where
      that exists; ``jax``, ``jaxlib``, ``backend``, ``devices``, ``allocator`` (from
      ``LD_PRELOAD``: tcmalloc, jemalloc or glibc malloc), ``xla_flags`` (``XLA_FLAGS``),
      ``python`` and ``os``.
    """
    import jaxlib

    cpu = _cpu_from_proc()
    from jaxfx import xla

    info = getattr(xla, "cpu_info", None)
    if callable(info):
        try:
            extra = info()
            cpu.update({k: v for k, v in dict(extra if isinstance(extra, dict) else vars(extra)).items()})
        except (TypeError, ValueError, OSError):  # a differently shaped cpu_info: keep /proc's view
            pass
    preload = os.environ.get("LD_PRELOAD", "")
    if "tcmalloc" in preload:
        alloc = "tcmalloc"
    elif "jemalloc" in preload:
        alloc = "jemalloc"
    else:
        alloc = f"LD_PRELOAD={preload}" if preload else "glibc malloc"
    return {
        **{k: (list(v) if isinstance(v, tuple | set | frozenset) else v) for k, v in cpu.items()},
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d.device_kind) for d in jax.devices()],
        "allocator": alloc,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "python": platform.python_version(),
        "os": f"{platform.system()} {platform.release()}",
    }


def machine_line(m: dict[str, Any]) -> str:
    """One line describing :func:`machine_info`'s dict."""
    flags = ",".join(m.get("vector_flags", [])) or "none found"
    return (
        f"{m['cpu_model']}, {m['cores']} logical cores ({m.get('cores_usable', m['cores'])} usable), "
        f"AVX-512 {'yes' if m.get('avx512') else 'no'} (flags: {flags}); jax {m['jax']} / jaxlib {m['jaxlib']}, "
        f"backend {m['backend']}; allocator {m['allocator']}; XLA_FLAGS={m['xla_flags'] or '(none)'}"
    )


# ---------------------------------------------------------------------------- the run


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


@dataclasses.dataclass
class Report:
    """What :func:`run_report` measured.

    Attributes:
      rows: one dict per configuration and scene (``label``, ``estimator``, ``samples``,
        ``half_resolution``, ``denoise``, ``params``, ``scene``, ``rmse``, ``mae``, ``bias``,
        ``ms``, ``compile_s``).
      summary: one dict per configuration: the errors averaged over scenes, ``ms`` and
        ``pareto`` (on the front of mean RMSE against ms).
      truth_curve: the ground truth's own cost: per rays-per-pixel count ``spp``, ``stderr``
        (mean standard error), ``rmse_vs_reference`` and ``trace_ms``.
      meta: sizes, batch size, timing method, machine.
    """

    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    truth_curve: list[dict[str, Any]]
    meta: dict[str, Any]


def _scene_at(name: str, width: int | None = None, height: int | None = None):
    """The scene ``name`` (built-in or JSON path) with its camera at ``width x height``
    (same eye, basis and vertical field of view; ``height`` defaults to keeping the aspect)."""
    from jaxfx.camera import camera_from_dict
    from jaxfx.scene import builtin_scene, load_scene, scene_from_dict, scene_to_dict

    from_file = os.path.exists(name) or name.endswith(".json")
    scene = load_scene(name) if from_file else builtin_scene(name)
    if not width:
        return scene
    if height is None:
        height = max(2, round(width * scene.camera.height / scene.camera.width / 2) * 2)
    d = scene_to_dict(scene)
    d["camera"]["width"], d["camera"]["height"] = int(width), int(height)
    return scene_from_dict({**d, "camera": camera_from_dict(d["camera"], dtype=scene.dtype)})


def _params_of(
    point: SweepPoint, config: pipeline.PipelineConfig, frame: pipeline.Frame, max_distance: float | None
) -> pipeline.PipelineParams:
    """Default pipeline params, with the fitted SSAO (and bilateral) params of the estimator
    scaled to the frame's reach for ``params="fitted"`` points."""
    params = pipeline.default_params(config)
    if point.params == "fitted":
        fitted = _fitted_file(point.estimator)
        if fitted is not None:
            import equinox as eqx

            from jaxfx.effects import paramfile

            params = eqx.tree_at(
                lambda p: p.ssao, params, paramfile.to_world(fitted["ssao"], reach(frame, max_distance))
            )
            if fitted.get("bilateral") is not None:
                params = eqx.tree_at(lambda p: p.bilateral, params, fitted["bilateral"])
    return params


def _errors(ao: Any, truth: Any, mask: Any) -> dict[str, float]:
    ao, truth, mask = jnp.asarray(ao), jnp.asarray(truth), jnp.asarray(mask)
    d = np.asarray(ao, np.float64)[np.asarray(mask)] - np.asarray(truth, np.float64)[np.asarray(mask)]
    return {
        "rmse": float(metrics.rmse(ao, truth, mask)),
        "mae": float(metrics.mae(ao, truth, mask)),
        "bias": float(d.mean()) if d.size else float("nan"),
    }


def evaluate_point(
    point: SweepPoint, frame: pipeline.Frame, truth: Any, *, max_distance: float | None = None
) -> dict[str, float]:
    """Masked RMSE, MAE and bias of one configuration's AO on one frame, against ``truth``.

    Args:
      point: the configuration.
      frame: the :class:`jaxfx.pipeline.Frame` (its mask selects the measured pixels).
      truth: ``(H, W)`` ground-truth visibility.
      max_distance: the scene's AO ray length (None: unbounded); fitted params are scaled
        to the reach it gives (:func:`reach`).

    Returns:
      dict: ``rmse``, ``mae``, ``bias`` (floats).
    """
    config = point.config()
    ao = _render_fn(config)(frame, _params_of(point, config, frame, max_distance))["ao"]
    return _errors(ao, truth, frame.mask)


_RENDER_CACHE: dict[pipeline.PipelineConfig, Callable] = {}


def _render_fn(config: pipeline.PipelineConfig) -> Callable:
    if config not in _RENDER_CACHE:
        _RENDER_CACHE[config] = jax.jit(lambda f, p, c=config: pipeline.render_frame(f, c, p))
    return _RENDER_CACHE[config]


def _time_points(
    points, frame, *, rounds: int, progress: _Progress, known: dict[str, float], max_distance: float | None
) -> tuple[list[float], list[float]]:
    """Per point: (compile s, median ms per frame), interleaved rounds after compilation.
    The first call at the timing shape compiles, unless the evaluation already compiled
    that shape: then ``known`` (label -> that first call's seconds) gives the compile time."""
    fns, compile_s = [], []
    for p in points:
        cfg = p.config()
        params = _params_of(p, cfg, frame, max_distance)
        f = _render_fn(cfg)
        t0 = time.perf_counter()
        jax.block_until_ready(f(frame, params))
        compile_s.append(known.get(p.label, time.perf_counter() - t0))
        fns.append(lambda f=f, pr=params: f(frame, pr))
        progress.step(f"warm-up {p.label}")
    times: list[list[float]] = [[] for _ in points]
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            times[i].append(time.perf_counter() - t0)
        progress.step("timing round")
    return compile_s, [statistics.median(t) * 1e3 for t in times]


def _truth_curve(scene, name: str, spp_list: Sequence[int], ref_spp: int, progress: _Progress) -> list[dict[str, Any]]:
    """The ground truth's cost: every count is a mean of independent traces of the smallest
    count (other keys), so one compiled tracer serves them all; the time is the sum of those
    traces; the standard error of a mean of k traces is ``sqrt(sum se_i^2) / k``."""
    from jaxfx.scene import ambient_occlusion, gbuffer

    gb = gbuffer(scene)
    ao = scene.ao
    base = int(min(spp_list))
    m = np.asarray(gb.mask)

    def trace(i: int) -> tuple[np.ndarray, np.ndarray, float]:
        key = jax.random.fold_in(jax.random.key(ao.seed), i)
        t0 = time.perf_counter()
        v, err = jax.block_until_ready(ambient_occlusion(key, scene, gb, samples=base, max_distance=ao.max_distance))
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
      scenes: built-in scene names or scene JSON paths (default: every built-in scene;
        ``quick``: ``sphere_on_plane`` and ``corner``).
      quick: the small sweep (:func:`sweep`), scenes at 64 px wide, ground truth of 64
        rays, timing at 64x64, 3 rounds: about a minute on 2 idle cores.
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
      Report: rows, summary (Pareto marked), the ground truth's curve and metadata.

    Raises:
      ValueError: an unknown scene name (from :func:`jaxfx.scene.builtin_scene`).
    """
    from jaxfx.scene import BUILTIN_SCENES, ambient_occlusion, gbuffer

    names = list(scenes or (("sphere_on_plane", "corner") if quick else BUILTIN_SCENES))
    pts = list(points if points is not None else sweep(quick=quick))
    size = size if size is not None else (64 if quick else None)
    tshape = tuple(time_shape or (QUICK_TIME_SHAPE if quick else TIME_SHAPE))
    rounds = rounds or (3 if quick else 7)
    spp_list = tuple(truth_spp or ((4, 16, 64) if quick else (4, 16, 64, 256, 1024)))
    ref_spp = 4 * max(spp_list)
    total = len(names) * (1 + len(pts)) + len(pts) + rounds + len(spp_list) + 1
    bar = _Progress(total, progress)
    frames = {}
    rows = []
    first_call: dict[str, float] = {}
    for name in names:
        scene = _scene_at(name, size)
        gb = gbuffer(scene)
        ao_set = scene.ao
        spp = truth_samples or (64 if quick else ao_set.samples)
        truth, err = ambient_occlusion(
            jax.random.key(ao_set.seed), scene, gb, samples=spp, max_distance=ao_set.max_distance
        )
        frame = pipeline.frame_from_gbuffer(gb, scene.camera)
        frames[name] = (scene, frame)
        bar.step(f"truth {name}")
        for p in pts:
            t0 = time.perf_counter()
            errs = evaluate_point(p, frame, truth, max_distance=ao_set.max_distance)
            first_call.setdefault(p.label, time.perf_counter() - t0)
            row = {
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
                "truth_stderr": float(np.asarray(err)[np.asarray(gb.mask)].mean()),
                **errs,
            }
            rows.append(row)
            bar.step(f"{name} {p.label}")
    # timing: one frame at the timing size (the first scene re-rendered), all points interleaved
    first_scene, first_frame = frames[names[0]]
    known: dict[str, float] = {}
    if tuple(first_scene.camera.shape) == tshape:
        tframe, known = first_frame, first_call
    else:
        tscene = _scene_at(names[0], tshape[1], tshape[0])
        tframe = pipeline.frame_from_gbuffer(gbuffer(tscene), tscene.camera)
    compile_s, ms = _time_points(
        pts, tframe, rounds=rounds, progress=bar, known=known, max_distance=first_scene.ao.max_distance
    )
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
    cscene, _ = frames[names[0]]
    curve = _truth_curve(cscene, Path(names[0]).stem, spp_list, ref_spp, bar)
    meta = {
        "scenes": [Path(n).stem for n in names],
        "quick": quick,
        "error_size": "scene's own" if size is None else f"{size} px wide",
        "time_shape": list(tshape),
        "time_note": (
            f"time per frame at {tshape[1]}x{tshape[0]}"
            + (" (--quick: smaller than the report's 960x540)" if tshape != TIME_SHAPE else "")
            + f", batch size 1, median of {rounds} interleaved rounds after compilation (compile apart), "
            "AO output only (ssao + denoise passes) on the first scene's G-buffer"
        ),
        "fitted_note": (
            "fitted params: jaxfx/data/fitted/<estimator>.json (reach units) scaled by each scene's reach D "
            "(ao.max_distance, else 0.15 x median hit depth), as the fit defines it; the fit's target is the truth "
            "bounded at D, the report's is the scene's own ground truth"
        ),
        "batch_size": 1,
        "rounds": rounds,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": machine_info(),
    }
    return Report(rows, summary, curve, meta)


# ---------------------------------------------------------------------------- writing


CSV_FIELDS = (
    "label", "estimator", "samples", "half_resolution", "denoise", "params", "scene", "width", "height",
    "rmse", "mae", "bias", "ms", "compile_s", "pareto", "truth_spp", "truth_stderr",
)  # fmt: skip


def markdown(report: Report, *, png_note: str = "") -> str:
    """``report.md``: the machine, the timing method, the per-configuration summary (Pareto
    points in bold, marked ``*``), the per-scene table and the ground truth's curve."""
    m = report.meta
    lines = [
        "# jaxfx report: AO error against time per frame",
        "",
        f"Machine: {machine_line(m['machine'])}.",
        "",
        f"Scenes: {', '.join(m['scenes'])} (errors at {m['error_size']}; masked to hit pixels, against "
        f"ray-traced ground truth). Timing: {m['time_note']}. Run {m['date']}{', --quick' if m['quick'] else ''}.",
        "",
        f"{m['fitted_note'][0].upper()}{m['fitted_note'][1:]}.",
        "",
    ]
    if png_note:
        lines += [png_note, ""]
    lines += [
        "## Configurations (mean over scenes; `*` = Pareto-optimal in RMSE against ms)",
        "",
        "| | estimator | spp | resolution | denoise | params | RMSE | MAE | bias | ms/frame | compile s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in sorted(report.summary, key=lambda s: s["ms"]):
        b = "**" if s["pareto"] else ""
        lines.append(
            f"| {'*' if s['pareto'] else ''} | {b}{s['estimator']}{b} | {s['samples']} | "
            f"{'half' if s['half_resolution'] else 'full'} | {s['denoise']} | {s['params']} | {b}{s['rmse']:.4f}{b} | "
            f"{s['mae']:.4f} | {s['bias']:+.4f} | {s['ms']:.2f} | {s['compile_s']:.1f} |"
        )
    lines += [
        "",
        "## Per scene",
        "",
        "| scene | configuration | RMSE | MAE | bias | truth stderr |",
        "|---|---|---|---|---|---|",
    ]
    for r in report.rows:
        lines.append(
            f"| {r['scene']} | {r['label']} | {r['rmse']:.4f} | {r['mae']:.4f} | {r['bias']:+.4f} | "
            f"{r['truth_stderr']:.4f} |"
        )
    lines += [
        "",
        "## The ground truth's own cost",
        "",
        "Ray-traced AO against rays per pixel: its mean standard error, its RMSE against a "
        f"{report.truth_curve[0]['reference_spp'] if report.truth_curve else '-'}-ray reference, "
        "and the trace time of one frame.",
        "",
        "| scene | rays/px | mean stderr | RMSE vs reference | trace ms | frame |",
        "|---|---|---|---|---|---|",
    ]
    for c in report.truth_curve:
        lines.append(
            f"| {c['scene']} | {c['spp']} | {c['stderr']:.4f} | {c['rmse_vs_reference']:.4f} | {c['trace_ms']:.1f} | "
            f"{c['shape'][1]}x{c['shape'][0]} |"
        )
    return "\n".join(lines) + "\n"


def pareto_png(report: Report) -> bytes | None:
    """The Pareto plot as PNG bytes, or None when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.5), gridspec_kw={"width_ratios": [2, 1]})
    ests = sorted({s["estimator"] for s in report.summary})
    colours = plt.get_cmap("tab10")
    for i, e in enumerate(ests):
        for kind, marker in (("default", "o"), ("fitted", "*")):
            pts = [s for s in report.summary if s["estimator"] == e and s["params"] == kind]
            if pts:
                ax.scatter(
                    [s["ms"] for s in pts],
                    [s["rmse"] for s in pts],
                    color=colours(i),
                    marker=marker,
                    s=30 if marker == "o" else 90,
                    label=f"{e} ({kind})",
                    alpha=0.8,
                )
    front = sorted((s for s in report.summary if s["pareto"]), key=lambda s: s["ms"])
    if front:
        ax.step([s["ms"] for s in front], [s["rmse"] for s in front], where="post", color="k", lw=1, label="front")
    ax.set_xscale("log")
    ax.set_xlabel(f"ms per frame ({report.meta['time_shape'][1]}x{report.meta['time_shape'][0]}, batch 1)")
    ax.set_ylabel("masked RMSE vs ray-traced AO (mean over scenes)")
    ax.set_title("SSAO configurations: error against time")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    if report.truth_curve:
        c = report.truth_curve
        ax2.plot([x["trace_ms"] for x in c], [x["rmse_vs_reference"] for x in c], "o-", label="RMSE vs reference")
        ax2.plot([x["trace_ms"] for x in c], [x["stderr"] for x in c], "s--", label="mean stderr")
        for x in c:
            ax2.annotate(f"{x['spp']}", (x["trace_ms"], x["rmse_vs_reference"]), fontsize=7)
        ax2.set_xscale("log")
        ax2.set_yscale("log")
        ax2.set_xlabel(f"trace ms ({c[0]['shape'][1]}x{c[0]['shape'][0]}), labels: rays/px")
        ax2.set_title("ground truth's own cost")
        ax2.legend(fontsize=7)
        ax2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def write_report(report: Report, out: str | os.PathLike) -> dict[str, Path | None]:
    """Write ``report.csv``, ``report.json``, ``report.md`` and ``pareto.png`` into ``out``.

    Args:
      report: from :func:`run_report`.
      out: folder (created).

    Returns:
      dict: file name -> path written (``pareto.png`` -> None when matplotlib is missing;
      ``report.md`` then says the PNG was skipped).
    """
    from jaxfx.io import atomic_write

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path | None] = {}
    buf = io.StringIO()
    wr = csv.DictWriter(buf, fieldnames=list(CSV_FIELDS), extrasaction="ignore")
    wr.writeheader()
    wr.writerows(report.rows)
    atomic_write(out / "report.csv", lambda f: f.write(buf.getvalue().encode()))
    written["report.csv"] = out / "report.csv"
    doc = {"meta": report.meta, "summary": report.summary, "rows": report.rows, "truth_curve": report.truth_curve}
    atomic_write(out / "report.json", lambda f: f.write((json.dumps(doc, indent=1) + "\n").encode()))
    written["report.json"] = out / "report.json"
    png = pareto_png(report)
    if png is None:
        note = "pareto.png skipped: matplotlib is not installed (pip install matplotlib)."
        written["pareto.png"] = None
    else:
        atomic_write(out / "pareto.png", lambda f: f.write(png))
        written["pareto.png"] = out / "pareto.png"
        note = "![error against time](pareto.png)"
    md = markdown(report, png_note=note)
    atomic_write(out / "report.md", lambda f: f.write(md.encode()))
    written["report.md"] = out / "report.md"
    return written


# ---------------------------------------------------------------------------- CLI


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
            "configurations marked) and pareto.png. --quick: a small sweep at small sizes (about a minute on 2 cores)."
        ),
    )
    p.add_argument("--scenes", nargs="*", default=None, metavar="SCENE", help="built-in names or JSON paths")
    p.add_argument("--quick", action="store_true", help="small sweep, small sizes, timing at 64x64")
    p.add_argument("--out", default="report", metavar="DIR", help="output folder (default ./report)")
    p.add_argument("--size", type=int, default=None, metavar="W", help="render scenes W pixels wide for the errors")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_report)
    return p


def cmd_report(args: argparse.Namespace) -> int:
    """Run ``jaxfx report`` from parsed arguments; prints the files written.

    Args:
      args: from :func:`add_report_parser`'s parser.

    Returns:
      int: exit status 0.
    """
    report = run_report(args.scenes, quick=args.quick, size=args.size, progress=not args.quiet)
    written = write_report(report, args.out)
    for name, path in written.items():
        print(f"{name}: {path if path is not None else 'skipped (matplotlib not installed)'}")
    best = [s for s in report.summary if s["pareto"]]
    print(f"{len(report.summary)} configurations, {len(best)} Pareto-optimal: " + ", ".join(s["label"] for s in best))
    return 0
