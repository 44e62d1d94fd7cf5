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


def test_demo_runs_the_main_job_and_writes_pngs(tmp_path, capsys):
    from jaxfx import io
    from jaxfx.cli import main

    out = tmp_path / "demo"
    rc = main(
        [
            "demo",
            "sphere_on_plane",
            "--width",
            "32",
            "--height",
            "32",
            "--gt-samples",
            "8",
            "--repeats",
            "1",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "AO RMSE vs ground truth" in text and "SSAO gtao" in text
    for name in ("color.png", "ao_raw.png", "ao.png", "ao_gt.png", "panel.png"):
        img = io.read_image(out / name)
        assert img.shape[:2] == (32, 32 * (4 if name == "panel.png" else 1))
    gt = io.read_image(out / "ao_gt.png")
    assert gt.min() < 0.9  # the sphere occludes the floor in the ground truth
    assert io.read_image(out / "ao_raw.png").min() < 1.0  # and the estimator sees some of it


def test_demo_rejects_bad_options(capsys):
    from jaxfx.cli import main

    assert main(["demo", "--estimator", "nope"]) == 2
    assert "--estimator must be one of" in capsys.readouterr().err
    assert main(["demo", "no_such_scene"]) == 2
