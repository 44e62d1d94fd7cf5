"""jaxfx.camera against the docs/design.md#conventions formulas written out in numpy, and closed-form
geometry (planes seen through the camera)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxfx import camera as C

EYE, TARGET, UP = (1.0, -3.0, 2.0), (0.2, 0.5, 0.1), (0.0, 0.0, 1.0)


def make(w=12, h=8, dtype=jnp.float32):
    return C.look_at(EYE, TARGET, UP, fov_y_deg=50.0, width=w, height=h, near=0.1, far=50.0, dtype=dtype)


def np_rays(w, h, fov=50.0):
    """docs/design.md#scene-format written out: x_ndc = 2(j+.5)/W - 1, y_ndc = 1 - 2(i+.5)/H,
    d = normalize(f + x t (W/H) r + y t u)."""
    e, t_, up = map(np.asarray, (EYE, TARGET, UP))
    f = (t_ - e) / np.linalg.norm(t_ - e)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    t = np.tan(np.radians(fov) / 2)
    j, i = np.meshgrid(np.arange(w), np.arange(h))
    x = 2 * (j + 0.5) / w - 1
    y = 1 - 2 * (i + 0.5) / h
    d = f + (x * t * w / h)[..., None] * r + (y * t)[..., None] * u
    return d / np.linalg.norm(d, axis=-1, keepdims=True), (r, u, f)


def test_basis_and_rays_follow_design(x64):
    cam = make(dtype=jnp.float64)
    ref, (r, u, f) = np_rays(12, 8)
    np.testing.assert_allclose(cam.right, r, atol=1e-14)
    np.testing.assert_allclose(cam.up, u, atol=1e-14)
    np.testing.assert_allclose(cam.forward, f, atol=1e-14)
    np.testing.assert_allclose(
        np.cross(cam.right, cam.up), -np.asarray(cam.forward), atol=1e-14
    )  # right-handed, looks down -z
    np.testing.assert_allclose(C.ray_directions(cam), ref, atol=1e-14)
    # row 0 is the top: its rays point more "up" than the last row's
    d = np.asarray(C.ray_directions(cam))
    assert d[0, 6] @ u > d[-1, 6] @ u
    assert d[4, 0] @ r < d[4, -1] @ r


def test_view_rays_project_to_pixel_centres(x64):
    cam = make(dtype=jnp.float64)
    d = C.view_ray_directions(cam)
    uv, depth = C.project(cam, 3.0 * d)
    j, i = np.meshgrid(np.arange(12), np.arange(8))
    np.testing.assert_allclose(uv[..., 0], (j + 0.5) / 12, atol=1e-14)
    np.testing.assert_allclose(uv[..., 1], (i + 0.5) / 8, atol=1e-14)
    np.testing.assert_allclose(depth, -3.0 * d[..., 2], atol=1e-14)
    np.testing.assert_allclose(C.pixel_to_uv(cam, C.uv_to_pixel(cam, uv)), uv, atol=1e-14)
    np.testing.assert_allclose(C.uv_to_pixel(cam, uv)[2, 3], [3.5, 2.5], atol=1e-13)


def test_world_view_round_trip_and_unproject(rng, x64):
    cam = make(dtype=jnp.float64)
    p = jnp.asarray(rng.normal(size=(50, 3)))
    v = C.world_to_view(cam, p)
    np.testing.assert_allclose(C.view_to_world(cam, v), p, atol=1e-12)
    # the eye is the view origin; the target lies on -z
    np.testing.assert_allclose(C.world_to_view(cam, jnp.asarray([EYE]))[0], 0.0, atol=1e-14)
    tv = C.world_to_view(cam, jnp.asarray([TARGET]))[0]
    np.testing.assert_allclose(tv[:2], 0.0, atol=1e-12)
    assert tv[2] < 0
    front = v.at[:, 2].set(-jnp.abs(v[:, 2]) - 0.5)
    uv, depth = C.project(cam, front)
    np.testing.assert_allclose(C.unproject(cam, uv, depth), front, atol=1e-12)
    dirs = C.world_to_view_direction(cam, C.view_to_world_direction(cam, p))
    np.testing.assert_allclose(dirs, p, atol=1e-12)


def test_view_position_lies_on_pixel_rays(x64):
    cam = make(dtype=jnp.float64)
    depth = jnp.linspace(1.0, 5.0, 96).reshape(8, 12)
    p = C.view_position(cam, depth)
    np.testing.assert_allclose(p[..., 2], -depth, atol=1e-14)
    d = C.view_ray_directions(cam)
    t = -depth / d[..., 2]
    np.testing.assert_allclose(p, d * t[..., None], atol=1e-12)
    sky = depth.at[0, 0].set(jnp.inf).at[1, 1].set(jnp.nan)
    q = C.view_position(cam, sky)
    assert bool(jnp.all(jnp.isfinite(q)))
    np.testing.assert_allclose(q[0, 0, 2], -50.0)


def plane_depth(cam, n_world, point):
    """Closed-form linear depth of the plane n.(x - point) = 0 through every pixel (numpy)."""
    d, (r, u, f) = np_rays(cam.width, cam.height)
    e = np.asarray(EYE)
    t = (np.asarray(n_world) @ (np.asarray(point) - e)) / (d @ np.asarray(n_world))
    return t * (d @ f), np.stack([r, u, -f]) @ np.asarray(n_world)


def test_normals_from_depth_of_a_plane(x64):
    cam = make(32, 24, dtype=jnp.float64)
    n = np.array([0.2, -0.3, 1.0])
    n /= np.linalg.norm(n)
    depth, n_view = plane_depth(cam, n, (0.0, 0.0, 0.0))
    rec = C.normals_from_depth(cam, jnp.asarray(depth))
    n_view = n_view if n_view[2] > 0 else -n_view  # faces the camera
    np.testing.assert_allclose(rec, np.broadcast_to(n_view, rec.shape), atol=1e-9)


def test_normals_at_depth_discontinuity_and_sky(x64):
    """Left half: the floor; right half: a much nearer fronto-parallel wall. Picking the
    smaller one-sided difference keeps both normals right up to the edge."""
    cam = make(32, 24, dtype=jnp.float64)
    n = np.array([0.0, 0.0, 1.0])
    floor, n_floor = plane_depth(cam, n, (0.0, 0.0, 0.0))
    depth = floor.copy()
    depth[:, 16:] = 0.5  # wall at depth 0.5: normal (0, 0, 1) in view space
    depth[:3, :] = np.inf  # sky rows on top
    rec = np.asarray(C.normals_from_depth(cam, jnp.asarray(depth)))
    np.testing.assert_allclose(rec[3:, :16], np.broadcast_to(n_floor, rec[3:, :16].shape), atol=1e-9)
    np.testing.assert_allclose(rec[3:, 16:], np.broadcast_to([0, 0, 1.0], rec[3:, 16:].shape), atol=1e-9)
    np.testing.assert_allclose(rec[:3], np.broadcast_to([0, 0, 1.0], rec[:3].shape))
    g = jax.grad(lambda d: C.normals_from_depth(cam, d).sum())(jnp.asarray(depth))
    assert bool(jnp.all(jnp.isfinite(g)))


def test_normals_gradients_float64(x64):
    cam = make(6, 5, dtype=jnp.float64)
    depth, _ = plane_depth(cam, (0.1, 0.2, 1.0), (0.0, 0.0, -0.5))
    depth = jnp.asarray(depth) + 0.01 * jnp.sin(jnp.arange(30.0).reshape(5, 6))
    check_grads(jax.jit(lambda d: C.normals_from_depth(cam, d)), (depth,), order=1, modes=("fwd", "rev"), eps=1e-6)


def test_pixels_per_unit_matches_projection(x64):
    cam = make(dtype=jnp.float64)
    z = jnp.asarray([2.0, 4.0])
    ppu = C.pixels_per_unit(cam, z)
    # a vertical segment of length 1 at the view axis spans ppu pixels
    top, _ = C.project(cam, jnp.stack([jnp.zeros(2), 0.5 * jnp.ones(2), -z], -1))
    bot, _ = C.project(cam, jnp.stack([jnp.zeros(2), -0.5 * jnp.ones(2), -z], -1))
    np.testing.assert_allclose((bot[:, 1] - top[:, 1]) * cam.height, ppu, rtol=1e-12)
    np.testing.assert_array_equal(C.pixels_per_unit(cam, jnp.asarray([0.0, jnp.inf, -1.0])), 0.0)


def test_dict_round_trip_and_resolution():
    d = {
        "eye": list(EYE),
        "target": list(TARGET),
        "up": list(UP),
        "fov_y_deg": 50.0,
        "width": 12,
        "height": 8,
        "near": 0.1,
        "far": 50.0,
    }
    cam = C.camera_from_dict(d)
    back = C.camera_from_dict(C.camera_to_dict(cam))
    for a, b in zip(jax.tree_util.tree_leaves(cam), jax.tree_util.tree_leaves(back), strict=False):
        np.testing.assert_allclose(a, b, atol=1e-6)
    half = C.with_resolution(cam, 6, 4)
    assert half.shape == (4, 6) and float(half.tan_half_fov) == float(cam.tan_half_fov)
    with pytest.raises(ValueError, match="with_resolution: width/height must keep the aspect"):
        C.with_resolution(cam, 6, 5)


def test_jit_vmap_and_dtype():
    cam = make()
    depth = jnp.ones((3, 8, 12), jnp.float32) * jnp.asarray([1.0, 2.0, 3.0], jnp.float32)[:, None, None]
    n = jax.jit(jax.vmap(lambda d: C.normals_from_depth(cam, d)))(depth)
    assert n.shape == (3, 8, 12, 3) and n.dtype == jnp.float32
    p = jax.jit(jax.vmap(lambda d: C.view_position(cam, d)))(depth)
    np.testing.assert_allclose(p[2], C.view_position(cam, depth[2]), atol=1e-6)
    # a batch of cameras (same resolution) is a pytree too
    cams = jax.tree_util.tree_map(lambda *x: jnp.stack(x), cam, make())
    rays = jax.vmap(C.ray_directions)(cams)
    assert rays.shape == (2, 8, 12, 3)


@pytest.mark.parametrize(
    "call,exc,words",
    [
        (lambda: C.look_at((0, 0, 0), (0, 0, 0)), ValueError, ["look_at", "target"]),
        (lambda: C.look_at((0, 0, 1), (0, 0, 0), (0, 0, 1)), ValueError, ["look_at", "up", "parallel"]),
        (lambda: C.look_at((0, 1, 0), (0, 0, 0), fov_y_deg=190), ValueError, ["look_at", "fov_y_deg", "190"]),
        (lambda: C.look_at((0, 1, 0), (0, 0, 0), width=0), ValueError, ["look_at", "width", "0"]),
        (lambda: C.look_at((0, 1, 0), (0, 0, 0), near=2.0, far=1.0), ValueError, ["look_at", "near"]),
        (
            lambda: C.camera_from_dict(
                {"eye": [0, 1, 0], "target": [0, 0, 0], "fov_y_deg": 40, "width": 4, "height": 4, "zoom": 2}
            ),
            ValueError,
            ["camera_from_dict", "zoom"],
        ),
        (lambda: C.view_position(make(), jnp.ones((8, 11))), ValueError, ["view_position", "depth", "(8, 11)"]),
        (
            lambda: C.normals_from_depth(make(), jnp.ones((8, 12), jnp.int32)),
            TypeError,
            ["normals_from_depth", "depth", "floating"],
        ),
        (lambda: C.world_to_view(make(), jnp.ones((4, 2))), ValueError, ["world_to_view", "points", "3"]),
    ],
)
def test_bad_input_messages(call, exc, words):
    with pytest.raises(exc) as info:
        call()
    for word in words:
        assert word in str(info.value), (word, str(info.value))


# ---------------------------------------------------------------------------- hardening (issue 16)


def test_normals_from_depth_are_scale_invariant():
    # scaling every depth by s scales the scene about the eye: the normals of the plane stay
    # the closed-form ones (float64 numpy) at every finite scale of float32
    cam = make(16, 12)
    n = np.array([0.2, -0.3, 1.0])
    depth, n_view = plane_depth(cam, n / np.linalg.norm(n), (0.0, 0.0, 0.0))
    n_view = n_view if n_view[2] > 0 else -n_view
    f = jax.jit(lambda d: C.normals_from_depth(cam, d))
    for s in (1e-30, 1e-9, 1.0, 1e12, 1e30):
        rec = f(jnp.asarray(depth * s, jnp.float32))
        np.testing.assert_allclose(rec[1:-1, 1:-1], np.broadcast_to(n_view, rec[1:-1, 1:-1].shape), atol=2e-3)


@pytest.mark.parametrize("dtype", [jnp.float16, jnp.bfloat16])
def test_half_precision_normals_and_positions(dtype):
    # a tilted plane at depth about 1: the half-precision depth, computed in float32, gives
    # the float32 result of the same (rounded) depth, to the output's rounding
    cam = make(16, 12)
    n = np.array([0.4, -0.3, 1.0])
    depth, _ = plane_depth(cam, n / np.linalg.norm(n), (0.0, 0.0, 0.0))
    d = jnp.asarray(depth / depth.mean(), dtype)
    eps = float(jnp.finfo(dtype).eps)
    got = C.normals_from_depth(cam, d)
    ref = C.normals_from_depth(cam, d.astype(jnp.float32))
    assert got.dtype == dtype
    np.testing.assert_allclose(np.asarray(got, np.float32), ref, atol=2 * eps)
    pos = C.view_position(cam, d)
    assert pos.dtype == dtype
    assert C.view_ray_directions(cam, dtype=dtype).dtype == dtype


def test_dtype_must_be_floating_and_lists_are_accepted():
    with pytest.raises(TypeError, match="look_at: dtype must be a floating dtype, got int32"):
        C.look_at(EYE, TARGET, dtype=jnp.int32)
    d = {"eye": EYE, "target": TARGET, "fov_y_deg": 50.0, "width": 4, "height": 3}
    with pytest.raises(TypeError, match="look_at: dtype must be a floating dtype"):
        C.camera_from_dict(d, dtype="int32")
    with pytest.raises(TypeError, match="view_ray_directions: dtype must be a floating dtype"):
        C.view_ray_directions(make(4, 3), dtype=jnp.int32)
    cam = make(4, 3)
    depth = [[2.0] * 4] * 3
    np.testing.assert_allclose(C.normals_from_depth(cam, depth), C.normals_from_depth(cam, jnp.full((3, 4), 2.0)))
    with pytest.raises(TypeError, match="normals_from_depth: depth must be an array"):
        C.normals_from_depth(cam, None)


@pytest.mark.parametrize("dtype", [jnp.float16, jnp.bfloat16])
def test_half_precision_transforms_are_float32_rounded(dtype):
    # every point transform computes half precision in float32 and rounds the result (it had
    # computed in half: project of x = 55200 overflowed to inf, pixels_per_unit of a 65536-row
    # camera too, and 4-34 % of random points differed from float32-then-round)
    cam = C.look_at((0, -3, 2), (0, 0, 0), width=8, height=6)
    rng = np.random.default_rng(0)
    p = jnp.asarray(rng.normal(size=(64, 3)) * 30, dtype)
    f32 = p.astype(jnp.float32)
    for f in (C.world_to_view, C.view_to_world, C.world_to_view_direction, C.view_to_world_direction):
        out = f(cam, p)
        assert out.dtype == dtype
        np.testing.assert_array_equal(np.asarray(out, np.float32), np.asarray(f(cam, f32).astype(dtype), np.float32))
    uv, depth = C.project(cam, p)
    uv32, depth32 = C.project(cam, f32)
    assert uv.dtype == depth.dtype == dtype
    np.testing.assert_array_equal(np.asarray(uv, np.float32), np.asarray(uv32.astype(dtype), np.float32))
    back = C.unproject(cam, uv, depth)
    np.testing.assert_array_equal(
        np.asarray(back, np.float32),
        np.asarray(C.unproject(cam, uv.astype(jnp.float32), depth.astype(jnp.float32)).astype(dtype), np.float32),
    )
    if dtype == jnp.float16:
        assert np.isclose(float(C.project(cam, jnp.asarray([[55200.0, 0, -1]], dtype))[0][0, 0]), 5e4, rtol=1e-3)
        big = C.look_at((0, -3, 2), (0, 0, 0), width=65536, height=65536)
        np.testing.assert_allclose(np.asarray(C.pixels_per_unit(big, jnp.asarray([1e4], dtype)), np.float32),
                                   [65536 / (2 * float(big.tan_half_fov) * 1e4)], rtol=1e-3)  # fmt: skip


def test_camera_argument_is_checked():
    p = jnp.zeros((2, 3))
    calls = {
        "ray_directions": lambda c: C.ray_directions(c),
        "project": lambda c: C.project(c, p),
        "world_to_view": lambda c: C.world_to_view(c, p),
        "uv_to_pixel": lambda c: C.uv_to_pixel(c, p[:, :2]),
        "view_position": lambda c: C.view_position(c, jnp.ones((4, 4))),
        "pixels_per_unit": lambda c: C.pixels_per_unit(c, jnp.ones(3)),
    }
    for name, call in calls.items():
        with pytest.raises(TypeError, match=f"{name}: camera must be a Camera .* got str"):
            call("cam")
    cam = C.look_at((0, -3, 2), (0, 0, 0), width=8, height=6)
    with pytest.raises(TypeError, match="uv_to_pixel: uv must have a floating dtype, got int32"):
        C.uv_to_pixel(cam, jnp.asarray([[1, 1]]))


def test_look_at_rejects_an_infinite_far_plane_and_non_numbers():
    # far = inf had been accepted, then saved as a non-standard JSON Infinity that load_scene rejects
    with pytest.raises(ValueError, match=r"look_at: near and far must satisfy 0 <= near < far < inf"):
        C.look_at((0, -4, 2), (0, 0, 0), far=float("inf"))
    with pytest.raises(TypeError, match="look_at: near must be a number, got None"):
        C.look_at((0, -4, 2), (0, 0, 0), near=None)
    with pytest.raises(TypeError, match="look_at: eye must be 3 finite numbers, got 'abc'"):
        C.look_at("abc", (0, 0, 0))
