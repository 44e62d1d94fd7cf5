"""Signed distance fields: exact distance transforms, SDF encoding and alpha-tested
magnification of decals and text (docs/references.md#signed-distance-fields; Green, "Improved Alpha-Tested
Magnification for Vector Textures and Special Effects", SIGGRAPH 2007).

Conventions, stated once:

* Masks are ``(H, W)`` bool; ``True`` is *inside* (foreground). Pixel ``(i, j)`` is row
  ``i``, column ``j`` (docs/design.md#conventions); ``sampling = (sy, sx)`` is the pixel spacing along rows
  and columns, as in ``scipy.ndimage``.
* :func:`distance_transform` follows ``scipy.ndimage.distance_transform_edt``: the distance
  of each ``True`` pixel to the nearest ``False`` pixel, 0 on ``False`` pixels, ``+inf``
  where there is no ``False`` pixel at all.
* Signed distances are positive inside. An SDF texture stores ``a = clamp(0.5 + d / (2
  spread), 0, 1)`` per channel, with ``d`` in *output texels*; the edge is ``a = 0.5``.
  Textures are linear data (never sRGB) and are filtered bilinearly.
* Vector art (:class:`Polygon`, :class:`Circle`) lives in *art space* ``[0, 1]^2``, ``x``
  along the texture's columns (u) and ``y`` down its rows (v), the same as uv.
* :func:`render` and :func:`decal` return *premultiplied* RGBA ``(..., 4)``.
"""

from __future__ import annotations

import fractions
import functools
import math
from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxfx import _checks
from jaxfx import texture as _texture
from jaxfx.effects import _sdf_art
from jaxfx.effects._fusion import own_buffer
from jaxfx.effects._sdf_art import GLYPHS, Circle, Polygon, median3
from jaxfx.xla import compute_jit

__all__ = [
    "distance_transform",
    "signed_distance",
    "Circle",
    "Polygon",
    "GLYPHS",
    "glyph",
    "shape_distance",
    "rasterize",
    "encode",
    "encode_coverage",
    "encode_shapes",
    "decode",
    "SDFStyle",
    "effect_reach",
    "render",
    "decal_transform",
    "decal",
    "over",
    "median3",
]

# Row-pass lanes x columns processed at once; larger images are split into row chunks so
# that the per-chunk envelope records stay near this many int32 pairs (~16 MB).
_CHUNK_ELEMS = 1 << 21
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
    bgt = jnp.moveaxis(bg, 1, 0)  # (H, B, W): scan over rows, lanes = columns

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
    return jnp.moveaxis(g, 0, 1), jnp.moveaxis(near, 0, 1)


def _envelope_rows(heights: jax.Array, kx: Any, exact_int: bool):
    """Lower envelope of the parabolas ``heights[l, q] + (kx (x - q))^2`` along each lane
    ``l`` (Meijster et al. 2000, the linear-time form of Felzenszwalb & Huttenlocher),
    evaluated at every integer ``x``. ``heights`` is (L, W) int32 (``exact_int``) or
    float. Returns ``(value, site)``, both (L, W).

    Lanes run in lock step: the forward scan pushes column ``u`` onto every lane's
    envelope (popping while it hides the top), the backward scan walks the envelopes.
    Each pushed column leaves one record, ``(prev + 1) << 16 | start`` and ``prev``'s
    height, so a pop is one gather (int32 heights share the record's gather).
    """
    lanes, w = heights.shape
    lane = jnp.arange(lanes, dtype=jnp.int32)
    hcols = heights.T  # (W, L): column u for every lane
    kx = jnp.asarray(kx, heights.dtype)
    kx2 = kx * kx
    low = (1 << _PACK) - 1

    def f(x, site, height):  # the order of scipy's float64 sum: (dy sy)^2 + (dx sx)^2
        return height + _square((x - site).astype(heights.dtype) * kx)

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
        su, ss = u.astype(heights.dtype), site.astype(heights.dtype)
        num = kx2 * (su * su - ss * ss) + (hu - height)
        den = 2 * kx2 * (su - ss)
        safe = jnp.where(den > 0, den, jnp.ones_like(den))
        return jnp.clip(jnp.floor(num / safe), -1.0, float(w)).astype(jnp.int32) + 1

    def load(rec, top):
        """(prev, start of prev, height of prev) from the records of ``top``."""
        i = jnp.maximum(top, 0) * lanes + lane
        if exact_int:
            r = rec.at[i].get(mode="promise_in_bounds")
            packed, height = r[:, 0], r[:, 1]
        else:
            packed = rec[0].at[i].get(mode="promise_in_bounds")
            height = rec[1].at[i].get(mode="promise_in_bounds")
        return (packed >> _PACK) - 1, packed & low, height

    def store(rec, u, top, start, height):
        packed = ((top + 1) << _PACK) | start
        if exact_int:
            return lax.dynamic_update_slice(rec, jnp.stack([packed, height], axis=1), (u * lanes, jnp.int32(0)))
        return (
            lax.dynamic_update_slice(rec[0], packed, (u * lanes,)),
            lax.dynamic_update_slice(rec[1], height, (u * lanes,)),
        )

    def push(carry, x):
        u, hu = x
        top, start, height, rec = carry

        def hidden(top, start, height):
            return (top >= 0) & (f(start, top, height) > f(start, u, hu))

        def pop(s):
            top, start, height, act = s
            ptop, pstart, pheight = load(rec, top)
            top = jnp.where(act, ptop, top)
            start = jnp.where(act, pstart, start)
            height = jnp.where(act, pheight, height)
            return top, start, height, hidden(top, start, height)

        state = (top, start, height, hidden(top, start, height))
        top, start, height, _ = lax.while_loop(lambda s: jnp.any(s[3]), pop, state)
        empty = top < 0
        wu = sep_start(jnp.maximum(top, 0), height, u, hu)
        wu = jnp.where(empty, 0, jnp.maximum(wu, start + 1))  # starts strictly increase
        rec = store(rec, u, top, start, height)
        keep = wu < w
        top = jnp.where(keep, u, top)
        start = jnp.where(keep, wu, start)
        height = jnp.where(keep, hu, height)
        return (top, start, height, rec), None

    zero = jnp.zeros((lanes,), jnp.int32)
    if exact_int:
        rec0 = jnp.zeros((w * lanes, 2), jnp.int32)
    else:
        rec0 = (jnp.zeros((w * lanes,), jnp.int32), jnp.zeros((w * lanes,), heights.dtype))
    init = (zero - 1, zero, jnp.zeros((lanes,), heights.dtype), rec0)
    (top, start, height, rec), _ = lax.scan(push, init, (jnp.arange(w, dtype=jnp.int32), hcols))

    def walk(carry, x):
        top, start, height, nxt, nheight = carry
        ptop, pstart, pheight = load(rec, top)
        value, site = f(x, top, height), top
        if not exact_int:  # rounding in the breakpoints: also try both neighbours
            for cand, ch, ok in ((nxt, nheight, True), (jnp.maximum(ptop, 0), pheight, ptop >= 0)):
                cv = f(x, cand, ch)
                better = (cv < value) & ok
                value, site = jnp.where(better, cv, value), jnp.where(better, cand, site)
        popped = (x == start) & (ptop >= 0)
        carry = (
            jnp.where(popped, ptop, top),
            jnp.where(popped, pstart, start),
            jnp.where(popped, pheight, height),
            jnp.where(popped, top, nxt),
            jnp.where(popped, height, nheight),
        )
        return carry, (value, site)

    top = jnp.maximum(top, 0)
    _, (value, site) = lax.scan(walk, (top, start, height, top, height), jnp.arange(w - 1, -1, -1, dtype=jnp.int32))
    return value[::-1].T, site[::-1].T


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
    result is fixed with an exact integer test at the rounding midpoints)."""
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
    ``feature``, the (row, column) of the nearest ``bg`` pixel."""
    b, h, w = bg.shape
    if w >= 2 ** (_PACK - 1):
        raise ValueError(
            f"distance_transform: masks must be narrower than {2 ** (_PACK - 1)} pixels "
            f"(packed envelope records), got width {w}"
        )
    sampling = (1.0, 1.0) if sampling is None else sampling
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
        if c != 1.0:
            dist = dist * jnp.asarray(c, dtype)
    else:
        sy, sx = (jnp.asarray(s, dtype) for s in sampling)
        inf_h = (sy * h) * (sy * h) + (sx * w) * (sx * w)
        gy = g.astype(dtype) * sy
        heights = jnp.where(g >= cap, inf_h, _square(gy))
        d2, site = _row_pass(heights, sx, False)
        far = d2 >= inf_h
        if dtype == jnp.float32:  # scipy's float64 value, rounded once to float32
            dy = jnp.take_along_axis(g, site, axis=1)
            dx = jnp.abs(jnp.arange(w, dtype=jnp.int32)[None, :] - site)
            dist = _hypot_df(jnp.where(far, 0, dy), jnp.where(far, 0, dx), sampling)
        else:
            dist = jnp.sqrt(jnp.where(far, jnp.zeros_like(d2), d2))
    dist = jnp.where(far, jnp.asarray(jnp.inf, dtype), dist.astype(dtype)).reshape(b, h, w)
    if not feature:
        return dist
    site = site.reshape(b, h, w)
    rows = jnp.take_along_axis(near, site, axis=2)
    return dist, (rows, site)


