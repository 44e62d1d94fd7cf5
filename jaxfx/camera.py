"""Pinhole camera: pixel rays, projection between view space and the screen, and
reconstruction of view-space positions and normals from linear depth.

Conventions (docs/design.md#conventions), stated once:

* Right-handed, OpenGL-style. ``f = normalize(target - eye)``, ``r = normalize(f x up)``,
  ``u = r x f``; the view-space axes are ``(r, u, -f)``, so the camera looks down ``-z``.
* ``depth`` is *linear* view-space depth, the distance along ``-z`` (> 0, world units).
  A pixel that sees nothing has ``depth = +inf``.
* Pixel ``(i, j)`` is row ``i`` (row 0 at the top), column ``j``; its centre has
  ``uv = ((j + 0.5) / W, (i + 0.5) / H)`` and NDC
  ``x_ndc = 2(j + 0.5)/W - 1``, ``y_ndc = 1 - 2(i + 0.5)/H``.  The ray through it is
  ``d = normalize(f + x_ndc tan(fov/2) (W/H) r + y_ndc tan(fov/2) u)``.
* Near/far are clip planes on linear depth.

All functions take the camera first and keep the dtype of their array inputs (the camera's
float32 fields are cast to it); float16 and bfloat16 inputs are computed in float32 and the
results rounded to the input dtype (docs/design.md#conventions).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks
from jaxfx._numerics import compute_dtype, cross3, dot3, materialize, normalize3, scaled3, unit3
from jaxfx.texture import uv_grid

__all__ = [
    "Camera",
    "look_at",
    "camera_from_dict",
    "camera_to_dict",
    "ray_directions",
    "view_ray_directions",
    "world_to_view",
    "view_to_world",
    "world_to_view_direction",
    "view_to_world_direction",
    "project",
    "unproject",
    "uv_to_pixel",
    "pixel_to_uv",
    "view_position",
    "pixels_per_unit",
    "normals_from_depth",
    "with_resolution",
]


class Camera(eqx.Module):
    """A pinhole camera as a pytree.

    Array fields (float, world units): ``eye`` (3,), orthonormal ``right``, ``up``,
    ``forward`` (3,) each, ``tan_half_fov`` () = tan(fov_y / 2), ``near`` () and ``far`` ().
    ``width`` and ``height`` (pixels) are static: they fix array shapes.

    Build one with :func:`look_at` or :func:`camera_from_dict`.
    """

    eye: jax.Array
    right: jax.Array
    up: jax.Array
    forward: jax.Array
    tan_half_fov: jax.Array
    near: jax.Array
    far: jax.Array
    width: int = eqx.field(static=True)
    height: int = eqx.field(static=True)

    @property
    def aspect(self) -> float:
        """Width over height (a Python float)."""
        return self.width / self.height

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)``."""
        return (self.height, self.width)


