"""jaxfx.fit and jaxfx.effects.paramfile: synthetic recovery, the stiff cases, params files,
the influence check, a small real fit, the grid baseline, float32 against float64.

Every fit here is one structure (hemisphere, 4 samples, one 32x32 frame of sphere_on_plane,
float32; plus its float64 twin): the compiled programs are built once and reused (the
arrays - ground truth, start, held fields, softness - are arguments)."""

import argparse
import json
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.ndimage

from jaxfx.effects import paramfile, ssao
from jaxfx.effects.bilateral import BilateralParams
from jaxfx.fit import (
    FitFrame,
    RenderSpec,
    fit_denoiser,
    fit_joint,
    fit_ssao,
    grid_search,
    prepare_scene,
    render,
    space,
    with_ground_truth,
)
from jaxfx.fit.command import add_fit_parser, cmd_fit

H = ssao.HemisphereParams
SPEC = RenderSpec("hemisphere", (("samples", 4),))
OPTS = {"samples": 4}
# the synthetic truth (reach units): smooth fields fitted, radius and bias held at these
TRUTH = H(radius=0.7, bias=0.08, falloff=ssao.SmoothstepFalloff(start=0.8, end=2.5), power=1.5)
HOLD = ("ssao.radius", "ssao.bias")


@pytest.fixture(scope="module")
def real():
    """sphere_on_plane and corner at 32x32, ground truth 32 rays bounded at their reach."""
    return [prepare_scene(n, size=(32, 32), gt_samples=32) for n in ("sphere_on_plane", "corner")]


@pytest.fixture(scope="module")
def ren():
    return jax.jit(lambda fr, p: render(SPEC, fr, p))


@pytest.fixture(scope="module")
def synthetic(real, ren):
    """sphere_on_plane with the truth rendered by the estimator itself at TRUTH."""
    gt = np.asarray(ren(real[0].frame, {"ssao": TRUTH}))
    return with_ground_truth(real[0], gt, border=2)


def _vals(p):
    return np.array([float(p.falloff.start), float(p.falloff.end), float(p.power)])


TRUTH_VALS = _vals(TRUTH)


# ---------------------------------------------------------------------------------------
# params files


@pytest.mark.parametrize("estimator", ssao.ESTIMATORS)
def test_params_file_round_trip(tmp_path, estimator):
    p = space.default_reach_params(estimator)
    k = np.array([1.0, 0.5, 0.25])
    path = paramfile.save_params(
        tmp_path / "p.json", estimator, p, bilateral=BilateralParams(2.0, 0.1, 4.0), ao_kernel=k
    )
    got = paramfile.load_params(path)
    assert got["estimator"] == estimator
    assert jax.tree_util.tree_structure(got["ssao"]) == jax.tree_util.tree_structure(p)
    for a, b in zip(jax.tree_util.tree_leaves(got["ssao"]), jax.tree_util.tree_leaves(p), strict=True):
        np.testing.assert_allclose(float(a), float(b), rtol=1e-7)  # float32 values written as float64 text
    np.testing.assert_array_equal(got["ao_kernel"], k)
    assert float(got["bilateral"].depth_sigma) == 0.1


def test_reach_units_transfer():
    p = space.default_reach_params("gtao")
    w = paramfile.to_world(p, 1000.0)
    assert float(w.radius) == pytest.approx(1000.0 / 1.457, rel=1e-6)  # radius x reach, multiplier kept
    back = paramfile.to_reach_units(w, 1000.0)
    assert float(back.radius) == pytest.approx(float(p.radius), rel=1e-6)
    d = paramfile.to_world({"estimator": "gtao", "ssao": p}, 2.0)
    assert float(d["ssao"].radius) == pytest.approx(2.0 / 1.457, rel=1e-6)
    with pytest.raises(ValueError, match="reach must be > 0"):
        paramfile.to_world(p, -1.0)


def _write(tmp_path, d):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    return path


