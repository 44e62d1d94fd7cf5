"""Machinery shared by the SSAO estimators of :mod:`jaxfx.effects.ssao` (private).

Everything here works on separate ``(H, W)`` planes (x, y, z of positions and normals),
never on xyz-last arrays (docs/performance.md#planes-not-channels), and in *radius units*: depths and positions are
divided by the estimator's view-space radius before any sample is taken, so every length
parameter (bias, epsilon, falloff distances) is relative to the radius and scaling the scene
and the radius together changes nothing.

Projection conventions follow :mod:`jaxfx.camera`: the focal length in pixels is
``f = H / (2 tan(fov_y / 2))`` for both axes; view point ``(X, Y, Z)`` at depth ``d = -Z``
lands at continuous pixel coordinates ``(col, row) = (W/2 + f X/d, H/2 - f Y/d)`` (pixel
``(i, j)`` covers ``[j, j+1) x [i, i+1)``, its centre at ``(j + 0.5, i + 0.5)``).

Off-screen policy: sample pixel indices are *clamped* to the image (the border pixel is
fetched, a real point of the scene, so it can only under-occlude); nothing ever wraps.
Sky pixels are fetched as a point very far along their ray (``SKY_FACTOR`` times the
farthest surface), so they never occlude: depth tests see them behind every sample and
every falloff gives them weight 0.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks

NOISES = ("tile4", "hilbert", "random")
SKY_FACTOR = 1e3

# 4x4 Bayer (ordered-dither) matrix: every rotation of the 16 appears once per tile.
_BAYER4 = np.array([[0, 8, 2, 10], [12, 4, 14, 6], [3, 11, 1, 9], [15, 7, 13, 5]], np.float64)


def _hilbert_index(n: int) -> np.ndarray:
    """Index of every cell of an ``n x n`` (power of two) grid along the Hilbert curve,
    shape (n, n) indexed [row, col] (the classic xy -> d conversion)."""
    idx = np.zeros((n, n), np.int64)
    for y in range(n):
        for x in range(n):
            rx = ry = 0
            d = 0
            xx, yy = x, y
            s = n // 2
            while s > 0:
                rx = 1 if (xx & s) > 0 else 0
                ry = 1 if (yy & s) > 0 else 0
                d += s * s * ((3 * rx) ^ ry)
                if ry == 0:  # rotate the quadrant
                    if rx == 1:
                        xx, yy = s - 1 - xx, s - 1 - yy
                    xx, yy = yy, xx
                s //= 2
            idx[y, x] = d
    return idx


def _noise_tables() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    a4 = (_BAYER4 + 0.5) / 16.0
    b4 = np.mod(4.0 * a4, 1.0)  # (a, b) pairs stratified 16 x 4 over the tile
    h = _hilbert_index(64).astype(np.float64)
    # XeGTAO: R2 sequence indexed by the Hilbert index of (x, y) mod 64
    ah = np.mod(0.5 + h * 0.75487766624669276005, 1.0)
    bh = np.mod(0.5 + h * 0.5698402909980532659114, 1.0)
    return {"tile4": (a4, b4), "hilbert": (ah, bh)}


# kind -> (a, b) noise planes of one period: (4, 4) for tile4, (64, 64) for hilbert
TABLES = _noise_tables()


def _tile(table: np.ndarray, height: int, width: int, dtype: Any) -> jax.Array:
    th, tw = table.shape
    reps = (-(-height // th), -(-width // tw))
    return jnp.tile(jnp.asarray(table, dtype), reps)[:height, :width]


class Noise(NamedTuple):
    """Per-pixel noise planes ``a`` (rotation / slice angle) and ``b`` (step jitter) in
    [0, 1), and where they came from (a table name, or None for a key)."""

    a: jax.Array
    b: jax.Array
    table: str | None

    def rotation(self, scale: float) -> tuple[jax.Array, jax.Array]:
        """``(cos, sin)`` planes of the angle ``2 pi scale a``. For the tables they are
        tabulated in numpy and tiled (XLA:CPU evaluates sin/cos/atan2 as scalar library
        calls, ~40x slower than an add); for key noise they are computed."""
        if self.table is None:
            angle = (2.0 * math.pi * scale) * self.a
            return jnp.cos(angle), jnp.sin(angle)
        h, w = self.a.shape
        ta = TABLES[self.table][0] * (2.0 * math.pi * scale)
        return _tile(np.cos(ta), h, w, self.a.dtype), _tile(np.sin(ta), h, w, self.a.dtype)


def noise(fn: str, kind: str, key: Any, shape: tuple[int, int], dtype: Any) -> Noise:
    """The noise planes of ``kind`` ("tile4", "hilbert" or "random" with ``key``) for a
    frame of ``shape``; deterministic for a given kind and key."""
    _checks.check_choice(fn, "noise", kind, NOISES)
    if kind == "random":
        if key is None:
            raise ValueError(f"{fn}: noise='random' needs a PRNG key, got key=None")
        ab = jax.random.uniform(key, (2,) + tuple(shape), dtype)
        return Noise(ab[0], ab[1], None)
    if key is not None:
        raise ValueError(f"{fn}: a key is only used with noise='random', got noise={kind!r} and a key")
    ta, tb = TABLES[kind]
    return Noise(_tile(ta, *shape, dtype), _tile(tb, *shape, dtype), kind)


# ---------------------------------------------------------------------------------------
# vectorisable inverse trigonometry (XLA:CPU's atan2/asin are scalar calls)


def _atan_coefficients(degree: int) -> np.ndarray:
    """Odd polynomial ``atan(t) ~ t sum c_i t^(2i)`` on [0, 1], fitted once by least squares
    (relative error) on Chebyshev nodes. Max abs error: degree 9 2.1e-9, degree 7 8.8e-8
    (below float32's rounding of angles up to pi/2, 1.2e-7)."""
    k = np.arange(2000)
    t = 0.5 - 0.5 * np.cos(np.pi * (k + 0.5) / 2000)
    basis = np.stack([t ** (2 * i) for i in range(degree + 1)], axis=-1)
    c, *_ = np.linalg.lstsq(basis, np.arctan(t) / t, rcond=None)
    return c


_ATAN = _atan_coefficients(9)
_ATAN32 = _atan_coefficients(7)


def _atan_poly(t: jax.Array) -> jax.Array:
    """``atan(t)`` for ``t`` in [0, 1] (coefficients by dtype: float32 needs fewer)."""
    coef = _ATAN32 if t.dtype == jnp.float32 else _ATAN
    t2 = t * t
    poly = jnp.zeros_like(t) + coef[-1]
    for c in coef[-2::-1]:
        poly = poly * t2 + c
    return t * poly


# Floor under the arguments of rsqrt / reciprocals / sqrt taken with ``max`` instead of a
# double ``where``: one op instead of three, and the derivative at the floor (floor^-1.5,
# floor^-2) still fits in float32, so clamped pixels get a zero, finite gradient.
FLOOR = 1e-18


_PAIR_FLOOR = 1e-12  # 1/floor^3 (the reciprocal's derivative at both floors) fits in float32


def atan2_right_pair(y1: jax.Array, x1: jax.Array, y2: jax.Array, x2: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(arctan2(y1, x1), arctan2(y2, x2))`` for ``x1, x2 >= 0`` (right half-plane, so
    ``|angle| <= pi/2``), with one shared reciprocal instead of two divides. Abs error
    < 3e-9 in float64, 1.2e-7 in float32 (the polynomial's; smooth and vectorised, unlike
    XLA:CPU's atan2). A pair with ``max(|y|, x)`` under 1e-12 (a degenerate pixel) gets an
    inexact but finite angle, with finite gradients, and does not disturb the other pair."""
    a1, a2 = jnp.abs(y1), jnp.abs(y2)
    h1 = jnp.maximum(jnp.maximum(a1, x1), _PAIR_FLOOR)
    h2 = jnp.maximum(jnp.maximum(a2, x2), _PAIR_FLOOR)
    r = 1.0 / (h1 * h2)
    out = []
    for y, a, x, t in ((y1, a1, x1, jnp.minimum(a1, x1) * h2 * r), (y2, a2, x2, jnp.minimum(a2, x2) * h1 * r)):
        v = _atan_poly(t)
        v = jnp.where(a > x, 0.5 * math.pi - v, v)
        out.append(jnp.where(y < 0, -v, v))
    return out[0], out[1]


# ---------------------------------------------------------------------------------------
# smooth forms of hard comparisons (softness 0 -> exactly the hard form)


def is_hard(softness: Any) -> bool:
    """True when ``softness`` is the Python number 0: the hard program is compiled."""
    return isinstance(softness, (int, float)) and not isinstance(softness, bool) and softness == 0


def check_softness(fn: str, softness: Any) -> None:
    if isinstance(softness, bool):
        raise TypeError(f"{fn}: softness must be a number >= 0 or a scalar array, got {softness!r}")
    if isinstance(softness, (int, float)):
        if not (softness >= 0 and math.isfinite(softness)):
            raise ValueError(f"{fn}: softness must be a finite number >= 0, got {softness!r}")
        return
    if np.ndim(softness) != 0:
        raise ValueError(f"{fn}: softness must be a scalar, got shape {np.shape(softness)}")
    _checks.check_positive(fn, "softness", softness, allow_zero=True)


def step(x: jax.Array, softness: Any) -> jax.Array:
    """Heaviside ``x > 0`` as 0/1, or ``sigmoid(x / softness)`` for softness > 0."""
    hard = (x > 0).astype(x.dtype)
    if is_hard(softness):
        return hard
    t = jnp.asarray(softness, x.dtype)
    on = t > 0
    return jnp.where(on, jax.nn.sigmoid(x / jnp.where(on, t, 1.0)), hard)


def relu(x: jax.Array, softness: Any) -> jax.Array:
    """``max(x, 0)``, or ``softness * softplus(x / softness)`` for softness > 0."""
    hard = jnp.maximum(x, 0.0)
    if is_hard(softness):
        return hard
    t = jnp.asarray(softness, x.dtype)
    on = t > 0
    ts = jnp.where(on, t, 1.0)
    return jnp.where(on, ts * jax.nn.softplus(x / ts), hard)


def smax(a: jax.Array, b: jax.Array, softness: Any) -> jax.Array:
    """``max(a, b)``, or its softplus-smoothed form ``b + relu_soft(a - b)``."""
    if is_hard(softness):
        return jnp.maximum(a, b)
    return b + relu(a - b, softness)


def safe_rsqrt(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(1/sqrt(x), ok)`` with ``ok = x > tiny``; 0 where not ok (double-where)."""
    ok = x > jnp.finfo(x.dtype).tiny
    return jnp.where(ok, jax.lax.rsqrt(jnp.where(ok, x, 1.0)), 0.0), ok


def safe_sqrt(x: jax.Array) -> jax.Array:
    ok = x > jnp.finfo(x.dtype).tiny
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


# ---------------------------------------------------------------------------------------
# the frame: planes in radius units, processed in row tiles

# Pixels per tile: the per-pixel planes of a tile stay in cache while its samples run.
# Measured at 960x540 (scripts/bench_ssao.py): whole frames were 1.3-2x slower, 4k-pixel
# tiles paid for the many more loop launches.
TILE_PIXELS = 16384


class Frame(NamedTuple):
    """One row tile of a frame in radius units (every plane (th, W) unless noted)."""

    z: jax.Array  # depth / radius; sky pixels hold 1 (their output is replaced)
    px: jax.Array  # view-space position (px, py, -z)
    py: jax.Array
    nx: jax.Array  # unit view-space normal
    ny: jax.Array
    nz: jax.Array
    sky: jax.Array  # bool
    row: jax.Array  # (th, 1) float row index in the full frame
    col: jax.Array  # (1, W) float column index
    zflat: jax.Array  # (H*W,) the whole frame's depth for fetches, sky = far away
    f: jax.Array  # () focal length in pixels
    height: int  # of the full frame
    width: int

    def pixel_dot(self) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        """Planes ``(A, B, C, p.n)`` with ``q.n = z_q (col_q A - row_q B + C)`` for the point
        ``q`` seen at the centre of pixel (row_q, col_q) with depth z_q (a 3-op dot product)."""
        inv_f = 1.0 / self.f
        a = self.nx * inv_f
        b = self.ny * inv_f
        c = (0.5 - 0.5 * self.width) * a + (0.5 * self.height - 0.5) * b - self.nz
        return a, b, c, self.px * self.nx + self.py * self.ny - self.z * self.nz

    def near2(self) -> jax.Array:
        """Squared distance (radius units) below which ``q - p`` is rounding: 1e-3 pixel."""
        return jnp.square(1e-3 / self.f * self.z)


def _pad_rows(x: jax.Array, rows: int) -> jax.Array:
    extra = rows - x.shape[0]
    if extra == 0:
        return x
    return jnp.concatenate([x, jnp.broadcast_to(x[-1:], (extra,) + x.shape[1:])], axis=0)


def tiled(
    kernel: Any,
    depth: jax.Array,
    normal: jax.Array,
    sky: jax.Array,
    radius: jax.Array,
    tan_half_fov: jax.Array,
    planes: tuple[jax.Array, ...],
) -> jax.Array:
    """Run ``kernel(frame_tile, *plane_tiles) -> (th, W)`` over row tiles of the frame and
    return the (H, W) result. ``depth`` (H, W) may hold non-finite sky; ``normal`` (H, W, 3);
    ``planes``: extra per-pixel (H, W) inputs (noise), tiled alongside.

    Tiles of ``TILE_PIXELS`` pixels are processed one after the other (``lax.map``) so the
    sample loop inside a tile reads and writes cache-resident planes instead of streaming
    every per-pixel plane from memory once per sample.
    """
    dtype = depth.dtype
    h, w = depth.shape
    z = jnp.where(sky, 1.0, depth) / radius
    zfar = jnp.max(jnp.where(sky, 0.0, z))
    zsky = jax.lax.stop_gradient(SKY_FACTOR * (zfar + 1.0))
    zflat = jnp.where(sky, zsky, z).reshape(-1)
    f = h / (2.0 * tan_half_fov)
    th = max(1, min(h, TILE_PIXELS // w))
    nt = -(-h // th)
    n = jnp.moveaxis(normal, -1, 0)
    inputs = (z, n[0], n[1], n[2], sky) + tuple(planes)
    tiles = tuple(_pad_rows(x, nt * th).reshape(nt, th, w) for x in inputs)
    col = jnp.arange(w, dtype=dtype)[None, :]
    xc = (col + (0.5 - 0.5 * w)) / f
    local_rows = jnp.arange(th, dtype=dtype)[:, None]

    def one(args):
        t, zt, nxt, nyt, nzt, skyt, *rest = args
        row = local_rows + (t * th).astype(dtype)
        yc = ((0.5 * h - 0.5) - row) / f
        fr = Frame(
            z=zt,
            px=xc * zt,
            py=yc * zt,
            nx=nxt,
            ny=nyt,
            nz=nzt,
            sky=skyt,
            row=row,
            col=col,
            zflat=zflat,
            f=f,
            height=h,
            width=w,
        )
        # A branch XLA does not fold away (the tile index is a loop value): the tile's result
        # gets its own loop fusion, which XLA:CPU splits over both threads, instead of being
        # fused into the map's dynamic-update-slice, which runs on one (measured 1.0 vs 1.9
        # CPU-s per wall-s). Differentiable and vmappable (the predicate is never batched).
        # Reverse mode recomputes each tile's samples instead of storing them for the whole
        # frame (jax.checkpoint): value_and_grad 1.1-1.4x faster at 256x256, forward unchanged.
        return jax.lax.cond(t >= 0, lambda: _remat_kernel(kernel, fr, *rest), lambda: jnp.zeros_like(zt))

    if nt == 1:
        out = one((jnp.asarray(0, jnp.int32),) + tuple(x[0] for x in tiles))[None]
    else:
        out = jax.lax.map(one, (jnp.arange(nt, dtype=jnp.int32),) + tiles)
    return out.reshape(nt * th, w)[:h]


def _remat_kernel(kernel: Any, fr: Frame, *planes: jax.Array) -> jax.Array:
    """``kernel(fr, *planes)`` under :func:`jax.checkpoint` (the frame's static sizes stay
    Python ints: only the arrays are checkpoint arguments)."""
    static = {"height": fr.height, "width": fr.width}
    arrays = fr._replace(height=None, width=None)

    def run(arr: Frame, *ps: jax.Array) -> jax.Array:
        return kernel(arr._replace(**static), *ps)

    return jax.checkpoint(run)(arrays, *planes)


class Fetch(NamedTuple):
    """A scene point fetched at a pixel centre, relative to the receiving pixel ``p``."""

    zs: jax.Array  # its depth (radius units)
    dx: jax.Array  # q - p, view space
    dy: jax.Array
    dz: jax.Array


def fetch(fr: Frame, row: jax.Array, col: jax.Array) -> Fetch:
    """Nearest fetch at integer-valued float pixel indices, clamped to the image (the
    off-screen policy), the point reconstructed at that pixel's centre."""
    h, w = fr.height, fr.width
    row = jnp.clip(row, 0.0, h - 1.0)
    col = jnp.clip(col, 0.0, w - 1.0)
    idx = row.astype(jnp.int32) * w + col.astype(jnp.int32)
    zs = fr.zflat.at[idx].get(mode="promise_in_bounds")
    inv_f = 1.0 / fr.f
    qx = (col * inv_f + (0.5 - 0.5 * w) * inv_f) * zs
    qy = ((0.5 * h - 0.5) * inv_f - row * inv_f) * zs
    return Fetch(zs, qx - fr.px, qy - fr.py, fr.z - zs)


def fetch_projected(fr: Frame, sx: jax.Array, sy: jax.Array, ds: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Depth fetched where the point with screen numerators ``(sx, sy)`` (= ``f x``,
    ``f y``) at depth ``ds`` projects: returns ``(zs, row, col)`` (row/col integer-valued,
    clamped). Points at or behind the camera are pushed to depth 1e-6 (radius units): they
    project off-screen and lie in front of every fetched surface, so they never occlude."""
    h, w = fr.height, fr.width
    inv = 1.0 / jnp.maximum(ds, 1e-6)
    col = jnp.clip(sx * inv + 0.5 * w, 0.0, w - 1.0)
    row = jnp.clip(0.5 * h - sy * inv, 0.0, h - 1.0)
    ci, ri = col.astype(jnp.int32), row.astype(jnp.int32)
    zs = fr.zflat.at[ri * w + ci].get(mode="promise_in_bounds")
    return zs, ri.astype(ds.dtype), ci.astype(ds.dtype)


def offset_fetch(fr: Frame, ox: jax.Array, oy: jax.Array) -> Fetch:
    """Fetch at the receiving pixel plus the screen offset ``(ox, oy)`` pixels (x right,
    y down), snapped to the nearest pixel (as XeGTAO, HBAO and SAO do)."""
    # floor(x + 0.5), not jnp.round: XLA:CPU lowers round-nearest-even to a scalar call
    return fetch(fr, jnp.floor(fr.row + 0.5 + oy), jnp.floor(fr.col + 0.5 + ox))


def elevation(fr: Frame, q: Fetch, near2: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(sin e, |q - p|^2, 1/|q - p|)``: the sine of the elevation of ``q - p`` above the
    receiver's tangent plane, the squared distance (radius units) and its inverse root.
    ``sin e`` is 0 for points of the same plane and for the receiving pixel itself (offsets
    under ``near2`` are rounding, not direction)."""
    d2 = q.dx * q.dx + q.dy * q.dy + q.dz * q.dz
    ok = d2 > near2
    inv = jnp.where(ok, jax.lax.rsqrt(jnp.where(ok, d2, 1.0)), 0.0)
    dn = q.dx * fr.nx + q.dy * fr.ny + q.dz * fr.nz
    return dn * inv, d2, inv


def tangent_frame(fr: Frame, c: jax.Array, s: jax.Array) -> tuple[tuple[jax.Array, ...], tuple[jax.Array, ...]]:
    """Tangent ``t`` and bitangent ``b`` planes around the normal, rotated by the angle with
    cosine ``c`` and sine ``s`` (per pixel). Built with the branchless orthonormal basis of
    Duff et al. (2017)."""
    nx, ny, nz = fr.nx, fr.ny, fr.nz
    sign = jnp.where(nz >= 0, 1.0, -1.0).astype(nz.dtype)
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    t0 = (1.0 + sign * nx * nx * a, sign * b, -sign * nx)
    b0 = (b, sign + ny * ny * a, -ny)
    t = tuple(c * u + s * v for u, v in zip(t0, b0, strict=False))
    bt = tuple(c * v - s * u for u, v in zip(t0, b0, strict=False))
    return t, bt


def radical_inverse(i: np.ndarray, base: int) -> np.ndarray:
    """Van der Corput radical inverse of non-negative integers ``i`` in ``base``."""
    i = np.asarray(i, np.int64).copy()
    out = np.zeros(i.shape, np.float64)
    scale = 1.0 / base
    while np.any(i > 0):
        out += (i % base) * scale
        i //= base
        scale /= base
    return out