def _check_mask(fn: str, mask: Any, name: str = "mask") -> jax.Array:
    _checks.check_ndim(fn, name, mask, (2,), what="(H, W)")
    mask = jnp.asarray(mask)
    if mask.dtype != jnp.bool_:
        raise TypeError(f"{fn}: {name} must be a bool array, got {mask.dtype}")
    if 0 in mask.shape:
        raise ValueError(f"{fn}: {name} must have non-zero sizes, got shape {mask.shape}")
    return mask


def _check_sampling(fn: str, sampling: Any) -> tuple[float, float] | None:
    if sampling is None:
        return None
    if np.ndim(sampling) == 0:
        sampling = (sampling, sampling)
    try:
        s = tuple(float(v) for v in sampling)
    except (TypeError, jax.errors.ConcretizationTypeError):
        raise TypeError(f"{fn}: sampling must be a Python number or pair (sy, sx), got {sampling!r}") from None
    if len(s) != 2 or not all(math.isfinite(v) and v > 0 for v in s):
        raise ValueError(f"{fn}: sampling must be a pair of finite numbers > 0, got {sampling!r}")
    return s


def _out_dtype(fn: str, dtype: Any) -> Any:
    dt = jnp.result_type(float) if dtype is None else jnp.dtype(dtype)
    if not jnp.issubdtype(dt, jnp.floating) or dt not in (jnp.float32, jnp.float64):
        raise TypeError(f"{fn}: dtype must be float32 or float64, got {dt}")
    if dt == jnp.float64 and not jax.config.jax_enable_x64:
        raise TypeError(f"{fn}: dtype float64 needs jax_enable_x64, got dtype={dtype!r}")
    return dt


