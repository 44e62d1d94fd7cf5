"""Filtered taps of one texture plane: the flat-buffer :class:`Plane`, bilinear, cubic B-spline
and Catmull-Rom taps, border values (package-private; docs/references.md#texture-sampling,
docs/performance.md#gathers-convolutions-and-resize).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks
from jaxfx.texture.addressing import WRAPS, wrap_index

__all__ = [
    "Plane",
    "bspline_weights",
    "catmull_rom_weights",
    "filtered",
    "flat_texels",
    "border_value",
    "check_wrap",
]

_COORD_LIMIT = float(2**22)


def check_wrap(fn: str, wrap: str) -> None:
    """Raise unless ``wrap`` is one of :data:`~jaxfx.texture.WRAPS` (the message names ``fn``)."""
    _checks.check_choice(fn, "wrap", wrap, WRAPS)


class Plane:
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


def _bilinear(plane: Plane, x, y):
    """Bilinear at index coordinates (x along columns, y along rows)."""
    ix, ax = _floor_frac(x)
    iy, ay = _floor_frac(y)
    one = jnp.asarray(1.0, x.dtype)
    acc = plane.tap(iy, ix, (one - ax) * (one - ay))
    acc = acc + plane.tap(iy, ix + 1, ax * (one - ay))
    acc = acc + plane.tap(iy + 1, ix, (one - ax) * ay)
    return acc + plane.tap(iy + 1, ix + 1, ax * ay)


def bspline_weights(f):
    f2, f3 = f * f, f * f * f
    w0 = (1.0 - f) ** 3 / 6.0
    w1 = (3.0 * f3 - 6.0 * f2 + 4.0) / 6.0
    w2 = (-3.0 * f3 + 3.0 * f2 + 3.0 * f + 1.0) / 6.0
    w3 = f3 / 6.0
    return w0, w1, w2, w3


def catmull_rom_weights(f):
    w0 = f * (-0.5 + f * (1.0 - 0.5 * f))
    w1 = 1.0 + f * f * (-2.5 + 1.5 * f)
    w2 = f * (0.5 + f * (2.0 - 1.5 * f))
    w3 = f * f * (-0.5 + 0.5 * f)
    return w0, w1, w2, w3


def _bspline(plane: Plane, x, y):
    """Cubic B-spline as 4 bilinear taps (GPU Gems 2, ch. 20): per axis
    ``g0 = w0 + w1`` at ``i - 1 + w1/g0`` and ``g1 = w2 + w3`` at ``i + 1 + w3/g1``."""

    def axis(c):
        i = jnp.floor(c)
        w0, w1, w2, w3 = bspline_weights(c - i)
        g0, g1 = w0 + w1, w2 + w3  # both >= 1/6, never zero
        return (g0, i - 1.0 + w1 / g0), (g1, i + 1.0 + w3 / g1)

    acc = None
    for gy, cy in axis(y):
        for gx, cx in axis(x):
            term = _bilinear(plane, cx, cy) * ((gx * gy)[..., None] if plane.channels else gx * gy)
            acc = term if acc is None else acc + term
    return acc


def _catmull_rom(plane: Plane, x, y):
    """Catmull-Rom with 4 x 4 direct taps (on a CPU a tap costs a gather whether or not
    it is merged into a bilinear fetch, and the 9-fetch GPU form costs 36 gathers)."""
    ix, fx = _floor_frac(x)
    iy, fy = _floor_frac(y)
    wx, wy = catmull_rom_weights(fx), catmull_rom_weights(fy)
    acc = None
    for a, wya in enumerate(wy):
        for b, wxb in enumerate(wx):
            term = plane.tap(iy + (a - 1), ix + (b - 1), wya * wxb)
            acc = term if acc is None else acc + term
    return acc


def filtered(plane: Plane, u, v, filter: str, dtype):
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


def flat_texels(texture):
    h, w = texture.shape[:2]
    return texture.reshape((h * w,) + texture.shape[2:])


def border_value(fn: str, border: Any, texture: jax.Array, dtype: Any) -> jax.Array:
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
