"""Built-in scenes, reachable by name everywhere a scene path is accepted.

Each is a JSON scene file in ``jaxfx/scene/data`` (the interchange format, so an
independent renderer reads exactly the same geometry):

* ``sphere_on_plane``: a unit sphere resting on the z = 0 floor.
* ``corner``: two thin walls meeting at a right angle on the floor, and a box in the corner.
* ``cornell_box``: the Cornell box with its published dimensions (Cornell University Program
  of Computer Graphics, "Cornell Box Data": floor, ceiling, back, red left and green right
  walls, short and tall blocks, in millimetres, y up; camera at (278, 273, -800) looking
  along +z, focal length 35 mm on a 25 mm film, i.e. fov_y = 2 atan(12.5/35) = 39.31°).
  The light is left out (AO needs no emitter, and the published light quad is coplanar
  with the ceiling). Albedos are the usual RGB approximations of the measured spectra.
* ``stress``: thin occluders (a fence of 2 cm slats, a 1 cm table top 30 cm above the floor,
  a thin pole, a zero-thickness sheet), contact gaps (a sphere 1 cm above the floor, a
  narrow crevice, a half-sunk box) and strong depth discontinuities (a small sphere near the
  camera in front of far objects, far shapes against the sky); 19 primitives of all kinds.
* ``textured``: a checker floor with a glyph decal (outline), a striped sphere, a grid box and
  a sign (a mesh quad with uv) carrying a glyph decal with glow and drop shadow.

Procedural (:mod:`jaxfx.scene.procedural`): ``random:N``, one fixed random scene of floors,
walls, boxes, slabs and spheres per seed ``N`` (:func:`random_scene`), the fit's varied scenes.

Made in code (no file, no download): :func:`sphere_mesh` (a tessellated, optionally bumpy
sphere of ``12 n²`` triangles) and :func:`mesh_scene` (that mesh, 101,568 triangles by default,
over a floor), for the BVH's tests and benchmark.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxfx.scene.primitives import Scene
from jaxfx.scene.procedural import random_scene_dict
from jaxfx.scene.schema import BUILTIN_SCENES, builtin_scene_path, load_scene, make_scene, scene_from_dict

__all__ = ["BUILTIN_SCENES", "builtin_scene", "builtin_scene_path", "random_scene", "sphere_mesh", "mesh_scene"]


def builtin_scene(name: str, *, dtype: Any = None) -> Scene:
    """The built-in scene ``name`` (one of ``BUILTIN_SCENES``) as a :class:`Scene`.

    Args:
        name: one of ``BUILTIN_SCENES``.
        dtype: floating dtype of the scene's arrays (default float32).

    Returns:
        The scene, as :func:`jaxfx.scene.load_scene` gives it.

    Raises:
        ValueError: ``name`` is not a built-in scene.
    """
    builtin_scene_path(name)  # validates the name with this function's message
    return load_scene(name, dtype=dtype)


def random_scene(seed: int, *, size: int = 256, dtype: Any = None) -> Scene:
    """The procedural scene ``random:<seed>`` (see
    :func:`jaxfx.scene.procedural.random_scene_dict`) as a :class:`Scene`.

    Args:
        seed: the scene's number (int >= 0); the same seed gives the same scene.
        size: image width and height (pixels).
        dtype: floating dtype of the scene's arrays (default float32).

    Returns:
        The scene; ``load_scene(f"random:{seed}")`` gives the same one at size 256.

    Raises:
        ValueError: ``seed`` or ``size`` out of range.
    """
    return scene_from_dict(random_scene_dict(seed, size=size), dtype=dtype)


def sphere_mesh(resolution: int, *, radius: float = 1.0, amplitude: float = 0.0, center: Any = (0.0, 0.0, 0.0)):
    """A closed triangle mesh of a sphere, optionally with a bumpy surface, made in code.

    The six faces of a cube, each an ``resolution x resolution`` grid of quads split into two
    triangles (``12 resolution²`` triangles, e.g. 101,568 for the default 92), projected onto the
    sphere and moved radially by ``amplitude * radius * b(n)`` where ``b`` is a fixed sum of three
    sinusoids of the unit normal ``n`` (``|b| <= 1``). Triangles wind counter-clockwise seen from
    outside.

    Args:
        resolution: quads along a cube edge (>= 1).
        radius: sphere radius (world units, > 0).
        amplitude: relative height of the bumps (``0`` = a tessellated sphere; ``< 1``).
        center: (3,) centre.

    Returns:
        ``(vertices, faces)``: float64 (V, 3) and int64 (F, 3) numpy arrays.

    Raises:
        ValueError: an argument is out of range.
    """
    if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 1:
        raise ValueError(f"sphere_mesh: resolution must be an int >= 1, got {resolution!r}")
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"sphere_mesh: radius must be finite and > 0, got {radius!r}")
    if not (np.isfinite(amplitude) and 0 <= amplitude < 1):
        raise ValueError(f"sphere_mesh: amplitude must be in [0, 1), got {amplitude!r}")
    n = resolution
    g = np.linspace(-1.0, 1.0, n + 1)
    a, b = np.meshgrid(g, g, indexing="ij")
    one = np.ones_like(a)
    pts, tris = [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            p = np.empty(a.shape + (3,))
            p[..., axis] = sign * one
            p[..., (axis + 1) % 3] = a
            p[..., (axis + 2) % 3] = b * sign
            base = sum(len(x) for x in pts)
            pts.append(p.reshape(-1, 3))
            i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
            q = (base + i * (n + 1) + j).ravel()
            tris.append(np.stack([q, q + n + 1, q + n + 2], 1))
            tris.append(np.stack([q, q + n + 2, q + 1], 1))
    pts = np.concatenate(pts)
    faces = np.concatenate(tris)
    key = np.round(pts * (4 * n)).astype(np.int64)  # cube grid points are multiples of 2/n
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    unit = pts[first] / np.linalg.norm(pts[first], axis=1, keepdims=True)
    faces = inverse.reshape(-1)[faces]
    bumps = np.sin(7.0 * unit[:, 0] + 1.0) * np.sin(5.0 * unit[:, 1] + 2.0) * np.sin(
        6.0 * unit[:, 2] + 0.5
    ) * 0.6 + 0.4 * np.sin(19.0 * unit[:, 0] + 23.0 * unit[:, 1] + 29.0 * unit[:, 2])
    verts = np.asarray(center, np.float64) + unit * (radius * (1.0 + amplitude * bumps))[:, None]
    e1, e2 = verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]]
    outward = np.einsum("ij,ij->i", np.cross(e1, e2), verts[faces[:, 0]] - np.asarray(center, np.float64)) > 0
    faces = np.where(outward[:, None], faces, faces[:, ::-1])
    return verts, faces.astype(np.int64)


def mesh_scene(*, resolution: int = 92, size: int = 128, amplitude: float = 0.08, dtype: Any = None) -> Scene:
    """A built-in scene made in code: a bumpy sphere mesh (:func:`sphere_mesh`, radius 1, centre
    ``(0, 0, 1.05)``, ``12 resolution²`` triangles; 101,568 by default) over the floor ``z = 0``,
    seen from ``(2.6, -3.4, 2.4)`` looking at ``(0, 0, 0.8)`` with a 45° field of view.

    Args:
        resolution: quads along a cube edge of the sphere mesh (>= 1).
        size: image width and height (pixels).
        amplitude: relative bump height (see :func:`sphere_mesh`).
        dtype: floating dtype of the scene (default float32).

    Returns:
        The :class:`Scene` (a floor plane and one mesh primitive).

    Raises:
        ValueError: an argument is out of range.
    """
    from jaxfx.scene.primitives import mesh, plane

    verts, faces = sphere_mesh(resolution, amplitude=amplitude, center=(0.0, 0.0, 1.05))
    cam = {"eye": [2.6, -3.4, 2.4], "target": [0.0, 0.0, 0.8], "fov_y_deg": 45.0, "width": size, "height": size}
    return make_scene(cam, [plane([0, 0, 0], [0, 0, 1]), mesh(verts, faces, albedo=[0.7, 0.6, 0.5])], dtype=dtype)
