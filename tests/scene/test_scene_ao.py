"""Ray-traced AO against the closed forms of docs/references.md#ambient-occlusion, judged against the binomial
standard error sqrt(V(1-V)/N); the reported error against that formula and against the
empirical spread; determinism (same key, any chunk size); no self-occlusion at 1e3;
jit / vmap / float64 / gradients."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfx.scene import ambient_occlusion, ao_ray_offset, box, gbuffer, make_scene, mesh, plane, sphere

N = 256
SIZE = 48


def cam(eye, target, up=(0, 0, 1), fov=60.0, size=SIZE):
    return {
        "eye": list(eye),
        "target": list(target),
        "up": list(up),
        "fov_y_deg": fov,
        "width": size,
        "height": size,
        "near": 0.05,
        "far": 100.0,
    }


def judge(v, truth, n=N, sigmas=5.0):
    """Every pixel within ``sigmas`` binomial errors, and the mean within 4 errors of the mean."""
    v, truth = np.asarray(v, np.float64), np.asarray(truth, np.float64)
    sigma = np.sqrt(truth * (1 - truth) / n)
    floor = 1.0 / n  # a V of exactly 0 or 1 has sigma 0: allow one ray
    assert np.all(np.abs(v - truth) <= sigmas * sigma + floor), np.max(np.abs(v - truth) / (sigma + floor))
    mean_sigma = np.sqrt(np.mean(sigma**2) / v.size)
    assert abs(np.mean(v - truth)) < 4 * mean_sigma + 1e-12, (np.mean(v - truth), mean_sigma)


def two_planes(normal2, point2=(0, 0, 0), eye=(3.0, -2.0, 1.0), target=(0.5, 1.0, 0.3)):
    return make_scene(cam(eye, target), [plane([0, 0, 0], [0, 0, 1]), plane(point2, normal2)])


def crease(beta_deg):
    """Floor z = 0 and a plane through the y axis rising at interior angle beta over x > 0."""
    b = np.radians(beta_deg)
    return two_planes([np.sin(b), 0.0, -np.cos(b)])


KEY = jax.random.key(7)


def sphere_scene(dtype=None, r=0.5, h=1.5):
    """A sphere of radius r hovering with its centre h above the floor, seen from above."""
    return make_scene(
        cam((0, -0.01, 6), (0, 0, 0), up=(0, 1, 0)), [plane([0, 0, 0], [0, 0, 1]), sphere([0, 0, h], r)], dtype=dtype
    )


def sphere_truth(gb, r=0.5, h=1.5):
    """Closed form on the floor pixels whose sphere lies entirely above the horizon."""
    p = np.asarray(gb.position, np.float64)
    rel = np.array([0, 0, h]) - p
    dist = np.linalg.norm(rel, axis=-1)
    cos_t = rel[..., 2] / dist
    above = np.arccos(np.clip(cos_t, -1, 1)) + np.arcsin(np.clip(r / dist, 0, 1)) < np.pi / 2 - 1e-3
    return (np.asarray(gb.prim_id) == 0) & above, 1 - cos_t * (r / dist) ** 2


def test_plane_alone_is_exactly_one_even_at_grazing_angles():
    s = make_scene(cam((0, 0, 0.05), (0, 5, 0)), [plane([0, 0, 0], [0, 0, 1])])
    gb = gbuffer(s)
    assert 0.3 < float(gb.mask.mean()) < 0.7  # floor below, sky above the horizon
    v, err = ambient_occlusion(KEY, s, gb, samples=N)
    np.testing.assert_array_equal(np.asarray(v), 1.0)
    np.testing.assert_array_equal(np.asarray(err), 0.0)


def test_no_self_occlusion_at_large_coordinates():
    """Convex shapes near 1e3: with rays bounded well below their spacing nothing can occlude
    a surface point but the surface itself, so any loss of visibility is acne."""
    c = np.array([1000.0, -1000.0, 1000.0])
    tet = c + [[2.0, 0, 0], [3.0, 0.2, 0], [2.4, 1.0, 0], [2.5, 0.4, 0.9]]
    prims = [
        sphere(c + [-2.0, 0, 0.5], 0.8),
        box(c + [-0.5, -0.5, 0], c + [0.5, 0.5, 1.0]),
        mesh(tet, [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]]),
    ]
    s = make_scene(cam(c + [0.5, -6.0, 3.0], c + [0.0, 0.0, 0.4], fov=50), prims)
    gb = gbuffer(s)
    assert set(np.unique(np.asarray(gb.prim_id))) == {-1, 0, 1, 2}
    v, err = ambient_occlusion(KEY, s, gb, samples=N, max_distance=0.3)
    np.testing.assert_array_equal(np.asarray(v), 1.0)
    np.testing.assert_allclose(
        np.asarray(ao_ray_offset(gb.position, s.camera.eye))[np.asarray(gb.mask)], 2e-6 * 1000.0 * 1.001, rtol=2e-3
    )


def test_ray_offset_is_relative_to_coordinates_and_camera_distance():
    # max(2e-6 max_i |p_i|, 2e-5 |p - eye|), written out in numpy
    p = np.array([[0.0, 0.0, 0.0], [1e3, -2e3, 5.0], [1e-3, 0.0, 0.0], [3.0, 4.0, 0.0]], np.float32)
    eye = np.array([0.0, 0.0, 1e-3], np.float32)
    want = np.maximum(2e-6 * np.abs(p).max(-1), 2e-5 * np.linalg.norm(p - eye, axis=-1))
    got = ao_ray_offset(jnp.asarray(p), jnp.asarray(eye))
    assert got.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-6)
    with pytest.raises(ValueError, match="ao_ray_offset: eye"):
        ao_ray_offset(jnp.asarray(p), jnp.zeros(2))


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_ground_truth_is_the_same_at_any_scene_scale(scale):
    """The sphere over the floor scaled with its camera and reach: the same rays hit the same
    things, so visibility agrees with the unit scene but for rays that graze an edge."""

    def scene(k):
        c = cam((0, -0.01 * k, 6 * k), (0, 0, 0), up=(0, 1, 0), size=24)
        c["near"], c["far"] = 0.05 * k, 100.0 * k
        return make_scene(c, [plane([0, 0, 0], [0, 0, 1]), sphere([0, 0, 1.5 * k], 0.5 * k)])

    def trace(k):
        s = scene(k)
        gb = gbuffer(s)
        return gb, ambient_occlusion(KEY, s, gb, samples=64, max_distance=2.0 * k)[0]

    (gb1, v1), (gbs, vs) = trace(1.0), trace(scale)
    np.testing.assert_array_equal(np.asarray(gbs.mask), np.asarray(gb1.mask))
    diff = np.abs(np.asarray(vs) - np.asarray(v1))
    assert np.mean(diff > 0) < 0.02 and diff.max() <= 2 / 64, (np.mean(diff > 0), diff.max())


def test_sphere_above_floor():
    """O = cos(theta) (r/D)^2 for a floor point seeing a sphere entirely above its horizon."""
    s = sphere_scene()
    gb = gbuffer(s)
    v, err = ambient_occlusion(KEY, s, gb, samples=N)
    use, truth = sphere_truth(gb)
    assert use.sum() > 1000
    judge(np.asarray(v)[use], truth[use])
    assert np.all(np.asarray(v)[~np.asarray(gb.mask)] == 1)


@pytest.mark.parametrize("beta", [60.0, 90.0])
def test_crease(beta):
    """Infinite plane meeting the floor at interior angle beta: O = (1 + cos beta)/2 at every
    point of both planes (scale invariance)."""
    s = crease(beta)
    gb = gbuffer(s)
    v, err = ambient_occlusion(KEY, s, gb, samples=N)
    m = np.asarray(gb.mask)
    assert m.sum() > 1500
    judge(np.asarray(v)[m], np.full(m.sum(), 1 - (1 + np.cos(np.radians(beta))) / 2))


def test_finite_wall():
    """Long wall of height H (a box) at distance d in front of a floor point:
    O = (1 - d / sqrt(d^2 + H^2)) / 2."""
    H = 1.0
    s = make_scene(
        cam((-4.0, 0.3, 2.5), (-0.9, 0.0, 0.0)), [plane([0, 0, 0], [0, 0, 1]), box([0.0, -500.0, 0.0], [0.2, 500.0, H])]
    )
    gb = gbuffer(s)
    v, _ = ambient_occlusion(KEY, s, gb, samples=N)
    p = np.asarray(gb.position, np.float64)
    use = (np.asarray(gb.prim_id) == 0) & (p[..., 0] < 0)
    assert use.sum() > 1000
    d = -p[..., 0]
    judge(np.asarray(v)[use], (1 - 0.5 * (1 - d / np.sqrt(d**2 + H**2)))[use])


def test_bounded_wall_and_ceiling():
    """Rays bounded by R: infinite wall at distance d, c = d/R: O = (acos c - c sqrt(1-c^2))/pi;
    parallel ceiling at height h, c = h/R: O = 1 - c^2."""
    R = 1.5
    wall = two_planes([1.0, 0.0, 0.0])  # x = 0 wall, floor z = 0: distance to the other plane
    gb = gbuffer(wall)
    v, _ = ambient_occlusion(KEY, wall, gb, samples=N, max_distance=R)
    p = np.asarray(gb.position, np.float64)
    pid, m = np.asarray(gb.prim_id), np.asarray(gb.mask)
    c = np.minimum(np.where(pid == 0, p[..., 0], p[..., 2]) / R, 1.0)
    judge(np.asarray(v)[m], (1 - (np.arccos(c) - c * np.sqrt(1 - c**2)) / np.pi)[m])

    h = 0.9
    ceil = two_planes([0.0, 0.0, -1.0], point2=(0, 0, h), eye=(0.0, -2.0, 0.6), target=(0.0, 1.0, 0.1))
    gb = gbuffer(ceil)
    v, _ = ambient_occlusion(KEY, ceil, gb, samples=N, max_distance=jnp.float32(R))
    m = np.asarray(gb.mask)
    assert m.sum() > 1500
    judge(np.asarray(v)[m], np.full(m.sum(), (h / R) ** 2))


@pytest.mark.parametrize("sampler", ["random", "r2"])
def test_standard_error_is_honest(sampler):
    """Every pixel of a 60-degree crease has V = 1/4: the reported error matches
    sqrt(V(1-V)/N); the spread of the estimates matches it for independent samples and stays
    at or below it for the R2 sequence."""
    s = crease(60.0)
    gb = gbuffer(s)
    v, err = ambient_occlusion(KEY, s, gb, samples=N, sampler=sampler)
    m = np.asarray(gb.mask)
    v, err = np.asarray(v)[m].astype(np.float64), np.asarray(err)[m].astype(np.float64)
    sigma = np.sqrt(0.25 * 0.75 / N)
    np.testing.assert_allclose(err, np.sqrt(v * (1 - v) / N), rtol=1e-5)
    np.testing.assert_allclose(np.sqrt(np.mean(err**2)), sigma, rtol=0.05)
    ratio = np.std(v - 0.25) / sigma
    if sampler == "random":
        assert 0.9 < ratio < 1.1, ratio  # ~2000 pixels: the sample std is within ~2% (1 sigma)
    else:
        assert ratio < 1.05, ratio


def test_deterministic_and_independent_of_chunking(capsys):
    s = sphere_scene()
    gb = gbuffer(s)
    a = ambient_occlusion(KEY, s, gb, samples=N)
    b = ambient_occlusion(KEY, s, gb, samples=N)
    with pytest.raises(TypeError, match=r"ambient_occlusion: arguments are \(key, scene, gbuffer"):
        ambient_occlusion(s, KEY, gb, samples=N)  # the old (scene, key) order is refused, with the fix in the message
    d = ambient_occlusion(KEY, s, gb, samples=N, chunk_size=1000, progress=True)
    for other in (b, d):
        np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(other[0]))
        np.testing.assert_array_equal(np.asarray(a[1]), np.asarray(other[1]))
    assert "3/3 chunks" in capsys.readouterr().err
    e = ambient_occlusion(jax.random.key(8), s, gb, samples=N)
    assert np.any(np.asarray(e[0]) != np.asarray(a[0]))
    # a legacy uint32 key works, and the G-buffer is traced when not given
    f = ambient_occlusion(jax.random.PRNGKey(7), s, samples=N)
    assert f[0].shape == (SIZE, SIZE)


def test_jit_vmap_over_keys():
    s = sphere_scene()
    gb = gbuffer(s)
    keys = jax.random.split(KEY, 2)
    batched = jax.jit(jax.vmap(lambda k: ambient_occlusion(k, s, gb, samples=N)[0]))(keys)
    for i in range(2):
        np.testing.assert_array_equal(
            np.asarray(batched[i]), np.asarray(ambient_occlusion(keys[i], s, gb, samples=N)[0])
        )


def test_float64_dtype_and_closed_form(x64):
    s = sphere_scene(jnp.float64)
    gb = gbuffer(s)
    v, err = ambient_occlusion(KEY, s, gb, samples=N)
    assert v.dtype == jnp.float64 and err.dtype == jnp.float64
    use, truth = sphere_truth(gb)
    judge(np.asarray(v)[use], truth[use])


def test_gradients_finite():
    s = make_scene(
        cam((0, -0.01, 6), (0, 0, 0), up=(0, 1, 0), size=12), [plane([0, 0, 0], [0, 0, 1]), sphere([0, 0, 1.0], 0.5)]
    )
    grads = eqx.filter_grad(lambda sc: jnp.sum(ambient_occlusion(KEY, sc, samples=8)[0]))(s)
    for leaf in jax.tree_util.tree_leaves(eqx.filter(grads, eqx.is_inexact_array)):
        assert np.all(np.isfinite(np.asarray(leaf)))


def test_rejects_bad_arguments():
    s = make_scene(cam((0, -3, 2), (0, 0, 0), size=8), [plane([0, 0, 0], [0, 0, 1])])
    with pytest.raises(TypeError, match="key must be a PRNG key"):
        ambient_occlusion(np.zeros(3, np.float32), s, samples=4)
    with pytest.raises(TypeError, match="samples"):
        ambient_occlusion(KEY, s, samples=4.0)
    with pytest.raises(ValueError, match="samples"):
        ambient_occlusion(KEY, s, samples=0)
    with pytest.raises(ValueError, match="sampler"):
        ambient_occlusion(KEY, s, samples=4, sampler="sobol")
    with pytest.raises(ValueError, match="max_distance"):
        ambient_occlusion(KEY, s, samples=4, max_distance=-1.0)
    traced = jax.jit(lambda d: ambient_occlusion(KEY, s, samples=4, max_distance=d)[0])
    with pytest.raises(jax.errors.JaxRuntimeError, match="max_distance must be > 0"):
        jax.block_until_ready(traced(jnp.float32(0.0)))  # traced: it had given AO 1 everywhere
    with pytest.raises(TypeError, match="samples"):
        ambient_occlusion(KEY, s)  # samples is required  # noqa


def test_occluded_zero_direction_and_traced_reach():
    from jaxfx.scene import occluded

    s = make_scene(cam([0, -4, 2], [0, 0, 0]), [sphere([0, 0, 0], 1), box([5, 5, 5], [6, 6, 6])])
    inside = jnp.asarray([[0.0, 0, 0], [5.5, 5.5, 5.5]])  # origins inside the sphere and the box
    np.testing.assert_array_equal(occluded(s, inside, jnp.ones((2, 3))), [True, True])
    # a zero direction hits nothing, as documented (inside a solid it had counted as a hit)
    np.testing.assert_array_equal(occluded(s, inside, jnp.zeros((2, 3))), [False, False])
    f = eqx.filter_jit(lambda m: occluded(s, inside, jnp.ones((2, 3)), max_distance=m))
    assert bool(jnp.all(f(jnp.float32(2.0))))
    with pytest.raises(Exception, match="occluded: max_distance must be > 0"):
        jax.block_until_ready(f(jnp.float32(-1.0)))


def test_ground_truth_renormalises_gbuffer_normals():
    # a user's G-buffer with normals of length 2, 0.5, 1e-3 gives the unit normals' AO (the
    # sample frame assumed unit normals: length 0.5 had read 0.44 where a crease reads 0.5)
    from jaxfx.gbuffer import GBuffer
    from jaxfx.scene import trace_gbuffer

    s = make_scene(cam([3, -3, 2], [1, 0, 0], fov=40.0), [plane([0, 0, 0], [0, 0, 1]), plane([0, 0, 0], [1, 0, 0])])
    gb = trace_gbuffer(s)
    key = jax.random.key(0)
    ref = np.asarray(ambient_occlusion(key, s, gb, samples=32)[0])
    for scale in (2.0, 0.5, 1e-3):
        g2 = GBuffer(gb.depth, gb.normal, gb.mask, world_normal=gb.world_normal * scale, position=gb.position)
        np.testing.assert_allclose(np.asarray(ambient_occlusion(key, s, g2, samples=32)[0]), ref, atol=1e-6)


def test_make_scene_casts_the_camera_to_the_scene_dtype(x64):
    from jaxfx.camera import look_at
    from jaxfx.scene import trace_gbuffer

    c32 = look_at((0, -4, 2), (0, 0, 0), width=4, height=4, dtype=jnp.float32)
    s = make_scene(c32, [sphere([0, 0, 0], 1)], dtype=jnp.float64)
    assert s.camera.eye.dtype == s.sphere_center.dtype == trace_gbuffer(s).depth.dtype == jnp.float64
    c64 = look_at((0, -4, 2), (0, 0, 0), width=4, height=4, dtype=jnp.float64)
    s = make_scene(c64, [sphere([0, 0, 0], 1)], dtype=jnp.float32)
    assert s.camera.eye.dtype == trace_gbuffer(s).depth.dtype == jnp.float32
