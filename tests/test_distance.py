"""jaxfx.distance against scipy.ndimage.distance_transform_edt (exact EDT bit for bit,
anisotropic sampling, feature indices), closed-form distances of a disc, and the documented
bounds of the soft form."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.ndimage as ndi
from jax.test_util import check_grads

from jaxfx import distance


def edt(mask):
    return np.asarray(distance.distance_transform(jnp.asarray(mask)))


def scipy_edt(mask, sampling=None):
    """scipy's EDT with the documented +inf for a mask without background."""
    if not (~mask).any():
        return np.full(mask.shape, np.inf)
    return ndi.distance_transform_edt(mask, sampling=sampling)


# ------------------------------------------------------------------ exact distance transform

# powers of two times small integers: exact int32 squared distances
EXACT_CASES = [
    (None, "float32"),
    ((1.0, 2.0), "float32"),
    ((2.0, 0.25), "float32"),
    (None, "float64"),
    ((0.5, 3.0), "float64"),
]


@pytest.mark.parametrize("sampling, dtype", EXACT_CASES)
def test_edt_equals_scipy_bit_for_bit(sampling, dtype, rng):
    # reference: scipy.ndimage.distance_transform_edt(mask, sampling) (float64), and for
    # float32 output its float32 rounding; one jit per (shape, sampling, dtype)
    with jax.enable_x64(dtype == "float64"):
        f = jax.jit(lambda m: distance.distance_transform(m, sampling=sampling))
        for p in (0.3, 0.9, 0.995):
            m = rng.random((23, 37)) < p
            out = np.asarray(f(jnp.asarray(m)))
            assert out.dtype == np.dtype(dtype)
            np.testing.assert_array_equal(out, scipy_edt(m, sampling).astype(dtype))


def test_edt_general_sampling(rng):
    # non-dyadic spacings: float64 bit for bit with scipy; float32 (nearest pixel chosen in
    # float32, its distance in double-float arithmetic) equal to scipy's float32 rounding
    sampling = (0.3, 1.7)
    m = rng.random((19, 26)) < 0.97
    ref = scipy_edt(m, sampling)
    with jax.enable_x64(True):
        np.testing.assert_array_equal(np.asarray(distance.distance_transform(jnp.asarray(m), sampling=sampling)), ref)
    f32 = jax.jit(lambda m: distance.distance_transform(m, sampling=sampling))
    for p in (0.5, 0.97, 0.995):
        m = rng.random((19, 26)) < p
        np.testing.assert_array_equal(np.asarray(f32(jnp.asarray(m))), scipy_edt(m, sampling).astype(np.float32))


def test_edt_through_tiled_transposes(rng):
    # 64 x 96: the row pass's transposes run over 32 x 32 tiles (the other tests' shapes take
    # 16-pixel tiles or the plain transpose); distances and features against scipy
    f = jax.jit(distance.feature_transform)
    ii, jj = np.mgrid[:64, :96]
    for p in (0.5, 0.97, 0.999):
        m = rng.random((64, 96)) < p
        d, (r, c) = f(jnp.asarray(m))
        d, r, c = np.asarray(d), np.asarray(r), np.asarray(c)
        np.testing.assert_array_equal(d, scipy_edt(m).astype(np.float32))
        assert not m[r, c].any()
        np.testing.assert_allclose(np.hypot(ii - r, jj - c), d, rtol=1e-6)


@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (9, 1), (2, 33000)])
def test_edt_degenerate_shapes(shape, rng):
    # (2, 33000): wider than the row pass's 15-bit columns, so it runs transposed
    for _ in range(4):
        m = rng.random(shape) < 0.6
        np.testing.assert_array_equal(
            np.asarray(distance.distance_transform(jnp.asarray(m))), scipy_edt(m).astype(np.float32)
        )


def test_edt_no_background_is_inf_and_no_foreground_is_zero():
    # shapes shared with other tests (one compile each)
    assert np.all(np.isposinf(np.asarray(distance.distance_transform(jnp.ones((23, 37), bool)))))
    np.testing.assert_array_equal(np.asarray(distance.distance_transform(jnp.zeros((23, 37), bool))), 0.0)
    s = np.asarray(distance.signed_distance(jnp.ones((64, 64), bool)))
    assert np.all(np.isposinf(s))
    assert np.all(np.isneginf(np.asarray(distance.signed_distance(jnp.zeros((64, 64), bool)))))


