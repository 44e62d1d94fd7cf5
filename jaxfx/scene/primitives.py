"""The ``Scene`` pytree: a camera, analytic primitives, per-primitive albedo and optional
texture / decal settings.

Primitive kinds (docs/design.md#scene-format), all two-sided, in world units:

* ``sphere``: ``center`` (3,), ``radius`` > 0.
* ``plane``: infinite, ``point`` (3,) on it and unit ``normal`` (3,).
* ``box``: axis-aligned, ``min`` < ``max`` componentwise.
* ``mesh``: triangles ``faces`` (F, 3) indexing ``vertices`` (V, 3), optional per-vertex ``uv``.

Primitives are numbered in the order they were given (``prim_id`` in the G-buffer); a mesh is
one primitive however many triangles it has. The scene stores each kind as a structure of
arrays (one array per field, one row per primitive), which is what the ray tracer loops over.

Surface uv (what a texture or decal is placed in), one rule per kind:

* sphere: ``u = 1/2 + atan2(n_y, n_x) / 2π``, ``v = atan2(sqrt(n_x² + n_y²), n_z) / π``
  with ``n`` the unit outward normal (``v = 0`` at the +z pole);
* plane: world-unit coordinates ``(u, v) = ((p - point)·t1, (p - point)·t2)`` in the tangent
  frame ``t1 = normalize(e × n)``, ``t2 = n × t1``, where ``e = +y`` unless ``|n_y| > 0.9``, then
  ``e = +z`` (a floor with normal +z gets ``u = x - point_x``, ``v = y - point_y``);
* box: on a face perpendicular to axis ``k`` the other axes ``a = (k+1) mod 3``,
  ``b = (k+2) mod 3`` give ``u = (p_a - min_a)/(max_a - min_a)``, ``v = (p_b - min_b)/(max_b - min_b)``;
* mesh: the per-vertex ``uv`` interpolated barycentrically, or without it the barycentric
  coordinates ``(b1, b2)`` of ``p = (1 - b1 - b2) v0 + b1 v1 + b2 v2`` in each triangle.

Build scenes from JSON with :func:`jaxfx.scene.scene_from_dict` / ``load_scene``, or in code
with :func:`jaxfx.scene.make_scene` and the primitive helpers :func:`sphere`, :func:`plane`,
:func:`box`, :func:`mesh`, which return the same dicts the JSON format holds. This module is
the leaf of the package: it imports nothing from ``schema``, ``library`` or ``raytrace``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import equinox as eqx
import jax
import numpy as np

from jaxfx.camera import Camera
from jaxfx.texture import FILTERS as TEXTURE_FILTERS
from jaxfx.texture import WRAPS as TEXTURE_WRAPS

__all__ = [
    "Scene",
    "AOSettings",
    "TextureSpec",
    "DecalSpec",
    "DecalEffect",
    "PRIMITIVE_TYPES",
    "MAX_SAMPLES",
    "TEXTURE_PATTERNS",
    "TEXTURE_FILTERS",
    "TEXTURE_WRAPS",
    "sphere",
    "plane",
    "box",
    "mesh",
    "texture_image",
]

PRIMITIVE_TYPES = ("sphere", "plane", "box", "mesh")
MAX_SAMPLES = 2**24
"""Most AO rays per pixel (the scene file's ``ao.samples`` and ``ambient_occlusion``'s limit)."""
TEXTURE_PATTERNS = ("checker", "grid", "stripes")


@dataclasses.dataclass(frozen=True)
class AOSettings:
    """The scene file's ``"ao"`` block: default ray-traced AO settings.

    ``samples`` rays per pixel, ``max_distance`` (world units, ``None`` = unbounded) and the
    PRNG ``seed``. Used by ``jaxfx render`` when no command-line value is given.
    """

    samples: int = 256
    max_distance: float | None = None
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class TextureSpec:
    """A primitive's texture: a built-in ``pattern`` (one of ``TEXTURE_PATTERNS``) or an
    ``image`` path (exactly one of them), sampled at ``uv * scale`` with ``filter`` and
    ``wrap`` (the names of :func:`jaxfx.texture.sample`). The shaded colour is
    ``albedo * texture``. ``colors`` are the two RGB colours of a pattern (ignored for images).
    """

    pattern: str | None = "checker"
    image: str | None = None
    scale: tuple[float, float] = (1.0, 1.0)
    filter: str = "linear"
    wrap: str = "repeat"
    colors: tuple[tuple[float, float, float], tuple[float, float, float]] = ((1.0, 1.0, 1.0), (0.25, 0.25, 0.25))


@dataclasses.dataclass(frozen=True)
class DecalEffect:
    """An SDF decal effect (outline, glow or drop shadow): ``width`` (uv units of the
    primitive), ``color`` (RGB in [0, 1]) and, for shadows, ``offset`` (uv units)."""

    width: float
    color: tuple[float, float, float]
    offset: tuple[float, float] = (0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class DecalSpec:
    """A decal drawn from a signed distance field on a primitive (docs/design.md#scene-format).

    The SDF source is ``glyphs`` (a text string of built-in glyphs) or a ``mask`` image path
    (exactly one of them). It is placed in the primitive's uv: centred at ``center``, spanning
    ``size`` (uv units), rotated by ``rotation_deg`` counter-clockwise, drawn in ``color``
    (RGB in [0, 1]); ``outline``, ``glow`` and ``shadow`` are optional effects.
    """

    glyphs: str | None = None
    mask: str | None = None
    center: tuple[float, float] = (0.5, 0.5)
    size: tuple[float, float] = (0.5, 0.5)
    rotation_deg: float = 0.0
    color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    outline: DecalEffect | None = None
    glow: DecalEffect | None = None
    shadow: DecalEffect | None = None


class Scene(eqx.Module):
    """A scene as a pytree: camera, primitives (structure of arrays), albedo, settings.

    Array fields (float dtype of the scene, world units; ``N*`` counts per kind):

    * ``sphere_center`` (Ns, 3), ``sphere_radius`` (Ns,), ``sphere_id`` (Ns,) int32;
    * ``plane_point`` (Np, 3), ``plane_normal`` (Np, 3) unit, ``plane_id`` (Np,) int32;
    * ``box_min`` (Nb, 3), ``box_max`` (Nb, 3), ``box_id`` (Nb,) int32;
    * ``mesh_vertices`` (Nv, 3) of all meshes, ``vertex_id`` (Nv,) int32 the mesh each
      belongs to; ``tri_faces`` (Nt, 3) int32 rows of ``mesh_vertices``; ``tri_uv`` (Nt, 3, 2)
      uv at each triangle corner; ``tri_id`` (Nt,) int32;
    * ``albedo`` (P, 3) RGB in [0, 1] per primitive;
    * ``bvh``: the :class:`jaxfx.scene.bvh.BVH` over the spheres, boxes and triangles (its
      topology; the boxes are refitted from the arrays above at every trace), ``None`` for a
      scene of planes only.

    ``*_id`` is the primitive's index in the scene's primitive list. Static fields:
    ``kinds`` (P,) the kind of each primitive, ``textures`` / ``decals`` (P,) a
    :class:`TextureSpec` / :class:`DecalSpec` or ``None`` each, ``mesh_uv`` (P,) whether a mesh
    primitive came with per-vertex uv, and ``ao`` the :class:`AOSettings`.

    The array fields can be differentiated (e.g. depth with respect to a sphere centre with
    ``equinox.filter_grad``). Build one with :func:`make_scene` or ``scene_from_dict``.
    """

    camera: Camera
    sphere_center: jax.Array
    sphere_radius: jax.Array
    sphere_id: jax.Array
    plane_point: jax.Array
    plane_normal: jax.Array
    plane_id: jax.Array
    box_min: jax.Array
    box_max: jax.Array
    box_id: jax.Array
    mesh_vertices: jax.Array
    vertex_id: jax.Array
    tri_faces: jax.Array
    tri_uv: jax.Array
    tri_id: jax.Array
    albedo: jax.Array
    bvh: Any
    kinds: tuple[str, ...] = eqx.field(static=True)
    textures: tuple[TextureSpec | None, ...] = eqx.field(static=True)
    decals: tuple[DecalSpec | None, ...] = eqx.field(static=True)
    mesh_uv: tuple[bool, ...] = eqx.field(static=True)
    ao: AOSettings = eqx.field(static=True)

    @property
    def num_primitives(self) -> int:
        """Number of primitives (a mesh counts once)."""
        return len(self.kinds)

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)`` of the camera."""
        return self.camera.shape

    @property
    def dtype(self) -> Any:
        """The scene's floating dtype (that of the camera)."""
        return self.camera.eye.dtype


def _vec(v: Any) -> list[float]:
    return [float(x) for x in np.asarray(v, np.float64).reshape(-1)]


def _extras(albedo: Any, texture: Any, decal: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if albedo is not None:
        out["albedo"] = _vec(albedo)
    if texture is not None:
        out["texture"] = dict(texture)
    if decal is not None:
        out["decal"] = dict(decal)
    return out


def sphere(center: Any, radius: float, *, albedo: Any = None, texture: Any = None, decal: Any = None) -> dict[str, Any]:
    """The scene-format dict of a sphere (world units); pass it to :func:`make_scene`."""
    return {"type": "sphere", "center": _vec(center), "radius": float(radius), **_extras(albedo, texture, decal)}


def plane(point: Any, normal: Any, *, albedo: Any = None, texture: Any = None, decal: Any = None) -> dict[str, Any]:
    """The scene-format dict of an infinite plane through ``point`` with ``normal``."""
    return {"type": "plane", "point": _vec(point), "normal": _vec(normal), **_extras(albedo, texture, decal)}


def box(min: Any, max: Any, *, albedo: Any = None, texture: Any = None, decal: Any = None) -> dict[str, Any]:  # noqa: A002
    """The scene-format dict of an axis-aligned box with corners ``min`` < ``max``."""
    return {"type": "box", "min": _vec(min), "max": _vec(max), **_extras(albedo, texture, decal)}


def mesh(
    vertices: Any, faces: Any, *, uv: Any = None, albedo: Any = None, texture: Any = None, decal: Any = None
) -> dict[str, Any]:
    """The scene-format dict of a triangle mesh: ``vertices`` (V, 3), ``faces`` (F, 3) int,
    optional per-vertex ``uv`` (V, 2)."""
    d: dict[str, Any] = {
        "type": "mesh",
        "vertices": np.asarray(vertices, np.float64).tolist(),
        "faces": np.asarray(faces, np.int64).tolist(),
    }
    if uv is not None:
        d["uv"] = np.asarray(uv, np.float64).tolist()
    return {**d, **_extras(albedo, texture, decal)}


def texture_image(spec: TextureSpec, *, size: int = 256) -> np.ndarray:
    """The texture image of ``spec`` as float32 RGB ``(size, size, 3)`` in [0, 1] for a
    built-in pattern, or the file's pixels (``(H, W, C)``, via :func:`jaxfx.io.read_image`)
    for an image texture.

    Patterns over one texture period (uv in [0, 1)): ``checker`` 8 x 8 squares alternating
    ``colors[0]`` / ``colors[1]`` starting with ``colors[0]`` at uv (0, 0); ``grid`` ``colors[1]``
    lines one texel wide every ``size / 8`` texels on ``colors[0]``; ``stripes`` 8 vertical
    stripes (along u).
    """
    if not isinstance(spec, TextureSpec):
        raise TypeError(f"texture_image: spec must be a TextureSpec, got {type(spec).__name__}")
    if spec.image is not None:
        from jaxfx.io import read_image

        img = read_image(spec.image)
        return img[..., None] if img.ndim == 2 else img
    if isinstance(size, bool) or not isinstance(size, int) or size < 8 or size % 8:
        raise ValueError(f"texture_image: size must be a multiple of 8 >= 8, got {size!r}")
    i, j = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    cell = size // 8
    if spec.pattern == "checker":
        second = ((i // cell) + (j // cell)) % 2 == 1
    elif spec.pattern == "grid":
        second = (i % cell == 0) | (j % cell == 0)
    else:  # stripes
        second = (j // cell) % 2 == 1
    c0, c1 = (np.asarray(c, np.float32) for c in spec.colors)
    return np.where(second[..., None], c1, c0).astype(np.float32)
