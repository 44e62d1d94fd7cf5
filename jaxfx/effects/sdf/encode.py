"""SDF textures from masks, coverage images and vector art, and their decoding
(Green 2007; docs/references.md#signed-distance-fields).

A texture stores ``a = clamp(0.5 + d / (2 spread), 0, 1)`` per channel, ``d`` the signed
distance in *output texels* (positive inside); the edge is ``a = 0.5``. Textures are linear
data (never sRGB) and are filtered bilinearly. Half-precision textures are computed in
float32 and converted once.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks, _numerics, distance
from jaxfx import texture as _texture
from jaxfx.effects.sdf import _args, _shapes, art

__all__ = ["encode", "encode_coverage", "encode_shapes", "decode"]


def _check_encode(fn: str, src_shape: tuple[int, int] | None, out_shape: Any, spread: Any, bits: Any):
    if isinstance(out_shape, (str, bytes)) or np.ndim(out_shape) != 1 or len(tuple(out_shape)) != 2:
        raise ValueError(f"{fn}: out_shape must be a pair of positive ints (h, w), got {out_shape!r}")
    out = tuple(_checks.check_positive_int(fn, "out_shape", s) for s in out_shape)
    if src_shape is not None and (out[0] > src_shape[0] or out[1] > src_shape[1]):
        raise ValueError(f"{fn}: out_shape must not be larger than the source {src_shape}, got {out}")
    _args.check_spread(fn, spread)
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
      (h, w) texture in [0, 1], ``dtype``.
    Raises:
      TypeError: a non-bool mask, non-integer ``out_shape`` or ``bits``, a bad ``dtype``.
      ValueError: a mask not (H, W) or empty, ``out_shape`` not positive or larger than
        the mask, ``spread`` not finite and > 0, ``bits`` outside 1..16.
    """
    fn = "encode"
    mask = _numerics.check_mask(fn, mask)
    out = _check_encode(fn, mask.shape, out_shape, spread, bits)
    dt = _numerics.output_dtype(fn, dtype)
    ct = _numerics.compute_dtype(dt)
    return _encode_mask(mask, jnp.asarray(spread, ct), out, bits, ct).astype(dt)


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def _encode_mask(mask, spread, out, bits, dt):
    sampling = (out[0] / mask.shape[0], out[1] / mask.shape[1])
    sd = distance.signed_distance(mask, sampling=sampling, dtype=dt)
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


def _texel_scale(gx: jax.Array, gy: jax.Array, sy: float, sx: float) -> jax.Array:
    """Output texels per source pixel across an edge of source-pixel normal ``(gx, gy)``:
    ``|g| / |S^-1 g|``, ``S = diag(sy, sx)`` (a line ``n.x = c`` keeps its offsets scaled by
    that factor under ``x -> S x``). A zero normal is along x, as :func:`_edge_offset` takes it."""
    if sy == sx:
        return jnp.asarray(sy, gx.dtype)
    ax, ay = jnp.abs(gx), jnp.abs(gy)
    m = jnp.maximum(ax, ay)
    ok = m > 0
    ms = jnp.where(ok, m, jnp.ones_like(m))
    ux, uy = jnp.where(ok, ax / ms, jnp.ones_like(ax)), jnp.where(ok, ay / ms, jnp.zeros_like(ay))
    return jnp.sqrt((ux * ux + uy * uy) / ((ux / sx) ** 2 + (uy / sy) ** 2))


