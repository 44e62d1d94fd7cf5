"""The pipeline's float parameters: the :class:`PipelineParams` pytree and :func:`default_params`
(docs/design.md#pipeline).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import equinox as eqx
import jax
import numpy as np

from jaxfx.effects import bilateral, ssao
from jaxfx.pipeline._common import f32
from jaxfx.pipeline.config import PipelineConfig

__all__ = [
    "PipelineParams",
    "default_params",
]

_SKY = (0.55, 0.7, 0.9)
_ALBEDO = (0.8, 0.8, 0.8)


class PipelineParams(eqx.Module):
    """Every float parameter of the pipeline (a pytree: differentiate or fit any of it).

    Attributes:
      ssao: the estimator's params Module (e.g. :class:`~jaxfx.effects.ssao.GTAOParams`), or
        None when the config has no estimator.
      bilateral: :class:`~jaxfx.effects.bilateral.BilateralParams` of the bilateral denoisers.
      ao_sigma: Gaussian denoise standard deviation (pixels), scalar.
      ao_kernel: ``(denoise_radius + 1,)`` half weights (centre first) of the ``"kernel"``
        denoiser's symmetric separable kernel; normalised inside the pass (only ratios matter).
      ambient: ambient light (multiplied by AO), scalar.
      direct: strength of the Lambert headlight term, scalar.
      light_dir: view-space direction towards the light ``(3,)`` (normalised inside).
      sky: sky colour ``(3,)`` linear RGB.
      albedo: albedo ``(3,)`` where the frame has none.
      post_sigma: post blur standard deviation (pixels), scalar.
      ssao_softness: the smooth estimator's softness (scalar >= 0, in the units of the
        estimator's compared quantities), read only when ``config.smooth_ssao``; None where the
        params were built without it (then ``smooth_ssao`` is an error).
    """

    ssao: Any
    bilateral: bilateral.BilateralParams
    ao_sigma: jax.Array
    ao_kernel: jax.Array
    ambient: jax.Array
    direct: jax.Array
    light_dir: jax.Array
    sky: jax.Array
    albedo: jax.Array
    post_sigma: jax.Array
    ssao_softness: jax.Array | None = None


def default_params(config: PipelineConfig, *, radius: Any = None) -> PipelineParams:
    """Default :class:`PipelineParams` for ``config``.

    Args:
      config: the :class:`PipelineConfig` (its estimator and denoise radius shape the params).
      radius: SSAO radius in view-space (world) units replacing the estimator's default (0.5).

    Returns:
      PipelineParams: the estimator's default params (float32 arrays), ``BilateralParams()``,
      ``ao_sigma = denoise_radius / 2``, ``ao_kernel`` the Gaussian half weights of that sigma,
      ``ambient = 0.6``, ``direct = 0.4``, headlight ``(0, 0, 1)``, sky ``(0.55, 0.7, 0.9)``,
      albedo ``0.8`` grey, ``post_sigma = 1``, ``ssao_softness = 0``.

    Raises:
      TypeError: ``config`` is not a PipelineConfig.
    """
    if not isinstance(config, PipelineConfig):
        raise TypeError(f"default_params: config must be a PipelineConfig, got {type(config).__name__}")
    sp = None
    if config.estimator is not None:
        sp = jax.tree_util.tree_map(f32, ssao.default_params(config.estimator))
        if radius is not None:
            sp = dataclasses.replace(sp, radius=f32(radius))
    r = config.denoise_radius
    sigma = 0.5 * r
    k = np.arange(r + 1, dtype=np.float64)
    return PipelineParams(
        ssao=sp,
        bilateral=jax.tree_util.tree_map(f32, bilateral.BilateralParams()),
        ao_sigma=f32(sigma),
        ao_kernel=f32(np.exp(-0.5 * (k / sigma) ** 2)),
        ambient=f32(0.6),
        direct=f32(0.4),
        light_dir=f32((0.0, 0.0, 1.0)),
        sky=f32(_SKY),
        albedo=f32(_ALBEDO),
        post_sigma=f32(1.0),
        ssao_softness=f32(0.0),
    )
