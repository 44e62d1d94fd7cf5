"""Mesh files through trimesh: OBJ / PLY / STL / GLB written with trimesh round-trip (same
vertices and faces, uv where the format keeps it) and trace like the same mesh given inline;
scene JSON with a relative "file" and a "transform"; every kind of bad file named in the error."""

import json

import numpy as np
import pytest
import trimesh

from jaxfx.scene import (
    MeshFileError,
    SceneError,
    load_scene,
    make_scene,
    mesh,
    mesh_file,
    plane,
    read_mesh,
    sphere_mesh,
    trace_gbuffer,
)

CAM = {"eye": [0, -4, 2.5], "target": [0, 0, 1], "fov_y_deg": 45, "width": 12, "height": 12}


@pytest.fixture(scope="module")
def ball():
    v, f = sphere_mesh(3, center=(0.0, 0.0, 1.0), amplitude=0.1)
    uv = np.stack([0.5 + 0.5 * v[:, 0], 0.5 + 0.5 * v[:, 1]], 1)
    return v, f, uv


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".glb"])
def test_round_trip(tmp_path, ball, suffix):
    v, f, uv = ball
    visual = trimesh.visual.TextureVisuals(uv=uv) if suffix in (".obj", ".glb") else None
    path = tmp_path / f"ball{suffix}"
    trimesh.Trimesh(v, f, visual=visual, process=False).export(path)
    m = read_mesh(path)
    # STL stores triangle soup (3 vertices per face): compare the triangles' corner positions
    np.testing.assert_allclose(m["vertices"][m["faces"]], v[f], rtol=0, atol=1e-6)
    if visual is not None:
        np.testing.assert_allclose(m["uv"], uv, atol=1e-6)


def test_file_traces_like_inline_and_scene_json(tmp_path, ball):
    v, f, _ = ball
    trimesh.Trimesh(v, f, process=False).export(tmp_path / "ball.ply")
    shift = [[1, 0, 0, 0.25], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    inline = make_scene(CAM, [plane([0, 0, 0], [0, 0, 1]), mesh(v + [0.25, 0, 0], f)])
    doc = {
        "camera": CAM,
        "primitives": [plane([0, 0, 0], [0, 0, 1]), {"type": "mesh", "file": "ball.ply", "transform": shift}],
    }
    sub = tmp_path / "scenes"
    sub.mkdir()
    (tmp_path / "scene.json").write_text(json.dumps(doc))
    from_file = load_scene(tmp_path / "scene.json")  # "ball.ply" relative to the JSON file
    a, b = trace_gbuffer(inline), trace_gbuffer(from_file)
    np.testing.assert_array_equal(np.asarray(a.prim_id), np.asarray(b.prim_id))
    np.testing.assert_allclose(np.asarray(a.depth), np.asarray(b.depth), rtol=1e-6)
    assert (np.asarray(b.prim_id) == 1).sum() > 10
    helper = mesh_file(tmp_path / "ball.ply", transform=np.asarray(shift, float))
    assert make_scene(CAM, [helper]).tri_faces.shape == (len(f), 3)


def test_bad_files(tmp_path):
    with pytest.raises(MeshFileError, match="missing.ply'.*no such mesh file"):
        read_mesh(tmp_path / "missing.ply")
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"\x00\xff not a ply at all")
    with pytest.raises(MeshFileError, match="junk.ply' could not be read as a mesh"):
        read_mesh(junk)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(MeshFileError, match="empty.obj' holds no triangles"):
        read_mesh(empty)
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    with pytest.raises(MeshFileError, match="nan.obj'.*not finite"):
        read_mesh(nan)
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n")
    with pytest.raises(MeshFileError, match="flat.obj'.*1 of 2 triangles are degenerate.*face 0"):
        read_mesh(flat)
    with pytest.raises(MeshFileError, match="unknown mesh format '.txt'"):
        (tmp_path / "a.txt").write_text("x")
        read_mesh(tmp_path / "a.txt")
    with pytest.raises(ValueError, match="read_mesh: transform's last row must be"):
        read_mesh(flat, transform=np.ones((4, 4)))
    doc = {"camera": CAM, "primitives": [{"type": "mesh", "file": "junk.ply"}]}
    (tmp_path / "s.json").write_text(json.dumps(doc))
    with pytest.raises(SceneError, match=r"s.json: primitives\[0\].file \('junk.ply'\).*could not be read"):
        load_scene(tmp_path / "s.json")
    doc["primitives"][0]["vertices"] = [[0, 0, 0]]
    (tmp_path / "s.json").write_text(json.dumps(doc))
    with pytest.raises(SceneError, match=r"primitives\[0\].vertices must not be given with 'file'"):
        load_scene(tmp_path / "s.json")