def test_params_file_errors(tmp_path):
    good = paramfile.params_to_dict("hbao", ssao.HBAOParams())
    path = _write(tmp_path, good)
    with pytest.raises(ValueError, match=r"bad\.json.*estimator 'hbao', not of 'gtao'"):
        paramfile.load_params(path, estimator="gtao")
    missing = json.loads(json.dumps(good))
    del missing["ssao"]["strength"]
    with pytest.raises(ValueError, match=r"bad\.json: field 'ssao': missing field 'strength'"):
        paramfile.load_params(_write(tmp_path, missing))
    unknown = json.loads(json.dumps(good))
    unknown["ssao"]["radius_multiplier"] = 1.0
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['radius_multiplier'\]"):
        paramfile.load_params(_write(tmp_path, unknown))
    fo = json.loads(json.dumps(good))
    fo["ssao"]["falloff"]["type"] = "CubicFalloff"
    with pytest.raises(ValueError, match=r"ssao\.falloff\.type' must be one of"):
        paramfile.load_params(_write(tmp_path, fo))
    neg = json.loads(json.dumps(good))
    neg["ssao"]["radius"] = -1.0
    with pytest.raises(ValueError, match=r"field 'ssao'.*radius"):
        paramfile.load_params(_write(tmp_path, neg))
    nonnum = json.loads(json.dumps(good))
    nonnum["ssao"]["strength"] = "strong"
    with pytest.raises(ValueError, match=r"ssao\.strength' must be a number"):
        paramfile.load_params(_write(tmp_path, nonnum))
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(ValueError, match="junk.json is not valid JSON"):
        paramfile.load_params(tmp_path / "junk.json")
    with pytest.raises(ValueError, match="cannot read"):
        paramfile.load_params(tmp_path / "absent.json")
    with pytest.raises(ValueError, match="ssao_params must be a GTAOParams"):
        paramfile.params_to_dict("gtao", ssao.HBAOParams())
    one = json.loads(json.dumps(good))  # a kernel of the centre alone: no denoise radius
    one["ao_kernel"] = [1.0]
    with pytest.raises(ValueError, match="field 'ao_kernel' needs the centre and at least one side weight"):
        paramfile.load_params(_write(tmp_path, one))
    with pytest.raises(ValueError, match="ao_kernel needs the centre and at least one side weight"):
        paramfile.params_to_dict("hbao", ssao.HBAOParams(), ao_kernel=[1.0])


@pytest.mark.parametrize("estimator", ssao.ESTIMATORS)
def test_shipped_fitted_params(estimator):
    got = paramfile.fitted_params(estimator)
    assert got["estimator"] == estimator
    assert type(got["ssao"]) is type(ssao.default_params(estimator))
    assert paramfile.load_params(f"fitted:{estimator}")["estimator"] == estimator


@pytest.mark.parametrize("denoiser", paramfile.DENOISED_FITS)
def test_shipped_denoiser_fits(denoiser):
    got = paramfile.load_params(f"fitted:hemisphere_{denoiser}")  # scripts/fit_blur.py --write
    assert got["estimator"] == "hemisphere" and isinstance(got["ssao"], H)
    if denoiser == "kernel":
        assert got["ao_kernel"].shape == (5,) and got["ao_kernel"][0] == 1.0 and np.all(got["ao_kernel"] > 0)
    else:
        assert isinstance(got["bilateral"], BilateralParams) and float(got["bilateral"].sigma_space) > 0
    with pytest.raises(ValueError, match="fitted_params: name must be one of"):
        paramfile.fitted_path("hemisphere_median")
    with pytest.raises(ValueError, match="fitted_params: no shipped denoiser fit 'crytek_kernel'"):
        paramfile.fitted_params("crytek_kernel")


def test_space_keeps_ranges():
    # random unconstrained vectors, also extreme ones, decode inside every field's range
    rng = np.random.default_rng(0)
    for estimator in ssao.ESTIMATORS:
        sp_ = space.ssao_space(estimator)
        for scale in (1.0, 30.0):
            v = sp_.decode(jnp.asarray(rng.normal(size=len(sp_)) * scale, jnp.float32))
            for f in sp_.fields:
                x = float(v[f.path])
                assert np.isfinite(x) and x >= 0.0, (estimator, f.path, x)
                if f.kind == "sigmoid":
                    assert f.lo <= x <= f.hi * (1 + 1e-6)  # float32 sigmoid saturates to hi
                if f.kind == "below":
                    assert x <= float(v[f.other]) * (1 + 1e-6)
        comp = [f for f in sp_.fields if f.path.endswith("thin_occluder_compensation")]
        assert all(f.lo == 0.0 for f in comp)
    # encode inverts decode away from the bounds
    sp_ = space.ssao_space("hemisphere")
    vals = space.values_of(sp_, {"ssao": TRUTH})
    back = sp_.decode(jnp.asarray(sp_.encode(vals), jnp.float32))
    for k, v in vals.items():
        assert float(back[k]) == pytest.approx(v, rel=1e-5)


