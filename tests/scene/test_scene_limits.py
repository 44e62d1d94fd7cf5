"""Scene inputs at the limits (one test per cause): numbers finite in float64 but not in the
scene's float32, frames too large for memory, absurd sample counts and seeds, JSON nested too
deeply, binary files, non-float dtypes; each a one-line error naming the file and the field."""

import json

import jax
import numpy as np
import pytest

from jaxfx.camera import look_at
from jaxfx.scene import SceneError, ambient_occlusion, load_scene, make_scene, plane, scene_from_dict, trace_gbuffer

CAM = {"eye": [0, -4, 2], "target": [0, 0, 0], "fov_y_deg": 45, "width": 8, "height": 8}


def doc(**camera):
    return {"camera": {**CAM, **camera}, "primitives": [plane([0, 0, 0], [0, 0, 1])]}


def test_values_beyond_float32_are_rejected(x64):
    with pytest.raises(SceneError, match=r"camera.eye\[0\] must be finite in the scene's dtype float32"):
        scene_from_dict(doc(eye=[1e39, 0, 0]))
    assert scene_from_dict(doc(eye=[1e39, 0, 0]), dtype="float64").camera.eye.dtype == np.float64
    with pytest.raises(SceneError, match=r"camera.width must be <= 65536, got an integer of 400 digits"):
        scene_from_dict(doc(width=10**400 - 1))
    with pytest.raises(SceneError, match=r"camera.fov_y_deg must be finite, got an integer of 401 digits"):
        scene_from_dict(doc(fov_y_deg=10**400))


def test_frame_too_large_for_memory():
    cam = look_at([0, -4, 2], [0, 0, 0], [0, 0, 1], fov_y_deg=45, width=65536, height=65536)
    s = make_scene(cam, [plane([0, 0, 0], [0, 0, 1])])
    with pytest.raises(ValueError, match=r"trace_gbuffer: a 65536 x 65536 frame needs about .* GB .* tiles"):
        trace_gbuffer(s)


def test_huge_samples_and_seed(tmp_path):
    d = doc()
    d["ao"] = {"samples": 10**15}
    with pytest.raises(SceneError, match=r"ao.samples must be <= 16777216, got 1000000000000000"):
        scene_from_dict(d)
    d["ao"] = {"seed": 2**70}
    with pytest.raises(SceneError, match=r"ao.seed must be <= 4294967295"):
        scene_from_dict(d)
    s = scene_from_dict(doc())
    with pytest.raises(ValueError, match=r"ambient_occlusion: samples must be <= 16777216"):
        ambient_occlusion(jax.random.key(0), s, samples=10**15)


def test_deep_json_binary_file_and_dtype(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SceneError, match=r"deep.json: invalid scene: JSON nested too deeply"):
        load_scene(deep)
    binary = tmp_path / "scene.json"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(SceneError, match=r"scene.json: is not a JSON scene file \(not UTF-8 text"):
        load_scene(binary)
    good = tmp_path / "good.json"
    good.write_text(json.dumps(doc()))
    for bad in ("int32", np.int32, "float16", "complex64"):
        with pytest.raises(TypeError, match=r"load_scene: dtype must be one of \['float32', 'float64'\]"):
            load_scene(good, dtype=bad)
    with pytest.raises(TypeError, match=r"make_scene: dtype must be one of"):
        make_scene(CAM, [], dtype="int32")


def _depth_grads(scene):
    import equinox as eqx
    import jax.numpy as jnp

    def total(q):
        gb = trace_gbuffer(q)
        return jnp.sum(jnp.where(gb.mask, gb.depth, 0.0)) + jnp.sum(jnp.where(gb.mask, gb.uv[..., 0], 0.0))

    return jax.tree.leaves(eqx.filter(eqx.filter_grad(total)(scene), eqx.is_inexact_array))


def test_a_box_flat_in_float32_has_finite_gradients():
    # valid in float64 (max > min), a span of 0 in float32: its uv's division had made every
    # gradient NaN, the camera's included
    from jaxfx.scene import box

    cam = {"eye": [1003, -3, 2], "target": [1000, 0, 0.5], "fov_y_deg": 45, "width": 8, "height": 8}
    s = make_scene(cam, [plane([0, 0, 0], [0, 0, 1]), box([1000, -1, 0], [1000.00003, 1, 1])])
    assert int(np.sum(np.asarray(trace_gbuffer(s).prim_id) == 1)) > 0  # the flat box is seen
    assert all(np.all(np.isfinite(g)) for g in _depth_grads(s))


