"""One frame through the pipeline: :func:`render_frame`, its argument checks and the pruned
passes (docs/design.md#pipeline)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from jaxfx.effects import ssao
from jaxfx.pipeline import _passes
from jaxfx.pipeline.config import PipelineConfig
from jaxfx.pipeline.frame import Frame
from jaxfx.pipeline.materials import Materials
from jaxfx.pipeline.params import PipelineParams, default_params

__all__ = ["render_frame"]


def _check_inputs(frame: Frame, config: PipelineConfig, materials: Any, need: set[str]) -> None:
    fn = "render_frame"
    if materials is not None and not isinstance(materials, Materials):
        raise TypeError(f"{fn}: materials must be a jaxfx.pipeline.Materials or None, got {type(materials).__name__}")
    for pass_, flag in (("texture", "texture"), ("sdf", "decals")):
        if pass_ in need:
            missing = [n for n in ("uv", "prim_id") if getattr(frame, n) is None]
            if missing:
                raise ValueError(f"{fn}: the {pass_} pass (config.{flag}) needs frame.{' and frame.'.join(missing)}")
            if materials is None:
                raise ValueError(f"{fn}: the {pass_} pass (config.{flag}) needs materials (materials_from_scene)")


def _check_render_args(fn: str, frame: Any, config: Any, params: Any) -> None:
    if not isinstance(frame, Frame):
        raise TypeError(f"{fn}: frame must be a jaxfx.pipeline.Frame, got {type(frame).__name__}")
    if not isinstance(config, PipelineConfig):
        raise TypeError(f"{fn}: config must be a PipelineConfig, got {type(config).__name__}")
    if not isinstance(params, PipelineParams):
        raise TypeError(f"{fn}: params must be a PipelineParams, got {type(params).__name__}")
    if config.estimator is not None:
        cls = type(ssao.default_params(config.estimator))
        if not isinstance(params.ssao, cls):
            raise ValueError(
                f"{fn}: params.ssao must be a {cls.__name__} for estimator {config.estimator!r}, "
                f"got {type(params.ssao).__name__}"
            )
    if config.smooth_ssao and params.ssao_softness is None:
        raise ValueError(f"{fn}: config.smooth_ssao needs params.ssao_softness (a scalar >= 0), got None")


def render_frame(
    frame: Frame, config: PipelineConfig, params: PipelineParams | None = None, materials: Any = None
) -> dict[str, jax.Array]:
    """Render one frame through the pipeline's passes (:mod:`jaxfx.pipeline`): pure, jit-able
    (``config`` static), differentiable in ``params``.

    Args:
      frame: the :class:`Frame` (``(H, W)`` arrays and camera).
      config: the :class:`PipelineConfig` (static).
      params: the :class:`PipelineParams` (default :func:`default_params` of ``config``).
      materials: textures and decals as arrays (``materials_from_scene``), needed by the
        texture and decal passes only.

    Returns:
      dict: exactly the names in ``config.outputs``: ``"color"`` ``(H, W, 3)`` linear RGB,
      ``"ao"`` / ``"ao_raw"`` ``(H, W)`` visibility in [0, 1] (1 = unoccluded, sky 1),
      ``"albedo"`` ``(H, W, 3)``. AO keeps the depth's dtype; colours are in its compute dtype
      (float32 for half precision) cast back to the depth's dtype.

    Raises:
      TypeError: arguments of the wrong types.
      ValueError: a pass the frame cannot feed (texture or decals without uv / prim_id /
        materials), params of another estimator, an ``ao_kernel`` of the wrong length,
        ``config.smooth_ssao`` without ``params.ssao_softness``.
    """
    fn = "render_frame"
    if params is None:
        params = default_params(config) if isinstance(config, PipelineConfig) else None
    _check_render_args(fn, frame, config, params)
    need = _passes.needs(config)
    _check_inputs(frame, config, materials, need)
    dtype = frame.depth.dtype
    result: dict[str, jax.Array] = {}
    ao_raw = ao = None
    if "ssao" in need:
        ao_raw = _passes.ssao_pass(frame, config, params)
    elif "ao" in need or "ao_raw" in config.outputs:
        ao_raw = jnp.ones(frame.shape, dtype)
    if "ao" in need:
        ao = _passes.denoise_pass(ao_raw, frame, config, params) if "denoise" in need else ao_raw
    albedo = _passes.albedo_pass(frame, config, params, materials, need) if "albedo" in need else None
    color = None
    if "composite" in need:
        color = _passes.composite_pass(albedo, ao, frame, params)
        if "post" in need:
            color = _passes.post_pass(color, config, params)
    for name in config.outputs:
        value = {"color": color, "ao": ao, "ao_raw": ao_raw, "albedo": albedo}[name]
        result[name] = value.astype(dtype)
    return result


# ---------------------------------------------------------------------------- batches