@functools.partial(jax.jit, static_argnums=(2, 3))
def _soft_distance(weights: jax.Array, temperature: Any, sampling, dtype) -> jax.Array:
    """``sqrt(-t^2 log sum_q w_q exp(-|p - q|^2 / t^2))``: separable log-sum-exp."""
    h, w = weights.shape
    sy, sx = (1.0, 1.0) if sampling is None else sampling
    t = jnp.asarray(temperature, dtype)
    t = eqx.error_if(t, ~(t > 0), "distance_transform: temperature must be > 0")
    pos = weights > 0
    neg = jnp.asarray(-1e30 if dtype == jnp.float32 else -1e300, dtype)
    logw = jnp.where(pos, jnp.log(jnp.where(pos, weights, jnp.ones_like(weights))), neg)

    def axis_pass(a, n, s):
        # a (n, m): out[p, m] = logsumexp_q a[q, m] - ((p - q) s / t)^2
        k = jnp.arange(n, dtype=dtype)
        cost = ((k[:, None] - k[None, :]) * jnp.asarray(s, dtype) / t) ** 2  # (p, q)
        if n * a.size <= _CHUNK_ELEMS:
            return jax.nn.logsumexp(a[None, :, :] - cost[:, :, None], axis=1)
        return lax.map(lambda c: jax.nn.logsumexp(a - c[:, None], axis=0), cost)

    col = axis_pass(logw, h, sy)  # (H, W)
    lse = axis_pass(col.T, w, sx).T  # (H, W)
    d2 = -(t * t) * lse
    far = lse < neg / 2
    ok = (d2 > 0) & ~far
    dist = jnp.where(ok, jnp.sqrt(jnp.where(ok, d2, jnp.ones_like(d2))), jnp.zeros_like(d2))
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
    only within ~2^-20 ulp of a rounding midpoint or at float32 near-ties (none seen in
    the tests' 60k random pixels).

    Soft (``temperature=t`` pixels, a float or traced scalar > 0): ``mask`` may be float
    (foreground weight in [0, 1]); returns ``sqrt(max(0, -t^2 log sum_q (1 - m_q)
    exp(-|p - q|^2 / t^2)))``, a smooth lower bound of the exact distance that tends to it
    as ``t -> 0`` (it is at most ``t sqrt(log(H W))`` below), differentiable in ``mask`` and
    ``t``. Dense separable log-sum-exp: O(H W (H + W)) work, for small images.

    Args:
      mask: (H, W) bool (float in [0, 1] allowed with ``temperature``).
      sampling: pixel spacing ``(sy, sx)`` (or one number), Python floats > 0.
      temperature: ``None`` for the exact transform, else the soft-min temperature.
      dtype: output float dtype (default: float32, float64 under x64; the dtype of a float
        mask in the soft form).
    Returns:
      (H, W) distances, ``dtype``.

    Example::

        d = distance_transform(jnp.asarray(img > 0.5), sampling=(1.0, 2.0))
    """
    fn = "distance_transform"
    sampling = _check_sampling(fn, sampling)
    if temperature is not None:
        _checks.check_ndim(fn, "mask", mask, (2,), what="(H, W)")
        mask = jnp.asarray(mask)
        if mask.dtype == jnp.bool_:
            dt = _out_dtype(fn, dtype)
            weights = (~mask).astype(dt)
        else:
            _checks.check_floating(fn, "mask", mask)
            dt = mask.dtype if dtype is None else _out_dtype(fn, dtype)
            weights = 1 - mask.astype(dt)
        _checks.check_positive(fn, "temperature", temperature)
        return _soft_distance(weights, jnp.asarray(temperature, dt), sampling, dt)
    mask = _check_mask(fn, mask)
    dt = _out_dtype(fn, dtype)
    return _edt_batch(~mask[None], sampling, dt)[0]


def signed_distance(mask: jax.Array, *, sampling: Any = None, dtype: Any = None) -> jax.Array:
    """Signed distance to the edge of ``mask``, positive inside, with the half-pixel
    correction of docs/references.md#signed-distance-fields:
    ``where(mask, edt(mask) - h, -(edt(~mask) - h))``, ``h = 0.5 sqrt(sy sx)``.

    The edge lies halfway between a ``True`` and a ``False`` pixel, so each side's
    distance to the nearest pixel of the other side overestimates by about half a pixel.
    Both transforms run in one lock-step pass. No ``False`` pixel gives ``+inf`` inside;
    no ``True`` pixel gives ``-inf``.

    Args:
      mask: (H, W) bool, ``True`` inside.
      sampling: pixel spacing ``(sy, sx)`` (distances in its units).
      dtype: output float dtype (default float32; float64 under x64).
    Returns:
      (H, W) signed distances, ``dtype``.
    """
    fn = "signed_distance"
    mask = _check_mask(fn, mask)
    sampling = _check_sampling(fn, sampling)
    dt = _out_dtype(fn, dtype)
    d = _edt_batch(jnp.stack([~mask, mask]), sampling, dt)
    half = jnp.asarray(0.5 * math.sqrt((sampling or (1.0, 1.0))[0] * (sampling or (1.0, 1.0))[1]), dt)
    return jnp.where(mask, d[0] - half, half - d[1])


# ---------------------------------------------------------------------------- vector art


def _check_shapes(fn: str, shapes: Any) -> tuple[Any, ...]:
    shapes = (shapes,) if isinstance(shapes, (Circle, Polygon)) else tuple(shapes)
    if not shapes or not all(isinstance(s, (Circle, Polygon)) for s in shapes):
        raise TypeError(f"{fn}: shapes must be a Circle, a Polygon or a non-empty sequence of them, got {shapes!r}")
    return shapes


def glyph(name: str) -> Any:
    """A built-in glyph-like test shape in art space ``[0, 1]^2`` (no font files needed).

    Names (:data:`GLYPHS`): ``"disc"`` (radius 0.36), ``"diamond"``, ``"triangle"`` (apex
    angle 26 degrees), ``"bar"`` (0.06 wide, rotated 30 degrees), and the letters ``"A"``
    (with a hole), ``"E"``, ``"K"``, ``"Z"`` drawn from polygons. All keep a margin of at
    least 0.1 to the border, room for a spread of 6 texels on a 64^2 texture.
    Returns a :class:`Circle` or :class:`Polygon`.
    """
    return _sdf_art.glyph(name)


def shape_distance(shapes: Any, points: jax.Array) -> jax.Array:
    """Exact signed distance (positive inside, art units) from ``points`` (..., 2) to the
    union of ``shapes`` (a :class:`Circle`/:class:`Polygon` or a sequence): the maximum of
    the shapes' signed distances, exact where they do not overlap. Differentiable in the
    points and in the shapes' vertices/centres/radii. Returns (...), ``points``' dtype.
    """
    fn = "shape_distance"
    shapes = _check_shapes(fn, shapes)
    _checks.check_floating(fn, "points", points)
    _checks.check_trailing(fn, "points", points, 2)
    points = jnp.asarray(points)
    d = None
    for s in shapes:
        ds = _sdf_art.shape_distance_one(s, points)
        d = ds if d is None else jnp.maximum(d, ds)
    return d


def _pixel_points(shape: tuple[int, int], sub: int, dtype) -> jax.Array:
    """Art-space sample points (H, W, sub*sub, 2): a ``sub x sub`` grid inside each pixel."""
    h, w = shape
    o = (jnp.arange(sub, dtype=dtype) + 0.5) / sub
    x = (jnp.arange(w, dtype=dtype)[:, None] + o[None, :]) / w  # (W, sub)
    y = (jnp.arange(h, dtype=dtype)[:, None] + o[None, :]) / h  # (H, sub)
    xx = jnp.broadcast_to(x[None, :, None, :], (h, w, sub, sub))
    yy = jnp.broadcast_to(y[:, None, :, None], (h, w, sub, sub))
    return jnp.stack([xx, yy], axis=-1).reshape(h, w, sub * sub, 2)


def rasterize(shapes: Any, shape: Sequence[int], *, supersample: int = 1, dtype: Any = None) -> jax.Array:
    """Rasterize vector ``shapes`` onto an (H, W) pixel grid covering art space ``[0, 1]^2``.

    ``supersample=1``: the exact inside test at each pixel centre ``((j + 0.5)/W,
    (i + 0.5)/H)``, a bool (H, W) mask. ``supersample=k > 1``: coverage, the fraction of a
    ``k x k`` grid of points inside each pixel, float (H, W) in [0, 1] (``dtype``, default
    float32). Rows are processed in chunks, so 4096^2 masks fit in memory.
    """
    fn = "rasterize"
    shapes = _check_shapes(fn, shapes)
    if len(tuple(shape)) != 2:
        raise ValueError(f"{fn}: shape must be (H, W), got {shape!r}")
    h, w = (_checks.check_positive_int(fn, "shape", int(s)) for s in shape)
    sub = _checks.check_positive_int(fn, "supersample", supersample)
    dt = _out_dtype(fn, dtype)
    return _rasterize(shapes, (h, w), sub, dt)


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _rasterize(shapes: tuple[Any, ...], hw: tuple[int, int], sub: int, dt: Any) -> jax.Array:
    pts = _pixel_points(hw, sub, dt)

    def inside(p):
        acc = None
        for s in shapes:
            i = _sdf_art.inside_one(s, p)
            acc = i if acc is None else acc | i
        return acc

    inside = _sdf_art.map_rows(inside, pts, chunk_points=max(1, (1 << 16) // (sub * sub)))
    if sub == 1:
        return inside[..., 0]
    return jnp.mean(inside.astype(dt), axis=-1)


# ---------------------------------------------------------------------------- encoding


def _check_encode(fn: str, src_shape: tuple[int, int], out_shape: Any, spread: Any, bits: Any):
    try:
        out = tuple(int(s) for s in out_shape)
    except TypeError:
        raise TypeError(f"{fn}: out_shape must be a pair of ints (h, w), got {out_shape!r}") from None
    if len(out) != 2 or min(out) < 1:
        raise ValueError(f"{fn}: out_shape must be a pair of positive ints (h, w), got {out_shape!r}")
    if src_shape is not None and (out[0] > src_shape[0] or out[1] > src_shape[1]):
        raise ValueError(f"{fn}: out_shape must not be larger than the source {src_shape}, got {out}")
    _checks.check_positive(fn, "spread", spread)
    if bits is not None:
        if isinstance(bits, bool) or not isinstance(bits, (int, np.integer)):
            raise TypeError(f"{fn}: bits must be an int in 1..16 or None, got {bits!r}")
        if not 1 <= bits <= 16:
            raise ValueError(f"{fn}: bits must be in 1..16 or None, got {bits}")
    return out


def _to_texture(d: jax.Array, spread: Any, bits: int | None) -> jax.Array:
    """Signed distance in output texels -> stored value ``clamp(0.5 + d/(2 spread))``,
    quantised to ``bits`` (round to nearest of 2^bits - 1 steps)."""
    s = jnp.asarray(spread, d.dtype)
    a = jnp.clip(0.5 + d / (2 * s), 0.0, 1.0)
    if bits is None:
        return a
    levels = jnp.asarray(2**bits - 1, d.dtype)
    return jnp.round(a * levels) / levels


def _sample_centres(field: jax.Array, out_shape: tuple[int, int]) -> jax.Array:
    """Bilinear samples of a hi-res (H, W[, C]) field at the output texel centres: hi
    index ``(j + 0.5) R - 0.5``, ``R = H / h`` (docs/references.md#signed-distance-fields)."""
    uv = _texture.uv_grid(out_shape[0], out_shape[1], dtype=field.dtype)
    return _texture.sample(field, uv, filter="linear", wrap="clamp")


def encode(
    mask: jax.Array, out_shape: Sequence[int], *, spread: Any, bits: int | None = 8, dtype: Any = None
) -> jax.Array:
    """SDF texture of a high-resolution binary mask (Green 2007; docs/references.md#signed-distance-fields).

    The exact signed distance of ``mask`` (:func:`signed_distance`, half-pixel corrected,
    measured in *output texels*: ``sampling = (h/H, w/W)``) is sampled bilinearly at the
    output texel centres, clamped to ``+-spread`` texels and stored as ``0.5 + d / (2
    spread)`` in [0, 1] (the edge is 0.5), quantised to ``bits`` (``None``: unquantised).

    Args:
      mask: (H, W) bool, ``True`` inside.
      out_shape: ``(h, w)``, at most ``(H, W)``.
      spread: distance range in output texels (> 0): effects reach at most this far.
      bits: quantisation, 1..16 or ``None`` (default 8, an 8-bit texture channel).
      dtype: float dtype of the texture (default float32; float64 under x64).
    Returns:
      (h, w) texture in [0, 1].
    """
    fn = "encode"
    mask = _check_mask(fn, mask)
    out = _check_encode(fn, mask.shape, out_shape, spread, bits)
    dt = _out_dtype(fn, dtype)
    return _encode_mask(mask, jnp.asarray(spread, dt), out, bits, dt)


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def _encode_mask(mask, spread, out, bits, dt):
    sampling = (out[0] / mask.shape[0], out[1] / mask.shape[1])
    sd = signed_distance(mask, sampling=sampling, dtype=dt)
    limit = 2 * spread + 1
    d = _sample_centres(jnp.clip(sd, -limit, limit), out)
    return _to_texture(d, spread, bits)


def _edge_offset(gx: jax.Array, gy: jax.Array, a: jax.Array) -> jax.Array:
    """Distance from a pixel centre to an edge crossing it with coverage ``a`` and edge
    normal ``(gx, gy)`` (pixels; + when the centre is outside). Gustavson & Strand 2011
    ("Anti-aliased Euclidean distance transform", ``edgedf``)."""
    gx, gy = jnp.abs(gx), jnp.abs(gy)
    n2 = gx * gx + gy * gy
    ok = n2 > 0
    n = jnp.sqrt(jnp.where(ok, n2, jnp.ones_like(n2)))
    gx, gy = jnp.where(ok, gx / n, jnp.ones_like(gx)), jnp.where(ok, gy / n, jnp.zeros_like(gy))
    hi, lo = jnp.maximum(gx, gy), jnp.minimum(gx, gy)
    diag = lo > 0
    hi_s = jnp.where(diag, hi, jnp.ones_like(hi))
    a1 = 0.5 * lo / hi_s

    def sq(x):
        pos = x > 0
        return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, jnp.ones_like(x))), jnp.zeros_like(x))

    low_part = 0.5 * (hi + lo) - sq(2 * hi * lo * a)
    mid_part = (0.5 - a) * hi
    high_part = -0.5 * (hi + lo) + sq(2 * hi * lo * (1 - a))
    df = jnp.where(a < a1, low_part, jnp.where(a < 1 - a1, mid_part, high_part))
    return jnp.where(diag, df, 0.5 - a)