@pytest.mark.parametrize("scale", [1e-12, 1e-9, 1e12])
def test_triangles_at_any_scale_of_the_supported_range(scale):
    # a triangle and its camera scaled by `scale`: the same pixels hit, depth x scale, finite
    # gradients (the determinant's absolute threshold lost every hit below 1e-10, and the
    # normal's and barycentrics' derivatives overflowed from 1e-8)
    from jaxfx.scene import mesh

    def scene(s):
        cam = {"eye": [0.3 * s, -4 * s, s], "target": [0, 0, 0.5 * s], "fov_y_deg": 45, "width": 8, "height": 8,
               "near": 0.1 * s, "far": 100 * s}  # fmt: skip
        return make_scene(cam, [mesh(np.array([[-2, 0, 0], [2, 0, 0], [0, 0, 2.0]]) * s, [[0, 1, 2]])])

    ref, gb = trace_gbuffer(scene(1.0)), trace_gbuffer(scene(scale))
    np.testing.assert_array_equal(gb.mask, ref.mask)
    assert int(np.sum(ref.mask)) == 20
    np.testing.assert_allclose(np.asarray(gb.depth)[ref.mask] / scale, np.asarray(ref.depth)[ref.mask], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(gb.normal)[ref.mask], np.asarray(ref.normal)[ref.mask], atol=1e-5)
    assert all(np.all(np.isfinite(g)) for g in _depth_grads(scene(scale)))


@pytest.mark.parametrize("scale", [1e-15, 1e18])
def test_spheres_at_the_ends_of_the_supported_range(scale):
    # a sphere over a plane and its camera scaled: the same hits, depth x scale, and finite
    # gradients of depth and normal (the winner's shading squares its offsets scaled by a power
    # of two; the normal's derivatives had been NaN at 1e-15)
    import equinox as eqx
    import jax.numpy as jnp

    from jaxfx.scene import sphere

    def scene(s):
        cam = {"eye": [0.3 * s, -4 * s, s], "target": [0, 0, 0.5 * s], "fov_y_deg": 45, "width": 8, "height": 8,
               "near": 0.1 * s, "far": 100 * s}  # fmt: skip
        return make_scene(cam, [sphere([0, 0, 0.5 * s], 1.2 * s), plane([0, 0, -0.5 * s], [0, 0, 1])])

    def total(q):
        gb = trace_gbuffer(q)
        return jnp.sum(jnp.where(gb.mask, gb.depth, 0.0)) + jnp.sum(jnp.where(gb.mask, gb.normal[..., 0], 0.0))

    ref, gb = trace_gbuffer(scene(1.0)), trace_gbuffer(scene(scale))
    np.testing.assert_array_equal(gb.prim_id, ref.prim_id)
    assert int(np.sum(np.asarray(ref.prim_id) == 0)) == 32
    m = np.asarray(ref.mask)
    np.testing.assert_allclose(np.asarray(gb.depth)[m] / scale, np.asarray(ref.depth)[m], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(gb.normal)[m], np.asarray(ref.normal)[m], atol=1e-5)
    grads = jax.tree.leaves(eqx.filter(eqx.filter_grad(total)(scene(scale)), eqx.is_inexact_array))
    assert all(np.all(np.isfinite(g)) for g in grads)


def test_mesh_edges_beyond_float32_are_a_scene_error():
    # each vertex finite in float32, an edge 4e38 long is not: a SceneError naming the field
    # (the BVH builder had failed with "build_bvh: lo and hi must be finite")
    from jaxfx.scene import mesh

    with pytest.raises(SceneError, match=r"primitives\[0\].vertices has a triangle whose edges are not finite"):
        make_scene(CAM, [mesh([[-2e38, 5, -2e38], [2e38, 5, -2e38], [0, 5, 2e38]], [[0, 1, 2]])])


def test_ao_ray_offset_is_finite_and_float32_rounded():
    import jax.numpy as jnp

    from jaxfx.scene import ao_ray_offset

    # max(2e-6 max|p|, 2e-5 |p - eye|): 2e-5 sqrt(3) 6e4 = 2.078 (float16 had overflowed), and
    # 2e-5 sqrt(3) 3e38 = 1.04e34 (the length had overflowed before the factor)
    half = ao_ray_offset(jnp.full((1, 3), 6e4, jnp.float16), jnp.zeros(3))
    assert half.dtype == jnp.float16
    np.testing.assert_allclose(np.asarray(half, np.float32), [2e-5 * np.sqrt(3) * 6e4], rtol=1e-3)
    big = jnp.full((1, 3), 3e38)
    np.testing.assert_allclose(ao_ray_offset(big, jnp.zeros(3)), [2e-5 * np.sqrt(3) * 3e38], rtol=1e-5)
    np.testing.assert_allclose(
        ao_ray_offset(jnp.full((1, 3), 3e38), jnp.full(3, -3e38)), [2e-5 * np.sqrt(3) * 6e38], rtol=1e-5
    )
