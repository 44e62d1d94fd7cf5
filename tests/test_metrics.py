"""jaxfx.metrics against numpy formulas (masked RMSE/MAE/PSNR, IoU, mis-filled area) and a
brute-force numpy edge displacement (all pairs of boundary pixels)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxfx import metrics


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_masked_errors_match_numpy(dtype, rng):
    with jax.enable_x64(dtype == "float64"):
        a = rng.random((9, 11, 3)).astype(dtype)
        b = rng.random((9, 11, 3)).astype(dtype)
        m = rng.random((9, 11)) < 0.4
        w = rng.random((9, 11, 3)).astype(dtype)
        e = a - b
        mm = np.broadcast_to(m[..., None], a.shape)
        tol = 1e-6 if dtype == "float32" else 1e-13
        for fn, ref in (
            (lambda: metrics.rmse(a, b), np.sqrt(np.mean(e**2))),
            (lambda: metrics.rmse(a, b, m), np.sqrt(np.mean(e[mm] ** 2))),
            (lambda: metrics.rmse(a, b, w), np.sqrt(np.sum(w * e**2) / np.sum(w))),
            (lambda: metrics.mae(a, b, m), np.mean(np.abs(e[mm]))),
            (lambda: metrics.mae(a, b), np.mean(np.abs(e))),
            (lambda: metrics.psnr(a, b, m), 10 * np.log10(1 / np.mean(e[mm] ** 2))),
            (
                lambda: metrics.psnr(255 * a, 255 * b, data_range=255.0),
                10 * np.log10(255.0**2 / np.mean((255 * e) ** 2)),
            ),
        ):
            out = fn()
            assert out.dtype == np.dtype(dtype)
            np.testing.assert_allclose(float(out), ref, rtol=tol * 10)


def test_empty_mask_identical_inputs_and_gradients():
    a = jnp.linspace(0.0, 1.0, 12).reshape(3, 4)
    none = jnp.zeros((3, 4), bool)
    assert float(metrics.rmse(a, a + 1, none)) == 0.0 and float(metrics.mae(a, a + 1, none)) == 0.0
    assert np.isposinf(float(metrics.psnr(a, a)))
    for f in (metrics.rmse, metrics.mae, metrics.psnr):
        g = jax.grad(lambda x: f(x, a))(a)  # noqa: B023  # zero error: finite (zero) gradient
        assert np.all(np.isfinite(np.asarray(g)))
    with jax.enable_x64(True):
        x = jnp.asarray(np.random.default_rng(1).random((4, 5)))
        y = jnp.asarray(np.random.default_rng(2).random((4, 5)))
        m = jnp.asarray(np.random.default_rng(3).random((4, 5)) < 0.7)
        check_grads(jax.jit(lambda x: metrics.rmse(x, y, m)), (x,), order=1, modes=("fwd", "rev"))
        check_grads(jax.jit(lambda x: metrics.psnr(x, y, m)), (x,), order=1, modes=("rev",))


def test_jit_vmap_and_bad_input(rng):
    a = jnp.asarray(rng.random((2, 8, 8)), jnp.float32)
    b = jnp.asarray(rng.random((2, 8, 8)), jnp.float32)
    out = jax.jit(jax.vmap(metrics.rmse))(a, b)
    np.testing.assert_allclose(np.asarray(out), [float(metrics.rmse(a[i], b[i])) for i in range(2)], rtol=1e-6)
    with pytest.raises(ValueError, match="rmse: target must have pred's shape"):
        metrics.rmse(a, b[0])
    with pytest.raises(ValueError, match="mae: mask must have shape"):
        metrics.mae(a, b, jnp.ones((3,), bool))
    with pytest.raises(TypeError, match="iou: pred and ref must be bool"):
        metrics.iou(a[0], a[0] > 0.5)


def test_iou_and_misfilled(rng):
    p, r = rng.random((20, 30)) < 0.5, rng.random((20, 30)) < 0.5
    np.testing.assert_allclose(
        float(metrics.iou(jnp.asarray(p), jnp.asarray(r))), (p & r).sum() / (p | r).sum(), rtol=1e-6
    )
    np.testing.assert_allclose(
        float(metrics.misfilled_fraction(jnp.asarray(p), jnp.asarray(r))), (p != r).mean(), rtol=1e-6
    )
    z = jnp.zeros((4, 4), bool)
    assert float(metrics.iou(z, z)) == 1.0


def np_inner_boundary(m):
    p = np.pad(m, 1, mode="edge")
    out = np.zeros_like(m)
    for di, dj in ((0, 1), (2, 1), (1, 0), (1, 2)):
        out |= ~p[di : di + m.shape[0], dj : dj + m.shape[1]]
    return m & out


def np_displacements(pred, ref):
    """Brute force: every boundary pixel of one mask to every boundary pixel of the other."""
    bp, br = np.argwhere(np_inner_boundary(pred)), np.argwhere(np_inner_boundary(ref))
    d = np.sqrt(((bp[:, None, :] - br[None, :, :]) ** 2).sum(-1))
    return np.concatenate([d.min(1), d.min(0)])


def test_edge_displacement_against_brute_force(rng):
    yy, xx = np.mgrid[:48, :48]
    ref = (yy - 24.3) ** 2 + (xx - 22.1) ** 2 < 14.2**2
    cases = [ref.copy(), np.roll(ref, 3, axis=1), (yy - 23.0) ** 2 + (xx - 25.0) ** 2 < 12.5**2]
    noisy = ref.copy()
    noisy[rng.random(ref.shape) < 0.01] ^= True
    cases.append(noisy)
    for pred in cases:
        ref_d = np_displacements(pred, ref)
        st = metrics.edge_displacement(jnp.asarray(pred), jnp.asarray(ref), scale=0.5, max_distance=40)
        np.testing.assert_allclose(float(st.mean), 0.5 * ref_d.mean(), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(float(st.max), 0.5 * ref_d.max(), rtol=1e-6)
        np.testing.assert_allclose(float(st.p99), 0.5 * np.percentile(ref_d, 99), rtol=1e-5)
        np.testing.assert_array_equal(np.asarray(metrics.inner_boundary(jnp.asarray(pred))), np_inner_boundary(pred))
    st = metrics.edge_displacement(jnp.asarray(np.roll(ref, 3, axis=1)), jnp.asarray(ref))
    assert float(st.max) == 3.0
    capped = metrics.edge_displacement(jnp.asarray(np.roll(ref, 9, axis=0)), jnp.asarray(ref), max_distance=4)
    assert float(capped.max) == 4.0
    a, b = metrics.edge_displacement_map(jnp.asarray(ref), jnp.asarray(ref))
    assert np.nanmax(np.asarray(a)) == 0 and np.isnan(np.asarray(b)[0, 0])


def test_bad_data_range_half_precision_lists_and_empty_inputs():
    # issue 16: psnr(data_range=0) was NaN, float16 sums overflowed, lists raised "Cannot
    # determine dtype". References: numpy float64 formulas.
    a, b = np.full((300, 300), 200.0), np.zeros((300, 300))
    for r in (0.0, -1.0, np.inf):
        with pytest.raises(ValueError, match="psnr: data_range must be finite and > 0"):
            metrics.psnr(a, b, data_range=r)
    for dtype in (jnp.float16, jnp.bfloat16):
        x, y = jnp.asarray(a, dtype), jnp.asarray(b, dtype)
        out = metrics.rmse(x, y), metrics.mae(x, y), metrics.psnr(x / 255, y, data_range=1.0)
        assert all(o.dtype == dtype for o in out)
        np.testing.assert_allclose([float(o) for o in out], [200.0, 200.0, 20 * np.log10(255 / 200)], rtol=1e-2)
    np.testing.assert_allclose(float(metrics.rmse([1.0, 2.0], [1.0, 4.0], [True, True])), np.sqrt(2.0), rtol=1e-6)
    assert float(metrics.rmse(jnp.zeros((0,)), jnp.zeros((0,)))) == 0.0
    with pytest.raises(ValueError, match="iou: pred and ref must have non-zero sizes"):
        metrics.iou(jnp.zeros((0, 3), bool), jnp.zeros((0, 3), bool))
    with pytest.raises(ValueError, match="edge_displacement_map: scale must be finite and > 0"):
        metrics.edge_displacement(jnp.ones((4, 4), bool), jnp.ones((4, 4), bool), scale=0.0)
    with pytest.raises(ValueError, match="inner_boundary: mask must be \\(H, W\\)"):
        metrics.inner_boundary(jnp.ones((2, 4, 4), bool))


def test_errors_of_any_finite_size_and_masked_out_non_finite_values():
    # the squares are scaled by the largest error: 1e20 squared overflows float32, 1e-25 underflows
    zero = jnp.zeros(4, jnp.float32)
    for v in (1e20, 1e-25, 3e38):
        e = jnp.full(4, v, jnp.float32)
        np.testing.assert_allclose(float(metrics.rmse(e, zero)), v, rtol=1e-6)
        np.testing.assert_allclose(float(metrics.psnr(e, zero)), -20 * np.log10(v), rtol=1e-6)
        g = jax.grad(lambda p: metrics.rmse(p, zero))(e)
        np.testing.assert_allclose(np.asarray(g), 0.25, rtol=1e-6)  # d sqrt(mean e^2) / d e_i = e_i / (n rmse)
    # weight 0 leaves a value out, even inf or NaN (inf * 0 had made the sum NaN)
    mask = jnp.asarray([True, True, False])
    for bad in (1e30, np.inf, np.nan):
        p = jnp.asarray([1.0, 2.0, bad], jnp.float32)
        np.testing.assert_allclose(float(metrics.rmse(p, jnp.zeros(3), mask)), np.sqrt(2.5), rtol=1e-6)
        np.testing.assert_allclose(float(metrics.mae(p, jnp.zeros(3), mask)), 1.5, rtol=1e-6)