def encode_coverage(coverage: jax.Array, out_shape: Sequence[int], *, spread: Any, bits: int | None = 8) -> jax.Array:
    """SDF texture of a high-resolution anti-aliased (coverage) image, with sub-pixel
    edge seeds (Gustavson & Strand 2011).

    Edge pixels (partial coverage, or a side of a hard 0/1 step) are the seeds. Each
    pixel takes its nearest seed ``s`` (exact Euclidean feature transform) and the
    distance ``|p - s| + edgedf(p - s, c_s)``: the seed's coverage places the edge inside
    the seed pixel along the direction from the seed (the local 3x3 gradient at the seed
    itself). The sign is ``coverage >= 0.5``. Then as :func:`encode`.

    Args:
      coverage: (H, W) float in [0, 1] (values outside are clipped).
      out_shape, spread, bits: as :func:`encode`.
    Returns:
      (h, w) texture in [0, 1], ``coverage``'s dtype.
    """
    fn = "encode_coverage"
    _checks.check_floating(fn, "coverage", coverage)
    _checks.check_ndim(fn, "coverage", coverage, (2,), what="(H, W)")
    c = jnp.clip(jnp.asarray(coverage), 0.0, 1.0)
    out = _check_encode(fn, c.shape, out_shape, spread, bits)
    return _encode_coverage(c, jnp.asarray(spread, c.dtype), out, bits)


@functools.partial(jax.jit, static_argnums=(2, 3))
def _encode_coverage(c, spread, out, bits):
    dt = c.dtype
    inside = c >= 0.5
    pad = jnp.pad(inside, 1, mode="edge")
    h, w = c.shape
    differs = jnp.zeros_like(inside)
    for di, dj in ((0, 1), (2, 1), (1, 0), (1, 2)):
        differs = differs | (pad[di : di + h, dj : dj + w] != inside)
    seeds = ((c > 0) & (c < 1)) | differs
    cp = jnp.pad(c, 1, mode="edge")
    r2 = jnp.asarray(math.sqrt(2.0), dt)

    def at(di, dj):
        return cp[1 + di : 1 + di + h, 1 + dj : 1 + dj + w]

    gx = (at(-1, 1) + r2 * at(0, 1) + at(1, 1)) - (at(-1, -1) + r2 * at(0, -1) + at(1, -1))
    gy = (at(1, -1) + r2 * at(1, 0) + at(1, 1)) - (at(-1, -1) + r2 * at(-1, 0) + at(-1, 1))
    dist, (rows, cols) = _edt_batch(seeds[None], None, dt, feature=True)
    dist, rows, cols = dist[0], rows[0], cols[0]
    any_seed = jnp.any(seeds)
    ii = jnp.arange(h, dtype=jnp.int32)[:, None]
    jj = jnp.arange(w, dtype=jnp.int32)[None, :]
    rows = jnp.where(any_seed, jnp.clip(rows, 0, h - 1), ii)
    cols = jnp.where(any_seed, jnp.clip(cols, 0, w - 1), jj)
    vy, vx = (ii - rows).astype(dt), (jj - cols).astype(dt)
    at_seed = (vy == 0) & (vx == 0)
    cs = c[rows, cols]
    ex = jnp.where(at_seed, gx[rows, cols], vx)
    ey = jnp.where(at_seed, gy[rows, cols], vy)
    df = _edge_offset(ex, ey, cs)
    far = jnp.asarray(4 * max(h, w), dt)
    base = jnp.where(any_seed, jnp.minimum(dist, far), far)
    sd = jnp.where(inside, base - df, -base - df)
    sy, sx = out[0] / h, out[1] / w
    sd = sd * jnp.asarray(math.sqrt(sy * sx), dt)
    limit = 2 * spread + 1
    d = _sample_centres(jnp.clip(sd, -limit, limit), out)
    return _to_texture(d, spread, bits)


