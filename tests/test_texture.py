"""jaxfx.texture against independent references: jax.scipy.ndimage.map_coordinates (GL
LINEAR), numpy re-implementations of the GL wrap and filter formulas (docs/references.md#texture-sampling),
box averages, jax.image.resize, and the published half-texel error of texture2DBilinear."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.ndimage import map_coordinates
from jax.test_util import check_grads

from jaxfx import antipatterns
from jaxfx import texture as T

SCIPY_MODE = {"repeat": "wrap", "mirror": "reflect", "clamp": "nearest", "border": "constant"}


def np_wrap(i, n, wrap):
    """GL wrap formulas of docs/references.md#texture-sampling, written independently in numpy."""
    i = np.asarray(i)
    if wrap == "repeat":
        return np.mod(i, n), np.ones(i.shape, bool)
    if wrap == "mirror":
        m = np.mod(i, 2 * n) - n
        m = np.where(m >= 0, m, -(1 + m))
        return (n - 1) - m, np.ones(i.shape, bool)
    inside = (i >= 0) & (i < n)
    return np.clip(i, 0, n - 1), inside if wrap == "border" else np.ones(i.shape, bool)


def np_tap(tex, iy, ix, wrap, border=0.0):
    iy, oky = np_wrap(iy, tex.shape[0], wrap)
    ix, okx = np_wrap(ix, tex.shape[1], wrap)
    v = tex[iy, ix]
    ok = oky & okx
    return np.where(ok[..., None] if tex.ndim == 3 else ok, v, border)


@pytest.mark.parametrize("wrap", T.WRAPS)
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_linear_equals_map_coordinates(wrap, dtype, rng):
    with jax.enable_x64(dtype == "float64"):
        for shape in [(7, 9), (6, 5, 3), (5, 6, 5)]:  # grey, channel planes, (C,) rows per texel
            tex = jnp.asarray(rng.random(shape), dtype)
            uv = jnp.asarray(rng.uniform(-1.5, 2.5, (300, 2)), dtype)
            got = T.sample(tex, uv, filter="linear", wrap=wrap)
            assert got.dtype == jnp.dtype(dtype)
            h, w = shape[:2]
            coords = [uv[:, 1] * h - 0.5, uv[:, 0] * w - 0.5]
            chans = [tex] if len(shape) == 2 else [tex[..., c] for c in range(shape[2])]
            ref = jnp.stack([map_coordinates(t, coords, order=1, mode=SCIPY_MODE[wrap]) for t in chans], -1)
            ref = ref[..., 0] if len(shape) == 2 else ref
            np.testing.assert_allclose(got, ref, atol=3e-6 if dtype == "float32" else 1e-12)


@pytest.mark.parametrize("wrap", T.WRAPS)
def test_nearest_is_floor_u_times_n_including_ties(wrap, rng):
    tex = rng.random((5, 8, 2)).astype(np.float32)
    h, w = 5, 8
    # exact texel boundaries (ties), random points, and points far outside
    u = np.concatenate([np.arange(-16, 33) / w, rng.uniform(-3, 3, 100)]).astype(np.float32)
    v = np.concatenate([np.arange(-10, 39) / h, rng.uniform(-3, 3, 100)]).astype(np.float32)
    uv = np.stack([u, v], -1)
    got = T.sample(jnp.asarray(tex), jnp.asarray(uv), filter="nearest", wrap=wrap, border=0.25)
    # floor(u N) evaluated in the input's precision (float32), as a GPU does
    ref = np_tap(tex, np.floor(v * np.float32(h)).astype(int), np.floor(u * np.float32(w)).astype(int), wrap, 0.25)
    np.testing.assert_array_equal(got, ref)


def test_bilinear_reproduces_affine_functions(rng):
    h, w = 9, 13
    i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    tex = (0.3 + 0.7 * i - 0.2 * j).astype(np.float64)
    with jax.enable_x64(True):
        uv = rng.uniform([0.5 / w, 0.5 / h], [1 - 0.5 / w, 1 - 0.5 / h], (500, 2))
        got = T.sample(jnp.asarray(tex), jnp.asarray(uv))
        x, y = uv[:, 0] * w - 0.5, uv[:, 1] * h - 0.5
        np.testing.assert_allclose(got, 0.3 + 0.7 * y - 0.2 * x, atol=1e-12)


def np_cubic(tex, uv, weights, wrap):
    """Direct 16-tap separable cubic, a numpy loop over the 4 x 4 taps."""
    h, w = tex.shape[:2]
    x, y = uv[:, 0] * w - 0.5, uv[:, 1] * h - 0.5
    ix, iy = np.floor(x).astype(int), np.floor(y).astype(int)
    wx, wy = weights(x - ix), weights(y - iy)
    out = 0.0
    for a in range(4):
        for b in range(4):
            wgt = wy[a] * wx[b]
            out = out + (wgt[:, None] if tex.ndim == 3 else wgt) * np_tap(tex, iy + a - 1, ix + b - 1, wrap)
    return out


def bspline_w(f):
    return [(1 - f) ** 3 / 6, (3 * f**3 - 6 * f**2 + 4) / 6, (-3 * f**3 + 3 * f**2 + 3 * f + 1) / 6, f**3 / 6]


def catmull_w(f):
    # Keys cubic with a = -0.5
    return [
        (-(f**3) + 2 * f**2 - f) / 2,
        (3 * f**3 - 5 * f**2 + 2) / 2,
        (-3 * f**3 + 4 * f**2 + f) / 2,
        (f**3 - f**2) / 2,
    ]


