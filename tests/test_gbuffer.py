"""jaxfx.gbuffer: octahedral packing against its documented round-trip bounds (measured
as the true angle between unit vectors), and downsampling that only ever picks pixels."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfx import camera as C
from jaxfx import gbuffer as G


def angle(a, b):
    """Angle between unit vectors via the chord (accurate near 0, unlike arccos)."""
    return 2.0 * np.arcsin(
        np.clip(np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=-1) / 2, 0, 1)
    )


def unit_vectors(rng, n):
    v = rng.normal(size=(n, 3))
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    # the octahedron's vertices, edges and the folded hemisphere's seams
    special = np.array(
        [
            [0, 0, 1],
            [0, 0, -1],
            [1, 0, 0],
            [-1, 0, 0],
            [0, 1, 0],
            [0, -1, 0],
            [1, 1, 0],
            [-1, 1, 0],
            [1, -1, 1e-9],
            [0.5, -0.5, -0.7],
        ],
        float,
    )
    special /= np.linalg.norm(special, axis=-1, keepdims=True)
    return np.concatenate([v, special])


@pytest.mark.parametrize("bits,bound", [(None, 1e-6), (16, 7e-5), (10, 4.2e-3), (8, 1.7e-2)])
def test_round_trip_error_within_documented_bound(bits, bound, rng):
    n = unit_vectors(rng, 200_000).astype(np.float32)
    depth = rng.uniform(0.1, 1e3, len(n)).astype(np.float32)
    packed = G.pack_normal_depth(jnp.asarray(n), jnp.asarray(depth), bits=bits)
    assert packed.shape == (len(n), 3) and packed.dtype == jnp.float32
    assert float(packed[:, :2].min()) >= 0.0 and float(packed[:, :2].max()) <= 1.0
    m, d = G.unpack_normal_depth(packed)
    np.testing.assert_array_equal(d, depth)
    err = angle(m, n)
    assert err.max() <= bound, err.max()
    np.testing.assert_allclose(np.linalg.norm(np.asarray(m, np.float64), axis=-1), 1.0, atol=2e-7)


def test_octahedral_closed_form_values():
    e = G.octahedral_encode(jnp.asarray([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(e, [[0, 0], [1, 1], [1, 0], [0, 0]], atol=1e-7)
    np.testing.assert_allclose(G.octahedral_decode(jnp.asarray([[0.0, 0.0]])), [[0, 0, 1]], atol=1e-7)
    g = jax.jacfwd(lambda v: G.octahedral_decode(G.octahedral_encode(v)))(jnp.asarray([0.0, 0.0, 0.0]))
    assert bool(jnp.all(jnp.isfinite(g)))


def test_pack_keeps_sky_and_float64(x64):
    n = jnp.asarray([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    d = jnp.asarray([jnp.inf, 2.0])
    p = G.pack_normal_depth(n, d)
    assert p.dtype == jnp.float64
    m, dd = G.unpack_normal_depth(p)
    assert bool(jnp.isinf(dd[0])) and float(dd[1]) == 2.0
    np.testing.assert_allclose(m, n, atol=1e-15)


def gbuffer(rng, h=6, w=8):
    cam = C.look_at((0, -3, 2), (0, 0, 0), width=w, height=h)
    depth = rng.uniform(1.0, 5.0, (h, w)).astype(np.float32)
    depth[0, 0] = depth[0, 1] = depth[1, 0] = np.inf  # a block with one finite pixel
    depth[4:6, 6:8] = np.inf  # an all-sky block
    d = jnp.asarray(depth)
    ids = jnp.arange(h * w, dtype=jnp.int32).reshape(h, w)
    albedo = jnp.asarray(rng.random((h, w, 3)), jnp.float32)
    return G.GBuffer(
        d, C.normals_from_depth(cam, d), prim_id=ids, albedo=albedo, uv=jnp.asarray(rng.random((h, w, 2)), jnp.float32)
    )


@pytest.mark.parametrize("mode", G.DEPTH_MODES)
def test_downsample_picks_one_pixel_per_block(mode, rng):
    gb = gbuffer(rng)
    lo = G.downsample(gb, depth_mode=mode)
    assert lo.shape == (3, 4)
    depth = np.asarray(gb.depth)
    blocks = depth.reshape(3, 2, 4, 2).transpose(0, 2, 1, 3).reshape(3, 4, 4)
    ids = np.asarray(lo.prim_id)
    rows, cols = ids // 8, ids % 8
    # every field comes from the same chosen pixel of its own block (nothing averaged)
    np.testing.assert_array_equal(rows // 2, np.arange(3)[:, None].repeat(4, 1))
    np.testing.assert_array_equal(cols // 2, np.arange(4)[None].repeat(3, 0))
    for name in ("depth", "normal", "albedo", "uv", "mask"):
        np.testing.assert_array_equal(getattr(lo, name), np.asarray(getattr(gb, name))[rows, cols])
    if mode == "min":
        ref = np.where(
            np.isfinite(blocks).any(-1), np.nanmin(np.where(np.isfinite(blocks), blocks, np.inf), -1), np.inf
        )
        np.testing.assert_array_equal(lo.depth, ref)
        assert np.isfinite(lo.depth[0, 0])  # one finite pixel wins over sky
    elif mode == "max":
        ref = np.where(np.isfinite(blocks).any(-1), np.max(np.where(np.isfinite(blocks), blocks, -np.inf), -1), np.inf)
        np.testing.assert_array_equal(lo.depth, ref)
    else:
        np.testing.assert_array_equal(lo.depth, blocks[..., 0])
    assert bool(jnp.isinf(lo.depth[2, 3])) and not bool(lo.mask[2, 3])


def test_downsample_under_jit_and_vmap(rng):
    gb = gbuffer(rng)
    batch = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), gb)
    lo = jax.jit(jax.vmap(G.downsample))(batch)
    assert lo.depth.shape == (2, 3, 4) and lo.depth.dtype == jnp.float32
    np.testing.assert_array_equal(lo.depth[1], G.downsample(gb).depth)
    g = jax.grad(
        lambda d: jnp.sum(
            jnp.where(
                jnp.isfinite(G.downsample(G.GBuffer(d, gb.normal)).depth),
                G.downsample(G.GBuffer(d, gb.normal)).depth,
                0.0,
            )
        )
    )(gb.depth)
    assert bool(jnp.all(jnp.isfinite(g)))


def test_pack_under_jit_vmap(rng):
    n = jnp.asarray(unit_vectors(rng, 40)[:40].reshape(2, 4, 5, 3), jnp.float32)
    d = jnp.ones((2, 4, 5), jnp.float32)
    p = jax.jit(jax.vmap(lambda a, b: G.pack_normal_depth(a, b, bits=10)))(n, d)
    assert p.shape == (2, 4, 5, 3)
    m, _ = jax.vmap(G.unpack_normal_depth)(p)
    assert angle(m, n).max() <= 4.2e-3


@pytest.mark.parametrize(
    "call,exc,words",
    [
        (lambda: G.GBuffer(jnp.ones((4, 4)), jnp.ones((4, 4, 2))), ValueError, ["GBuffer", "normal", "(4, 4, 3)"]),
        (
            lambda: G.GBuffer(jnp.ones((4, 4), jnp.int32), jnp.ones((4, 4, 3))),
            TypeError,
            ["GBuffer", "depth", "floating"],
        ),
        (
            lambda: G.GBuffer(jnp.ones((4, 4)), jnp.ones((4, 4, 3)), uv=jnp.ones((4, 4, 3))),
            ValueError,
            ["GBuffer", "uv", "(4, 4, 2)"],
        ),
        (lambda: G.downsample(G.GBuffer(jnp.ones((5, 4)), jnp.ones((5, 4, 3)))), ValueError, ["downsample", "even"]),
        (
            lambda: G.downsample(G.GBuffer(jnp.ones((4, 4)), jnp.ones((4, 4, 3))), depth_mode="mean"),
            ValueError,
            ["downsample", "depth_mode", "'mean'"],
        ),
        (
            lambda: G.pack_normal_depth(jnp.ones((4, 3)), jnp.ones(4), bits=17),
            ValueError,
            ["pack_normal_depth", "bits", "17"],
        ),
        (
            lambda: G.pack_normal_depth(jnp.ones((4, 3)), jnp.ones(5)),
            ValueError,
            ["pack_normal_depth", "depth", "(4,)"],
        ),
        (lambda: G.unpack_normal_depth(jnp.ones((4, 2))), ValueError, ["unpack_normal_depth", "packed", "3"]),
    ],
)
def test_bad_input_messages(call, exc, words):
    with pytest.raises(exc) as info:
        call()
    for word in words:
        assert word in str(info.value), (word, str(info.value))


@pytest.mark.parametrize("dtype", [jnp.float16, jnp.bfloat16])
def test_half_precision_octahedral_round_trip(dtype, rng):
    # computed in float32: the round trip is off only by the half-precision rounding of the
    # stored coordinates and of the result (a few ulps of the dtype)
    v = rng.normal(size=(64, 3))
    n = jnp.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True), dtype)
    e = G.octahedral_encode(n)
    back = G.octahedral_decode(e)
    assert e.dtype == dtype and back.dtype == dtype
    np.testing.assert_allclose(
        np.asarray(back, np.float32), np.asarray(n, np.float32), atol=8 * float(jnp.finfo(dtype).eps)
    )
    packed = G.pack_normal_depth(n, jnp.ones(64, dtype))
    nn, d = G.unpack_normal_depth(packed)
    assert packed.dtype == dtype and nn.dtype == dtype and d.dtype == dtype


def test_huge_and_subnormal_vectors_encode_like_unit_ones(rng):
    v = rng.normal(size=(16, 3)).astype(np.float32)
    unit = G.octahedral_encode(jnp.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True)))
    # |x| + |y| + |z| would overflow without the rescale; (XLA:CPU reads subnormal inputs as 0,
    # so a subnormal vector is the zero vector, which encodes as (0, 0))
    for s in (1e38, 1e-30):
        np.testing.assert_allclose(G.octahedral_encode(jnp.asarray(v * np.float32(s))), unit, atol=2e-6)


def test_gbuffer_field_dtypes_are_checked():
    d, n = jnp.ones((4, 6)), jnp.zeros((4, 6, 3))
    with pytest.raises(TypeError, match="GBuffer: position must have a floating dtype, got int32"):
        G.GBuffer(d, n, position=jnp.zeros((4, 6, 3), jnp.int32))
    with pytest.raises(TypeError, match="GBuffer: prim_id must be an integer array, got float32"):
        G.GBuffer(d, n, prim_id=jnp.full((4, 6), 1.7))
    assert G.GBuffer(d, n, prim_id=np.zeros((4, 6), np.int64)).prim_id.dtype == jnp.int32
