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
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx.camera import Camera, camera_to_dict, look_at
from jaxfx.scene._intersect import geometry
from jaxfx.scene.bvh import scene_bvh
from jaxfx.scene.meshio import MeshFileError, read_mesh
from jaxfx.scene.primitives import (
    MAX_SAMPLES,
    PRIMITIVE_TYPES,
    TEXTURE_FILTERS,
    TEXTURE_PATTERNS,
    TEXTURE_WRAPS,
    AOSettings,
    DecalEffect,
    DecalSpec,
    Scene,
    TextureSpec,
)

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

DEFAULT_ALBEDO = (0.8, 0.8, 0.8)
MAX_SIDE = 65536
"""Largest camera width / height a scene file may ask for (the frame's memory is checked again
against the machine's when it is traced)."""
SCENE_DTYPES = ("float32", "float64")

_CAMERA_REQUIRED = ("eye", "target", "fov_y_deg", "width", "height")
_CAMERA_OPTIONAL = ("up", "near", "far")
_COMMON = ("type", "albedo", "texture", "decal")
_PRIM_KEYS = {
    "sphere": (("center", "radius"), ()),
    "plane": (("point", "normal"), ()),
    "box": (("min", "max"), ()),
    "mesh": ((), ("vertices", "faces", "uv", "file", "transform")),
}


class SceneError(ValueError):
    """A scene that does not follow the format; ``path`` is the JSON path of the fault
    (e.g. ``"primitives[2].radius"``, ``""`` for the whole document)."""

    def __init__(self, message: str, path: str = ""):
        super().__init__(message)
        self.path = path


class _Ctx:
    """Where errors are reported from: function name, optional source file, base folder."""

    def __init__(self, fn: str, source: str | None, base_dir: Path | None, check_files: bool):
        self.fn, self.source, self.base_dir, self.check_files = fn, source, base_dir, check_files
        self.dtype = np.dtype(np.float64)  # numbers must be finite in this dtype (the scene's)

    def fail(self, path: str, msg: str) -> SceneError:
        where = f"{self.source}: " if self.source else ""
        return SceneError(f"{self.fn}: {where}{path or '<document>'} {msg}", path)


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _mapping(ctx: _Ctx, v: Any, path: str, required: Sequence[str], optional: Sequence[str]) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise ctx.fail(path, f"must be an object, got {type(v).__name__}")
    allowed = tuple(required) + tuple(optional)
    for key in v:
        if key not in allowed:
            raise ctx.fail(_join(path, str(key)), f"is an unknown key; expected one of {list(allowed)}")
    for key in required:
        if key not in v:
            raise ctx.fail(_join(path, key), "is missing (required)")
    return v


