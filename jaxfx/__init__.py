"""jaxfx: screen-space rendering effects as pure, jit-compiled, differentiable JAX functions.

Modules (docs/design.md#layout; lower floors never import higher ones):

* :mod:`jaxfx.texture` - GL/Vulkan texture sampling, mip pyramids, LOD, resize.
* :mod:`jaxfx.camera` - pinhole camera, rays, projection, reconstruction from depth.
* :mod:`jaxfx.gbuffer` - the :class:`GBuffer` pytree, normal+depth packing, downsampling.
* :mod:`jaxfx.distance` - exact Euclidean distance transforms (used by SDFs and metrics).
* :mod:`jaxfx.effects` - ``blur``, ``bilateral``, ``ssao``, ``sdf`` and parameter files.
* :mod:`jaxfx.scene` - scenes, the JSON format, mesh files, the ray tracer and its BVH.
* :mod:`jaxfx.pipeline` - the frame pipeline: passes composed, pruned, batched, sharded.
* :mod:`jaxfx.fit` - optimistix fits of SSAO and denoiser parameters to ground truth.
* :mod:`jaxfx.report` - error against run time, the Pareto front, the machine record.
* :mod:`jaxfx.text` - text masks from fonts (Pillow) for SDF decals.
* :mod:`jaxfx.metrics`, :mod:`jaxfx.io` - error metrics; atomic image/buffer files.
* :mod:`jaxfx.xla` - compile options chosen from the CPU's features.
* :mod:`jaxfx.antipatterns` - the classic wrong bilinear shader, kept as a documented example.

``jaxfx.fit`` and ``jaxfx.report`` (which import optimistix and the scene library) load on
first use, so ``import jaxfx`` stays as cheap as the effects.
"""

__version__ = "0.1.0"

import importlib
from typing import Any

from jaxfx import camera, distance, effects, gbuffer, io, metrics, pipeline, scene, text, texture, xla
from jaxfx.camera import Camera, look_at
from jaxfx.effects import bilateral, blur, sdf, ssao
from jaxfx.gbuffer import GBuffer

_LAZY = ("fit", "report", "antipatterns")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return importlib.import_module(f"jaxfx.{name}")
    raise AttributeError(f"module 'jaxfx' has no attribute {name!r}")


__all__ = [
    "__version__",
    "antipatterns",
    "camera",
    "distance",
    "effects",
    "fit",
    "gbuffer",
    "io",
    "metrics",
    "pipeline",
    "report",
    "scene",
    "text",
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
