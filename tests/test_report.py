"""jaxfx.report: the sweep's rows against direct pipeline evaluations, the Pareto marking
against a brute-force check, and the files the report writes (at a tiny size)."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import equinox as eqx
import jax
import numpy as np
import pytest

from jaxfx import pipeline
from jaxfx import report as R
from jaxfx.camera import camera_from_dict
from jaxfx.effects import paramfile, ssao
from jaxfx.scene import ambient_occlusion, builtin_scene, gbuffer, scene_from_dict, scene_to_dict

SIZE = 16
TRUTH_SPP = 4  # = the curve's smallest count: one compiled tracer for the whole test
POINTS = (R.SweepPoint("hemisphere", 4, False, "none", "fitted"), R.SweepPoint("gtao", 4, True, "bilateral"))


@pytest.fixture(scope="module")
def rep():
    return R.run_report(
        ["sphere_on_plane"],
        points=POINTS,
        size=SIZE,
        time_shape=(SIZE, SIZE),
        truth_samples=TRUTH_SPP,
        rounds=1,
        truth_spp=(4, 8),
        progress=False,
    )


def _frame_and_truth():
    scene = builtin_scene("sphere_on_plane")
    d = scene_to_dict(scene)
    d["camera"]["width"] = d["camera"]["height"] = SIZE
    scene = scene_from_dict({**d, "camera": camera_from_dict(d["camera"])})
    gb = gbuffer(scene)
    assert scene.ao.max_distance is None  # so the reach is the fit's fallback, 0.15 x the median hit depth
    d = np.asarray(gb.depth, np.float64)
    d_reach = 0.15 * float(np.median(d[np.isfinite(d) & (d > 0)]))
    truth, _ = ambient_occlusion(jax.random.key(scene.ao.seed), scene, gb, samples=TRUTH_SPP, max_distance=d_reach)
    return pipeline.frame_from_gbuffer(gb, scene.camera), np.asarray(truth, np.float64), d_reach


def test_rows_equal_direct_pipeline_evaluations(rep):
    frame, truth, d_reach = _frame_and_truth()
    m = np.asarray(frame.mask)
    assert len(rep.rows) == len(POINTS)
    for point, row in zip(POINTS, rep.rows, strict=True):
        assert row["label"] == point.label and row["scene"] == "sphere_on_plane"
        assert row["reach"] == pytest.approx(d_reach, rel=1e-6)  # errors against the truth bounded at D
        config = pipeline.PipelineConfig(
            estimator=point.estimator,
            ssao_options=R.ssao_options(point.estimator, point.samples),
            half_resolution=point.half_resolution,
            denoise=point.denoise,
            outputs=("ao",),
        )
        params = pipeline.default_params(config)
        if point.params == "fitted":  # the shipped fit, radius scaled by the reach (0.15 x median hit depth)
            ssao_params = paramfile.fitted_params(point.estimator)["ssao"]
        else:  # the published defaults with an effective radius of the reach (gtao's final power 1)
            ssao_params = ssao.default_params(point.estimator)
            mult = float(getattr(ssao_params, "radius_multiplier", 1.0))
            ssao_params = eqx.tree_at(lambda p: p.radius, ssao_params, np.float32(1.0 / mult))
            if point.estimator == "gtao":
                ssao_params = eqx.tree_at(lambda p: p.final_power, ssao_params, np.float32(1.0))
        params = eqx.tree_at(lambda p: p.ssao, params, paramfile.to_world(ssao_params, d_reach))
        ao = jax.jit(pipeline.render_frame, static_argnums=1)(frame, config, params)["ao"]
        d = np.asarray(ao, np.float64)[m] - truth[m]
        # errors written from their definitions over the hit pixels (numpy, float64)
        np.testing.assert_allclose(row["rmse"], np.sqrt(np.mean(d * d)), rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(row["mae"], np.mean(np.abs(d)), rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(row["bias"], np.mean(d), rtol=1e-5, atol=1e-7)
        assert row["ms"] > 0 and row["compile_s"] > 0


def _brute_front(c, e):
    out = []
    for i in range(len(c)):
        if not (np.isfinite(c[i]) and np.isfinite(e[i])):
            out.append(False)
            continue
        dominated = any(
            np.isfinite(c[j]) and np.isfinite(e[j]) and c[j] <= c[i] and e[j] <= e[i] and (c[j] < c[i] or e[j] < e[i])
            for j in range(len(c))
        )
        out.append(not dominated)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_pareto_mask_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = 40
    c = rng.integers(0, 8, n).astype(float)  # small integer ranges: many ties in cost and error
    e = rng.integers(0, 8, n).astype(float)
    if seed % 2:
        c[rng.integers(0, n, 3)] = np.nan
        e[rng.integers(0, n, 2)] = np.inf
    assert R.pareto_mask(c, e) == _brute_front(c, e)


def test_pareto_mask_rejects_mismatched_lengths():
    with pytest.raises(ValueError, match="pareto_mask: cost and error"):
        R.pareto_mask([1.0, 2.0], [1.0])


def test_summary_pareto_marks_follow_the_front(rep):
    cost = [s["ms"] for s in rep.summary]
    err = [s["rmse"] for s in rep.summary]
    assert [s["pareto"] for s in rep.summary] == _brute_front(cost, err)
    assert any(s["pareto"] for s in rep.summary)


def test_writes_every_file(rep, tmp_path):
    written = R.write_report(rep, tmp_path / "out")
    for name in ("report.csv", "report.json", "report.md", "pareto.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0, name
    assert written["pareto.png"] == tmp_path / "out" / "pareto.png"
    with open(tmp_path / "out" / "report.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["label"] for r in rows] == [p.label for p in POINTS]
    assert [float(r["reach"]) for r in rows] == pytest.approx([r["reach"] for r in rep.rows])
    doc = json.loads((tmp_path / "out" / "report.json").read_text())
    assert {"cpu_model", "cores", "jax", "jaxlib", "allocator", "xla_flags", "avx512"} <= set(doc["meta"]["machine"])
    assert len(doc["meta"]["load_average"]["start"]) == len(doc["meta"]["load_average"]["end"]) == 3
    assert doc["meta"]["batch_size"] == 1 and "smaller than the report's 960x540" in doc["meta"]["time_note"]
    assert [c["spp"] for c in doc["truth_curve"]] == [4, 8] and doc["truth_curve"][0]["reference_spp"] == 32
    md = (tmp_path / "out" / "report.md").read_text()
    assert "bounded at each scene's reach D" in md
    front = [s["label"] for s in rep.summary if s["pareto"]]
    assert md.count("| * |") == len(front)
    assert "Fitted denoiser: a shipped denoiser fit" not in md  # POINTS use no fitted denoiser
    assert (tmp_path / "out" / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_without_matplotlib_the_png_is_skipped_and_said(rep, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib raises ImportError
    written = R.write_report(rep, tmp_path)
    assert written["pareto.png"] is None and not (tmp_path / "pareto.png").exists()
    assert "pareto.png skipped: matplotlib is not installed" in (tmp_path / "report.md").read_text()


def test_ssao_options_and_sweep():
    # factorisations of the sample count: hbao directions x steps, gtao 2 sides x slices x steps
    assert R.ssao_options("hemisphere", 16) == (("samples", 16),)
    assert R.ssao_options("hbao", 16) == (("directions", 4), ("steps", 4))
    assert R.ssao_options("gtao", 16) == (("slices", 2), ("steps", 4))
    assert R.ssao_options("gtao", 64) == (("slices", 4), ("steps", 8))
    with pytest.raises(ValueError, match="ssao_options: estimator"):
        R.ssao_options("nope", 4)
    full = R.sweep(fitted=False)
    assert {p.denoise for p in full} == {"none", "gaussian", "bilateral", "bilateral_2d"}
    assert {p.samples for p in full} == {4, 8, 16, 32, 64} and {p.half_resolution for p in full} == {False, True}
    labels = [p.label for p in full]
    assert len(labels) == len(set(labels))


def test_cli_parser():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers()
    R.add_report_parser(sub)
    args = ap.parse_args(["report", "--quick", "--scenes", "corner", "--out", "x"])
    assert args.func is R.cmd_report and args.quick and args.scenes == ["corner"] and args.out == "x"
    assert args.rounds is None and ap.parse_args(["report", "--rounds", "5"]).rounds == 5


def test_cli_bad_arguments_are_one_line_and_exit_2(tmp_path, capsys):
    from jaxfx.cli import main

    for argv, msg in (
        (["--rounds", "0"], "--rounds must be >= 1"),
        (["--scenes", "random:5-2"], "random:A-B with A <= B"),
        (["--scenes", "no_such_scene"], "neither a scene file nor a built-in"),
    ):
        assert main(["report", *argv, "--out", str(tmp_path / "r")]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_fitted_denoiser_from_a_params_file(monkeypatch):
    # a fitted file carrying ao_kernel: the "fitted" denoiser is the pipeline's "kernel" denoiser of
    # radius len(ao_kernel) - 1, and the sweep offers it only for that estimator
    shipped = paramfile.fitted_params("hemisphere")
    with_kernel = {**shipped, "ao_kernel": np.array([1.0, 0.5])}
    monkeypatch.setattr(paramfile, "fitted_params", lambda e: with_kernel if e == "hemisphere" else shipped)
    assert R.fitted_denoiser("hemisphere") == ("kernel", 1)
    cfg = R.SweepPoint("hemisphere", 4, False, "fitted").config()
    assert (cfg.denoise, cfg.denoise_radius) == ("kernel", 1)
    pts = R.sweep(quick=True, estimators=("hemisphere", "sao"), denoisers=("none", "fitted"))
    assert {p.estimator for p in pts if p.denoise == "fitted"} == {"hemisphere"}


def test_fitted_denoiser_is_the_shipped_denoiser_fit():
    # hemisphere's SSAO fit carries no denoiser; its shipped denoiser fit fitted:hemisphere_kernel
    # (scripts/fit_blur.py, 4 samples, 9 taps) is what the "fitted" denoiser applies
    kernel = paramfile.fitted_params("hemisphere_kernel")
    assert R.fitted_denoiser("hemisphere") == ("kernel", len(kernel["ao_kernel"]) - 1)
    assert R.fitted_denoiser_source("hemisphere") == "fitted:hemisphere_kernel"
    assert R.fitted_denoiser("sao") is None and R.fitted_denoiser_source("sao") is None
    pts = R.sweep(estimators=("hemisphere", "sao"), samples=(4, 16))
    labels = {p.label for p in pts}
    want = {"hemisphere-4-full-fitted-default", "hemisphere-16-full-fitted-fitted", "hemisphere-4-full-fitted-fitted"}
    assert want <= labels
    assert not any(p.estimator == "sao" and p.denoise == "fitted" for p in pts)
    point = R.SweepPoint("hemisphere", 4, False, "fitted", "fitted")
    cfg = point.config()
    assert (cfg.denoise, cfg.denoise_radius) == ("kernel", len(kernel["ao_kernel"]) - 1)
    frame, _, d_reach = _frame_and_truth()
    params = R.point_params(point, cfg, frame, None)
    np.testing.assert_array_equal(np.asarray(params.ao_kernel), np.asarray(kernel["ao_kernel"], np.float32))
    # the SSAO params are the estimator's shipped fit (the one the kernel was fitted on), at the reach
    want = paramfile.to_world(paramfile.fitted_params("hemisphere")["ssao"], d_reach)
    for got, ref in zip(jax.tree.leaves(params.ssao), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(ref))


def test_default_rows_are_the_published_defaults_at_the_scene_reach():
    # the default rows compare like for like with the fitted ones and the ground truth: an
    # effective radius of the reach D (gtao's final power 1, the ground truth's quantity), so a
    # scene's scale does not decide them (at 0.5 world units the Cornell box read 1 everywhere)
    frame, _, d_reach = _frame_and_truth()
    for est in ("hemisphere", "gtao"):
        point = R.SweepPoint(est, 4, False, "none", "default")
        p = R.point_params(point, point.config(), frame, None).ssao
        mult = float(getattr(p, "radius_multiplier", 1.0))
        np.testing.assert_allclose(float(p.radius) * mult, d_reach, rtol=1e-6)
        if est == "gtao":
            assert float(p.final_power) == 1.0


def test_readme_section_is_what_update_readme_writes():
    # the README's "Performance and accuracy" section is generated from the committed raw results
    # (docs/bench/*.json, docs/bench/report/report.json, jaxfx/data/fitted/*.json): rerun
    # `python scripts/update_readme.py` after changing any of them
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
    import update_readme

    assert update_readme.current() == update_readme.render()


def test_bench_merge_keeps_runs_and_a_later_section_replaces_the_earlier_one(tmp_path, monkeypatch):
    # hand-made --json results: a merge of two runs (a, b), then a rerun of section b alone
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent.parent / "scripts"))
    import bench

    def run(sections, date, bw, rows):
        return dict(
            date=date,
            quick=False,
            repeats=3,
            machine={"cpu": "x"},
            bandwidth_gbs=bw,
            sections=sections,
            rows=[{"section": s, "name": n} for s, n in rows],
        )

    paths = []
    for i, doc in enumerate(
        [run(["a"], "d1", 10.0, [("a", "a1")]), run(["b"], "d2", 20.0, [("b", "b1"), ("b", "b2")])]
    ):
        paths.append(tmp_path / f"{i}.json")
        paths[-1].write_text(json.dumps(doc))
    first = tmp_path / "merged.json"
    first.write_text(json.dumps(bench.merge_results(paths)))
    rerun = tmp_path / "rerun.json"
    rerun.write_text(json.dumps(run(["b"], "d3", 30.0, [("b", "b3")])))
    out = bench.merge_results([first, rerun])
    assert [r["name"] for r in out["rows"]] == ["a1", "b3"]
    assert [(r["sections"], r["date"]) for r in out["runs"]] == [(["a"], "d1"), (["b"], "d3")]
    assert out["sections"] == ["a", "b"] and out["date"] == "d1 .. d3"


def test_bench_scene_curve_reads_rays_per_second_from_the_scene_rows(tmp_path, monkeypatch):
    # the docs' ray tracing curve (scripts/bench.py --render-docs): rays / (median time) per row
    # name against the group's triangle count; other groups are not plotted
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent.parent / "scripts"))
    import bench

    rows = [
        {"group": "scene occlusion 2028 tris 65536 rays", "name": "bvh", "median_ms": 16.384},
        {"group": "scene occlusion 972 tris 65536 rays", "name": "bvh", "median_ms": 32.768},
        {"group": "scene occlusion 972 tris 65536 rays", "name": "embree", "median_ms": 8.192},
        {"group": "scene AO scaling spheres 256x256 64spp", "name": "bvh", "median_ms": 1.0},
    ]
    got = bench.scene_series({"rows": rows})
    assert got == {"bvh": [(972, 2.0), (2028, 4.0)], "embree": [(972, 8.0)]}
    png = bench.scene_plot({"rows": rows, "date": "d"}, tmp_path / "curve.png")
    assert png is not None and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert bench.scene_plot({"rows": rows[3:]}, tmp_path / "none.png") is None


def test_load_note_tells_an_idle_run_from_a_shared_one():
    idle = {"start": [1.3, 1.0, 0.9], "end": [2.0, 1.5, 1.0]}  # a 2-core run's own two threads
    shared = {"start": [12.6, 11.0, 9.0], "end": [10.2, 10.0, 9.5]}
    want = "load average 1.3 at the start, 2.0 at the end: the run's own threads on otherwise idle cores"
    assert R.load_note(idle, 2) == want
    assert R.load_note(shared, 2).endswith("a shared machine, so the times are ratios between configurations")
    assert R.load_note(None, 2) == ""


def test_machine_line_names_the_cpu_generation_where_known():
    m = {"cpu_model": "AMD EPYC", "cores": 2, "jax": "0", "jaxlib": "0", "backend": "cpu", "allocator": "tcmalloc"}
    m["xla_flags"] = ""
    assert R.machine_line(m).startswith("AMD EPYC, 2 logical cores (2 usable), AVX-512 no (flags: none found)")
    with_id = R.machine_line({**m, "cpu_id": "AuthenticAMD family 26 model 2", "avx512": True})
    assert with_id.startswith("AMD EPYC (AuthenticAMD family 26 model 2), 2 logical cores") and "AVX-512 yes" in with_id
    # this machine's record against /proc/cpuinfo read here
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            fields = dict(line.split(":", 1) for line in fh.read().split("\n\n")[0].splitlines() if ":" in line)
    except OSError:
        fields = {}
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    cpu_id = R.machine_info()["cpu_id"]
    if "cpu family" in fields:
        assert f"family {fields['cpu family']}" in cpu_id and cpu_id.startswith(fields.get("vendor_id", ""))
    else:
        assert cpu_id == ""


def test_chunked_sweep_gives_the_same_rows(monkeypatch):
    # PROGRAM_CHUNK bounds the compiled programs alive at once (each holds ~160 memory mappings,
    # Linux allows 65,530): one configuration per chunk, its programs released after it, gives
    # the rows of direct evaluations, in the sweep's order
    from jaxfx.report import command

    monkeypatch.setattr(command, "PROGRAM_CHUNK", 1)
    pts = (R.SweepPoint("crytek", 4, False, "none"), R.SweepPoint("crytek", 4, False, "gaussian"))
    frame, truth, d_reach = _frame_and_truth()
    want = [R.evaluate_point(p, frame, truth, max_distance=None) for p in pts]
    got = R.run_report(
        ["sphere_on_plane"], points=pts, size=SIZE, time_shape=(SIZE, SIZE), truth_samples=TRUTH_SPP,
        rounds=1, truth_spp=(4,), progress=False,
    )  # fmt: skip
    assert [r["label"] for r in got.rows] == [p.label for p in pts]
    for row, w in zip(got.rows, want, strict=True):
        assert (row["rmse"], row["mae"], row["bias"]) == (w["rmse"], w["mae"], w["bias"])
        assert row["ms"] > 0