def _number(ctx: _Ctx, v: Any, path: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ctx.fail(path, f"must be a number, got {type(v).__name__} {v!r}")
    try:
        x = float(v)
    except OverflowError:
        raise ctx.fail(path, f"must be finite, got an integer of {len(str(abs(int(v))))} digits") from None
    if not math.isfinite(x):
        raise ctx.fail(path, f"must be finite, got {v!r}")
    big = float(np.finfo(ctx.dtype).max)
    if abs(x) > big:
        raise ctx.fail(path, f"must be finite in the scene's dtype {ctx.dtype.name} (|x| <= {big:.4g}), got {x!r}")
    return x


def _integer(ctx: _Ctx, v: Any, path: str, minimum: int | None = None, maximum: int = 2**31 - 1) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise ctx.fail(path, f"must be an integer, got {type(v).__name__} {_short(v)}")
    if minimum is not None and v < minimum:
        raise ctx.fail(path, f"must be >= {minimum}, got {_short(v)}")
    if v > maximum:
        raise ctx.fail(path, f"must be <= {maximum}, got {_short(v)}")
    return int(v)


def _short(v: Any) -> str:
    """``repr(v)``, or its digit count for a huge integer (no 400-digit messages)."""
    text = repr(v) if not isinstance(v, int) or abs(v) < 10**30 else f"an integer of {len(str(abs(v)))} digits"
    return text if len(text) <= 80 else text[:77] + "..."


def _string(ctx: _Ctx, v: Any, path: str) -> str:
    if not isinstance(v, str) or not v:
        raise ctx.fail(path, f"must be a non-empty string, got {v!r}")
    return v


def _list(ctx: _Ctx, v: Any, path: str, length: int | None = None, min_length: int = 0) -> Sequence[Any]:
    if not isinstance(v, (list, tuple)):
        raise ctx.fail(path, f"must be a list, got {type(v).__name__}")
    if length is not None and len(v) != length:
        raise ctx.fail(path, f"must have {length} entries, got {len(v)}")
    if len(v) < min_length:
        raise ctx.fail(path, f"must have at least {min_length} entries, got {len(v)}")
    return v


def _vector(ctx: _Ctx, v: Any, path: str, n: int) -> tuple[float, ...]:
    items = _list(ctx, v, path, length=n)
    return tuple(_number(ctx, x, _join(path, i)) for i, x in enumerate(items))


def _positive(ctx: _Ctx, x: float, path: str) -> float:
    if not x > 0:
        raise ctx.fail(path, f"must be > 0, got {x!r}")
    return x


def _color(ctx: _Ctx, v: Any, path: str) -> tuple[float, float, float]:
    c = _vector(ctx, v, path, 3)
    for i, x in enumerate(c):
        if not 0.0 <= x <= 1.0:
            raise ctx.fail(_join(path, i), f"must be in [0, 1], got {x!r}")
    return c  # type: ignore[return-value]


def _pair(ctx: _Ctx, v: Any, path: str, positive: bool) -> tuple[float, float]:
    """A number (used for both) or a [a, b] pair."""
    if isinstance(v, (list, tuple)):
        a, b = _vector(ctx, v, path, 2)
        if positive:
            _positive(ctx, a, _join(path, 0))
            _positive(ctx, b, _join(path, 1))
        return (a, b)
    x = _number(ctx, v, path)
    if positive:
        _positive(ctx, x, path)
    return (x, x)


def _file(ctx: _Ctx, v: Any, path: str) -> str:
    name = _string(ctx, v, path)
    if ctx.check_files:
        full = Path(name) if Path(name).is_absolute() or ctx.base_dir is None else ctx.base_dir / name
        if not full.is_file():
            raise ctx.fail(path, f"names a file that does not exist: {str(full)!r}")
        return str(full) if ctx.base_dir is not None and not Path(name).is_absolute() else name
    return name


# --- camera, ao, texture, decal -------------------------------------------------------------


def _camera(ctx: _Ctx, v: Any, dtype: Any) -> Camera:
    path = "camera"
    d = _mapping(ctx, v, path, _CAMERA_REQUIRED, _CAMERA_OPTIONAL)
    eye = _vector(ctx, d["eye"], "camera.eye", 3)
    target = _vector(ctx, d["target"], "camera.target", 3)
    up = _vector(ctx, d["up"], "camera.up", 3) if "up" in d else (0.0, 0.0, 1.0)
    fov = _number(ctx, d["fov_y_deg"], "camera.fov_y_deg")
    if not 0.0 < fov < 180.0:
        raise ctx.fail("camera.fov_y_deg", f"must be in (0, 180), got {fov!r}")
    width = _integer(ctx, d["width"], "camera.width", 1, MAX_SIDE)
    height = _integer(ctx, d["height"], "camera.height", 1, MAX_SIDE)
    near = _number(ctx, d["near"], "camera.near") if "near" in d else 0.1
    far = _number(ctx, d["far"], "camera.far") if "far" in d else 100.0
    if near < 0:
        raise ctx.fail("camera.near", f"must be >= 0, got {near!r}")
    if not far > near:
        raise ctx.fail("camera.far", f"must be > camera.near = {near!r}, got {far!r}")
    f = np.subtract(target, eye)
    if np.linalg.norm(f) == 0:
        raise ctx.fail("camera.target", f"must differ from camera.eye, got both {list(eye)}")
    if np.linalg.norm(np.cross(f / np.linalg.norm(f), up)) < 1e-9 * max(1.0, float(np.linalg.norm(up))):
        raise ctx.fail("camera.up", f"must not be zero or parallel to target - eye, got {list(up)}")
    cam = look_at(eye, target, up, fov_y_deg=fov, width=width, height=height, near=near, far=far, dtype=dtype)
    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(cam)]
    if not all(np.all(np.isfinite(x)) for x in leaves if np.issubdtype(x.dtype, np.floating)):
        raise ctx.fail(
            path, f"is not finite in the scene's dtype {ctx.dtype.name} (eye, target too large or far apart)"
        )
    return cam


