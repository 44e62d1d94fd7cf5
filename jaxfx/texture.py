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
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks
from jaxfx._numerics import compute_dtype, safe_divide_wide

__all__ = [
    "WRAPS",
    "FILTERS",
    "MIP_FILTERS",
    "uv_grid",
    "wrap_index",
    "fetch",
    "sample",
    "mip_pyramid",
    "mip_levels",
    "sample_mip",
    "lod_from_derivatives",
    "uv_derivatives",
    "uv_derivatives_quad",
    "resize",
]

WRAPS = ("repeat", "mirror", "clamp", "border")
FILTERS = ("nearest", "linear", "bspline", "catmull_rom")
MIP_FILTERS = ("linear_mipmap_nearest", "trilinear")
_COORD_LIMIT = float(2**22)


def uv_grid(height: int, width: int, *, dtype: Any = jnp.float32) -> jax.Array:
    """uv of every pixel centre: ``((j + 0.5)/W, (i + 0.5)/H)``.

    Args:
      height, width: image size in pixels, integers >= 1.
      dtype: a floating dtype (half precision is computed in float32, then rounded).
    Returns:
      (H, W, 2) uv in ``dtype``.
    Raises:
      TypeError, ValueError: sizes not integers >= 1, or a non-floating dtype.
    """
    height = _checks.check_size("uv_grid", "height", height)
    width = _checks.check_size("uv_grid", "width", width)
    dtype = _checks.check_dtype("uv_grid", dtype)
    cd = compute_dtype(dtype)
    u = (jnp.arange(width, dtype=cd) + 0.5) / width
    v = (jnp.arange(height, dtype=cd) + 0.5) / height
    return jnp.stack(jnp.broadcast_arrays(u[None, :], v[:, None]), axis=-1).astype(dtype)


def wrap_index(i: jax.Array, n: Any, *, wrap: str) -> tuple[jax.Array, jax.Array]:
    """Wrap integer texel indices ``i`` into ``[0, n)``; returns ``(index, inside)``.

    ``n`` is the axis size (a Python int, or an integer array broadcastable with ``i``).
    ``inside`` is False only for ``wrap="border"`` taps outside ``[0, n-1]``, which take the
    border value. Modes (docs/references.md#texture-sampling): ``repeat`` ``i mod n``; ``mirror`` (MIRRORED_REPEAT)
    ``(n-1) - mirror((i mod 2n) - n)`` with ``mirror(k) = k if k >= 0 else -(1+k)``;
    ``clamp`` (CLAMP_TO_EDGE) ``clip(i, 0, n-1)``; ``border`` (CLAMP_TO_BORDER).

    Args:
      i: integer array of indices (any shape).
      n: axis size >= 1 (a traced ``n`` below 1 is treated as 1).
      wrap: one of :data:`WRAPS`.
    Returns:
      ``(index, inside)``: ``i``'s shape, index in ``[0, n)``, inside bool.
    Raises:
      ValueError: a concrete ``n`` < 1 (an empty axis has no index to return), unknown wrap.
      TypeError: non-integer ``i`` or ``n``.
    """
    fn = "wrap_index"
    _checks.check_choice(fn, "wrap", wrap, WRAPS)
    i = jnp.asarray(_checks.as_array(fn, "i", i))
    if not jnp.issubdtype(i.dtype, jnp.integer):
        raise TypeError(f"{fn}: i must be an integer array, got {i.dtype}")
    n_arr = _checks.as_array(fn, "n", n)
    if not jnp.issubdtype(jnp.result_type(n_arr), jnp.integer):
        raise TypeError(f"{fn}: n must be an integer size, got {jnp.result_type(n_arr)}")
    if not isinstance(n_arr, jax.core.Tracer) and np.any(np.asarray(n_arr) < 1):
        raise ValueError(f"{fn}: n must be >= 1, got {np.asarray(n_arr).tolist()}")
    n = jnp.maximum(jnp.asarray(n_arr, i.dtype), 1)
    if wrap == "repeat":
        return jnp.mod(i, n), jnp.ones(i.shape, bool)
    if wrap == "mirror":
        m = jnp.mod(i, 2 * n) - n
        m = jnp.where(m >= 0, m, -(1 + m))
        return (n - 1) - m, jnp.ones(i.shape, bool)
    inside = (i >= 0) & (i <= n - 1)
    return jnp.clip(i, 0, n - 1), (inside if wrap == "border" else jnp.ones(i.shape, bool))


