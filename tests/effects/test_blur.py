"""jaxfx.effects.blur against independent references: scipy.ndimage (gaussian_filter,
correlate1d), the normal CDF (scipy.special.ndtr), the classic 9-tap shader's published
weights and docs/references.md#gaussian-blur's linear-sampling numbers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.ndimage as ndi
from jax.test_util import check_grads
from scipy.special import ndtr

from jaxfx.effects import blur

SCIPY_MODES = ("reflect", "mirror", "nearest", "wrap", "constant")
ALIASES = {
    "mirrored_repeat": "reflect",
    "repeat": "wrap",
    "clamp_to_edge": "nearest",
    "clamp": "nearest",
    "clamp_to_border": "constant",
    "border": "constant",
}
TOL = {np.dtype("float32"): 2e-6, np.dtype("float64"): 1e-12}


def _ref_separable(x, kx, ky, mode, cval=0.0):
    """scipy: correlate1d along columns (axis 1) then rows (axis 0), channels untouched."""
    t = ndi.correlate1d(np.asarray(x, np.float64), np.asarray(kx, np.float64), axis=1, mode=mode, cval=cval)
    return ndi.correlate1d(t, np.asarray(ky, np.float64), axis=0, mode=mode, cval=cval)


# ---------------------------------------------------------------------------- kernels


def test_classic_nine_tap_kernel():
    # the gamerendering.com shader's weights: 0.16, 0.15, 0.12, 0.09, 0.05 (sigma 2.7, 9 taps)
    k = np.asarray(blur.gaussian_kernel(2.7, radius=4))
    assert k.shape == (9,) and k.dtype == np.float32
    np.testing.assert_allclose(k, k[::-1])
    np.testing.assert_array_equal(np.round(k[4:].astype(np.float64), 2), [0.16, 0.15, 0.12, 0.09, 0.05])
    np.testing.assert_allclose(
        k[4:], [0.1630, 0.1522, 0.1239, 0.0879, 0.0544], atol=5e-5
    )  # docs/references.md#gaussian-blur
    assert abs(k.sum() - 1) < 1e-6
    # truncated at 4 / 2.7 = 1.48 sigma: the kernel's own standard deviation is 2.15 pixels
    assert 4 / 2.7 == pytest.approx(1.48, abs=0.005)
    assert np.sqrt(np.sum(np.arange(-4, 5) ** 2 * k)) == pytest.approx(2.15, abs=0.005)


def test_default_radius_is_scipy_truncate_4():
    for s in (0.1, 0.5, 1.0, 2.7, 8.0):
        assert blur.default_radius(s) == max(1, int(4 * s + 0.5))
        assert blur.gaussian_kernel(s).shape == (2 * blur.default_radius(s) + 1,)


def test_sampled_kernel_formula(x64):
    s, r = 1.3, 5
    k = np.arange(-r, r + 1)
    ref = np.exp(-(k**2) / (2 * s * s))
    np.testing.assert_allclose(blur.gaussian_kernel(s, radius=r), ref / ref.sum(), rtol=1e-13)


def test_integrated_kernel_is_normal_cdf_mass(x64):
    for s, r in ((0.4, 3), (2.0, 6), (5.0, 4)):
        k = np.arange(-r, r + 1)
        a = np.abs(k)  # upper-tail differences: no cancellation far out
        mass = np.where(a == 0, ndtr(0.5 / s) - ndtr(-0.5 / s), ndtr(-(a - 0.5) / s) - ndtr(-(a + 0.5) / s))
        got = np.asarray(blur.gaussian_kernel(s, radius=r, method="integrated"))
        np.testing.assert_allclose(got, mass / mass.sum(), rtol=1e-10, atol=1e-300)


def test_integrated_kernel_of_huge_sigma_is_accurate_then_uniform_with_finite_gradients():
    # float32: erfc(lo) - erfc(hi) of two numbers near 1 had left the kernel 0.6 % off at sigma
    # 1e5, wrong at 1e7, a delta at 1e20 and NaN at 3e38 (sigma * sqrt 2 overflows)
    r = 4
    a = np.abs(np.arange(-r, r + 1))
    for s in (1e2, 1e5, 1e7, 1e20, 3e38):
        got = np.asarray(blur.gaussian_kernel(s, radius=r, method="integrated"), np.float64)
        if s < 1e10:  # float64 upper-tail differences: 2e-9 relative at 1e7
            mass = np.where(a == 0, ndtr(0.5 / s) - ndtr(-0.5 / s), ndtr(-(a - 0.5) / s) - ndtr(-(a + 0.5) / s))
            want = mass / mass.sum()
        else:  # within (r / sigma)^2 of uniform
            want = np.full(2 * r + 1, 1.0 / (2 * r + 1))
        np.testing.assert_allclose(got, want, rtol=2e-6)
        g = jax.grad(lambda t: jnp.sum(blur.gaussian_kernel(t, radius=r, method="integrated") * jnp.arange(9.0)))
        assert np.isfinite(float(g(jnp.float32(s))))
    img = jnp.arange(16.0).reshape(4, 4)
    for border in ("nearest", "constant"):
        out = blur.gaussian(img, 3e38, method="integrated", border=border)
        assert np.all(np.isfinite(np.asarray(out)))


def test_integrated_kernel_tails_keep_float32_accuracy():
    # every tap of the default radius (4 sigma), not only the centre's: the midpoint rule took
    # its width as hi - lo of the rounded ends, 7e-4 relative off in the tails at sigma 2000
    for s in (200.0, 2000.0):
        got = np.asarray(blur.gaussian_kernel(s, method="integrated"), np.float64)
        a = np.abs(np.arange(got.size) - got.size // 2)
        mass = np.where(a == 0, ndtr(0.5 / s) - ndtr(-0.5 / s), ndtr(-(a - 0.5) / s) - ndtr(-(a + 0.5) / s))
        np.testing.assert_allclose(got, mass / mass.sum(), rtol=1e-5)


def test_kernel_tiny_sigma_is_a_delta_with_finite_gradient(x64):
    for method in blur.GAUSSIAN_METHODS:
        k = blur.gaussian_kernel(1e-30, radius=3, method=method)
        np.testing.assert_array_equal(k, [0, 0, 0, 1, 0, 0, 0])
        g = jax.grad(lambda s: blur.gaussian_kernel(s, radius=3, method=method)[2])(1e-30)  # noqa: B023
        assert np.isfinite(g)


# ---------------------------------------------------------------------------- against scipy


@pytest.mark.parametrize("mode", SCIPY_MODES)
@pytest.mark.parametrize("shape", [(16, 23), (16, 23, 3), (5, 3, 1)])
def test_gaussian_equals_scipy_gaussian_filter(mode, shape, rng, x64):
    # scipy.ndimage.gaussian_filter(x, sigma, mode=mode, truncate=r/sigma) on the two image
    # axes; the 5x3 image is smaller than the kernel (periodic extension as scipy does)
    x = rng.random(shape)
    cases = ((1.0, None), (2.7, 4))  # (sigma, radius): the default radius int(4 sigma + 0.5), the 9-tap shader
    refs = [
        ndi.gaussian_filter(x, s, mode=mode, truncate=4.0 if r is None else r / s, cval=0.25, axes=(0, 1))
        for s, r in cases
    ]
    run = jax.jit(lambda a: [blur.gaussian(a, s, radius=r, border=mode, cval=0.25) for s, r in cases])
    # float32 rounding on two modes; float64 (1e-12) on all: one compile per dtype
    for dtype in (np.float32, np.float64) if mode in ("reflect", "constant") else (np.float64,):
        for got, ref in zip(run(jnp.asarray(x, dtype)), refs, strict=False):
            assert got.dtype == dtype and got.shape == shape
            np.testing.assert_allclose(got, ref, atol=TOL[np.dtype(dtype)], rtol=0)


def test_periodic_borders_equal_scipy_past_two_periods(rng, x64):
    # sigma of 2 periods and more: scipy folds its 4-sigma-truncated kernel, whose cut leaves
    # the weights up to 1e-5 off uniform (a 1 x 2 image at sigma 4.1: 0.49999426 / 0.50000574);
    # the kernel is folded the same way (it had been taken as uniform)
    x = rng.random((3, 7))
    cases = [("reflect", 30.0), ("wrap", 1000.0), ("mirror", 1000.0)]
    outs = jax.jit(lambda a: [blur.gaussian(a, s, border=m) for m, s in cases])(jnp.asarray(x))
    for (m, s), got in zip(cases, outs, strict=True):
        np.testing.assert_allclose(got, ndi.gaussian_filter(x, s, mode=m), atol=1e-12, rtol=0)
    pair = np.array([[0.0, 1.0]])
    np.testing.assert_allclose(blur.gaussian(jnp.asarray(pair), 4.1), ndi.gaussian_filter(pair, 4.1), atol=1e-12)


def test_gl_aliases_and_the_mirror_name(rng):
    x = jnp.asarray(rng.random((9, 12)), jnp.float32)
    k, one = jnp.asarray([0.2, 0.5, 0.3]), jnp.ones(1)  # a cheap X-only filter reaches every border
    names = list(ALIASES.items())
    outs = jax.jit(
        lambda a: [
            (blur.separable(a, k, one, border=al, cval=0.4), blur.separable(a, k, one, border=nm, cval=0.4))
            for al, nm in names
        ]
    )(x)
    for got, ref in outs:
        np.testing.assert_array_equal(got, ref)
    # scipy 'mirror' (OpenCV BORDER_REFLECT_101) does not repeat the edge pixel; 'reflect' does
    row = jnp.asarray([[1.0, 0.0, 0.0, 0.0]])
    k = jnp.asarray([1.0, 0.0, 0.0])  # out[i] = x[i - 1]
    one = jnp.asarray([1.0])
    np.testing.assert_array_equal(blur.separable(row, k, one, border="mirror")[0], [0, 1, 0, 0])
    np.testing.assert_array_equal(blur.separable(row, k, one, border="reflect")[0], [1, 1, 0, 0])
    np.testing.assert_array_equal(blur.separable(row, k, one, border="mirrored_repeat")[0], [1, 1, 0, 0])


@pytest.mark.parametrize("mode", SCIPY_MODES)
def test_one_pixel_axes_equal_correlate1d(mode, rng):
    # an axis of one pixel folds the kernel onto that pixel (nearest had left two taps, both
    # holding the centre: a constant image came out 0.70 times itself)
    kx = rng.random(9)  # asymmetric, not normalised: each tap's weight counts
    for shape in ((1, 8), (8, 1), (1, 1)):
        x = rng.random(shape)
        got = blur.separable(jnp.asarray(x, jnp.float32), jnp.asarray(kx, jnp.float32), border=mode, cval=0.3)
        np.testing.assert_allclose(np.asarray(got), _ref_separable(x, kx, kx, mode, 0.3), rtol=2e-6, atol=2e-6)


@pytest.mark.parametrize("mode", SCIPY_MODES)
def test_separable_random_weights_equals_correlate1d_twice(mode, rng, x64):
    x = rng.random((17, 30, 2))
    kx, ky = rng.normal(size=7), rng.normal(size=5)  # asymmetric, not normalised
    run = jax.jit(
        lambda a, p, q: (
            [blur.separable(a, p, q, border=mode, cval=c) for c in (0.0, 0.7)] + [blur.separable(a, p, border=mode)]
        )
    )
    # float32 on one mode per pass order (constant with cval != 0 runs X first, the rest Y first)
    for dtype, tol in ((jnp.float64, 1e-12), (jnp.float32, 1e-5))[: 2 if mode in ("reflect", "constant") else 1]:
        # a non-zero cval makes the order of the passes matter; kernel_y defaults to kernel_x
        refs = [
            _ref_separable(x, kx, ky, mode, 0.0),
            _ref_separable(x, kx, ky, mode, 0.7),
            _ref_separable(x, kx, kx, mode),
        ]
        for got, ref in zip(run(jnp.asarray(x, dtype), kx, ky), refs, strict=False):
            assert got.dtype == dtype
            np.testing.assert_allclose(got, ref, atol=tol, rtol=0)


# ---------------------------------------------------------------------------- linear taps


def test_linear_taps_reference_numbers():
    off, wts = blur.linear_taps(blur.gaussian_kernel(2.7, radius=4))
    np.testing.assert_allclose(
        off, [-3.38223, -1.44874, 0.0, 1.44874, 3.38223], atol=2e-5
    )  # docs/references.md#gaussian-blur
    np.testing.assert_allclose(wts, [0.14235, 0.27614, 0.16303, 0.27614, 0.14235], atol=2e-5)
    # one fetch per merged pair: odd radius leaves a lone last tap at an integer offset
    off3, w3 = blur.linear_taps(jnp.asarray([1.0, 2.0, 3.0, 4.0, 3.0, 2.0, 1.0]) / 16)
    np.testing.assert_allclose(off3, [-3.0, -1.4, 0.0, 1.4, 3.0], rtol=1e-6)
    np.testing.assert_allclose(w3, np.asarray([1.0, 5.0, 4.0, 5.0, 1.0]) / 16, rtol=1e-6)


@pytest.mark.parametrize("mode", SCIPY_MODES)
def test_linear_tap_blur_equals_full_taps(mode, rng, x64):
    x = rng.random((13, 19, 3))
    g = blur.gaussian_kernel(2.7, radius=4)
    kx, ky = rng.random(7), rng.random(9)
    got = jax.jit(
        lambda a: (
            blur.separable_linear(a, g, border=mode, cval=0.3),
            blur.separable_linear(a, kx, ky, border=mode, cval=0.3),
        )
    )(jnp.asarray(x))
    m = ALIASES.get(mode, mode)
    np.testing.assert_allclose(got[0], _ref_separable(x, g, g, m, 0.3), atol=1e-12, rtol=0)
    np.testing.assert_allclose(got[1], _ref_separable(x, kx, ky, m, 0.3), atol=1e-12, rtol=0)


def test_linear_taps_rejects_mixed_sign_pairs():
    with pytest.raises(ValueError, match="linear_taps: kernel taps 1 and 2 must have the same sign"):
        blur.linear_taps(jnp.asarray([0.1, -0.2, 1.0, -0.2, 0.1]))
    with pytest.raises(ValueError, match="separable_linear: kernel_y"):
        blur.separable_linear(jnp.ones((4, 4)), jnp.ones(3), jnp.asarray([0.1, -0.2, 1.0, 0.2, 0.1]))


# ---------------------------------------------------------------------------- reduced resolution


def test_downsampled_error_within_documented_bounds(rng, x64):
    # the numbers quoted in gaussian_downsampled's docstring (128 x 128, factor 2, reflect)
    noise = jnp.asarray(rng.random((128, 128)))
    step = jnp.asarray(np.broadcast_to((np.arange(128) >= 64).astype(float), (128, 128)))
    err = jax.jit(lambda img: jnp.max(jnp.abs(blur.gaussian_downsampled(img, 8.0) - blur.gaussian(img, 8.0))))
    assert err(noise) < 0.004 and err(step) < 0.0015, (err(noise), err(step))  # documented: 0.0020, 0.0009
    # odd sizes and channels work (the far border is extended first)
    odd = jnp.asarray(rng.random((37, 51, 2)), jnp.float32)
    out, ref = jax.jit(lambda a: (blur.gaussian_downsampled(a, 8.0), blur.gaussian(a, 8.0)))(odd)
    assert out.shape == odd.shape and out.dtype == jnp.float32
    assert np.abs(np.asarray(out) - np.asarray(ref)).max() < 0.035


def test_downsampled_nearest_and_constant_borders_converge(rng, x64):
    # the low-resolution image has one block more on each side, the block means of the border
    # extension, so nearest replicates the edge pixel (it had replicated the edge block's mean:
    # about 0.12 off at every sigma) and the outer half-blocks interpolate (constant: 0.0066)
    noise = jnp.asarray(rng.random((128, 130, 2)))
    odd = jnp.asarray(rng.random((37, 51)))
    for mode in ("nearest", "constant"):
        f = jax.jit(
            lambda a, mode=mode: jnp.max(
                jnp.abs(
                    blur.gaussian_downsampled(a, 16.0, border=mode, cval=0.3)
                    - blur.gaussian(a, 16.0, border=mode, cval=0.3)
                )
            )
        )
        assert float(f(noise)) < 0.004 and float(f(odd)) < 0.01, (mode, float(f(noise)), float(f(odd)))
    g = jax.jit(jax.grad(lambda s: jnp.sum(blur.gaussian_downsampled(odd, s, border="nearest", radius=4) ** 2)))(6.0)
    assert np.isfinite(float(g)) and float(g) != 0


def test_downsampled_mirror_and_odd_sizes_converge(rng, x64):
    # mirror, and reflect / wrap on sizes the factor does not divide, extend their edge strips
    # at full resolution (mirror had been one pixel off at the block level, odd sizes
    # reflected about the padded edge): old errors 0.0032 / 0.0058 / 0.0098
    img = jnp.asarray(rng.random((128, 130, 2)))
    odd = jnp.asarray(rng.random((97, 99)))
    for a, mode, f, s, bound in ((img, "mirror", 2, 16.0, 0.001), (odd, "reflect", 4, 16.0, 0.002),
                                 (odd, "mirror", 2, 8.0, 0.004)):  # fmt: skip
        e = jax.jit(lambda a, s=s, f=f, m=mode: jnp.max(jnp.abs(blur.gaussian_downsampled(a, s, factor=f, border=m)
                                                               - blur.gaussian(a, s, border=m))))  # fmt: skip
        assert float(e(a)) < bound, (mode, f, float(e(a)))
    g = jax.jit(jax.grad(lambda t: jnp.sum(blur.gaussian_downsampled(odd, t, border="mirror", radius=4) ** 2)))(6.0)
    assert np.isfinite(float(g)) and float(g) != 0


# ---------------------------------------------------------------------------- transforms


def test_jit_vmap_and_dtypes(rng):
    x = jnp.asarray(rng.random((3, 12, 10, 3)), jnp.float32)
    k = blur.gaussian_kernel(1.5, radius=3)

    def f(im):
        return (
            blur.gaussian(im, 1.5, radius=3),
            blur.separable(im, k),  # noqa: E731
            blur.separable_linear(im, k, border="wrap"),
            blur.gaussian_downsampled(im, 3.0),
        )

    batched = jax.jit(jax.vmap(f))(x)
    single = jax.jit(f)
    for i in range(3):
        for got, ref in zip(batched, single(x[i]), strict=False):
            assert got.dtype == jnp.float32 and got.shape == x.shape
            np.testing.assert_allclose(got[i], ref, atol=1e-6)


def test_float64_kept(x64, rng):
    x = jnp.asarray(rng.random((8, 9)))
    outs = jax.jit(
        lambda a: (
            blur.gaussian(a, 1.0),
            blur.separable(a, jnp.ones(3, jnp.float32)),
            blur.separable_linear(a, blur.gaussian_kernel(1.0)),
            blur.gaussian_downsampled(a, 2.0),
        )
    )(x)
    assert all(o.dtype == jnp.float64 for o in outs)
    assert blur.gaussian_kernel(jnp.float64(1.0)).dtype == jnp.float64


def test_gradients(x64, rng):
    # check_grads against float64 finite differences; jitted so each derivative compiles once
    x = jnp.asarray(rng.random((5, 6)))
    kx, ky = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))
    # first order in reverse mode: jaxfx defines no custom derivative rules, so the vjp checked
    # against finite differences covers the linearisation forward mode evaluates
    check_grads(
        jax.jit(lambda im, a, b: blur.separable(im, a, b, border="mirror")), (x, kx, ky), order=1, modes=("rev",)
    )
    # second order through the kernel (what a Gauss-Newton fit of sigma differentiates)
    for method in blur.GAUSSIAN_METHODS:
        check_grads(
            jax.jit(lambda s, m=method: blur.gaussian_kernel(s, radius=4, method=m)),
            (0.9,),
            order=2,
            modes=("fwd", "rev"),
        )
    # finite at extreme sigmas
    grad = jax.jit(jax.grad(lambda s: blur.gaussian(x, s, radius=2).sum()))
    for s in (1e-30, 1e-3, 1e6):
        assert np.isfinite(grad(s))


@pytest.mark.slow
def test_gradients_linear_taps_sigma_and_reduced(x64, rng):
    x = jnp.asarray(rng.random((6, 7)))
    kp = jnp.asarray(rng.random(5) + 0.1)
    both = dict(order=1, modes=("rev",))  # reverse mode covers the linearisation (test_gradients)
    check_grads(
        jax.jit(lambda im, k: (blur.separable_linear(im, k, border="reflect"), blur.linear_taps(k))), (x, kp), **both
    )
    check_grads(jax.jit(lambda s: blur.gaussian(x, s, radius=3, border="wrap")), (1.3,), **both)
    check_grads(jax.jit(lambda s: blur.gaussian_downsampled(x, s, radius=2)), (2.5,), order=1, modes=("rev",))


# ---------------------------------------------------------------------------- bad input


def test_bad_input_messages():
    x = jnp.ones((8, 8))
    cases = [
        (lambda: blur.gaussian(x, 0.0), ValueError, "gaussian: sigma must be a finite number > 0, got 0.0"),
        (lambda: blur.gaussian(x, -1.0), ValueError, "gaussian: sigma must be a finite number > 0"),
        (
            lambda: blur.gaussian_kernel(1.0, radius=0),
            ValueError,
            "gaussian_kernel: radius must be an integer >= 1, got 0",
        ),
        (lambda: blur.gaussian_kernel(1.0, radius=2.0), TypeError, "gaussian_kernel: radius must be an integer"),
        (lambda: blur.gaussian_kernel(1.0, method="box"), ValueError, "gaussian_kernel: method must be one of"),
        (lambda: blur.gaussian_kernel(1.0, dtype=jnp.int32), TypeError, "gaussian_kernel: dtype must be float16"),
        (lambda: blur.gaussian_kernel(1.0, dtype="foo"), TypeError, "gaussian_kernel: dtype must be a float dtype"),
        (
            lambda: blur.separable(x, jnp.ones(4)),
            ValueError,
            "separable: kernel_x must have odd length 2r\\+1, got length 4",
        ),
        (lambda: blur.separable(x, jnp.ones((3, 3))), ValueError, "separable: kernel_x must be a 1D array"),
        (lambda: blur.separable(x, jnp.ones(3), jnp.ones(2)), ValueError, "separable: kernel_y must have odd length"),
        (lambda: blur.gaussian(x, 1.0, border="edge"), ValueError, "gaussian: border must be one of"),
        (
            lambda: blur.gaussian(jnp.ones((2, 8, 8, 3)), 1.0),
            ValueError,
            "gaussian: image must be \\(H, W\\) or \\(H, W, C\\), got shape \\(2, 8, 8, 3\\)",
        ),
        (
            lambda: blur.gaussian(jnp.ones((8, 8), jnp.int32), 1.0),
            TypeError,
            "gaussian: image must have a floating dtype",
        ),
        (lambda: blur.gaussian(x, jnp.ones(2)), ValueError, "gaussian: sigma must be a scalar"),
        (
            lambda: jax.jit(lambda s: blur.gaussian(x, s))(1.0),
            ValueError,
            "gaussian: radius must be given when sigma is traced",
        ),
        (lambda: blur.gaussian_downsampled(x, 0.9), ValueError, "gaussian_downsampled: sigma must be > 1 for factor 2"),
        (
            lambda: blur.gaussian_downsampled(x, 4.0, factor=0),
            ValueError,
            "gaussian_downsampled: factor must be an integer >= 1",
        ),
    ]
    for call, exc, msg in cases:
        with pytest.raises(exc, match=msg):
            call()


# ---------------------------------------------------------------------------- compiled program


def _hlo(f, *args):
    return jax.jit(f).lower(*args).compile().as_text()


@pytest.mark.parametrize("shape", [(120, 200), (120, 200, 3)])
def test_compiled_blur_keeps_the_intermediate_in_its_own_buffer(shape):
    """docs/performance.md#separable-filters-and-fusion: XLA:CPU would fuse the first pass into every tap of the second
    (K^2 multiplies) unless effects._fusion.own_buffer hides it, and copy the output once
    more if the border columns were not updated in place. Counted on the optimised HLO, so an XLA
    upgrade that undoes either shows up here."""
    x = jnp.zeros(shape, jnp.float32)
    r = 4
    full = f"f32[{shape[0]},{shape[1] * (shape[2] if len(shape) == 3 else 1)}]"
    # symmetric Gaussian: r + 1 multiplies per region; 3 regions per pass, 2 passes
    txt = _hlo(lambda a: blur.gaussian(a, 2.7, radius=r), x)
    assert txt.count(" multiply(") <= 6 * (r + 1), txt.count(" multiply(")
    assert txt.count(" conditional(") >= 2
    assert not [ln for ln in txt.splitlines() if " copy(" in ln and full in ln]
    # arbitrary weights (traced): 2r + 1 multiplies per region
    k = jnp.ones(2 * r + 1, jnp.float32)
    txt = _hlo(lambda a, w: blur.separable(a, w), x, k)
    assert txt.count(" multiply(") <= 6 * (2 * r + 1), txt.count(" multiply(")
    assert not [ln for ln in txt.splitlines() if " copy(" in ln and full in ln]


# ---------------------------------------------------------------------------- hardening (issue 16)


def test_kernels_longer_than_the_image_fold_to_the_same_result(x64, rng):
    # scipy.ndimage.gaussian_filter with truncate=4 is the reference (no folding there)
    x = rng.random((5, 4))
    f = jax.jit(lambda a, mode: blur.gaussian(a, 7.0, border=mode), static_argnums=1)
    for mode in SCIPY_MODES:
        np.testing.assert_allclose(f(jnp.asarray(x), mode), ndi.gaussian_filter(x, 7.0, mode=mode), atol=1e-12)


def test_program_size_does_not_grow_with_the_radius():
    # the kernel is folded onto what a 6 x 5 image can tell apart: sigma 40 (r = 160) and
    # sigma 4000 (r = 16000) lower to programs of the same size (before: 4e4 unrolled taps)
    x = jnp.ones((6, 5))
    # (lines of the lowered program: the folded weights' printed digits may differ)
    sizes = [jax.jit(lambda a, s=s: blur.gaussian(a, s)).lower(x).as_text().count("\n") for s in (40.0, 4000.0)]
    assert sizes[0] == sizes[1]


def test_long_kernels_run_as_a_loop_and_equal_scipy(rng):
    # radius 48 > the unrolled limit on a 70 x 60 image: the fori_loop pass
    x = rng.random((70, 60)).astype(np.float32)
    got = jax.jit(lambda a: blur.gaussian(a, 12.0))(jnp.asarray(x))
    np.testing.assert_allclose(got, ndi.gaussian_filter(x.astype(np.float64), 12.0), atol=2e-6)


def test_huge_sigma_gives_the_mean():
    x = np.arange(20.0, dtype=np.float32).reshape(4, 5)
    f = jax.jit(lambda a, s, mode: blur.gaussian(a, s, border=mode), static_argnums=(1, 2))
    for s in (1e6, 1e30):
        np.testing.assert_allclose(f(jnp.asarray(x), s, "reflect"), np.full_like(x, x.mean()), rtol=1e-6)
        np.testing.assert_allclose(f(jnp.asarray(x), s, "wrap"), np.full_like(x, x.mean()), rtol=1e-6)
        # mirror (reflect-101) has period 2n - 2: the edge pixels count half
        wy = np.array([0.5, 1, 1, 0.5])
        wx = np.array([0.5, 1, 1, 1, 0.5])
        mirror = (wy[:, None] * wx[None, :] * x).sum() / (wy.sum() * wx.sum())
        np.testing.assert_allclose(f(jnp.asarray(x), s, "mirror"), np.full_like(x, mirror), rtol=1e-5)
        corners = (x[0, 0] + x[0, -1] + x[-1, 0] + x[-1, -1]) / 4  # nearest: half the mass past each edge
        np.testing.assert_allclose(f(jnp.asarray(x), s, "nearest"), np.full_like(x, corners), rtol=1e-4)
        np.testing.assert_allclose(f(jnp.asarray(x), s, "constant"), np.zeros_like(x), atol=1e-4)


@pytest.mark.parametrize("dtype", [jnp.float16, jnp.bfloat16])
def test_half_precision_computed_in_float32(dtype, rng):
    x = jnp.asarray(rng.random((12, 10, 3)), jnp.float32)
    k = blur.gaussian_kernel(1.5, radius=3)

    def f(im):
        return (
            blur.gaussian(im, 1.5),
            blur.separable(im, k),
            blur.separable_linear(im, k),
            blur.gaussian_downsampled(im, 3.0),
        )

    ref = jax.jit(f)(x)
    got = jax.jit(f)(x.astype(dtype))
    eps = float(jnp.finfo(dtype).eps)
    for g, r in zip(got, ref, strict=True):
        assert g.dtype == dtype
        # only the input and the output are rounded: within two half-precision ulps
        np.testing.assert_allclose(np.asarray(g, np.float32), r, atol=2 * eps)
    kh = blur.gaussian_kernel(1.5, radius=3, dtype=dtype)
    assert kh.dtype == dtype
    np.testing.assert_allclose(np.asarray(kh, np.float32), k, atol=eps)
    offsets, weights = blur.linear_taps(k.astype(dtype))
    assert offsets.dtype == dtype and weights.dtype == dtype


def test_array_likes_and_unactionable_inputs():
    x = [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]
    ref = blur.gaussian(jnp.asarray(x, jnp.float32), 1.0)
    np.testing.assert_allclose(blur.gaussian(x, 1.0), ref, atol=1e-6)
    np.testing.assert_allclose(
        blur.separable(x, [0.25, 0.5, 0.25]), blur.separable(jnp.asarray(x), jnp.array([0.25, 0.5, 0.25]))
    )
    im = jnp.ones((8, 8))
    cases = [
        (lambda: blur.gaussian(im, "2"), TypeError, "gaussian: sigma must be a real number"),
        (lambda: blur.gaussian(im, 2 + 1j), TypeError, "gaussian: sigma must be a real number"),
        (lambda: blur.gaussian(im, True), TypeError, "gaussian: sigma must be a real number"),
        (
            lambda: blur.gaussian(im, 1.0, border="constant", cval=jnp.ones(3)),
            ValueError,
            "gaussian: cval must be a scalar",
        ),
        (lambda: blur.gaussian(im, 1.0, cval="a"), TypeError, "gaussian: cval must be a real number"),
        (
            lambda: blur.default_radius(1.0, truncate=float("nan")),
            ValueError,
            "default_radius: truncate must be finite",
        ),
        (lambda: blur.default_radius(1.0, truncate=-1), ValueError, "default_radius: truncate must be > 0"),
        (lambda: blur.separable(im, jnp.ones(3, jnp.complex64)), TypeError, "separable: kernel_x must be real"),
        (lambda: blur.separable(im, [[1.0], [2.0, 3.0]]), TypeError, "separable: kernel_x must be an array"),
        (lambda: blur.gaussian(None, 1.0), TypeError, "gaussian: image must be an array"),
        (lambda: blur.gaussian([["a"]], 1.0), TypeError, "gaussian: image must be an array"),
    ]
    for call, exc, msg in cases:
        with pytest.raises(exc, match=msg):
            call()


def test_traced_sigma_below_the_downsampled_floor_is_an_error():
    # concrete: a ValueError before tracing; traced: equinox.error_if (EQX_ON_ERROR decides
    # how it surfaces; the message is in the error either way)
    f = jax.jit(lambda s: blur.gaussian_downsampled(jnp.ones((8, 8)), s, radius=2))
    np.testing.assert_allclose(f(3.0), 1.0, rtol=1e-6)
    with pytest.raises(Exception, match="gaussian_downsampled: sigma must be > 1"):
        jax.block_until_ready(f(0.5))


def test_downsampled_gradient_at_huge_sigma_is_finite():
    # sigma^2 overflowed at 3e38: the value was finite, the gradient NaN (gaussian's was -0)
    x = jnp.asarray(np.random.default_rng(0).random((32, 32)), jnp.float32)
    for s in (1e20, 3e38):
        g = jax.grad(lambda t: jnp.sum(blur.gaussian_downsampled(x, t, radius=3) ** 2))(jnp.float32(s))
        assert np.isfinite(float(g))