@pytest.mark.parametrize("filt,weights", [("bspline", bspline_w), ("catmull_rom", catmull_w)])
@pytest.mark.parametrize("wrap", T.WRAPS)
def test_cubic_filters_equal_direct_16_tap_formula(filt, weights, wrap, rng, x64):
    tex = rng.random((6, 7, 3))
    uv = rng.uniform(-0.7, 1.7, (200, 2))
    got = T.sample(jnp.asarray(tex), jnp.asarray(uv), filter=filt, wrap=wrap)
    np.testing.assert_allclose(got, np_cubic(tex, uv, weights, wrap), atol=1e-12)


def test_catmull_rom_interpolates_and_bspline_smooths(rng):
    tex = jnp.asarray(rng.random((8, 8)), jnp.float32)
    centres = T.uv_grid(8, 8)
    np.testing.assert_allclose(T.sample(tex, centres, filter="catmull_rom"), tex, atol=1e-6)
    assert float(jnp.abs(T.sample(tex, centres, filter="bspline") - tex).max()) > 1e-2


@pytest.mark.parametrize("wrap", T.WRAPS)
def test_fetch_matches_numpy_indexing(wrap, rng):
    tex = rng.random((4, 6)).astype(np.float32)
    ij = rng.integers(-13, 19, (100, 2))
    got = T.fetch(jnp.asarray(tex), jnp.asarray(ij, jnp.int32), wrap=wrap, border=-1.0)
    np.testing.assert_array_equal(got, np_tap(tex, ij[:, 0], ij[:, 1], wrap, -1.0))


def test_fetch_wraps_64_bit_indices_as_they_are(rng, x64):
    # an int32 cast first would read 2^32 + 1 as row 1
    tex = rng.random((5, 6))
    ij = np.array([[2**32 + 1, 3], [-(2**40), 2**33 + 2], [3, 2**35]], np.int64)
    for wrap in T.WRAPS:
        got = T.fetch(jnp.asarray(tex), jnp.asarray(ij), wrap=wrap, border=-1.0)
        np.testing.assert_array_equal(got, np_tap(tex, ij[:, 0], ij[:, 1], wrap, -1.0))


def test_non_finite_uv_gives_border_value_and_zero_gradient():
    tex = jnp.ones((4, 4, 2), jnp.float32)
    uv = jnp.asarray([[jnp.nan, 0.5], [0.5, jnp.inf], [-jnp.inf, -jnp.inf], [0.5, 0.5]], jnp.float32)
    for filt in T.FILTERS:
        for wrap in T.WRAPS:
            out = T.sample(tex, uv, filter=filt, wrap=wrap, border=0.0)
            np.testing.assert_array_equal(out[:3], 0.0)
            np.testing.assert_allclose(out[3], 1.0, atol=1e-6)
    g = jax.grad(lambda c: T.sample(tex, c).sum())(uv)
    assert bool(jnp.all(jnp.isfinite(g)))
    np.testing.assert_array_equal(g[:3], 0.0)


def test_huge_finite_uv_is_safe():
    tex = jnp.arange(12.0, dtype=jnp.float32).reshape(3, 4)
    uv = jnp.asarray([[1e30, -1e30], [3e9, 0.5]], jnp.float32)
    out = T.sample(tex, uv, wrap="clamp")
    np.testing.assert_array_equal(out, [tex[0, 3], tex[1, 3]])