# ---------------------------------------------------------------------------- validation


def _check_wrap(fn: str, wrap: str) -> None:
    _checks.check_choice(fn, "wrap", wrap, WRAPS)


# ---------------------------------------------------------------------------- taps


class _Plane:
    """A texture (or one mip level inside a flat atlas) addressed by (row, col) taps.

    ``flat`` is (N,) or (N, C); the level starts at ``offset`` with size ``h`` x ``w``
    (Python ints for a single texture, per-sample int arrays for a mip atlas).
    """

    def __init__(self, flat, h, w, offset, wrap, border):
        self.flat, self.h, self.w, self.offset = flat, h, w, offset
        self.wrap, self.border = wrap, border
        self.channels = flat.ndim == 2

    def tap(self, iy, ix, weight):
        """weight * texel(iy, ix), wrapped; border taps give weight * border."""
        iy, in_y = wrap_index(iy, self.h, wrap=self.wrap)
        ix, in_x = wrap_index(ix, self.w, wrap=self.wrap)
        v = self.flat.at[self.offset + iy * self.w + ix].get(mode="promise_in_bounds")
        if self.wrap == "border":
            inside = in_y & in_x
            v = jnp.where(inside[..., None] if self.channels else inside, v, self.border)
        return (weight[..., None] if self.channels else weight) * v


def _scaled(s, n, dtype, wrap="clamp"):
    """``s n`` (texel units, in the input's precision, as a GPU computes it); non-finite -> 0
    with a flag. ``repeat``/``mirror`` then reduce it modulo their period (``n``, ``2n``) with
    ``fmod``, which is exact, so the texel and its fraction are those of ``s n`` for every
    finite ``s``; the others clip to +-2^22 texels, far past where the answer changes."""
    finite = jnp.isfinite(s)
    s = jnp.where(finite, s, 0.0).astype(dtype)
    x = s * jnp.asarray(n, dtype)
    if wrap in ("repeat", "mirror"):
        # |s| >= 2^(mantissa + 1) is an even integer: s n is a whole number of periods (and
        # s n itself may overflow), so it reads texel coordinate 0
        whole = jnp.abs(s) >= float(2 ** (jnp.finfo(dtype).nmant + 1))
        x = jnp.fmod(jnp.where(whole, 0.0, x), jnp.asarray(n if wrap == "repeat" else 2 * n, dtype))
    return jnp.clip(x, -_COORD_LIMIT, _COORD_LIMIT), finite


def _floor_frac(x):
    i0 = jnp.floor(x)
    return i0.astype(jnp.int32), x - i0


def _bilinear(plane: _Plane, x, y):
    """Bilinear at index coordinates (x along columns, y along rows)."""
    ix, ax = _floor_frac(x)
    iy, ay = _floor_frac(y)
    one = jnp.asarray(1.0, x.dtype)
    acc = plane.tap(iy, ix, (one - ax) * (one - ay))
    acc = acc + plane.tap(iy, ix + 1, ax * (one - ay))
    acc = acc + plane.tap(iy + 1, ix, (one - ax) * ay)
    return acc + plane.tap(iy + 1, ix + 1, ax * ay)


def _bspline_weights(f):
    f2, f3 = f * f, f * f * f
    w0 = (1.0 - f) ** 3 / 6.0
    w1 = (3.0 * f3 - 6.0 * f2 + 4.0) / 6.0
    w2 = (-3.0 * f3 + 3.0 * f2 + 3.0 * f + 1.0) / 6.0
    w3 = f3 / 6.0
    return w0, w1, w2, w3


def _catmull_rom_weights(f):
    w0 = f * (-0.5 + f * (1.0 - 0.5 * f))
    w1 = 1.0 + f * f * (-2.5 + 1.5 * f)
    w2 = f * (0.5 + f * (2.0 - 1.5 * f))
    w3 = f * f * (-0.5 + 0.5 * f)
    return w0, w1, w2, w3


