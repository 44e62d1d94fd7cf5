"""Exact Euclidean distance transforms (scipy.ndimage semantics, bit for bit), their feature
transform and a differentiable soft-min form: a low leaf that the SDF encoders and the edge
metrics share (docs/references.md#signed-distance-fields).

Conventions: masks are ``(H, W)`` bool, ``True`` inside (foreground); pixel ``(i, j)`` is
row ``i``, column ``j`` (docs/design.md#conventions); ``sampling = (sy, sx)`` is the pixel
spacing along rows and columns, as in ``scipy.ndimage``. :func:`distance_transform` gives each
``True`` pixel's distance to the nearest ``False`` pixel (0 on ``False`` pixels, ``+inf``
where there is none). float16 and bfloat16 outputs are computed in float32 and rounded once.
"""

from __future__ import annotations

import fractions
import functools
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxfx import _numerics
from jaxfx.xla import compute_jit

__all__ = ["distance_transform", "signed_distance", "feature_transform"]

_CHUNK_ELEMS = 1 << 21
_POPS = 2  # envelope pops per loop step (docs/performance.md#edt)
_PACK = 16  # envelope record: (prev + 1) << _PACK | start, so widths up to 2^15


# ---------------------------------------------------------------------------- exact EDT


def _integer_sampling(sampling: tuple[float, float], shape: tuple[int, int]):
    """``(c, ky, kx)`` with ``sampling = c (ky, kx)``, ``c`` a power of two and ``ky, kx``
    integers small enough for exact int32 squared distances; ``None`` otherwise."""
    fy, fx = (fractions.Fraction(s) for s in sampling)
    den = max(fy.denominator, fx.denominator)
    ky, kx = int(fy * den), int(fx * den)  # exact: binary floats are dyadic
    c = fractions.Fraction(1, den)
    while ky % 2 == 0 and kx % 2 == 0:
        ky, kx, c = ky // 2, kx // 2, c * 2
    h, w = shape
    if 2 * (ky * ky * h * h + kx * kx * w * w) >= 2**31 or max(h, w) >= 2 ** (_PACK - 1):
        return None
    return float(c), ky, kx


def _square(x: jax.Array) -> jax.Array:
    """``x * x`` rounded on its own. XLA:CPU contracts ``a + x * x`` into one fused
    multiply-add (one rounding, not numpy's two); ``max(., 0)`` (a no-op on a square)
    keeps the product separate, so sums match numpy/scipy bit for bit."""
    return jnp.maximum(x * x, jnp.zeros((), x.dtype))


def _column_pass(bg: jax.Array, cap: int) -> tuple[jax.Array, jax.Array]:
    """Distance (in rows) from each pixel to the nearest ``bg`` pixel of its column, and
    that pixel's row; ``cap`` where the column has none. ``bg`` is (B, H, W)."""
    h = bg.shape[1]
    rows = jnp.arange(h, dtype=jnp.int32)
    far = jnp.int32(-4 * cap)
    # (H, B, W): scan over rows, lanes = columns; one mask scans (H, W) (its (H, 1, W) view
    # took a layout of its own, and XLA copied it into the loop's)
    one = bg.shape[0] == 1
    bgt = bg[0] if one else jnp.moveaxis(bg, 1, 0)

    def down(last, x):
        i, b = x
        last = jnp.where(b, i, last)
        return last, last

    def up(nxt, x):
        i, b, last = x
        nxt = jnp.where(b, i, nxt)
        use_last = (i - last) <= (nxt - i)
        near = jnp.where(use_last, last, nxt)
        return nxt, (jnp.minimum(jnp.abs(i - near), cap), near)

    init = jnp.full(bgt.shape[1:], far, jnp.int32)
    _, last = lax.scan(down, init, (rows, bgt))
    _, (g, near) = lax.scan(up, -init, (rows, bgt, last), reverse=True)
    return (g[None], near[None]) if one else (jnp.moveaxis(g, 0, 1), jnp.moveaxis(near, 0, 1))


