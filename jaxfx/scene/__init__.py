"""Scenes, the JSON interchange format, and the pure-JAX ray tracer that gives G-buffers and
ray-traced ground-truth ambient occlusion (docs/design.md#scene-format, docs/references.md#ambient-occlusion,
docs/references.md#ray-tracing).

    scene = load_scene("sphere_on_plane")          # a built-in name or a JSON path
    gb = trace_gbuffer(scene)                       # GBuffer (H, W) of the camera
    ao, err = ambient_occlusion(jax.random.key(0), scene, gb, samples=256)
"""

from jaxfx.scene.library import BUILTIN_SCENES, builtin_scene, builtin_scene_path, mesh_scene, random_scene, sphere_mesh
from jaxfx.scene.meshio import MESH_SUFFIXES, MeshFileError, mesh_file, read_mesh
from jaxfx.scene.primitives import (
    PRIMITIVE_TYPES,
    TEXTURE_FILTERS,
    TEXTURE_PATTERNS,
    TEXTURE_WRAPS,
    AOSettings,
    DecalEffect,
    DecalSpec,
    Scene,
    TextureSpec,
    box,
    mesh,
    plane,
    sphere,
    texture_image,
)
from jaxfx.scene.procedural import RANDOM_PREFIX, expand_scene_names, random_scene_dict
from jaxfx.scene.raytrace import (
    AO_BATCH,
    BVH_CUTOVER,
    BVH_CUTOVER_GBUFFER,
    SAMPLERS,
    ambient_occlusion,
    ao_ray_offset,
    gbuffer,
    occluded,
    trace_gbuffer,
)
from jaxfx.scene.schema import SceneError, load_scene, make_scene, save_scene, scene_from_dict, scene_to_dict

__all__ = [
    "Scene",
    "AOSettings",
    "TextureSpec",
    "DecalSpec",
    "DecalEffect",
    "SceneError",
    "MeshFileError",
    "MESH_SUFFIXES",
    "read_mesh",
    "mesh_file",
    "PRIMITIVE_TYPES",
    "TEXTURE_PATTERNS",
    "TEXTURE_FILTERS",
    "TEXTURE_WRAPS",
    "BUILTIN_SCENES",
    "SAMPLERS",
    "sphere",
    "plane",
    "box",
    "mesh",
    "make_scene",
    "texture_image",
    "scene_from_dict",
    "scene_to_dict",
    "load_scene",
    "save_scene",
    "builtin_scene",
    "builtin_scene_path",
    "sphere_mesh",
    "mesh_scene",
    "random_scene",
    "random_scene_dict",
    "expand_scene_names",
    "RANDOM_PREFIX",
    "trace_gbuffer",
    "gbuffer",
    "ambient_occlusion",
    "occluded",
    "AO_BATCH",
    "BVH_CUTOVER",
    "BVH_CUTOVER_GBUFFER",
    "ao_ray_offset",
]