def _ao(ctx: _Ctx, v: Any) -> AOSettings:
    if v is None:
        return AOSettings()
    d = _mapping(ctx, v, "ao", (), ("samples", "max_distance", "seed"))
    samples = _integer(ctx, d["samples"], "ao.samples", 1, MAX_SAMPLES) if "samples" in d else 256
    md = d.get("max_distance")
    if md is not None:
        md = _positive(ctx, _number(ctx, md, "ao.max_distance"), "ao.max_distance")
    seed = _integer(ctx, d["seed"], "ao.seed", 0, 2**32 - 1) if "seed" in d else 0
    return AOSettings(samples=samples, max_distance=md, seed=seed)


def _texture(ctx: _Ctx, v: Any, path: str) -> TextureSpec:
    d = _mapping(ctx, v, path, (), ("pattern", "image", "scale", "filter", "wrap", "colors"))
    if ("pattern" in d) == ("image" in d):
        raise ctx.fail(path, "must have exactly one of 'pattern' or 'image'")
    pattern = image = None
    if "pattern" in d:
        pattern = _string(ctx, d["pattern"], _join(path, "pattern"))
        if pattern not in TEXTURE_PATTERNS:
            raise ctx.fail(_join(path, "pattern"), f"must be one of {list(TEXTURE_PATTERNS)}, got {pattern!r}")
    else:
        image = _file(ctx, d["image"], _join(path, "image"))
    scale = _pair(ctx, d["scale"], _join(path, "scale"), positive=True) if "scale" in d else (1.0, 1.0)
    spec = TextureSpec(pattern=pattern, image=image, scale=scale)
    filt = d.get("filter", spec.filter)
    if filt not in TEXTURE_FILTERS:
        raise ctx.fail(_join(path, "filter"), f"must be one of {list(TEXTURE_FILTERS)}, got {filt!r}")
    wrap = d.get("wrap", spec.wrap)
    if wrap not in TEXTURE_WRAPS:
        raise ctx.fail(_join(path, "wrap"), f"must be one of {list(TEXTURE_WRAPS)}, got {wrap!r}")
    colors = spec.colors
    if "colors" in d:
        items = _list(ctx, d["colors"], _join(path, "colors"), length=2)
        colors = tuple(_color(ctx, c, _join(_join(path, "colors"), i)) for i, c in enumerate(items))
    return TextureSpec(pattern=pattern, image=image, scale=scale, filter=filt, wrap=wrap, colors=colors)


def _effect(ctx: _Ctx, v: Any, path: str, with_offset: bool) -> DecalEffect:
    d = _mapping(ctx, v, path, ("width", "color"), ("offset",) if with_offset else ())
    width = _number(ctx, d["width"], _join(path, "width"))
    if width < 0 or (not with_offset and width == 0):
        raise ctx.fail(_join(path, "width"), f"must be {'>= 0' if with_offset else '> 0'}, got {width!r}")
    offset = _vector(ctx, d["offset"], _join(path, "offset"), 2) if "offset" in d else (0.0, 0.0)
    return DecalEffect(width=width, color=_color(ctx, d["color"], _join(path, "color")), offset=offset)


