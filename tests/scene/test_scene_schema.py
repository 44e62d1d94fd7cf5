"""The JSON scene format: round trips, built-in scenes, and every kind of bad file rejected
with its JSON path in the message (and nothing half-loaded)."""

import copy
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from jaxfx.scene import (
    BUILTIN_SCENES,
    Scene,
    SceneError,
    TextureSpec,
    box,
    builtin_scene,
    load_scene,
    make_scene,
    mesh,
    plane,
    save_scene,
    scene_from_dict,
    scene_to_dict,
    sphere,
    texture_image,
)

CAMERA = {
    "eye": [0, -4, 2],
    "target": [0, 0, 0.5],
    "up": [0, 0, 1],
    "fov_y_deg": 45,
    "width": 16,
    "height": 12,
    "near": 0.1,
    "far": 50,
}


def doc():
    return {
        "camera": dict(CAMERA),
        "primitives": [
            plane(
                [0, 0, 0],
                [0, 0, 2],
                albedo=[0.5, 0.5, 0.5],
                texture={"pattern": "checker", "scale": [0.5, 0.25], "filter": "nearest", "wrap": "mirror"},
            ),
            sphere(
                [0, 0, 1],
                1.0,
                decal={
                    "glyphs": "AO",
                    "center": [0.5, 0.4],
                    "size": 0.3,
                    "color": [1, 0, 0],
                    "outline": {"width": 0.01, "color": [0, 0, 0]},
                    "shadow": {"width": 0.0, "color": [0, 0, 0], "offset": [0.01, -0.01]},
                },
            ),
            box([1, 1, 0], [2, 1.5, 0.7]),
            mesh(
                [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 1], [5, 5, 5]],
                [[0, 1, 2], [0, 2, 3]],
                uv=[[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]],
            ),
            mesh([[0, 0, 2], [1, 0, 2], [0, 1, 2]], [[0, 1, 2]]),
        ],
        "ao": {"samples": 64, "max_distance": 2.5, "seed": 3},
    }


def test_round_trip_dict_and_file(tmp_path):
    s = scene_from_dict(doc())
    assert isinstance(s, Scene) and s.kinds == ("plane", "sphere", "box", "mesh", "mesh")
    np.testing.assert_allclose(s.plane_normal, [[0, 0, 1]])  # normalised on load
    np.testing.assert_array_equal(s.tri_id, [3, 3, 4])
    np.testing.assert_array_equal(s.sphere_id, [1])
    assert s.textures[0] == TextureSpec(pattern="checker", scale=(0.5, 0.25), filter="nearest", wrap="mirror")
    assert (
        s.decals[1].glyphs == "AO" and s.decals[1].outline.width == 0.01 and s.decals[1].shadow.offset == (0.01, -0.01)
    )
    assert s.ao.samples == 64 and s.ao.max_distance == 2.5 and s.ao.seed == 3
    d2 = scene_to_dict(s)
    json.dumps(d2)  # JSON-ready
    s2 = scene_from_dict(d2)
    path = save_scene(s2, tmp_path / "scene.json")
    s3 = load_scene(path)
    for other in (s2, s3):
        assert other.kinds == s.kinds and other.textures == s.textures and other.decals == s.decals and other.ao == s.ao
        for name in (
            "sphere_center",
            "sphere_radius",
            "plane_point",
            "plane_normal",
            "box_min",
            "box_max",
            "mesh_vertices",
            "tri_faces",
            "tri_uv",
            "albedo",
        ):
            np.testing.assert_allclose(
                np.asarray(getattr(other, name)), np.asarray(getattr(s, name)), rtol=1e-6, err_msg=name
            )
        np.testing.assert_allclose(other.camera.forward, s.camera.forward, atol=1e-6)
        np.testing.assert_allclose(other.camera.tan_half_fov, s.camera.tan_half_fov, rtol=1e-6)
    # mesh uv: given per vertex, or the barycentric corners (0,0), (1,0), (0,1)
    np.testing.assert_array_equal(np.asarray(s.tri_uv[2]), [[0, 0], [1, 0], [0, 1]])
    assert "uv" in d2["primitives"][3] and "uv" not in d2["primitives"][4]


def test_make_scene_and_dtype(x64):
    s = make_scene(CAMERA, [plane([0, 0, 0], [0, 0, 1]), box([0, 0, 0], [1, 1, 1])], dtype=jnp.float64)
    assert s.box_min.dtype == jnp.float64 and s.camera.eye.dtype == jnp.float64
    assert s.sphere_center.shape == (0, 3) and s.tri_faces.shape == (0, 3)
    s32 = make_scene(CAMERA, [sphere([0, 0, 0], 1)])
    assert s32.sphere_center.dtype == jnp.float32 and s32.albedo.shape == (1, 3)


@pytest.mark.parametrize("name", BUILTIN_SCENES)
def test_builtin_scenes_load_by_name(name):
    s = load_scene(name)
    assert s.num_primitives >= 2 and s.shape == (256, 256)
    assert builtin_scene(name).kinds == s.kinds