def encode_shapes(
    shapes: Any,
    out_shape: Sequence[int],
    *,
    spread: Any,
    bits: int | None = 8,
    channels: int = 1,
    dtype: Any = None,
) -> jax.Array:
    """SDF texture of vector ``shapes`` (art space ``[0, 1]^2`` onto the texture), exact.

    ``channels=1``: the exact signed distance at each texel centre. ``channels=3``: the
    multi-channel (MSDF, Chlumsky 2015) encoding: each polygon edge has two of three
    channels (adjacent edges share one), each channel stores the signed distance to the
    *line* of its nearest edge, and :func:`render` takes the median, which keeps corners
    sharp where one channel rounds them (docs/references.md#signed-distance-fields). Circles give the same value in
    all channels. Distances are in output texels (a square texture keeps art space
    isotropic; circles need one). Then clamped to ``+-spread`` and quantised as
    :func:`encode`.

    Args:
      shapes: a :class:`Circle`/:class:`Polygon` or a sequence (their union).
      out_shape: ``(h, w)`` of the texture.
      spread, bits: as :func:`encode`.
      channels: 1 (SDF) or 3 (MSDF, median of three).
      dtype: float dtype (default float32).
    Returns:
      (h, w) or (h, w, 3) texture in [0, 1]; differentiable in the shapes' coordinates
      (before quantisation: pass ``bits=None`` for gradients).
    """
    fn = "encode_shapes"
    shapes = _check_shapes(fn, shapes)
    out = _check_encode(fn, None, out_shape, spread, bits)
    _checks.check_choice(fn, "channels", channels, (1, 3))
    dt = _out_dtype(fn, dtype)
    h, w = out
    if h != w and any(isinstance(s, Circle) for s in shapes):
        raise ValueError(f"{fn}: circles need a square out_shape (isotropic texels), got {out}")
    return _encode_shapes(shapes, jnp.asarray(spread, dt), out, bits, channels, dt)


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5))
def _encode_shapes(shapes, spread, out, bits, channels, dt):
    h, w = out
    pts = _pixel_points(out, 1, dt)[:, :, 0]
    scale = jnp.asarray(math.sqrt(h * w), dt)
    if channels == 1:
        d = shape_distance(shapes, pts)
    else:
        per = []
        for s in shapes:
            if isinstance(s, Polygon):
                per.append(_sdf_art.polygon_msdf(s, pts))
            else:
                per.append(jnp.broadcast_to(_sdf_art.circle_distance(s, pts)[..., None], pts.shape[:2] + (3,)))
        d = per[0]
        for p in per[1:]:
            d = jnp.maximum(d, p)
    return _to_texture(d * scale, spread, bits)


def decode(values: jax.Array, *, spread: Any, combine: str | None = None) -> jax.Array:
    """Signed distance in texels (positive inside) from SDF texture values:
    ``(a - 0.5) 2 spread`` after combining channels.

    Args:
      values: (...) single-channel values, or (..., C) with ``combine``.
      spread: the spread the texture was encoded with (texels).
      combine: ``None`` (values are single-channel), ``"median"``
        (MSDF, C = 3), ``"min"`` (intersection, AND) or ``"max"`` (union, OR).
    Returns:
      (...) distances, ``values``' dtype.
    """
    fn = "decode"
    _checks.check_floating(fn, "values", values)
    values = jnp.asarray(values)
    a = _combine(fn, values, combine)
    return (a - 0.5) * (2 * jnp.asarray(spread, values.dtype))


def _combine(fn: str, v: jax.Array, combine: str | None) -> jax.Array:
    if combine is None:
        return v
    _checks.check_choice(fn, "combine", combine, ("median", "min", "max"))
    if combine == "median":
        _checks.check_trailing(fn, "values", v, 3)
        return median3(v)
    return jnp.min(v, axis=-1) if combine == "min" else jnp.max(v, axis=-1)


# ---------------------------------------------------------------------------- rendering


class SDFStyle(eqx.Module):
    """Look of an SDF glyph (Green 2007 §3-4). Differentiable fields (Python numbers or
    arrays; colours are *straight* (not premultiplied) RGBA in [0, 1]):

      color:           fill colour, default opaque white ``(1, 1, 1, 1)``.
      dilate:          moves the edge outwards by this distance (bold; negative thins),
                       default 0.
      softness:        extra edge blur, the width of the alpha ramp added to the
                       anti-aliasing width, default 0 (soft edges).
      outline_inner:   width of the outline band inside the edge, default 0.
      outline_outer:   width of the outline band outside the edge, default 0.
      outline_color:   default opaque black.
      glow_width:      outer glow, fading with a smoothstep over this distance outside
                       the glyph (and its outline), default 0.
      glow_color:      default ``(1, 0.8, 0.2, 0)``: alpha 0, no glow.
      shadow_offset:   drop shadow displacement ``(du, dv)`` in texture uv, default
                       ``(0.02, 0.03)``.
      shadow_softness: width of the shadow's alpha ramp, default 1.
      shadow_color:    default ``(0, 0, 0, 0)``: alpha 0, no shadow.
      aa_width:        anti-aliasing ramp in *screen pixels* (1 = a box filter over a
                       pixel, exact coverage of a straight edge), default 1.

    Distances and widths are in texels of the SDF texture, or in screen pixels with
    ``render(..., units="pixels")``. Concrete widths are checked (>= 0).
    """

    color: Any = (1.0, 1.0, 1.0, 1.0)
    dilate: Any = 0.0
    softness: Any = 0.0
    outline_inner: Any = 0.0
    outline_outer: Any = 0.0
    outline_color: Any = (0.0, 0.0, 0.0, 1.0)
    glow_width: Any = 0.0
    glow_color: Any = (1.0, 0.8, 0.2, 0.0)
    shadow_offset: Any = (0.02, 0.03)
    shadow_softness: Any = 1.0
    shadow_color: Any = (0.0, 0.0, 0.0, 0.0)
    aa_width: Any = 1.0

    def __check_init__(self):
        for name in ("softness", "outline_inner", "outline_outer", "glow_width", "shadow_softness", "aa_width"):
            _checks.check_positive("SDFStyle", name, getattr(self, name), allow_zero=True)
        for name in ("color", "outline_color", "glow_color", "shadow_color"):
            if np.shape(getattr(self, name)) != (4,):
                raise ValueError(f"SDFStyle: {name} must be RGBA (4,), got shape {np.shape(getattr(self, name))}")
        if np.shape(self.shadow_offset) != (2,):
            raise ValueError(f"SDFStyle: shadow_offset must be (2,), got shape {np.shape(self.shadow_offset)}")


