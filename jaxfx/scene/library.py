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
"""

from __future__ import annotations

from typing import Any

from jaxfx.scene.primitives import Scene
from jaxfx.scene.schema import BUILTIN_SCENES, builtin_scene_path, load_scene

__all__ = ["BUILTIN_SCENES", "builtin_scene", "builtin_scene_path"]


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
