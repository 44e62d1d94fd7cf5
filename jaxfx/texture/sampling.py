"""Texel fetches and filtered samples of one texture: :func:`fetch`, :func:`sample`
(docs/references.md#texture-sampling).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from jaxfx import _checks
from jaxfx._numerics import compute_dtype, materialize
from jaxfx.texture._taps import (
    Padded,
    Plane,
    border_value,
    check_wrap,
    coordinates,
    filtered,
    filtered_at,
    flat_texels,
    padded_texture,
)

__all__ = ["FILTERS", "fetch", "sample"]

FILTERS = ("nearest", "linear", "bspline", "catmull_rom")

_PLANE_CHANNELS = 4  # textures of up to this many channels may be sampled by channel plane (_by_plane)


def _by_plane(channels: int, filter: str, wrap: str) -> bool:
    """Whether :func:`sample` reads a texture one padded channel plane at a time (block
    gathers, the wrap in the ring) rather than one texel (or (C,) row) per tap (the wrap per
    tap). Measured at 1080p, random uv, RGB, interleaved against the per-texel rows: repeat and
    mirror 1.4-1.9x faster for linear and nearest, bspline 1.15-1.5x, linear clamp 0.8-1.3x
    (even; 1.09-1.51x faster again since the planes share one coordinate buffer); nearest
    clamp 0.9x and catmull-rom clamp 0.5-1.6x stay on rows. One channel (grey), against
    taps of the flat texture: the cubic filters' 4 blocks win (padded 1.1-2.3x), and linear
    repeat (1.1x); linear clamp reads 1.9-2.3x faster by taps (textures of 64^2 to 1080p,
    random or coherent uv), linear mirror 1.6x, nearest 1.0-1.1x, linear border 3.2x (1080p,
    random uv: 1.35x ``cv2.remap`` against 4.35x). The taps' own JVP rule gathers them once
    for the value and its tangents (``jax.jvp`` of a border sample 1.35x faster than the
    blocks, docs/performance.md#culled-tiles)."""
    if channels == 1:
        return filter in ("bspline", "catmull_rom") or (filter == "linear" and wrap == "repeat")
    return channels <= _PLANE_CHANNELS and (filter in ("linear", "bspline") or wrap in ("repeat", "mirror"))


def fetch(texture: jax.Array, ij: jax.Array, *, wrap: str = "clamp", border: Any = 0.0) -> jax.Array:
    """Integer texel fetch (GL ``texelFetch`` with a wrap mode).

    Args:
      texture: (H, W) or (H, W, C) float.
      ij: (..., 2) integer ``(row, column)`` indices.
      wrap: how out-of-range indices are mapped (see the :mod:`jaxfx.texture` docstring).
      border: value for ``wrap="border"`` taps outside the texture (scalar or (C,)).
    Returns:
      (...) or (..., C) in the texture's dtype.
    Raises:
      ValueError: bad shapes, unknown wrap, border of the wrong size.
      TypeError: non-floating texture, non-integer ij.
    """
    fn = "fetch"
    texture = _checks.check_image(fn, texture, "texture")
    ij = _checks.as_array(fn, "ij", ij)
    _checks.check_trailing(fn, "ij", ij, 2)
    ij = jnp.asarray(ij)
    if not jnp.issubdtype(ij.dtype, jnp.integer):
        raise TypeError(f"{fn}: ij must be an integer array, got {ij.dtype}")
    check_wrap(fn, wrap)
    h, w = texture.shape[:2]
    plane = Plane(flat_texels(texture), h, w, 0, wrap, border_value(fn, border, texture, texture.dtype))
    # 64-bit indices (x64) are wrapped as they are: cast to int32 first, 2^32 + 1 would read row 1
    ij = ij.astype(jnp.int64 if ij.dtype.itemsize == 8 else jnp.int32)
    return plane.tap(ij[..., 0], ij[..., 1], jnp.ones(ij.shape[:-1], texture.dtype))


def sample(
    texture: jax.Array,
    uv: jax.Array,
    *,
    filter: str = "linear",
    wrap: str = "clamp",
    border: Any = 0.0,
) -> jax.Array:
    """Sample ``texture`` at normalised coordinates ``uv`` (GL/Vulkan ``texture()``).

    Args:
      texture: (H, W) or (H, W, C) float texture.
      uv: (..., 2) float; ``u`` along columns, ``v`` along rows, texel centres at
        ``(j + 0.5)/W``.
      filter: ``"nearest"``, ``"linear"`` (default), ``"bspline"`` or ``"catmull_rom"``.
      wrap: ``"clamp"`` (default), ``"repeat"``, ``"mirror"`` or ``"border"``.
      border: value of taps outside the texture with ``wrap="border"`` and of non-finite uv
        (scalar or (C,)).
    Returns:
      (...) for a (H, W) texture, (..., C) for (H, W, C); the texture's dtype.
    Raises:
      ValueError: bad shapes, unknown filter or wrap, border of the wrong size.
      TypeError: non-floating texture or uv, non-real border.

    Example::

        img = sample(tex, jnp.array([[0.5, 0.5]]), filter="linear", wrap="repeat")
    """
    fn = "sample"
    texture = _checks.check_image(fn, texture, "texture")
    uv = _checks.check_uv(fn, uv)
    _checks.check_choice(fn, "filter", filter, FILTERS)
    check_wrap(fn, wrap)
    h, w = texture.shape[:2]
    cd = compute_dtype(texture.dtype)
    bvalue = border_value(fn, border, texture, cd)
    u, v = uv[..., 0], uv[..., 1]
    if _by_plane(texture.shape[2] if texture.ndim == 3 else 1, filter, wrap):
        # one 2 x 2 block gather per bilinear footprint and channel, each channel a padded plane
        # of its own (docs/performance.md#gathers-convolutions-and-resize)
        chans = [texture] if texture.ndim == 2 else [texture[..., c] for c in range(texture.shape[2])]
        planes = []
        for c, t in enumerate(chans):
            b = bvalue if bvalue.ndim == 0 else bvalue[c]
            planes.append(Padded(padded_texture(t.astype(cd), wrap, b), h, w, 0, wrap, b))
        coords = coordinates(planes[0], u, v, filter, cd)
        if len(planes) > 1:
            # the channels' taps fuse into one loop over the (..., C) output, which otherwise
            # computes the coordinates once per channel: written once, read by every plane
            coords = materialize(coords)
        outs = [filtered_at(plane, *coords, filter, cd) for plane in planes]
        out = outs[0] if texture.ndim == 2 else jnp.stack(outs, axis=-1)
    else:  # many channels: one gather of each texel's (C,) row
        out = filtered(Plane(flat_texels(texture).astype(cd), h, w, 0, wrap, bvalue), u, v, filter, cd)
    return out.astype(texture.dtype)
