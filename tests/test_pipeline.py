"""The frame pipeline (jaxfx.pipeline): equal to the effects called by hand, gradients that
reach the SSAO and denoiser params, only the requested passes in the program, bad input named.

One small ray-traced frame (the built-in ``corner`` scene at 24 x 24) is shared by every test;
each configuration is compiled once (module-scoped fixtures).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.ndimage

from jaxfx import pipeline as pl
from jaxfx.camera import with_resolution
from jaxfx.effects import bilateral, ssao
from jaxfx.gbuffer import GBuffer
from jaxfx.scene import gbuffer, load_scene

H = W = 24
RADIUS = 0.6  # world units; the corner scene is about 2 units across
ALL = ("color", "ao", "ao_raw", "albedo")
CRYTEK = (("samples", 8),)

render = jax.jit(pl.render_frame, static_argnums=1)


@pytest.fixture(scope="module")
def frame():
    scene = load_scene("corner")
    scene = dataclasses.replace(scene, camera=with_resolution(scene.camera, W, H))
    return pl.frame_from_gbuffer(gbuffer(scene), scene.camera)


@pytest.fixture(scope="module")
def bilateral_run(frame):
    config = pl.PipelineConfig(estimator="crytek", ssao_options=CRYTEK, outputs=ALL)
    params = pl.default_params(config, radius=RADIUS)
    return config, params, render(frame, config, params)


def _composite_numpy(albedo, ao, normal, mask, params):
    """albedo (ambient AO + direct max(0, n.l)), sky colour off the mask (the module docstring's formula)."""
    light = np.asarray(params.light_dir, np.float64)
    light = light / np.linalg.norm(light)
    lam = np.clip(np.asarray(normal, np.float64) @ light, 0.0, 1.0)
    shade = float(params.ambient) * np.asarray(ao, np.float64) + float(params.direct) * lam
    lit = np.asarray(albedo, np.float64) * shade[..., None]
    return np.where(np.asarray(mask)[..., None], lit, np.asarray(params.sky, np.float64))


def test_equals_effects_called_by_hand(frame, bilateral_run):
    config, params, out = bilateral_run
    assert set(out) == set(ALL)
    gb = GBuffer(frame.depth, frame.normal, frame.mask)
    raw = jax.jit(lambda g, p: ssao.ssao(g, frame.camera, p, estimator="crytek", samples=8))(gb, params.ssao)
    ao = jax.jit(lambda a, p: bilateral.cross_bilateral(a, frame.depth, frame.normal, p, radius=4))(
        raw, params.bilateral
    )
    np.testing.assert_allclose(out["ao_raw"], raw, atol=1e-6)
    np.testing.assert_allclose(out["ao"], ao, atol=1e-6)
    assert float(jnp.min(out["ao_raw"])) < 0.9  # the corner occludes: the test sees real AO
    albedo = np.asarray(frame.albedo)
    np.testing.assert_allclose(out["albedo"], albedo, atol=1e-6)
    ref = _composite_numpy(albedo, ao, frame.normal, frame.mask, params)
    np.testing.assert_allclose(out["color"], ref, atol=2e-6)
    assert out["color"].shape == (H, W, 3) and out["ao"].dtype == frame.depth.dtype


@pytest.mark.parametrize("denoise", ["gaussian", "kernel", "bilateral_2d"])
def test_other_denoisers_equal_their_effects(frame, bilateral_run, denoise):
    # raw SSAO of the shared run feeds a denoise-only program (estimator output through ao_raw)
    _, _, ref_out = bilateral_run
    raw = np.asarray(ref_out["ao_raw"], np.float64)
    mask = np.asarray(frame.mask)
    config = pl.PipelineConfig(
        estimator="crytek", ssao_options=CRYTEK, denoise=denoise, denoise_radius=3, outputs=("ao",)
    )
    params = pl.default_params(config, radius=RADIUS)
    params = dataclasses.replace(params, ao_kernel=jnp.asarray([1.0, 0.6, 0.3, 0.1]), ao_sigma=jnp.asarray(1.3))
    got = np.asarray(render(frame, config, params)["ao"])
    if denoise == "gaussian":
        # scipy: correlate with the sampled Gaussian of sigma 1.3 truncated at 3 taps, mirror border
        ref = scipy.ndimage.gaussian_filter(raw, 1.3, truncate=3 / 1.3, mode="reflect")
    elif denoise == "kernel":
        k = np.asarray([0.1, 0.3, 0.6, 1.0, 0.6, 0.3, 0.1])  # the half weights mirrored
        k /= k.sum()
        ref = scipy.ndimage.correlate1d(scipy.ndimage.correlate1d(raw, k, axis=1), k, axis=0)
    else:
        ref = np.asarray(
            bilateral.cross_bilateral(
                jnp.asarray(raw, jnp.float32), frame.depth, frame.normal, params.bilateral, radius=3, separable=False
            )
        )
    if denoise != "bilateral_2d":
        ref = np.where(mask, ref, 1.0)
    np.testing.assert_allclose(got, ref, atol=2e-5)


def test_gradients_reach_ssao_and_denoiser_params(frame, bilateral_run):
    config, params, _ = bilateral_run
    target = jnp.full((H, W), 0.7)

    @jax.jit
    def loss(p):
        out = pl.render_frame(frame, config, p)
        return jnp.mean((out["ao"] - target) ** 2) + jnp.mean(out["color"])

    g = jax.grad(loss)(params)
    leaves = jax.tree_util.tree_leaves(g)
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in leaves)
    assert float(jnp.abs(g.ssao.radius)) > 0
    assert float(jnp.abs(g.bilateral.depth_sigma)) + float(jnp.abs(g.bilateral.sigma_space)) > 0
    assert float(jnp.abs(g.ambient)) > 0 and float(jnp.abs(g.direct)) > 0