def test_mip_levels_are_box_averages(rng):
    tex = rng.random((16, 8, 3)).astype(np.float32)
    pyr = T.mip_pyramid(jnp.asarray(tex))
    assert [p.shape[:2] for p in pyr] == [(16, 8), (8, 4), (4, 2), (2, 1), (1, 1)]
    for l, level in enumerate(pyr[:4]):
        b = 2**l
        ref = tex.reshape(16 // b, b, 8 // b, b, 3).mean(axis=(1, 3))
        np.testing.assert_allclose(level, ref, atol=1e-6)
    np.testing.assert_allclose(pyr[4][0, 0], tex.mean(axis=(0, 1)), atol=1e-6)


def test_mip_odd_sizes_use_area_weights(rng):
    """A level of an odd-sized texture averages the previous level over each texel's
    footprint [k N/n, (k+1) N/n): reference by a numpy loop over the 1D overlaps."""
    tex = rng.random((5, 7)).astype(np.float64)

    def box(n_in, n_out):
        m = np.zeros((n_out, n_in))
        for k in range(n_out):
            a, b = k * n_in / n_out, (k + 1) * n_in / n_out
            for j in range(n_in):
                m[k, j] = max(0.0, min(b, j + 1) - max(a, j)) / (b - a)
        return m

    with jax.enable_x64(True):
        pyr = T.mip_pyramid(jnp.asarray(tex))
        assert [p.shape for p in pyr] == [(5, 7), (2, 3), (1, 1)]
        np.testing.assert_allclose(pyr[1], box(5, 2) @ tex @ box(7, 3).T, atol=1e-12)
        np.testing.assert_allclose(pyr[2], box(2, 1) @ pyr[1] @ box(3, 1).T, atol=1e-12)


def test_trilinear_is_continuous_in_lod_and_nearest_mip_pops(rng):
    pyr = T.mip_pyramid(jnp.asarray(rng.random((32, 32)), jnp.float32))
    uv = jnp.asarray(rng.random((64, 2)), jnp.float32)
    for k in (1.0, 2.0, 3.0):
        lo = T.sample_mip(pyr, uv, jnp.full(64, k - 1e-4), filter="trilinear")
        hi = T.sample_mip(pyr, uv, jnp.full(64, k + 1e-4), filter="trilinear")
        assert float(jnp.abs(lo - hi).max()) < 1e-3
        exact = T.sample_mip(pyr, uv, jnp.full(64, k), filter="trilinear")
        np.testing.assert_allclose(exact, T.sample(pyr[int(k)], uv), atol=1e-6)
    lo = T.sample_mip(pyr, uv, jnp.full(64, 1.5 - 1e-4), filter="linear_mipmap_nearest")
    hi = T.sample_mip(pyr, uv, jnp.full(64, 1.5 + 1e-4), filter="linear_mipmap_nearest")
    np.testing.assert_allclose(lo, T.sample(pyr[1], uv), atol=1e-6)
    np.testing.assert_allclose(hi, T.sample(pyr[2], uv), atol=1e-6)
    # lod is clamped to the chain; NaN lod reads level 0
    np.testing.assert_allclose(T.sample_mip(pyr, uv, jnp.full(64, 99.0)), T.sample(pyr[-1], uv), atol=1e-6)
    np.testing.assert_allclose(T.sample_mip(pyr, uv, jnp.full(64, jnp.nan)), T.sample(pyr[0], uv), atol=1e-6)


def test_lod_of_uniform_2x_minification_is_one():
    n = 64
    screen = n // 2

    def uv_fn(xy):  # a screen of 32 pixels covers the whole 64-texel texture
        return xy / screen

    c = jnp.arange(screen, dtype=jnp.float32) + 0.5
    xy = jnp.stack(jnp.meshgrid(c, c, indexing="xy"), -1)
    dx, dy = T.uv_derivatives(uv_fn, xy)
    np.testing.assert_allclose(T.lod_from_derivatives(dx, dy, (n, n)), 1.0, atol=1e-6)
    qx, qy = T.uv_derivatives_quad(uv_fn(xy))
    np.testing.assert_allclose(T.lod_from_derivatives(qx, qy, (n, n)), 1.0, atol=1e-5)
    # anisotropic: the larger axis footprint wins (GL's rho = max)
    dx2, dy2 = T.uv_derivatives(lambda p: p * jnp.asarray([[[1 / 16, 1 / 64]]], jnp.float32), xy)
    np.testing.assert_allclose(T.lod_from_derivatives(dx2, dy2, (n, n)), 2.0, atol=1e-6)


def test_quad_derivatives_follow_gpu_quads():
    rng = np.random.default_rng(3)
    uv = jnp.asarray(rng.random((4, 6, 2)), jnp.float32)
    dx, dy = T.uv_derivatives_quad(uv)
    np.testing.assert_allclose(dx[1, 3], uv[0, 3] - uv[0, 2])
    np.testing.assert_allclose(dy[1, 3], uv[1, 2] - uv[0, 2])


@pytest.mark.parametrize("shape", [(4, 6), (5, 7), (2, 3)])
def test_quad_derivatives_every_pixel_against_a_loop(shape):
    # every pixel, odd last rows and columns included (they take the quad before theirs),
    # against a plain loop over the GPU's quads
    h, w = shape
    uv = np.random.default_rng(4).random((h, w, 2)).astype(np.float32)
    dx, dy = (np.asarray(d) for d in T.uv_derivatives_quad(jnp.asarray(uv)))
    want_x, want_y = np.empty_like(uv), np.empty_like(uv)
    for i in range(h):
        for j in range(w):
            a, b = 2 * min(i // 2, h // 2 - 1), 2 * min(j // 2, w // 2 - 1)  # the quad's corner
            want_x[i, j] = uv[a, b + 1] - uv[a, b]
            want_y[i, j] = uv[a + 1, b] - uv[a, b]
    np.testing.assert_array_equal(dx, want_x)
    np.testing.assert_array_equal(dy, want_y)


@pytest.mark.parametrize(
    "shape_in,shape_out", [((6, 10), (12, 20)), ((12, 20), (6, 10)), ((7, 9), (10, 25)), ((5, 6), (13, 17))]
)
def test_resize_linear_equals_jax_image_resize(shape_in, shape_out, rng, x64):
    img = jnp.asarray(rng.random(shape_in + (2,)))
    got = T.resize(img, shape_out, filter="linear")
    ref = jax.image.resize(img, shape_out + (2,), "linear", antialias=False)
    np.testing.assert_allclose(got, ref, atol=1e-12)


@pytest.mark.parametrize("filt", T.FILTERS)
@pytest.mark.parametrize("wrap", ["clamp", "repeat", "mirror"])
def test_resize_equals_sampling_at_output_centres(filt, wrap, rng, x64):
    img = jnp.asarray(rng.random((7, 10)))
    # both axes phased (one interleave), one phased and one gathered, both gathered
    for shape in [(14, 20), (3, 5), (21, 4), (14, 31), (9, 31)]:
        got = T.resize(img, shape, filter=filt, wrap=wrap)
        ref = (
            np_cubic(
                np.asarray(img),
                np.asarray(T.uv_grid(*shape, dtype=jnp.float64)).reshape(-1, 2),
                {"bspline": bspline_w, "catmull_rom": catmull_w}[filt],
                wrap,
            ).reshape(shape)
            if filt in ("bspline", "catmull_rom")
            else T.sample(img, T.uv_grid(*shape, dtype=jnp.float64), filter=filt, wrap=wrap)
        )
        np.testing.assert_allclose(got, ref, atol=1e-12)


def test_naive_shader_bilinear_is_shifted_half_a_texel(rng):
    """docs/references.md#texture-sampling: texture2DBilinear with a NEAREST sampler equals the correct bilinear
    at uv + half a texel; with a LINEAR sampler it jumps at texel boundaries."""
    h, w = 8, 8
    tex = jnp.asarray(rng.random((h, w)), jnp.float32)
    uv = jnp.asarray(rng.uniform(0.1, 0.75, (200, 2)), jnp.float32)
    naive = antipatterns.naive_shader_bilinear(tex, uv, sampler="nearest")
    shifted = T.sample(tex, uv + jnp.asarray([[0.5 / w, 0.5 / h]], jnp.float32))
    np.testing.assert_allclose(naive, shifted, atol=1e-5)
    assert float(jnp.abs(naive - T.sample(tex, uv)).max()) > 0.05
    # unit step, LINEAR sampler: a jump of ~0.47 where the fract() weight wraps
    step = jnp.asarray(np.repeat((np.arange(w) >= 4)[None].astype(np.float32), h, 0))
    eps = 1e-4
    u = jnp.asarray([4.0 / w - eps, 4.0 / w + eps], jnp.float32)
    pts = jnp.stack([u, jnp.full(2, 0.5, jnp.float32)], -1)
    jump = antipatterns.naive_shader_bilinear(step, pts, sampler="linear")
    correct = T.sample(step, pts)
    assert abs(float(jump[1] - jump[0])) > 0.4
    assert abs(float(correct[1] - correct[0])) < 1e-2


def test_jit_vmap_dtype_and_gradients(rng):
    tex = jnp.asarray(rng.random((2, 6, 7, 3)), jnp.float32)
    uv = jnp.asarray(rng.random((2, 10, 2)), jnp.float32)
    for filt in T.FILTERS:

        def f(t, c, filt=filt):
            return T.sample(t, c, filter=filt, wrap="repeat")

        batched = jax.jit(jax.vmap(f))(tex, uv)
        assert batched.dtype == jnp.float32 and batched.shape == (2, 10, 3)
        np.testing.assert_allclose(batched[1], jax.jit(f)(tex[1], uv[1]), atol=1e-6)
        gt, gu = jax.jit(jax.grad(lambda t, c: f(t, c).sum(), argnums=(0, 1)))(tex[0], uv[0])  # noqa: B023
        assert bool(jnp.all(jnp.isfinite(gt))) and bool(jnp.all(jnp.isfinite(gu)))
    pyr = jax.jit(T.mip_pyramid)(tex[0])
    out = jax.jit(jax.vmap(lambda c: T.sample_mip(pyr, c, jnp.asarray(1.3, jnp.float32))))(uv)
    assert out.shape == (2, 10, 3) and out.dtype == jnp.float32
    g = jax.jit(jax.grad(lambda p, c: T.sample_mip(p, c, jnp.full(10, 0.7, jnp.float32)).sum()))(pyr, uv[0])
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in g)
    r = jax.jit(jax.vmap(lambda t: T.resize(t, (12, 5), filter="catmull_rom")))(tex)
    assert r.shape == (2, 12, 5, 3) and r.dtype == jnp.float32


@pytest.mark.parametrize("filt", ["linear", "catmull_rom", "bspline"])
def test_check_grads_float64(filt, rng, x64):
    tex = jnp.asarray(rng.random((5, 6)))
    # keep away from texel boundaries, where bilinear has kinks
    uv = jnp.asarray((np.array([[1.3, 2.2], [3.6, 0.4], [4.45, 3.3]]) + 0.5) / np.array([6, 5]))
    # jitted: the checks' many evaluations run one compiled program, not op-by-op dispatch
    f = jax.jit(lambda t, c: T.sample(t, c, filter=filt, wrap="mirror"))
    # second order in reverse mode (vjp of vjp), forward mode to first order (18.7 -> 9.2 s);
    # the bilinear taps' own JVP rule is checked to second order in both modes below
    check_grads(f, (tex, uv), order=2, modes=("rev",), eps=1e-4)
    check_grads(f, (tex, uv), order=1, modes=("fwd",), eps=1e-4)


@pytest.mark.parametrize("wrap", ["clamp", "border"])
def test_bilinear_taps_derivatives(wrap, rng, x64):
    # grey textures and those of more than 4 channels are sampled by taps of the flat texture,
    # whose JVP rule gathers the taps once for the value and every tangent (texture, uv and
    # border tangents). References: finite differences to second order in both modes, and a
    # ramp texel(i, j) = 2 j + 3 i, whose bilinear sample inside is 2 (u W - 0.5) + 3 (v H - 0.5)
    uv = jnp.asarray((np.array([[1.3, 2.2], [3.6, 0.4], [4.45, 3.3], [-1.7, 2.6], [6.8, 5.3]]) + 0.5) / [6, 5])
    b = jnp.asarray(0.25)
    for tex in (jnp.asarray(rng.random((5, 6))), jnp.asarray(rng.random((5, 6, 5)))):
        f = jax.jit(lambda t, c, b: T.sample(t, c, wrap=wrap, border=b if t.ndim == 2 else jnp.full(5, b)))  # noqa: B023
        check_grads(f, (tex, uv, b), order=2 if tex.ndim == 2 else 1, modes=("fwd", "rev"), eps=1e-4)
    ramp = jnp.asarray(2.0 * np.arange(6)[None, :] + 3.0 * np.arange(5)[:, None])
    inside = uv[:3]
    for d, rate in (([1.0, 0.0], 2.0 * 6), ([0.0, 1.0], 3.0 * 5)):
        _, tangent = jax.jvp(
            lambda c: T.sample(ramp, c, wrap=wrap), (inside,), (jnp.broadcast_to(jnp.asarray(d), inside.shape),)
        )
        np.testing.assert_allclose(np.asarray(tangent), rate, rtol=1e-12)


def test_float64_kept_everywhere(rng, x64):
    tex = jnp.asarray(rng.random((8, 8, 2)))
    uv = jnp.asarray(rng.random((5, 2)))
    assert T.sample(tex, uv).dtype == jnp.float64
    assert T.fetch(tex, jnp.zeros((5, 2), jnp.int32)).dtype == jnp.float64
    assert all(p.dtype == jnp.float64 for p in T.mip_pyramid(tex))
    assert T.sample_mip(T.mip_pyramid(tex), uv, jnp.asarray(0.5)).dtype == jnp.float64
    assert T.resize(tex, (3, 3)).dtype == jnp.float64
    assert T.uv_grid(2, 3, dtype=jnp.float64).dtype == jnp.float64


@pytest.mark.parametrize(
    "call,exc,words",
    [
        (lambda: T.sample(jnp.ones((4, 4)), jnp.ones((3, 3))), ValueError, ["sample", "uv", "trailing", "(3, 3)"]),
        (
            lambda: T.sample(jnp.ones((2, 4, 4, 1)), jnp.ones((3, 2))),
            ValueError,
            ["sample", "texture", "(H, W)", "(2, 4, 4, 1)"],
        ),
        (
            lambda: T.sample(jnp.ones((4, 4), jnp.int32), jnp.ones((3, 2))),
            TypeError,
            ["sample", "texture", "floating", "int32"],
        ),
        (
            lambda: T.sample(jnp.ones((4, 4)), jnp.ones((3, 2)), filter="cubic"),
            ValueError,
            ["sample", "filter", "'cubic'"],
        ),
        (lambda: T.sample(jnp.ones((4, 4)), jnp.ones((3, 2)), wrap="wrap"), ValueError, ["sample", "wrap", "'wrap'"]),
        (lambda: T.sample(jnp.ones((0, 4)), jnp.ones((3, 2))), ValueError, ["sample", "texture", "non-zero"]),
        (lambda: T.resize(jnp.ones((4, 4)), (0, 3)), ValueError, ["resize", "shape[0]", "0"]),
        (lambda: T.mip_pyramid(jnp.ones((4, 4)), levels=9), ValueError, ["mip_pyramid", "levels", "9"]),
        (lambda: T.fetch(jnp.ones((4, 4)), jnp.ones((3, 2))), TypeError, ["fetch", "ij", "integer"]),
        (lambda: T.uv_grid(0, 3), ValueError, ["uv_grid", "height"]),
        (
            lambda: T.sample_mip((jnp.ones((4, 4)),), jnp.ones((2, 2)), jnp.ones(2), filter="bilinear"),
            ValueError,
            ["sample_mip", "filter"],
        ),
    ],
)
def test_bad_input_messages(call, exc, words):
    with pytest.raises(exc) as info:
        call()
    for word in words:
        assert word in str(info.value), (word, str(info.value))


def test_remaining_functions_under_jit_and_vmap(rng):
    tex = jnp.asarray(rng.random((2, 6, 7)), jnp.float32)
    uv = jnp.asarray(rng.random((2, 9, 2)), jnp.float32)
    ij = jnp.asarray(rng.integers(-3, 9, (2, 9, 2)), jnp.int32)
    f = jax.jit(jax.vmap(lambda t, k: T.fetch(t, k, wrap="mirror")))(tex, ij)
    np.testing.assert_array_equal(f[1], T.fetch(tex[1], ij[1], wrap="mirror"))
    n = jax.jit(jax.vmap(lambda t, c: antipatterns.naive_shader_bilinear(t, c)))(tex, uv)
    np.testing.assert_allclose(n[0], antipatterns.naive_shader_bilinear(tex[0], uv[0]), atol=1e-6)
    img = jnp.asarray(rng.random((2, 4, 6, 2)), jnp.float32)
    dx, dy = jax.jit(jax.vmap(T.uv_derivatives_quad))(img)
    lod = jax.jit(jax.vmap(lambda a, b: T.lod_from_derivatives(a, b, (6, 7))))(dx, dy)
    assert lod.shape == (2, 4, 6) and lod.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(lod)))
    g = jax.grad(lambda a: T.lod_from_derivatives(a, jnp.zeros_like(a), (6, 7)).sum())(jnp.zeros((3, 2), jnp.float32))
    assert bool(jnp.all(jnp.isfinite(g)))
    wi, inside = jax.jit(jax.vmap(lambda k: T.wrap_index(k, 5, wrap="border")))(ij[..., 0])
    assert wi.dtype == jnp.int32 and bool(jnp.all((wi >= 0) & (wi < 5)))


