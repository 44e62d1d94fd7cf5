"""Procedural scenes ``random:N``: deterministic from the seed, inside the documented bounds, the
camera clear of every solid, reachable by name everywhere a scene is loaded, ranges expanded."""

import numpy as np
import pytest

from jaxfx.scene import (
    SceneError,
    expand_scene_names,
    gbuffer,
    load_scene,
    random_scene,
    random_scene_dict,
    scene_from_dict,
    scene_to_dict,
)

SEEDS = range(40)


def _solids(doc):
    """(lo, hi) bounds of every box and sphere of a document, from the document alone."""
    out = []
    for q in doc["primitives"]:
        if q["type"] == "box":
            out.append((np.array(q["min"]), np.array(q["max"])))
        elif q["type"] == "sphere":
            c, r = np.array(q["center"]), q["radius"]
            out.append((c - r, c + r))
    return out


def test_same_seed_same_scene_other_seed_other_scene():
    a, b = random_scene_dict(7), random_scene_dict(7)
    assert a == b
    assert random_scene_dict(8) != a
    assert len({str(random_scene_dict(s)["primitives"]) for s in SEEDS}) == len(SEEDS)


@pytest.mark.parametrize("seed", SEEDS)
def test_documented_bounds_and_camera_clearance(seed):
    d = random_scene_dict(seed, size=32)
    kinds = [q["type"] for q in d["primitives"]]
    assert kinds[0] == "plane" and d["primitives"][0]["normal"] == [0.0, 0.0, 1.0]
    assert 1 <= kinds.count("sphere") <= 3
    assert 1 <= kinds.count("box") <= 2 + 4 * 2  # two walls, four boxes each with a slab
    eye = np.array(d["camera"]["eye"])
    for lo, hi in _solids(d):
        assert np.all(lo < hi) and lo[2] >= -1e-12  # nothing below the floor
        gap = np.linalg.norm(np.maximum(np.maximum(lo - eye, eye - hi), 0.0))
        assert gap >= 0.3 - 1e-12
    for q in d["primitives"][1:]:
        if q["type"] == "sphere":
            assert 0.15 <= q["radius"] <= 0.8 and q["center"][2] >= q["radius"] - 1e-12
    assert 40.0 <= d["camera"]["fov_y_deg"] <= 60.0
    assert d["camera"]["width"] == d["camera"]["height"] == 32
    assert d["ao"] == {"samples": 256, "seed": seed}


def test_reachable_by_name_and_round_trips():
    s = load_scene("random:3")
    t = random_scene(3)
    assert s.kinds == t.kinds and s.camera.shape == (256, 256)
    np.testing.assert_array_equal(np.asarray(s.box_min), np.asarray(t.box_min))
    assert scene_from_dict(scene_to_dict(s)).kinds == s.kinds
    assert random_scene(3, size=24).camera.shape == (24, 24)


def test_scenes_are_fit_material():
    # every scene shows both floor and objects, and leaves some sky or some far floor
    for seed in range(6):
        gb = gbuffer(random_scene(seed, size=32))
        ids = np.asarray(gb.prim_id)
        hit = ids >= 0
        assert hit.mean() > 0.5
        assert np.any(ids == 0) and len(np.unique(ids[hit])) >= 2


def test_expand_scene_names_and_errors():
    assert expand_scene_names(["corner", "random:2-4", "x.json"]) == [
        "corner",
        "random:2",
        "random:3",
        "random:4",
        "x.json",
    ]
    assert expand_scene_names(["random:5-5"]) == ["random:5"]
    obj = object()
    assert expand_scene_names([obj]) == [obj]
    with pytest.raises(ValueError, match="expand_scene_names.*A <= B"):
        expand_scene_names(["random:4-2"])
    with pytest.raises(ValueError, match="random_scene_dict: seed"):
        random_scene_dict(-1)
    with pytest.raises(ValueError, match="random_scene_dict: size"):
        random_scene_dict(0, size=0)
    with pytest.raises(SceneError, match=r"random:N"):
        load_scene("random:x")