def _is_zero(x: Any) -> bool:
    """True when ``x`` is concretely 0 (a layer that can be left out of the program)."""
    c = _concrete(x)
    return c is not None and bool(np.all(c == 0))


def _concrete(x: Any, dtype: Any = np.float64) -> np.ndarray | None:
    try:
        return np.asarray(x, dtype)
    except Exception:  # a tracer
        return None


def effect_reach(params: SDFStyle = SDFStyle()) -> Any:
    """How far from the edge, in the style's distance units, the effects of ``params``
    read the distance field: ``max(outline_inner - dilate, dilate + outline_outer +
    max(glow_width, shadow_softness / 2 if a shadow is drawn)) + softness / 2``.

    A texture encoded with ``spread`` represents distances up to ``spread`` texels only;
    beyond, the field saturates and the effect is clipped (:func:`render` checks this).
    Returns a scalar (a Python-convertible array when the fields are concrete).
    """
    names = (
        "shadow_color",
        "shadow_softness",
        "glow_color",
        "glow_width",
        "dilate",
        "outline_outer",
        "outline_inner",
        "softness",
    )
    vals = [_concrete(getattr(params, k)) for k in names]
    xp = np if all(v is not None for v in vals) else jnp  # numpy: decided at trace time
    f = dict(zip(names, vals, strict=False)) if xp is np else {k: jnp.asarray(getattr(params, k)) for k in names}
    shadow = xp.where(f["shadow_color"][3] > 0, 0.5 * f["shadow_softness"], 0.0)
    glow = xp.where(f["glow_color"][3] > 0, f["glow_width"], 0.0)
    outer = f["dilate"] + f["outline_outer"] + xp.maximum(glow, shadow)
    inner = f["outline_inner"] - f["dilate"]
    return xp.maximum(xp.maximum(inner, outer), 0.0) + 0.5 * f["softness"]


def _ramp(d: jax.Array, width: jax.Array) -> jax.Array:
    """Coverage of an edge at signed distance ``d`` by a ramp of ``width`` (0: a step)."""
    ok = width > 0
    safe = jnp.where(ok, width, jnp.ones_like(width))
    return jnp.where(ok, jnp.clip(d / safe + 0.5, 0.0, 1.0), (d >= 0).astype(d.dtype))


def _smoothstep(e0: jax.Array, e1: jax.Array, x: jax.Array) -> jax.Array:
    span = e1 - e0
    ok = span > 0
    t = jnp.clip((x - e0) / jnp.where(ok, span, jnp.ones_like(span)), 0.0, 1.0)
    return jnp.where(ok, t * t * (3 - 2 * t), (x >= e1).astype(x.dtype))


def _lead(v: jax.Array, ndim: int) -> jax.Array:
    """``v`` with leading unit axes up to ``ndim`` (explicit broadcasting)."""
    return v.reshape((1,) * (ndim - v.ndim) + v.shape)


def over(top: jax.Array, bottom: jax.Array) -> jax.Array:
    """Porter-Duff "over" of premultiplied colours: ``top + (1 - top_alpha) bottom``.

    ``top`` is (..., 4) premultiplied RGBA; ``bottom`` is (..., 4) premultiplied RGBA or
    (..., 3) opaque RGB (then the result is (..., 3)). Used to composite :func:`render`
    and :func:`decal` output onto a frame.
    """
    fn = "over"
    _checks.check_floating(fn, "top", top)
    _checks.check_floating(fn, "bottom", bottom)
    _checks.check_trailing(fn, "top", top, 4)
    top, bottom = jnp.asarray(top), jnp.asarray(bottom)
    if bottom.shape[-1] not in (3, 4):
        raise ValueError(f"{fn}: bottom must be (..., 3) RGB or (..., 4) RGBA, got shape {bottom.shape}")
    rest = 1 - top[..., 3:4]
    return top[..., : bottom.shape[-1]] + rest * bottom


def _texel_scale(duv_dx: jax.Array, duv_dy: jax.Array, tex_hw: tuple[int, int]) -> jax.Array:
    """Texels per screen pixel ``max(|J e_x|, |J e_y|)`` (the mip-LOD footprint)."""
    size = _lead(jnp.asarray([tex_hw[1], tex_hw[0]], duv_dx.dtype), duv_dx.ndim)
    a = jnp.sum((duv_dx * size) ** 2, axis=-1)
    b = jnp.sum((duv_dy * size) ** 2, axis=-1)
    r2 = jnp.maximum(a, b)
    ok = r2 > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, r2, jnp.ones_like(r2))), jnp.zeros_like(r2))