# ---------------------------------------------------------------------------- hardening (issue 16)


@pytest.mark.parametrize("wrap", ["repeat", "mirror"])
def test_uv_far_outside_is_reduced_exactly(wrap, rng):
    # 1e6 + 0.25 and 1e6 + 1.25 are exact float32 values; with period 1 (repeat) or 2
    # (mirror) they read the texture at 0.25 and at 0.25 / 0.75 (mirror folds 1.25 to 0.75)
    tex = jnp.asarray(rng.random((5, 8)), jnp.float32)
    far = jnp.asarray([[1e6 + 0.25, 0.4], [1e6 + 1.25, 0.4], [-1e6 + 0.25, 0.4]], jnp.float32)
    u1 = 0.25 if wrap == "repeat" else 0.75
    near = jnp.asarray([[0.25, 0.4], [u1, 0.4], [0.25, 0.4]], jnp.float32)
    f = jax.jit(lambda t, c: T.sample(t, c, wrap=wrap))
    np.testing.assert_allclose(f(tex, far), f(tex, near), atol=1e-6)


@pytest.mark.parametrize("wrap", ["repeat", "mirror"])
def test_nearest_texel_of_huge_uv_is_exact(wrap, rng):
    # the GL texel floor(u W) of x = u W rounded to float32, wrapped, in Python integers: for
    # |x| >= 2^24 (every float32 there is an even integer) the sampler's integer remainder
    # takes its significand-and-exponent path (sizes 5 and 1000 are not powers of two);
    # |u| >= 2^24 is an even integer, a whole number of periods: texel 0
    h, w = 5, 1000
    tex = jnp.asarray(rng.random((h, w)), jnp.float32)
    u = (np.where(rng.random(400) < 0.5, -1, 1) * 10.0 ** rng.uniform(-2, 8, 400)).astype(np.float32)
    v = (rng.standard_normal(400) * 10.0 ** rng.uniform(-2, 8, 400)).astype(np.float32)
    assert np.sum(np.abs(u * np.float32(w)) >= 2**24) > 100

    def texel(s, n):
        if abs(s) >= 2**24:
            s = 0.0
        k = math.floor(float(np.float32(s) * np.float32(n)))  # exact: a float32 is an exact float
        if wrap == "repeat":
            return k % n
        m = k % (2 * n) - n
        return (n - 1) - (m if m >= 0 else -(1 + m))

    want = [tex[texel(b, h), texel(a, w)] for a, b in zip(u, v, strict=True)]
    got = jax.jit(lambda t, c: T.sample(t, c, filter="nearest", wrap=wrap))(tex, jnp.asarray(np.stack([u, v], -1)))
    np.testing.assert_array_equal(got, np.asarray(want))


