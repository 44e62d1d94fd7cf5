"""Filtered taps of one texture plane: the flat-buffer :class:`Plane`, bilinear, cubic B-spline
and Catmull-Rom taps, border values (package-private; docs/references.md#texture-sampling,
docs/performance.md#gathers-convolutions-and-resize).
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.custom_derivatives import SymbolicZero

from jaxfx import _checks, _numerics
from jaxfx.texture.addressing import WRAPS, wrap_index

__all__ = [
    "Plane",
    "Padded",
    "padded_texture",
    "padded_level",
    "padded_atlas",
    "floor_frac",
    "lod_planes",
    "COORD_LIMIT",
    "RING",
    "bspline_weights",
    "catmull_rom_weights",
    "coordinates",
    "filtered",
    "filtered_at",
    "flat_texels",
    "border_value",
    "check_wrap",
]

COORD_LIMIT = float(2**22)


def check_wrap(fn: str, wrap: str) -> None:
    """Raise unless ``wrap`` is one of :data:`~jaxfx.texture.WRAPS` (the message names ``fn``)."""
    _checks.check_choice(fn, "wrap", wrap, WRAPS)


def _mod_small(i, n):
    """``i mod n`` (in ``[0, n)``) for int32 ``|i| < 2^24`` and per-sample sizes ``n >= 1``,
    without an integer division: XLA:CPU has no vector integer divide, so ``jnp.mod`` by a
    traced ``n`` runs one scalar division per element (~10x the cost of this form,
    docs/performance.md#texture-sampling). The float quotient of such integers is within one
    of the true floor, and one correction each way makes the result exact."""
    q = jnp.floor(i.astype(jnp.float32) / n.astype(jnp.float32)).astype(jnp.int32)
    r = i - q * n
    r = jnp.where(r < 0, r + n, r)
    return jnp.where(r >= n, r - n, r)


def _wrap_small(i, n, wrap):
    """:func:`~jaxfx.texture.wrap_index` for a traced size ``n`` and ``|i| < 2^24`` (every tap
    of a sample: coordinates are clipped to +-2^22 texels), the same indices exactly."""
    if wrap == "repeat":
        return _mod_small(i, n), None
    if wrap == "mirror":
        m = _mod_small(i, 2 * n) - n
        return (n - 1) - jnp.where(m >= 0, m, -(1 + m)), None
    inside = (i >= 0) & (i <= n - 1)
    return jnp.clip(i, 0, n - 1), (inside if wrap == "border" else None)


class Plane:
    """A texture (or one mip level inside a flat atlas) addressed by (row, col) taps.

    ``flat`` is (N,) or (N, C); the level starts at ``offset`` with size ``h`` x ``w``
    (Python ints for a single texture, per-sample int arrays for a mip atlas). ``pow2``:
    every size ``h``, ``w`` can take is a power of two (static; lets the atlas reduce
    coordinates without a per-element ``fmod``).
    """

    def __init__(self, flat, h, w, offset, wrap, border, pow2=False):
        self.flat, self.h, self.w, self.offset = flat, h, w, offset
        self.wrap, self.border, self.pow2 = wrap, border, pow2
        self.channels = flat.ndim == 2
        self.traced = not isinstance(h, int)

    def tap(self, iy, ix, weight):
        """weight * texel(iy, ix), wrapped; border taps give weight * border."""
        return (weight[..., None] if self.channels else weight) * self.texel(iy, ix)

    def texel(self, iy, ix):
        """texel(iy, ix), wrapped; border taps give the border value."""
        if self.traced:  # taps of a sample: |index| <= 2^22 + 3
            iy, in_y = _wrap_small(iy, self.h, self.wrap)
            ix, in_x = _wrap_small(ix, self.w, self.wrap)
        else:
            iy, in_y = wrap_index(iy, self.h, wrap=self.wrap)
            ix, in_x = wrap_index(ix, self.w, wrap=self.wrap)
        v = self.flat.at[self.offset + iy * self.w + ix].get(mode="promise_in_bounds")
        if self.wrap == "border":
            inside = in_y & in_x
            v = jnp.where(inside[..., None] if self.channels else inside, v, self.border)
        return v


def _fmod(x, period, pow2):
    """``fmod(x, period)`` exactly. A power-of-two period (``pow2``, static) divides exactly, so
    ``x - period trunc(x / period)`` is exact (the difference is a multiple of ``x``'s ulp below
    ``|x|``); it vectorises, while ``fmod`` is one libm call per element on XLA:CPU (~40 ns
    each by a per-element period, docs/performance.md#texture-sampling). A Python-int period
    (one texture) takes :func:`_fmod_int`, the same values in integer arithmetic."""
    p = jnp.asarray(period, x.dtype)
    if pow2 and not isinstance(period, int):
        return x - p * jnp.trunc(x / p)
    if isinstance(period, int) and x.dtype == jnp.float32 and 1 <= period <= _FMOD_INT_MAX:
        return _fmod_int(x, period)
    return jnp.fmod(x, p)


_FMOD_INT_MAX = 46340  # the largest period whose square minus one fits an int32


def _fmod_int(x, p: int):
    """``fmod(x, p)`` of float32 ``x`` by a Python int ``1 <= p <= 46340``, exactly (the
    same value and, but for the sign of a zero result and denormal ``x``, which XLA:CPU's
    arithmetic flushes to zero, the same bits), in vectorised integer arithmetic (an integer
    remainder by a constant is a multiply and shifts): the libm call took 5.5 ms per 2 M
    elements, and grey repeat sampling at 1080p is 1.2-1.4x faster
    (docs/performance.md#texture-sampling).

    ``|x| < 2^24``: ``x = i + f`` with ``i = trunc(x)`` and ``|f| < 1`` of ``x``'s sign, and
    ``trunc(x / p) = trunc(i / p)``, so ``fmod(x, p) = rem(i, p) + f``: a representable
    value, which the addition therefore gives exactly. ``|x| >= 2^24`` is an integer
    ``m 2^e`` (``m`` its 24-bit significand, ``e >= 1``): ``fmod = sign(x) rem(rem(m, p)
    rem(2^e, p), p)`` with ``rem(2^e, p)`` by squaring (``e < 2^7``). Non-finite ``x`` gives
    NaN, as ``fmod`` does. The derivative is 1, as ``fmod``'s."""
    big = float(2**24)
    small = jnp.abs(x) < big
    xs = jnp.where(small, x, 0.0)
    whole = jnp.trunc(xs)
    r_small = lax.rem(whole.astype(jnp.int32), jnp.int32(p)).astype(jnp.float32) + (xs - whole)
    bits = lax.bitcast_convert_type(x, jnp.int32)
    e = ((bits >> 23) & 0xFF) - 150  # x = +-m 2^e, m = the significand with its leading 1
    m = (bits & 0x7FFFFF) | 0x800000
    pw = jnp.ones_like(e)  # rem(2^e, p), by squaring: 2^(2^k) mod p for the bits k of e
    sq = 2 % p
    for k in range(7):
        pw = jnp.where(((e >> k) & 1) == 1, lax.rem(pw * jnp.int32(sq), jnp.int32(p)), pw)
        sq = sq * sq % p
    r_big = lax.rem(lax.rem(m, jnp.int32(p)) * pw, jnp.int32(p)).astype(jnp.float32)
    r_big = jnp.where(x < 0, -r_big, r_big) + (x - lax.stop_gradient(x))
    out = jnp.where(small, r_small, r_big)
    return jnp.where(jnp.isfinite(x), out, jnp.nan)


RING = 2  # texels of wrap-mode ring around every padded level


def _np_wrap(i, n, wrap):
    """:func:`~jaxfx.texture.wrap_index`'s formulas in numpy (static ring indices, also under jit)."""
    if wrap == "repeat":
        return np.mod(i, n), np.ones(i.shape, bool)
    if wrap == "mirror":
        m = np.mod(i, 2 * n) - n
        return (n - 1) - np.where(m >= 0, m, -(1 + m)), np.ones(i.shape, bool)
    inside = (i >= 0) & (i <= n - 1)
    return np.clip(i, 0, n - 1), (inside if wrap == "border" else np.ones(i.shape, bool))


def padded_texture(texture, wrap, border):
    """:func:`padded_level` in a buffer of its own (:func:`jaxfx._numerics.materialize`): otherwise
    XLA:CPU fuses the padding into the gathers and recomputes it per gathered texel."""
    return _numerics.materialize(padded_level(texture, wrap, border))


def padded_level(texture, wrap, border):
    """``texture`` (h, w[, C]) with a ring of :data:`RING` texels on every side holding the
    texels :func:`~jaxfx.texture.wrap_index` maps those indices to (the border value for
    ``wrap="border"``): (h + 4, w + 4[, C]). A 2 x 2 block of taps is then one gather."""
    h, w = texture.shape[:2]
    if min(h, w) > RING:  # slices and concatenations (a static-index take is a gather on XLA:CPU)
        mode = {"repeat": "wrap", "mirror": "symmetric", "clamp": "edge", "border": "constant"}[wrap]
        pad = [(RING, RING), (RING, RING)] + [(0, 0)] * (texture.ndim - 2)
        if wrap != "border":
            return jnp.pad(texture, pad, mode=mode)
        out = jnp.pad(texture, pad)
        inside = np.zeros((h + 2 * RING, w + 2 * RING), bool)
        inside[RING:-RING, RING:-RING] = True
        inside = jnp.asarray(inside)
        return jnp.where(inside[..., None] if texture.ndim == 3 else inside, out, border)
    ry, in_y = _np_wrap(np.arange(-RING, h + RING), h, wrap)
    rx, in_x = _np_wrap(np.arange(-RING, w + RING), w, wrap)
    out = jnp.take(jnp.take(texture, jnp.asarray(ry), axis=0), jnp.asarray(rx), axis=1)
    if wrap == "border":
        inside = jnp.asarray(in_y[:, None] & in_x[None, :])
        out = jnp.where(inside[..., None] if texture.ndim == 3 else inside, out, border)
    return out


def padded_atlas(levels, wrap, border):
    """The levels (each (h, w[, C])) padded (:func:`padded_texture`) and stacked along the rows
    of one 2-D atlas, zero-filled to the widest level; returns ``(atlas, row0)`` with ``row0``
    (n,) int32 the first atlas row of each padded level."""
    width = max(t.shape[1] for t in levels) + 2 * RING
    blocks, row0, r = [], [], 0
    for t in levels:
        p = padded_level(t, wrap, border)
        fill = [(0, 0), (0, width - p.shape[1])] + [(0, 0)] * (p.ndim - 2)
        blocks.append(jnp.pad(p, fill))
        row0.append(r)
        r += p.shape[0]
    return _numerics.materialize(jnp.concatenate(blocks, axis=0)), np.asarray(row0, np.int32)


class Padded:
    """A texture, or one level of a :func:`padded_atlas`, padded with its wrap-mode ring:
    every bilinear 2 x 2 block of taps is one ``lax.gather`` of a (2, 2[, C]) slice, in place of
    4 (x C) scalar gathers (docs/performance.md#texture-sampling). Same taps and arithmetic
    as :class:`Plane`, so the same values bit for bit (``mirror`` reads a reflected pair
    reversed and puts its texels back in order).

    ``tex`` is the padded (rows, cols[, C]) array; the level has size ``h`` x ``w`` (Python
    ints, or per-sample int arrays) and starts at atlas row ``row0``. With per-sample sizes (a
    mip atlas, the pipeline's layers: ``traced``) the block's first row and column are written
    as two planes before they are stacked into the gather's (..., 2) index: fused into the
    stack, each of its two elements computed both chains with their per-sample level and wrap
    lookups (10 ms a level at 960x540; ``sample_mip`` 1.13-1.18x, the pipeline's texture pass
    1.09x faster apart). With Python-int sizes the chain is short and the extra planes cost
    more (0.83-0.95x), so they stay fused.
    """

    def __init__(self, tex, h, w, row0, wrap, border, pow2=False):
        self.tex, self.h, self.w, self.row0 = tex, h, w, row0
        self.wrap, self.border, self.pow2 = wrap, border, pow2
        self.channels = tex.ndim == 3
        self.traced = not isinstance(h, int)

    def _mod(self, i, n):
        return _mod_small(i, n) if self.traced else jnp.mod(i, n)

    def _start(self, i, n):
        """First padded index of the tap pair ``(i, i + 1)`` along an axis of size ``n``, and
        whether the pair is stored reversed (``mirror``'s reflected periods; else None)."""
        if self.wrap == "repeat":
            return self._mod(i, n), None
        if self.wrap == "mirror":
            m = self._mod(i, 2 * n)
            hi = m >= n  # reflected: texels 2n-1-m and 2n-2-m, stored in the other order
            return jnp.where(hi, 2 * n - 2 - m, m), hi
        return jnp.clip(i, -RING, n), None  # clamp / border: the ring repeats the edge / border

    def _gather(self, sy, sx, size):
        rows, cols = self.row0 + RING + sy, RING + sx
        if self.traced:  # the index chain has per-sample lookups: computed once, not per element
            rows, cols = _numerics.materialize((rows, cols))
        idx = jnp.stack([rows, cols], axis=-1)
        nb = idx.ndim - 1
        c = self.tex.shape[2:]
        dn = lax.GatherDimensionNumbers(
            offset_dims=tuple(range(nb, nb + 2 + len(c))), collapsed_slice_dims=(), start_index_map=(0, 1)
        )
        return lax.gather(self.tex, idx, dn, slice_sizes=(size, size) + c, mode="promise_in_bounds")

    def block(self, iy, ix, w00, w01, w10, w11):
        """``w00 t(iy, ix) + w01 t(iy, ix + 1) + w10 t(iy + 1, ix) + w11 t(iy + 1, ix + 1)``, wrapped."""
        sy, fy = self._start(iy, self.h)
        sx, fx = self._start(ix, self.w)
        b = self._gather(sy, sx, 2)
        v = [[b[..., a, c, :] if self.channels else b[..., a, c] for c in range(2)] for a in range(2)]

        def flip(f, p, q):
            if f is None:
                return p, q
            f = f[..., None] if self.channels else f
            return jnp.where(f, q, p), jnp.where(f, p, q)

        v[0][0], v[1][0] = flip(fy, v[0][0], v[1][0])
        v[0][1], v[1][1] = flip(fy, v[0][1], v[1][1])
        v[0][0], v[0][1] = flip(fx, v[0][0], v[0][1])
        v[1][0], v[1][1] = flip(fx, v[1][0], v[1][1])
        e = (lambda w: w[..., None]) if self.channels else (lambda w: w)
        acc = e(w00) * v[0][0]
        acc = acc + e(w01) * v[0][1]
        acc = acc + e(w10) * v[1][0]
        return acc + e(w11) * v[1][1]

    def tap(self, iy, ix, weight):
        """weight * texel(iy, ix), wrapped (one texel: the nearest filter)."""

        def one(i, n):
            if self.wrap == "repeat":
                return self._mod(i, n)
            if self.wrap == "mirror":
                m = self._mod(i, 2 * n)
                return jnp.where(m >= n, 2 * n - 1 - m, m)
            return jnp.clip(i, -RING, n + RING - 1)

        b = self._gather(one(iy, self.h), one(ix, self.w), 1)
        v = b[..., 0, 0, :] if self.channels else b[..., 0, 0]
        return (weight[..., None] if self.channels else weight) * v


def _scaled(s, n, dtype, wrap="clamp", pow2=False):
    """``s n`` (texel units, in the input's precision, as a GPU computes it); non-finite -> 0
    with a flag. ``repeat``/``mirror`` then reduce it modulo their period (``n``, ``2n``) with
    ``fmod``, which is exact, so the texel and its fraction are those of ``s n`` for every
    finite ``s``; the others clip to +-2^22 texels, far past where the answer changes.
    ``pow2``: every ``n`` is a power of two (see :func:`_fmod`)."""
    finite = jnp.isfinite(s)
    s = jnp.where(finite, s, 0.0).astype(dtype)
    x = s * jnp.asarray(n, dtype)
    if wrap in ("repeat", "mirror"):
        # |s| >= 2^(mantissa + 1) is an even integer: s n is a whole number of periods (and
        # s n itself may overflow), so it reads texel coordinate 0
        whole = jnp.abs(s) >= float(2 ** (jnp.finfo(dtype).nmant + 1))
        period = n if wrap == "repeat" else 2 * n
        x = _fmod(jnp.where(whole, 0.0, x), period, pow2)
        if isinstance(period, int):  # written once: fused, _fmod_int ran again per tap (0.7x)
            x = _numerics.materialize(x)
    return _numerics.clamp(x, -COORD_LIMIT, COORD_LIMIT), finite


def floor_frac(x):
    i0 = jnp.floor(x)
    return i0.astype(jnp.int32), x - i0


def _bilinear(plane: Plane, x, y):
    """Bilinear at index coordinates (x along columns, y along rows)."""
    if isinstance(plane, Padded):
        ix, ax = floor_frac(x)
        iy, ay = floor_frac(y)
        one = jnp.asarray(1.0, x.dtype)
        return plane.block(iy, ix, (one - ax) * (one - ay), ax * (one - ay), (one - ax) * ay, ax * ay)
    if plane.traced:
        return _weighed(*_texels(plane, x, y), plane.channels)
    return _bilinear_taps((plane.h, plane.w, plane.offset, plane.wrap, plane.pow2), plane.flat, plane.border, x, y)


def _texels(plane: Plane, x, y):
    """The four texels of the bilinear footprint at ``(x, y)``, and the fractions."""
    ix, ax = floor_frac(x)
    iy, ay = floor_frac(y)
    return tuple(plane.texel(iy + a, ix + b) for a in (0, 1) for b in (0, 1)), ax, ay


def _weighed(t, ax, ay, channels):
    """``t`` (the four texels of :func:`_texels`) weighed by the bilinear weights."""
    one = jnp.asarray(1.0, ax.dtype)
    e = (lambda w: w[..., None]) if channels else (lambda w: w)
    acc = e((one - ax) * (one - ay)) * t[0]
    acc = acc + e(ax * (one - ay)) * t[1]
    acc = acc + e((one - ax) * ay) * t[2]
    return acc + e(ax * ay) * t[3]


def _static_plane(static, flat, border):
    """The :class:`Plane` of ``flat`` with ``static`` ``(h, w, offset, wrap, pow2)``."""
    h, w, offset, wrap, pow2 = static
    return Plane(flat, h, w, offset, wrap, border, pow2)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _bilinear_taps(static, flat, border, x, y):
    """Bilinear taps of one texture (``static``: its Python-int size, offset, wrap, pow2);
    the same values as the taps of a :class:`Plane`, with a JVP that gathers the taps once."""
    plane = _static_plane(static, flat, border)
    return _weighed(*_texels(plane, x, y), plane.channels)


@functools.partial(_bilinear_taps.defjvp, symbolic_zeros=True)
def _bilinear_taps_jvp(static, primals, tangents):
    """The value and its tangent from one gather of the four taps, written once: left to
    XLA:CPU, the gathers were fused into the value's loop and again into each tangent's
    (``jax.jvp`` along uv of a 1080p sample 2.4x the time with ``wrap="border"``, 1.7x with
    ``clamp``; the SDF anti-aliasing takes two tangents). The texture's (and border's)
    tangent is the same weights on the taps of the tangent texture."""
    flat, border, x, y = primals
    dflat, dborder, dx, dy = tangents
    zero = lambda v: isinstance(v, SymbolicZero)  # noqa: E731
    plane = _static_plane(static, flat, border)
    t, ax, ay = _texels(plane, x, y)
    t = _numerics.materialize(t)
    if zero(dx) and zero(dy):
        out = _weighed(t, ax, ay, plane.channels)
        dout = jnp.zeros_like(out)
    else:
        dx = jnp.zeros_like(x) if zero(dx) else dx
        dy = jnp.zeros_like(y) if zero(dy) else dy
        out, dout = jax.jvp(lambda ax, ay: _weighed(t, ax, ay, plane.channels), (ax, ay), (dx, dy))
    if not (zero(dflat) and zero(dborder)):
        dflat = jnp.zeros_like(flat) if zero(dflat) else dflat
        dborder = jnp.zeros_like(border) if zero(dborder) else dborder
        dt, _, _ = _texels(_static_plane(static, dflat, dborder), x, y)
        dout = dout + _weighed(dt, ax, ay, plane.channels)
    return out, dout


def lod_planes(dx_u, dx_v, dy_u, dy_v, size_u, size_v):
    """:func:`~jaxfx.texture.lod_from_derivatives` on planes: the uv derivatives along x and
    y as four planes and the texture's width ``size_u`` and height ``size_v`` (arrays of the
    planes' dtype, scalars or per pixel)."""
    dtype = dx_u.dtype
    comps = (dx_u, dx_v, dy_u, dy_v)
    # rho = m * max(|dx / m * size|, |dy / m * size|) with m the largest |component|: no
    # square overflows, and log2 rho = log2 m + log2 (the rest)
    m = jnp.maximum(
        jnp.maximum(jnp.abs(comps[0]), jnp.abs(comps[1])), jnp.maximum(jnp.abs(comps[2]), jnp.abs(comps[3]))
    )
    tiny = jnp.asarray(jnp.finfo(dtype).tiny, dtype)
    ok = m >= tiny
    m_safe = jnp.where(ok, m, jnp.ones((), dtype))
    a = jnp.square(_numerics.safe_divide_wide(comps[0], m_safe) * size_u)
    a = a + jnp.square(_numerics.safe_divide_wide(comps[1], m_safe) * size_v)
    b = jnp.square(_numerics.safe_divide_wide(comps[2], m_safe) * size_u)
    b = b + jnp.square(_numerics.safe_divide_wide(comps[3], m_safe) * size_v)
    rest = jnp.maximum(jnp.maximum(a, b), tiny)
    return jnp.where(ok, jnp.log2(m_safe) + 0.5 * jnp.log2(rest), 0.5 * jnp.log2(tiny))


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
    ix, fx = floor_frac(x)
    iy, fy = floor_frac(y)
    wx, wy = catmull_rom_weights(fx), catmull_rom_weights(fy)
    acc = None
    if isinstance(plane, Padded):  # four 2 x 2 blocks
        for a in (0, 2):
            for b in (0, 2):
                term = plane.block(
                    iy + (a - 1),
                    ix + (b - 1),
                    wy[a] * wx[b],
                    wy[a] * wx[b + 1],
                    wy[a + 1] * wx[b],
                    wy[a + 1] * wx[b + 1],
                )
                acc = term if acc is None else acc + term
        return acc
    for a, wya in enumerate(wy):
        for b, wxb in enumerate(wx):
            term = plane.tap(iy + (a - 1), ix + (b - 1), wya * wxb)
            acc = term if acc is None else acc + term
    return acc


def coordinates(plane: Plane, u, v, filter: str, dtype):
    """``(x, y, finite)``: the texel coordinates of ``u``, ``v`` on ``plane`` (:func:`_scaled`;
    index coordinates, i.e. minus 0.5, for every filter but ``nearest``) and whether both were
    finite. Planes of one size and wrap share them (:func:`filtered_at`)."""
    x, fin_x = _scaled(u, plane.w, dtype, plane.wrap, plane.pow2)
    y, fin_y = _scaled(v, plane.h, dtype, plane.wrap, plane.pow2)
    if filter != "nearest":
        x, y = x - 0.5, y - 0.5
    return x, y, fin_x & fin_y


def filtered_at(plane: Plane, x, y, finite, filter: str, dtype):
    """The filtered sample of ``plane`` at :func:`coordinates` ``(x, y, finite)``."""
    if filter == "nearest":  # texel floor(u W), exactly
        out = plane.tap(jnp.floor(y).astype(jnp.int32), jnp.floor(x).astype(jnp.int32), jnp.ones(x.shape, dtype))
    elif filter == "linear":
        out = _bilinear(plane, x, y)
    elif filter == "bspline":
        out = _bspline(plane, x, y)
    elif filter == "catmull_rom":
        out = _catmull_rom(plane, x, y)
    return jnp.where(finite[..., None] if plane.channels else finite, out, plane.border)


def filtered(plane: Plane, u, v, filter: str, dtype):
    """``plane`` sampled at normalised ``u``, ``v`` with ``filter`` (border value where not finite)."""
    return filtered_at(plane, *coordinates(plane, u, v, filter, dtype), filter, dtype)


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