def _envelope_rows(heights: jax.Array, kx: Any, exact_int: bool):
    """Lower envelope of the parabolas ``heights[l, q] + (kx (x - q))^2`` along each lane
    ``l`` (Meijster et al. 2000, the linear-time form of Felzenszwalb & Huttenlocher),
    evaluated at every integer ``x``. ``heights`` is (L, W) int32 (``exact_int``) or
    float. Returns ``(value, site)``, both (L, W).

    Lanes run in lock step: the forward scan pushes column ``u`` onto every lane's
    envelope (popping while it hides the top), the backward scan walks the envelopes.
    A lane's state is one ``(2, L)`` integer block, ``(top + 1) << 16 | start`` of the top
    parabola and its height (float heights by their bits), and pushing column ``u`` leaves
    the state as it was after the pops as ``u``'s record, so a pop or a walk step is one
    gather of a record. One block rather than three arrays: XLA:CPU runs each array a loop
    step updates as a kernel of its own, and the loops are bound by the kernels they launch
    and the records they gather (docs/performance.md#edt).
    """
    lanes, w = heights.shape
    dt = heights.dtype
    it = jnp.int64 if dt.itemsize == 8 else jnp.int32  # the state's integer type
    lane = jnp.arange(lanes, dtype=it)
    hcols = _numerics.transpose2d(heights)  # (W, L): column u for every lane
    kx = jnp.asarray(kx, dt)
    kx2 = kx * kx
    low = (1 << _PACK) - 1

    def bits(h):
        return h if exact_int else lax.bitcast_convert_type(h, it)

    def unpack(state):
        packed, hb = state[0], state[1]
        height = hb if exact_int else lax.bitcast_convert_type(hb, dt)
        return ((packed >> _PACK) - 1).astype(jnp.int32), (packed & low).astype(jnp.int32), height

    row0 = jnp.arange(2)[:, None] == 0

    def pack(top, start, height):  # a select, not a stack: XLA:CPU's concatenations are slow loops
        return jnp.where(row0, (((top.astype(it) + 1) << _PACK) | start.astype(it))[None], bits(height)[None])

    def f(x, site, height):  # the order of scipy's float64 sum: (dy sy)^2 + (dx sx)^2
        return height + _square((x - site).astype(dt) * kx)

    def sep_start(site, height, u, hu):
        """First integer x at which parabola ``u`` lies strictly below ``site``'s, i.e.
        ``floor(t) + 1`` at their intersection ``t = (u + s)/2 + (h_u - h_s)/(2 kx2 (u - s))``."""
        if exact_int:
            # float32 estimate (int32 division is scalar code on XLA:CPU, ~20x slower),
            # then one exact integer step each way (the estimate is within 1)
            dh = hu - height
            den = (2 * kx2 * jnp.maximum(u - site, 1)).astype(jnp.float32)
            dh_hi = (dh >> 12) << 12  # both parts exact in float32
            t = (
                0.5 * (u + site).astype(jnp.float32)
                + dh_hi.astype(jnp.float32) / den
                + (dh - dh_hi).astype(jnp.float32) / den
            )
            w0 = jnp.clip(jnp.floor(t), -2.0, float(w + 1)).astype(jnp.int32) + 1

            def below(x):  # h_u + kx2 (x - u)^2 < h_s + kx2 (x - s)^2, exactly
                return dh + kx2 * (site - u) * (2 * x - u - site) < 0

            return jnp.where(below(w0 - 1), w0 - 1, jnp.where(below(w0), w0, w0 + 1))
        su, ss = u.astype(dt), site.astype(dt)
        num = kx2 * (su * su - ss * ss) + (hu - height)
        den = 2 * kx2 * (su - ss)
        safe = jnp.where(den > 0, den, jnp.ones_like(den))
        return jnp.clip(jnp.floor(num / safe), -1.0, float(w)).astype(jnp.int32) + 1

    def load(rec, top):
        """The record of column ``top`` in every lane: the state below it, (2, L)."""
        rows = jnp.arange(2, dtype=it)[:, None]
        i = (jnp.maximum(top, 0).astype(it)[None, :] * 2 + rows) * lanes + lane[None, :]
        return rec.reshape(-1).at[i].get(mode="promise_in_bounds")

    def push(carry, x):
        u, hu = x
        state, rec = carry

        def hidden(state):
            top, start, height = unpack(state)
            return (top >= 0) & (f(start, top, height) > f(start, u, hu))

        def pop(state):  # up to _POPS parabolas a step (a push pops 0-2 in most lanes)
            chain = [state]  # the state and the _POPS records below it, gathered by their tops
            for _ in range(_POPS):
                chain.append(load(rec, unpack(chain[-1])[0]))
            out = chain.pop()
            while chain:  # from the deepest up: pop to `out` where the parabola above is hidden
                above = chain.pop()
                out = jnp.where(hidden(above)[None], out, above)
            return out

        state = lax.while_loop(lambda s: jnp.any(hidden(s)), pop, state)
        rec = lax.dynamic_update_slice(rec, state[None], (u, u * 0, u * 0))
        top, start, height = unpack(state)
        wu = sep_start(jnp.maximum(top, 0), height, u, hu)
        wu = jnp.where(top < 0, 0, jnp.maximum(wu, start + 1))  # starts strictly increase
        state = jnp.where((wu < w)[None], pack(jnp.broadcast_to(u, wu.shape), wu, hu), state)
        return (state, rec), None

    zero = jnp.zeros((lanes,), jnp.int32)
    init = (pack(zero - 1, zero, jnp.zeros((lanes,), dt)), jnp.zeros((w, 2, lanes), it))
    (state, rec), _ = lax.scan(push, init, (jnp.arange(w, dtype=jnp.int32), hcols))

    def walk(carry, x):
        state, nxt, nheight = carry
        top, start, height = unpack(state)
        prev = load(rec, top)
        ptop, _, pheight = unpack(prev)
        value, site = f(x, top, height), top
        if not exact_int:  # rounding in the breakpoints: also try both neighbours
            for cand, ch, ok in ((nxt, nheight, True), (jnp.maximum(ptop, 0), pheight, ptop >= 0)):
                cv = f(x, cand, ch)
                better = (cv < value) & ok
                value, site = jnp.where(better, cv, value), jnp.where(better, cand, site)
        popped = (x == start) & (ptop >= 0)
        if not exact_int:
            nxt, nheight = jnp.where(popped, top, nxt), jnp.where(popped, height, nheight)
        return (jnp.where(popped[None], prev, state), nxt, nheight), (value, site)

    top, _, height = unpack(state)
    _, (value, site) = lax.scan(walk, (state, top, height), jnp.arange(w, dtype=jnp.int32), reverse=True)
    return _numerics.transpose2d(value), _numerics.transpose2d(site)