def _bspline(plane: _Plane, x, y):
    """Cubic B-spline as 4 bilinear taps (GPU Gems 2, ch. 20): per axis
    ``g0 = w0 + w1`` at ``i - 1 + w1/g0`` and ``g1 = w2 + w3`` at ``i + 1 + w3/g1``."""

    def axis(c):
        i = jnp.floor(c)
        w0, w1, w2, w3 = _bspline_weights(c - i)
        g0, g1 = w0 + w1, w2 + w3  # both >= 1/6, never zero
        return (g0, i - 1.0 + w1 / g0), (g1, i + 1.0 + w3 / g1)

    acc = None
    for gy, cy in axis(y):
        for gx, cx in axis(x):
            term = _bilinear(plane, cx, cy) * ((gx * gy)[..., None] if plane.channels else gx * gy)
            acc = term if acc is None else acc + term
    return acc


def _catmull_rom(plane: _Plane, x, y):
    """Catmull-Rom with 4 x 4 direct taps (on a CPU a tap costs a gather whether or not
    it is merged into a bilinear fetch, and the 9-fetch GPU form costs 36 gathers)."""
    ix, fx = _floor_frac(x)
    iy, fy = _floor_frac(y)
    wx, wy = _catmull_rom_weights(fx), _catmull_rom_weights(fy)
    acc = None
    for a, wya in enumerate(wy):
        for b, wxb in enumerate(wx):
            term = plane.tap(iy + (a - 1), ix + (b - 1), wya * wxb)
            acc = term if acc is None else acc + term
    return acc


def _filtered(plane: _Plane, u, v, filter: str, dtype):
    x, fin_x = _scaled(u, plane.w, dtype, plane.wrap)
    y, fin_y = _scaled(v, plane.h, dtype, plane.wrap)
    if filter == "nearest":  # texel floor(u W), exactly
        out = plane.tap(jnp.floor(y).astype(jnp.int32), jnp.floor(x).astype(jnp.int32), jnp.ones(x.shape, dtype))
    else:
        x, y = x - 0.5, y - 0.5  # index coordinates
    if filter == "linear":
        out = _bilinear(plane, x, y)
    elif filter == "bspline":
        out = _bspline(plane, x, y)
    elif filter == "catmull_rom":
        out = _catmull_rom(plane, x, y)
    finite = fin_x & fin_y
    return jnp.where(finite[..., None] if plane.channels else finite, out, plane.border)


def _flat(texture):
    h, w = texture.shape[:2]
    return texture.reshape((h * w,) + texture.shape[2:])


def _border(fn: str, border: Any, texture: jax.Array, dtype: Any) -> jax.Array:
    """The border value as an array of ``dtype``: a real scalar, or (C,) for (H, W, C)."""
    channels = texture.shape[2:]
    if isinstance(border, (str, bytes, bool)) or border is None:
        raise TypeError(f"{fn}: border must be a real scalar or {channels or '()'} values, got {border!r}")
    b = _checks.as_array(fn, "border", border)
    if jnp.issubdtype(jnp.result_type(b), jnp.complexfloating):
        raise TypeError(f"{fn}: border must be real, got {jnp.result_type(b)}")
    if np.shape(b) not in ((), channels):
        want = "a scalar" if not channels else f"a scalar or shape {channels}"
        raise ValueError(f"{fn}: border must be {want} for a texture of shape {texture.shape}, got shape {np.shape(b)}")
    return jnp.asarray(b).astype(dtype)


# ---------------------------------------------------------------------------- public sampling