def _lowered(frame, config, params=None):
    params = pl.default_params(config) if params is None else params
    return render.lower(frame, config, params).as_text(debug_info=True)


@pytest.mark.parametrize(
    "config, present, absent",
    [
        (
            pl.PipelineConfig(estimator="crytek", ssao_options=CRYTEK, outputs=("ao_raw",)),
            ["jaxfx/ssao"],
            ["jaxfx/denoise", "jaxfx/composite", "jaxfx/post"],
        ),
        (
            pl.PipelineConfig(estimator=None, outputs=("color",), post_blur=True),
            ["jaxfx/composite", "jaxfx/post"],
            ["jaxfx/ssao", "jaxfx/denoise"],
        ),
        (
            pl.PipelineConfig(estimator="crytek", ssao_options=CRYTEK, denoise="none", outputs=("color",)),
            ["jaxfx/ssao", "jaxfx/composite"],
            ["jaxfx/denoise", "jaxfx/post"],
        ),
        (
            pl.PipelineConfig(estimator="crytek", ssao_options=CRYTEK, outputs=("albedo",)),
            [],
            ["jaxfx/ssao", "jaxfx/denoise", "jaxfx/composite"],
        ),
    ],
)
def test_only_requested_passes_are_in_the_program(frame, config, present, absent):
    text = _lowered(frame, config)
    for scope in present:
        assert scope in text, scope
    for scope in absent:
        assert scope not in text, scope


def test_bad_config_and_inputs_are_named():
    with pytest.raises(ValueError, match="PipelineConfig: estimator"):
        pl.PipelineConfig(estimator="ray")
    with pytest.raises(ValueError, match="PipelineConfig: denoise"):
        pl.PipelineConfig(denoise="median")
    with pytest.raises(ValueError, match="PipelineConfig: outputs"):
        pl.PipelineConfig(outputs=("colour",))
    with pytest.raises(ValueError, match="PipelineConfig: denoise_radius"):
        pl.PipelineConfig(denoise_radius=0)
    with pytest.raises(ValueError, match="ssao_options"):
        pl.PipelineConfig(ssao_options=(("samples", [1, 2]),))
    # a Mapping of options is sorted into hashable pairs
    c = pl.PipelineConfig(ssao_options={"steps": 2, "slices": 1})
    assert c.ssao_options == (("slices", 1), ("steps", 2)) and hash(c) == hash(c.replace())
    cam = with_resolution(load_scene("corner").camera, 6, 6)
    with pytest.raises(ValueError, match=r"Frame: depth must have shape \(H, W\) = \(6, 6\)"):
        pl.Frame(np.ones((6, 8), np.float32), camera=cam)
    with pytest.raises(TypeError, match="Frame: camera"):
        pl.Frame(np.ones((6, 6), np.float32), camera=None)
    f = pl.Frame(np.ones((6, 6), np.float32), camera=cam)
    assert f.mask.dtype == jnp.bool_ and f.normal.shape == (6, 6, 3)
    with pytest.raises(ValueError, match="texture pass.*frame.uv and frame.prim_id"):
        pl.render_frame(f, pl.PipelineConfig(texture=True, outputs=("albedo",)))
    with pytest.raises(ValueError, match="params.ssao must be a GTAOParams"):
        pl.render_frame(f, pl.PipelineConfig(), pl.default_params(pl.PipelineConfig(estimator="sao")))
    with pytest.raises(TypeError, match="render_frame: frame"):
        pl.render_frame({"depth": 1}, pl.PipelineConfig())
