"""The demo's evaluation (``jaxfx demo``): :func:`evaluate_scene` traces a scene's G-buffer,
renders it through the pipeline, times each pass and measures the AO against ground truth;
:func:`ssao_reach` is its radius rule (docs/design.md#pipeline)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

from jaxfx import _checks
from jaxfx.effects import ssao
from jaxfx.pipeline import _passes
from jaxfx.pipeline._common import f32
from jaxfx.pipeline.config import PipelineConfig
from jaxfx.pipeline.frame import frame_from_gbuffer
from jaxfx.pipeline.materials import config_from_scene, materials_from_scene
from jaxfx.pipeline.params import PipelineParams, default_params
from jaxfx.pipeline.render import render_frame

__all__ = ["ssao_reach", "Evaluation", "evaluate_scene"]


def ssao_reach(scene: Any, depth: Any, estimator: str, *, radius: Any = None, radius_fraction: Any = None):
    """The demo's reach rule: ``(radius, reach)`` in world units for ``estimator`` on ``scene``.

    The ground truth's reach ``D`` is the scene's ``ao.max_distance`` when it is set; else the
    estimator's effective radius (``radius * radius_multiplier``, gtao's 1.457, 1 for the others)
    of the default radius ``0.15 x`` the median depth of the frame's geometry. The estimator's
    radius follows from ``D``: ``D / radius_multiplier`` by default, ``radius_fraction * D``
    for params in reach units (a params file), or ``radius`` when given.

    Args:
      scene: the :class:`jaxfx.scene.Scene` (its ``ao.max_distance``).
      depth: the frame's depth ``(H, W)`` (sky not finite).
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS`.
      radius: an explicit SSAO radius (world units, > 0) or None.
      radius_fraction: the radius as a fraction of the reach (params in reach units) or None.

    Returns:
      tuple: ``(radius, reach)`` as Python floats.

    Raises:
      ValueError: an unknown estimator or a radius that is not > 0.
    """
    fn = "ssao_reach"
    _checks.check_choice(fn, "estimator", estimator, ssao.ESTIMATORS)
    mult = float(getattr(ssao.default_params(estimator), "radius_multiplier", 1.0))
    if radius is not None and not float(radius) > 0:
        raise ValueError(f"{fn}: radius must be > 0, got {radius}")
    d = np.asarray(depth, np.float64)
    finite = d[np.isfinite(d) & (d > 0)]
    default_radius = 0.15 * float(np.median(finite)) if finite.size else 1.0
    reach = scene.ao.max_distance
    if reach is None:
        reach = (float(radius) if radius is not None else default_radius) * mult
    reach = float(reach)
    if radius is not None:
        return float(radius), reach
    if radius_fraction is not None:
        return float(radius_fraction) * reach, reach
    return reach / mult, reach


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """What :func:`evaluate_scene` measured (host arrays and numbers, ready to write).

    Attributes:
      images: ``"color"`` ``(H, W, 3)``, ``"ao_raw"``, ``"ao"``, ``"ao_gt"``, ``"ao_stderr"``
        ``(H, W)`` numpy arrays, and ``"mask"`` ``(H, W)`` bool.
      config: the :class:`PipelineConfig` that rendered the frame.
      params: the :class:`PipelineParams` (world units).
      radius: SSAO radius (world units); reach: the ground truth's reach (world units).
      gt_source: ``"traced"`` or the ground-truth file; gt_samples: rays per pixel or None.
      timings: ``((name, compile_s, median_run_s), ...)`` per pass, then the whole frame.
      errors: ``{"raw": {...}, "denoised": {...}}`` masked ``rmse``, ``mae``, ``bias``
        (mean of estimate - ground truth) against the ground truth.
      gt_stderr_rms: RMS over the mask of the ground truth's standard error (0 when unknown).
    """

    images: dict
    config: PipelineConfig
    params: PipelineParams
    radius: float
    reach: float
    gt_source: str
    gt_samples: int | None
    timings: tuple
    errors: dict
    gt_stderr_rms: float


def _timed(fn: Any, *args: Any, repeats: int, compute: bool = True):
    """``(result, compile_s, median_run_s)`` of ``jit(fn)(*args)``."""
    import statistics
    import time

    from jaxfx.xla import COMPUTE_OPTIONS

    t0 = time.perf_counter()
    compiled = jax.jit(fn, compiler_options=COMPUTE_OPTIONS if compute else None).lower(*args).compile()
    t_compile = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(max(1, repeats - 1)):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return out, t_compile, statistics.median(runs)


def _errors(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    if not mask.any():
        return {"rmse": 0.0, "mae": 0.0, "bias": 0.0}
    e = (np.asarray(pred, np.float64) - np.asarray(gt, np.float64))[mask]
    return {"rmse": float(np.sqrt(np.mean(e * e))), "mae": float(np.mean(np.abs(e))), "bias": float(np.mean(e))}


def evaluate_scene(
    scene: Any,
    *,
    estimator: str = "gtao",
    params: Mapping[str, Any] | None = None,
    radius: Any = None,
    ground_truth: Mapping[str, Any] | None = None,
    gt_samples: int = 64,
    seed: int = 0,
    repeats: int = 5,
    font: str | os.PathLike | None = None,
) -> Evaluation:
    """The main job (``jaxfx demo``): trace the scene's G-buffer, render the frame through the
    pipeline, and measure its AO against ground truth, timing each pass.

    Args:
      scene: a :class:`jaxfx.scene.Scene`.
      estimator: SSAO estimator.
      params: a params file's content (:func:`jaxfx.effects.paramfile.load_params`: ``"ssao"``
        in reach units, optional ``"bilateral"`` and ``"ao_kernel"``) or None for the defaults.
      radius: an explicit SSAO radius (world units) or None (:func:`ssao_reach`).
      ground_truth: ``{"ao": (H, W), "ao_stderr": (H, W) optional}`` used instead of tracing.
      gt_samples: ground-truth rays per pixel when tracing.
      seed: PRNG seed of the traced ground truth.
      repeats: runs per pass (the first, after compiling, is not timed).
      font: font file for text decals (None: Pillow's built-in font).

    Returns:
      Evaluation: images, timings, errors.

    Raises:
      ValueError: params of another estimator, a ground truth of another size or without
        ``"ao"``, or bad counts.
    """
    fn = "evaluate_scene"
    from jaxfx.scene import Scene, ambient_occlusion, gbuffer

    if not isinstance(scene, Scene):
        raise TypeError(f"{fn}: scene must be a jaxfx.scene.Scene, got {type(scene).__name__}")
    _checks.check_choice(fn, "estimator", estimator, ssao.ESTIMATORS)
    gt_samples = _checks.check_positive_int(fn, "gt_samples", gt_samples)
    repeats = _checks.check_positive_int(fn, "repeats", repeats)
    h, w = scene.shape
    if ground_truth is not None:
        if "ao" not in ground_truth:
            raise ValueError(f"{fn}: the ground truth has no 'ao' array (keys {sorted(ground_truth)})")
        if np.shape(ground_truth["ao"]) != (h, w):
            raise ValueError(
                f"{fn}: the ground truth's ao is {np.shape(ground_truth['ao'])}, the frame (H, W) = {(h, w)}"
            )
        se = ground_truth.get("ao_stderr")
        if se is not None and np.shape(se) != (h, w):
            raise ValueError(f"{fn}: the ground truth's ao_stderr is {np.shape(se)}, the frame (H, W) = {(h, w)}")
    ssao_file = None
    if params is not None:
        if params.get("estimator", estimator) != estimator:
            raise ValueError(f"{fn}: the params are for estimator {params.get('estimator')!r}, not {estimator!r}")
        ssao_file = params.get("ssao")
    fields: dict[str, Any] = {}
    kernel = None if params is None else params.get("ao_kernel")
    if kernel is not None:
        fields.update(denoise="kernel", denoise_radius=len(kernel) - 1)
    config = config_from_scene(scene, outputs=("color", "ao", "ao_raw"), estimator=estimator, **fields)
    materials = materials_from_scene(scene, font=font) if (config.texture or config.decals) else None

    timings = []
    gb, c, r = _timed(gbuffer, scene, repeats=1)
    timings.append(("G-buffer (ray traced)", c, r))
    frame = frame_from_gbuffer(gb, scene.camera)
    fraction = None if ssao_file is None else float(np.asarray(ssao_file.radius))
    rad, reach = ssao_reach(scene, gb.depth, estimator, radius=radius, radius_fraction=fraction)
    p = default_params(config, radius=rad)
    if ssao_file is not None:
        p = dataclasses.replace(
            p, ssao=jax.tree_util.tree_map(f32, dataclasses.replace(ssao_file, radius=np.float32(rad)))
        )
    if params is not None and params.get("bilateral") is not None:
        p = dataclasses.replace(p, bilateral=jax.tree_util.tree_map(f32, params["bilateral"]))
    if kernel is not None:
        p = dataclasses.replace(p, ao_kernel=f32(kernel))

    need = _passes.needs(config)
    ao_raw, c, r = _timed(lambda f, q: _passes.ssao_pass(f, config, q), frame, p, repeats=repeats)
    timings.append((f"SSAO {estimator}", c, r))
    ao, c, r = _timed(lambda a, f, q: _passes.denoise_pass(a, f, config, q), ao_raw, frame, p, repeats=repeats)
    timings.append((f"denoise {config.denoise}", c, r))
    albedo, c, r = _timed(
        lambda f, q, m: _passes.albedo_pass(f, config, q, m, need), frame, p, materials, repeats=repeats, compute=False
    )
    if config.texture or config.decals:
        timings.append(("texture + decals", c, r))
    color, c, r = _timed(lambda a, o, f, q: _passes.composite_pass(a, o, f, q), albedo, ao, frame, p, repeats=repeats)
    timings.append(("composite", c, r))
    _, c, r = _timed(lambda f, q, m: render_frame(f, config, q, m), frame, p, materials, repeats=repeats)
    timings.append(("frame (render_frame)", c, r))

    mask = np.asarray(gb.mask)
    if ground_truth is None:
        key = jax.random.key(seed)
        (gt, se), c, r = _timed(
            lambda k, g: ambient_occlusion(k, scene, g, samples=gt_samples, max_distance=reach), key, gb, repeats=1
        )
        timings.append((f"ground truth AO ({gt_samples} spp)", c, r))
        source, samples = "traced", gt_samples
    else:
        gt = ground_truth["ao"]
        se = ground_truth.get("ao_stderr")
        se = np.zeros((h, w)) if se is None else se
        source, samples = str(ground_truth.get("source", "file")), None
    gt, se = np.asarray(gt, np.float32), np.asarray(se, np.float32)
    images = {
        "color": np.asarray(color, np.float32),
        "ao_raw": np.asarray(ao_raw, np.float32),
        "ao": np.asarray(ao, np.float32),
        "ao_gt": gt,
        "ao_stderr": se,
        "mask": mask,
    }
    errors = {"raw": _errors(images["ao_raw"], gt, mask), "denoised": _errors(images["ao"], gt, mask)}
    se_rms = float(np.sqrt(np.mean(np.square(se[mask], dtype=np.float64)))) if mask.any() else 0.0
    return Evaluation(
        images=images,
        config=config,
        params=p,
        radius=rad,
        reach=reach,
        gt_source=source,
        gt_samples=samples,
        timings=tuple(timings),
        errors=errors,
        gt_stderr_rms=se_rms,
    )
