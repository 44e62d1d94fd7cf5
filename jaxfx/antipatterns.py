"""Documented anti-examples: code that is widely copied and wrong, kept to show and test the error.

Nothing in jaxfx calls these; they live outside :mod:`jaxfx.texture` so that the sampling
namespace holds only correct samplers. docs/references.md#texture-sampling explains the error
and tests/test_texture.py measures it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxfx import _checks
from jaxfx.texture import sample as texture_sample

__all__ = ["naive_shader_bilinear"]


def naive_shader_bilinear(texture: jax.Array, uv: jax.Array, *, sampler: str = "nearest") -> jax.Array:
    """ANTI-EXAMPLE: the widely copied ``texture2DBilinear`` shader, reproduced faithfully.

    It fetches ``uv``, ``uv + (1/W, 0)``, ``uv + (0, 1/H)``, ``uv + (1/W, 1/H)`` with the
    given ``sampler`` (``"nearest"`` or ``"linear"``, CLAMP_TO_EDGE) and blends them with
    ``fract(uv * size)``. With a nearest sampler it returns the correct bilinear value at
    ``uv + half a texel`` (the image shifts by half a texel); with a linear sampler it
    filters twice and jumps at every texel boundary. Kept only to document and test that
    error (docs/references.md#texture-sampling); use :func:`jaxfx.texture.sample` with ``filter="linear"``.

    Args:
      texture: (H, W) or (H, W, C) floating texture.
      uv: (..., 2) floating texture coordinates, as :func:`jaxfx.texture.sample`.
      sampler: ``"nearest"`` or ``"linear"`` (the sampler the shader's fetches use).
    Returns:
      (...) or (..., C) in the texture's dtype.
    Raises:
      ValueError, TypeError: as :func:`jaxfx.texture.sample`, or an unknown sampler.
    """
    fn = "naive_shader_bilinear"
    texture = _checks.check_image(fn, texture, "texture")
    uv = _checks.check_uv(fn, uv)
    _checks.check_choice(fn, "sampler", sampler, ("nearest", "linear"))
    h, w = texture.shape[:2]
    size = jnp.asarray([w, h], uv.dtype).reshape((1,) * (uv.ndim - 1) + (2,))
    texel = 1.0 / size
    f = uv * size
    f = (f - jnp.floor(f)).astype(texture.dtype)
    tl = texture_sample(texture, uv, filter=sampler)
    ex = jnp.asarray([1.0, 0.0], uv.dtype).reshape(texel.shape)
    tr = texture_sample(texture, uv + texel * ex, filter=sampler)
    bl = texture_sample(texture, uv + texel * (1.0 - ex), filter=sampler)
    br = texture_sample(texture, uv + texel, filter=sampler)
    fx, fy = f[..., 0], f[..., 1]
    if texture.ndim == 3:
        fx, fy = fx[..., None], fy[..., None]
    top = tl + fx * (tr - tl)
    bottom = bl + fx * (br - bl)
    return top + fy * (bottom - top)