def test_edt_long_distances_through_the_correctly_rounded_root(rng):
    # squared distances above 2^24 are not exact in float32: the int32 path must still give
    # scipy's float64 value rounded to float32. Squared distances up to 2^26 (one background
    # pixel in a corner, then a few random ones):
    # scipy's float64 value rounded to float32 (innocuous double rounding)
    m = np.ones((48, 8192), bool)
    m[0, 0] = False
    out = np.asarray(distance.distance_transform(jnp.asarray(m)))
    np.testing.assert_array_equal(out, scipy_edt(m).astype(np.float32))
    assert out.max() > 8000
    m[rng.integers(0, 48, 6), rng.integers(0, 8192, 6)] = False
    np.testing.assert_array_equal(
        np.asarray(distance.distance_transform(jnp.asarray(m))), scipy_edt(m).astype(np.float32)
    )


def test_edt_vmap_and_row_chunks(rng):
    masks = rng.random((3, 20, 30)) < 0.8
    ref = np.stack([scipy_edt(m).astype(np.float32) for m in masks])
    out = jax.vmap(lambda m: distance.distance_transform(m, sampling=(1.0, 1.0)))(jnp.asarray(masks))
    np.testing.assert_array_equal(np.asarray(out), ref)
    # rows go in chunks of max(64, 2^21 / W) lanes: 100 rows of 32000 are 2 chunks (the last padded)
    m = rng.random((100, 32000)) < 0.999
    np.testing.assert_array_equal(
        np.asarray(distance.distance_transform(jnp.asarray(m))), scipy_edt(m).astype(np.float32)
    )


@pytest.mark.slow
def test_edt_4096_squared():
    n = 4096
    yy, xx = np.mgrid[:n, :n]
    m = (yy - 1500.5) ** 2 + (xx - 2300.2) ** 2 > 900.0**2
    m[:40, :] |= True
    np.testing.assert_array_equal(
        np.asarray(distance.distance_transform(jnp.asarray(m))), ndi.distance_transform_edt(m).astype(np.float32)
    )


def test_signed_distance_of_disc_matches_analytic():
    # disc of radius 20.3 px sampled at pixel centres; analytic sd = r - |p - c|. With the
    # half-pixel correction the error is at most about half a pixel diagonal.
    n, c, r = 64, (31.7, 30.2), 20.3
    yy, xx = np.mgrid[:n, :n] + 0.0
    rr = np.hypot(yy + 0.5 - c[0], xx + 0.5 - c[1])
    m = rr < r
    sd = np.asarray(distance.signed_distance(jnp.asarray(m)))
    err = sd - (r - rr)
    near = np.abs(r - rr) < 6
    assert np.abs(err[near]).max() < 0.71
    assert np.abs(err[near]).mean() < 0.25
    assert np.all(np.sign(sd) == np.where(m, 1, -1))


def test_signed_distance_unequal_spacings_correct_by_half_a_pixel_along_the_way():
    # a vertical edge between columns 29 and 30 with spacings (sy, sx): the exact distance of
    # column j's centre is (30 - (j + 0.5)) sx, and a horizontal edge's (30 - (i + 0.5)) sy
    # (the geometric-mean correction 0.5 sqrt(sy sx) had been 0.125 off at 4:1); a disc
    # against r - |p - c| in the spacing's metric; under jit and vmap
    x = np.arange(64)
    vert = np.tile(x < 30, (16, 1))
    f = jax.jit(lambda m: distance.signed_distance(m, sampling=(1.0, 0.25)))
    sd = np.asarray(jax.vmap(f)(jnp.asarray(np.stack([vert, vert]))))
    np.testing.assert_allclose(sd[:, 8], np.broadcast_to((30 - (x + 0.5)) * 0.25, (2, 64)), atol=1e-6)
    sd = np.asarray(distance.signed_distance(jnp.asarray(vert.T), sampling=(0.25, 3.0)))
    np.testing.assert_allclose(sd[:, 8], (30 - (x + 0.5)) * 0.25, atol=1e-6)
    sy, sx, c, r = 0.5, 2.0, (31.7, 7.6), 5.1
    yy, xx = np.mgrid[:64, :16] + 0.5
    rr = np.hypot((yy - c[0] / sy) * sy, (xx - c[1] / sx) * sx)
    sd = np.asarray(distance.signed_distance(jnp.asarray(rr < r), sampling=(sy, sx)))
    near = np.abs(r - rr) < 3
    err = np.abs(sd - (r - rr))[near]
    assert err.max() < 0.71 * sx and err.mean() < 0.25 * sx


