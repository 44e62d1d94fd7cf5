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
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks, _numerics, texture
from jaxfx.camera import Camera, normals_from_depth
from jaxfx.effects import bilateral, blur, sdf, ssao
from jaxfx.gbuffer import GBuffer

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

OUTPUTS = ("color", "ao", "ao_raw", "albedo")
"""Names ``render_frame`` can return: shaded colour ``(H, W, 3)``, denoised AO ``(H, W)``, raw
SSAO ``(H, W)``, the albedo after texture and decal passes ``(H, W, 3)``."""

DENOISERS = ("none", "gaussian", "kernel", "bilateral", "bilateral_2d")
"""AO denoise choices of :class:`PipelineConfig`."""

PASSES = ("texture", "sdf", "ssao", "denoise", "composite", "post")
"""The passes in order; each runs under ``jax.named_scope("jaxfx/<pass>")``."""

_SKY = (0.55, 0.7, 0.9)
_ALBEDO = (0.8, 0.8, 0.8)


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """Static description of a frame's passes (hashable: pass it as a ``jit`` static argument).

    Attributes:
      estimator: SSAO estimator (one of :data:`jaxfx.effects.ssao.ESTIMATORS`) or None for no
        SSAO (AO is 1 everywhere, no SSAO and no denoise pass).
      ssao_options: the estimator's keyword options as ``((name, value), ...)``, e.g.
        ``(("samples", 16), ("softness", 0.05))``; a Mapping is accepted and sorted.
      half_resolution: run SSAO on the 2x2-downsampled G-buffer and upsample jointly (even H, W).
      denoise: one of :data:`DENOISERS` (default ``"bilateral"``).
      denoise_radius: taps each side of the denoiser (pixels, >= 1; default 4).
      texture: run the texture pass (needs ``materials``, uv and prim_id).
      decals: run the SDF decal pass (needs ``materials``, uv and prim_id).
      post_blur: Gaussian-blur the colour at the end.
      post_radius: taps each side of the post blur (pixels, >= 1; default 2).
      mip_filter: how the texture pass samples where a texture is minified (one of
        :data:`jaxfx.texture.MIP_FILTERS`, default ``"trilinear"``); where it is magnified the
        texture's own filter (the scene's) samples level 0.
      outputs: names from :data:`OUTPUTS` to return (default ``("color",)``).

    Raises:
      ValueError: an unknown estimator, denoiser or output name, a radius < 1, an empty
        ``outputs`` or options that are not ``(str, hashable)`` pairs.
    """

    estimator: str | None = "gtao"
    ssao_options: tuple[tuple[str, Any], ...] = ()
    half_resolution: bool = False
    denoise: str = "bilateral"
    denoise_radius: int = 4
    texture: bool = False
    decals: bool = False
    post_blur: bool = False
    post_radius: int = 2
    mip_filter: str = "trilinear"
    outputs: tuple[str, ...] = ("color",)

    def __post_init__(self):
        fn = "PipelineConfig"
        if self.estimator is not None:
            _checks.check_choice(fn, "estimator", self.estimator, ssao.ESTIMATORS)
        opts = self.ssao_options
        if isinstance(opts, Mapping):
            opts = tuple(sorted(opts.items()))
        try:
            opts = tuple((k, v) for k, v in opts)
        except (TypeError, ValueError):
            raise ValueError(f"{fn}: ssao_options must be (name, value) pairs, got {self.ssao_options!r}") from None
        for k, v in opts:
            if not isinstance(k, str):
                raise ValueError(f"{fn}: ssao_options names must be strings, got {k!r}")
            if k in ("estimator", "half_resolution"):
                raise ValueError(f"{fn}: ssao_options must not set {k!r}; it is a PipelineConfig field")
            try:
                hash(v)
            except TypeError:
                raise ValueError(f"{fn}: ssao_options value of {k!r} must be hashable, got {v!r}") from None
        object.__setattr__(self, "ssao_options", opts)
        _checks.check_choice(fn, "denoise", self.denoise, DENOISERS)
        _checks.check_choice(fn, "mip_filter", self.mip_filter, texture.MIP_FILTERS)
        for name in ("denoise_radius", "post_radius"):
            _checks.check_positive_int(fn, name, getattr(self, name))
        for name in ("half_resolution", "texture", "decals", "post_blur"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{fn}: {name} must be a bool, got {getattr(self, name)!r}")
        outputs = (self.outputs,) if isinstance(self.outputs, str) else tuple(self.outputs)
        if not outputs:
            raise ValueError(f"{fn}: outputs must name at least one of {OUTPUTS}, got ()")
        for o in outputs:
            _checks.check_choice(fn, "outputs", o, OUTPUTS)
        object.__setattr__(self, "outputs", tuple(dict.fromkeys(outputs)))

    def replace(self, **changes: Any) -> PipelineConfig:
        """A copy with ``changes`` applied (and checked)."""
        return dataclasses.replace(self, **changes)


class PipelineParams(eqx.Module):
    """Every float parameter of the pipeline (a pytree: differentiate or fit any of it).

    Attributes:
      ssao: the estimator's params Module (e.g. :class:`~jaxfx.effects.ssao.GTAOParams`), or
        None when the config has no estimator.
      bilateral: :class:`~jaxfx.effects.bilateral.BilateralParams` of the bilateral denoisers.
      ao_sigma: Gaussian denoise standard deviation (pixels), scalar.
      ao_kernel: ``(denoise_radius + 1,)`` half weights (centre first) of the ``"kernel"``
        denoiser's symmetric separable kernel; normalised inside the pass (only ratios matter).
      ambient: ambient light (multiplied by AO), scalar.
      direct: strength of the Lambert headlight term, scalar.
      light_dir: view-space direction towards the light ``(3,)`` (normalised inside).
      sky: sky colour ``(3,)`` linear RGB.
      albedo: albedo ``(3,)`` where the frame has none.
      post_sigma: post blur standard deviation (pixels), scalar.
    """

    ssao: Any
    bilateral: bilateral.BilateralParams
    ao_sigma: jax.Array
    ao_kernel: jax.Array
    ambient: jax.Array
    direct: jax.Array
    light_dir: jax.Array
    sky: jax.Array
    albedo: jax.Array
    post_sigma: jax.Array


def _f32(x: Any) -> jax.Array:
    return jnp.asarray(x, jnp.float32)


def default_params(config: PipelineConfig, *, radius: Any = None) -> PipelineParams:
    """Default :class:`PipelineParams` for ``config``.

    Args:
      config: the :class:`PipelineConfig` (its estimator and denoise radius shape the params).
      radius: SSAO radius in view-space (world) units replacing the estimator's default (0.5).

    Returns:
      PipelineParams: the estimator's default params (float32 arrays), ``BilateralParams()``,
      ``ao_sigma = denoise_radius / 2``, ``ao_kernel`` the Gaussian half weights of that sigma,
      ``ambient = 0.6``, ``direct = 0.4``, headlight ``(0, 0, 1)``, sky ``(0.55, 0.7, 0.9)``,
      albedo ``0.8`` grey, ``post_sigma = 1``.

    Raises:
      TypeError: ``config`` is not a PipelineConfig.
    """
    if not isinstance(config, PipelineConfig):
        raise TypeError(f"default_params: config must be a PipelineConfig, got {type(config).__name__}")
    sp = None
    if config.estimator is not None:
        sp = jax.tree_util.tree_map(_f32, ssao.default_params(config.estimator))
        if radius is not None:
            sp = dataclasses.replace(sp, radius=_f32(radius))
    r = config.denoise_radius
    sigma = 0.5 * r
    k = np.arange(r + 1, dtype=np.float64)
    return PipelineParams(
        ssao=sp,
        bilateral=jax.tree_util.tree_map(_f32, bilateral.BilateralParams()),
        ao_sigma=_f32(sigma),
        ao_kernel=_f32(np.exp(-0.5 * (k / sigma) ** 2)),
        ambient=_f32(0.6),
        direct=_f32(0.4),
        light_dir=_f32((0.0, 0.0, 1.0)),
        sky=_f32(_SKY),
        albedo=_f32(_ALBEDO),
        post_sigma=_f32(1.0),
    )


class Frame(eqx.Module):
    """One frame's G-buffer as plain arrays, and its camera (a pytree; stack frames on a
    leading axis for :func:`render_batch`).

    Attributes:
      depth: linear view depth ``(H, W)`` (``+inf`` or ``<= 0`` = sky).
      normal: unit view-space normals ``(H, W, 3)`` facing the camera.
      mask: ``(H, W)`` bool, True on geometry.
      camera: the :class:`~jaxfx.camera.Camera` (``(H, W)`` its shape).
      albedo: ``(H, W, 3)`` linear RGB or None.
      uv: surface texture coordinates ``(H, W, 2)`` or None.
      prim_id: ``(H, W)`` int32 primitive index (-1 = sky) or None.
    """

    depth: jax.Array
    normal: jax.Array
    mask: jax.Array
    camera: Camera
    albedo: jax.Array | None = None
    uv: jax.Array | None = None
    prim_id: jax.Array | None = None

    def __init__(
        self,
        depth: Any,
        normal: Any = None,
        mask: Any = None,
        *,
        camera: Camera,
        albedo: Any = None,
        uv: Any = None,
        prim_id: Any = None,
    ):
        """Check and convert the arrays.

        Args:
          depth: ``(H, W)`` floating linear view depth.
          normal: ``(H, W, 3)`` view-space normals, or None (from the depth,
            :func:`jaxfx.camera.normals_from_depth`).
          mask: ``(H, W)`` bool, or None (finite positive depth).
          camera: the frame's camera (keyword).
          albedo: ``(H, W, 3)`` or None.
          uv: ``(H, W, 2)`` or None.
          prim_id: ``(H, W)`` integer or None.

        Raises:
          TypeError: ``camera`` is not a Camera, depth is not floating, prim_id not integer.
          ValueError: an array's shape is not the camera's ``(H, W)`` (with its trailing axis).
        """
        fn = "Frame"
        if not isinstance(camera, Camera):
            raise TypeError(f"{fn}: camera must be a jaxfx.camera.Camera, got {type(camera).__name__}")
        hw = camera.shape
        _checks.check_floating(fn, "depth", depth)
        depth = jnp.asarray(depth)
        _checks.check_shape(fn, "depth", depth, hw, what=f"(H, W) = {hw} (the camera's)")
        if normal is None:
            normal = normals_from_depth(camera, depth)
        normal = jnp.asarray(normal)
        _checks.check_floating(fn, "normal", normal)
        _checks.check_shape(fn, "normal", normal, hw + (3,), what=f"(H, W, 3) = {hw + (3,)}")
        if mask is None:
            mask = jnp.isfinite(depth) & (depth > 0)
        mask = jnp.asarray(mask)
        _checks.check_shape(fn, "mask", mask, hw, what=f"(H, W) = {hw}")
        self.depth, self.normal, self.mask, self.camera = depth, normal.astype(depth.dtype), mask.astype(bool), camera
        if albedo is not None:
            albedo = jnp.asarray(albedo)
            _checks.check_floating(fn, "albedo", albedo)
            _checks.check_shape(fn, "albedo", albedo, hw + (3,), what=f"(H, W, 3) = {hw + (3,)}")
        if uv is not None:
            uv = jnp.asarray(uv)
            _checks.check_floating(fn, "uv", uv)
            _checks.check_shape(fn, "uv", uv, hw + (2,), what=f"(H, W, 2) = {hw + (2,)}")
        if prim_id is not None:
            prim_id = jnp.asarray(prim_id)
            if not jnp.issubdtype(prim_id.dtype, jnp.integer):
                raise TypeError(f"{fn}: prim_id must have an integer dtype, got {prim_id.dtype}")
            _checks.check_shape(fn, "prim_id", prim_id, hw, what=f"(H, W) = {hw}")
        self.albedo, self.uv, self.prim_id = albedo, uv, prim_id

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the frame (the last two axes of depth, so batched frames work too)."""
        return tuple(self.depth.shape[-2:])


def frame_from_gbuffer(gbuffer: GBuffer, camera: Camera) -> Frame:
    """The :class:`Frame` of a :class:`~jaxfx.gbuffer.GBuffer` (e.g. from the ray tracer).

    Args:
      gbuffer: depth, normal, mask and optional albedo, uv, prim_id ``(H, W, ...)``.
      camera: the camera that rendered it.

    Returns:
      Frame: the same arrays (no copies) and the camera.

    Raises:
      TypeError: ``gbuffer`` is not a GBuffer or ``camera`` not a Camera.
      ValueError: shapes differ from the camera's ``(H, W)``.
    """
    if not isinstance(gbuffer, GBuffer):
        raise TypeError(f"frame_from_gbuffer: gbuffer must be a jaxfx.gbuffer.GBuffer, got {type(gbuffer).__name__}")
    return Frame(
        gbuffer.depth,
        gbuffer.normal,
        gbuffer.mask,
        camera=camera,
        albedo=gbuffer.albedo,
        uv=gbuffer.uv,
        prim_id=gbuffer.prim_id,
    )


# ---------------------------------------------------------------------------- materials


class TextureLayer(eqx.Module):
    """One primitive's texture for the texture pass.

    Attributes:
      prim: the primitive index (``frame.prim_id == prim`` selects its pixels; static).
      pyramid: mip levels ``(h, w, C)`` of the texture, level 0 first (:func:`jaxfx.texture.mip_pyramid`).
      scale: ``(2,)`` uv scale: the texture is sampled at ``uv * scale``.
      filter: magnification filter (:func:`jaxfx.texture.sample`'s; static).
      wrap: wrap mode (static).
    """

    prim: int = eqx.field(static=True)
    pyramid: tuple[jax.Array, ...]
    scale: jax.Array
    filter: str = eqx.field(static=True, default="linear")
    wrap: str = eqx.field(static=True, default="repeat")


class DecalLayer(eqx.Module):
    """One SDF decal for the decal pass.

    Attributes:
      prim: the primitive it is drawn on (static).
      texture: the SDF texture ``(h, w)`` (:func:`jaxfx.effects.sdf.encode`).
      transform: ``(2, 3)`` surface uv -> decal uv (:func:`jaxfx.effects.sdf.decal_transform`).
      style: the :class:`~jaxfx.effects.sdf.SDFStyle` (fill, outline, glow, shadow; widths in texels).
      spread: the texture's distance range in texels (static).
    """

    prim: int = eqx.field(static=True)
    texture: jax.Array
    transform: jax.Array
    style: sdf.SDFStyle
    spread: float = eqx.field(static=True, default=4.0)


class Materials(eqx.Module):
    """Textures and decals as arrays (:func:`materials_from_scene`, or built by hand).

    Attributes:
      textures: tuple of :class:`TextureLayer` (the texture pass multiplies the albedo by each).
      decals: tuple of :class:`DecalLayer` (the decal pass paints each over the albedo, in order).
    """

    textures: tuple[TextureLayer, ...] = ()
    decals: tuple[DecalLayer, ...] = ()


def config_from_scene(
    scene: Any,
    *,
    outputs: Sequence[str] = ("color",),
    estimator: str | None = "gtao",
    **fields: Any,
) -> PipelineConfig:
    """The :class:`PipelineConfig` a scene needs: the texture pass only when a primitive has
    a texture, the decal pass only when one has a decal, SSAO only when ``estimator`` is
    given, and only the ``outputs`` asked for.

    Args:
      scene: a :class:`jaxfx.scene.Scene`.
      outputs: names from :data:`OUTPUTS`.
      estimator: SSAO estimator, or None for no AO (no SSAO and no denoise pass).
      **fields: any other :class:`PipelineConfig` field (``denoise``, ``ssao_options``, ...).

    Returns:
      PipelineConfig: the configuration.

    Raises:
      TypeError: ``scene`` is not a Scene.
      ValueError: as :class:`PipelineConfig`.
    """
    from jaxfx.scene import Scene

    if not isinstance(scene, Scene):
        raise TypeError(f"config_from_scene: scene must be a jaxfx.scene.Scene, got {type(scene).__name__}")
    for name in ("texture", "decals"):
        if name in fields:
            raise ValueError(f"config_from_scene: {name} follows from the scene; build PipelineConfig directly instead")
    return PipelineConfig(
        estimator=estimator,
        outputs=tuple(outputs),
        texture=any(t is not None for t in scene.textures),
        decals=any(d is not None for d in scene.decals),
        **fields,
    )


def _rgb(img: np.ndarray) -> np.ndarray:
    img = np.asarray(img, np.float32)
    if img.ndim == 2:
        img = img[..., None]
    return np.repeat(img[..., :1], 3, axis=-1) if img.shape[-1] < 3 else img[..., :3]


def _decal_mask(spec: Any, font: Any, aspect: float, padding: float) -> np.ndarray:
    if spec.glyphs is not None:
        from jaxfx.text import text_mask

        return text_mask(spec.glyphs, height=128, font=font, padding=padding, aspect=aspect)
    from jaxfx.io import read_image

    img = np.asarray(read_image(spec.mask), np.float32)
    if img.ndim == 3:
        img = img[..., 3] if img.shape[-1] == 4 else img[..., 0]
    return img >= 0.5


def _decal_layer_of(prim: int, spec: Any, texels: int, font: Any) -> DecalLayer:
    """The :class:`DecalLayer` of a scene's :class:`~jaxfx.scene.DecalSpec`."""
    su, sv = (float(x) for x in spec.size)
    aspect = su / sv
    h, w = (max(4, round(texels / aspect)), texels) if aspect >= 1 else (texels, max(4, round(texels * aspect)))
    k = w / su  # texels per surface-uv unit (square texels: h / sv is the same to rounding)
    widths = [e.width for e in (spec.outline, spec.glow, spec.shadow) if e is not None]
    mask = _decal_mask(spec, font, aspect, padding=0.1 + (max(widths) / sv if widths else 0.0))
    if mask.shape[0] < h or mask.shape[1] < w:
        h, w = min(h, mask.shape[0]), min(w, mask.shape[1])
    none = (0.0, 0.0, 0.0, 0.0)
    style = dict(color=(*spec.color, 1.0), shadow_color=none, glow_color=none)
    if spec.outline is not None:
        style.update(outline_outer=spec.outline.width * k, outline_color=(*spec.outline.color, 1.0))
    if spec.glow is not None:
        style.update(glow_width=spec.glow.width * k, glow_color=(*spec.glow.color, 1.0))
    if spec.shadow is not None:
        off = (spec.shadow.offset[0] / su, spec.shadow.offset[1] / sv)
        style.update(shadow_offset=off, shadow_softness=spec.shadow.width * k, shadow_color=(*spec.shadow.color, 1.0))
    style = sdf.SDFStyle(**{n: np.asarray(v, np.float32) for n, v in style.items()})
    shadow_shift = 0.0 if spec.shadow is None else float(np.max(np.abs(style.shadow_offset))) * max(h, w)
    spread = float(np.ceil(float(sdf.effect_reach(style)) + shadow_shift)) + 2.0
    tex = sdf.encode(mask, (h, w), spread=spread)
    transform = sdf.decal_transform(spec.center, spec.size, rotation=np.deg2rad(spec.rotation_deg))
    return DecalLayer(prim=prim, texture=tex, transform=transform, style=style, spread=spread)


def materials_from_scene(
    scene: Any, *, texture_size: int = 256, decal_texels: int = 64, font: str | os.PathLike | None = None
) -> Materials:
    """The scene's textures and decals as arrays for :func:`render_frame`.

    Textures: each primitive's :class:`~jaxfx.scene.TextureSpec` as RGB images
    (:func:`jaxfx.scene.texture_image`, patterns at ``texture_size`` texels) and their mip
    pyramids. Decals: text rasterized with Pillow (:func:`jaxfx.text.text_mask`; ``font`` a
    TrueType/OpenType file, default Pillow's built-in font) or the mask image, encoded to an
    SDF of ``decal_texels`` texels along its longer side (:func:`jaxfx.effects.sdf.encode`),
    with the fill, outline, glow and shadow of the :class:`~jaxfx.scene.DecalSpec` (widths in
    the primitive's uv units, converted to texels).

    Args:
      scene: a :class:`jaxfx.scene.Scene`.
      texture_size: texels per side of pattern textures (a multiple of 8).
      decal_texels: SDF texels along a decal's longer side (>= 8).
      font: font file for text decals, or None.

    Returns:
      Materials: one layer per textured primitive and per decal, in primitive order.

    Raises:
      TypeError: ``scene`` is not a Scene.
      ValueError: bad sizes, text the font cannot draw, unreadable image or font files.
      ImportError: a text decal without Pillow installed.
    """
    fn = "materials_from_scene"
    from jaxfx.scene import Scene, texture_image

    if not isinstance(scene, Scene):
        raise TypeError(f"{fn}: scene must be a jaxfx.scene.Scene, got {type(scene).__name__}")
    texels = _checks.check_positive_int(fn, "decal_texels", decal_texels, minimum=8)
    textures, decals = [], []
    for prim, spec in enumerate(scene.textures):
        if spec is None:
            continue
        img = _rgb(texture_image(spec, size=texture_size))
        textures.append(
            TextureLayer(
                prim=prim,
                pyramid=texture.mip_pyramid(jnp.asarray(img)),
                scale=_f32(spec.scale),
                filter=spec.filter,
                wrap=spec.wrap,
            )
        )
    for prim, spec in enumerate(scene.decals):
        if spec is not None:
            decals.append(_decal_layer_of(prim, spec, texels, font))
    return Materials(textures=tuple(textures), decals=tuple(decals))


# ---------------------------------------------------------------------------- the passes


def _needs(config: PipelineConfig) -> set[str]:
    """The passes that the requested outputs need."""
    out = set(config.outputs)
    need: set[str] = set()
    if "color" in out:
        need |= {"composite", "albedo", "ao"}
        if config.post_blur:
            need.add("post")
    if "albedo" in out:
        need.add("albedo")
    if "ao" in out:
        need.add("ao")
    if "ao" in need and config.estimator is not None:
        need |= {"ssao", "denoise"} if config.denoise != "none" else {"ssao"}
    if "ao_raw" in out and config.estimator is not None:
        need.add("ssao")
    if "albedo" in need:
        if config.texture:
            need.add("texture")
        if config.decals:
            need.add("sdf")
    return need


def _check_inputs(frame: Frame, config: PipelineConfig, materials: Any, need: set[str]) -> None:
    fn = "render_frame"
    if materials is not None and not isinstance(materials, Materials):
        raise TypeError(f"{fn}: materials must be a jaxfx.pipeline.Materials or None, got {type(materials).__name__}")
    for pass_, flag in (("texture", "texture"), ("sdf", "decals")):
        if pass_ in need:
            missing = [n for n in ("uv", "prim_id") if getattr(frame, n) is None]
            if missing:
                raise ValueError(f"{fn}: the {pass_} pass (config.{flag}) needs frame.{' and frame.'.join(missing)}")
            if materials is None:
                raise ValueError(f"{fn}: the {pass_} pass (config.{flag}) needs materials (materials_from_scene)")


def _ssao_pass(frame: Frame, config: PipelineConfig, params: PipelineParams) -> jax.Array:
    with jax.named_scope("jaxfx/ssao"):
        gb = GBuffer(frame.depth, frame.normal, frame.mask)
        return ssao.ssao(
            gb,
            frame.camera,
            params.ssao,
            estimator=config.estimator,
            half_resolution=config.half_resolution,
            **dict(config.ssao_options),
        )


def _kernel(half: jax.Array, dtype: Any) -> jax.Array:
    """The symmetric kernel ``(2r + 1,)`` of half weights ``(r + 1,)`` (centre first), summing to 1."""
    half = jnp.asarray(half).astype(dtype)
    full = jnp.concatenate([half[:0:-1], half])
    return full / jnp.sum(full)


def _denoise_pass(ao_raw: jax.Array, frame: Frame, config: PipelineConfig, params: PipelineParams) -> jax.Array:
    with jax.named_scope("jaxfx/denoise"):
        r = config.denoise_radius
        if config.denoise == "gaussian":
            out = blur.gaussian(ao_raw, params.ao_sigma, radius=r)
        elif config.denoise == "kernel":
            k = params.ao_kernel
            if np.shape(k) != (r + 1,):
                raise ValueError(
                    f"render_frame: params.ao_kernel must be (denoise_radius + 1,) = ({r + 1},), got {np.shape(k)}"
                )
            out = blur.separable(ao_raw, _kernel(k, _numerics.compute_dtype(ao_raw.dtype)).astype(ao_raw.dtype))
        else:
            return bilateral.cross_bilateral(
                ao_raw,
                frame.depth,
                frame.normal,
                params.bilateral,
                radius=r,
                separable=config.denoise == "bilateral",
            )
        return jnp.where(frame.mask, out, jnp.ones((), out.dtype))


def _albedo_pass(frame: Frame, config: PipelineConfig, params: PipelineParams, materials: Any, need: set[str]):
    dtype = _numerics.compute_dtype(frame.depth.dtype)
    if frame.albedo is not None:
        albedo = frame.albedo.astype(dtype)
    else:
        albedo = jnp.broadcast_to(jnp.asarray(params.albedo, dtype), frame.shape + (3,))
    if "texture" in need and materials.textures:
        with jax.named_scope("jaxfx/texture"):
            for layer in materials.textures:
                albedo = _texture_layer(albedo, frame, layer, config.mip_filter)
    if "sdf" in need and materials.decals:
        with jax.named_scope("jaxfx/sdf"):
            for layer in materials.decals:
                albedo = _decal_layer(albedo, frame, layer)
    return albedo


def _texture_layer(albedo: jax.Array, frame: Frame, layer: TextureLayer, mip_filter: str) -> jax.Array:
    """``albedo`` times the layer's texture on its primitive's pixels."""
    dtype = albedo.dtype
    uv = frame.uv.astype(dtype) * jnp.asarray(layer.scale, dtype).reshape(1, 1, 2)
    pyramid = tuple(jnp.asarray(t, dtype) for t in layer.pyramid)
    ddx, ddy = texture.uv_derivatives_quad(uv)
    lod = texture.lod_from_derivatives(ddx, ddy, pyramid[0].shape[:2])
    minified = texture.sample_mip(pyramid, uv, lod, filter=mip_filter, wrap=layer.wrap)
    magnified = texture.sample(pyramid[0], uv, filter=layer.filter, wrap=layer.wrap)
    tex = jnp.where((lod > 0)[..., None], minified, magnified)
    on = (frame.prim_id == layer.prim)[..., None]
    return jnp.where(on, albedo * tex, albedo)


def _decal_layer(albedo: jax.Array, frame: Frame, layer: DecalLayer) -> jax.Array:
    """The layer's SDF decal composited ("over") onto ``albedo`` on its primitive's pixels."""
    dtype = albedo.dtype
    rgba = sdf.decal(
        jnp.asarray(layer.texture, dtype),
        frame.uv.astype(dtype),
        jnp.asarray(layer.transform, dtype),
        frame.prim_id == layer.prim,
        params=layer.style,
        spread=layer.spread,
    )
    return sdf.over(rgba.astype(dtype), albedo)


def _composite_pass(albedo: jax.Array, ao: jax.Array, frame: Frame, params: PipelineParams) -> jax.Array:
    with jax.named_scope("jaxfx/composite"):
        dtype = _numerics.compute_dtype(frame.depth.dtype)
        n = frame.normal.astype(dtype)
        light, _ = _numerics.normalize3(tuple(jnp.asarray(params.light_dir, dtype)[i] for i in range(3)))
        lambert = jnp.clip(_numerics.dot3(tuple(n[..., i] for i in range(3)), light), 0.0, 1.0)
        shade = jnp.asarray(params.ambient, dtype) * ao.astype(dtype) + jnp.asarray(params.direct, dtype) * lambert
        lit = albedo.astype(dtype) * shade[..., None]
        sky = jnp.broadcast_to(jnp.asarray(params.sky, dtype), lit.shape)
        return jnp.where(frame.mask[..., None], lit, sky)


def _post_pass(color: jax.Array, config: PipelineConfig, params: PipelineParams) -> jax.Array:
    with jax.named_scope("jaxfx/post"):
        return blur.gaussian(color, params.post_sigma, radius=config.post_radius)


def _check_render_args(fn: str, frame: Any, config: Any, params: Any) -> None:
    if not isinstance(frame, Frame):
        raise TypeError(f"{fn}: frame must be a jaxfx.pipeline.Frame, got {type(frame).__name__}")
    if not isinstance(config, PipelineConfig):
        raise TypeError(f"{fn}: config must be a PipelineConfig, got {type(config).__name__}")
    if not isinstance(params, PipelineParams):
        raise TypeError(f"{fn}: params must be a PipelineParams, got {type(params).__name__}")
    if config.estimator is not None:
        cls = type(ssao.default_params(config.estimator))
        if not isinstance(params.ssao, cls):
            raise ValueError(
                f"{fn}: params.ssao must be a {cls.__name__} for estimator {config.estimator!r}, "
                f"got {type(params.ssao).__name__}"
            )


def render_frame(
    frame: Frame, config: PipelineConfig, params: PipelineParams | None = None, materials: Any = None
) -> dict[str, jax.Array]:
    """Render one frame through the pipeline's passes (module docstring): pure, jit-able
    (``config`` static), differentiable in ``params``.

    Args:
      frame: the :class:`Frame` (``(H, W)`` arrays and camera).
      config: the :class:`PipelineConfig` (static).
      params: the :class:`PipelineParams` (default :func:`default_params` of ``config``).
      materials: textures and decals as arrays (``materials_from_scene``), needed by the
        texture and decal passes only.

    Returns:
      dict: exactly the names in ``config.outputs``: ``"color"`` ``(H, W, 3)`` linear RGB,
      ``"ao"`` / ``"ao_raw"`` ``(H, W)`` visibility in [0, 1] (1 = unoccluded, sky 1),
      ``"albedo"`` ``(H, W, 3)``. AO keeps the depth's dtype; colours are in its compute dtype
      (float32 for half precision) cast back to the depth's dtype.

    Raises:
      TypeError: arguments of the wrong types.
      ValueError: a pass the frame cannot feed (texture or decals without uv / prim_id /
        materials), params of another estimator, an ``ao_kernel`` of the wrong length.
    """
    fn = "render_frame"
    if params is None:
        params = default_params(config) if isinstance(config, PipelineConfig) else None
    _check_render_args(fn, frame, config, params)
    need = _needs(config)
    _check_inputs(frame, config, materials, need)
    dtype = frame.depth.dtype
    result: dict[str, jax.Array] = {}
    ao_raw = ao = None
    if "ssao" in need:
        ao_raw = _ssao_pass(frame, config, params)
    elif "ao" in need or "ao_raw" in config.outputs:
        ao_raw = jnp.ones(frame.shape, dtype)
    if "ao" in need:
        ao = _denoise_pass(ao_raw, frame, config, params) if "denoise" in need else ao_raw
    albedo = _albedo_pass(frame, config, params, materials, need) if "albedo" in need else None
    color = None
    if "composite" in need:
        color = _composite_pass(albedo, ao, frame, params)
        if "post" in need:
            color = _post_pass(color, config, params)
    for name in config.outputs:
        value = {"color": color, "ao": ao, "ao_raw": ao_raw, "albedo": albedo}[name]
        result[name] = value.astype(dtype)
    return result


# ---------------------------------------------------------------------------- batches


def stack_frames(frames: Sequence[Frame]) -> Frame:
    """Frames of one size stacked on a new leading axis (cameras too), for :func:`render_batch`.

    Args:
      frames: one or more :class:`Frame` of the same ``(H, W)``, dtypes and optional fields.

    Returns:
      Frame: every array ``(N, ...)`` (the camera's arrays too; its width/height are shared).

    Raises:
      ValueError: no frames, or frames that differ in size, dtype or which fields they have.
    """
    fn = "stack_frames"
    frames = list(frames)
    if not frames:
        raise ValueError(f"{fn}: frames must hold at least one Frame, got none")
    for i, f in enumerate(frames):
        if not isinstance(f, Frame):
            raise TypeError(f"{fn}: frames[{i}] must be a Frame, got {type(f).__name__}")
    first = jax.tree_util.tree_structure(frames[0])
    shapes0 = [(np.shape(x), jnp.result_type(x)) for x in jax.tree_util.tree_leaves(frames[0])]
    for i, f in enumerate(frames[1:], 1):
        if f.shape != frames[0].shape:
            raise ValueError(
                f"{fn}: frames[{i}] has size {f.shape}, frames[0] {frames[0].shape} (all frames of a batch must "
                "match in size)"
            )
        if jax.tree_util.tree_structure(f) != first:
            raise ValueError(f"{fn}: frames[{i}] differs from frames[0] in its fields or camera size")
        shapes = [(np.shape(x), jnp.result_type(x)) for x in jax.tree_util.tree_leaves(f)]
        if shapes != shapes0:
            raise ValueError(
                f"{fn}: frames[{i}] has size {f.shape}, frames[0] {frames[0].shape} (all frames of a batch must "
                "match in size and dtypes)"
            )
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *frames)


def _frame_split(frames: Frame) -> tuple[Any, int]:
    """The bool tree of a batched Frame's leaves that carry the batch axis (the camera's only
    when it is batched, e.g. an orbit) and the batch size."""
    fn = "render_batch"
    if frames.depth.ndim != 3:
        raise ValueError(f"{fn}: frames.depth must be (N, H, W) (stack_frames), got shape {frames.depth.shape}")
    n = frames.depth.shape[0]
    cam_batched = np.ndim(frames.camera.eye) == 2
    batched = jax.tree_util.tree_map(lambda _: True, frames)
    batched = eqx.tree_at(lambda f: f.camera, batched, jax.tree_util.tree_map(lambda _: cam_batched, frames.camera))
    for x, b in zip(jax.tree_util.tree_leaves(frames), jax.tree_util.tree_leaves(batched), strict=True):
        if b and np.shape(x)[:1] != (n,):
            raise ValueError(
                f"{fn}: every batched frame array must have the batch size {n} first, got shape {np.shape(x)}"
            )
    return batched, n


def _pad(x: jax.Array, n: int, total: int) -> jax.Array:
    """``x`` with its leading axis of ``n`` padded to ``total`` by repeating the last entry."""
    if total == n:
        return x
    return jnp.concatenate([x, jnp.repeat(x[-1:], total - n, axis=0)])


def render_batch(
    frames: Frame,
    config: PipelineConfig,
    params: PipelineParams | None = None,
    materials: Any = None,
    *,
    batch_params: bool = False,
    batch_frames: bool = True,
    chunk_size: int | None = None,
    loop: str = "host",
    mesh: jax.sharding.Mesh | None = None,
) -> dict[str, jax.Array]:
    """:func:`render_frame` over a batch: ``jax.vmap`` over frames and/or parameter sets, one
    compilation for the batch (docs/performance.md#batches).

    The batch is cut into chunks of ``chunk_size`` items (the last one padded), each chunk
    vmapped (a chunk of 1 is the single-frame program itself), and the chunks run one after
    another: ``loop="host"`` (default) calls the one compiled chunk program from Python per
    chunk; ``loop="device"`` runs them inside one program with ``lax.map`` (usable inside your
    own ``jit``). Memory is bounded by one chunk's temporaries either way. The default chunk
    with the host loop is ``max(1, 16384 // (H W))`` frames: measured on CPU, a vmapped SSAO
    frame of 96 x 96 costs about 3x a single frame (its gathers become batched gathers, and
    ``lax.map`` adds to that), so frames of that size and up run one by one through the
    single-frame program, while small frames, where the per-call overhead dominates, are
    vmapped (docs/performance.md#batches). With a ``mesh`` the batch axis is sharded over the
    mesh's devices (its first axis): each device renders its share; results equal the unsharded
    run. Under ``jax.distributed`` (several processes, each with its devices) pass a mesh over
    ``jax.devices()`` and the same inputs on every process; the result is a global array, each
    process holding its devices' shards (gather with
    ``jax.experimental.multihost_utils.process_allgather``).

    Args:
      frames: a :class:`Frame` whose arrays have a leading batch axis (:func:`stack_frames`;
        the camera batched too, e.g. an orbit, or shared), or one frame when ``batch_frames``
        is False.
      config: the :class:`PipelineConfig` (static).
      params: :class:`PipelineParams`, batched on a leading axis when ``batch_params``.
      materials: as for :func:`render_frame` (shared by the batch).
      batch_params: params leaves carry the batch axis (N parameter sets).
      batch_frames: frames carry the batch axis (default). With both, item i pairs frame i with
        parameter set i.
      chunk_size: items per vmapped chunk (default ``max(1, 16384 // (H W))`` with
        ``loop="host"``; the whole batch with ``loop="device"``, per device with a mesh).
      loop: ``"host"`` or ``"device"`` (a mesh always uses ``"device"``).
      mesh: a ``jax.sharding.Mesh`` to shard the batch over (its first axis name).

    Returns:
      dict: each output of ``config.outputs`` with a leading batch axis ``(N, ...)``.

    Raises:
      ValueError: frames without a batch axis, batches of different sizes, a chunk size < 1,
        nothing batched.
    """
    fn = "render_batch"
    if params is None:
        params = default_params(config) if isinstance(config, PipelineConfig) else None
    if not isinstance(frames, Frame):
        raise TypeError(f"{fn}: frames must be a jaxfx.pipeline.Frame (stack_frames), got {type(frames).__name__}")
    if not (batch_frames or batch_params):
        raise ValueError(f"{fn}: batch_frames and batch_params are both False: nothing to batch")
    sizes = []
    if batch_frames:
        sizes.append(_frame_split(frames)[1])
    if batch_params:
        leaves = jax.tree_util.tree_leaves(params)
        ns = {np.shape(x)[0] if np.ndim(x) else None for x in leaves}
        if len(ns) != 1 or None in ns:
            raise ValueError(f"{fn}: with batch_params every params leaf needs the same leading batch axis, got {ns}")
        sizes.append(ns.pop())
    if len(set(sizes)) != 1:
        raise ValueError(f"{fn}: frames hold {sizes[0]} items but params {sizes[1]}: batch sizes must match")
    n = sizes[0]
    _checks.check_choice(fn, "loop", loop, ("host", "device"))
    n_dev = 1 if mesh is None else int(mesh.devices.shape[0])
    if mesh is not None:
        loop = "device"
    if chunk_size is None:
        h, w = frames.shape
        chunk_size = max(1, 16384 // (h * w)) if loop == "host" else -(-n // n_dev)
    chunk = _checks.check_positive_int(fn, "chunk_size", chunk_size)
    if loop == "host":
        return _host_loop(frames, config, params, materials, batch_frames, batch_params, min(chunk, n), n)
    per = chunk * n_dev
    total = -(-n // per) * per
    run = _batch_program(config, batch_frames, batch_params, chunk, n_dev, total, n, mesh)
    if mesh is not None and not all(d.process_index == jax.process_index() for d in mesh.devices.flat):
        frames, params, materials = _global_inputs(mesh, (frames, params, materials))
    return run(frames, params, materials)


def _host_loop(frames, config, params, materials, batch_frames, batch_params, chunk, n):
    """The chunks one after another from Python, each through one compiled chunk program."""
    key = ("host", config, batch_frames, batch_params, chunk)
    if key not in _PROGRAMS:

        def chunk_fn(frames, params, materials):
            if batch_frames:
                batched, shared = eqx.partition(frames, _frame_split(frames)[0])
            else:
                batched, shared = None, frames
            p_b = params if batch_params else None

            def item(fb, pb):
                f = eqx.combine(fb, shared) if batch_frames else frames
                return render_frame(f, config, pb if batch_params else params, materials)

            if chunk == 1:
                take = jax.tree_util.tree_map(lambda x: x[0], (batched, p_b))
                return jax.tree_util.tree_map(lambda v: v[None], item(*take))
            return jax.vmap(item)(batched, p_b)

        _PROGRAMS[key] = jax.jit(chunk_fn)
    run = _PROGRAMS[key]
    if batch_frames:
        f_batched, f_shared = eqx.partition(frames, _frame_split(frames)[0])
    total = -(-n // chunk) * chunk
    outs = []
    for start in range(0, total, chunk):

        def piece(x, start=start):
            x = x[start : start + chunk]
            return x if x.shape[0] == chunk else _pad(x, x.shape[0], chunk)

        f = eqx.combine(jax.tree_util.tree_map(piece, f_batched), f_shared) if batch_frames else frames
        p = jax.tree_util.tree_map(piece, params) if batch_params else params
        outs.append(run(f, p, materials))
    return {k: jnp.concatenate([o[k] for o in outs])[:n] for k in outs[0]}


def _global_inputs(mesh, trees):
    """Replicated global arrays of every process's (identical) inputs, for a multi-process mesh."""
    rep = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())

    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return x
        host = np.asarray(x)
        return jax.make_array_from_callback(host.shape, rep, lambda idx: host[idx])

    return tuple(jax.tree_util.tree_map(one, t) for t in trees)


_PROGRAMS: dict[Any, Any] = {}


def _batch_program(config, batch_frames, batch_params, chunk, n_dev, total, n, mesh):
    """The jitted batch function (cached per static description)."""
    key = (config, batch_frames, batch_params, chunk, n_dev, total, n, mesh)
    if key in _PROGRAMS:
        return _PROGRAMS[key]
    axis = None if mesh is None else mesh.axis_names[0]
    per = chunk * n_dev
    steps = total // per
    P = jax.sharding.PartitionSpec

    def constrain(x, spec):
        if mesh is None:
            return x
        return jax.lax.with_sharding_constraint(x, jax.sharding.NamedSharding(mesh, spec))

    def split(x):
        # (n, ...) -> (steps, n_dev * chunk, ...): each step's items shared by the devices
        x = _pad(jnp.asarray(x), n, total).reshape((steps, per) + np.shape(x)[1:])
        return constrain(x, P(None, axis))

    def body(frames, params, materials):
        if batch_frames:
            f_batched, f_shared = eqx.partition(frames, _frame_split(frames)[0])
            f_batched = jax.tree_util.tree_map(split, f_batched)
        else:
            f_batched, f_shared = None, frames
        p_batched = jax.tree_util.tree_map(split, params) if batch_params else None

        def item(fb, pb):
            f = eqx.combine(fb, f_shared) if batch_frames else frames
            return render_frame(f, config, pb if batch_params else params, materials)

        def step(xs):
            return jax.vmap(item)(*xs)

        xs = (f_batched, p_batched)
        if steps == 1:
            out = jax.tree_util.tree_map(lambda v: v[None], step(jax.tree_util.tree_map(lambda x: x[0], xs)))
        else:
            out = jax.lax.map(step, xs)
        return {k: constrain(v.reshape((total,) + v.shape[2:]), P(axis))[:n] for k, v in out.items()}

    prog = jax.jit(body)
    _PROGRAMS[key] = prog
    return prog


# ---------------------------------------------------------------------------- scene evaluation (jaxfx demo)


def ssao_reach(scene: Any, depth: Any, estimator: str, *, radius: Any = None, radius_fraction: Any = None):
    """The demo's reach rule: ``(radius, reach)`` in world units for ``estimator`` on ``scene``.

    The ground truth's reach ``D`` is the scene's ``ao.max_distance`` when it is set; else the
    estimator's effective radius (``radius * radius_multiplier``, gtao's 1.457, 1 for the others)
    of the default radius ``0.15 x`` the median depth of the frame's geometry. The estimator's
    radius follows from ``D``: ``D / radius_multiplier`` by default, ``radius_fraction * D``
    for params in reach units (a params file), or ``radius`` when given.

    Args:
      scene: the :class:`jaxfx.scene.Scene` (its ``ao.max_distance``).
      depth: the frame's depth ``(H, W)`` (sky not finite).
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS`.
      radius: an explicit SSAO radius (world units, > 0) or None.
      radius_fraction: the radius as a fraction of the reach (params in reach units) or None.

    Returns:
      tuple: ``(radius, reach)`` as Python floats.

    Raises:
      ValueError: an unknown estimator or a radius that is not > 0.
    """
    fn = "ssao_reach"
    _checks.check_choice(fn, "estimator", estimator, ssao.ESTIMATORS)
    mult = float(getattr(ssao.default_params(estimator), "radius_multiplier", 1.0))
    if radius is not None and not float(radius) > 0:
        raise ValueError(f"{fn}: radius must be > 0, got {radius}")
    d = np.asarray(depth, np.float64)
    finite = d[np.isfinite(d) & (d > 0)]
    default_radius = 0.15 * float(np.median(finite)) if finite.size else 1.0
    reach = scene.ao.max_distance
    if reach is None:
        reach = (float(radius) if radius is not None else default_radius) * mult
    reach = float(reach)
    if radius is not None:
        return float(radius), reach
    if radius_fraction is not None:
        return float(radius_fraction) * reach, reach
    return reach / mult, reach


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """What :func:`evaluate_scene` measured (host arrays and numbers, ready to write).

    Attributes:
      images: ``"color"`` ``(H, W, 3)``, ``"ao_raw"``, ``"ao"``, ``"ao_gt"``, ``"ao_stderr"``
        ``(H, W)`` numpy arrays, and ``"mask"`` ``(H, W)`` bool.
      config: the :class:`PipelineConfig` that rendered the frame.
      params: the :class:`PipelineParams` (world units).
      radius: SSAO radius (world units); reach: the ground truth's reach (world units).
      gt_source: ``"traced"`` or the ground-truth file; gt_samples: rays per pixel or None.
      timings: ``((name, compile_s, median_run_s), ...)`` per pass, then the whole frame.
      errors: ``{"raw": {...}, "denoised": {...}}`` masked ``rmse``, ``mae``, ``bias``
        (mean of estimate - ground truth) against the ground truth.
      gt_stderr_rms: RMS over the mask of the ground truth's standard error (0 when unknown).
    """

    images: dict
    config: PipelineConfig
    params: PipelineParams
    radius: float
    reach: float
    gt_source: str
    gt_samples: int | None
    timings: tuple
    errors: dict
    gt_stderr_rms: float


def _timed(fn: Any, *args: Any, repeats: int, compute: bool = True):
    """``(result, compile_s, median_run_s)`` of ``jit(fn)(*args)``."""
    import statistics
    import time

    from jaxfx.xla import COMPUTE_OPTIONS

    t0 = time.perf_counter()
    compiled = jax.jit(fn, compiler_options=COMPUTE_OPTIONS if compute else None).lower(*args).compile()
    t_compile = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(max(1, repeats - 1)):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return out, t_compile, statistics.median(runs)


def _errors(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    if not mask.any():
        return {"rmse": 0.0, "mae": 0.0, "bias": 0.0}
    e = (np.asarray(pred, np.float64) - np.asarray(gt, np.float64))[mask]
    return {"rmse": float(np.sqrt(np.mean(e * e))), "mae": float(np.mean(np.abs(e))), "bias": float(np.mean(e))}


def evaluate_scene(
    scene: Any,
    *,
    estimator: str = "gtao",
    params: Mapping[str, Any] | None = None,
    radius: Any = None,
    ground_truth: Mapping[str, Any] | None = None,
    gt_samples: int = 64,
    seed: int = 0,
    repeats: int = 5,
    font: str | os.PathLike | None = None,
) -> Evaluation:
    """The main job (``jaxfx demo``): trace the scene's G-buffer, render the frame through the
    pipeline, and measure its AO against ground truth, timing each pass.

    Args:
      scene: a :class:`jaxfx.scene.Scene`.
      estimator: SSAO estimator.
      params: a params file's content (:func:`jaxfx.effects.paramfile.load_params`: ``"ssao"``
        in reach units, optional ``"bilateral"`` and ``"ao_kernel"``) or None for the defaults.
      radius: an explicit SSAO radius (world units) or None (:func:`ssao_reach`).
      ground_truth: ``{"ao": (H, W), "ao_stderr": (H, W) optional}`` used instead of tracing.
      gt_samples: ground-truth rays per pixel when tracing.
      seed: PRNG seed of the traced ground truth.
      repeats: runs per pass (the first, after compiling, is not timed).
      font: font file for text decals (None: Pillow's built-in font).

    Returns:
      Evaluation: images, timings, errors.

    Raises:
      ValueError: params of another estimator, a ground truth of another size or without
        ``"ao"``, or bad counts.
    """
    fn = "evaluate_scene"
    from jaxfx.scene import Scene, ambient_occlusion, gbuffer

    if not isinstance(scene, Scene):
        raise TypeError(f"{fn}: scene must be a jaxfx.scene.Scene, got {type(scene).__name__}")
    _checks.check_choice(fn, "estimator", estimator, ssao.ESTIMATORS)
    gt_samples = _checks.check_positive_int(fn, "gt_samples", gt_samples)
    repeats = _checks.check_positive_int(fn, "repeats", repeats)
    h, w = scene.shape
    if ground_truth is not None:
        if "ao" not in ground_truth:
            raise ValueError(f"{fn}: the ground truth has no 'ao' array (keys {sorted(ground_truth)})")
        if np.shape(ground_truth["ao"]) != (h, w):
            raise ValueError(
                f"{fn}: the ground truth's ao is {np.shape(ground_truth['ao'])}, the frame (H, W) = {(h, w)}"
            )
        se = ground_truth.get("ao_stderr")
        if se is not None and np.shape(se) != (h, w):
            raise ValueError(f"{fn}: the ground truth's ao_stderr is {np.shape(se)}, the frame (H, W) = {(h, w)}")
    ssao_file = None
    if params is not None:
        if params.get("estimator", estimator) != estimator:
            raise ValueError(f"{fn}: the params are for estimator {params.get('estimator')!r}, not {estimator!r}")
        ssao_file = params.get("ssao")
    fields: dict[str, Any] = {}
    kernel = None if params is None else params.get("ao_kernel")
    if kernel is not None:
        fields.update(denoise="kernel", denoise_radius=len(kernel) - 1)
    config = config_from_scene(scene, outputs=("color", "ao", "ao_raw"), estimator=estimator, **fields)
    materials = materials_from_scene(scene, font=font) if (config.texture or config.decals) else None

    timings = []
    gb, c, r = _timed(gbuffer, scene, repeats=1)
    timings.append(("G-buffer (ray traced)", c, r))
    frame = frame_from_gbuffer(gb, scene.camera)
    fraction = None if ssao_file is None else float(np.asarray(ssao_file.radius))
    rad, reach = ssao_reach(scene, gb.depth, estimator, radius=radius, radius_fraction=fraction)
    p = default_params(config, radius=rad)
    if ssao_file is not None:
        p = dataclasses.replace(
            p, ssao=jax.tree_util.tree_map(_f32, dataclasses.replace(ssao_file, radius=np.float32(rad)))
        )
    if params is not None and params.get("bilateral") is not None:
        p = dataclasses.replace(p, bilateral=jax.tree_util.tree_map(_f32, params["bilateral"]))
    if kernel is not None:
        p = dataclasses.replace(p, ao_kernel=_f32(kernel))

    need = _needs(config)
    ao_raw, c, r = _timed(lambda f, q: _ssao_pass(f, config, q), frame, p, repeats=repeats)
    timings.append((f"SSAO {estimator}", c, r))
    ao, c, r = _timed(lambda a, f, q: _denoise_pass(a, f, config, q), ao_raw, frame, p, repeats=repeats)
    timings.append((f"denoise {config.denoise}", c, r))
    albedo, c, r = _timed(
        lambda f, q, m: _albedo_pass(f, config, q, m, need), frame, p, materials, repeats=repeats, compute=False
    )
    if config.texture or config.decals:
        timings.append(("texture + decals", c, r))
    color, c, r = _timed(lambda a, o, f, q: _composite_pass(a, o, f, q), albedo, ao, frame, p, repeats=repeats)
    timings.append(("composite", c, r))
    _, c, r = _timed(lambda f, q, m: render_frame(f, config, q, m), frame, p, materials, repeats=repeats)
    timings.append(("frame (render_frame)", c, r))

    mask = np.asarray(gb.mask)
    if ground_truth is None:
        key = jax.random.key(seed)
        (gt, se), c, r = _timed(
            lambda k, g: ambient_occlusion(k, scene, g, samples=gt_samples, max_distance=reach), key, gb, repeats=1
        )
        timings.append((f"ground truth AO ({gt_samples} spp)", c, r))
        source, samples = "traced", gt_samples
    else:
        gt = ground_truth["ao"]
        se = ground_truth.get("ao_stderr")
        se = np.zeros((h, w)) if se is None else se
        source, samples = str(ground_truth.get("source", "file")), None
    gt, se = np.asarray(gt, np.float32), np.asarray(se, np.float32)
    images = {
        "color": np.asarray(color, np.float32),
        "ao_raw": np.asarray(ao_raw, np.float32),
        "ao": np.asarray(ao, np.float32),
        "ao_gt": gt,
        "ao_stderr": se,
        "mask": mask,
    }
    errors = {"raw": _errors(images["ao_raw"], gt, mask), "denoised": _errors(images["ao"], gt, mask)}
    se_rms = float(np.sqrt(np.mean(np.square(se[mask], dtype=np.float64)))) if mask.any() else 0.0
    return Evaluation(
        images=images,
        config=config,
        params=p,
        radius=rad,
        reach=reach,
        gt_source=source,
        gt_samples=samples,
        timings=tuple(timings),
        errors=errors,
        gt_stderr_rms=se_rms,
    )