# ---------------------------------------------------------------------------------------
# fits (one compiled structure)

STARTS = [
    H(radius=0.7, bias=0.08, falloff=ssao.SmoothstepFalloff(1.0, 3.0), power=1.0),
    H(radius=0.7, bias=0.08, falloff=ssao.SmoothstepFalloff(0.3, 1.6), power=2.5),
    H(radius=0.7, bias=0.08, falloff=ssao.SmoothstepFalloff(1.5, 4.0), power=0.6),
]


def _fit(scene, start, **kw):
    # the hard estimator throughout (anneal 0) and no polish: these recovery cases test the
    # solver itself, as they were before the polish became the default (and stay fast)
    kw = {"options": OPTS, "anneal": (0.0,), "hold": HOLD, "max_steps": 60, "polish": False} | kw
    return fit_ssao([scene], estimator="hemisphere", start=start, **kw)


@pytest.fixture(scope="module")
def recovered(synthetic):
    return [_fit(synthetic, s) for s in STARTS]


@pytest.mark.parametrize("i", range(len(STARTS)))
def test_synthetic_recovery(recovered, i):
    r = recovered[i]
    assert r.success, r.message
    assert r.loss_before > 1e-3
    assert r.loss_after < 1e-4
    np.testing.assert_allclose(_vals(r.params["ssao"]), TRUTH_VALS, rtol=2e-3)
    assert float(r.params["ssao"].radius) == pytest.approx(0.7, rel=1e-6)  # held


def test_result_fields(recovered, synthetic):
    r = recovered[0]
    assert r.estimator == "hemisphere" and r.spec == SPEC
    assert r.fields == space.ssao_space("hemisphere").names
    assert r.result == "successful" and r.message and r.steps == sum(s["steps"] for s in r.stages) > 0
    assert len(r.stages) == 1 and r.stages[0]["softness"] == 0.0
    assert len(r.history) == r.steps and all(h["rmse"] >= 0 and h["step_size"] > 0 for h in r.history)
    assert r.per_scene["sphere_on_plane"]["split"] == "fit"
    assert r.per_scene["sphere_on_plane"]["pixels"] == synthetic.pixels > 0
    assert r.wall_time > 0 and r.nan_pixels == 0
    assert set(r.influence) == set(r.fields)
    assert isinstance(r.params["ssao"], H) and isinstance(r.start["ssao"], H)


@pytest.mark.parametrize("factor", [100.0, 0.01])
def test_radius_far_off(synthetic, factor):
    # only the radius fitted, starting 100x too large / too small: the radius scan, then LM
    start = eqx.tree_at(lambda p: p.radius, TRUTH, np.asarray(0.7 * factor, np.float32))
    hold = ("ssao.bias", "ssao.falloff.start", "ssao.falloff.end", "ssao.power")
    r = _fit(synthetic, start, hold=hold)
    assert r.success, r.message
    assert float(r.params["ssao"].radius) == pytest.approx(0.7, rel=0.1)
    assert r.loss_after < 0.2 * r.loss_before


@pytest.mark.parametrize("scale", [1e-4, 1e4])
def test_residual_scale(synthetic, recovered, scale):
    r = _fit(synthetic, STARTS[0], residual_scale=scale)
    assert r.success, r.message
    np.testing.assert_allclose(_vals(r.params["ssao"]), _vals(recovered[0].params["ssao"]), rtol=1e-4)