def fetch(texture: jax.Array, ij: jax.Array, *, wrap: str = "clamp", border: Any = 0.0) -> jax.Array:
    """Integer texel fetch (GL ``texelFetch`` with a wrap mode).

    Args:
      texture: (H, W) or (H, W, C) float.
      ij: (..., 2) integer ``(row, column)`` indices.
      wrap: how out-of-range indices are mapped (see module docstring).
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
    _check_wrap(fn, wrap)
    h, w = texture.shape[:2]
    plane = _Plane(_flat(texture), h, w, 0, wrap, _border(fn, border, texture, texture.dtype))
    ij = ij.astype(jnp.int32)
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
    _check_wrap(fn, wrap)
    h, w = texture.shape[:2]
    cd = compute_dtype(texture.dtype)
    plane = _Plane(_flat(texture).astype(cd), h, w, 0, wrap, _border(fn, border, texture, cd))
    return _filtered(plane, uv[..., 0], uv[..., 1], filter, cd).astype(texture.dtype)


# ---------------------------------------------------------------------------- mipmaps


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
        shape = x.shape[:axis] + (n_out, 2) + x.shape[axis + 1 :]
        return jnp.mean(x.reshape(shape), axis=axis + 1)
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

    Levels live in one flat buffer, so each sample costs 4 (or 8) gathers however many
    levels there are.
    """
    fn = "sample_mip"
    levels = _check_pyramid(fn, pyramid)
    uv = _checks.check_uv(fn, uv)
    lod = _checks.as_array(fn, "lod", lod)
    _checks.check_floating(fn, "lod", lod)
    _checks.check_choice(fn, "filter", filter, MIP_FILTERS)
    _check_wrap(fn, wrap)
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
    flat = jnp.concatenate([_flat(t).astype(dtype) for t in levels], axis=0)
    sizes = np.array([t.shape[:2] for t in levels], dtype=np.int32)
    offsets = np.concatenate([[0], np.cumsum(sizes[:, 0] * sizes[:, 1])[:-1]]).astype(np.int32)
    hs, ws, offs = jnp.asarray(sizes[:, 0]), jnp.asarray(sizes[:, 1]), jnp.asarray(offsets)
    lam = jnp.clip(jnp.where(jnp.isnan(lod), 0.0, lod), 0.0, float(n - 1))
    bvalue = _border(fn, border, levels[0], dtype)

    def at_level(l):
        plane = _Plane(flat, hs[l], ws[l], offs[l], wrap, bvalue)
        return _filtered(plane, uv[..., 0], uv[..., 1], "linear", dtype)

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
    size = jnp.asarray([w, h], dtype).reshape((1,) * (duv_dx.ndim - 1) + (2,))
    dx, dy = duv_dx.astype(dtype), duv_dy.astype(dtype)
    # rho = m * max(|dx / m * size|, |dy / m * size|) with m the largest |component|: no
    # square overflows, and log2 rho = log2 m + log2 (the rest)
    m = jnp.maximum(jnp.max(jnp.abs(dx), axis=-1), jnp.max(jnp.abs(dy), axis=-1))
    tiny = jnp.asarray(jnp.finfo(dtype).tiny, dtype)
    ok = m >= tiny
    m_safe = jnp.where(ok, m, jnp.ones((), dtype))[..., None]
    a = jnp.sum(jnp.square(safe_divide_wide(dx, m_safe) * size), axis=-1)
    b = jnp.sum(jnp.square(safe_divide_wide(dy, m_safe) * size), axis=-1)
    rest = jnp.maximum(jnp.maximum(a, b), tiny)
    lod = jnp.where(ok, jnp.log2(m_safe[..., 0]) + 0.5 * jnp.log2(rest), 0.5 * jnp.log2(tiny))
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
    cols = np.arange(w)
    left = np.minimum(cols - cols % 2, w - 2)
    rows = np.arange(h)
    top = np.minimum(rows - rows % 2, h - 2)
    ddx = uv[:, left + 1] - uv[:, left]
    ddy = uv[top + 1] - uv[top]
    return ddx[top], ddy[:, left]


# ---------------------------------------------------------------------------- resize


_NUMPY_PAD = {"repeat": "wrap", "mirror": "symmetric", "clamp": "edge"}


def _axis_taps(n_in: int, n_out: int, filter: str) -> tuple[np.ndarray, list[np.ndarray]]:
    """Static taps of a 1D resampling at the output pixel centres (index coordinate
    ``(k + 0.5) N / n - 0.5``): the first tap's input index (n_out,) and one weight
    array (n_out,) per tap, for ``filter``."""
    coord = (np.arange(n_out) + 0.5) * n_in / n_out - 0.5
    if filter == "nearest":
        return np.floor(coord + 0.5).astype(np.int64), [np.ones(n_out)]
    i0 = np.floor(coord).astype(np.int64)
    f = coord - i0
    if filter == "linear":
        return i0, [1.0 - f, f]
    wfn = _bspline_weights if filter == "bspline" else _catmull_rom_weights
    return i0 - 1, [np.asarray(wk) for wk in wfn(f)]


