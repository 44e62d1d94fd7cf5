"""jaxfx.effects.bilateral against direct numpy loops (written from the formula in the module
docstring / docs/references.md#bilateral-filtering, pixel by pixel, tap by tap), plus the behaviours the SSAO
denoiser needs: edges kept, sky isolated, underflow fallbacks, finite gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxfx.effects import bilateral as B
from jaxfx.effects import blur

# ---------------------------------------------------------------------------- numpy references


def _valid(z):
    return np.isfinite(z) & (z > 0)


def _slope_ref(z, axis):
    """One-sided depth difference of smaller magnitude to surface neighbours along axis."""
    zz = z if axis == 1 else z.T
    ok = _valid(zz)
    g = np.zeros_like(zz)
    for i in range(zz.shape[0]):
        for j in range(zz.shape[1]):
            if not ok[i, j]:
                continue
            a = zz[i, j + 1] - zz[i, j] if j + 1 < zz.shape[1] and ok[i, j + 1] else None
            b = zz[i, j] - zz[i, j - 1] if j >= 1 and ok[i, j - 1] else None
            if a is not None and (b is None or abs(a) <= abs(b)):
                g[i, j] = a
            elif b is not None:
                g[i, j] = b
    return g if axis == 1 else g.T


def bilateral_ref(v, z, n, ss, sd, k, r, separable, slope=False):
    """Direct loops: sum_q w v_q / sum_q w over in-image surface taps q (module docstring)."""
    v = np.asarray(v, np.float64)
    vv = v[..., None] if v.ndim == 2 else v
    ok = _valid(z)
    h, w = z.shape
    gx = _slope_ref(z, 1) if slope else np.zeros((h, w))
    gy = _slope_ref(z, 0) if slope else np.zeros((h, w))

    def filt(src, offsets):
        out = src.copy()
        for i in range(h):
            for j in range(w):
                if not ok[i, j]:
                    continue
                num, den = 0.0, 0.0
                for dy, dx in offsets:
                    a, b = i + dy, j + dx
                    if not (0 <= a < h and 0 <= b < w) or not ok[a, b]:
                        continue
                    rel = (z[a, b] - (z[i, j] + gx[i, j] * dx + gy[i, j] * dy)) / z[i, j]
                    wt = np.exp(-(dx * dx + dy * dy) / (2 * ss * ss) - rel * rel / (2 * sd * sd))
                    if n is not None:
                        c = float(np.dot(n[i, j], n[a, b]))
                        wt = wt * max(c, 0.0) ** k  # 0 ** 0 = 1: k = 0 keeps every tap
                    num, den = num + wt * src[a, b], den + wt
                if den > 0:
                    out[i, j] = num / den
        return out

    ks = range(-r, r + 1)
    if separable:
        out = filt(filt(vv, [(0, q) for q in ks]), [(q, 0) for q in ks])
    else:
        out = filt(vv, [(dy, dx) for dy in ks for dx in ks])
    return out[..., 0] if v.ndim == 2 else out


def upsample_ref(vl, zl, zh, nh, ss, sd, k, radius):
    """Joint bilateral upsampling by loops: low pixel a's centre is at full-res 2a + 0.5."""
    vl = np.asarray(vl, np.float64)
    vv = vl[..., None] if vl.ndim == 2 else vl
    h, w = zh.shape
    hl, wl = zl.shape
    okh, okl = _valid(zh), _valid(zl)
    if nh is not None:
        nl = np.zeros((hl, wl, 3))
        for a in range(hl):
            for b in range(wl):
                s = sum(
                    (nh[i, j] for i in (2 * a, 2 * a + 1) for j in (2 * b, 2 * b + 1) if i < h and j < w and okh[i, j]),
                    np.zeros(3),
                )
                norm = np.linalg.norm(s)
                nl[a, b] = s / norm if norm > 0 else 0.0
    out = np.zeros((h, w, vv.shape[-1]))
    for i in range(h):
        for j in range(w):
            near = vv[min(i // 2, hl - 1), min(j // 2, wl - 1)]
            if not okh[i, j]:
                out[i, j] = near
                continue
            ky, kx = int(np.floor((i - 0.5) / 2)), int(np.floor((j - 0.5) / 2))
            num, den = 0.0, 0.0
            for a in range(ky - radius + 1, ky + radius + 1):
                for b in range(kx - radius + 1, kx + radius + 1):
                    if not (0 <= a < hl and 0 <= b < wl) or not okl[a, b]:
                        continue
                    d2 = (i - (2 * a + 0.5)) ** 2 + (j - (2 * b + 0.5)) ** 2
                    rel = (zl[a, b] - zh[i, j]) / zh[i, j]
                    wt = np.exp(-d2 / (2 * ss * ss) - rel * rel / (2 * sd * sd))
                    if nh is not None:
                        c = float(np.dot(nh[i, j], nl[a, b]))
                        wt = wt * max(c, 0.0) ** k  # 0 ** 0 = 1: k = 0 keeps every tap
                    num, den = num + wt * vv[a, b], den + wt
            out[i, j] = num / den if den > 0 else near
    return out[..., 0] if vl.ndim == 2 else out


def _scene(rng, h=9, w=11):
    """Depth with a raised block, a sky pixel and a NaN; unit normals facing the camera."""
    z = 1 + 0.3 * rng.random((h, w))
    z[2:5, 3:7] = 3.0
    z[0, 0] = np.inf
    z[h - 3, w - 3] = np.nan
    n = rng.normal(size=(h, w, 3))
    n[..., 2] = np.abs(n[..., 2]) + 1
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return z, n


def _unit_normals(rng, shape):
    n = rng.normal(size=shape + (3,))
    n[..., 2] = np.abs(n[..., 2]) + 1
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


P = B.BilateralParams(sigma_space=1.7, depth_sigma=0.1, normal_power=3.0)


# ---------------------------------------------------------------------------- against loops


@pytest.mark.parametrize("separable", [True, False])
@pytest.mark.parametrize("with_normals", [False, True])
def test_cross_bilateral_equals_numpy_loops(separable, with_normals, rng, x64):
    z, n = _scene(rng)
    nn = n if with_normals else None
    v1, v2 = rng.random(z.shape), rng.random(z.shape + (2,))

    # channels are orthogonal to the rest: two channels on two of the four combinations
    cases = [(False, v1), (True, v1)] + ([(False, v2)] if separable == with_normals else [])

    def run(a, b, zz, nrm):
        f = lambda v, slope: B.cross_bilateral(v, zz, nrm, P, radius=3, separable=separable, slope_compensation=slope)  # noqa: E731
        return [f(a if v is v1 else b, slope) for slope, v in cases]

    got = jax.jit(run)(v1, v2, z, None if nn is None else jnp.asarray(nn))
    refs = [bilateral_ref(v, z, nn, 1.7, 0.1, 3.0, 3, separable, slope) for slope, v in cases]
    for g, ref in zip(got, refs, strict=False):
        assert g.shape == ref.shape and g.dtype == jnp.float64
        np.testing.assert_allclose(g, ref, atol=1e-12, rtol=0)


@pytest.mark.parametrize(
    "shape, variants",
    [
        ((11, 14), ((1, False), (1, True))),
        ((10, 7), ((1, True),)),
        pytest.param((11, 14), ((2, False), (2, True)), marks=pytest.mark.slow),
    ],
)
def test_joint_upsample_equals_numpy_loops(shape, variants, rng, x64):
    h, w = shape
    zh = 1 + rng.random(shape)
    zh[1, 1] = np.inf
    nh = _unit_normals(rng, shape)
    params = B.BilateralParams(1.3, 0.2, 2.0)
    run = jax.jit(
        lambda a, b, c, d: [
            B.joint_upsample(a, b, c, d if normals else None, params, radius=rad) for rad, normals in variants
        ]
    )
    for low in (((h + 1) // 2, (w + 1) // 2), (h // 2, w // 2)):  # ceil and floor grids
        zl = 1 + rng.random(low)
        zl[0, 1] = np.inf
        vl = rng.random(low + (2,))
        refs = [upsample_ref(vl, zl, zh, nh if normals else None, 1.3, 0.2, 2.0, rad) for rad, normals in variants]
        for g, ref in zip(run(vl, zl, zh, nh), refs, strict=False):
            assert g.shape == shape + (2,)
            np.testing.assert_allclose(g, ref, atol=1e-12, rtol=0)


# ---------------------------------------------------------------------------- behaviour


def test_separable_stays_close_to_2d_on_smooth_depth(rng, x64):
    # the bounds stated in the module docstring (32 x 32 noise values in [0, 1], radius 4)
    yy, xx = np.mgrid[:32, :32].astype(float)
    v = jnp.asarray(rng.random((32, 32)))
    plane = 2 + 0.05 * xx + 0.03 * yy
    bowl = 3 + 0.002 * ((xx - 16) ** 2 + (yy - 16) ** 2)
    flat = np.full((32, 32), 2.0)

    def gap(z, slope):
        f = lambda sep: B.cross_bilateral(v, z, radius=4, separable=sep, slope_compensation=slope)  # noqa: E731
        return jnp.max(jnp.abs(f(True) - f(False)))

    gaps = jax.jit(lambda p, b, c: [gap(p, False), gap(p, True), gap(b, True), gap(c, False)])(plane, bowl, flat)
    assert gaps[0] < 0.05  # tilted plane, no slope compensation
    assert gaps[1] < 1e-12  # a plane with slope compensation: the weights are purely spatial
    assert gaps[2] < 0.005  # curved surface with slope compensation
    assert gaps[3] < 1e-12  # constant depth: exactly the separable Gaussian


def test_depth_step_edge_is_kept_unlike_a_gaussian(x64):
    z = np.where(np.arange(24)[None, :] < 12, 1.0, 2.0) * np.ones((16, 1))
    v = np.where(np.arange(24)[None, :] < 12, 0.0, 1.0) * np.ones((16, 1))
    out, g = jax.jit(lambda a, b: (B.cross_bilateral(a, b, radius=4), blur.gaussian(a, 2.5, radius=4)))(v, z)
    np.testing.assert_allclose(out, v, atol=1e-12)  # rel = 1 at the edge: weight exp(-200)
    g = np.asarray(g)
    assert g[:, 11].min() > 0.2 and g[:, 12].max() < 0.8  # the plain blur bleeds across


def test_normal_power_known_or_traced_equals_numpy_loops(x64, rng):
    # integer powers known while tracing compile to multiplications, traced or fractional ones
    # to exp(k log c): every form against the numpy loops
    z, n = _scene(rng)
    v = rng.random(z.shape)

    def filt(k):
        return B.cross_bilateral(v, z, n, B.BilateralParams(1.7, 0.1, k), radius=3)

    known = jax.jit(lambda: [filt(k) for k in (0.0, 3.0, 8.0, 2.5)])()
    traced = jax.jit(lambda ks: [filt(k) for k in ks])(jnp.asarray([0.0, 3.0, 8.0]))
    for k, got in zip((0.0, 3.0, 8.0, 2.5, 0.0, 3.0, 8.0), known + traced, strict=True):
        ref = bilateral_ref(v, z, n, 1.7, 0.1, k, 3, True)
        np.testing.assert_allclose(got, ref, atol=1e-12, rtol=0, err_msg=f"k={k}")


def test_normal_power_zero_turns_the_normal_test_off(x64, rng):
    # opposing normals in a checkerboard: k = 0 keeps them (0^0 = 1), so with flat depth the
    # filter is the plain Gaussian away from the image border; any k > 0 drops them all
    v = rng.random((14, 14))
    z = np.full((14, 14), 2.0)
    n = np.zeros((14, 14, 3))
    n[..., 2] = np.where(np.indices((14, 14)).sum(0) % 2 == 0, 1.0, -1.0)
    filt = jax.jit(lambda k: B.cross_bilateral(v, z, n, B.BilateralParams(2.0, 1e3, k), radius=4))
    off, on = filt(0.0), filt(1e-6)
    np.testing.assert_allclose(off[4:-4, 4:-4], np.asarray(blur.gaussian(v, 2.0, radius=4))[4:-4, 4:-4], atol=1e-12)
    np.testing.assert_allclose(on, bilateral_ref(v, z, n, 2.0, 1e3, 1e-6, 4, True), atol=1e-10)
    assert np.abs(np.asarray(on) - np.asarray(off))[4:-4, 4:-4].max() > 0.05


def test_sky_neither_contributes_nor_receives(rng):
    z, _ = _scene(rng, 12, 12)
    sky = ~_valid(z)
    v = rng.random(z.shape).astype(np.float32)
    loud = np.where(sky, np.nan, v).astype(np.float32)  # not even NaN leaks
    f = jax.jit(
        lambda a, s: [
            B.cross_bilateral(a, z, radius=3, separable=s),
            B.cross_bilateral(a, z, radius=3, separable=s, slope_compensation=True),
        ],
        static_argnums=1,
    )
    for sep in (True, False):
        for quiet, noisy in zip(f(v, sep), f(loud, sep), strict=False):
            assert np.isfinite(np.asarray(noisy)[~sky]).all()
            np.testing.assert_array_equal(np.asarray(noisy)[sky], loud[sky])  # sky keeps its value
            np.testing.assert_allclose(np.asarray(noisy)[~sky], np.asarray(quiet)[~sky], rtol=1e-6)


def test_upsampling_ignores_low_res_sky(rng):
    zh = (1 + 0.1 * rng.random((12, 12))).astype(np.float32)
    zl = zh[::2, ::2].copy()
    vl = rng.random((6, 6)).astype(np.float32)
    zl[2, 3] = np.inf  # an isolated low-res sky sample holding NaN
    vl_nan = vl.copy()
    vl_nan[2, 3] = np.nan
    up = jax.jit(B.joint_upsample)
    a, b = np.asarray(up(vl, zl, zh)), np.asarray(up(vl_nan, zl, zh))
    assert np.isfinite(b).all()
    np.testing.assert_allclose(a, b, rtol=1e-6)


def test_underflow_falls_back_to_the_centre(x64, rng):
    z = 1 + rng.random((8, 8))
    v = rng.random((8, 8))
    zl = 1e3 * (1 + rng.random((4, 4)))  # low-res depth that disagrees everywhere
    vl = rng.random((4, 4))
    tiny = B.BilateralParams(depth_sigma=1e-30)
    zero_normals, no_normals, only_centre, up = jax.jit(
        lambda v, z, vl, zl: (
            B.cross_bilateral(v, z, jnp.zeros((8, 8, 3)), radius=2),
            B.cross_bilateral(v, z, radius=2),
            B.cross_bilateral(v, z, params=tiny, radius=2, separable=False),
            B.joint_upsample(vl, zl, z, params=B.BilateralParams(depth_sigma=1e-3)),
        )
    )(v, z, vl, zl)
    # zero-length normals carry no direction: they count as (0, 0, 1), all alike, so the
    # normal term is 1 and the result is the filter without normals
    np.testing.assert_allclose(zero_normals, no_normals, atol=1e-12)
    # depth_sigma -> 0: only the centre survives
    np.testing.assert_allclose(only_centre, v, atol=1e-12)
    # joint upsampling whose every weight underflows: the nearest low-res sample
    np.testing.assert_array_equal(up, np.repeat(np.repeat(vl, 2, 0), 2, 1))


# ---------------------------------------------------------------------------- transforms


def test_jit_vmap_and_dtypes(rng):
    z = jnp.asarray(1 + rng.random((2, 10, 12)), jnp.float32)
    n = jnp.asarray(_unit_normals(rng, (2, 10, 12)), jnp.float32)
    v = jnp.asarray(rng.random((2, 10, 12)), jnp.float32)

    def f(a, b, c):
        return (
            B.cross_bilateral(a, b, c, radius=2),
            B.cross_bilateral(a, b, radius=2, separable=False),  # noqa: E731
            B.joint_upsample(a[::2, ::2], b[::2, ::2], b, c),
        )

    batched = jax.jit(jax.vmap(f))(v, z, n)
    single = jax.jit(f)
    for i in range(2):
        for got, ref in zip(batched, single(v[i], z[i], n[i]), strict=False):
            assert got.dtype == jnp.float32
            np.testing.assert_allclose(got[i], ref, atol=1e-6)


def test_float64_kept_and_guides_cast(x64, rng):
    v = jnp.asarray(rng.random((6, 6)))
    z32 = jnp.asarray(1 + rng.random((6, 6)), jnp.float32)
    outs = jax.jit(
        lambda v, z: (
            B.cross_bilateral(v, z, radius=1),
            B.joint_upsample(v[::2, ::2], z[::2, ::2], z),
            B.cross_bilateral(v.astype(jnp.float32), z, radius=1),
        )
    )(v, z32)
    assert [o.dtype for o in outs] == [jnp.float64, jnp.float64, jnp.float32]


def _grad_scene(rng):
    # no exact depth ties: the slope's choice of one-sided difference switches at a tie
    z = 1 + rng.random((6, 7))
    z[2:4, 3:6] += 2.0
    z[0, 0] = np.inf
    sky = ~np.isfinite(z)
    # check_grads perturbs every input, so the sky's +inf depth is put back inside f
    return (
        np.where(sky, 1.0, z),
        sky,
        _unit_normals(rng, z.shape),
        rng.random(z.shape),
        rng.random((3, 4)),
        1 + rng.random((3, 4)),
    )


def test_gradients(x64, rng):
    zf, sky, _, v, _, _ = _grad_scene(rng)

    def f(vals, depth, ss, sd):
        p = B.BilateralParams(ss, sd, 2.0)
        return B.cross_bilateral(vals, jnp.where(sky, jnp.inf, depth), None, p, radius=1)

    check_grads(jax.jit(f), (v, zf, 1.5, 0.2), order=1, modes=("fwd", "rev"))


@pytest.mark.slow
def test_gradients_2d_slope_normals_and_upsampling(x64, rng):
    # reverse mode through the normal term and the upsampler compiles slowly: kept apart. Reverse
    # mode only: JAX transposes the same linearisation forward mode evaluates (jaxfx defines no
    # custom derivative rules), so the vjp checked against finite differences covers it, and
    # test_gradients checks both modes on the depth-only filter (the forward check was 7 of 23 s)
    zf, sky, n, v, vl, zl = _grad_scene(rng)

    def f(vals, depth, nrm, ss, sd, k, lv, lz):
        depth = jnp.where(sky, jnp.inf, depth)
        p = B.BilateralParams(ss, sd, k)
        return (
            B.cross_bilateral(vals, depth, nrm, p, radius=2, slope_compensation=True),
            B.cross_bilateral(vals, depth, None, p, radius=1, separable=False, slope_compensation=True),
            B.joint_upsample(lv, lz, depth, nrm, p),
        )

    check_grads(jax.jit(f), (v, zf, n, 1.5, 0.2, 2.0, vl, zl), order=1, modes=("rev",))


def _extreme_scene(rng):
    z = 1 + rng.random((6, 6))
    z[0, :3] = np.inf  # sky
    z[3, 3] = 1e20  # a huge depth jump
    z[4, 4] = 1e-3
    n = _unit_normals(rng, (6, 6))
    n[2, 2] = [1.0, 0.0, 0.0]  # grazing: n . n_q = 0 exactly for some neighbours
    n[2, 3] = [0.0, 1.0, 0.0]
    return rng.random((6, 6)), z, n


EXTREMES = ((1e-30, 1.0), (1e-8, 1e-30), (0.05, 2.0), (1e4, 1e4))  # (depth_sigma, sigma_space)


def test_gradients_finite_at_extremes(x64, rng):
    v, z, n = _extreme_scene(rng)

    def loss(vals, depth, nrm, sd, ss):
        p = B.BilateralParams(ss, sd, 8.0)
        a = B.cross_bilateral(vals, depth, nrm, p, radius=1).sum()
        b = B.cross_bilateral(vals, depth, None, p, radius=1, slope_compensation=True).sum()
        return a + b

    grad = jax.jit(jax.grad(loss, argnums=(0, 1, 2, 3, 4)))
    for sd, ss in EXTREMES:
        for g in grad(v, z, n, sd, ss):
            assert np.isfinite(np.asarray(g)).all(), (sd, ss)


@pytest.mark.slow
def test_upsample_gradients_finite_at_extremes(x64, rng):
    v, z, n = _extreme_scene(rng)

    def loss(vals, depth, nrm, sd, ss):
        p = B.BilateralParams(ss, sd, 8.0)
        lv, lz = vals[::2, ::2], depth[::2, ::2]
        return B.joint_upsample(lv, lz, depth, nrm, p).sum() + B.joint_upsample(lv, lz, depth, None, p).sum()

    grad = jax.jit(jax.grad(loss, argnums=(0, 1, 2, 3, 4)))
    for sd, ss in EXTREMES:
        for g in grad(v, z, n, sd, ss):
            assert np.isfinite(np.asarray(g)).all(), (sd, ss)


def test_compiled_separable_bilateral_evaluates_each_tap_once():
    # 2r exps per pass (the centre weighs 1): the X pass is not recomputed inside the Y taps
    v, z = jnp.zeros((64, 96), jnp.float32), jnp.ones((64, 96), jnp.float32)
    txt = jax.jit(lambda a, b: B.cross_bilateral(a, b, radius=4)).lower(v, z).compile().as_text()
    assert txt.count(" exponential(") == 16


# ---------------------------------------------------------------------------- bad input


def test_bad_input_messages():
    v, z = jnp.ones((8, 8)), jnp.ones((8, 8))
    cases = [
        (
            lambda: B.cross_bilateral(v, jnp.ones((8, 7))),
            ValueError,
            "cross_bilateral: depth must have shape \\(H, W\\) = \\(8, 8\\)",
        ),
        (lambda: B.cross_bilateral(v, z, jnp.ones((8, 8, 2))), ValueError, "cross_bilateral: normals must have shape"),
        (
            lambda: B.cross_bilateral(v, z, radius=0),
            ValueError,
            "cross_bilateral: radius must be an integer >= 1, got 0",
        ),
        (
            lambda: B.cross_bilateral(jnp.ones(8), z),
            ValueError,
            "cross_bilateral: values must be \\(H, W\\) or \\(H, W, C\\)",
        ),
        (
            lambda: B.cross_bilateral(jnp.ones((8, 8), jnp.int32), z),
            TypeError,
            "cross_bilateral: values must have a floating dtype",
        ),
        (
            lambda: B.cross_bilateral(v, z, params=(1.0, 2.0)),
            TypeError,
            "cross_bilateral: params must be a BilateralParams",
        ),
        (lambda: B.BilateralParams(sigma_space=-1.0), ValueError, "BilateralParams: sigma_space must be > 0"),
        (lambda: B.BilateralParams(depth_sigma=0.0), ValueError, "BilateralParams: depth_sigma must be > 0"),
        (
            lambda: B.cross_bilateral(v, z, params=B.BilateralParams(sigma_space=jnp.ones(2))),
            ValueError,
            "sigma_space must be a scalar",
        ),
        (
            lambda: B.joint_upsample(jnp.ones((3, 4)), jnp.ones((3, 4)), z),
            ValueError,
            "joint_upsample: low_values.shape\\[0\\] must be ceil\\(n/2\\) = 4",
        ),
        (
            lambda: B.joint_upsample(jnp.ones((4, 4)), jnp.ones((4, 3)), z),
            ValueError,
            "joint_upsample: low_depth must have shape",
        ),
        (
            lambda: B.joint_upsample(jnp.ones((4, 4)), jnp.ones((4, 4)), z, jnp.ones((4, 4, 3))),
            ValueError,
            "joint_upsample: high_normals must have shape",
        ),
        (
            lambda: B.joint_upsample(jnp.ones((4, 4)), jnp.ones((4, 4)), z, radius=0),
            ValueError,
            "joint_upsample: radius must be an integer >= 1",
        ),
    ]
    for call, exc, msg in cases:
        with pytest.raises(exc, match=msg):
            call()


# ---------------------------------------------------------------------------- hardening (issue 16)


def test_every_finite_depth_scale_gives_the_same_result(rng):
    # rel = (z_q - z_p) / z_p does not depend on the scale; depth is divided by its largest
    # surface value inside, so 1e30 is not mistaken for sky and 1e-30 does not underflow
    z = jnp.asarray(1 + rng.random((9, 10)), jnp.float32)
    v = jnp.asarray(rng.random((9, 10)), jnp.float32)
    f = jax.jit(lambda z, zl: (B.cross_bilateral(v, z, radius=2), B.joint_upsample(v[::2, ::2], zl, z)))
    ref = f(z, z[::2, ::2])
    for s in (1e-30, 1e30, 3e37):
        for got, r in zip(f(z * s, z[::2, ::2] * s), ref, strict=True):
            # the scaled depths round differently: rel differs by float32 rounding, which the
            # weights amplify by 1 / depth_sigma^2 = 400
            np.testing.assert_allclose(got, r, atol=2e-5)


def test_huge_depth_differences_keep_the_edge(rng):
    z = np.ones((6, 8), np.float32)
    z[:, 4:] = 1e6  # a depth step of a factor 1e6
    v = np.where(np.arange(8)[None, :] < 4, 0.0, 1.0).astype(np.float32) * np.ones((6, 1), np.float32)
    out = B.cross_bilateral(v, z, radius=3)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out, v, atol=1e-6)  # nothing crosses the step


def test_non_unit_and_subnormal_normals_are_renormalised(rng):
    z = jnp.asarray(1 + 0.01 * rng.random((8, 8)), jnp.float32)
    v = jnp.asarray(rng.random((8, 8)), jnp.float32)
    n = jnp.asarray(_unit_normals(rng, (8, 8)), jnp.float32)
    f = jax.jit(lambda n: B.cross_bilateral(v, z, n, radius=2))
    ref = f(n)
    for s in (3.0, 1e20, 1e-30):
        np.testing.assert_allclose(f(n * s), ref, atol=2e-6)
    # NaN, zero-length and subnormal normals (XLA:CPU reads subnormals as 0) face the camera
    bad = n.at[2, 3].set(jnp.nan).at[4, 4].set(0.0).at[5, 5].set(jnp.asarray([1e-40, 0.0, 1e-40], jnp.float32))
    assert np.all(np.isfinite(f(bad)))


@pytest.mark.parametrize("dtype", [jnp.float16, jnp.bfloat16])
def test_half_precision_computed_in_float32(dtype, rng):
    z = jnp.asarray(1 + rng.random((10, 12)), jnp.float32).astype(dtype)
    v = jnp.asarray(rng.random((10, 12)), jnp.float32).astype(dtype)
    n = jnp.asarray(_unit_normals(rng, (10, 12)), jnp.float32).astype(dtype)

    def f(a, b, c):
        return B.cross_bilateral(a, b, c, radius=2), B.joint_upsample(a[::2, ::2], b[::2, ::2], b, c)

    eps = float(jnp.finfo(dtype).eps)
    ref = jax.jit(f)(v.astype(jnp.float32), z.astype(jnp.float32), n.astype(jnp.float32))
    for got, r in zip(jax.jit(f)(v, z, n), ref, strict=True):
        assert got.dtype == dtype
        np.testing.assert_allclose(np.asarray(got, np.float32), r, atol=2 * eps)


def test_params_and_array_likes():
    for bad, exc in (("a", TypeError), (True, TypeError), (float("inf"), ValueError), (float("nan"), ValueError)):
        with pytest.raises(exc, match="BilateralParams: sigma_space must be"):
            B.BilateralParams(sigma_space=bad)
    v = [[0.0, 1.0], [1.0, 0.0]]
    out = B.cross_bilateral(v, [[1.0, 1.0], [1.0, 1.0]], radius=1)
    assert out.shape == (2, 2) and np.all(np.isfinite(out))
    with pytest.raises(TypeError, match="cross_bilateral: depth must be an array"):
        B.cross_bilateral(v, None)