def test_nan_ground_truth_masked(synthetic):
    gt = np.asarray(synthetic.frame.gt).copy()
    hit = np.argwhere(np.asarray(synthetic.valid))
    bad = hit[:: max(1, len(hit) // 20)][:20]
    gt[bad[:, 0], bad[:, 1]] = np.nan
    scene = with_ground_truth(synthetic, gt, border=2)
    assert scene.nan_pixels == 20
    r = _fit(scene, STARTS[0])
    assert r.nan_pixels == 20 and r.per_scene["sphere_on_plane"]["nan_pixels"] == 20
    assert r.success and np.all(np.isfinite(_vals(r.params["ssao"])))
    np.testing.assert_allclose(_vals(r.params["ssao"]), TRUTH_VALS, rtol=2e-3)


def test_all_ones_nothing_to_fit(synthetic):
    scene = with_ground_truth(synthetic, np.ones_like(np.asarray(synthetic.frame.gt)))
    r = _fit(scene, STARTS[0])
    assert r.result == "nothing_to_fit" and not r.success and "nothing to fit" in r.message
    np.testing.assert_array_equal(_vals(r.params["ssao"]), _vals(STARTS[0]))


def test_influence_all_but_one(real, ren):
    # falloff ramp far beyond every occluder (w = 1) and the hard estimator: radius (pixel-snapped
    # samples, bias x radius in a hard test), bias and the ramp have no gradient; only the power
    far = H(radius=0.7, bias=0.08, falloff=ssao.SmoothstepFalloff(50.0, 60.0), power=1.0)
    truth = eqx.tree_at(lambda p: p.power, far, np.asarray(2.0, np.float32))
    scene = with_ground_truth(real[0], np.asarray(ren(real[0].frame, {"ssao": truth})), border=2)
    r = fit_ssao(
        [scene],
        estimator="hemisphere",
        start=far,
        options=OPTS,
        anneal=(0.0,),
        max_steps=60,
        radius_scan=False,
        polish=False,
    )
    assert set(r.frozen) == {"ssao.radius", "ssao.bias", "ssao.falloff.start", "ssao.falloff.end"}
    assert r.influence["ssao.power"] == 1.0
    assert r.success, r.message
    assert float(r.params["ssao"].power) == pytest.approx(2.0, rel=1e-3)
    for k in ("radius", "bias"):
        assert float(getattr(r.params["ssao"], k)) == float(getattr(far, k))  # frozen: unmoved


def test_real_fit_lowers_holdout(real):
    # ray-traced truth, the default (one stage at softness 0.03, then the hard polish), held-out
    # corner never fitted; the polish only ever lowers the hard loss of the solve's end
    lines = []
    kw = {"holdout": [real[1]], "options": OPTS, "max_steps": 60, "progress": lines.append}
    r = fit_ssao([real[0]], estimator="hemisphere", **kw)
    assert np.isfinite(r.loss_after) and r.loss_after < r.loss_before
    assert [s["softness"] for s in r.stages] == [0.03]
    assert any("hard 1-D polish" in x for x in lines)
    assert r.loss_after <= r.stages[0]["rmse_hard"] * (1 + 1e-9)
    h = r.per_scene["corner"]
    assert h["split"] == "holdout" and h["after"] < h["before"]
    p = r.params["ssao"]
    assert float(p.falloff.start) < float(p.falloff.end) and float(p.power) > 0 and 0 <= float(p.bias) <= 0.5


def test_grid_equals_brute_force(synthetic, ren):
    sp_ = space.ssao_space("hemisphere", TRUTH)
    axes = {"ssao.falloff.end": [2.0, 3.0], "ssao.power": [1.0, 1.5]}
    g = grid_search([synthetic], spec=SPEC, space=sp_, base={"ssao": TRUTH}, axes=axes)
    assert g.evaluations == 4 and g.combos.shape == (4, 2)
    valid = np.asarray(synthetic.valid)
    gt = np.asarray(synthetic.frame.gt)
    brute = []
    for end, power in g.combos:
        p = H(radius=0.7, bias=0.08, falloff=ssao.SmoothstepFalloff(0.8, float(end)), power=float(power))
        ao = np.asarray(ren(synthetic.frame, {"ssao": p}), np.float64)
        brute.append(math.sqrt(np.mean(np.square(ao - gt)[valid])))  # numpy RMSE over the fitted pixels
    np.testing.assert_allclose(g.losses, brute, rtol=1e-4, atol=1e-7)
    assert g.loss == pytest.approx(min(brute), rel=1e-5)
    assert int(np.argmin(g.losses)) == int(np.argmin(brute))


def _to64(scene):
    def cast(x):
        return jnp.asarray(x, jnp.float64) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x

    fr = jax.tree_util.tree_map(cast, scene.frame)
    assert isinstance(fr, FitFrame)
    return type(scene)(scene.name, fr, scene.stderr, scene.valid, scene.nan_pixels)


def test_float32_float64_agree(synthetic, recovered, x64):
    # the same problem (float32 truth and frame cast to float64) fitted in float64: fitted
    # values agree with the float32 fit to 1e-3 relative (the float32 fit's own accuracy)
    scene = _to64(synthetic)
    start = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), STARTS[0])
    r = _fit(scene, start)
    assert r.success, r.message
    assert np.asarray(r.params["ssao"].power).dtype == np.float64
    np.testing.assert_allclose(_vals(r.params["ssao"]), _vals(recovered[0].params["ssao"]), rtol=1e-3)
    np.testing.assert_allclose(_vals(r.params["ssao"]), TRUTH_VALS, rtol=1e-3)