def _resize_axis(x: jax.Array, axis: int, n_out: int, filter: str, wrap: str) -> jax.Array:
    """Resample ``x`` along ``axis`` to ``n_out`` pixels with static taps and weights.

    When ``n_out / n_in = a / b`` with a small period ``a`` (2x up, 2x down, 3/2, ...),
    output phase ``p`` (outputs ``p, p + a, ...``) has constant weights and its taps are
    strided slices of the wrap-padded input; the phases are interleaved by a reshape.
    This avoids a gather across the axis, which is much slower
    (docs/performance.md#gathers-convolutions-and-resize).
    Other ratios gather whole rows/columns with static indices.
    """
    n_in = x.shape[axis]
    dtype = x.dtype
    first, weights = _axis_taps(n_in, n_out, filter)
    ntap = len(weights)
    g = math.gcd(n_in, n_out)
    a, b = n_out // g, n_in // g
    if a > 8:
        acc = None
        for t, wgt in enumerate(weights):
            i, _ = wrap_index(jnp.asarray(first + t, jnp.int32), n_in, wrap=wrap)
            shape = [1] * x.ndim
            shape[axis] = n_out
            term = jnp.take(x, i, axis=axis) * jnp.asarray(wgt.reshape(shape), dtype)
            acc = term if acc is None else acc + term
        return acc
    m = -(-n_out // a)  # outputs per phase (after padding n_out up to m * a)
    lo = max(0, -int(first.min()))
    need = [int(first[p]) + (m - 1) * b + ntap for p in range(a) if p < n_out]
    hi = max(0, max(need) - n_in)
    pad = [(0, 0)] * x.ndim
    pad[axis] = (lo, hi)
    xp = jnp.pad(x, pad, mode=_NUMPY_PAD[wrap])
    phases = []
    for p in range(a):
        start = int(first[p]) + lo if p < n_out else lo
        acc = None
        for t in range(ntap):
            wgt = float(weights[t][p]) if p < n_out else 0.0
            s = jax.lax.slice_in_dim(xp, start + t, start + t + (m - 1) * b + 1, stride=b, axis=axis)
            term = s * jnp.asarray(wgt, dtype)
            acc = term if acc is None else acc + term
        phases.append(acc)
    out = jnp.stack(phases, axis=axis + 1)
    out = out.reshape(x.shape[:axis] + (m * a,) + x.shape[axis + 1 :])
    return jax.lax.slice_in_dim(out, 0, n_out, axis=axis)


def resize(image: jax.Array, shape: Sequence[int], *, filter: str = "linear", wrap: str = "clamp") -> jax.Array:
    """Resample ``image`` (H, W) or (H, W, C) to ``shape = (H2, W2)`` with ``filter``.

    Output pixel ``(i, j)`` is ``sample(image, uv)`` at its own centre
    ``uv = ((j + 0.5)/W2, (i + 0.5)/H2)`` (the docs/design.md#conventions convention, as
    ``jax.image.resize`` with ``antialias=False``), computed separably with static taps,
    which is much faster than a gather. No antialiasing: for large reductions build a
    :func:`mip_pyramid` instead. ``wrap`` is ``clamp`` by default (``border`` is not
    offered here: use :func:`sample` for that).

    Args:
      image: (H, W) or (H, W, C) floating image.
      shape: output ``(H2, W2)``, integers >= 1.
      filter: one of :data:`FILTERS`; wrap: ``clamp``, ``repeat`` or ``mirror``.
    Returns:
      (H2, W2) or (H2, W2, C) in the image's dtype (half precision computed in float32).
    Raises:
      ValueError, TypeError: a bad image, shape, filter or wrap.
    """
    fn = "resize"
    image = _checks.check_image(fn, image)
    try:
        dims = tuple(shape)
    except TypeError:
        raise TypeError(f"{fn}: shape must be (H, W), got {shape!r}") from None
    if len(dims) != 2:
        raise ValueError(f"{fn}: shape must be (H, W), got {dims!r}")
    h2 = _checks.check_size(fn, "shape[0]", dims[0])
    w2 = _checks.check_size(fn, "shape[1]", dims[1])
    _checks.check_choice(fn, "filter", filter, FILTERS)
    _checks.check_choice(fn, "wrap", wrap, ("repeat", "mirror", "clamp"))
    # columns first: the interleave along W is the dearer one, do it on fewer rows when
    # upsampling (rows last: interleaving whole rows is a cheap copy)
    out_dtype = image.dtype
    image = image.astype(compute_dtype(out_dtype))
    if h2 >= image.shape[0]:
        out = _resize_axis(_resize_axis(image, 1, w2, filter, wrap), 0, h2, filter, wrap)
    else:
        out = _resize_axis(_resize_axis(image, 0, h2, filter, wrap), 1, w2, filter, wrap)
    return out.astype(out_dtype)