def _decal(ctx: _Ctx, v: Any, path: str) -> DecalSpec:
    keys = ("glyphs", "mask", "center", "size", "rotation_deg", "color", "outline", "glow", "shadow")
    d = _mapping(ctx, v, path, (), keys)
    if ("glyphs" in d) == ("mask" in d):
        raise ctx.fail(path, "must have exactly one of 'glyphs' or 'mask'")
    default = DecalSpec()
    return DecalSpec(
        glyphs=_string(ctx, d["glyphs"], _join(path, "glyphs")) if "glyphs" in d else None,
        mask=_file(ctx, d["mask"], _join(path, "mask")) if "mask" in d else None,
        center=_vector(ctx, d["center"], _join(path, "center"), 2) if "center" in d else default.center,
        size=_pair(ctx, d["size"], _join(path, "size"), positive=True) if "size" in d else default.size,
        rotation_deg=_number(ctx, d["rotation_deg"], _join(path, "rotation_deg")) if "rotation_deg" in d else 0.0,
        color=_color(ctx, d["color"], _join(path, "color")) if "color" in d else default.color,
        outline=_effect(ctx, d["outline"], _join(path, "outline"), False) if d.get("outline") is not None else None,
        glow=_effect(ctx, d["glow"], _join(path, "glow"), False) if d.get("glow") is not None else None,
        shadow=_effect(ctx, d["shadow"], _join(path, "shadow"), True) if d.get("shadow") is not None else None,
    )


# --- primitives -------------------------------------------------------------------------------


def _primitive(ctx: _Ctx, v: Any, path: str) -> dict[str, Any]:
    """Validate one primitive; returns its fields as float64 numpy arrays / specs."""
    if not isinstance(v, Mapping):
        raise ctx.fail(path, f"must be an object, got {type(v).__name__}")
    if "type" not in v:
        raise ctx.fail(_join(path, "type"), f"is missing (required; one of {list(PRIMITIVE_TYPES)})")
    kind = v["type"]
    if kind not in PRIMITIVE_TYPES:
        raise ctx.fail(_join(path, "type"), f"must be one of {list(PRIMITIVE_TYPES)}, got {kind!r}")
    required, optional = _PRIM_KEYS[kind]
    d = _mapping(ctx, v, path, required, optional + _COMMON)
    p = lambda key: _join(path, key)  # noqa: E731
    out: dict[str, Any] = {"type": kind}
    if kind == "sphere":
        out["center"] = np.array(_vector(ctx, d["center"], p("center"), 3))
        out["radius"] = _positive(ctx, _number(ctx, d["radius"], p("radius")), p("radius"))
    elif kind == "plane":
        out["point"] = np.array(_vector(ctx, d["point"], p("point"), 3))
        n = np.array(_vector(ctx, d["normal"], p("normal"), 3))
        norm = float(np.linalg.norm(n))
        if not norm > 1e-12 * max(1.0, float(np.max(np.abs(n)))) or norm == 0:
            raise ctx.fail(p("normal"), f"must be a non-zero vector, got {n.tolist()}")
        out["normal"] = n / norm
    elif kind == "box":
        lo = np.array(_vector(ctx, d["min"], p("min"), 3))
        hi = np.array(_vector(ctx, d["max"], p("max"), 3))
        for k in range(3):
            if not hi[k] > lo[k]:
                raise ctx.fail(_join(p("max"), k), f"must be > min[{k}] = {lo[k]!r}, got {hi[k]!r} (empty box)")
        out["min"], out["max"] = lo, hi
    else:
        if "file" in d:
            out["vertices"], out["faces"], out["uv"] = _mesh_from_file(ctx, d, path)
        else:
            for key in ("vertices", "faces"):
                if key not in d:
                    raise ctx.fail(p(key), "is missing (required unless the mesh has a 'file')")
            if "transform" in d:
                raise ctx.fail(p("transform"), "is only allowed with 'file'")
            out["vertices"], out["faces"], out["uv"] = _mesh_arrays(ctx, d, path)
    out["albedo"] = _color(ctx, d["albedo"], p("albedo")) if "albedo" in d else DEFAULT_ALBEDO
    out["texture"] = _texture(ctx, d["texture"], p("texture")) if d.get("texture") is not None else None
    out["decal"] = _decal(ctx, d["decal"], p("decal")) if d.get("decal") is not None else None
    return out