def render(
    texture: jax.Array,
    uv: jax.Array,
    duv_dx: jax.Array | None = None,
    duv_dy: jax.Array | None = None,
    params: SDFStyle = SDFStyle(),
    *,
    spread: Any,
    combine: str | None = None,
    units: str = "texels",
    pixels_per_texel: Any = None,
    wrap: str = "clamp",
    check_spread: bool = True,
) -> jax.Array:
    """Alpha-tested magnification of an SDF texture with anti-aliasing and effects
    (Green 2007; docs/references.md#signed-distance-fields). Returns premultiplied RGBA (..., 4).

    The texture is fetched bilinearly (linear data) with :func:`jaxfx.texture.sample`;
    channels are combined (``combine``: median for MSDF, min/max) and decoded to the
    signed distance ``d`` in texels. Without screen-space information the result is the
    plain alpha test ``d >= 0`` (a > 0.5). Anti-aliasing needs one of:

    * ``duv_dx``, ``duv_dy`` (..., 2): uv change per screen pixel (exact ones from
      :func:`jaxfx.texture.uv_derivatives`, i.e. ``jax.jvp`` of the uv mapping). The
      screen-space gradient of ``d`` is then exact, ``jax.jvp`` of the fetch along them,
      and alpha is a ramp of ``aa_width`` pixels over ``d / |grad d|`` (the pixel
      distance to the edge; GPU shaders approximate ``|grad d|`` with ``fwidth``).
    * ``pixels_per_texel`` (scalar or (...)): a given magnification; ``d`` in pixels is
      ``d * pixels_per_texel``.

    Effects (:class:`SDFStyle`): soft edges, an outline band, an outer glow and a drop
    shadow (a second lookup at ``uv - shadow_offset``), composited shadow < glow <
    outline < fill with "over". Widths are in texels, or in screen pixels with
    ``units="pixels"`` (converted per pixel with the texel footprint, which needs
    ``duv_dx``/``duv_dy`` or ``pixels_per_texel``).

    Spread: an effect reaching further than ``spread`` texels from the edge would read a
    saturated field. With ``check_spread`` (default) that is reported, not silently
    clipped: a ``ValueError`` at trace time when the widths (and, for pixel units, the
    screen scale) are concrete, else an ``equinox.error_if`` runtime error under ``jit``;
    only pixels whose uv lies inside the texture count. :func:`effect_reach` gives the
    reach of a style.

    Args:
      texture: (h, w) or (h, w, C) SDF texture in [0, 1] (:func:`encode`, ...).
      uv: (..., 2) texture coordinates of each output pixel.
      duv_dx, duv_dy: optional (..., 2) screen-space uv derivatives.
      params: :class:`SDFStyle`.
      spread: the spread the texture was encoded with (texels, > 0).
      combine: channel combination (see :func:`decode`); default: none for one channel,
        ``"median"`` for three.
      units: ``"texels"`` or ``"pixels"`` for the style's widths.
      pixels_per_texel: screen magnification when no derivatives are given.
      wrap: texture wrap mode (``"border"`` for decals: outside is far outside).
      check_spread: report effects wider than the spread (see above).
    Returns:
      (..., 4) premultiplied RGBA, the texture's dtype; differentiable in the texture,
      uv, the derivatives and the style.
    """
    fn = "render"
    texture = _checks.check_image(fn, texture, "texture")
    uv = _checks.check_uv(fn, uv)
    dt = texture.dtype
    if uv.dtype != dt:
        raise TypeError(f"{fn}: uv must have the texture's dtype {dt}, got {uv.dtype}")
    _checks.check_choice(fn, "units", units, ("texels", "pixels"))
    _checks.check_positive(fn, "spread", spread)
    channels = 1 if texture.ndim == 2 else texture.shape[2]
    if combine is None:
        if channels == 3:
            combine = "median"
        elif channels != 1:
            raise ValueError(
                f"{fn}: combine must be given for a texture with {channels} channels ('median', 'min' or 'max')"
            )
    tex = texture[..., 0] if (texture.ndim == 3 and channels == 1) else texture
    if (duv_dx is None) != (duv_dy is None):
        raise ValueError(f"{fn}: give both duv_dx and duv_dy or neither")
    have_derivs = duv_dx is not None
    if have_derivs:
        for name, dv in (("duv_dx", duv_dx), ("duv_dy", duv_dy)):
            _checks.check_floating(fn, name, dv)
            _checks.check_shape(fn, name, dv, uv.shape)
        duv_dx, duv_dy = jnp.asarray(duv_dx, dt), jnp.asarray(duv_dy, dt)
    if have_derivs and pixels_per_texel is not None:
        raise ValueError(f"{fn}: give duv_dx/duv_dy or pixels_per_texel, not both")
    if units == "pixels" and not have_derivs and pixels_per_texel is None:
        raise ValueError(f"{fn}: units='pixels' needs duv_dx/duv_dy or pixels_per_texel")
    if pixels_per_texel is not None:
        _checks.check_positive(fn, "pixels_per_texel", pixels_per_texel)
    glow_on = not _is_zero(params.glow_color[3]) and not _is_zero(params.glow_width)
    shadow_on = not _is_zero(params.shadow_color[3])
    # the spread check, decided at trace time where the numbers are known
    runtime_check = False
    if check_spread:
        reach, s = _concrete(effect_reach(params)), _concrete(spread)
        scale = (
            1.0
            if units == "texels"
            else (
                None
                if have_derivs
                else _concrete(1 / np.asarray(pixels_per_texel, np.float64))
                if _concrete(pixels_per_texel) is not None
                else None
            )
        )
        if reach is not None and float(reach) == 0:
            pass
        elif reach is not None and s is not None and scale is not None:
            r = np.asarray(reach * scale)
            if np.any(r > s * (1 + 1e-6)):
                valid = _concrete(jnp.all((uv >= 0) & (uv <= 1), axis=-1), bool)
                if valid is None:
                    runtime_check = True
                elif np.any(valid & (r > s * (1 + 1e-6))):
                    raise ValueError(
                        f"{fn}: the effects of params reach up to {float(np.max(r)):.4g} texels from the edge, "
                        f"beyond the encoded spread {float(s):.4g}; encode with a larger spread or narrow "
                        "the outline/glow/shadow/softness"
                    )
        else:
            runtime_check = True
    arrays = {k: jnp.asarray(getattr(params, k), dt) for k in _STYLE_FIELDS}
    ppt = None if pixels_per_texel is None else jnp.asarray(pixels_per_texel, dt)
    return _render_core(
        tex,
        uv,
        duv_dx,
        duv_dy,
        ppt,
        arrays,
        jnp.asarray(spread, dt),
        combine=combine,
        units=units,
        wrap=wrap,
        glow_on=glow_on,
        shadow_on=shadow_on,
        runtime_check=runtime_check,
    )


_STYLE_FIELDS = (
    "color",
    "outline_color",
    "glow_color",
    "shadow_color",
    "dilate",
    "softness",
    "outline_inner",
    "outline_outer",
    "glow_width",
    "shadow_softness",
    "aa_width",
    "shadow_offset",
)
_WIDTHS = ("dilate", "softness", "outline_inner", "outline_outer", "glow_width", "shadow_softness")


@functools.partial(jax.jit, static_argnames=("combine", "units", "wrap", "glow_on", "shadow_on", "runtime_check"))
def _render_core(tex, uv, duv_dx, duv_dy, ppt, p, spread, *, combine, units, wrap, glow_on, shadow_on, runtime_check):
    """The arithmetic of :func:`render` (jitted: one compile per shape, also for eager
    callers; inlined into an enclosing jit)."""
    dt = tex.dtype
    s2 = 2 * spread

    def distance(uv):
        v = _texture.sample(tex, uv, filter="linear", wrap=wrap, border=0.0)
        return (_combine("render", v, combine) - 0.5) * s2

    if duv_dx is not None:
        # one fetch, two exact directional derivatives: jax.linearize shares the primal
        # (measured faster than two jax.jvp calls and than a vmap over the tangents)
        d, along = jax.linearize(distance, uv)
        dd_dx, dd_dy = along(duv_dx), along(duv_dy)
        rho = _texel_scale(duv_dx, duv_dy, tex.shape[:2])  # texels per pixel
        # |grad d| in texels per pixel; it vanishes on ridges of the field (the middle of
        # a stroke) and where it saturates: a floor of 1e-3 rho keeps it smooth (no switch
        # to another width, so alpha stays continuous in the texture) and non-zero
        g2 = dd_dx * dd_dx + dd_dy * dd_dy + (1e-3 * rho) ** 2
        ok = g2 > 0
        aa = p["aa_width"] * jnp.where(ok, jnp.sqrt(jnp.where(ok, g2, jnp.ones_like(g2))), jnp.zeros_like(g2))
    else:
        d = distance(uv)
        if ppt is not None:
            rho = 1 / ppt
            aa = p["aa_width"] * rho
        else:
            rho = None
            aa = jnp.zeros((), dt)
    to_tex = rho if units == "pixels" else jnp.ones((), dt)
    d_shadow = distance(uv - _lead(p["shadow_offset"], uv.ndim)) if shadow_on else None

    def compose(d, aa, to_tex, d_shadow):
        w = {k: p[k] * to_tex for k in _WIDTHS}
        de = d + w["dilate"]
        width = aa + w["softness"]
        outer = _ramp(de + w["outline_outer"], width)
        inner = _ramp(de - w["outline_inner"], width)
        # fill and outline share the coverage `outer`; the fill's share of it is inner /
        # outer (1 without an outline band: the outline colour never shows at a plain
        # edge). Layers stay separate (...) planes (docs/performance.md#planes-not-channels) until the final stack.
        has = outer > 0
        share = jnp.where(has, inner / jnp.where(has, outer, jnp.ones_like(outer)), jnp.zeros_like(outer))
        fc, oc = p["color"], p["outline_color"]
        alpha = (oc[3] + share * (fc[3] - oc[3])) * outer
        rgb = [(oc[c] + share * (fc[c] - oc[c])) * alpha for c in range(3)]
        below = []  # (premultiplied rgb planes, alpha plane), top to bottom
        if glow_on:
            glow = p["glow_color"][3] * _smoothstep(-(w["outline_outer"] + w["glow_width"]), -w["outline_outer"], de)
            below.append(([p["glow_color"][c] * glow for c in range(3)], glow))
        if shadow_on:
            ds = d_shadow + w["dilate"] + w["outline_outer"]
            shadow = p["shadow_color"][3] * _ramp(ds, width + w["shadow_softness"])
            below.append(([p["shadow_color"][c] * shadow for c in range(3)], shadow))
        for lrgb, la in below:  # "over": top + (1 - top alpha) bottom
            rest = 1 - alpha
            rgb = [rgb[c] + rest * lrgb[c] for c in range(3)]
            alpha = alpha + rest * la
        return jnp.stack(rgb + [alpha], axis=-1)

    # the fetched planes get buffers of their own: otherwise XLA:CPU fuses the gathers
    # into each of the 4 interleaved output channels (measured 10x slower at 1080p)
    out = own_buffer(compose, d, aa, to_tex, d_shadow)
    if runtime_check:
        style = SDFStyle(**{k: p[k] for k in _STYLE_FIELDS})
        reach = jnp.asarray(effect_reach(style), dt) * to_tex
        valid = jnp.all((uv >= 0) & (uv <= 1), axis=-1)
        bad = jnp.any((reach > spread * (1 + 1e-6)) & valid)
        out = eqx.error_if(
            out,
            bad,
            "render: the effects of params reach beyond the encoded spread; encode with a larger spread "
            "or narrow the outline/glow/shadow/softness",
        )
    return out


