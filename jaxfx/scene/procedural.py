"""Procedural scenes: a family of seeded random scenes of the built-ins' kinds, named ``random:N``.

A fit of SSAO parameters learns what its scenes show. Three hand-made fit scenes teach one
kind of geometry each, so parameters fitted on them transfer poorly to other kinds; a family
of random scenes of the same primitives (a floor, walls meeting in a corner, boxes, raised
slabs, spheres resting on or floating above the floor, seen from varied heights, distances
and fields of view) gives the fit set its variety, and other built-in scenes can stay held
out.

Every name ``random:N`` (``N`` a non-negative int) is one fixed scene, made from the seed
``N`` with numpy's PCG64 generator; :func:`jaxfx.scene.load_scene` and every command that
takes a scene accept it, and ``random:A-B`` in a list of names stands for ``random:A`` ..
``random:B`` (:func:`expand_scene_names`). The document is the JSON scene format, so the
scene can be saved and traced by another renderer.

This module builds scene documents only (dicts): it imports nothing above
:mod:`jaxfx.scene.primitives`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import Any

import numpy as np

from jaxfx.scene.primitives import box, plane, sphere

__all__ = ["RANDOM_PREFIX", "random_scene_dict", "random_seed", "expand_scene_names"]

RANDOM_PREFIX = "random:"
"""Scene names ``random:N`` are :func:`random_scene_dict` ``(N)``."""

# canonical decimal seeds only (no leading zeros, ASCII digits): one name per scene
_SEED = r"(0|[1-9][0-9]*)"
_NAME = re.compile(rf"random:{_SEED}", re.ASCII)
_RANGE = re.compile(rf"random:{_SEED}-{_SEED}", re.ASCII)
_CAMERA_TRIES = 1000
_MAX_RANGE = 10_000


def random_seed(name: Any) -> int | None:
    """The seed ``N`` of a scene name ``random:N`` (``N`` written without leading zeros), else
    None (any other name or object)."""
    m = _NAME.fullmatch(name) if isinstance(name, str) else None
    return int(m.group(1)) if m else None


def expand_scene_names(names: Iterable[Any]) -> list[Any]:
    """``names`` with every ``random:A-B`` replaced by ``random:A`` .. ``random:B`` (inclusive);
    other entries (names, paths, Scenes) are kept as they are, in order.

    Raises:
        ValueError: a range with ``A > B`` or of more than 10,000 scenes.
    """
    out: list[Any] = []
    for n in names:
        m = _RANGE.fullmatch(n) if isinstance(n, str) else None
        if m is None:
            out.append(n)
            continue
        a, b = int(m.group(1)), int(m.group(2))
        if a > b or b - a >= _MAX_RANGE:
            raise ValueError(
                f"expand_scene_names: {n!r} must be random:A-B with A <= B and at most {_MAX_RANGE} scenes"
            )
        out += [f"{RANDOM_PREFIX}{k}" for k in range(a, b + 1)]
    return out


def _colour(r: np.random.Generator) -> list[float]:
    return [float(x) for x in r.uniform(0.35, 0.9, 3)]


def random_scene_dict(seed: int, *, size: int = 256) -> dict[str, Any]:
    """The scene document (JSON scene format) of the random scene ``random:<seed>``.

    Made in world units of about a metre: the floor ``z = 0``; with probability 0.6 a wall
    (0.05-0.2 thick, 1-3 high, 6 long) along ``x = 0``, and then with probability 0.7 a second
    along ``y = 0`` (a corner); 1-4 boxes (sides 0.2-1.2, their low corner in ``[0.1, 3]²``, on
    the floor or raised by up to 0.5), each with probability 0.3 carrying a 5 cm slab that
    overhangs it by 0.2 (a table top: a thin occluder); 1-3 spheres (radius 0.15-0.8, centre
    in ``[0.3, 3.2]²``, resting on the floor or floating up to 0.3 above it; a large one may
    pass through a wall, which a union of solids allows). The camera looks from the open side
    (azimuth 9°-81° about a target in ``[0.8, 2]² x [0.2, 0.8]``, 3.5-7 away, 0.8-4 high,
    fov 40-60°), redrawn until it is at least 0.3 from every solid (with these ranges over
    half the draws pass; after 1000 failures it raises). Albedos are random; the ``"ao"``
    block is 256 samples with ``seed`` (mod 2^32, the format's range) as its seed and no
    ``max_distance`` (the reach is then 0.15 x the median depth).

    Args:
        seed: the scene's number (a non-negative int).
        size: image width and height (pixels, >= 1).

    Returns:
        The document (``camera``, ``primitives``, ``ao``), ready for
        :func:`jaxfx.scene.scene_from_dict`.

    Raises:
        ValueError: ``seed`` or ``size`` is not a non-negative / positive int.
        RuntimeError: no camera position clear of the solids was drawn (not reachable with
            the ranges above).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"random_scene_dict: seed must be an int >= 0, got {seed!r}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
        raise ValueError(f"random_scene_dict: size must be an int >= 1, got {size!r}")
    r = np.random.Generator(np.random.PCG64(int(seed)))
    prims = [plane([0, 0, 0], [0, 0, 1], albedo=_colour(r))]
    lo, hi = [], []  # bounds of every solid, for the camera's clearance

    def add_box(a, b):
        prims.append(box(a, b, albedo=_colour(r)))
        lo.append(np.asarray(a, float))
        hi.append(np.asarray(b, float))

    if r.random() < 0.6:
        t, h = r.uniform(0.05, 0.2), r.uniform(1.0, 3.0)
        add_box([-t, -t, 0], [0, 6, h])
        if r.random() < 0.7:
            add_box([-t, -t, 0], [6, 0, h])
    n_box, n_sph = int(r.integers(1, 5)), int(r.integers(1, 4))
    for _ in range(n_box):
        sx, sy, sz = r.uniform(0.2, 1.2, 3)
        x, y = r.uniform(0.1, 3.0, 2)
        z0 = 0.0 if r.random() < 0.8 else r.uniform(0.0, 0.5)
        add_box([x, y, z0], [x + sx, y + sy, z0 + sz])
        if r.random() < 0.3:
            add_box([x - 0.2, y - 0.2, z0 + sz], [x + sx + 0.2, y + sy + 0.2, z0 + sz + 0.05])
    for _ in range(n_sph):
        rad = r.uniform(0.15, 0.8)
        x, y = r.uniform(0.3, 3.2, 2)
        z = rad + (0.0 if r.random() < 0.7 else r.uniform(0.0, 0.3))
        prims.append(sphere([x, y, z], rad, albedo=_colour(r)))
        lo.append(np.array([x, y, z]) - rad)
        hi.append(np.array([x, y, z]) + rad)
    lo_a, hi_a = np.array(lo), np.array(hi)
    for _ in range(_CAMERA_TRIES):
        az = r.uniform(0.05, 0.45) * np.pi
        dist, height = r.uniform(3.5, 7.0), r.uniform(0.8, 4.0)
        target = np.array([r.uniform(0.8, 2.0), r.uniform(0.8, 2.0), r.uniform(0.2, 0.8)])
        eye = np.array([target[0] + dist * np.cos(az), target[1] + dist * np.sin(az), height])
        fov = r.uniform(40.0, 60.0)
        gap = np.linalg.norm(np.maximum(np.maximum(lo_a - eye, eye - hi_a), 0.0), axis=1)
        if gap.min() >= 0.3:
            break
    else:
        raise RuntimeError(f"random_scene_dict: no camera 0.3 clear of the solids in {_CAMERA_TRIES} draws")
    camera = {
        "eye": eye.tolist(),
        "target": target.tolist(),
        "up": [0.0, 0.0, 1.0],
        "fov_y_deg": float(fov),
        "width": int(size),
        "height": int(size),
    }
    # the AO seed is a scene file's 32-bit field: N mod 2^32 (N itself for every N < 2^32)
    return {"camera": camera, "primitives": prims, "ao": {"samples": 256, "seed": int(seed) % 2**32}}