def _dense(v: Any, dtype: Any, shape_tail: tuple[int, ...], big: float = np.inf) -> np.ndarray | None:
    """``v`` as a numpy array of ``dtype`` with trailing shape ``shape_tail`` when it plainly is
    one (the fast path for large meshes), else ``None`` (the element-wise checks then say why)."""
    try:
        a = np.asarray(v)
    except (ValueError, TypeError, OverflowError):
        return None
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail or a.dtype == object:
        return None
    if np.issubdtype(dtype, np.integer):
        return a.astype(np.int64) if np.issubdtype(a.dtype, np.integer) and a.dtype != np.bool_ else None
    if a.dtype == np.bool_ or not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        return None
    a = a.astype(np.float64)
    return a if np.all(np.abs(a) <= big) else None


def _degenerate(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) bool: zero-area triangles (relative to their edge lengths)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    e1, e2 = b - a, c - a
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
    return ~(area2 > 1e-12 * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)) | (area2 == 0)


def _mesh_arrays(ctx: _Ctx, d: Mapping[str, Any], path: str):
    """Validate a mesh's vertices (V, 3), faces (F, 3) and optional uv (V, 2): vectorised when
    the data are plainly well-formed, element by element (to name the faulty entry) otherwise."""
    big = float(np.finfo(ctx.dtype).max)
    verts = _dense(d["vertices"], np.float64, (3,), big)
    faces = _dense(d["faces"], np.int64, (3,))
    uv = _dense(d["uv"], np.float64, (2,), big) if "uv" in d else None
    fast = verts is not None and faces is not None and len(verts) >= 3 and len(faces) >= 1
    fast = fast and ("uv" not in d or (uv is not None and len(uv) == len(verts)))
    if fast and np.all((faces >= 0) & (faces < len(verts))) and not np.any(_degenerate(verts, faces)):
        return verts, faces, uv
    return _mesh_slow(ctx, d, path)


def _mesh_from_file(ctx: _Ctx, d: Mapping[str, Any], path: str):
    p = lambda key: _join(path, key)  # noqa: E731
    for key in ("vertices", "faces", "uv"):
        if key in d:
            raise ctx.fail(p(key), "must not be given with 'file' (the file holds the mesh)")
    name = _string(ctx, d["file"], p("file"))
    full = Path(name) if Path(name).is_absolute() or ctx.base_dir is None else ctx.base_dir / name
    transform = None
    if "transform" in d:
        rows = _list(ctx, d["transform"], p("transform"), length=4)
        transform = [_vector(ctx, r, _join(p("transform"), i), 4) for i, r in enumerate(rows)]
    try:
        m = read_mesh(full, transform=transform)
    except (MeshFileError, ValueError) as e:
        msg = str(e).removeprefix("read_mesh: ")
        raise ctx.fail(p("file"), f"({name!r}): {msg}") from None
    big = float(np.finfo(ctx.dtype).max)
    if np.abs(m["vertices"]).max() > big:
        raise ctx.fail(p("file"), f"({name!r}): vertices are not finite in the scene's dtype {ctx.dtype.name}")
    return m["vertices"], m["faces"], m["uv"]


