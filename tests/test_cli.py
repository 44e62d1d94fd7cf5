"""The jaxfx command: --version, --help, and `jaxfx render` writing the G-buffer and AO files
with the documented names, shapes and conventions."""

import json

import numpy as np
import pytest

import jaxfx
from jaxfx.cli import main
from jaxfx.io import read_image, read_npz

SCENE = {
    "camera": {"eye": [0, -3, 2], "target": [0, 0, 0.4], "fov_y_deg": 50, "width": 20, "height": 14, "far": 6.0},
    "primitives": [
        {"type": "plane", "point": [0, 0, 0], "normal": [0, 0, 1]},
        {"type": "sphere", "center": [0, 0, 0.6], "radius": 0.6},
    ],
    "ao": {"samples": 8, "max_distance": None, "seed": 2},
}


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and jaxfx.__version__ in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["render", "--help"])
    out = capsys.readouterr().out
    assert "--samples" in out and "--max-distance" in out and "--seed" in out
    assert main([]) == 2


def test_render_writes_documented_outputs(tmp_path, capsys):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(SCENE))
    out = tmp_path / "out"
    assert main(["render", str(path), "--out", str(out), "--samples", "16", "--seed", "3"]) == 0
    text = capsys.readouterr().out
    assert "Mray/s" in text and "AO rays" in text and "primary rays" in text
    npz = read_npz(out / "gbuffer.npz")
    expected = {
        "depth": (14, 20),
        "normal": (14, 20, 3),
        "world_normal": (14, 20, 3),
        "position": (14, 20, 3),
        "uv": (14, 20, 2),
        "prim_id": (14, 20),
        "mask": (14, 20),
        "ao": (14, 20),
        "ao_stderr": (14, 20),
    }
    assert {k: v.shape for k, v in npz.items()} == expected
    assert npz["prim_id"].dtype == np.int32 and npz["mask"].dtype == np.bool_
    sky = ~npz["mask"]
    assert sky.any() and np.all(np.isinf(npz["depth"][sky])) and np.all(npz["prim_id"][sky] == -1)
    assert np.all(npz["ao"][sky] == 1) and np.all(npz["ao_stderr"][sky] == 0)
    hit = npz["mask"]
    np.testing.assert_allclose(npz["ao_stderr"][hit], np.sqrt(npz["ao"][hit] * (1 - npz["ao"][hit]) / 16), rtol=1e-5)
    for name in ("ao.png", "depth.png", "normal.png"):
        img = read_image(out / name)
        assert img.shape[:2] == (14, 20)
    np.testing.assert_allclose(read_image(out / "ao.png"), np.round(npz["ao"] * 255) / 255, atol=1e-6)
    # same seed, same image
    out2 = tmp_path / "out2"
    assert main(["render", str(path), "--out", str(out2), "--samples", "16", "--seed", "3", "--quiet"]) == 0
    np.testing.assert_array_equal(read_npz(out2 / "gbuffer.npz")["ao"], npz["ao"])


def test_render_builtin_by_name_with_size_override(tmp_path, capsys):
    assert (
        main(
            [
                "render",
                "sphere_on_plane",
                "--out",
                str(tmp_path),
                "--samples",
                "4",
                "--width",
                "12",
                "--height",
                "10",
                "--max-distance",
                "1.5",
                "--quiet",
            ]
        )
        == 0
    )
    npz = read_npz(tmp_path / "gbuffer.npz")
    assert npz["depth"].shape == (10, 12)
    assert "max_distance=1.5" in capsys.readouterr().out


