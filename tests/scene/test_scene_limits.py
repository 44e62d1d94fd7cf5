"""Scene inputs at the limits (one test per cause): numbers finite in float64 but not in the
scene's float32, frames too large for memory, absurd sample counts and seeds, JSON nested too
deeply, binary files, non-float dtypes; each a one-line error naming the file and the field."""

import json

import jax
import numpy as np
import pytest

from jaxfx.camera import look_at
from jaxfx.scene import SceneError, ambient_occlusion, load_scene, make_scene, plane, scene_from_dict, trace_gbuffer

CAM = {"eye": [0, -4, 2], "target": [0, 0, 0], "fov_y_deg": 45, "width": 8, "height": 8}


def doc(**camera):
    return {"camera": {**CAM, **camera}, "primitives": [plane([0, 0, 0], [0, 0, 1])]}


def test_values_beyond_float32_are_rejected(x64):
    with pytest.raises(SceneError, match=r"camera.eye\[0\] must be finite in the scene's dtype float32"):
        scene_from_dict(doc(eye=[1e39, 0, 0]))
    assert scene_from_dict(doc(eye=[1e39, 0, 0]), dtype="float64").camera.eye.dtype == np.float64
    with pytest.raises(SceneError, match=r"camera.width must be <= 65536, got an integer of 400 digits"):
        scene_from_dict(doc(width=10**400 - 1))
    with pytest.raises(SceneError, match=r"camera.fov_y_deg must be finite, got an integer of 401 digits"):
        scene_from_dict(doc(fov_y_deg=10**400))


def test_frame_too_large_for_memory():
    cam = look_at([0, -4, 2], [0, 0, 0], [0, 0, 1], fov_y_deg=45, width=65536, height=65536)
    s = make_scene(cam, [plane([0, 0, 0], [0, 0, 1])])
    with pytest.raises(ValueError, match=r"trace_gbuffer: a 65536 x 65536 frame needs about .* GB .* tiles"):
        trace_gbuffer(s)


def test_huge_samples_and_seed(tmp_path):
    d = doc()
    d["ao"] = {"samples": 10**15}
    with pytest.raises(SceneError, match=r"ao.samples must be <= 16777216, got 1000000000000000"):
        scene_from_dict(d)
    d["ao"] = {"seed": 2**70}
    with pytest.raises(SceneError, match=r"ao.seed must be <= 4294967295"):
        scene_from_dict(d)
    s = scene_from_dict(doc())
    with pytest.raises(ValueError, match=r"ambient_occlusion: samples must be <= 16777216"):
        ambient_occlusion(jax.random.key(0), s, samples=10**15)


def test_deep_json_binary_file_and_dtype(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SceneError, match=r"deep.json: invalid scene: JSON nested too deeply"):
        load_scene(deep)
    binary = tmp_path / "scene.json"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(SceneError, match=r"scene.json: is not a JSON scene file \(not UTF-8 text"):
        load_scene(binary)
    good = tmp_path / "good.json"
    good.write_text(json.dumps(doc()))
    for bad in ("int32", np.int32, "float16", "complex64"):
        with pytest.raises(TypeError, match=r"load_scene: dtype must be one of \['float32', 'float64'\]"):
            load_scene(good, dtype=bad)
    with pytest.raises(TypeError, match=r"make_scene: dtype must be one of"):
        make_scene(CAM, [], dtype="int32")
