"""The exact geometry of the vector shapes (private to :mod:`jaxfx.effects.sdf`; the public
names are re-exported by :mod:`jaxfx.effects.sdf.art`). See docs/references.md#signed-distance-fields.

Shapes live in *art space* ``[0, 1]^2``: ``x`` along a texture's columns (u), ``y`` down
its rows (v). Their signed distances (positive inside) are exact: a :class:`Circle` in
closed form, a :class:`Polygon` (one or more closed rings, even-odd fill) as the distance
to its nearest edge with the sign of a crossing-number inside test. A tuple of shapes is
their union (its signed distance, the maximum over shapes, is exact where the shapes do
not overlap). Each polygon edge also carries an MSDF colour (Chlumsky 2015): a 3-bit
channel mask, two channels per edge, adjacent edges sharing exactly one, so that the
median of the per-channel pseudo-distances keeps corners sharp.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxfx import _numerics

_CYAN, _MAGENTA, _YELLOW = 0b110, 0b101, 0b011  # bit c set: channel c (R=1, G=2, B=4)
_TIE = 1e-6  # art-space tolerance for "equally near" edges (msdfgen's tie-break)


class Circle(eqx.Module):
    """A disc in art space: ``center`` (2,) ``(x, y)`` and ``radius`` (), art units.

    Signed distance ``radius - |p - center|`` (exact).

    Args:
      center: (2,) float (float32 from Python numbers).
      radius: scalar, finite and > 0.
    Raises:
      TypeError: values that are not numbers.
      ValueError: wrong shapes, non-finite values or a radius <= 0 (concrete values).
    """

    center: Any
    radius: Any

    def __init__(self, center: Any, radius: Any):
        try:
            c = jnp.asarray(center, jnp.float32) if not hasattr(center, "dtype") else jnp.asarray(center)
            r = jnp.asarray(radius, c.dtype)
        except (TypeError, ValueError):
            raise TypeError(f"Circle: center and radius must be numbers, got {center!r} and {radius!r}") from None
        if not jnp.issubdtype(c.dtype, jnp.floating):
            c, r = c.astype(jnp.float32), r.astype(jnp.float32)
        if c.shape != (2,) or r.shape != ():
            raise ValueError(f"Circle: center must be (2,) and radius (), got {c.shape} and {r.shape}")
        cc, rc = _numerics.concrete(c, np.float64), _numerics.concrete(r, np.float64)
        if cc is not None and not np.all(np.isfinite(cc)):
            raise ValueError(f"Circle: center must be finite, got {cc}")
        if rc is not None and not (np.isfinite(rc) and rc > 0):
            raise ValueError(f"Circle: radius must be finite and > 0, got {float(rc)}")
        self.center, self.radius = c, r


def _ring_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _inside_ring(p: np.ndarray, ring: np.ndarray) -> bool:
    a, b = ring, np.roll(ring, -1, axis=0)
    crosses = (a[:, 1] > p[1]) != (b[:, 1] > p[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[:, 0] + (p[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.sum(crosses & (p[0] < x)) % 2)


def _ring_colors(n: int) -> list[int]:
    """Cyclic cyan/magenta/yellow so that every pair of adjacent edges differs."""
    cycle = [_CYAN, _MAGENTA, _YELLOW]
    colors = [cycle[i % 3] for i in range(n)]
    if n % 3 == 1:
        colors[-1] = _MAGENTA
    return colors


def _ring_list(rings: Any) -> list[Any]:
    if isinstance(rings, (str, bytes)):
        raise TypeError(f"Polygon: rings must be a sequence of (N, 2) vertex arrays, got {rings!r}")
    try:
        out = list(rings)
    except TypeError:
        raise TypeError(f"Polygon: rings must be a sequence of (N, 2) vertex arrays, got {rings!r}") from None
    if not out:
        raise ValueError("Polygon: rings must be a non-empty sequence of (N, 2) vertex arrays, got none")
    return out


def _clean_ring(k: int, ring: Any) -> np.ndarray:
    """Ring ``k`` as a float64 (N, 2) array without repeated consecutive vertices, checked."""
    try:
        r = np.asarray(ring, np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"Polygon: ring {k} must be an (N, 2) array of numbers, got {ring!r}") from None
    if r.ndim != 2 or r.shape[1] != 2:
        raise ValueError(
            f"Polygon: ring {k} must be an (N, 2) vertex array (rings is a sequence of rings), got shape {r.shape}"
        )
    if not np.all(np.isfinite(r)):
        raise ValueError(f"Polygon: ring {k} has non-finite vertices")
    keep = np.any(r != np.roll(r, -1, axis=0), axis=1) if len(r) > 1 else np.ones(len(r), bool)  # the last of a run
    r = r[keep] if keep.any() else r[:1]
    if len(r) < 3:
        raise ValueError(
            f"Polygon: ring {k} has {len(r)} distinct consecutive vertices, a ring needs at least 3 (degenerate)"
        )
    if _ring_area(r) == 0.0:
        raise ValueError(f"Polygon: ring {k} has zero area (degenerate: its vertices are collinear)")
    return r


class Polygon(eqx.Module):
    """A polygon in art space: one or more closed rings, filled with the even-odd rule.

    Built from ``rings`` (a sequence of (N_k, 2) vertex lists, finite). Repeated
    consecutive vertices (a closing vertex equal to the first included) are dropped, as
    their zero-length edges bound nothing; a ring left with fewer than 3 distinct vertices
    or with zero area is degenerate and raises ``ValueError``. The rings
    are re-oriented so that the inside lies where ``cross(edge, p - start) > 0`` (outer
    rings positive shoelace area in y-down coordinates, holes negative), which gives the
    per-edge pseudo-distances their sign. Fields: ``edges`` (E, 2, 2) start/end points
    (art units, ``dtype``, default float32), ``colors`` (static tuple of E 3-bit
    MSDF channel masks).

    Args:
      rings: sequence of (N_k, 2) vertex arrays ``(x, y)``, concrete.
      dtype: float dtype of ``edges``.
    Raises:
      TypeError: rings that are not arrays of numbers.
      ValueError: no rings, rings not (N, 2), non-finite vertices, degenerate rings.
    """

    edges: jax.Array
    colors: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, rings: Sequence[Any], *, dtype: Any = jnp.float32):
        np_rings = [_clean_ring(k, r) for k, r in enumerate(_ring_list(rings))]
        edges, colors = [], []
        for k, ring in enumerate(np_rings):
            depth = sum(_inside_ring(ring[0], other) for m, other in enumerate(np_rings) if m != k)
            want_positive = depth % 2 == 0
            if (_ring_area(ring) > 0) != want_positive:
                ring = ring[::-1]
            edges.append(np.stack([ring, np.roll(ring, -1, axis=0)], axis=1))
            colors += _ring_colors(len(ring))
        self.edges = jnp.asarray(np.concatenate(edges), _numerics.output_dtype("Polygon", dtype))
        self.colors = tuple(colors)


def stretched(poly: Polygon, k: jax.Array) -> Polygon:
    """``poly`` with its vertices scaled per axis by ``k = (kx, ky)`` (differentiable in the
    vertices; the edge colours are kept)."""
    return eqx.tree_at(lambda p: p.edges, poly, poly.edges * k.astype(poly.edges.dtype).reshape(1, 1, 2))


def _segment_terms(edges: jax.Array, p: jax.Array):
    """Per edge: true distance, signed pseudo-distance (+ inside) and the crossing flag
    of a ray towards +x, for points p (..., 2); outputs (..., E)."""
    lead = (1,) * (p.ndim - 1)
    a, b = edges[:, 0].reshape(lead + (-1, 2)), edges[:, 1].reshape(lead + (-1, 2))  # (1.., E, 2)
    e = b - a
    q = p[..., None, :] - a  # (..., E, 2)
    len2 = jnp.sum(e * e, axis=-1)
    # a zero-length edge (vertices moved together under a transform) is its start point
    t = jnp.clip(_numerics.safe_divide(jnp.sum(q * e, axis=-1), len2), 0.0, 1.0)
    dist = _numerics.safe_norm(q - t[..., None] * e)
    cross = e[..., 0] * q[..., 1] - e[..., 1] * q[..., 0]
    inv, _ = _numerics.safe_rsqrt(len2)
    pseudo = cross * inv
    crossing = _crossings(a, b, p)
    return dist, pseudo, crossing, t


def _crossings(a: jax.Array, b: jax.Array, p: jax.Array) -> jax.Array:
    """Edges (1.., E, 2) crossed by the ray from each point (..., 2) towards +x."""
    py, px = p[..., None, 1], p[..., None, 0]
    straddle = (a[..., 1] > py) != (b[..., 1] > py)
    ey = b[..., 1] - a[..., 1]
    dy = jnp.where(straddle, ey, jnp.ones_like(ey))
    return straddle & (px < a[..., 0] + (py - a[..., 1]) * (b[..., 0] - a[..., 0]) / dy)


def inside_one(shape: Any, p: jax.Array) -> jax.Array:
    """Exact inside test (even-odd crossings; open disc) of points (..., 2)."""
    if isinstance(shape, Circle):
        q = p - shape.center.astype(p.dtype).reshape((1,) * (p.ndim - 1) + (2,))
        r = shape.radius.astype(p.dtype)
        return jnp.sum(q * q, axis=-1) < r * r
    lead = (1,) * (p.ndim - 1)
    edges = shape.edges.astype(p.dtype)
    a, b = edges[:, 0].reshape(lead + (-1, 2)), edges[:, 1].reshape(lead + (-1, 2))
    return (jnp.sum(_crossings(a, b, p), axis=-1) % 2) == 1


def polygon_distance(poly: Polygon, p: jax.Array) -> jax.Array:
    """Exact signed distance (+ inside) from points ``p`` (..., 2) to ``poly``; (...)."""
    dist, _, crossing, _ = _segment_terms(poly.edges.astype(p.dtype), p)
    d = jnp.min(dist, axis=-1)
    inside = (jnp.sum(crossing, axis=-1) % 2) == 1
    return jnp.where(inside, d, -d)


def circle_distance(c: Circle, p: jax.Array) -> jax.Array:
    """Exact signed distance (+ inside) from points ``p`` (..., 2) to the disc ``c``."""
    centre = c.center.astype(p.dtype).reshape((1,) * (p.ndim - 1) + (2,))
    return c.radius.astype(p.dtype) - _numerics.safe_norm(p - centre)


def shape_distance_one(shape: Any, p: jax.Array) -> jax.Array:
    if isinstance(shape, Circle):
        return circle_distance(shape, p)
    if isinstance(shape, Polygon):
        return polygon_distance(shape, p)
    raise TypeError(f"shape_distance: shapes must be Circle or Polygon, got {type(shape).__name__}")


def polygon_msdf(poly: Polygon, p: jax.Array) -> jax.Array:
    """Per-channel signed pseudo-distances (..., 3) of the MSDF encoding of ``poly``.

    Channel c takes the nearest edge among those whose colour has bit c (ties between
    edges meeting at a vertex go to the one seen more squarely, as in msdfgen) and
    stores the signed distance to that edge's line. Where the median of the three has
    the wrong sign the exact distance goes to all channels (msdfgen's sign correction).
    """
    dist, pseudo, crossing, t = _segment_terms(poly.edges.astype(p.dtype), p)
    inside = (jnp.sum(crossing, axis=-1) % 2) == 1
    true = jnp.where(inside, jnp.min(dist, axis=-1), -jnp.min(dist, axis=-1))
    # squareness: |pseudo| / dist is 1 when the nearest point is inside the edge
    obliq = jnp.where(dist > 0, jnp.abs(pseudo) / jnp.where(dist > 0, dist, 1.0), 1.0)
    colors = np.asarray(poly.colors)
    chans = []
    for c in range(3):
        sel = jnp.asarray((colors >> c) & 1 == 1).reshape((1,) * (p.ndim - 1) + (-1,))
        big = jnp.asarray(jnp.finfo(p.dtype).max, p.dtype)
        dc = jnp.where(sel, dist, big)
        best = jnp.min(dc, axis=-1, keepdims=True)
        near = dc <= best + _TIE
        score = jnp.where(near, obliq, -1.0)
        k = jnp.argmax(score, axis=-1)
        chans.append(jnp.take_along_axis(pseudo, k[..., None], axis=-1)[..., 0])
    ch = jnp.stack(chans, axis=-1)
    med = median3(ch)
    wrong = (med > 0) != (true > 0)
    return jnp.where(wrong[..., None], true[..., None], ch)


def median3(v: jax.Array) -> jax.Array:
    """Median of the last axis of size 3: ``max(min(r, g), min(max(r, g), b))``.

    Args:
      v: (..., 3) array.
    Returns:
      (...) medians, ``v``'s dtype (exact in every dtype).
    Raises:
      ValueError: ``v`` without a trailing axis of size 3.
    """
    if np.ndim(v) == 0 or np.shape(v)[-1] != 3:
        raise ValueError(f"median3: v must have a trailing axis of size 3, got shape {np.shape(v)}")
    v = jnp.asarray(v)
    r, g, b = v[..., 0], v[..., 1], v[..., 2]
    return jnp.maximum(jnp.minimum(r, g), jnp.minimum(jnp.maximum(r, g), b))


def map_rows(fn, points: jax.Array, *, chunk_points: int = 1 << 16) -> jax.Array:
    """``fn`` over (H, W, 2) points in row chunks (bounds memory at E edges per point)."""
    h, w = points.shape[:2]
    rows = max(1, min(h, chunk_points // max(w, 1)))
    n = -(-h // rows)
    pad = n * rows - h
    pts = jnp.concatenate([points, jnp.broadcast_to(points[-1:], (pad,) + points.shape[1:])]) if pad else points
    out = lax.map(fn, pts.reshape((n, rows) + points.shape[1:]))
    return out.reshape((n * rows,) + out.shape[2:])[:h]


def check_shapes(fn: str, shapes: Any) -> tuple[Any, ...]:
    """``shapes`` (one shape or a sequence) as a non-empty tuple of :class:`Circle` /
    :class:`Polygon`; ``TypeError`` naming ``fn`` otherwise."""
    if isinstance(shapes, (Circle, Polygon)):
        return (shapes,)
    try:
        shapes = tuple(shapes)
    except TypeError:
        shapes = None
    if not shapes or not all(isinstance(s, (Circle, Polygon)) for s in shapes):
        raise TypeError(f"{fn}: shapes must be a Circle, a Polygon or a non-empty sequence of them, got {shapes!r}")
    return shapes


def pixel_points(shape: tuple[int, int], sub: int, dtype: Any) -> jax.Array:
    """Art-space sample points (H, W, sub*sub, 2): a ``sub x sub`` grid inside each pixel."""
    h, w = shape
    o = (jnp.arange(sub, dtype=dtype) + 0.5) / sub
    x = (jnp.arange(w, dtype=dtype)[:, None] + o[None, :]) / w  # (W, sub)
    y = (jnp.arange(h, dtype=dtype)[:, None] + o[None, :]) / h  # (H, sub)
    xx = jnp.broadcast_to(x[None, :, None, :], (h, w, sub, sub))
    yy = jnp.broadcast_to(y[:, None, :, None], (h, w, sub, sub))
    return jnp.stack([xx, yy], axis=-1).reshape(h, w, sub * sub, 2)
