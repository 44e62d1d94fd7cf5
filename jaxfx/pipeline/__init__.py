"""The frame pipeline: the effects composed into one pure, jit-able, differentiable frame
(docs/design.md#pipeline).

    frame = frame_from_gbuffer(gb, camera)                  # or Frame(depth, normal, mask, camera=cam)
    config = PipelineConfig(estimator="gtao", outputs=("color", "ao"))
    out = jax.jit(render_frame, static_argnums=1)(frame, config, default_params(config))
    out["color"]                                            # (H, W, 3)

A frame is a :class:`Frame` of plain arrays (depth, view-space normals, mask, optional albedo,
uv, prim_id) and its :class:`~jaxfx.camera.Camera`; the pipeline never needs a
:class:`~jaxfx.scene.Scene`. What runs is described by a :class:`PipelineConfig` (frozen and
hashable: a ``jit`` static argument); every float that shapes the result lives in a
:class:`PipelineParams` pytree beside it, so ``jax.grad`` of a loss on any output reaches the
SSAO, denoiser, composite and post parameters that influence it.

Passes, in order, each under ``jax.named_scope("jaxfx/<pass>")`` (so they can be found in
the lowered program and in profiles):

1. ``jaxfx/texture`` (``config.texture``): per-primitive textures of the ``materials``
   sampled at the frame's uv, mipmapped where minified (:func:`jaxfx.texture.sample_mip`).
2. ``jaxfx/sdf`` (``config.decals``): SDF decals on their primitives (:mod:`jaxfx.effects.sdf`).
3. ``jaxfx/ssao`` (``config.estimator`` not None): :func:`jaxfx.effects.ssao.ssao` with the
   estimator's keyword options ``config.ssao_options``, at full or half resolution.
4. ``jaxfx/denoise``: ``"none"``, ``"gaussian"`` (:func:`jaxfx.effects.blur.gaussian` of
   ``params.ao_sigma``), ``"kernel"`` (a symmetric separable kernel from the half weights
   ``params.ao_kernel``, normalised), ``"bilateral"`` (cross-bilateral X then Y) or
   ``"bilateral_2d"`` (the full window), all of radius ``config.denoise_radius`` pixels.
   Sky pixels stay exactly 1.
5. ``jaxfx/composite``: ``albedo * (ambient * AO + direct * max(0, n . l))`` with the view-space
   light direction ``l`` (default the headlight ``(0, 0, 1)``), the sky colour where the mask
   is off.
6. ``jaxfx/post`` (``config.post_blur``): Gaussian blur of the colour, ``params.post_sigma``.

Only the requested ``config.outputs`` and the passes they need are traced: a pruned pass is
absent from the program, not just dead code (tests/test_pipeline.py checks the lowered text).

Modules, by concern: :mod:`~jaxfx.pipeline.config` (:class:`PipelineConfig`, :data:`OUTPUTS`,
:data:`DENOISERS`, :data:`PASSES`), :mod:`~jaxfx.pipeline.params` (:class:`PipelineParams`,
:func:`default_params`), :mod:`~jaxfx.pipeline.frame` (:class:`Frame`, :func:`frame_from_gbuffer`,
:func:`stack_frames`), :mod:`~jaxfx.pipeline.materials` (textures and decals, :func:`config_from_scene`,
:func:`materials_from_scene`), :mod:`~jaxfx.pipeline.render` (:func:`render_frame`; the passes themselves
in the private ``_passes``), :mod:`~jaxfx.pipeline.batch` (:func:`render_batch`) and
:mod:`~jaxfx.pipeline.evaluate` (the demo's :func:`evaluate_scene`, :func:`ssao_reach`). Every name of
``__all__`` is importable from ``jaxfx.pipeline`` itself.
"""

from jaxfx.pipeline.batch import render_batch
from jaxfx.pipeline.config import DENOISERS, OUTPUTS, PASSES, PipelineConfig
from jaxfx.pipeline.evaluate import Evaluation, evaluate_scene, ssao_reach
from jaxfx.pipeline.frame import Frame, frame_from_gbuffer, stack_frames
from jaxfx.pipeline.materials import DecalLayer, Materials, TextureLayer, config_from_scene, materials_from_scene
from jaxfx.pipeline.params import PipelineParams, default_params
from jaxfx.pipeline.render import render_frame

__all__ = [
    "OUTPUTS",
    "DENOISERS",
    "PASSES",
    "PipelineConfig",
    "PipelineParams",
    "Frame",
    "default_params",
    "frame_from_gbuffer",
    "render_frame",
    "render_batch",
    "stack_frames",
    "TextureLayer",
    "DecalLayer",
    "Materials",
    "config_from_scene",
    "materials_from_scene",
    "ssao_reach",
    "Evaluation",
    "evaluate_scene",
]
