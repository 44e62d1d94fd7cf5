"""Validators of the scene format's sections (docs/design.md#scene-format), private to
:mod:`jaxfx.scene`: camera, ao, primitive fields, meshes, textures and decals, and the limits
(image sides, sample counts, numbers finite in the scene's dtype).

Each validator takes a :class:`Context` (who reports, from which file, in which dtype) and the
parsed JSON value at a path, and returns checked Python / numpy values or raises
:class:`SceneError` naming that path. :mod:`jaxfx.scene.schema` builds scenes from the results;
this module imports neither ``schema`` nor anything above it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxfx.camera import Camera, look_at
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
    TextureSpec,
)

__all__ = [
    "SceneError",
    "Context",
    "DEFAULT_ALBEDO",
    "MAX_SIDE",
    "validate_document",
    "validate_camera",
    "validate_ao",
    "validate_primitive",
    "validate_primitives",
]

DEFAULT_ALBEDO = (0.8, 0.8, 0.8)
"""RGB of a primitive without ``"albedo"``."""
MAX_SIDE = 65536
"""Largest camera width / height a scene file may ask for (the frame's memory is checked again
against the machine's when it is traced)."""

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

    __module__ = "jaxfx.scene.schema"  # its public home: reprs and pickles name schema, as before the split

    def __init__(self, message: str, path: str = ""):
        super().__init__(message)
        self.path = path


class Context:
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


def _mapping(ctx: Context, v: Any, path: str, required: Sequence[str], optional: Sequence[str]) -> Mapping[str, Any]:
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


def _number(ctx: Context, v: Any, path: str) -> float:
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


def _integer(ctx: Context, v: Any, path: str, minimum: int | None = None, maximum: int = 2**31 - 1) -> int:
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


def _string(ctx: Context, v: Any, path: str) -> str:
    if not isinstance(v, str) or not v:
        raise ctx.fail(path, f"must be a non-empty string, got {v!r}")
    return v


def _list(ctx: Context, v: Any, path: str, length: int | None = None, min_length: int = 0) -> Sequence[Any]:
    if not isinstance(v, (list, tuple)):
        raise ctx.fail(path, f"must be a list, got {type(v).__name__}")
    if length is not None and len(v) != length:
        raise ctx.fail(path, f"must have {length} entries, got {len(v)}")
    if len(v) < min_length:
        raise ctx.fail(path, f"must have at least {min_length} entries, got {len(v)}")
    return v


def _vector(ctx: Context, v: Any, path: str, n: int) -> tuple[float, ...]:
    items = _list(ctx, v, path, length=n)
    return tuple(_number(ctx, x, _join(path, i)) for i, x in enumerate(items))


def _positive(ctx: Context, x: float, path: str) -> float:
    if not x > 0:
        raise ctx.fail(path, f"must be > 0, got {x!r}")
    return x


def _color(ctx: Context, v: Any, path: str) -> tuple[float, float, float]:
    c = _vector(ctx, v, path, 3)
    for i, x in enumerate(c):
        if not 0.0 <= x <= 1.0:
            raise ctx.fail(_join(path, i), f"must be in [0, 1], got {x!r}")
    return c  # type: ignore[return-value]


def _pair(ctx: Context, v: Any, path: str, positive: bool) -> tuple[float, float]:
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


def _file(ctx: Context, v: Any, path: str) -> str:
    name = _string(ctx, v, path)
    if ctx.check_files:
        full = Path(name) if Path(name).is_absolute() or ctx.base_dir is None else ctx.base_dir / name
        if not full.is_file():
            raise ctx.fail(path, f"names a file that does not exist: {str(full)!r}")
        # absolute: a scene loaded by a relative path must not depend on the working folder
        # (save_scene writes the path relative to the new file's folder again)
        return str(full.resolve())
    return name


# --- camera, ao, texture, decal -------------------------------------------------------------


def validate_camera(ctx: Context, v: Any, dtype: Any) -> Camera:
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


def validate_ao(ctx: Context, v: Any) -> AOSettings:
    if v is None:
        return AOSettings()
    d = _mapping(ctx, v, "ao", (), ("samples", "max_distance", "seed"))
    samples = _integer(ctx, d["samples"], "ao.samples", 1, MAX_SAMPLES) if "samples" in d else 256
    md = d.get("max_distance")
    if md is not None:
        md = _positive(ctx, _number(ctx, md, "ao.max_distance"), "ao.max_distance")
    seed = _integer(ctx, d["seed"], "ao.seed", 0, 2**32 - 1) if "seed" in d else 0
    return AOSettings(samples=samples, max_distance=md, seed=seed)


def _texture(ctx: Context, v: Any, path: str) -> TextureSpec:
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


def _effect(ctx: Context, v: Any, path: str, with_offset: bool) -> DecalEffect:
    d = _mapping(ctx, v, path, ("width", "color"), ("offset",) if with_offset else ())
    width = _number(ctx, d["width"], _join(path, "width"))
    if width < 0 or (not with_offset and width == 0):
        raise ctx.fail(_join(path, "width"), f"must be {'>= 0' if with_offset else '> 0'}, got {width!r}")
    offset = _vector(ctx, d["offset"], _join(path, "offset"), 2) if "offset" in d else (0.0, 0.0)
    return DecalEffect(width=width, color=_color(ctx, d["color"], _join(path, "color")), offset=offset)


def _decal(ctx: Context, v: Any, path: str) -> DecalSpec:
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


def validate_primitive(ctx: Context, v: Any, path: str) -> dict[str, Any]:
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
        _check_edges(ctx, out["vertices"], out["faces"], p("file" if "file" in d else "vertices"))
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


def _check_edges(ctx: Context, verts: np.ndarray, faces: np.ndarray, path: str) -> None:
    """Every triangle's edges finite in the scene's dtype: the intersection tests and the BVH
    work on edge vectors, and vertices near the largest float (each finite) can be an edge
    apart that is not (the BVH builder had failed with its own error)."""
    big = float(np.finfo(ctx.dtype).max)
    v = np.asarray(verts, np.float64)[np.asarray(faces)]
    span = max(float(np.max(np.abs(v[:, 1] - v[:, 0]))), float(np.max(np.abs(v[:, 2] - v[:, 0]))))
    if not span <= big:
        raise ctx.fail(
            path, f"has a triangle whose edges are not finite in the scene's dtype {ctx.dtype.name} (|edge| {span:.3g})"
        )


def _mesh_arrays(ctx: Context, d: Mapping[str, Any], path: str):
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


def _mesh_from_file(ctx: Context, d: Mapping[str, Any], path: str):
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


def _mesh_slow(ctx: Context, d: Mapping[str, Any], path: str):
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


def validate_document(ctx: Context, v: Any) -> Mapping[str, Any]:
    """The top level of a scene document: an object with ``camera``, ``primitives`` and an
    optional ``ao`` (their contents are checked by the other validators)."""
    return _mapping(ctx, v, "", ("camera", "primitives"), ("ao",))


def validate_primitives(ctx: Context, v: Any) -> list[dict[str, Any]]:
    """The ``primitives`` list: each entry through :func:`validate_primitive`."""
    items = _list(ctx, v, "primitives")
    return [validate_primitive(ctx, q, f"primitives[{i}]") for i, q in enumerate(items)]