def _vec3(fn: str, name: str, v: Any) -> np.ndarray:
    try:
        arr = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{fn}: {name} must be 3 finite numbers, got {v!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{fn}: {name} must be 3 finite numbers, got {v!r}")
    return arr


def _scalar(fn: str, name: str, v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        raise TypeError(f"{fn}: {name} must be a number, got {v!r}") from None


def look_at(
    eye: Any,
    target: Any,
    up: Any = (0.0, 0.0, 1.0),
    *,
    fov_y_deg: float = 45.0,
    width: int = 256,
    height: int = 256,
    near: float = 0.1,
    far: float = 100.0,
    dtype: Any = jnp.float32,
) -> Camera:
    """Camera at ``eye`` looking at ``target`` with ``up`` as the up hint (docs/design.md#conventions).

    ``fov_y_deg`` is the full vertical field of view in degrees (0 < fov < 180);
    ``width``/``height`` in pixels; ``0 <= near < far`` (finite) are clip distances on linear
    depth. The basis is built in float64 and stored in ``dtype`` (a floating dtype).

    Args:
      eye, target, up: 3 finite numbers each (world units); up must not be parallel to
        ``target - eye``.
      fov_y_deg, width, height, near, far, dtype: as above (keyword-only).
    Returns:
      A :class:`Camera`.
    Raises:
      ValueError: non-finite or degenerate vectors, fov outside (0, 180), bad near/far or sizes.
      TypeError: sizes not integers, vectors, fov, near or far not numbers, a non-floating dtype.

    Example: ``cam = look_at((0, -3, 2), (0, 0, 0), fov_y_deg=45, width=64, height=48)``.
    """
    fn = "look_at"
    dtype = _checks.check_dtype(fn, dtype)
    eye_, target_, up_ = _vec3(fn, "eye", eye), _vec3(fn, "target", target), _vec3(fn, "up", up)
    width = _checks.check_positive_int(fn, "width", width)
    height = _checks.check_positive_int(fn, "height", height)
    fov, near_f, far_f = (_scalar(fn, k, x) for k, x in (("fov_y_deg", fov_y_deg), ("near", near), ("far", far)))
    if not (0.0 < fov < 180.0):
        raise ValueError(f"{fn}: fov_y_deg must be in (0, 180), got {fov_y_deg!r}")
    # finite, as the scene format requires (an infinite far plane had been accepted here and
    # then written as a non-standard JSON Infinity that load_scene rejects)
    if not (0.0 <= near_f < far_f < math.inf):
        raise ValueError(f"{fn}: near and far must satisfy 0 <= near < far < inf, got near={near!r}, far={far!r}")
    f = target_ - eye_
    if np.linalg.norm(f) == 0.0:
        raise ValueError(f"{fn}: target must differ from eye, got both {eye!r}")
    f = f / np.linalg.norm(f)
    r = np.cross(f, up_)
    if np.linalg.norm(r) < 1e-12 * max(1.0, np.linalg.norm(up_)):
        raise ValueError(f"{fn}: up must not be parallel to target - eye, got up={up!r}")
    r = r / np.linalg.norm(r)
    u = np.cross(r, f)
    a = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return Camera(
        eye=a(eye_),
        right=a(r),
        up=a(u),
        forward=a(f),
        tan_half_fov=a(math.tan(math.radians(fov) / 2.0)),
        near=a(near_f),
        far=a(far_f),
        width=width,
        height=height,
    )


_CAMERA_KEYS = ("eye", "target", "up", "fov_y_deg", "width", "height", "near", "far")


def camera_from_dict(d: Mapping[str, Any], *, dtype: Any = jnp.float32) -> Camera:
    """Camera from the scene format's ``"camera"`` object (docs/design.md#scene-format).

    Keys: ``eye``, ``target``, ``up`` (3 numbers each), ``fov_y_deg``, ``width``, ``height``,
    ``near``, ``far``. ``up`` defaults to +z, ``near``/``far`` to 0.1/100. Unknown keys are an error.

    Args:
      d: the mapping; dtype: a floating dtype for the camera's arrays.
    Returns:
      A :class:`Camera`.
    Raises:
      ValueError, TypeError: unknown or missing keys, and :func:`look_at`'s errors.
    """
    fn = "camera_from_dict"
    if not isinstance(d, Mapping):
        raise TypeError(f"{fn}: d must be a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - set(_CAMERA_KEYS))
    if unknown:
        raise ValueError(f"{fn}: unknown camera key(s) {unknown}; expected a subset of {_CAMERA_KEYS}")
    for key in ("eye", "target", "fov_y_deg", "width", "height"):
        if key not in d:
            raise ValueError(f"{fn}: camera is missing required key {key!r}")
    return look_at(
        d["eye"],
        d["target"],
        d.get("up", (0.0, 0.0, 1.0)),
        fov_y_deg=d["fov_y_deg"],
        width=d["width"],
        height=d["height"],
        near=d.get("near", 0.1),
        far=d.get("far", 100.0),
        dtype=dtype,
    )


def camera_to_dict(camera: Camera) -> dict[str, Any]:
    """The scene format's ``"camera"`` object for ``camera`` (target = eye + forward).

    Args:
      camera: the camera.
    Returns:
      A dict with ``eye``, ``target``, ``up`` (3 floats each), ``fov_y_deg``, ``width``,
      ``height``, ``near``, ``far``, which :func:`camera_from_dict` reads back.
    Raises:
      Nothing for a :class:`Camera`.
    """
    eye = np.asarray(camera.eye, np.float64)
    return {
        "eye": eye.tolist(),
        "target": (eye + np.asarray(camera.forward, np.float64)).tolist(),
        "up": np.asarray(camera.up, np.float64).tolist(),
        "fov_y_deg": math.degrees(2.0 * math.atan(float(camera.tan_half_fov))),
        "width": camera.width,
        "height": camera.height,
        "near": float(camera.near),
        "far": float(camera.far),
    }


def with_resolution(camera: Camera, width: int, height: int) -> Camera:
    """The same camera (pose, vertical field of view, near/far) rendering ``width`` x ``height``
    pixels, e.g. ``with_resolution(cam, cam.width // 2, cam.height // 2)`` for a half-resolution
    pass. The aspect ratio must stay the same (to 1e-9), or the horizontal field would change.

    Args:
      camera: the camera; width, height: the new size in pixels, integers >= 1.
    Returns:
      A :class:`Camera` of the new size.
    Raises:
      ValueError: the aspect ratio changes; TypeError: sizes not integers.
    """
    fn = "with_resolution"
    width = _checks.check_positive_int(fn, "width", width)
    height = _checks.check_positive_int(fn, "height", height)
    if abs(width / height - camera.aspect) > 1e-9 * camera.aspect:
        raise ValueError(f"{fn}: width/height must keep the aspect {camera.aspect:.6g}, got {width}x{height}")
    return dataclasses.replace(camera, width=width, height=height)


def _cast(camera: Camera, dtype: Any) -> Camera:
    """The camera's array fields in ``dtype`` (strict dtype promotion forbids mixing)."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), camera)


def _ndc(camera: Camera, dtype: Any) -> tuple[jax.Array, jax.Array]:
    uv = uv_grid(camera.height, camera.width, dtype=dtype)
    return 2.0 * uv[..., 0] - 1.0, 1.0 - 2.0 * uv[..., 1]


def view_ray_directions(camera: Camera, *, dtype: Any = None) -> jax.Array:
    """Unit view-space directions through every pixel centre, shape (H, W, 3).

    Args:
      camera: the camera; dtype: floating result dtype, default the camera's.
    Returns:
      (H, W, 3) unit vectors.
    Raises:
      TypeError: camera not a Camera, a non-floating dtype.
    """
    _check_camera("view_ray_directions", camera)
    out = _checks.check_dtype("view_ray_directions", dtype or camera.eye.dtype)
    dtype = compute_dtype(out)
    cam = _cast(camera, dtype)
    x, y = _ndc(cam, dtype)
    t = cam.tan_half_fov
    dx, dy = x * (t * camera.aspect), y * t
    inv = jax.lax.rsqrt(dx * dx + dy * dy + 1.0)  # the argument is >= 1
    return jnp.stack([dx * inv, dy * inv, -inv], axis=-1).astype(out)


def ray_directions(camera: Camera, *, dtype: Any = None) -> jax.Array:
    """Unit world-space directions through every pixel centre, shape (H, W, 3) (docs/design.md#scene-format).

    All rays start at ``camera.eye``.

    Args:
      camera: the camera; dtype: floating result dtype, default the camera's.
    Returns:
      (H, W, 3) unit vectors.
    Raises:
      TypeError: camera not a Camera, a non-floating dtype.
    """
    _check_camera("ray_directions", camera)
    out = _checks.check_dtype("ray_directions", dtype or camera.eye.dtype)
    d = view_ray_directions(camera, dtype=compute_dtype(out))
    return view_to_world_direction(camera, d).astype(out)


def _basis(camera: Camera, dtype: Any) -> jax.Array:
    """Rows r, u, -f: world -> view rotation matrix."""
    cam = _cast(camera, dtype)
    return jnp.stack([cam.right, cam.up, -cam.forward])


def _times(v: jax.Array, m: jax.Array) -> jax.Array:
    """``v @ m`` for vectors ``v`` (..., 3) and a 3 x 3 ``m``, as sums of planes: XLA:CPU's dot
    with an inner size of 3 ran 7-10x slower at 1080p (docs/performance.md#planes-not-channels)."""
    planes = (v[..., 0], v[..., 1], v[..., 2])
    return jnp.stack([dot3(planes, (m[0, k], m[1, k], m[2, k])) for k in range(3)], axis=-1)


def _rows(v: jax.Array, like: jax.Array) -> jax.Array:
    """``v`` (k,) reshaped to broadcast against ``like`` (..., k) (explicit rank, no promotion)."""
    return jnp.asarray(v, like.dtype).reshape((1,) * (like.ndim - 1) + v.shape)


def _check_camera(fn: str, camera: Any) -> None:
    if not isinstance(camera, Camera):
        raise TypeError(f"{fn}: camera must be a Camera (jaxfx.camera.look_at), got {type(camera).__name__}")


def _half_in(x: Any) -> tuple[Any, Any]:
    """``(x in the compute dtype, the dtype to return)`` for an array or a tuple of arrays of
    one dtype: half precision is computed in float32 and rounded back (docs/design.md#conventions)."""
    dt = jax.tree.leaves(x)[0].dtype
    cd = compute_dtype(dt)
    return jax.tree.map(lambda a: a.astype(cd), x), dt


def _check_points(fn: str, name: str, p: Any, camera: Any) -> jax.Array:
    _check_camera(fn, camera)
    _checks.check_floating(fn, name, p)
    _checks.check_trailing(fn, name, p, 3)
    return jnp.asarray(p)


def world_to_view_direction(camera: Camera, v: jax.Array) -> jax.Array:
    """Rotate world-space vectors (..., 3) into view space (no translation).

    Args:
      camera: the camera; v: (..., 3) floating vectors.
    Returns:
      (..., 3) in v's dtype.
    Raises:
      ValueError: no trailing axis of size 3; TypeError: camera not a Camera, non-floating v.
    """
    v, dt = _half_in(_check_points("world_to_view_direction", "v", v, camera))
    return _times(v, _basis(camera, v.dtype).T).astype(dt)


def view_to_world_direction(camera: Camera, v: jax.Array) -> jax.Array:
    """Rotate view-space vectors (..., 3) into world space (no translation).

    Args:
      camera: the camera; v: (..., 3) floating vectors.
    Returns:
      (..., 3) in v's dtype.
    Raises:
      ValueError: no trailing axis of size 3; TypeError: camera not a Camera, non-floating v.
    """
    v, dt = _half_in(_check_points("view_to_world_direction", "v", v, camera))
    return _times(v, _basis(camera, v.dtype)).astype(dt)


def world_to_view(camera: Camera, points: jax.Array) -> jax.Array:
    """World-space points (..., 3) to view space (..., 3); the camera sits at the origin.

    Args:
      camera: the camera; points: (..., 3) floating points.
    Returns:
      (..., 3) in the points' dtype.
    Raises:
      ValueError: no trailing axis of size 3; TypeError: camera not a Camera, non-floating points.
    """
    p, dt = _half_in(_check_points("world_to_view", "points", points, camera))
    return _times(p - _rows(camera.eye, p), _basis(camera, p.dtype).T).astype(dt)


def view_to_world(camera: Camera, points: jax.Array) -> jax.Array:
    """View-space points (..., 3) to world space (..., 3).

    Args:
      camera: the camera; points: (..., 3) floating points.
    Returns:
      (..., 3) in the points' dtype.
    Raises:
      ValueError: no trailing axis of size 3; TypeError: camera not a Camera, non-floating points.
    """
    p, dt = _half_in(_check_points("view_to_world", "points", points, camera))
    return (_times(p, _basis(camera, p.dtype)) + _rows(camera.eye, p)).astype(dt)


def project(camera: Camera, points: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Project view-space points (..., 3) to ``(uv (..., 2), depth (...))``.

    ``uv`` follows the pixel convention (centre of pixel (i, j) at ((j+.5)/W, (i+.5)/H));
    ``depth = -z``. Points at or behind the camera (depth <= 0) give non-finite-free but
    meaningless uv (the divide is guarded); check ``depth > camera.near`` yourself.

    Args:
      camera: the camera; points: (..., 3) floating view-space points.
    Returns:
      ``(uv (..., 2), depth (...))`` in the points' dtype.
    Raises:
      ValueError: no trailing axis of size 3; TypeError: camera not a Camera, non-floating points.
    """
    p, dt = _half_in(_check_points("project", "points", points, camera))
    cam = _cast(camera, p.dtype)
    depth = -p[..., 2]
    ok = depth > 0
    inv = 1.0 / jnp.where(ok, depth, 1.0)
    t = cam.tan_half_fov
    x_ndc = p[..., 0] * inv / (t * camera.aspect)
    y_ndc = p[..., 1] * inv / t
    uv = jnp.stack([0.5 * (x_ndc + 1.0), 0.5 * (1.0 - y_ndc)], axis=-1)
    return uv.astype(dt), depth.astype(dt)


def unproject(camera: Camera, uv: jax.Array, depth: jax.Array) -> jax.Array:
    """View-space points (..., 3) seen at ``uv`` (..., 2) with linear ``depth`` (...).

    The inverse of :func:`project` for finite depth.

    Args:
      camera: the camera; uv: (..., 2) floating; depth: (...) floating linear depth.
    Returns:
      (..., 3) view-space points in uv's dtype.
    Raises:
      ValueError: shapes that do not match; TypeError: camera not a Camera, non-floating inputs.
    """
    fn = "unproject"
    _check_camera(fn, camera)
    _checks.check_floating(fn, "uv", uv)
    _checks.check_trailing(fn, "uv", uv, 2)
    _checks.check_floating(fn, "depth", depth)
    uv = jnp.asarray(uv)
    depth = jnp.asarray(depth, uv.dtype)
    if np.shape(depth) != np.shape(uv)[:-1]:
        raise ValueError(f"{fn}: depth must have shape uv.shape[:-1] = {np.shape(uv)[:-1]}, got {np.shape(depth)}")
    (uv, depth), dt = _half_in((uv, depth))
    cam = _cast(camera, uv.dtype)
    t = cam.tan_half_fov
    x = (2.0 * uv[..., 0] - 1.0) * (t * camera.aspect) * depth
    y = (1.0 - 2.0 * uv[..., 1]) * t * depth
    return jnp.stack([x, y, -depth], axis=-1).astype(dt)


def uv_to_pixel(camera: Camera, uv: jax.Array) -> jax.Array:
    """uv (..., 2) to continuous pixel coordinates ``(x, y) = (u W, v H)`` (..., 2).

    The centre of pixel (i, j) is at ``(j + 0.5, i + 0.5)``; ``x`` runs along columns.

    Args:
      camera: the camera; uv: (..., 2) floating.
    Returns:
      (..., 2) in uv's dtype.
    Raises:
      ValueError: no trailing axis of size 2; TypeError: camera not a Camera, non-floating uv.
    """
    _check_camera("uv_to_pixel", camera)
    _checks.check_floating("uv_to_pixel", "uv", uv)
    _checks.check_trailing("uv_to_pixel", "uv", uv, 2)
    uv, dt = _half_in(jnp.asarray(uv))
    return (uv * jnp.asarray([camera.width, camera.height], uv.dtype).reshape((1,) * (uv.ndim - 1) + (2,))).astype(dt)


def pixel_to_uv(camera: Camera, xy: jax.Array) -> jax.Array:
    """Continuous pixel coordinates (..., 2) ``(x, y)`` to uv (..., 2); see :func:`uv_to_pixel`.

    Args:
      camera: the camera; xy: (..., 2) floating.
    Returns:
      (..., 2) in xy's dtype.
    Raises:
      ValueError: no trailing axis of size 2; TypeError: camera not a Camera, non-floating xy.
    """
    _check_camera("pixel_to_uv", camera)
    _checks.check_floating("pixel_to_uv", "xy", xy)
    _checks.check_trailing("pixel_to_uv", "xy", xy, 2)
    xy, dt = _half_in(jnp.asarray(xy))
    return (xy / jnp.asarray([camera.width, camera.height], xy.dtype).reshape((1,) * (xy.ndim - 1) + (2,))).astype(dt)


def pixels_per_unit(camera: Camera, depth: jax.Array) -> jax.Array:
    """Screen pixels spanned by one world unit at linear ``depth``: ``H / (2 tan(fov/2) z)``.

    A view-space radius ``R`` at depth ``z`` covers ``R * pixels_per_unit(camera, z)`` pixels
    (docs/references.md#ambient-occlusion). Non-positive or non-finite depth gives 0.

    Args:
      camera: the camera; depth: (...) floating linear depth.
    Returns:
      (...) pixels per world unit, depth's dtype.
    Raises:
      TypeError: camera not a Camera, non-floating depth.
    """
    _check_camera("pixels_per_unit", camera)
    _checks.check_floating("pixels_per_unit", "depth", depth)
    depth, dt = _half_in(jnp.asarray(depth))
    ok = jnp.isfinite(depth) & (depth > 0)
    safe = jnp.where(ok, depth, 1.0)
    scale = camera.height / (2.0 * jnp.asarray(camera.tan_half_fov, depth.dtype) * safe)
    return jnp.where(ok, scale, 0.0).astype(dt)


def _check_depth(fn: str, camera: Camera, depth: Any) -> jax.Array:
    _check_camera(fn, camera)
    depth = _checks.as_array(fn, "depth", depth)
    _checks.check_floating(fn, "depth", depth)
    _checks.check_shape(fn, "depth", depth, camera.shape, what=f"(H, W) = {camera.shape}")
    return jnp.asarray(depth)


def view_position(camera: Camera, depth: jax.Array) -> jax.Array:
    """View-space position (H, W, 3) of every pixel from linear ``depth`` (H, W).

    Sky pixels (non-finite or non-positive depth) are placed on the far plane so the
    result stays finite; use the G-buffer mask (or ``isfinite(depth)``) to tell them apart.

    Args:
      camera: the camera; depth: (H, W) floating linear depth (array-like accepted).
    Returns:
      (H, W, 3) view-space positions in depth's dtype (half precision computed in float32).
    Raises:
      ValueError: depth not of shape ``camera.shape``; TypeError: camera not a Camera, non-floating depth.
    """
    fn = "view_position"
    depth = _check_depth(fn, camera, depth)
    return _view_position(camera, depth.astype(compute_dtype(depth.dtype))).astype(depth.dtype)


def _view_position(camera: Camera, depth: jax.Array) -> jax.Array:
    sky = ~(jnp.isfinite(depth) & (depth > 0))
    z = jnp.where(sky, jnp.asarray(camera.far, depth.dtype), depth)
    return unproject(camera, uv_grid(camera.height, camera.width, dtype=depth.dtype), z)


def _one_sided(p: jax.Array, valid: jax.Array, axis: int) -> jax.Array:
    """Per-pixel difference along ``axis`` choosing the side with the smaller |dz|.

    ``p`` is (3, H, W) view planes. Out-of-image or sky neighbours are invalid; if neither
    side is valid the difference is zero.
    """
    n = p.shape[axis + 1]

    def shift(x, k):
        # x[..., i + k] along axis, with invalid (edge-replicated) values beyond the border
        idx = jnp.clip(jnp.arange(n) + k, 0, n - 1)
        return jnp.take(x, idx, axis=axis + (x.ndim - 2))

    inside_f = jnp.arange(n) + 1 < n
    inside_b = jnp.arange(n) - 1 >= 0
    shape = [1, 1]
    shape[axis] = n
    inside_f, inside_b = inside_f.reshape(shape), inside_b.reshape(shape)
    fwd = shift(p, 1) - p
    bwd = p - shift(p, -1)
    ok_f = valid & shift(valid, 1) & inside_f
    ok_b = valid & shift(valid, -1) & inside_b
    big = jnp.asarray(jnp.inf, p.dtype)
    cost_f = jnp.where(ok_f, jnp.abs(fwd[2]), big)
    cost_b = jnp.where(ok_b, jnp.abs(bwd[2]), big)
    use_f = cost_f <= cost_b
    d = jnp.where(use_f[None], fwd, bwd)
    return jnp.where((ok_f | ok_b)[None], d, 0.0)


def normals_from_depth(camera: Camera, depth: jax.Array) -> jax.Array:
    """Unit view-space normals (H, W, 3) reconstructed from linear ``depth`` (H, W).

    Positions come from :func:`view_position`; along each axis the one-sided difference
    with the smaller depth change is used, so normals stay right at depth discontinuities.
    The normal is oriented to face the camera. Sky pixels, and pixels with no valid
    neighbour along an axis, get the normal facing straight back at the camera ``(0, 0, 1)``.

    Scale-invariant: each difference is divided by its largest component and normalised
    before the cross product, so the result is the same for a scene scaled by any factor
    and right for every finite depth (no square of a depth difference can under- or
    overflow). Finite, with finite gradients, for every input. float16/bfloat16 depth is
    computed in float32 (in half precision the differences of a depth-1 plane underflow).

    Args:
      camera: the camera that saw ``depth``.
      depth: (H, W) floating linear depth (array-like accepted).
    Returns:
      (H, W, 3) unit view-space normals in depth's dtype.
    Raises:
      ValueError: depth not of shape ``camera.shape``; TypeError: camera not a Camera, non-floating depth.
    """
    fn = "normals_from_depth"
    depth = _check_depth(fn, camera, depth)
    out_dtype = depth.dtype
    depth = depth.astype(compute_dtype(out_dtype))
    valid = jnp.isfinite(depth) & (depth > 0)
    # (3, H, W) planes, in a buffer of their own: read by both one-sided differences' shifts
    p = materialize(jnp.moveaxis(_view_position(camera, depth), -1, 0))
    ux, ok_x = _direction(_one_sided(p, valid, axis=1))  # along columns
    uy, ok_y = _direction(_one_sided(p, valid, axis=0))  # along rows (downwards on screen)
    n, ok_n = normalize3(cross3(uy, ux), floor=jnp.finfo(depth.dtype).tiny)
    ok = valid & ok_x & ok_y & ok_n
    # camera at the origin: faces it when n . p <= 0; p / |p|_inf keeps the dot finite
    q, _ = scaled3(tuple(p))
    facing = dot3(n, q) <= 0
    sign = jnp.where(facing, jnp.ones((), depth.dtype), -jnp.ones((), depth.dtype))
    back = (0.0, 0.0, 1.0)
    n = jnp.stack([jnp.where(ok, sign * n[i], jnp.asarray(back[i], depth.dtype)) for i in range(3)], axis=-1)
    return n.astype(out_dtype)


def _direction(d: jax.Array) -> tuple[tuple[jax.Array, jax.Array, jax.Array], jax.Array]:
    """Unit vectors along the (3, H, W) differences ``d`` as planes, and where ``d != 0``.

    Dividing by the largest component first keeps every square in range, whatever the
    scale (a difference of 1e-30 or 1e30 gives the same direction)."""
    return unit3((d[0], d[1], d[2]))