@pytest.mark.parametrize("wrap", T.WRAPS)
def test_nan_and_huge_uv_are_finite_in_every_wrap(wrap, rng):
    tex = jnp.asarray(rng.random((4, 6, 3)), jnp.float32)
    uv = jnp.asarray([[jnp.nan, 0.5], [3e38, -3e38], [0.5, jnp.inf]], jnp.float32)
    out = T.sample(tex, uv, wrap=wrap, border=jnp.asarray([0.1, 0.2, 0.3]))
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out[0], [0.1, 0.2, 0.3], atol=1e-7)  # non-finite uv: the border


def test_wrap_index_needs_a_non_empty_axis():
    for wrap in T.WRAPS:
        with pytest.raises(ValueError, match="wrap_index: n must be >= 1, got 0"):
            T.wrap_index(jnp.arange(3), 0, wrap=wrap)
    idx, _ = T.wrap_index(jnp.asarray([-1, 0, 5]), 1, wrap="mirror")
    np.testing.assert_array_equal(idx, [0, 0, 0])


def test_lod_is_finite_for_huge_derivatives():
    # lod = log2(max(|d| * size)): 1e19 * 8 = 2^3 * 1e19 and 1e30 * 8 (float64 log2 reference)
    for d in (1e19, 1e30, 3e38):
        dx = jnp.asarray([[d, 0.0]], jnp.float32)
        lod = T.lod_from_derivatives(dx, jnp.zeros_like(dx), (4, 8))
        np.testing.assert_allclose(lod, [np.log2(np.float64(np.float32(d)) * 8)], rtol=1e-6)
    g = jax.grad(lambda a: T.lod_from_derivatives(a, a, (4, 8)).sum())(jnp.asarray([[1e30, 0.0], [0.0, 0.0]]))
    assert np.all(np.isfinite(g))