# ---------------------------------------------------------------------------------------
# command


def test_scenes_of_another_aspect_render_at_the_fit_size():
    # a 4:3 camera at the fit's square size: the vertical field of view kept (jaxfx demo's rule)
    from jaxfx.scene import load_scene, scene_from_dict, scene_to_dict

    d = scene_to_dict(load_scene("corner"))
    d["camera"].update(width=40, height=30)
    fs = prepare_scene(scene_from_dict(d), size=(32, 32), gt_samples=4)
    assert fs.frame.depth.shape == (32, 32) and fs.frame.camera.shape == (32, 32)
    assert float(fs.frame.camera.tan_half_fov) == pytest.approx(float(load_scene("corner").camera.tan_half_fov))


def test_fit_command_arguments(capsys, tmp_path):
    parser = argparse.ArgumentParser(prog="jaxfx")
    add_fit_parser(parser.add_subparsers())
    args = parser.parse_args(["fit", "--estimator", "gtao", "--size", "64x48", "--out", str(tmp_path)])
    assert args.func is cmd_fit and args.scenes == ["sphere_on_plane", "cornell_box", "stress", "random:0-23"]
    assert args.holdout == ["corner", "textured"] and args.max_steps == 30
    bad = parser.parse_args(["fit", "--estimator", "nope", "--out", str(tmp_path)])
    assert cmd_fit(bad) == 2 and "--estimator must be one of" in capsys.readouterr().err
    bad = parser.parse_args(["fit", "--estimator", "sao", "--size", "big", "--out", str(tmp_path)])
    assert cmd_fit(bad) == 2 and "--size must be WxH" in capsys.readouterr().err
    assert args.anneal is None and args.polish
    assert not parser.parse_args(["fit", "--estimator", "sao", "--no-polish", "--out", "x"]).polish
    bad = parser.parse_args(["fit", "--estimator", "sao", "--anneal", "0.03", "-1", "--out", str(tmp_path)])
    assert cmd_fit(bad) == 2 and "--anneal must be softness values >= 0" in capsys.readouterr().err
    for opt in ("slices=3", "samples=0", "samples"):
        bad = parser.parse_args(["fit", "--estimator", "sao", "--options", opt, "--out", str(tmp_path)])
        assert cmd_fit(bad) == 2 and "--options must be KEY=N with KEY one of ['samples']" in capsys.readouterr().err


def test_reported_rmse_is_the_pipelines(synthetic, recovered):
    # the fit renders through jaxfx.pipeline.render_frame: its reported RMSE of the fitted params
    # is the numpy RMSE (fitted pixels) of the demo's hard pipeline program called here by hand
    from jaxfx.pipeline import Frame, PipelineConfig, default_params, render_frame

    r = recovered[0]
    fr = synthetic.frame
    config = PipelineConfig(estimator="hemisphere", ssao_options=SPEC.options, denoise="none", outputs=("ao",))
    frame = Frame(fr.depth, fr.normal, camera=fr.camera)
    run = jax.jit(render_frame, static_argnums=1)
    valid = np.asarray(synthetic.valid)
    for key, p in (("before", STARTS[0]), ("after", r.params["ssao"])):
        params = eqx.tree_at(lambda q: q.ssao, default_params(config), paramfile.to_world(p, fr.reach))
        ao = np.asarray(run(frame, config, params)["ao"], np.float64)
        want = math.sqrt(np.mean(np.square(ao - np.asarray(fr.gt, np.float64))[valid]))
        assert r.per_scene["sphere_on_plane"][key] == pytest.approx(want, rel=1e-4, abs=1e-7)


# ---------------------------------------------------------------------------------------
# denoiser and joint fits (one structure each: hemisphere 4 samples, 5 taps, 32x32)