def test_render_errors(tmp_path, capsys):
    assert main(["render", "no_such_scene", "--out", str(tmp_path)]) == 2
    assert "built-in" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**SCENE, "primitives": [{"type": "sphere", "center": [0, 0, 0], "radius": -1}]}))
    assert main(["render", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "primitives[0].radius" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert main(["render", "corner", "--out", str(tmp_path), "--samples", "0"]) == 2


DEMO_FILES = ("color.png", "ao_raw.png", "ao.png", "ao_gt.png", "ao_error.png", "panel.png", "summary.json")


def test_demo_runs_the_main_job_and_writes_every_file(tmp_path, capsys):
    from jaxfx import io

    out = tmp_path / "demo"
    argv = ["demo", "sphere_on_plane", "--estimator", "crytek", "--width", "24", "--height", "24"]
    assert main([*argv, "--gt-samples", "8", "--repeats", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "SSAO crytek" in text and "ground truth AO (8 spp)" in text and "RMSE" in text and "bias" in text
    assert sorted(p.name for p in out.iterdir()) == sorted(DEMO_FILES)  # and no temporary folder left
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    for name in DEMO_FILES[:4]:
        assert io.read_image(out / name).shape[:2] == (24, 24)
    assert io.read_image(out / "panel.png").shape[:2] == (24, 24 * 5)
    err = io.read_image(out / "ao_error.png")
    assert err.shape[1] >= 192 and err.shape[0] > err.shape[1]  # enlarged, with the legend below
    gt = io.read_image(out / "ao_gt.png")
    assert gt.min() < 0.9  # the sphere occludes the floor in the ground truth
    assert io.read_image(out / "ao_raw.png").min() < 1.0  # and the estimator sees some of it
    summary = json.loads((out / "summary.json").read_text())
    assert summary["estimator"] == "crytek" and summary["ground_truth"]["samples"] == 8
    # crytek's radius multiplier is 1: without ao.max_distance the reach is the radius
    assert summary["reach"] == pytest.approx(summary["radius"])
    names = [p["name"] for p in summary["passes"]]
    assert "SSAO crytek" in names and "frame (render_frame)" in names
    for tag in ("raw", "denoised"):
        assert set(summary["errors"][tag]) == {"rmse", "mae", "bias"}


def test_demo_with_params_file_and_ground_truth_file(tmp_path, capsys):
    from jaxfx import io
    from jaxfx.effects import bilateral, ssao
    from jaxfx.effects.paramfile import save_params

    params = tmp_path / "crytek.json"
    save_params(params, "crytek", ssao.CrytekParams(radius=0.5), bilateral=bilateral.BilateralParams(depth_sigma=0.02))
    gt = tmp_path / "gt.npz"
    io.write_npz(gt, ao=np.full((16, 16), 0.8, np.float32), ao_stderr=np.full((16, 16), 0.01, np.float32))
    out = tmp_path / "demo"
    argv = ["demo", "sphere_on_plane", "--width", "16", "--height", "16", "--repeats", "1"]
    assert main([*argv, "--params", str(params), "--ground-truth", str(gt), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "SSAO crytek" in text and "ground truth AO" not in text  # the file's estimator; nothing traced
    summary = json.loads((out / "summary.json").read_text())
    assert summary["estimator"] == "crytek" and summary["params_file"] == str(params)
    assert summary["radius"] == pytest.approx(0.5 * summary["reach"])  # the file's radius is in reach units
    assert summary["params"]["bilateral.depth_sigma"] == pytest.approx(0.02)
    assert summary["ground_truth"]["source"] == str(gt) and summary["ground_truth"]["samples"] is None
    assert summary["ground_truth"]["stderr_rms"] == pytest.approx(0.01)
    np.testing.assert_allclose(io.read_image(out / "ao_gt.png"), round(0.8 * 255) / 255, atol=1e-6)
    ao = io.read_image(out / "ao.png")
    mask = ao < 1.0  # sky is exactly 1; where geometry is visible the bias is ao - 0.8 (to png rounding)
    assert abs(summary["errors"]["denoised"]["bias"] - float(np.mean(ao[mask] - 0.8))) < 0.05


def test_demo_and_render_reject_bad_input_before_rendering(tmp_path, capsys):
    from jaxfx import io
    from jaxfx.effects import ssao
    from jaxfx.effects.paramfile import save_params

    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    for cmd in (["demo", "corner"], ["render", "corner"]):
        for out, message in ((a_file, "is a file"), (a_file / "sub", "which is a file")):
            assert main([*cmd, "--out", str(out)]) == 2
            err = capsys.readouterr().err
            assert message in err and err.count("\n") == 1, err
        assert main([*cmd, "--out", str(tmp_path / "o"), "--seed", str(2**70)]) == 2
        assert "--seed must be in" in capsys.readouterr().err
        assert main([*cmd, "--out", str(tmp_path / "o"), "--width", "100000", "--height", "100000"]) == 2
        assert "--width must be <=" in capsys.readouterr().err
    binary, deep = tmp_path / "binary.json", tmp_path / "deep.json"
    binary.write_bytes(bytes(range(256)))
    deep.write_text("[" * 100_000 + "]" * 100_000)
    for scene in (binary, deep):
        assert main(["render", str(scene), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert str(scene) in err and err.count("\n") == 1, err
    params = tmp_path / "sao.json"
    save_params(params, "sao", ssao.SAOParams(radius=0.5))
    small = ["--width", "16", "--height", "16", "--out", str(tmp_path / "o")]
    assert main(["demo", "corner", "--estimator", "gtao", "--params", str(params), *small]) == 2
    err = capsys.readouterr().err
    assert "sao" in err and err.count("\n") == 1, err
    gt = tmp_path / "gt.npz"
    io.write_npz(gt, ao=np.ones((8, 8), np.float32))
    assert main(["demo", "corner", "--ground-truth", str(gt), *small]) == 2
    assert "ao is (8, 8), the frame (H, W) is (16, 16)" in capsys.readouterr().err
    io.write_npz(gt, depth=np.ones((16, 16), np.float32))
    assert main(["demo", "corner", "--ground-truth", str(gt), *small]) == 2
    assert "has no 'ao' array" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # no partial output from any of them


def test_demo_rejects_bad_options(capsys):
    assert main(["demo", "--estimator", "nope"]) == 2
    assert "--estimator must be one of" in capsys.readouterr().err
    assert main(["demo", "no_such_scene"]) == 2
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    assert "Reach rule" in capsys.readouterr().out


def test_usage_errors_and_late_failures_are_one_line_before_any_work(tmp_path, capsys):
    """argparse's own errors, an --out that is a file (fit and report check it before their
    long runs), report sizes and sample counts the sweep cannot run, a scene image that is not
    an image, and a ground-truth .npz member that is not an array: exit 2, one line."""
    for argv in (["demo", "--gt-samples", "abc"], ["fit", "--estimator", "gtao"], ["nope"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and err.count("\n") == 1 and "--help" in err, err
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    fit = ["fit", "--estimator", "crytek", "--scenes", "sphere_on_plane", "--holdout", "--size", "16x16"]
    bad = [
        ([*fit, "--out", str(a_file)], "is a file"),
        (["report", "--quick", "--out", str(a_file)], "is a file"),
        (["report", "--quick", "--size", "33", "--out", str(tmp_path / "r")], "--size must be an even"),
        (["report", "--quick", "--size", "0", "--out", str(tmp_path / "r")], "--size must be an even"),
        (["report", "--quick", "--samples", "100000", "--out", str(tmp_path / "r")], "--samples must be in"),
    ]
    for argv, message in bad:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    (tmp_path / "notimg.png").write_text("not an image")
    cam = {"eye": [0, -4, 2], "target": [0, 0, 0.5], "fov_y_deg": 45, "width": 16, "height": 12}
    for extra in ({"texture": {"image": "notimg.png"}}, {"decal": {"mask": "notimg.png"}}):
        scene = tmp_path / "scene.json"
        plane = {"type": "plane", "point": [0, 0, 0], "normal": [0, 0, 1], **extra}
        scene.write_text(json.dumps({"camera": cam, "primitives": [plane]}))
        assert main(["demo", str(scene), "--gt-samples", "4", "--out", str(tmp_path / "d")]) == 2
        err = capsys.readouterr().err
        assert "notimg.png" in err and err.count("\n") == 1, err
    gt = tmp_path / "gt.npz"
    np.savez(gt, ao=np.ones((12, 16), np.float32))
    import zipfile

    with zipfile.ZipFile(tmp_path / "raw.npz", "w") as z:  # an "ao" member that is not a .npy array
        z.writestr("ao", b"\x00\x01")
    assert main(["demo", "corner", "--ground-truth", str(tmp_path / "raw.npz"), "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert "not a .npy array" in err and err.count("\n") == 1, err
    assert not (tmp_path / "d").exists() and not (tmp_path / "r").exists()
