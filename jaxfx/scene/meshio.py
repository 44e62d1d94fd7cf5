"""Triangle meshes from files (OBJ, PLY, STL, glTF / GLB) through trimesh, as scene primitives.

In a scene file: ``{"type": "mesh", "file": "bunny.ply", "transform": [[...4 numbers...] x 4]}``
(the path relative to the scene file's folder; ``transform`` an optional 4 x 4 affine matrix
applied to the vertices as column vectors, ``p' = M[:3, :3] p + M[:3, 3]``, last row
``[0, 0, 0, 1]``). In code: :func:`mesh_file` gives that dict, :func:`read_mesh` the arrays.

trimesh is an optional dependency (the ``mesh`` extra): it is imported only when a mesh file is
read. Faces with more than three corners are triangulated by trimesh; per-vertex uv is kept
when the file has one uv per vertex (OBJ ``vt``, PLY ``s``/``t``, glTF ``TEXCOORD_0``). A glTF
file with several meshes is flattened into one (its node transforms applied).

Every fault names the file: missing, unreadable, no triangles, non-finite vertices, faces that
index no vertex, zero-area triangles.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["MESH_SUFFIXES", "MeshFileError", "read_mesh", "mesh_file"]

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".gltf", ".glb")


class MeshFileError(ValueError):
    """A mesh file that cannot be used; the message names the file and what is wrong."""


def _check_transform(fn: str, transform: Any) -> np.ndarray | None:
    if transform is None:
        return None
    try:
        m = np.asarray(transform, np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{fn}: transform must be a 4 x 4 matrix of numbers, got {transform!r} ({e})") from None
    if m.shape != (4, 4):
        raise ValueError(f"{fn}: transform must be a 4 x 4 matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{fn}: transform must be finite, got {m.tolist()}")
    if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{fn}: transform's last row must be [0, 0, 0, 1] (affine), got {m[3].tolist()}")
    if abs(np.linalg.det(m[:3, :3])) < 1e-300:
        raise ValueError(f"{fn}: transform must be invertible, got {m.tolist()}")
    return m


def read_mesh(path: str | os.PathLike, *, transform: Any = None) -> dict[str, np.ndarray | None]:
    """Read a triangle mesh file with trimesh.

    Args:
        path: an OBJ, PLY, STL, glTF or GLB file.
        transform: optional 4 x 4 affine matrix applied to the vertices (column vectors).

    Returns:
        ``{"vertices": (V, 3) float64, "faces": (F, 3) int64, "uv": (V, 2) float64 or None}``.

    Raises:
        MeshFileError: the file is missing, unreadable, has no triangles, non-finite vertices,
            faces indexing no vertex or zero-area triangles (the message names the file).
        ValueError: ``transform`` is not a finite invertible 4 x 4 affine matrix.
        ImportError: trimesh is not installed (``pip install jaxfx[mesh]``).
    """
    fn = "read_mesh"
    m = _check_transform(fn, transform)
    p = Path(path)
    if not p.is_file():
        raise MeshFileError(f"{fn}: {str(p)!r}: no such mesh file")
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise MeshFileError(
            f"{fn}: {str(p)!r}: unknown mesh format {p.suffix!r}; expected one of {list(MESH_SUFFIXES)}"
        )
    try:
        import trimesh
    except ImportError as e:  # pragma: no cover - trimesh is installed where the tests run
        raise ImportError(f"{fn}: reading {str(p)!r} needs trimesh: pip install 'jaxfx[mesh]'") from e
    try:
        loaded = trimesh.load(str(p), force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds (ValueError, KeyError, struct.error, ...)
        raise MeshFileError(f"{fn}: {str(p)!r} could not be read as a mesh: {type(e).__name__}: {e}") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshFileError(f"{fn}: {str(p)!r} holds no triangles (got {type(loaded).__name__})")
    verts = np.asarray(loaded.vertices, np.float64).reshape(-1, 3)
    faces = np.asarray(loaded.faces, np.int64).reshape(-1, 3)
    if len(faces) == 0 or len(verts) < 3:
        raise MeshFileError(f"{fn}: {str(p)!r} holds no triangles ({len(verts)} vertices, {len(faces)} faces)")
    bad = ~np.all(np.isfinite(verts), axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise MeshFileError(
            f"{fn}: {str(p)!r}: {int(bad.sum())} vertices are not finite (the first is vertex {i}: {verts[i].tolist()})"
        )
    if faces.min() < 0 or faces.max() >= len(verts):
        raise MeshFileError(f"{fn}: {str(p)!r}: faces index vertices outside 0..{len(verts) - 1}")
    uv = getattr(loaded.visual, "uv", None)
    uv = None if uv is None else np.asarray(uv, np.float64)
    if uv is not None and (uv.shape != (len(verts), 2) or not np.all(np.isfinite(uv))):
        uv = None
    if m is not None:
        verts = verts @ m[:3, :3].T + m[:3, 3]
        if not np.all(np.isfinite(verts)):
            raise MeshFileError(f"{fn}: {str(p)!r}: the transform makes vertices non-finite")
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    e1, e2 = b - a, c - a
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
    degenerate = ~(area2 > 1e-12 * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)) | (area2 == 0)
    if degenerate.any():
        i = int(np.argmax(degenerate))
        raise MeshFileError(
            f"{fn}: {str(p)!r}: {int(degenerate.sum())} of {len(faces)} triangles are degenerate (zero area; "
            f"the first is face {i}: {faces[i].tolist()}); remove them, e.g. with trimesh's "
            f"update_faces(nondegenerate_faces())"
        )
    return {"vertices": verts, "faces": faces, "uv": uv}


def mesh_file(
    file: str | os.PathLike, *, transform: Any = None, albedo: Any = None, texture: Any = None, decal: Any = None
) -> dict[str, Any]:
    """The scene-format dict of a mesh read from ``file`` (pass it to :func:`jaxfx.scene.make_scene`).

    Args:
        file: an OBJ, PLY, STL, glTF or GLB path (relative paths: to the current folder in
            ``make_scene``, to the scene file's folder in a saved scene).
        transform: optional 4 x 4 affine matrix (nested lists or an array).
        albedo, texture, decal: as for the other primitive helpers.

    Returns:
        ``{"type": "mesh", "file": ..., "transform": ...}`` plus the optional keys given.

    Raises:
        ValueError: ``transform`` is not a finite invertible 4 x 4 affine matrix.
    """
    d: dict[str, Any] = {"type": "mesh", "file": str(file)}
    m = _check_transform("mesh_file", transform)
    if m is not None:
        d["transform"] = m.tolist()
    if albedo is not None:
        d["albedo"] = [float(x) for x in np.asarray(albedo, np.float64).reshape(-1)]
    if texture is not None:
        d["texture"] = dict(texture)
    if decal is not None:
        d["decal"] = dict(decal)
    return d
