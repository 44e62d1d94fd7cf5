"""Texture sampling with GL/Vulkan semantics (docs/references.md#texture-sampling).

Conventions, stated once:

* A texture is ``(H, W)`` or ``(H, W, C)``, floating point, channels last. Row 0 is the top.
* ``uv`` is ``(..., 2)``: ``u`` runs along columns (width), ``v`` along rows (height). Texel
  ``(i, j)`` has its centre at ``uv = ((j + 0.5)/W, (i + 0.5)/H)``; the continuous *index
  coordinate* of ``u`` is ``x = u W - 0.5`` (the same as GL/Vulkan and ``jax.image.resize``).
* Integer texel indices ``ij`` (for :func:`fetch`) are ``(row, column)``, the array order.
* Wrap modes act on each integer tap: ``repeat`` (REPEAT), ``mirror`` (MIRRORED_REPEAT),
  ``clamp`` (CLAMP_TO_EDGE), ``border`` (CLAMP_TO_BORDER: taps outside the texture take the
  ``border`` value).
* Filters: ``nearest`` (texel ``floor(u W)``), ``linear`` (bilinear on the index coordinate),
  ``bspline`` (cubic B-spline from 4 bilinear taps; smooths, does not interpolate),
  ``catmull_rom`` (interpolating cubic, 4x4 taps).
* Non-finite ``uv`` (NaN or +-inf in either component) is defined: the result is the
  ``border`` value (default 0) in every wrap mode, with zero gradient.
* Any finite uv is safe and right: ``repeat`` and ``mirror`` reduce the texel coordinate
  ``u W`` modulo their period (``W``, ``2W``) with the exact ``fmod``, and ``clamp``/``border``
  coordinates are clipped to +-2^22 texels (far outside, where the answer no longer changes).

Every function keeps the texture's dtype and is differentiable in texture values and uv.
float16 and bfloat16 textures are sampled in float32 and the result rounded to the input
dtype (docs/design.md#conventions); array-likes (nested lists) are accepted for arrays.
Taps are blended as they are gathered (no stacked tap arrays: docs/performance.md#gathers-convolutions-and-resize).

Modules: :mod:`~jaxfx.texture.addressing` (:func:`uv_grid`, :func:`wrap_index`),
:mod:`~jaxfx.texture.sampling` (:func:`fetch`, :func:`sample`), :mod:`~jaxfx.texture.mip`
(:func:`mip_pyramid`, :func:`sample_mip`, :func:`lod_from_derivatives`, uv derivatives),
:mod:`~jaxfx.texture.layers` (:func:`sample_layers`: several textures in one pass, each pixel
from its own) and :mod:`~jaxfx.texture.resampling` (:func:`resize`).
"""

from __future__ import annotations

from jaxfx.texture.addressing import WRAPS, uv_grid, wrap_index
from jaxfx.texture.layers import LAYER_FILTERS, sample_layers
from jaxfx.texture.mip import (
    MIP_FILTERS,
    lod_from_derivatives,
    mip_levels,
    mip_pyramid,
    sample_mip,
    uv_derivatives,
    uv_derivatives_quad,
)
from jaxfx.texture.resampling import resize
from jaxfx.texture.sampling import FILTERS, fetch, sample

__all__ = [
    "WRAPS",
    "FILTERS",
    "MIP_FILTERS",
    "LAYER_FILTERS",
    "uv_grid",
    "wrap_index",
    "fetch",
    "sample",
    "mip_pyramid",
    "mip_levels",
    "sample_mip",
    "sample_layers",
    "lod_from_derivatives",
    "uv_derivatives",
    "uv_derivatives_quad",
    "resize",
]