def encode_coverage(coverage: jax.Array, out_shape: Sequence[int], *, spread: Any, bits: int | None = 8) -> jax.Array:
    """SDF texture of a high-resolution anti-aliased (coverage) image, with sub-pixel
    edge seeds (Gustavson & Strand 2011).

    Edge pixels (partial coverage, or a side of a hard 0/1 step between 4-neighbours) are the
    seeds. Each pixel takes its nearest seed ``s`` (exact Euclidean feature transform in the
    output texel metric ``|S v|``, ``S = diag(h/H, w/W)``) and the distance
    ``|S (p - s)| + edgedf(g, c_s) |g| / |S^-1 g|``: the seed's coverage places the edge inside
    the (square) seed pixel across the normal ``g``, the direction from the seed mapped back to
    source pixels (``S^T S (p - s)``; the local 3x3 gradient at the seed itself). Unequal
    reductions of the two axes are measured exactly this way. The sign is
    ``coverage >= 0.5``. Then as :func:`encode`.

    Args:
      coverage: (H, W) float in [0, 1] (values outside are clipped).
      out_shape, spread, bits: as :func:`encode`.
    Returns:
      (h, w) texture in [0, 1], ``coverage``'s dtype.
    Raises:
      TypeError: non-float coverage, and as :func:`encode`.
      ValueError: coverage not (H, W) or empty, and as :func:`encode`.
    """
    fn = "encode_coverage"
    coverage = _args.as_float_array(fn, "coverage", coverage)
    _checks.check_ndim(fn, "coverage", coverage, (2,), what="(H, W)")
    if 0 in coverage.shape:
        raise ValueError(f"{fn}: coverage must have non-zero sizes, got shape {coverage.shape}")
    ct = _numerics.compute_dtype(coverage.dtype)
    c = jnp.clip(coverage.astype(ct), 0.0, 1.0)
    out = _check_encode(fn, c.shape, out_shape, spread, bits)
    return _encode_coverage(c, jnp.asarray(spread, ct), out, bits).astype(coverage.dtype)


