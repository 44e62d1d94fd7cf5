"""jaxfx.scene.gbuffer against the independent numpy ray caster (tests/scene/conftest.py):
depth, normals, positions, uv, ids of spheres / planes / boxes / meshes, the pixel-centre and
row-0-at-top conventions, near/far clipping, large coordinates, float64, jit + vmap and
NaN-free gradients."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxfx.scene import box, gbuffer, make_scene, mesh, plane, scene_from_dict, sphere

EYE, TARGET = np.array([3.5, -4.0, 2.6]), np.array([0.0, 0.0, 0.6])


def mixed_doc(offset=(0.0, 0.0, 0.0)):
    """Floor, sphere, box, a uv-mapped mesh quad and a small sphere cut by the near plane;
    the far plane cuts the floor in the distance (sky at the top)."""
    o = np.asarray(offset, float)
    f = (TARGET - EYE) / np.linalg.norm(TARGET - EYE)
    r = np.cross(f, [0, 0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    near_c = EYE + 1.5 * f + 0.55 * r + 0.35 * u  # right of and above the centre of view
    quad = [[-1.5, 1.0, 0.0], [-1.5, -0.5, 0.0], [-1.5, -0.5, 1.5], [-1.5, 1.0, 1.5]]
    return {
        "camera": {
            "eye": (EYE + o).tolist(),
            "target": (TARGET + o).tolist(),
            "fov_y_deg": 50,
            "width": 40,
            "height": 28,
            "near": 1.2,
            "far": 9.0,
        },
        "primitives": [
            plane(o, [0, 0, 1], albedo=[0.9, 0.8, 0.7]),
            sphere(o + [0, 0, 1], 1.0, albedo=[0.1, 0.2, 0.3]),
            box(o + [1.2, -1.5, 0], o + [2.0, -0.5, 0.9]),
            mesh(np.asarray(quad) + o, [[0, 1, 2], [0, 2, 3]], uv=[[0, 0], [1, 0], [1, 1], [0, 1]]),
            sphere(near_c + o, 0.6),
        ],
    }


def agree(gb, ref, *, rtol, atol):
    pid = np.asarray(gb.prim_id)
    same = pid == ref["prim_id"]
    assert same.mean() > 0.995, f"prim_id differs on {np.sum(~same)} pixels"
    hit = same & (pid >= 0)
    np.testing.assert_array_equal(np.asarray(gb.mask), np.asarray(gb.prim_id) >= 0)
    np.testing.assert_allclose(np.asarray(gb.depth)[hit], ref["depth"][hit], rtol=rtol, atol=atol)
    assert np.all(np.isinf(np.asarray(gb.depth)[pid < 0]))
    for name in ("normal", "world_normal", "position", "uv"):
        np.testing.assert_allclose(
            np.asarray(getattr(gb, name))[hit], ref[name][hit], rtol=rtol, atol=atol, err_msg=name
        )
    return hit


def test_gbuffer_matches_reference_ray_caster(reference_trace):
    d = mixed_doc()
    gb = gbuffer(scene_from_dict(d))
    ref = reference_trace(d)
    hit = agree(gb, ref, rtol=2e-5, atol=2e-5)
    pid = np.asarray(gb.prim_id)
    assert set(np.unique(pid)) == {-1, 0, 1, 2, 3, 4}  # every primitive and sky are in view
    assert gb.depth.dtype == jnp.float32 and gb.prim_id.dtype == jnp.int32
    # sky conventions (GBuffer docstring)
    sky = pid < 0
    np.testing.assert_array_equal(np.asarray(gb.normal)[sky], np.broadcast_to([0.0, 0.0, 1.0], (sky.sum(), 3)))
    assert np.all(np.asarray(gb.position)[sky] == 0) and np.all(np.asarray(gb.uv)[sky] == 0)
    # albedo per primitive, 0 on sky
    alb = np.asarray(gb.albedo)
    np.testing.assert_allclose(alb[pid == 0], np.broadcast_to([0.9, 0.8, 0.7], ((pid == 0).sum(), 3)), rtol=1e-6)
    assert np.all(alb[sky] == 0)
    # normals are unit and face the camera: view-space n . (0 - p_view) > 0
    n = np.asarray(gb.normal)[hit]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
    p_world = np.asarray(gb.position)[hit]
    assert np.all(np.sum(np.asarray(gb.world_normal)[hit] * (EYE - p_world), axis=-1) > 0)


def test_near_far_clipping_and_row_zero_at_top(reference_trace):
    d = mixed_doc()
    gb = gbuffer(scene_from_dict(d))
    pid, depth = np.asarray(gb.prim_id), np.asarray(gb.depth)
    finite = np.isfinite(depth)
    assert np.all((depth[finite] > 1.2) & (depth[finite] < 9.0))
    # the near sphere's front is clipped in its middle: there the far (inner) side is seen,
    # with a camera-facing normal pointing towards the centre; at its rim the front is seen
    near_px = pid == 4
    c = np.asarray(d["primitives"][4]["center"])
    p = np.asarray(gb.position)[near_px]
    n = np.asarray(gb.world_normal)[near_px]
    inner = np.sum(n * (p - c), axis=-1) < 0
    assert inner.sum() > 50 and (~inner).sum() > 10
    front_depth = np.linalg.norm(c - EYE) - 0.6  # closest point of the sphere, < near
    assert front_depth < 1.2
    # placed right of and above the view centre: columns > W/2, rows < H/2 (row 0 = top)
    rows, cols = np.nonzero(near_px)
    assert cols.mean() > 20 and rows.mean() < 14
    # the far plane cuts the floor: the top row is sky, the bottom row is floor
    assert np.all(pid[0, :20] == -1) and np.all(pid[-1] >= 0)


def test_pixel_centres_looking_straight_down():
    """Camera 2 above a floor, looking down -z with up = +y: pixel (i, j) sees the floor at
    x = x_ndc tan(fov/2) W/H * 2, y = y_ndc tan(fov/2) * 2 (docs/design.md#scene-format, pixel centres)."""
    w, h, fov = 8, 6, 60.0
    s = make_scene(
        {"eye": [0, 0, 2], "target": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": fov, "width": w, "height": h},
        [plane([0, 0, 0], [0, 0, 1])],
    )
    gb = gbuffer(s)
    t = np.tan(np.radians(fov) / 2)
    j, i = np.meshgrid(np.arange(w), np.arange(h))
    x = (2 * (j + 0.5) / w - 1) * t * w / h * 2
    y = (1 - 2 * (i + 0.5) / h) * t * 2
    np.testing.assert_allclose(np.asarray(gb.position)[..., 0], x, atol=1e-6)
    np.testing.assert_allclose(np.asarray(gb.position)[..., 1], y, atol=1e-6)
    np.testing.assert_allclose(np.asarray(gb.depth), 2.0, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(gb.uv), np.stack([x, y], -1), atol=1e-6)  # plane uv = (x, y)


def test_large_coordinates(reference_trace):
    """Everything moved by 1e3: depth and normals still agree with the float64 reference."""
    d = mixed_doc(offset=(1000.0, -1000.0, 1000.0))
    gb = gbuffer(scene_from_dict(d))
    ref = reference_trace(d)
    pid = np.asarray(gb.prim_id)
    hit = (pid == ref["prim_id"]) & (pid >= 0)
    assert (pid == ref["prim_id"]).mean() > 0.99
    # float32 positions near 1e3 carry ~6e-5 rounding: allow a few ulps of 1e3
    np.testing.assert_allclose(np.asarray(gb.depth)[hit], ref["depth"][hit], rtol=1e-5, atol=5e-4)
    np.testing.assert_allclose(np.asarray(gb.world_normal)[hit], ref["world_normal"][hit], atol=2e-3)


def test_float64(reference_trace, x64):
    d = mixed_doc()
    gb = gbuffer(scene_from_dict(d, dtype=jnp.float64))
    assert gb.depth.dtype == jnp.float64 and gb.normal.dtype == jnp.float64 and gb.uv.dtype == jnp.float64
    agree(gb, reference_trace(d), rtol=1e-9, atol=1e-9)


def test_chunk_size_does_not_change_the_result():
    s = scene_from_dict(mixed_doc())
    a, b = gbuffer(s), gbuffer(s, chunk_size=333)
    np.testing.assert_array_equal(np.asarray(a.prim_id), np.asarray(b.prim_id))
    np.testing.assert_array_equal(np.asarray(a.mask), np.asarray(b.mask))
    for name in ("depth", "normal", "position", "uv"):  # equal up to float rounding (ulps)
        np.testing.assert_allclose(
            np.asarray(getattr(a, name)), np.asarray(getattr(b, name)), rtol=1e-6, atol=1e-6, err_msg=name
        )


def test_jit_vmap_over_sphere_centres():
    s = scene_from_dict(mixed_doc())
    centres = s.sphere_center[None] + jnp.asarray([[[0.0, 0.0, 0.0]], [[0.3, -0.2, 0.1]]], jnp.float32)
    f = jax.jit(jax.vmap(lambda c: gbuffer(eqx.tree_at(lambda q: q.sphere_center, s, c)).depth))
    batched = f(centres)
    for k in range(2):
        single = gbuffer(eqx.tree_at(lambda q: q.sphere_center, s, centres[k])).depth
        np.testing.assert_allclose(np.asarray(batched[k]), np.asarray(single), rtol=1e-6)


def test_gradients_are_finite_everywhere():
    s = scene_from_dict(mixed_doc())

    def loss(scene):
        gb = gbuffer(scene)
        depth = jnp.where(gb.mask, gb.depth, 0.0)
        return jnp.sum(depth) + jnp.sum(gb.normal) + jnp.sum(gb.uv) + jnp.sum(gb.position)

    grads = eqx.filter_grad(loss)(s)
    for leaf in jax.tree_util.tree_leaves(eqx.filter(grads, eqx.is_inexact_array)):
        assert np.all(np.isfinite(np.asarray(leaf)))
    assert np.any(np.asarray(grads.sphere_center) != 0)


@pytest.mark.slow
def test_depth_gradient_wrt_sphere_centre_float64(x64):
    cam = {"eye": [0, -4, 1], "target": [0, 0, 1], "fov_y_deg": 30, "width": 8, "height": 6}
    s = make_scene(cam, [sphere([0, 0, 1], 0.9)], dtype=jnp.float64)
    pid = np.asarray(gbuffer(s).prim_id)
    interior = np.zeros_like(pid, bool)
    interior[1:-1, 1:-1] = (
        (pid[1:-1, 1:-1] == 0)
        & (pid[:-2, 1:-1] == 0)
        & (pid[2:, 1:-1] == 0)
        & (pid[1:-1, :-2] == 0)
        & (pid[1:-1, 2:] == 0)
    )
    assert interior.sum() >= 4
    sel = jnp.asarray(interior)

    def f(c, r):
        gb = gbuffer(eqx.tree_at(lambda q: (q.sphere_center, q.sphere_radius), s, (c, r)))
        return jnp.sum(jnp.where(sel, gb.depth, 0.0))

    check_grads(f, (s.sphere_center, s.sphere_radius), order=1, modes=("fwd", "rev"), eps=1e-5)


def test_rejects_bad_arguments():
    with pytest.raises(TypeError, match="gbuffer: scene must be"):
        gbuffer({"camera": {}})
    s = scene_from_dict(mixed_doc())
    with pytest.raises(ValueError, match="chunk_size"):
        gbuffer(s, chunk_size=0)
