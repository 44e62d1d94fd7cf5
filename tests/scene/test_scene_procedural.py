"""Procedural scenes ``random:N``: deterministic from the seed, inside the documented bounds, the
camera clear of every solid, reachable by name everywhere a scene is loaded, ranges expanded."""

import hashlib
import json

import numpy as np
import pytest

from jaxfx.scene import (
    SceneError,
    expand_scene_names,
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
    # every range random_scene_dict's docstring states, checked on the document alone
    d = random_scene_dict(seed, size=32)
    prims = d["primitives"]
    assert prims[0]["type"] == "plane" and prims[0]["normal"] == [0.0, 0.0, 1.0]
    walls = [q for q in prims[1:3] if q["type"] == "box" and q["min"][2] == 0.0 and q["max"][0] - q["min"][0] > 5]
    walls += [q for q in prims[1:3] if q["type"] == "box" and q["max"][1] - q["min"][1] > 5 and q not in walls]
    boxes = [q for q in prims if q["type"] == "box" and q not in walls]
    spheres = [q for q in prims if q["type"] == "sphere"]
    assert len(walls) <= 2 and 1 <= len(spheres) <= 3
    for q in walls:
        lo, hi = np.array(q["min"]), np.array(q["max"])
        assert 1.0 <= hi[2] <= 3.0 and np.sort(hi[:2] - lo[:2])[0] <= 0.2 + 1e-12
    slabs = [q for q in boxes if abs(q["max"][2] - q["min"][2] - 0.05) < 1e-9]
    solid = [q for q in boxes if q not in slabs]
    assert 1 <= len(solid) <= 4 and len(slabs) <= len(solid)
    for q in solid:
        lo, hi = np.array(q["min"]), np.array(q["max"])
        assert np.all((0.2 - 1e-12 <= hi - lo) & (hi - lo <= 1.2 + 1e-12))
        assert np.all((0.1 <= lo[:2]) & (lo[:2] <= 3.0)) and 0.0 <= lo[2] <= 0.5
    for q in slabs:  # each overhangs one of the boxes by 0.2 on every side, on its top
        lo, hi = np.array(q["min"]), np.array(q["max"])
        assert any(
            np.allclose(lo[:2], np.array(b["min"][:2]) - 0.2)
            and np.allclose(hi[:2], np.array(b["max"][:2]) + 0.2)
            and np.isclose(lo[2], b["max"][2])
            for b in solid
        )
    for q in spheres:
        c, rad = np.array(q["center"]), q["radius"]
        assert 0.15 <= rad <= 0.8 and np.all((0.3 <= c[:2]) & (c[:2] <= 3.2))
        assert rad - 1e-12 <= c[2] <= rad + 0.3 + 1e-12  # resting or floating up to 0.3
    eye = np.array(d["camera"]["eye"])
    target = np.array(d["camera"]["target"])
    for lo, hi in _solids(d):
        gap = np.linalg.norm(np.maximum(np.maximum(lo - eye, eye - hi), 0.0))
        assert gap >= 0.3 - 1e-12
    assert np.all((0.8 <= target[:2]) & (target[:2] <= 2.0)) and 0.2 <= target[2] <= 0.8
    assert 0.8 <= eye[2] <= 4.0 and 3.5 - 1e-9 <= np.linalg.norm((eye - target)[:2]) <= 7.0 + 1e-9
    azimuth = np.degrees(np.arctan2(*(eye - target)[1::-1]))
    assert 9.0 - 1e-9 <= azimuth <= 81.0 + 1e-9
    assert 40.0 <= d["camera"]["fov_y_deg"] <= 60.0
    assert d["camera"]["width"] == d["camera"]["height"] == 32
    assert d["ao"] == {"samples": 256, "seed": seed}


def test_the_fit_scenes_are_pinned():
    # the shipped fits were made on random:0-23 (jaxfx/data/fitted/): a change of the generator
    # or of numpy's PCG64 stream would change them, so their documents are pinned by a hash
    docs = [random_scene_dict(s) for s in range(24)]
    digest = hashlib.sha256(json.dumps(docs, sort_keys=True).encode()).hexdigest()
    assert digest == "4dd2ad3aef13c1be5feccf26fdae701ea8e7950f8b2bb38e7c603153d247848a"


def test_reachable_by_name_and_round_trips():
    s = load_scene("random:3")
    t = random_scene(3)
    assert s.kinds == t.kinds and s.camera.shape == (256, 256)
    np.testing.assert_array_equal(np.asarray(s.box_min), np.asarray(t.box_min))
    assert scene_from_dict(scene_to_dict(s)).kinds == s.kinds
    assert random_scene(3, size=24).camera.shape == (24, 24)


def test_every_fit_scene_shows_floor_and_objects(reference_trace):
    # the numpy reference caster (tests/scene/conftest.py, no jaxfx code) at 16x16: each of the
    # 24 fit scenes is mostly surface, shows the floor and at least one object
    for seed in range(24):
        ids = reference_trace(random_scene_dict(seed, size=16))["prim_id"]
        hit = ids >= 0
        assert hit.mean() > 0.5, seed
        assert np.any(ids == 0) and len(np.unique(ids[hit])) >= 2, seed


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
    with pytest.raises(SceneError, match=r"random:N"):
        load_scene("random:007")  # one name per scene: no leading zeros


def test_seeds_past_32_bits_load():
    # random:N for N >= 2^32 loads (its AO seed had been N, past the format's 32-bit field)
    from jaxfx.scene import load_scene

    n = 2**32 + 5
    s = load_scene(f"random:{n}", dtype=None)
    assert s.ao.seed == 5
    assert random_scene_dict(n)["primitives"] != random_scene_dict(5)["primitives"]