def decal_transform(center: Any, size: Any, *, rotation: Any = 0.0, dtype: Any = None) -> jax.Array:
    """Affine map (2, 3) from a surface's uv to decal uv for a decal centred at ``center``
    (2,) in surface uv, ``size`` (2,) its extent ``(du, dv)`` in surface uv, turned by
    ``rotation`` radians (counter-clockwise in uv): ``decal_uv = A @ (uv, 1)`` with
    ``A = [R(-rotation) / size | 0.5 - R(-rotation) center / size]``. Differentiable.
    """
    dt = _out_dtype("decal_transform", dtype)
    c, s = jnp.asarray(center, dt), jnp.asarray(size, dt)
    if c.shape != (2,) or s.shape != (2,):
        raise ValueError(f"decal_transform: center and size must be (2,), got {c.shape} and {s.shape}")
    _checks.check_positive("decal_transform", "size", size)
    th = jnp.asarray(rotation, dt)
    cos, sin = jnp.cos(th), jnp.sin(th)
    rot = jnp.stack([jnp.stack([cos, sin]), jnp.stack([-sin, cos])])  # R(-theta)
    lin = rot / s[:, None]
    return jnp.concatenate([lin, (0.5 - lin @ c)[:, None]], axis=1)


@jax.jit
def _decal_uv(suv, a, duv_dx, duv_dy):
    """Decal uv and its screen derivatives from surface uv (quad differences if None)."""
    if duv_dx is None:
        duv_dx, duv_dy = _texture.uv_derivatives_quad(suv)

    def apply(v, offset):  # (H, W, 2) -> A[:, :2] v (+ A[:, 2]), as planes
        x, y = v[..., 0], v[..., 1]
        return jnp.stack(
            [a[0, 0] * x + a[0, 1] * y + offset * a[0, 2], a[1, 0] * x + a[1, 1] * y + offset * a[1, 2]], axis=-1
        )

    return apply(suv, 1), apply(duv_dx, 0), apply(duv_dy, 0)


def decal(
    texture: jax.Array,
    surface_uv: jax.Array,
    transform: jax.Array,
    mask: jax.Array | None = None,
    duv_dx: jax.Array | None = None,
    duv_dy: jax.Array | None = None,
    params: SDFStyle = SDFStyle(),
    *,
    spread: Any,
    combine: str | None = None,
    units: str = "texels",
    check_spread: bool = True,
) -> jax.Array:
    """An SDF decal on a surface, per screen pixel, ready to composite (:func:`over`).

    ``surface_uv`` is the per-pixel uv of the surface (a G-buffer's ``uv``, (H, W, 2));
    ``transform`` (2, 3) (:func:`decal_transform`) maps it to decal uv, where the decal
    is ``[0, 1]^2``; outside it the texture reads 0 (far outside: transparent,
    ``wrap="border"``). Anti-aliasing uses the screen-space derivatives of the decal uv:
    ``transform[:, :2]`` times the surface's ``duv_dx``/``duv_dy`` when given (exact, e.g.
    from :func:`jaxfx.texture.uv_derivatives`), else finite differences over 2 x 2 pixel
    quads as a GPU computes them (:func:`jaxfx.texture.uv_derivatives_quad`). ``mask``
    (H, W) bool (the G-buffer's mask, or ``prim_id == k`` for one primitive) zeroes
    the decal elsewhere. Magnifications from below 1 to 64x and more stay sharp (the
    alpha test on the interpolated distance, Green 2007).

    Args:
      texture: (h, w) or (h, w, C) SDF texture.
      surface_uv: (H, W, 2) surface uv.
      transform: (2, 3) surface uv -> decal uv.
      mask: optional (H, W) bool.
      duv_dx, duv_dy: optional (H, W, 2) surface uv derivatives per pixel.
      params, spread, combine, units, check_spread: as :func:`render`.
    Returns:
      (H, W, 4) premultiplied RGBA, the texture's dtype.
    """
    fn = "decal"
    _checks.check_floating(fn, "surface_uv", surface_uv)
    _checks.check_ndim(fn, "surface_uv", surface_uv, (3,), what="(H, W, 2)")
    _checks.check_trailing(fn, "surface_uv", surface_uv, 2)
    _checks.check_floating(fn, "transform", transform)
    _checks.check_shape(fn, "transform", transform, (2, 3))
    texture = _checks.check_image(fn, texture, "texture")
    dt = texture.dtype
    suv = jnp.asarray(surface_uv, dt)
    a = jnp.asarray(transform, dt)
    if (duv_dx is None) != (duv_dy is None):
        raise ValueError(f"{fn}: give both duv_dx and duv_dy or neither")
    if duv_dx is not None:
        duv_dx, duv_dy = jnp.asarray(duv_dx, dt), jnp.asarray(duv_dy, dt)
    uv, ddx, ddy = _decal_uv(suv, a, duv_dx, duv_dy)

    def shade(uv, ddx, ddy):
        return render(
            texture,
            uv,
            ddx,
            ddy,
            params,
            spread=spread,
            combine=combine,
            units=units,
            wrap="border",
            check_spread=check_spread,
        )

    # decal uv in buffers of their own: XLA:CPU would otherwise recompute the affine map
    # (and the quad differences) inside every gather tap and tangent (measured 2x)
    out = own_buffer(shade, uv, ddx, ddy)
    if mask is not None:
        _checks.check_shape(fn, "mask", mask, suv.shape[:2])
        out = jnp.where(jnp.asarray(mask)[..., None], out, jnp.zeros_like(out))
    return out
