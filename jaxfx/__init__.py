"""jaxfx: screen-space rendering effects as pure, jit-compiled, differentiable JAX functions.

Modules (docs/design.md#layout; lower floors never import higher ones):

* :mod:`jaxfx.texture` - GL/Vulkan texture sampling, mip pyramids, LOD, resize.
* :mod:`jaxfx.camera` - pinhole camera, rays, projection, reconstruction from depth.
* :mod:`jaxfx.gbuffer` - the :class:`GBuffer` pytree, normal+depth packing, downsampling.
* :mod:`jaxfx.effects` - ``blur``, ``bilateral``, ``ssao``, ``sdf``.
* :mod:`jaxfx.scene` - scenes, the JSON format, the ray tracer (G-buffers, ground-truth AO).
* :mod:`jaxfx.metrics`, :mod:`jaxfx.io` - error metrics; atomic image/buffer files.
* :mod:`jaxfx.xla` - compile options measured for compute-bound programs on CPU.
"""

__version__ = "0.1.0"

from jaxfx import camera, effects, gbuffer, io, metrics, scene, texture, xla
from jaxfx.camera import Camera, look_at
from jaxfx.effects import bilateral, blur, sdf, ssao
from jaxfx.gbuffer import GBuffer

__all__ = [
    "__version__",
    "camera",
    "effects",
    "gbuffer",
    "io",
    "metrics",
    "scene",
    "texture",
    "xla",
    "bilateral",
    "blur",
    "sdf",
    "ssao",
    "Camera",
    "GBuffer",
    "look_at",
]