def _mesh_slow(ctx: _Ctx, d: Mapping[str, Any], path: str):
    p = lambda key: _join(path, key)  # noqa: E731
    out: dict[str, Any] = {}
    verts_in = _list(ctx, d["vertices"], p("vertices"), min_length=3)
    verts = np.array([_vector(ctx, x, _join(p("vertices"), i), 3) for i, x in enumerate(verts_in)])
    faces_in = _list(ctx, d["faces"], p("faces"), min_length=1)
    faces = []
    for i, face in enumerate(faces_in):
        fp = _join(p("faces"), i)
        idx = [_integer(ctx, x, _join(fp, k)) for k, x in enumerate(_list(ctx, face, fp, length=3))]
        for k, x in enumerate(idx):
            if not 0 <= x < len(verts):
                raise ctx.fail(_join(fp, k), f"must index vertices (0 <= i < {len(verts)}), got {x}")
        a, b, c = verts[idx]
        e1, e2 = b - a, c - a
        area2 = float(np.linalg.norm(np.cross(e1, e2)))
        if not area2 > 1e-12 * float(np.linalg.norm(e1) * np.linalg.norm(e2)) or area2 == 0:
            raise ctx.fail(fp, f"is a degenerate (zero-area) triangle {idx}")
        faces.append(idx)
    out["vertices"], out["faces"] = verts, np.array(faces, np.int64)
    out["uv"] = None
    if "uv" in d:
        uv_in = _list(ctx, d["uv"], p("uv"), length=len(verts))
        out["uv"] = np.array([_vector(ctx, x, _join(p("uv"), i), 2) for i, x in enumerate(uv_in)])
    return out["vertices"], out["faces"], out["uv"]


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
    ctx = _Ctx(fn, source, base_dir, check_files)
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
        cam = camera
    else:
        ctx.dtype = np.dtype(dtype or jnp.float32)
        cam = _camera(ctx, camera, dtype or jnp.float32)
        dtype = dtype or jnp.float32
    ctx.dtype = np.dtype(dtype)
    items = _list(ctx, primitives, "primitives")
    prims = [_primitive(ctx, q, f"primitives[{i}]") for i, q in enumerate(items)]
    settings = _ao(ctx, ao)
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
    ctx = _Ctx(fn, None, None, False)
    top = _mapping(ctx, d, "", ("camera", "primitives"), ("ao",))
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
    """Load a scene from a JSON file, or a built-in scene by name (``BUILTIN_SCENES``).

    A string that names an existing file is read as a file; otherwise it must be a built-in
    name. Relative image paths in the file are resolved against the file's folder and must
    exist. Any fault (bad JSON, unknown key, wrong type, missing field, degenerate primitive)
    raises :class:`SceneError` naming the file and the JSON path; nothing is half-loaded.
    """
    fn = "load_scene"
    if not isinstance(path_or_name, (str, os.PathLike)):
        raise TypeError(
            f"{fn}: path_or_name must be a path or a built-in scene name, got {type(path_or_name).__name__}"
        )
    path = Path(path_or_name)
    if not path.is_file():
        if isinstance(path_or_name, str) and path_or_name in BUILTIN_SCENES:
            return _load_file(builtin_scene_path(path_or_name), dtype=dtype, fn=fn, source=f"{path_or_name} (built-in)")
        raise SceneError(
            f"{fn}: {str(path_or_name)!r} is neither a scene file nor a built-in scene; "
            f"built-ins are {list(BUILTIN_SCENES)}"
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
    ctx = _Ctx(fn, source, path.parent, True)
    top = _mapping(ctx, d, "", ("camera", "primitives"), ("ao",))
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
    Returns the path written."""
    from jaxfx.io import atomic_write

    text = json.dumps(scene_to_dict(scene), indent=1) + "\n"
    return atomic_write(path, lambda f: f.write(text.encode("utf-8")), suffix=".json")