NOISY = space.default_reach_params("hemisphere")  # the published defaults: 4 samples leave tile noise


@pytest.fixture(scope="module")
def kernel_fit(real):
    return fit_denoiser([real[0]], estimator="hemisphere", ssao_params=NOISY, radius=2, options=OPTS, holdout=[real[1]])


def test_fit_denoiser_kernel(kernel_fit, real, ren):
    r = kernel_fit
    assert r.fields == ("ao_kernel.1", "ao_kernel.2") and r.frozen == ()
    assert r.result in ("successful", "nonlinear_max_steps_reached") and r.steps == len(r.history) > 0
    assert r.spec.denoise == "kernel" and r.spec.denoise_radius == 2
    np.testing.assert_allclose(r.start["ao_kernel"], np.exp(-0.5 * (np.arange(3) / 1.5) ** 2), rtol=1e-6)
    k = np.asarray(r.params["ao_kernel"], np.float64)
    assert k.shape == (3,) and k[0] == 1.0 and np.all(k > 0)  # centre held at 1 (only ratios matter)
    assert r.loss_after < r.loss_before
    h = r.per_scene["corner"]
    assert h["split"] == "holdout" and h["after"] < h["before"]  # better than its Gaussian start, held out
    # the held-out RMSE again, from scipy: the fitted kernel (mirrored, normalised) over the raw
    # SSAO of the hard pipeline, reflect borders, sky 1, RMSE over the fitted pixels
    fr = real[1].frame
    raw = np.asarray(ren(fr, {"ssao": NOISY}), np.float64)
    full = np.concatenate([k[:0:-1], k])
    full /= full.sum()
    ao = scipy.ndimage.correlate1d(scipy.ndimage.correlate1d(raw, full, axis=1, mode="reflect"), full, axis=0)
    ao = np.where(np.isfinite(np.asarray(fr.depth)), ao, 1.0)
    valid = np.asarray(real[1].valid)
    want = math.sqrt(np.mean(np.square(ao - np.asarray(fr.gt, np.float64))[valid]))
    assert h["after"] == pytest.approx(want, rel=1e-4)


def test_fit_joint(real):
    # estimator and a 3-tap kernel together, scored on the denoised AO, default anneal
    r = fit_joint([real[0]], estimator="hemisphere", denoiser="kernel", radius=1, options=OPTS, holdout=[real[1]])
    assert r.fields == space.ssao_space("hemisphere").names + ("ao_kernel.1",)
    assert len(r.stages) == 3 and r.spec.denoise == "kernel" and r.spec.denoise_radius == 1
    assert isinstance(r.params["ssao"], H) and r.params["ao_kernel"].shape == (2,)
    assert r.loss_after < r.loss_before and r.per_scene["corner"]["after"] < r.per_scene["corner"]["before"]
    p = r.params["ssao"]
    assert float(p.falloff.start) < float(p.falloff.end) and 0 <= float(p.bias) <= 0.5 and float(p.power) > 0


def test_bilateral_denoiser_space():
    # the bilateral's fitted fields and start (the fit itself: scripts/fit_blur.py, too slow here)
    from jaxfx.fit import denoiser

    sp_, base = denoiser.denoiser_space("bilateral", 4, BilateralParams(2.0, 0.1, 4.0))
    assert sp_.names == ("bilateral.sigma_space", "bilateral.depth_sigma", "bilateral.normal_power")
    assert all(f.kind == "log" for f in sp_.fields)
    b = base["bilateral"]
    assert (float(b.sigma_space), float(b.depth_sigma), float(b.normal_power)) == (2.0, np.float32(0.1), 4.0)
    got = sp_.decode(jnp.asarray(sp_.encode(space.values_of(sp_, base)), jnp.float32))
    assert float(got["bilateral.depth_sigma"]) == pytest.approx(0.1, rel=1e-6)