def _row_pass(heights: jax.Array, kx: Any, exact_int: bool):
    """:func:`_envelope_rows` over (L, W) lanes, in chunks of lanes for large images."""
    lanes, w = heights.shape
    chunk = max(64, _CHUNK_ELEMS // max(w, 1))
    if lanes <= chunk:
        return _envelope_rows(heights, kx, exact_int)
    n = -(-lanes // chunk)
    pad = n * chunk - lanes
    padded = jnp.concatenate([heights, jnp.broadcast_to(heights[:1], (pad, w))], 0) if pad else heights
    value, site = lax.map(lambda h: _envelope_rows(h, kx, exact_int), padded.reshape(n, chunk, w))
    return value.reshape(n * chunk, w)[:lanes], site.reshape(n * chunk, w)[:lanes]


def _sqrt_int_f32(d: jax.Array) -> jax.Array:
    """Correctly rounded float32 ``sqrt`` of a non-negative int32 ``d`` (below 2^24 the
    plain float32 sqrt already is; above, the float32 conversion of ``d`` rounds, so the
    result is fixed with an exact integer test at the rounding midpoints, computed only
    where some ``d`` needs it: 40 integer operations an element)."""
    return lax.cond(jnp.any(d >= (1 << 24)), _sqrt_int_f32_fixed, lambda d: jnp.sqrt(d.astype(jnp.float32)), d)


def _sqrt_int_f32_fixed(d: jax.Array) -> jax.Array:
    """:func:`_sqrt_int_f32` with the midpoint test everywhere."""
    plain = jnp.sqrt(d.astype(jnp.float32))
    n = jnp.floor(plain).astype(jnp.int32)
    n = jnp.where(n * n > d, n - 1, n)
    n = jnp.where((n + 1) * (n + 1) <= d, n + 1, n)
    big = d >= (1 << 24)
    n = jnp.where(big, n, 4096)  # keep the integer arithmetic below in range
    rem = jnp.where(big, d - n * n, 0)  # 0 <= rem <= 2 n
    e = 31 - lax.clz(n)  # floor(log2 n), 12..15
    f = 23 - e  # fractional bits of float32 in [n, n + 1]
    scale = jnp.left_shift(jnp.int32(1), f + 1)  # 2^(f+1)
    nf = n.astype(jnp.float32)
    delta = rem.astype(jnp.float32) / (nf + jnp.sqrt(d.astype(jnp.float32)))
    j = jnp.round(delta * (scale // 2).astype(jnp.float32)).astype(jnp.int32)

    def at_least_mid(m):
        # sqrt(d) >= n + m / 2^(f+1)  <=>  (rem 2^(f+1) - 2 n m) 2^(f+1) >= m^2
        lhs = jnp.clip(rem * scale - 2 * n * m, -1, 2 * scale)
        return lhs * scale >= m * m

    j = jnp.where(at_least_mid(2 * j + 1), j + 1, j)
    j = jnp.where(at_least_mid(2 * j - 1), j, j - 1)
    fixed = nf + j.astype(jnp.float32) / (scale // 2).astype(jnp.float32)
    return jnp.where(big, fixed, plain)


def _hi12(x: jax.Array) -> jax.Array:
    """``x`` (float32) with the low 12 mantissa bits cleared: ``x = hi + (x - hi)`` with
    both parts of 12 significant bits, so their products are exact. Bit masking, not
    Veltkamp's ``(2^12 + 1) x`` trick, which XLA:CPU's fused multiply-adds would break."""
    bits = lax.bitcast_convert_type(x, jnp.int32) & jnp.int32(~0xFFF)
    return lax.bitcast_convert_type(bits, jnp.float32)


def _two_sum(a: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Knuth's error-free sum: ``a + b = s + e`` exactly (adds only: safe from FMA)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _square_df(h: jax.Array, l: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(h + l)^2`` as a double-float pair (``h^2`` exactly from 12-bit halves)."""
    h1 = _hi12(h)
    h2 = h - h1
    s, e = _two_sum(h1 * h1, 2 * h1 * h2)
    return s, e + h2 * h2 + 2 * h * l


def _hypot_df(dy: jax.Array, dx: jax.Array, sampling: tuple[float, float]) -> jax.Array:
    """float32 ``sqrt((dy sy)^2 + (dx sx)^2)`` for int32 offsets and float64 spacings,
    in double-float arithmetic (about 44 bits), then rounded once: scipy's float64 value
    rounded to float32 but within ~2^-20 of a float32 rounding midpoint."""

    def scaled(n, s):  # n * s as a double-float pair; s split at trace time (numpy)
        s_hi = np.float32(s)
        s1 = np.frombuffer((np.array(s_hi).view(np.int32) & ~0xFFF).tobytes(), np.float32)[0]
        s2, s3 = np.float32(s_hi - s1), np.float32(s - float(s_hi))
        nh = (n >> 12).astype(jnp.float32) * jnp.float32(4096)  # n = nh + nl, 12 bits each
        nl = (n & 0xFFF).astype(jnp.float32)
        hi, lo = _two_sum(nh * s1, nh * s2)
        hi, e = _two_sum(hi, nl * s1)
        lo = lo + e
        hi, e = _two_sum(hi, nl * s2)
        return _two_sum(hi, lo + e + n.astype(jnp.float32) * s3)

    ay, by = _square_df(*scaled(dy, sampling[0]))
    ax, bx = _square_df(*scaled(dx, sampling[1]))
    s, e = _two_sum(ay, ax)
    s, e = _two_sum(s, e + by + bx)
    r = jnp.sqrt(s)
    r1 = _hi12(r)
    r2 = r - r1
    res = (((s - r1 * r1) - 2 * r1 * r2) - r2 * r2) + e  # s + e - r^2, the cancelling terms exact
    ok = r > 0
    return r + jnp.where(ok, res / (2 * jnp.where(ok, r, 1.0)), 0.0)


@compute_jit(static_argnames=("sampling", "dtype", "feature"))
def _edt_batch(bg: jax.Array, sampling, dtype, *, feature: bool = False):
    """Exact EDT to the ``bg`` pixels of a (B, H, W) bool batch. Returns (B, H, W)
    distances of ``dtype`` (``+inf`` where a slice has no ``bg`` pixel) and, with
    ``feature``, the (row, column) of the nearest ``bg`` pixel. The row pass packs columns
    in 15 bits: a wider mask runs transposed (the transform is symmetric in the axes)."""
    b, h, w = bg.shape
    limit = 2 ** (_PACK - 1)
    sampling = (1.0, 1.0) if sampling is None else sampling
    if w < limit:
        return _edt_core(bg, sampling, dtype, feature)
    if h >= limit:
        raise ValueError(f"distance_transform: masks need a side below {limit} pixels, got shape {(h, w)}")
    out = _edt_core(jnp.swapaxes(bg, 1, 2), (sampling[1], sampling[0]), dtype, feature)
    if not feature:
        return jnp.swapaxes(out, 1, 2)
    dist, (rows, cols) = out
    return jnp.swapaxes(dist, 1, 2), (jnp.swapaxes(cols, 1, 2), jnp.swapaxes(rows, 1, 2))


def _edt_core(bg: jax.Array, sampling: tuple[float, float], dtype: Any, feature: bool):
    """:func:`_edt_batch` for masks narrower than 2^15 columns."""
    b, h, w = bg.shape
    ints = _integer_sampling(sampling, (h, w))
    cap = h + w
    g, near = _column_pass(bg, cap)
    g = g.reshape(b * h, w)
    if ints is not None:
        c, ky, kx = ints
        inf_h = ky * ky * h * h + kx * kx * w * w
        heights = jnp.where(g >= cap, inf_h, ky * ky * g * g)
        d2, site = _row_pass(heights, kx, True)
        far = d2 >= inf_h
        if dtype == jnp.float32:
            dist = _sqrt_int_f32(jnp.where(far, 0, d2))
        else:
            dist = jnp.sqrt(d2.astype(dtype))
    else:
        # spacings scaled by a power of two to about 1 (exact), so that squared distances
        # neither overflow nor underflow; the distances are scaled back at the end
        c = 2.0 ** round(math.log2(max(sampling)))
        unit = (sampling[0] / c, sampling[1] / c)
        sy, sx = (jnp.asarray(s, dtype) for s in unit)
        inf_h = (sy * h) * (sy * h) + (sx * w) * (sx * w)
        gy = g.astype(dtype) * sy
        heights = jnp.where(g >= cap, inf_h, _square(gy))
        d2, site = _row_pass(heights, sx, False)
        far = d2 >= inf_h
        if dtype == jnp.float32:  # scipy's float64 value, rounded once to float32
            dy = jnp.take_along_axis(g, site, axis=1)
            dx = jnp.abs(jnp.arange(w, dtype=jnp.int32)[None, :] - site)
            dist = _hypot_df(jnp.where(far, 0, dy), jnp.where(far, 0, dx), unit)
        else:
            dist = jnp.sqrt(jnp.where(far, jnp.zeros_like(d2), d2))
    if c != 1.0:  # exact (a power of two); 0 stays 0 even where c overflows the dtype
        dist = jnp.where(dist > 0, dist * jnp.asarray(c, dtype), jnp.zeros_like(dist))
    dist = jnp.where(far, jnp.asarray(jnp.inf, dtype), dist.astype(dtype)).reshape(b, h, w)
    if not feature:
        return dist
    site = site.reshape(b, h, w)
    rows = jnp.take_along_axis(near, site, axis=2)
    return dist, (rows, site)


def _check_sampling(fn: str, sampling: Any) -> tuple[float, float] | None:
    """``sampling`` as a pair of Python floats (or ``None``), checked."""
    if sampling is None:
        return None
    if isinstance(sampling, (str, bytes)) or np.ndim(sampling) not in (0, 1):
        raise TypeError(f"{fn}: sampling must be a number or a pair (sy, sx) of numbers, got {sampling!r}")
    if np.ndim(sampling) == 0:
        sampling = (sampling, sampling)
    try:
        if any(isinstance(v, (bool, np.bool_, str, bytes)) for v in sampling):
            raise TypeError
        s = tuple(float(v) for v in sampling)
    except (TypeError, ValueError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        raise TypeError(f"{fn}: sampling must be a number or a pair (sy, sx) of numbers, got {sampling!r}") from None
    if len(s) != 2 or not all(math.isfinite(v) and v > 0 for v in s):
        raise ValueError(f"{fn}: sampling must be a pair of finite numbers > 0, got {sampling!r}")
    if max(s) / min(s) > _MAX_RATIO:
        raise ValueError(f"{fn}: sampling's two spacings may differ by a factor up to 2^40, got {sampling!r}")
    return s


_MAX_RATIO = 2.0**40  # spacings' ratio: both squares stay normal in float32


def _softmin(x: jax.Array, t: jax.Array, axis: int) -> jax.Array:
    """``-t^2 log sum exp(-x / t^2)`` over ``axis``, shifted by the minimum so that it is
    finite (and equal to the minimum) however small ``t^2 / (x - min x)`` is. The result does not
    depend on the shift, so its gradient is stopped: the minimum's own gradient finds the
    argmin by comparing ``x`` with the minimum and divides by the matches, and compiled at
    XLA:CPU's optimisation level 0 it was 0 / 0 (``x`` rounded differently where recomputed)."""
    m = lax.stop_gradient(jnp.min(x, axis=axis, keepdims=True))
    z = ((x - m) / t) / t
    s = jnp.sum(jnp.exp(-z), axis=axis, keepdims=True)  # >= 1: the minimum's own term
    return jnp.squeeze(m - (t * jnp.log(s)) * t, axis)


def _soft_scale(sampling: tuple[float, float] | None, dtype: Any) -> tuple[float, float, float]:
    """``(c, lo, hi)``: the power of two the soft form works in units of, and the bounds of
    the temperature in those units (below ``lo`` the soft minimum is the exact one to the
    dtype's precision, above ``hi`` it is 0, or exact with a single background weight)."""
    c = 2.0 ** round(math.log2(max(sampling or (1.0, 1.0))))
    return c, (1e-5 if dtype == jnp.float32 else 1e-10), 1e10


@functools.partial(jax.jit, static_argnums=(2, 3))
def _soft_distance(weights: jax.Array, tn: jax.Array, sampling, dtype) -> jax.Array:
    """``sqrt(-t^2 log sum_q w_q exp(-|p - q|^2 / t^2))``: separable soft minima of squared
    distances, in units of the larger spacing ``c`` (a power of two, exact); ``tn`` is the
    temperature in those units."""
    h, w = weights.shape
    sampling = (1.0, 1.0) if sampling is None else sampling
    c, lo, hi = _soft_scale(sampling, dtype)
    sy, sx = sampling[0] / c, sampling[1] / c
    tn = jnp.clip(tn, lo, hi)
    big = jnp.asarray(1e30 if dtype == jnp.float32 else 1e300, dtype)  # no weight: far away
    pos = weights > 0
    a0 = jnp.where(pos, -(tn * jnp.log(jnp.where(pos, weights, jnp.ones_like(weights)))) * tn, big)

    def axis_pass(a, n, s):
        # a (n, m): out[p, m] = softmin_q a[q, m] + ((p - q) s)^2
        k = jnp.arange(n, dtype=dtype) * jnp.asarray(s, dtype)
        cost = (k[:, None] - k[None, :]) ** 2  # (p, q)
        if n * a.size <= _CHUNK_ELEMS:
            return _softmin(a[None, :, :] + cost[:, :, None], tn, axis=1)
        return lax.map(lambda cp: _softmin(a + cp[:, None], tn, axis=0), cost)

    d2 = axis_pass(axis_pass(a0, h, sy).T, w, sx).T  # (H, W) squared, in units of c
    far = d2 >= big / 2
    dist = _numerics.safe_sqrt(jnp.where(far, jnp.zeros_like(d2), d2))
    dist = jnp.where(dist > 0, dist * jnp.asarray(c, dtype), jnp.zeros_like(dist))
    return jnp.where(far, jnp.asarray(jnp.inf, dtype), dist)


def distance_transform(
    mask: jax.Array,
    *,
    sampling: Any = None,
    temperature: Any = None,
    dtype: Any = None,
) -> jax.Array:
    """Exact Euclidean distance transform with ``scipy.ndimage.distance_transform_edt``
    semantics, or its differentiable soft-min form.

    Exact (``temperature=None``): for every ``True`` pixel the distance to the nearest
    ``False`` pixel, ``sqrt((dy sy)^2 + (dx sx)^2)`` in units of ``sampling``; 0 on ``False``
    pixels; ``+inf`` everywhere when the mask has no ``False`` pixel (scipy returns
    garbage there). Separable: a column pass (nearest background pixel up and down each
    column) and a row pass taking the lower envelope of parabolas ``g(q)^2 + (x - q)^2``
    (Meijster et al. 2000; Felzenszwalb & Huttenlocher 2012), O(H W) work, lanes in lock
    step, large images in row chunks (4096^2 runs in about 0.5 GB). It equals scipy bit
    for bit in float64, and float32 output is scipy's value rounded to float32: when
    ``sampling`` is a power of two times small integers (unit sampling included) the
    squared distances are exact int32 and the float32 square root correctly rounded;
    other samplings choose the nearest pixel in the output dtype and evaluate its float32
    distance in double-float arithmetic (~44 bits), which can differ from scipy's rounding
    only within ~2^-20 ulp of a rounding midpoint or at float32 near-ties. Spacings are
    scaled by a power of two to about 1 first, so any finite spacing works (distances
    beyond the dtype's range are ``inf``, as scipy's float64 value rounded would be).
    Half-precision output is computed in float32 and converted.

    Soft (``temperature=t``, in units of ``sampling``, a float or traced scalar > 0):
    ``mask`` may be float (foreground weight in [0, 1]); returns ``sqrt(max(0, -t^2 log
    sum_q (1 - m_q) exp(-|p - q|^2 / t^2)))``, a smooth lower bound of the exact distance
    that tends to it as ``t -> 0`` (it is at most ``t sqrt(log(H W))`` below), differentiable
    in ``mask`` and ``t``. Every soft minimum is shifted by its smallest term, so tiny
    temperatures give the exact distance (finite, finite gradients) rather than overflow;
    temperatures below 1e-5 (1e-10 in float64) or above 1e10 times the larger spacing act
    as those bounds. Dense separable passes: O(H W (H + W)) work, for small images.

    Args:
      mask: (H, W) bool array or array-like (float in [0, 1] allowed with ``temperature``).
      sampling: pixel spacing ``(sy, sx)`` (or one number), finite Python numbers > 0 whose
        ratio is at most 2^40.
      temperature: ``None`` for the exact transform, else the soft-min temperature.
      dtype: output float dtype, float16 / bfloat16 / float32 / float64 (default: float32,
        float64 under x64; the dtype of a float mask in the soft form).
    Returns:
      (H, W) distances, ``dtype``.
    Raises:
      ValueError: a mask not (H, W) or with an empty axis, with both sides of 2^15 pixels
        or more (exact form), a bad ``sampling`` or a concrete ``temperature`` <= 0.
      TypeError: a non-bool mask (exact form), a non-float, non-bool mask (soft form), a
        ``sampling`` that is not numbers, or a ``dtype`` that is not a float dtype.

    Example::

        d = distance_transform(jnp.asarray(img > 0.5), sampling=(1.0, 2.0))
    """
    fn = "distance_transform"
    sampling = _check_sampling(fn, sampling)
    if temperature is not None:
        if np.ndim(mask) != 2:
            raise ValueError(f"{fn}: mask must be (H, W), got shape {np.shape(mask)}")
        mask = jnp.asarray(mask)
        if 0 in mask.shape:
            raise ValueError(f"{fn}: mask must have non-zero sizes, got shape {mask.shape}")
        if mask.dtype == jnp.bool_:
            dt = _numerics.output_dtype(fn, dtype)
        elif jnp.issubdtype(mask.dtype, jnp.floating):
            dt = mask.dtype if dtype is None else _numerics.output_dtype(fn, dtype)
        else:
            raise TypeError(f"{fn}: mask must be bool or float weights with temperature, got {mask.dtype}")
        if isinstance(temperature, (str, bytes, bool)) or np.ndim(temperature) != 0:
            raise TypeError(f"{fn}: temperature must be a real scalar, got {temperature!r}")
        try:
            t = _numerics.concrete(temperature, np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"{fn}: temperature must be a real scalar, got {temperature!r}") from None
        if t is not None and not (t > 0 and np.isfinite(t)):
            raise ValueError(f"{fn}: temperature must be a finite scalar > 0, got {temperature!r}")
        ct = _numerics.compute_dtype(dt)
        weights = (~mask).astype(ct) if mask.dtype == jnp.bool_ else 1 - mask.astype(ct)
        c, lo, hi = _soft_scale(sampling, ct)
        if t is not None:  # in float64 first: a subnormal float32 temperature would flush to 0
            tn = jnp.asarray(np.clip(float(t) / c, lo, hi), ct)
        else:
            tt = jnp.asarray(temperature, ct)
            tn = eqx.error_if(tt, ~(tt > 0), "distance_transform: temperature must be > 0") / jnp.asarray(c, ct)
        return _soft_distance(weights, tn, sampling, ct).astype(dt)
    mask = _numerics.check_mask(fn, mask)
    dt = _numerics.output_dtype(fn, dtype)
    return _edt_batch(~mask[None], sampling, _numerics.compute_dtype(dt))[0].astype(dt)


def feature_transform(mask: jax.Array, *, sampling: Any = None, dtype: Any = None) -> tuple[jax.Array, jax.Array]:
    """The exact distance transform and, per pixel, the nearest ``False`` pixel
    (``scipy.ndimage.distance_transform_edt(..., return_indices=True)``).

    Args:
      mask: (H, W) bool array or array-like, ``True`` inside.
      sampling, dtype: as :func:`distance_transform`.
    Returns:
      ``(distances, indices)``: (H, W) distances as :func:`distance_transform` and (2, H, W)
      int32 ``(row, column)`` of a nearest ``False`` pixel (the pixel itself on ``False``
      pixels; ties may be broken otherwise than scipy's; -1 where the mask has no ``False``
      pixel).
    Raises:
      ValueError, TypeError: as :func:`distance_transform`.
    """
    fn = "feature_transform"
    sampling = _check_sampling(fn, sampling)
    mask = _numerics.check_mask(fn, mask)
    dt = _numerics.output_dtype(fn, dtype)
    dist, (rows, cols) = _edt_batch(~mask[None], sampling, _numerics.compute_dtype(dt), feature=True)
    none = jnp.all(mask)
    idx = jnp.stack([rows[0], cols[0]])
    return dist[0].astype(dt), jnp.where(none, jnp.full_like(idx, -1), idx)


def signed_distance(mask: jax.Array, *, sampling: Any = None, dtype: Any = None) -> jax.Array:
    """Signed distance to the edge of ``mask``, positive inside, with the half-pixel
    correction of docs/references.md#signed-distance-fields:
    ``where(mask, edt(mask) - h, -(edt(~mask) - h))``.

    The edge lies halfway between a ``True`` and a ``False`` pixel, so each side's
    distance to the nearest pixel of the other side overestimates by about half a pixel:
    ``h`` is half a pixel step along the way to that nearest pixel, ``h = 0.5 |S v| / |v|``
    for its offset ``v`` in pixels and ``S = diag(sy, sx)``. That is ``0.5 s`` for square
    pixels, and ``0.5 sx`` / ``0.5 sy`` across a vertical / horizontal edge for unequal
    spacings (where the pixel offsets come from a feature transform). Both transforms run in
    one lock-step pass. No ``False`` pixel gives ``+inf`` inside; no ``True`` pixel gives
    ``-inf``.

    Args:
      mask: (H, W) bool array or array-like, ``True`` inside.
      sampling: pixel spacing ``(sy, sx)`` (distances in its units), as
        :func:`distance_transform`.
      dtype: output float dtype (default float32; float64 under x64; half precision is
        computed in float32).
    Returns:
      (H, W) signed distances, ``dtype``.
    Raises:
      ValueError, TypeError: as :func:`distance_transform`.
    """
    fn = "signed_distance"
    mask = _numerics.check_mask(fn, mask)
    sampling = _check_sampling(fn, sampling)
    dt = _numerics.output_dtype(fn, dtype)
    ct = _numerics.compute_dtype(dt)
    sy, sx = sampling or (1.0, 1.0)
    if sy == sx:
        d = _edt_batch(jnp.stack([~mask, mask]), sampling, ct)
        half = jnp.asarray(0.5 * sy, ct)
        return jnp.where(mask, d[0] - half, half - d[1]).astype(dt)
    return _signed_anisotropic(mask, sampling, ct).astype(dt)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _signed_anisotropic(mask: jax.Array, sampling: tuple[float, float], ct: Any) -> jax.Array:
    """:func:`signed_distance` for unequal spacings: each side's correction is half a pixel
    step along its offset ``v`` to the nearest pixel of the other side, ``0.5 |S v| / |v|``."""
    d, (rows, cols) = _edt_batch(jnp.stack([~mask, mask]), sampling, ct, feature=True)
    h, w = mask.shape
    vy = (jnp.arange(h, dtype=jnp.int32)[None, :, None] - rows).astype(ct)
    vx = (jnp.arange(w, dtype=jnp.int32)[None, None, :] - cols).astype(ct)
    # |v| >= 1 where the other side exists (a pixel is never its own nearest); elsewhere d is inf
    n = jnp.sqrt(jnp.maximum(vy * vy + vx * vx, jnp.ones((), ct)))
    half = jnp.where(jnp.isfinite(d), 0.5 * d / n, jnp.zeros_like(d))
    return jnp.where(mask, d[0] - half[0], half[1] - d[1])
