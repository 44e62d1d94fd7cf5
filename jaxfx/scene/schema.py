"""The JSON scene interchange format (docs/design.md#scene-format): validation, load and save.

A scene file is one object with keys ``camera`` (required), ``primitives`` (required, a list)
and ``ao`` (optional)::

    {"camera": {"eye": [x,y,z], "target": [x,y,z], "up": [x,y,z], "fov_y_deg": 45,
                "width": 256, "height": 256, "near": 0.1, "far": 100},
     "primitives": [
       {"type": "sphere", "center": [x,y,z], "radius": r},
       {"type": "plane",  "point": [x,y,z], "normal": [x,y,z]},
       {"type": "box",    "min": [x,y,z], "max": [x,y,z]},
       {"type": "mesh",   "vertices": [[x,y,z], ...], "faces": [[i,j,k], ...], "uv": [[u,v], ...]},
       {"type": "mesh",   "file": "bunny.ply", "transform": [[1,0,0,0], [0,1,0,0], [0,0,1,0], [0,0,0,1]]}],
     "ao": {"samples": 256, "max_distance": null, "seed": 1}}

Every primitive may also carry ``"albedo": [r, g, b]`` (in [0, 1], default 0.8 grey),
``"texture"`` and ``"decal"``:

* ``texture``: ``{"pattern": "checker"|"grid"|"stripes"}`` or ``{"image": path}``, plus optional
  ``"scale"`` (a number or [su, sv], > 0, default 1), ``"filter"`` (``nearest``, ``linear``,
  ``bspline``, ``catmull_rom``; default ``linear``), ``"wrap"`` (``repeat``, ``mirror``,
  ``clamp``, ``border``; default ``repeat``), ``"colors"`` (two RGB colours of a pattern);
* ``decal``: ``{"glyphs": "text"}`` or ``{"mask": path}``, plus optional ``"center"`` [u, v],
  ``"size"`` (number or [w, h], > 0), ``"rotation_deg"``, ``"color"`` RGB, and effects
  ``"outline"`` / ``"glow"`` ``{"width": w, "color": rgb}`` and ``"shadow"``
  ``{"width": softness, "color": rgb, "offset": [du, dv]}`` (uv units of the primitive).

Defaults: camera ``up`` +z, ``near`` 0.1, ``far`` 100; ao ``samples`` 256, ``max_distance``
null (unbounded), ``seed`` 0. Image and mesh paths are relative to the scene file's folder
(mesh files: OBJ, PLY, STL, glTF, GLB through trimesh, see :mod:`jaxfx.scene.meshio`).

Validation is complete before anything is built: an unknown key, a wrong type, a missing
field or a degenerate primitive (radius <= 0, zero normal, empty box, zero-area triangle,
face index out of range) raises :class:`SceneError` (a ``ValueError``) whose message names
the JSON path, e.g. ``load_scene: scene.json: primitives[2].radius must be > 0, got -1.0``.
The per-section validators live in the private :mod:`jaxfx.scene._validate`; this module
builds, loads and saves whole scenes from what they return.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx.camera import Camera, camera_to_dict
from jaxfx.scene._intersect import geometry
from jaxfx.scene._validate import DEFAULT_ALBEDO as DEFAULT_ALBEDO  # re-exported: the format's defaults and limits
from jaxfx.scene._validate import MAX_SIDE as MAX_SIDE
from jaxfx.scene._validate import (
    Context,
    SceneError,
    validate_ao,
    validate_camera,
    validate_document,
    validate_primitives,
)
from jaxfx.scene.bvh import scene_bvh
from jaxfx.scene.primitives import AOSettings, DecalEffect, Scene
from jaxfx.scene.procedural import RANDOM_PREFIX, random_scene_dict, random_seed

__all__ = [
    "SceneError",
    "BUILTIN_SCENES",
    "builtin_scene_path",
    "make_scene",
    "scene_from_dict",
    "scene_to_dict",
    "load_scene",
    "save_scene",
]

BUILTIN_SCENES = ("sphere_on_plane", "corner", "cornell_box", "stress", "textured")
"""Names of the scene files bundled in ``jaxfx/scene/data`` (described in :mod:`jaxfx.scene.library`)."""

SCENE_DTYPES = ("float32", "float64")


def _arrays(prims: list[dict[str, Any]], camera: Camera, ao: AOSettings, dtype: Any) -> Scene:
    """Assemble validated primitives into the structure-of-arrays :class:`Scene`."""
    f = lambda rows, n: jnp.asarray(np.array(rows, np.float64).reshape((-1,) + n), dtype)  # noqa: E731
    ids = lambda kind: jnp.asarray(np.array([i for i, q in enumerate(prims) if q["type"] == kind], np.int32))  # noqa: E731
    of = lambda kind, key: [q[key] for q in prims if q["type"] == kind]  # noqa: E731
    verts, vid, faces, tri_uv, tri_id = [], [], [], [], []
    offset = 0
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    for i, q in enumerate(prims):
        if q["type"] != "mesh":
            continue
        verts.append(q["vertices"])
        vid += [i] * len(q["vertices"])
        faces.append(q["faces"] + offset)
        tri_uv.append(q["uv"][q["faces"]] if q["uv"] is not None else np.broadcast_to(corners, (len(q["faces"]), 3, 2)))
        tri_id += [i] * len(q["faces"])
        offset += len(q["vertices"])
    scene = Scene(
        camera=camera,
        sphere_center=f(of("sphere", "center"), (3,)),
        sphere_radius=f(of("sphere", "radius"), ()),
        sphere_id=ids("sphere"),
        plane_point=f(of("plane", "point"), (3,)),
        plane_normal=f(of("plane", "normal"), (3,)),
        plane_id=ids("plane"),
        box_min=f(of("box", "min"), (3,)),
        box_max=f(of("box", "max"), (3,)),
        box_id=ids("box"),
        mesh_vertices=f(np.concatenate(verts) if verts else [], (3,)),
        vertex_id=jnp.asarray(np.array(vid, np.int32)),
        tri_faces=jnp.asarray(np.concatenate(faces).astype(np.int32) if faces else np.zeros((0, 3), np.int32)),
        tri_uv=f(np.concatenate(tri_uv) if tri_uv else [], (3, 2)),
        tri_id=jnp.asarray(np.array(tri_id, np.int32)),
        albedo=f([q["albedo"] for q in prims], (3,)),
        kinds=tuple(q["type"] for q in prims),
        textures=tuple(q["texture"] for q in prims),
        decals=tuple(q["decal"] for q in prims),
        mesh_uv=tuple(q["type"] == "mesh" and q["uv"] is not None for q in prims),
        ao=ao,
        bvh=None,
    )
    return dataclasses.replace(scene, bvh=scene_bvh(geometry(scene, dtype)))


def _build_scene(
    camera: Any,
    primitives: Any,
    ao: Any,
    *,
    dtype: Any,
    fn: str,
    source: str | None = None,
    base_dir: Path | None = None,
    check_files: bool = False,
) -> Scene:
    ctx = Context(fn, source, base_dir, check_files)
    if dtype is not None:
        try:
            ok = np.dtype(dtype).name in SCENE_DTYPES
        except TypeError:
            ok = False
        if not ok:
            raise TypeError(f"{fn}: dtype must be one of {list(SCENE_DTYPES)} (or None), got {dtype!r}")
    if isinstance(camera, Camera):
        dtype = dtype or camera.eye.dtype
        if np.dtype(dtype).name not in SCENE_DTYPES:
            raise TypeError(f"{fn}: the camera's dtype must be one of {list(SCENE_DTYPES)}, got {np.dtype(dtype).name}")
        # in the scene's dtype, like every other field (a float32 camera had traced a float64
        # scene in float32)
        cam = jax.tree.map(lambda x: jnp.asarray(x, dtype), camera)
    else:
        ctx.dtype = np.dtype(dtype or jnp.float32)
        cam = validate_camera(ctx, camera, dtype or jnp.float32)
        dtype = dtype or jnp.float32
    ctx.dtype = np.dtype(dtype)
    prims = validate_primitives(ctx, primitives)
    settings = validate_ao(ctx, ao)
    return _arrays(prims, cam, settings, dtype)


def make_scene(
    camera: Camera | dict[str, Any],
    primitives: Sequence[dict[str, Any]],
    *,
    ao: dict[str, Any] | None = None,
    dtype: Any = None,
) -> Scene:
    """Build a :class:`Scene` in code: ``camera`` is a :class:`~jaxfx.camera.Camera` or a
    scene-format camera dict, ``primitives`` scene-format dicts (see :func:`sphere`,
    :func:`plane`, :func:`box`, :func:`mesh`), ``ao`` an optional ``"ao"`` block.

    Validated exactly as a JSON file (errors name the path, e.g. ``primitives[1].radius``).
    ``dtype`` defaults to the camera's dtype (float32 for a dict).

    Example (a crease of two planes)::

        scene = make_scene(
            {"eye": [3, -3, 2], "target": [0, 0, 0], "fov_y_deg": 45, "width": 32, "height": 32},
            [plane([0, 0, 0], [0, 0, 1]), plane([0, 0, 0], [1, 0, 0])],
        )
    """
    return _build_scene(camera, primitives, ao, dtype=dtype, fn="make_scene")


def builtin_scene_path(name: str) -> Path:
    """Path of the JSON file of the built-in scene ``name`` (one of ``BUILTIN_SCENES``).

    Raises:
        ValueError: ``name`` is not a built-in scene.
    """
    if name not in BUILTIN_SCENES:
        raise ValueError(f"builtin_scene: name must be one of {BUILTIN_SCENES}, got {name!r}")
    return Path(str(resources.files("jaxfx.scene") / "data" / f"{name}.json"))


def scene_from_dict(d: Mapping[str, Any], *, dtype: Any = None, base_dir: str | os.PathLike | None = None) -> Scene:
    """Build a :class:`Scene` from a parsed scene document (the JSON format above).

    ``d["camera"]`` may also be a :class:`~jaxfx.camera.Camera`. ``dtype`` (default float32,
    or the Camera's) is the floating dtype of every array. ``base_dir``, when given, is the
    folder relative image paths are resolved against, and those files must exist.
    The whole document is validated before anything is built; a fault raises
    :class:`SceneError` naming its JSON path.
    """
    fn = "scene_from_dict"
    top = validate_document(Context(fn, None, None, False), d)
    return _build_scene(
        top["camera"],
        top["primitives"],
        top.get("ao"),
        dtype=dtype,
        fn=fn,
        base_dir=None if base_dir is None else Path(base_dir),
        check_files=base_dir is not None,
    )


def _specdict(spec: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for field, value in vars(spec).items():
        if value is None:
            continue
        if isinstance(value, DecalEffect):
            value = {
                "width": value.width,
                "color": list(value.color),
                **({"offset": list(value.offset)} if field == "shadow" else {}),
            }
        elif isinstance(value, tuple):
            value = [list(x) if isinstance(x, tuple) else x for x in value]
        out[field] = value
    return out


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The scene as a JSON-ready document (Python lists and floats); the inverse of
    :func:`scene_from_dict` up to float rounding (plane normals come out unit length, the
    camera ``target`` as ``eye + forward``)."""
    if not isinstance(scene, Scene):
        raise TypeError(f"scene_to_dict: scene must be a Scene, got {type(scene).__name__}")
    h = lambda x: np.asarray(x, np.float64)  # noqa: E731
    where = lambda ids: {int(k): n for n, k in enumerate(np.asarray(ids))}  # noqa: E731
    sph, pln, bx = where(scene.sphere_id), where(scene.plane_id), where(scene.box_id)
    verts, vid = h(scene.mesh_vertices), np.asarray(scene.vertex_id)
    faces, tri_id, tri_uv = np.asarray(scene.tri_faces), np.asarray(scene.tri_id), h(scene.tri_uv)
    albedo = h(scene.albedo)
    prims = []
    for i, kind in enumerate(scene.kinds):
        if kind == "sphere":
            q = {
                "type": kind,
                "center": h(scene.sphere_center)[sph[i]].tolist(),
                "radius": float(h(scene.sphere_radius)[sph[i]]),
            }
        elif kind == "plane":
            q = {
                "type": kind,
                "point": h(scene.plane_point)[pln[i]].tolist(),
                "normal": h(scene.plane_normal)[pln[i]].tolist(),
            }
        elif kind == "box":
            q = {"type": kind, "min": h(scene.box_min)[bx[i]].tolist(), "max": h(scene.box_max)[bx[i]].tolist()}
        else:
            rows = np.nonzero(vid == i)[0]
            first = int(rows[0])
            mine = tri_id == i
            q = {"type": kind, "vertices": verts[rows].tolist(), "faces": (faces[mine] - first).tolist()}
            if scene.mesh_uv[i]:
                uv = np.zeros((len(rows), 2))
                uv[faces[mine] - first] = tri_uv[mine]
                q["uv"] = uv.tolist()
        q["albedo"] = albedo[i].tolist()
        if scene.textures[i] is not None:
            q["texture"] = _specdict(scene.textures[i])
        if scene.decals[i] is not None:
            q["decal"] = _specdict(scene.decals[i])
        prims.append(q)
    ao = {"samples": scene.ao.samples, "max_distance": scene.ao.max_distance, "seed": scene.ao.seed}
    return {"camera": camera_to_dict(scene.camera), "primitives": prims, "ao": ao}


def load_scene(path_or_name: str | os.PathLike, *, dtype: Any = None) -> Scene:
    """Load a scene from a JSON file, a built-in scene by name (``BUILTIN_SCENES``), or a
    procedural scene ``random:N`` (:func:`jaxfx.scene.procedural.random_scene_dict`).

    A string that names an existing file is read as a file; otherwise it must be a built-in
    or a ``random:N`` name. Relative image paths in the file are resolved against the file's folder and must
    exist. Any fault (bad JSON, unknown key, wrong type, missing field, degenerate primitive)
    raises :class:`SceneError` naming the file and the JSON path; nothing is half-loaded.
    """
    fn = "load_scene"
    if not isinstance(path_or_name, (str, os.PathLike)):
        raise TypeError(
            f"{fn}: path_or_name must be a path, a built-in scene name or random:N, got {type(path_or_name).__name__}"
        )
    path = Path(path_or_name)
    if not path.is_file():
        if isinstance(path_or_name, str) and path_or_name in BUILTIN_SCENES:
            return _load_file(builtin_scene_path(path_or_name), dtype=dtype, fn=fn, source=f"{path_or_name} (built-in)")
        seed = random_seed(path_or_name)
        if seed is not None:
            return scene_from_dict(random_scene_dict(seed), dtype=dtype)
        raise SceneError(
            f"{fn}: {str(path_or_name)!r} is neither a scene file nor a built-in scene; "
            f"built-ins are {list(BUILTIN_SCENES)}, procedural ones {RANDOM_PREFIX}N (N = 0, 1, ...)"
        )
    return _load_file(path, dtype=dtype, fn=fn)


def _load_file(path: Path, *, dtype: Any, fn: str, source: str | None = None) -> Scene:
    source = source or str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(
            f"{fn}: {source}: is not a JSON scene file (not UTF-8 text: byte {e.start} is {e.object[e.start]:#04x})"
        ) from None
    except OSError as e:
        raise SceneError(f"{fn}: {source}: cannot be read: {e.strerror or e}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise SceneError(f"{fn}: {source}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise SceneError(f"{fn}: {source}: invalid scene: JSON nested too deeply") from None
    top = validate_document(Context(fn, source, path.parent, True), d)
    return _build_scene(
        top["camera"],
        top["primitives"],
        top.get("ao"),
        dtype=dtype,
        fn=fn,
        source=source,
        base_dir=path.parent,
        check_files=True,
    )


def save_scene(scene: Scene, path: str | os.PathLike) -> Path:
    """Write ``scene`` as a JSON scene file (atomic: temporary file, then rename).

    Image paths (texture ``image``, decal ``mask``) are written relative to the new file's
    folder, as :func:`load_scene` resolves them, so the file loads from any working folder
    (a scene loaded from a file holds them as absolute paths). Returns the path written."""
    from jaxfx.io import atomic_write

    doc = scene_to_dict(scene)
    folder = Path(path).absolute().parent
    for prim in doc["primitives"]:
        for spec, key in ((prim.get("texture"), "image"), (prim.get("decal"), "mask")):
            if spec is not None and key in spec:
                spec[key] = _relative_to(spec[key], folder)
    text = json.dumps(doc, indent=1) + "\n"
    return atomic_write(path, lambda f: f.write(text.encode("utf-8")), suffix=".json")


def _relative_to(name: str, folder: Path) -> str:
    """``name`` (a path, absolute or relative to the working folder) relative to ``folder``,
    or absolute where there is no relative path (another drive)."""
    full = Path(name).resolve()
    try:
        return os.path.relpath(full, folder.resolve())
    except ValueError:
        return str(full)