@functools.partial(jax.jit, static_argnums=(2, 3))
def _encode_coverage(c, spread, out, bits):
    dt = c.dtype
    inside = c >= 0.5
    h, w = c.shape
    cp = jnp.pad(c, 1, mode="edge")
    # seeds: partial pixels, and the sides of hard 0 / 1 steps between 4-neighbours. Not every
    # pixel whose thresholded neighbour differs: a full pixel beside one of coverage 0.3 had
    # become a seed too, its edge placed at its own border instead of the partial pixel's
    # sub-pixel edge (0.3-0.5 texels off on one side of every anti-aliased edge)
    step = jnp.zeros_like(inside)
    for di, dj in ((0, 1), (2, 1), (1, 0), (1, 2)):
        nb = cp[di : di + h, dj : dj + w]
        step = step | ((c == 0) & (nb == 1)) | ((c == 1) & (nb == 0))
    seeds = ((c > 0) & (c < 1)) | step
    r2 = jnp.asarray(math.sqrt(2.0), dt)

    def at(di, dj):
        return cp[1 + di : 1 + di + h, 1 + dj : 1 + dj + w]

    gx = (at(-1, 1) + r2 * at(0, 1) + at(1, 1)) - (at(-1, -1) + r2 * at(0, -1) + at(1, -1))
    gy = (at(1, -1) + r2 * at(1, 0) + at(1, 1)) - (at(-1, -1) + r2 * at(-1, 0) + at(-1, 1))
    # distances in output texels: the nearest seed under the texel metric S = diag(sy, sx)
    sy, sx = out[0] / h, out[1] / w
    dist, (rows, cols) = distance.feature_transform(~seeds, sampling=(sy, sx), dtype=dt)
    any_seed = jnp.any(seeds)
    ii = jnp.arange(h, dtype=jnp.int32)[:, None]
    jj = jnp.arange(w, dtype=jnp.int32)[None, :]
    rows = jnp.where(any_seed, jnp.clip(rows, 0, h - 1), ii)
    cols = jnp.where(any_seed, jnp.clip(cols, 0, w - 1), jj)
    vy, vx = (ii - rows).astype(dt), (jj - cols).astype(dt)
    at_seed = (vy == 0) & (vx == 0)
    cs = c[rows, cols]
    # the edge's normal in source pixels: the seed's gradient at the seed, elsewhere the
    # texel-space direction S v mapped back, S^T S v (normals transform by S^T)
    ex = jnp.where(at_seed, gx[rows, cols], (sx * sx) * vx)
    ey = jnp.where(at_seed, gy[rows, cols], (sy * sy) * vy)
    df = _edge_offset(ex, ey, cs) * _texel_scale(ex, ey, sy, sx)
    far = jnp.asarray(4 * max(out), dt)
    base = jnp.where(any_seed, jnp.minimum(dist, far), far)
    sd = jnp.where(inside, base - df, -base - df)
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
    all channels. Distances are in output texels along every direction: on a non-square
    texture the art is stretched onto the texel grid before measuring (polygons stay
    polygons; circles need a square texture). Then clamped to ``+-spread`` and quantised as
    :func:`encode`.

    Args:
      shapes: a :class:`~jaxfx.effects.sdf.art.Circle` / :class:`~jaxfx.effects.sdf.art.Polygon` or a
        sequence (their union).
      out_shape: ``(h, w)`` of the texture.
      spread, bits: as :func:`encode`.
      channels: 1 (SDF) or 3 (MSDF, median of three).
      dtype: float dtype (default float32).
    Returns:
      (h, w) or (h, w, 3) texture in [0, 1]; differentiable in the shapes' coordinates
      (before quantisation: pass ``bits=None`` for gradients).
    Raises:
      TypeError: ``shapes`` that are not shapes, and as :func:`encode`.
      ValueError: ``channels`` not 1 or 3, circles on a non-square texture, and as
        :func:`encode`.
    """
    fn = "encode_shapes"
    shapes = _shapes.check_shapes(fn, shapes)
    out = _check_encode(fn, None, out_shape, spread, bits)
    if isinstance(channels, bool) or channels not in (1, 3):
        raise ValueError(f"{fn}: channels must be 1 or 3, got {channels!r}")
    dt = _numerics.output_dtype(fn, dtype)
    ct = _numerics.compute_dtype(dt)
    h, w = out
    if h != w and any(isinstance(s, art.Circle) for s in shapes):
        raise ValueError(f"{fn}: circles need a square out_shape (isotropic texels), got {out}")
    return _encode_shapes(shapes, jnp.asarray(spread, ct), out, bits, channels, ct).astype(dt)


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5))
def _encode_shapes(shapes, spread, out, bits, channels, dt):
    h, w = out
    pts = _shapes.pixel_points(out, 1, dt)[:, :, 0]
    # art space stretched to the texel grid's proportions (x by w / m, y by h / m), so that a
    # distance there times m is in output texels along every direction; polygons stay
    # polygons under the stretch (circles need a square texture, where it is the identity)
    m = max(h, w)
    if h != w:
        k = jnp.asarray([w / m, h / m], dt)
        shapes = tuple(_shapes.stretched(s, k) for s in shapes)
        pts = pts * k.reshape(1, 1, 2)
    d = art.shape_distance(shapes, pts) if channels == 1 else art.msdf_distance(shapes, pts)
    return _to_texture(d * jnp.asarray(m, dt), spread, bits)


def decode(values: jax.Array, *, spread: Any, combine: str | None = None) -> jax.Array:
    """Signed distance in texels (positive inside) from SDF texture values:
    ``(a - 0.5) 2 spread`` after combining channels.

    Args:
      values: (...) single-channel values, or (..., C) with ``combine``.
      spread: the spread the texture was encoded with (texels).
      combine: ``None`` (values are single-channel), ``"median"``
        (MSDF, C = 3), ``"min"`` (intersection, AND) or ``"max"`` (union, OR).
    Returns:
      (...) distances, ``values``' dtype (half precision computed in float32).
    Raises:
      TypeError: non-float values.
      ValueError: ``spread`` not a finite scalar > 0, an unknown ``combine``, values
        without the channel axis ``combine`` needs.
    """
    fn = "decode"
    values = _args.as_float_array(fn, "values", values)
    _args.check_spread(fn, spread)
    ct = _numerics.compute_dtype(values.dtype)
    a = _combine(fn, values.astype(ct), combine)
    return ((a - 0.5) * (2 * jnp.asarray(spread, ct))).astype(values.dtype)


def _combine(fn: str, v: jax.Array, combine: str | None) -> jax.Array:
    if combine is None:
        return v
    _checks.check_choice(fn, "combine", combine, ("median", "min", "max"))
    if v.ndim == 0:
        raise ValueError(f"{fn}: values must be (..., C) to combine channels, got shape ()")
    if combine == "median":
        _checks.check_trailing(fn, "values", v, 3)
        return art.median3(v)
    return jnp.min(v, axis=-1) if combine == "min" else jnp.max(v, axis=-1)
