"""Vector art for SDF textures: :class:`Circle` and :class:`Polygon` in art space
``[0, 1]^2`` (``x`` along a texture's columns, ``y`` down its rows, as uv), their exact signed
distances (positive inside), per-channel MSDF distances, rasterization, and the built-in
glyph-like test shapes (docs/references.md#signed-distance-fields).

A :class:`Circle` has its distance in closed form; a :class:`Polygon` (closed rings, even-odd
fill) the distance to its nearest edge with the sign of a crossing-number inside test. A
sequence of shapes is their union: its signed distance, the maximum over the shapes, is exact
where they do not overlap.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks, _numerics
from jaxfx.effects.sdf import _shapes
from jaxfx.effects.sdf._shapes import Circle, Polygon, median3

__all__ = [
    "Circle",
    "Polygon",
    "GLYPHS",
    "glyph",
    "corners",
    "shape_distance",
    "msdf_distance",
    "rasterize",
    "median3",
]


def _rot_rect(cx: float, cy: float, length: float, width: float, angle_deg: float) -> np.ndarray:
    a = np.deg2rad(angle_deg)
    d, n = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    c = np.array([cx, cy])
    hl, hw = 0.5 * length, 0.5 * width
    return np.stack([c - hl * d - hw * n, c + hl * d - hw * n, c + hl * d + hw * n, c - hl * d + hw * n])


def _art() -> dict[str, Any]:
    return {
        "disc": Circle((0.5, 0.5), 0.36),
        "diamond": Polygon([[(0.5, 0.12), (0.86, 0.5), (0.5, 0.88), (0.14, 0.5)]]),
        # apex angle 2 atan(0.18 / 0.78) = 26 degrees
        "triangle": Polygon([[(0.5, 0.1), (0.68, 0.88), (0.32, 0.88)]]),
        # 0.06 wide: 3.8 texels of a 64^2 texture
        "bar": Polygon([_rot_rect(0.5, 0.5, 0.74, 0.06, 30.0)]),
        "A": Polygon(
            [
                [
                    (0.42, 0.12),
                    (0.58, 0.12),
                    (0.86, 0.88),
                    (0.70, 0.88),
                    (0.6263, 0.68),
                    (0.3737, 0.68),
                    (0.30, 0.88),
                    (0.14, 0.88),
                ],
                [(0.5, 0.3372), (0.5747, 0.54), (0.4253, 0.54)],
            ]
        ),
        "E": Polygon(
            [
                [
                    (0.2, 0.12),
                    (0.8, 0.12),
                    (0.8, 0.26),
                    (0.36, 0.26),
                    (0.36, 0.43),
                    (0.72, 0.43),
                    (0.72, 0.57),
                    (0.36, 0.57),
                    (0.36, 0.74),
                    (0.8, 0.74),
                    (0.8, 0.88),
                    (0.2, 0.88),
                ]
            ]
        ),
        "K": Polygon(
            [
                [
                    (0.18, 0.12),
                    (0.34, 0.12),
                    (0.34, 0.44),
                    (0.66, 0.12),
                    (0.86, 0.12),
                    (0.49, 0.48),
                    (0.86, 0.88),
                    (0.66, 0.88),
                    (0.40, 0.58),
                    (0.34, 0.64),
                    (0.34, 0.88),
                    (0.18, 0.88),
                ]
            ]
        ),
        "Z": Polygon(
            [
                [
                    (0.2, 0.12),
                    (0.8, 0.12),
                    (0.8, 0.25),
                    (0.41, 0.75),
                    (0.8, 0.75),
                    (0.8, 0.88),
                    (0.2, 0.88),
                    (0.2, 0.75),
                    (0.59, 0.25),
                    (0.2, 0.25),
                ]
            ]
        ),
    }


GLYPHS = ("disc", "diamond", "triangle", "bar", "A", "E", "K", "Z")


def glyph(name: str) -> Any:
    """A built-in glyph-like test shape in art space ``[0, 1]^2`` (no font files needed).

    Names (:data:`GLYPHS`): ``"disc"`` (radius 0.36), ``"diamond"``, ``"triangle"`` (apex
    angle 26 degrees), ``"bar"`` (0.06 wide, rotated 30 degrees), and the letters ``"A"``
    (with a hole), ``"E"``, ``"K"``, ``"Z"`` drawn from polygons. All keep a margin of at
    least 0.1 to the border, room for a spread of 6 texels on a 64^2 texture.

    Args:
      name: one of :data:`GLYPHS`.
    Returns:
      a :class:`Circle` or :class:`Polygon`.
    Raises:
      ValueError: an unknown name.
    """
    if not isinstance(name, str) or name not in GLYPHS:
        raise ValueError(f"glyph: name must be one of {GLYPHS}, got {name!r}")
    return _art()[name]


def corners(shape: Any) -> np.ndarray:
    """The vertices of a shape's corners, art units.

    Args:
      shape: a :class:`Polygon` (its edges' start points) or a :class:`Circle` (none).
    Returns:
      (K, 2) float64 numpy array of ``(x, y)``.
    Raises:
      TypeError: ``shape`` is neither.
    """
    if isinstance(shape, Polygon):
        return np.asarray(shape.edges[:, 0], np.float64)
    if isinstance(shape, Circle):
        return np.zeros((0, 2))
    raise TypeError(f"corners: shape must be a Circle or a Polygon, got {type(shape).__name__}")


def _check_points(fn: str, points: Any) -> jax.Array:
    points = jnp.asarray(_checks.as_array(fn, "points", points))
    _checks.check_floating(fn, "points", points)
    _checks.check_trailing(fn, "points", points, 2)
    return points


def shape_distance(shapes: Any, points: jax.Array) -> jax.Array:
    """Exact signed distance (positive inside, art units) from ``points`` to the union of
    ``shapes``: the maximum of the shapes' signed distances, exact where they do not overlap.

    Args:
      shapes: a :class:`Circle` / :class:`Polygon` or a non-empty sequence of them.
      points: (..., 2) art-space points ``(x, y)``, float (array-likes accepted).
    Returns:
      (...) distances, ``points``' dtype (half precision computed in float32);
      differentiable in the points and in the shapes' vertices, centres and radii.
    Raises:
      TypeError: ``shapes`` are not shapes, or ``points`` are not floats.
      ValueError: ``points`` without a trailing axis of size 2.
    """
    fn = "shape_distance"
    shapes = _shapes.check_shapes(fn, shapes)
    points = _check_points(fn, points)
    return _shape_distance(shapes, points.astype(_numerics.compute_dtype(points.dtype))).astype(points.dtype)


@jax.jit
def _shape_distance(shapes: tuple[Any, ...], p: jax.Array) -> jax.Array:
    """The union's distance (jitted: one compile per shapes and points shape, also eagerly)."""
    d = None
    for s in shapes:
        ds = _shapes.shape_distance_one(s, p)
        d = ds if d is None else jnp.maximum(d, ds)
    return d


def msdf_distance(shapes: Any, points: jax.Array) -> jax.Array:
    """Per-channel multi-channel (MSDF, Chlumsky 2015) signed distances of ``shapes``.

    Each polygon edge has two of three channels (adjacent edges share one); channel ``c``
    takes the nearest edge among those of its colour and stores the signed distance to
    that edge's *line*; where the median of the three has the wrong sign the exact
    distance goes to all channels. Circles give their exact distance in all channels; a
    union takes the channel-wise maximum. :func:`median3` of the result is the decoded
    distance (docs/references.md#signed-distance-fields).

    Args:
      shapes: a :class:`Circle` / :class:`Polygon` or a non-empty sequence of them.
      points: (..., 2) art-space points, float.
    Returns:
      (..., 3) distances (positive inside), ``points``' dtype.
    Raises:
      TypeError, ValueError: as :func:`shape_distance`.
    """
    fn = "msdf_distance"
    shapes = _shapes.check_shapes(fn, shapes)
    points = _check_points(fn, points)
    return _msdf_distance(shapes, points.astype(_numerics.compute_dtype(points.dtype))).astype(points.dtype)


@jax.jit
def _msdf_distance(shapes: tuple[Any, ...], p: jax.Array) -> jax.Array:
    d = None
    for s in shapes:
        if isinstance(s, Polygon):
            ds = _shapes.polygon_msdf(s, p)
        else:
            ds = jnp.broadcast_to(_shapes.circle_distance(s, p)[..., None], p.shape[:-1] + (3,))
        d = ds if d is None else jnp.maximum(d, ds)
    return d


def rasterize(shapes: Any, shape: Sequence[int], *, supersample: int = 1, dtype: Any = None) -> jax.Array:
    """Rasterize vector ``shapes`` onto an (H, W) pixel grid covering art space ``[0, 1]^2``.

    ``supersample=1``: the exact inside test at each pixel centre ``((j + 0.5)/W,
    (i + 0.5)/H)``, a bool (H, W) mask. ``supersample=k > 1``: coverage, the fraction of a
    ``k x k`` grid of points inside each pixel. Rows are processed in chunks, so 4096^2
    masks fit in memory.

    Args:
      shapes: a :class:`Circle` / :class:`Polygon` or a non-empty sequence (their union).
      shape: ``(H, W)``, positive integers.
      supersample: points per pixel side, an integer in 1..64.
      dtype: float dtype of the coverage (default float32; ignored for the bool mask).
    Returns:
      (H, W) bool mask (``supersample=1``) or coverage in [0, 1] of ``dtype``.
    Raises:
      TypeError: bad shapes, a non-integer size or ``supersample``, a bad ``dtype``.
      ValueError: ``shape`` not a pair of positive integers, ``supersample`` above 64, or
        2^31 sample points or more.
    """
    fn = "rasterize"
    shapes = _shapes.check_shapes(fn, shapes)
    if isinstance(shape, (str, bytes)) or np.ndim(shape) != 1 or len(tuple(shape)) != 2:
        raise ValueError(f"{fn}: shape must be (H, W), got {shape!r}")
    h, w = (_checks.check_positive_int(fn, "shape", s) for s in shape)
    sub = _checks.check_positive_int(fn, "supersample", supersample)
    if sub > 64:
        raise ValueError(f"{fn}: supersample must be at most 64 (4096 points per pixel), got {sub}")
    if h * w * sub * sub >= 2**31:
        raise ValueError(f"{fn}: shape {(h, w)} x supersample^2 = {h * w * sub * sub} points, must be below 2^31")
    dt = _numerics.output_dtype(fn, dtype)
    out = _rasterize(shapes, (h, w), sub, _numerics.compute_dtype(dt))
    return out if sub == 1 else out.astype(dt)


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _rasterize(shapes: tuple[Any, ...], hw: tuple[int, int], sub: int, dt: Any) -> jax.Array:
    pts = _shapes.pixel_points(hw, sub, dt)

    def inside(p):
        acc = None
        for s in shapes:
            i = _shapes.inside_one(s, p)
            acc = i if acc is None else acc | i
        return acc

    inside = _shapes.map_rows(inside, pts, chunk_points=max(1, (1 << 16) // (sub * sub)))
    if sub == 1:
        return inside[..., 0]
    return jnp.mean(inside.astype(dt), axis=-1)