def test_lod_gradient_for_tiny_derivatives():
    # lod = log2(8 s) for dx = (s, 0), dy = 0: d lod / ds = 1 / (s ln 2), finite down to 1e-37
    # (the quotient rule's 1 / m^2 had overflowed: -inf at s = 1e-26)
    for s in (1e-20, 1e-26, 1e-30, 1e-37):
        dx = jnp.asarray([[s, 0.0]], jnp.float32)
        g = jax.grad(lambda a: T.lod_from_derivatives(a, jnp.zeros_like(a), (4, 8)).sum())(dx)
        want = 1 / (np.float64(np.float32(s)) * np.log(2))
        np.testing.assert_allclose(np.asarray(g, np.float64), [[want, 0.0]], rtol=1e-5)


@pytest.mark.parametrize("dtype", [jnp.float16, jnp.bfloat16])
def test_half_precision_texture_functions(dtype, rng):
    tex = jnp.asarray(rng.random((8, 16, 2)), jnp.float32)
    uv = jnp.asarray(rng.random((5, 2)), jnp.float32)
    eps = float(jnp.finfo(dtype).eps)

    def f(t, c):
        pyr = T.mip_pyramid(t)
        lod = T.lod_from_derivatives(c * 0.1, c * 0.05, t.shape)
        return T.sample(t, c), T.sample_mip(pyr, c, lod), pyr[-1], T.resize(t, (16, 32)), lod

    ref = jax.jit(f)(tex.astype(dtype).astype(jnp.float32), uv.astype(dtype).astype(jnp.float32))
    got = jax.jit(f)(tex.astype(dtype), uv.astype(dtype))
    for g, r in zip(got, ref, strict=True):
        assert g.dtype == dtype
        np.testing.assert_allclose(np.asarray(g, np.float32), r, atol=2 * eps * max(1.0, float(np.max(np.abs(r)))))
    assert T.uv_grid(3, 4, dtype=dtype).dtype == dtype


def test_array_likes_and_unactionable_inputs():
    tex = [[0.0, 1.0], [2.0, 3.0]]
    np.testing.assert_allclose(T.sample(tex, [[0.5, 0.5]]), [1.5])
    t3 = jnp.ones((4, 4, 3))
    pyr = T.mip_pyramid(t3)
    uv = jnp.full((2, 2), 0.5)
    cases = [
        (lambda: T.sample(t3, uv, wrap="border", border=jnp.ones(2)), ValueError, "sample: border must be a scalar or"),
        (lambda: T.sample(jnp.ones((4, 4)), uv, border=jnp.ones(3)), ValueError, "sample: border must be a scalar for"),
        (lambda: T.sample(t3, uv, border="x"), TypeError, "sample: border must be a real"),
        (lambda: T.fetch(t3, jnp.zeros((1, 2), jnp.int32), border=jnp.ones(4)), ValueError, "fetch: border must be"),
        (lambda: T.sample_mip(pyr, uv, jnp.zeros(3)), ValueError, "sample_mip: lod must be a scalar or broadcast"),
        (lambda: T.mip_levels((4,)), ValueError, "mip_levels: shape must be a shape \\(H, W, ...\\) of at least 2"),
        (lambda: T.mip_levels((4.5, 4)), TypeError, "mip_levels: shape\\[0\\] must be an integer"),
        (lambda: T.lod_from_derivatives(uv, uv, (8,)), ValueError, "lod_from_derivatives: tex_shape must be a shape"),
        (lambda: T.lod_from_derivatives(uv, uv, (0, 0)), ValueError, "lod_from_derivatives: tex_shape\\[0\\] must be"),
        (lambda: T.uv_derivatives(None, uv), TypeError, "uv_derivatives: uv_fn must be a callable"),
        (lambda: T.uv_grid(2, 2, dtype=jnp.int32), TypeError, "uv_grid: dtype must be a floating dtype, got int32"),
        (lambda: T.resize(t3, (4.5, 4)), TypeError, "resize: shape\\[0\\] must be an integer"),
        (lambda: T.sample(None, uv), TypeError, "sample: texture must be an array"),
        (lambda: T.sample(t3, [[0.5, "a"]]), TypeError, "sample: uv must be an array"),
    ]
    for call, exc, msg in cases:
        with pytest.raises(exc, match=msg):
            call()
    np.testing.assert_array_equal(T.resize(t3, (8.0, 8.0)).shape, (8, 8, 3))  # integral floats are sizes