def test_builtin_contents():
    assert set(BUILTIN_SCENES) >= {"sphere_on_plane", "corner", "cornell_box", "stress", "textured"}
    cb = load_scene("cornell_box")
    # published dimensions: 548.8 high, camera at (278, 273, -800), fov 2 atan(12.5 / 35)
    assert float(jnp.max(cb.mesh_vertices[:, 1])) == pytest.approx(548.8)
    np.testing.assert_allclose(cb.camera.eye, [278, 273, -800])
    np.testing.assert_allclose(cb.camera.tan_half_fov, 12.5 / 35, rtol=1e-6)
    tex = load_scene("textured")
    assert any(t is not None for t in tex.textures) and any(d is not None for d in tex.decals)
    stress = load_scene("stress")
    thin = np.min(np.asarray(stress.box_max - stress.box_min), axis=1)
    assert np.sum(thin <= 0.03) >= 4  # thin occluders
    assert set(stress.kinds) == {"plane", "sphere", "box", "mesh"}


def test_texture_image_patterns():
    img = texture_image(TextureSpec(pattern="checker", colors=((1, 1, 1), (0, 0, 0))), size=16)
    assert img.shape == (16, 16, 3) and img.dtype == np.float32
    # 8 x 8 checks of 2 texels, colors[0] at uv (0, 0)
    np.testing.assert_array_equal(img[0, 0], [1, 1, 1])
    np.testing.assert_array_equal(img[0, 2], [0, 0, 0])
    np.testing.assert_array_equal(img[2, 2], [1, 1, 1])
    stripes = texture_image(TextureSpec(pattern="stripes", colors=((1, 1, 1), (0, 0, 0))), size=16)
    np.testing.assert_array_equal(stripes[5, 2], [0, 0, 0])
    np.testing.assert_array_equal(stripes[5, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="size"):
        texture_image(TextureSpec(), size=10)


def _bad(mutate):
    d = copy.deepcopy(doc())
    mutate(d)
    return d


BAD = [
    # (mutation, JSON path expected in the message, words expected)
    (lambda d: d["primitives"][1].update(radius=-1.0), "primitives[1].radius", "> 0"),
    (lambda d: d["primitives"][1].update(radius=0), "primitives[1].radius", "> 0"),
    (lambda d: d["primitives"][0].update(normal=[0, 0, 0]), "primitives[0].normal", "non-zero"),
    (lambda d: d["primitives"][2].update(max=[2, 0.5, 0.7]), "primitives[2].max[1]", "empty box"),
    (lambda d: d["primitives"][3]["faces"].append([0, 1, 9]), "primitives[3].faces[2][2]", "index"),
    (lambda d: d["primitives"][3]["faces"].append([0, 1, 1]), "primitives[3].faces[2]", "degenerate"),
    (
        lambda d: d["primitives"][4].update(vertices=[[0, 0, 0], [1, 1, 1], [2, 2, 2]]),
        "primitives[4].faces[0]",
        "degenerate",
    ),
    (lambda d: d["primitives"][2].update(colour=[1, 0, 0]), "primitives[2].colour", "unknown key"),
    (lambda d: d["primitives"][1].pop("center"), "primitives[1].center", "missing"),
    (lambda d: d["primitives"][1].update(center=[0, 0]), "primitives[1].center", "3 entries"),
    (lambda d: d["primitives"][1].update(center=[0, "a", 0]), "primitives[1].center[1]", "number"),
    (lambda d: d["primitives"][1].update(radius=True), "primitives[1].radius", "number"),
    (lambda d: d["primitives"][1].update(radius=float("nan")), "primitives[1].radius", "finite"),
    (lambda d: d["primitives"][1].update(type="cone"), "primitives[1].type", "one of"),
    (lambda d: d["primitives"][1].pop("type"), "primitives[1].type", "missing"),
    (lambda d: d["primitives"][2].update(albedo=[1, 2, 0]), "primitives[2].albedo[1]", "[0, 1]"),
    (lambda d: d["primitives"][0]["texture"].update(filter="cubic"), "primitives[0].texture.filter", "one of"),
    (lambda d: d["primitives"][0]["texture"].update(image="x.png"), "primitives[0].texture", "exactly one"),
    (lambda d: d["primitives"][0]["texture"].update(scale=[1, 0]), "primitives[0].texture.scale[1]", "> 0"),
    (lambda d: d["primitives"][1]["decal"].pop("glyphs"), "primitives[1].decal", "exactly one"),
    (lambda d: d["primitives"][1]["decal"]["outline"].update(width=0), "primitives[1].decal.outline.width", "> 0"),
    (lambda d: d["primitives"][1]["decal"].update(blur=1), "primitives[1].decal.blur", "unknown key"),
    (lambda d: d["camera"].update(fov_y_deg=180), "camera.fov_y_deg", "(0, 180)"),
    (lambda d: d["camera"].update(width=0), "camera.width", ">= 1"),
    (lambda d: d["camera"].update(width=12.5), "camera.width", "integer"),
    (lambda d: d["camera"].update(far=0.05), "camera.far", "camera.near"),
    (lambda d: d["camera"].update(up=[0, 4, -1.5]), "camera.up", "parallel"),
    (lambda d: d["camera"].update(target=d["camera"]["eye"]), "camera.target", "differ"),
    (lambda d: d["camera"].update(lens=1), "camera.lens", "unknown key"),
    (lambda d: d["camera"].pop("eye"), "camera.eye", "missing"),
    (lambda d: d["ao"].update(samples=0), "ao.samples", ">= 1"),
    (lambda d: d["ao"].update(max_distance=-2), "ao.max_distance", "> 0"),
    (lambda d: d["ao"].update(rays=4), "ao.rays", "unknown key"),
    (lambda d: d.update(lights=[]), "lights", "unknown key"),
    (lambda d: d.pop("primitives"), "primitives", "missing"),
    (lambda d: d.update(primitives={"type": "sphere"}), "primitives", "list"),
    (lambda d: d["primitives"].append(7), "primitives[5]", "object"),
]


@pytest.mark.parametrize("mutate,path,words", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_document_names_its_path(mutate, path, words, tmp_path):
    d = _bad(mutate)
    with pytest.raises(SceneError) as info:
        scene_from_dict(d)
    msg = str(info.value)
    assert path in msg and words in msg, msg
    assert info.value.path == path
    # the same from a file: the file name and path are named, no Scene comes back
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(d))
    with pytest.raises(SceneError, match="bad.json") as info2:
        load_scene(f)
    assert path in str(info2.value)


def test_bad_files(tmp_path):
    f = tmp_path / "broken.json"
    f.write_text('{"camera": {"eye": [0, 1, 2],}')
    with pytest.raises(SceneError, match=r"broken.json: invalid JSON at line 1"):
        load_scene(f)
    with pytest.raises(SceneError, match="neither a scene file nor a built-in"):
        load_scene(tmp_path / "missing.json")
    with pytest.raises(SceneError, match="neither a scene file nor a built-in"):
        load_scene("no_such_scene")
    with pytest.raises(TypeError, match="load_scene"):
        load_scene(3)
    # image paths are resolved against the file's folder and must exist
    d = doc()
    d["primitives"][0]["texture"] = {"image": "tex.png"}
    f = tmp_path / "img.json"
    f.write_text(json.dumps(d))
    with pytest.raises(SceneError, match=r"primitives\[0\].texture.image names a file that does not exist"):
        load_scene(f)
    from jaxfx.io import write_png

    write_png(tmp_path / "tex.png", np.zeros((4, 4)))
    s = load_scene(f)
    assert s.textures[0].image == str((tmp_path / "tex.png").resolve())
    assert texture_image(s.textures[0]).shape == (4, 4, 1)


def test_save_is_atomic(tmp_path):
    s = scene_from_dict(doc())
    target = tmp_path / "s.json"
    target.write_text("old")
    with pytest.raises(TypeError):
        save_scene("not a scene", target)
    assert target.read_text() == "old"  # a failed save leaves the old file untouched
    save_scene(s, target)
    assert json.loads(target.read_text())["ao"]["samples"] == 64


def test_saved_image_paths_load_from_any_folder(tmp_path, monkeypatch):
    # a scene loaded by a relative path, saved beside itself and into another folder, loads
    # again (its image paths had been written relative to the working folder: 'A/A/tex.png')
    from jaxfx.io import write_png

    (tmp_path / "A").mkdir()
    write_png(tmp_path / "A" / "tex.png", np.zeros((4, 4)))
    write_png(tmp_path / "A" / "mask.png", np.ones((8, 8)))
    d = doc()
    d["primitives"][0]["texture"] = {"image": "tex.png"}
    d["primitives"][0]["decal"] = {"mask": "mask.png"}
    (tmp_path / "A" / "scene.json").write_text(json.dumps(d))
    monkeypatch.chdir(tmp_path)
    s = load_scene("A/scene.json")
    assert Path(s.textures[0].image) == (tmp_path / "A" / "tex.png").resolve()
    for target in ("A/saved.json", "B/x.json"):
        (tmp_path / Path(target).parent).mkdir(exist_ok=True)
        save_scene(s, target)
        saved = json.loads((tmp_path / target).read_text())["primitives"][0]
        assert not Path(saved["texture"]["image"]).is_absolute()
        monkeypatch.chdir(tmp_path / "A")  # another working folder
        again = load_scene(tmp_path / target)
        assert Path(again.textures[0].image) == (tmp_path / "A" / "tex.png").resolve()
        assert Path(again.decals[0].mask) == (tmp_path / "A" / "mask.png").resolve()
        monkeypatch.chdir(tmp_path)