def test_denoiser_fit_errors(real):
    fr = [real[0]]
    kw = {"estimator": "hemisphere", "ssao_params": NOISY}
    with pytest.raises(ValueError, match="fit_denoiser: denoiser must be 'kernel' or 'bilateral', got 'median'"):
        fit_denoiser(fr, denoiser="median", **kw)
    with pytest.raises(ValueError, match="fit_denoiser: start must be 3 positive half-kernel weights"):
        fit_denoiser(fr, radius=2, start=[1.0, 0.5], **kw)
    with pytest.raises(TypeError, match="fit_denoiser: start must be a BilateralParams, got dict"):
        fit_denoiser(fr, denoiser="bilateral", start={"sigma_space": 2.0}, **kw)
    with pytest.raises(TypeError, match="fit_denoiser: scenes must be FitScene s"):
        fit_denoiser([real[0].frame], **kw)
    with pytest.raises(ValueError, match="fit_denoiser: scenes must hold at least one FitScene"):
        fit_denoiser([], **kw)
    with pytest.raises(ValueError, match="fit_denoiser: estimator must be one of"):
        fit_denoiser(fr, estimator="ssdo", ssao_params=NOISY)
    with pytest.raises(ValueError, match="fit_joint: denoiser must be 'kernel' or 'bilateral', got 'none'"):
        fit_joint(fr, estimator="hemisphere", denoiser="none")


def test_fit_command_writes_its_files(tmp_path, capsys, real):
    # end to end at the size, samples and options of the ``real`` scenes and test_real_fit (their
    # traced and compiled programs shared)
    import dataclasses
    import json

    from jaxfx.cli import main

    out = tmp_path / "fit"
    args = ["fit", "--estimator", "hemisphere", "--scenes", "sphere_on_plane", "--holdout", "corner"]
    args += ["--size", "32x32", "--gt-samples", "32", "--max-steps", "60", "--options", "samples=4"]
    code = main([*args, "--out", str(out)])
    printed = capsys.readouterr().out
    # 0 for a successful solve, 1 for another result code; the command says which
    assert "jaxfx fit: 1 fit + 1 held-out scenes at 32x32" in printed
    assert code == (0 if "jaxfx fit: successful:" in printed else 1)
    assert "stage 1/1 softness 0.03 step   1" in printed  # a progress line per step
    p = paramfile.load_params(out / "params.json")
    assert p["estimator"] == "hemisphere" and isinstance(p["ssao"], H)
    per = json.loads((out / "params.json").read_text())["fit"]["per_scene"]
    assert {k: v["split"] for k, v in per.items()} == {"sphere_on_plane": "fit", "corner": "holdout"}
    for stem in ("sphere_on_plane", "corner"):
        for tag in ("gt", "before", "after", "error"):
            assert (out / f"{stem}_{tag}.png").stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "| sphere_on_plane | fit |" in report and "| corner | holdout |" in report
    # a procedural scene's name is made safe for its file names
    assert dataclasses.replace(real[0], name="random:12").stem == "random_12"


def test_fit_script_merges_a_partial_run_into_the_shipped_tables():
    # scripts/fit_ssao.py --write with some estimators keeps the others' rows and per-scene columns
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "scripts" / "fit_ssao.py"
    spec = importlib.util.spec_from_file_location("fit_ssao_script", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    old = (
        "| estimator | fit | x |\n|---|---|---|\n| crytek | 1 | a |\n| sao | 2 | b |\n\n"
        "| scene | split | crytek | sao |\n|---|---|---|---|\n| s1 | fit | c1 | o1 |\n| s2 | held out | c2 | o2 |\n"
    )
    new = (
        "| estimator | fit | x |\n|---|---|---|\n| sao | 9 | z |\n\n"
        "| scene | split | sao |\n|---|---|---|\n| s1 | fit | n1 |\n| s2 | held out | n2 |\n"
    )
    assert script._merge_rows(new, old, ["sao"]) == (
        "| estimator | fit | x |\n|---|---|---|\n| crytek | 1 | a |\n| sao | 9 | z |\n\n"
        "| scene | split | crytek | sao |\n|---|---|---|---|\n| s1 | fit | c1 | n1 |\n| s2 | held out | c2 | n2 |\n"
    )


def test_default_reach_is_the_documented_rule():
    # the reach D both the fit and the report scale fitted params by, against hand-computed values
    assert paramfile.default_reach(np.array([[1.0, 10.0], [2.0, 3.0]])) == pytest.approx(0.15 * 2.5)
    assert paramfile.default_reach(np.array([4.0, 1.0, 2.0], np.float32)) == pytest.approx(0.3)
    assert paramfile.default_reach(np.array([1.0, 2.0]), 0.7) == 0.7
    assert paramfile.default_reach(np.zeros((0,))) == 1.0
