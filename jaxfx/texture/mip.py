"""Mipmaps and level of detail: :func:`mip_pyramid`, :func:`sample_mip`, :func:`lod_from_derivatives`
and the screen-space uv derivatives it takes (docs/references.md#texture-sampling).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxfx import _checks
from jaxfx._numerics import compute_dtype, quad_differences
from jaxfx.texture._taps import Padded, border_value, check_wrap, filtered, lod_planes, padded_atlas

__all__ = [
    "MIP_FILTERS",
    "mip_levels",
    "mip_pyramid",
    "sample_mip",
    "lod_from_derivatives",
    "uv_derivatives",
    "uv_derivatives_quad",
]

MIP_FILTERS = ("linear_mipmap_nearest", "trilinear")


def _tex_shape(fn: str, name: str, shape: Any) -> tuple[int, int]:
    """``(H, W)`` from a texture shape ``(H, W, ...)`` of integer sizes >= 1."""
    try:
        dims = tuple(shape)
    except TypeError:
        raise TypeError(f"{fn}: {name} must be a shape (H, W, ...), got {shape!r}") from None
    if len(dims) < 2:
        raise ValueError(f"{fn}: {name} must be a shape (H, W, ...) of at least 2 sizes, got {dims!r}")
    return _checks.check_size(fn, f"{name}[0]", dims[0]), _checks.check_size(fn, f"{name}[1]", dims[1])


def mip_levels(shape: Sequence[int]) -> int:
    """Number of levels of a full mip chain: ``floor(log2(max(H, W))) + 1`` (down to 1 x 1).

    Args:
      shape: a texture shape ``(H, W, ...)`` with integer sizes >= 1.
    Returns:
      The level count, a Python int >= 1.
    Raises:
      ValueError, TypeError: fewer than 2 sizes, or sizes that are not integers >= 1.
    """
    h, w = _tex_shape("mip_levels", "shape", shape)
    return max(h, w).bit_length()


def _box_axis(x: jax.Array, axis: int, n_out: int) -> jax.Array:
    """Area-weighted box reduction of ``x`` along ``axis`` to ``n_out`` texels.

    Output texel k averages the input over its footprint [k N/n, (k+1) N/n) exactly
    (N = input size): two taps of weight 1/2 when N = 2 n, up to three fractional taps
    when N is odd. Weights are static (numpy), the taps are static slices/gathers.
    """
    n_in = x.shape[axis]
    if n_in == n_out:
        return x
    if n_in == 2 * n_out:
        # two strided slices, not a mean over a reshaped axis of 2: that reduction compiled to
        # a library ("ynn") fusion at 4-8 ns an element (docs/performance.md#texture-sampling);
        # (a + b) * 0.5 is (a + b) / 2 bit for bit
        even = lax.slice_in_dim(x, 0, n_in, stride=2, axis=axis)
        odd = lax.slice_in_dim(x, 1, n_in, stride=2, axis=axis)
        return (even + odd) * jnp.asarray(0.5, x.dtype)
    k = np.arange(n_out)
    start, end = k * n_in / n_out, (k + 1) * n_in / n_out
    acc = None
    for t in range(3):
        j = np.floor(start).astype(np.int64) + t
        wgt = np.clip(np.minimum(end, j + 1) - np.maximum(start, j), 0.0, None) / (end - start)
        taps = jnp.take(x, jnp.asarray(np.minimum(j, n_in - 1)), axis=axis)
        shape = [1] * x.ndim
        shape[axis] = n_out
        term = taps * jnp.asarray(wgt.reshape(shape), x.dtype)
        acc = term if acc is None else acc + term
    return acc


def mip_pyramid(texture: jax.Array, *, levels: int | None = None) -> tuple[jax.Array, ...]:
    """Box-filtered mip chain of ``texture`` (H, W) or (H, W, C).

    Level ``l`` has size ``max(1, floor(N / 2^l))`` per axis (docs/references.md#texture-sampling); each level is
    the area-weighted box average of the previous one over the texel's footprint in uv
    (for power-of-two sizes: the mean of 2 x 2 blocks, so level ``l`` is the mean of
    ``2^l x 2^l`` blocks of level 0). ``levels`` defaults to the full chain
    (:func:`mip_levels`).

    Args:
      texture: (H, W) or (H, W, C) floating texture.
      levels: number of levels, 1 .. :func:`mip_levels` (default all).
    Returns:
      A tuple of arrays, level 0 first (the texture itself), in the texture's dtype (half
      precision averaged in float32).
    Raises:
      ValueError, TypeError: a bad texture, or levels not an integer in range.
    """
    fn = "mip_pyramid"
    texture = _checks.check_image(fn, texture, "texture")
    full = mip_levels(texture.shape)
    if levels is None:
        levels = full
    levels = _checks.check_positive_int(fn, "levels", levels)
    if levels > full:
        raise ValueError(f"{fn}: levels must be <= {full} for shape {texture.shape}, got {levels}")
    h, w = texture.shape[:2]
    cd = compute_dtype(texture.dtype)
    out = [texture.astype(cd)]
    for l in range(1, levels):
        prev = out[-1]
        prev = _box_axis(prev, 0, max(1, h >> l))
        out.append(_box_axis(prev, 1, max(1, w >> l)))
    return (texture,) + tuple(t.astype(texture.dtype) for t in out[1:])


def _check_pyramid(fn: str, pyramid: Any) -> tuple[jax.Array, ...]:
    if not isinstance(pyramid, (tuple, list)) or len(pyramid) == 0:
        raise TypeError(
            f"{fn}: pyramid must be a non-empty tuple of levels (from mip_pyramid), got {type(pyramid).__name__}"
        )
    levels = tuple(_checks.check_image(fn, t, f"pyramid[{i}]") for i, t in enumerate(pyramid))
    ndim, dtype = levels[0].ndim, levels[0].dtype
    for l, t in enumerate(levels):
        if t.ndim != ndim or t.dtype != dtype or t.shape[2:] != levels[0].shape[2:]:
            raise ValueError(f"{fn}: pyramid[{l}] must match level 0's channels and dtype, got {t.dtype}{t.shape}")
    return levels


def sample_mip(
    pyramid: Sequence[jax.Array],
    uv: jax.Array,
    lod: jax.Array,
    *,
    filter: str = "trilinear",
    wrap: str = "clamp",
    border: Any = 0.0,
) -> jax.Array:
    """Sample a mip pyramid at ``uv`` and level of detail ``lod``.

    Args:
      pyramid: levels from :func:`mip_pyramid` (level 0 first).
      uv: (..., 2) float.
      lod: (...) or scalar float, in levels (0 = full resolution); clamped to
        ``[0, len(pyramid) - 1]``; NaN is treated as 0.
      filter: ``"trilinear"`` (GL LINEAR_MIPMAP_LINEAR: bilinear in levels
        ``floor(lod)`` and ``floor(lod) + 1``, blended by ``frac(lod)``; continuous in lod)
        or ``"linear_mipmap_nearest"`` (bilinear in level ``round(lod)``; pops between levels).
      wrap, border: as :func:`sample`.
    Returns:
      (...) or (..., C) in the pyramid's dtype.
    Raises:
      ValueError: levels that do not match, a lod that does not broadcast to ``uv.shape[:-1]``,
        unknown filter or wrap, a border of the wrong size.
      TypeError: a pyramid that is not a sequence of floating levels, non-floating uv or lod.

    Levels live in one padded atlas, so each sample costs 1 (or 2) gathers of a 2 x 2 block
    however many levels there are (docs/performance.md#texture-sampling).
    """
    fn = "sample_mip"
    levels = _check_pyramid(fn, pyramid)
    uv = _checks.check_uv(fn, uv)
    lod = _checks.as_array(fn, "lod", lod)
    _checks.check_floating(fn, "lod", lod)
    _checks.check_choice(fn, "filter", filter, MIP_FILTERS)
    check_wrap(fn, wrap)
    want = uv.shape[:-1]
    try:
        ok = np.broadcast_shapes(np.shape(lod), want) == want
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"{fn}: lod must be a scalar or broadcast to uv.shape[:-1] {want}, got {np.shape(lod)}")
    out_dtype = levels[0].dtype
    dtype = compute_dtype(out_dtype)
    lod = jnp.broadcast_to(jnp.asarray(lod).astype(dtype), want)
    n = len(levels)
    bvalue = border_value(fn, border, levels[0], dtype)
    atlas, row0 = padded_atlas([t.astype(dtype) for t in levels], wrap, bvalue)
    sizes = np.array([t.shape[:2] for t in levels], dtype=np.int32)
    hs, ws, rows = jnp.asarray(sizes[:, 0]), jnp.asarray(sizes[:, 1]), jnp.asarray(row0)
    lam = jnp.clip(jnp.where(jnp.isnan(lod), 0.0, lod), 0.0, float(n - 1))
    pow2 = bool(np.all((sizes & (sizes - 1)) == 0))  # every level's sizes powers of two (static)

    def at_level(l):
        plane = Padded(atlas, hs[l], ws[l], rows[l], wrap, bvalue, pow2)
        return filtered(plane, uv[..., 0], uv[..., 1], "linear", dtype)

    if filter == "linear_mipmap_nearest":
        return at_level(jnp.floor(lam + 0.5).astype(jnp.int32)).astype(out_dtype)
    l0 = jnp.floor(lam)
    t = lam - l0
    l0i = l0.astype(jnp.int32)
    l1i = jnp.minimum(l0i + 1, n - 1)
    a, b = at_level(l0i), at_level(l1i)
    if a.ndim > t.ndim:
        t = t[..., None]
    return (a + t * (b - a)).astype(out_dtype)


def lod_from_derivatives(duv_dx: jax.Array, duv_dy: jax.Array, tex_shape: Sequence[int]) -> jax.Array:
    """Level of detail ``log2 rho`` from screen-space uv derivatives (docs/references.md#texture-sampling).

    ``rho = max(|(du/dx W, dv/dx H)|, |(du/dy W, dv/dy H)|)`` for a (H, W, ...) texture;
    ``duv_dx``/``duv_dy`` are (..., 2) (uv change per screen pixel along x and y).
    A zero footprint gives a very negative (finite) lod, which :func:`sample_mip` clamps to
    0. The lengths are taken after dividing by the largest component, so any finite
    derivative (up to the dtype's largest number) gives a finite lod, with finite gradients.

    Args:
      duv_dx, duv_dy: (..., 2) floating uv derivatives per screen pixel (same shape).
      tex_shape: the texture's shape ``(H, W, ...)``, integer sizes >= 1.
    Returns:
      (...) levels in the derivatives' dtype (half precision computed in float32).
    Raises:
      ValueError: mismatched or wrong shapes, a tex_shape with fewer than 2 sizes or a
        size < 1.
      TypeError: non-floating derivatives, non-integer sizes.
    """
    fn = "lod_from_derivatives"
    for name, d in (("duv_dx", duv_dx), ("duv_dy", duv_dy)):
        _checks.check_floating(fn, name, d)
        _checks.check_trailing(fn, name, d, 2)
    h, w = _tex_shape(fn, "tex_shape", tex_shape)
    duv_dx, duv_dy = jnp.asarray(duv_dx), jnp.asarray(duv_dy)
    if duv_dx.shape != duv_dy.shape:
        raise ValueError(f"{fn}: duv_dx and duv_dy must have the same shape, got {duv_dx.shape} and {duv_dy.shape}")
    out_dtype = jnp.result_type(duv_dx, duv_dy)
    dtype = compute_dtype(out_dtype)
    dx, dy = duv_dx.astype(dtype), duv_dy.astype(dtype)
    # planes, not a size-2 axis: XLA:CPU hands reductions over a trailing axis of 2 to a
    # library call that cost more than the rest of the lod (docs/performance.md#texture-sampling)
    lod = lod_planes(dx[..., 0], dx[..., 1], dy[..., 0], dy[..., 1], jnp.asarray(w, dtype), jnp.asarray(h, dtype))
    return lod.astype(out_dtype)


def uv_derivatives(uv_fn: Callable[[jax.Array], jax.Array], xy: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Exact screen-space derivatives of a uv mapping, by forward-mode AD (``jax.jvp``).

    Args:
      uv_fn: maps screen pixel coordinates (..., 2) ``(x, y)`` (x along columns, y down
        the rows, in pixels) to uv (..., 2) elementwise (each output depends on its own
        input point only).
      xy: (..., 2) float pixel coordinates (e.g. pixel centres ``(j + 0.5, i + 0.5)``).
    Returns:
      ``(duv_dx, duv_dy)``, each (..., 2): uv change per pixel along x and along y.
    Raises:
      TypeError: ``uv_fn`` not callable, non-floating ``xy``.
      ValueError: ``xy`` without a trailing axis of size 2.
    """
    fn = "uv_derivatives"
    if not callable(uv_fn):
        raise TypeError(f"{fn}: uv_fn must be a callable mapping (..., 2) pixels to uv, got {type(uv_fn).__name__}")
    xy = _checks.as_array(fn, "xy", xy)
    _checks.check_floating(fn, "xy", xy)
    _checks.check_trailing(fn, "xy", xy, 2)
    xy = jnp.asarray(xy)
    ex = jnp.broadcast_to(jnp.asarray([1.0, 0.0], xy.dtype), xy.shape)
    ey = jnp.broadcast_to(jnp.asarray([0.0, 1.0], xy.dtype), xy.shape)
    _, dx = jax.jvp(uv_fn, (xy,), (ex,))
    _, dy = jax.jvp(uv_fn, (xy,), (ey,))
    return dx, dy


def uv_derivatives_quad(uv: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Screen-space uv derivatives from finite differences over 2 x 2 pixel quads, as a
    GPU computes ``dFdx``/``dFdy`` (coarse derivatives).

    Args:
      uv: (H, W, 2) per-pixel uv. Within each aligned quad (rows 2a, 2a+1; columns 2b,
        2b+1) every pixel gets ``duv_dx = uv[2a, 2b+1] - uv[2a, 2b]`` and
        ``duv_dy = uv[2a+1, 2b] - uv[2a, 2b]``. With an odd size the last row/column
        reuses the difference of its neighbour quad.
    Returns:
      ``(duv_dx, duv_dy)``, each (H, W, 2).
    Raises:
      ValueError: not (H, W, 2) or smaller than 2 x 2; TypeError: non-floating uv.
    """
    fn = "uv_derivatives_quad"
    uv = _checks.as_array(fn, "uv", uv)
    _checks.check_floating(fn, "uv", uv)
    _checks.check_ndim(fn, "uv", uv, (3,), what="(H, W, 2)")
    _checks.check_trailing(fn, "uv", uv, 2)
    uv = jnp.asarray(uv)
    h, w = uv.shape[:2]
    if h < 2 or w < 2:
        raise ValueError(f"{fn}: uv must be at least 2 x 2 pixels, got shape {uv.shape}")
    return quad_differences(uv)