def test_soft_distance_transform_bounds_and_gradients(rng):
    m = rng.random((9, 10)) < 0.85
    exact = scipy_edt(m)
    t = 0.2
    soft = np.asarray(distance.distance_transform(jnp.asarray(m), temperature=t))
    assert soft.dtype == np.float32
    # -t^2 log sum exp(-d^2/t^2) lies in [d^2 - t^2 log N, d^2]
    assert np.all(soft <= exact + 1e-5)
    assert np.all(soft**2 >= exact**2 - t * t * np.log(m.size) - 1e-4)
    with jax.enable_x64(True):
        # background weights 1 - m small everywhere: every soft squared distance is > 0
        # (no sqrt kink), so finite differences apply
        m = jnp.asarray(0.95 + 0.03 * rng.random((9, 10)))
        f = jax.jit(lambda m, t: jnp.sum(distance.distance_transform(m, temperature=t)))
        check_grads(f, (m, 1.5), order=1, modes=("rev",))
        # a hard 0/1 mask (zeros, exact background, clipped distances): finite gradients
        g = jax.grad(f, argnums=(0, 1))(jnp.asarray(m > 0.97, jnp.float64), jnp.asarray(0.7))
        assert all(np.all(np.isfinite(np.asarray(x))) for x in g)
    assert np.all(np.isposinf(np.asarray(distance.distance_transform(jnp.ones((4, 4), bool), temperature=1.0))))


@pytest.mark.parametrize("dtype", ["float16", "bfloat16"])
def test_half_precision_computes_in_float32_and_keeps_the_dtype(dtype, rng):
    # the policy (docs/design.md#conventions); reference: the float32 result rounded to the dtype
    # (shapes as in the tests above: shared programs)
    dt = jnp.dtype(dtype)
    m = rng.random((23, 37)) < 0.9
    disc = np.hypot(*np.mgrid[:64, :64] - 31.5) < 20
    soft = rng.random((9, 10)) < 0.85
    calls = {
        "distance_transform": lambda d: distance.distance_transform(jnp.asarray(m), dtype=d),
        "signed_distance": lambda d: distance.signed_distance(jnp.asarray(disc), dtype=d),
        "feature_transform": lambda d: distance.feature_transform(jnp.asarray(m), dtype=d)[0],
        "soft": lambda d: distance.distance_transform(jnp.asarray(soft).astype(d), temperature=0.2),
    }
    for name, call in calls.items():
        half, ref = call(dt), call(jnp.float32)
        assert half.dtype == dt, name
        np.testing.assert_array_equal(
            np.asarray(half, np.float32), np.asarray(ref.astype(dt), np.float32), err_msg=name
        )


def test_feature_transform_points_at_a_nearest_background_pixel(rng):
    # reference: scipy's distances; the indices are checked by the distance they give (scipy
    # may break ties otherwise) and on background pixels they are the pixel itself
    m = rng.random((23, 37)) < 0.9
    d, idx = distance.feature_transform(jnp.asarray(m))
    d, idx = np.asarray(d), np.asarray(idx)
    np.testing.assert_array_equal(d, scipy_edt(m).astype(np.float32))
    ii, jj = np.mgrid[:23, :37]
    assert not m[idx[0], idx[1]].any()
    np.testing.assert_allclose(np.hypot(ii - idx[0], jj - idx[1]), d, rtol=1e-6)
    np.testing.assert_array_equal(idx[:, ~m], np.stack([ii, jj])[:, ~m])
    assert np.all(np.asarray(distance.feature_transform(jnp.ones((4, 5), bool))[1]) == -1)