def test_pipeline_texture_pass_samples_every_layer_as_sample_mip_and_sample():
    """The pipeline's one-pass texture pass (every layer from one padded atlas, docs/performance.md)
    against each layer sampled on its own with the public sample_mip / sample (tested above
    against map_coordinates and the numpy GL formulas): four layers with every wrap mode, the
    three magnification filters it takes, square, non-square and non-power-of-two textures,
    minified and magnified pixels, an untextured primitive and non-finite uv."""
    from jaxfx import pipeline as pl
    from jaxfx.camera import look_at

    h, w = 12, 20
    rng = np.random.default_rng(3)
    i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    # uv stretched along the rows: magnified at the top, minified by up to ~3 levels below
    uv = np.stack([j / w * (1 + i**2 / 6.0) - 0.3, i / h * (1 + i / 3.0) + 0.02 * j - 0.1], -1).astype(np.float32)
    uv[0, 3] = np.nan
    prim = (j // 4).astype(np.int32)  # 5 primitives; 4 has no texture
    specs = [((8, 8), "linear", "repeat"), ((16, 8), "bspline", "mirror"), ((4, 4), "nearest", "clamp"),
             ((6, 10), "linear", "border")]  # fmt: skip
    layers = []
    for p, (shape, filt, wrap) in enumerate(specs):
        img = rng.uniform(0.2, 1.0, shape + (3,)).astype(np.float32)
        scale = jnp.asarray([1.0 + 0.5 * p, 2.0 - 0.25 * p], jnp.float32)
        layers.append(
            pl.TextureLayer(prim=p, pyramid=T.mip_pyramid(jnp.asarray(img)), scale=scale, filter=filt, wrap=wrap)
        )
    cam = look_at((0, -3, 1), (0, 0, 0), width=w, height=h)
    frame = pl.Frame(np.full((h, w), 2.0, np.float32), albedo=np.full((h, w, 3), 0.8, np.float32), uv=uv,
                     prim_id=prim, camera=cam)  # fmt: skip
    config = pl.PipelineConfig(estimator=None, texture=True, decals=False, outputs=("albedo",))
    got = np.asarray(
        jax.jit(lambda f: pl.render_frame(f, config, materials=pl.Materials(textures=tuple(layers))))(frame)["albedo"]
    )

    @jax.jit
    def per_layer(uv):
        ref, lods = jnp.full((h, w, 3), 0.8, jnp.float32), []
        for layer in layers:
            suv = uv * layer.scale.reshape(1, 1, 2)
            lod = T.lod_from_derivatives(*T.uv_derivatives_quad(suv), layer.pyramid[0].shape)
            mip = T.sample_mip(layer.pyramid, suv, lod, filter="trilinear", wrap=layer.wrap)
            mag = T.sample(layer.pyramid[0], suv, filter=layer.filter, wrap=layer.wrap)
            tex = jnp.where(lod[..., None] > 0, mip, mag)
            ref = jnp.where(jnp.asarray(prim == layer.prim)[..., None], 0.8 * tex, ref)
            lods.append(lod)
        return ref, lods

    ref, lod_planes = per_layer(jnp.asarray(uv))
    ref = np.asarray(ref)
    lods = [np.asarray(lod)[prim == layer.prim] for lod, layer in zip(lod_planes, layers, strict=True)]
    lods = np.concatenate(lods)
    assert np.nanmax(lods) > 2 and np.nanmin(lods) < 0  # both minified and magnified pixels
    # the pass takes each pixel's lod from the unscaled quad differences times the scale:
    # the same lod to float32 rounding, so the texels agree to ~1e-6
    np.testing.assert_allclose(got, ref, atol=2e-5)


def _two_layers(dtype=np.float32, shapes=((8, 8), (4, 8))):
    """Two RGB pyramids (repeat/linear, clamp/nearest), a layer map and uv with minified and
    magnified pixels (shared by the sample_layers tests: one compiled program per dtype)."""
    h, w = 8, 12
    rng = np.random.default_rng(5)
    pyr = [T.mip_pyramid(jnp.asarray(rng.uniform(0, 1, s + (3,)), dtype)) for s in shapes]
    i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    jj = j % (w // 2)  # each half of the columns the same ramps: both layers minified and magnified
    uv = np.stack([jj / w * (0.2 + i**2 / 5.0), i / h * (0.2 + i / 3.0)], -1).astype(dtype)
    layer = (j >= w // 2).astype(np.int32)
    scales = [np.asarray([1.0, 1.5], dtype), np.asarray([2.0, 1.0], dtype)]
    return pyr, scales, ["linear", "nearest"], ["repeat", "clamp"], layer, uv


# tables per texture and level; by level, sizes halving from a power of two (shifts); by level,
# a chain not from a power of two (6 -> 3 -> 1 -> 1: selects over the level tables)
@pytest.mark.parametrize("shapes", [((8, 8), (4, 8)), ((8, 8), (8, 8)), ((6, 10), (6, 10))])
def test_sample_layers_equals_each_texture_sampled_alone_under_jit_and_vmap(shapes):
    # reference: each layer's pixels from the public sample_mip (trilinear) where minified and
    # sample (its filter) where magnified, at the scaled uv (both tested above against
    # map_coordinates and the numpy GL formulas)
    pyr, scales, filters, wraps, layer, uv = _two_layers(shapes=shapes)
    f = jax.jit(lambda uv: T.sample_layers(pyr, scales, filters, wraps, layer, uv))
    got = np.asarray(f(jnp.asarray(uv)))
    ref = np.zeros_like(got)
    lods = []
    for k in range(2):
        suv = jnp.asarray(uv) * scales[k].reshape(1, 1, 2)
        lod = T.lod_from_derivatives(*T.uv_derivatives_quad(suv), pyr[k][0].shape)
        mip = T.sample_mip(pyr[k], suv, lod, filter="trilinear", wrap=wraps[k])
        mag = T.sample(pyr[k][0], suv, filter=filters[k], wrap=wraps[k])
        ref = np.where((layer == k)[..., None], np.where(np.asarray(lod)[..., None] > 0, mip, mag), ref)
        lods.append(np.asarray(lod)[layer == k])
    assert all(np.max(d) > 1 and np.min(d) < 0 for d in lods)  # both kinds of pixel in each layer
    np.testing.assert_allclose(got, ref, atol=2e-5)
    assert got.shape == (8, 12, 3) and got.dtype == np.float32
    batch = jnp.stack([jnp.asarray(uv), jnp.asarray(uv) + 0.25])
    vm = np.asarray(jax.vmap(f)(batch))
    np.testing.assert_array_equal(vm[0], got)
    np.testing.assert_allclose(vm[1], np.asarray(f(batch[1])), atol=1e-6)


def test_sample_layers_b_spline_only_in_the_tiles_that_need_it():
    # a frame of several culling tiles (32 px; the last row and column of tiles moved back to
    # end at the frame's edge, overlapping): the B-spline layer's pixels sit in one corner,
    # inside the moved tiles only, magnified; reference: each layer sampled alone (public
    # sample / sample_mip, tested above against map_coordinates and closed forms)
    h, w = 40, 70
    rng = np.random.default_rng(11)
    pyr = [T.mip_pyramid(jnp.asarray(rng.uniform(0, 1, (16, 16, 3)), np.float32)) for _ in range(2)]
    i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    uv = np.stack([j / (4.0 * w), i / (4.0 * h)], -1).astype(np.float32)  # magnified: 0.06 texel a pixel
    layer = ((i >= 32) & (j >= 64)).astype(np.int32)  # rows 32-39, columns 64-69: in the moved tiles only
    scales = [np.ones(2, np.float32), np.ones(2, np.float32)]
    filters, wraps = ["linear", "bspline"], ["repeat", "mirror"]
    got = np.asarray(jax.jit(lambda uv: T.sample_layers(pyr, scales, filters, wraps, layer, uv))(jnp.asarray(uv)))
    ref = np.zeros_like(got)
    for k in range(2):
        lod = T.lod_from_derivatives(*T.uv_derivatives_quad(jnp.asarray(uv)), pyr[k][0].shape)
        assert float(jnp.max(lod)) < 0  # magnified everywhere: each layer's own filter
        ref = np.where(
            (layer == k)[..., None], np.asarray(T.sample(pyr[k][0], uv, filter=filters[k], wrap=wraps[k])), ref
        )
    np.testing.assert_allclose(got, ref, atol=2e-5)
    assert np.abs(got - np.asarray(T.sample(pyr[1][0], uv, filter="linear", wrap="mirror")))[layer == 1].max() > 1e-3


def test_sample_layers_keeps_half_precision_and_rejects_bad_input():
    pyr, scales, filters, wraps, layer, uv = _two_layers()
    half = [[t.astype(jnp.float16) for t in p] for p in pyr]
    got = T.sample_layers(half, scales, filters, wraps, layer, uv)
    assert got.dtype == jnp.float16  # computed in float32, rounded once
    ref = T.sample_layers([[t.astype(jnp.float16).astype(jnp.float32) for t in p] for p in pyr], scales, filters,
                          wraps, layer, uv)  # fmt: skip
    np.testing.assert_array_equal(np.asarray(got), np.asarray(ref).astype(np.float16))
    bad = {
        "pyramids must be a non-empty list": dict(pyramids=[]),
        "scales must be a list of one entry per pyramid": dict(scales=scales[:1]),
        r"pyramids\[1\]\[0\] must be \(h, w, C\)": dict(pyramids=[pyr[0], [pyr[1][0][..., 0]]]),
        r"every level must be \(h, w, 3\)": dict(pyramids=[pyr[0], [pyr[1][0][..., :2]]]),
        r"scales\[0\] must have shape \(2,\)": dict(scales=[np.ones(3, np.float32), scales[1]]),
        r"filters\[1\] must be one of": dict(filters=["linear", "catmull_rom"]),
        r"wraps\[0\] must be one of": dict(wraps=["tile", "clamp"]),
        "layer must be an integer array": dict(layer=layer.astype(np.float32)),
        r"uv must have shape layer.shape \+ \(2,\)": dict(uv=uv[:4]),
        "layer and uv must be at least 2 x 2 pixels": dict(layer=layer[:1], uv=uv[:1]),
    }
    args = dict(pyramids=pyr, scales=scales, filters=filters, wraps=wraps, layer=layer, uv=uv)
    for message, change in bad.items():
        kw = {**args, **change}
        with pytest.raises((TypeError, ValueError), match="sample_layers: " + message):
            T.sample_layers(kw["pyramids"], kw["scales"], kw["filters"], kw["wraps"], kw["layer"], kw["uv"])
