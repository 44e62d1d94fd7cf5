"""Textures and decals as arrays for the texture and decal passes (:class:`Materials`), and the
configuration and materials a :class:`~jaxfx.scene.Scene` needs (docs/design.md#pipeline).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks, _numerics, texture
from jaxfx.effects import sdf
from jaxfx.pipeline._common import f32
from jaxfx.pipeline.config import PipelineConfig

__all__ = [
    "TextureLayer",
    "DecalLayer",
    "Materials",
    "config_from_scene",
    "materials_from_scene",
]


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
      layers: the style's optional layers (names from :data:`jaxfx.effects.sdf.LAYERS`) the
        pass computes (static). Default: decided here, at construction, from the style
        (:func:`jaxfx.effects.sdf.style_layers`: a glow or shadow of alpha 0 is left out), so
        the program stays the same when the layer's arrays are later traced - an argument of
        your ``jit``, or :func:`render_batch`'s. Name them to keep a layer that starts at 0
        (fitting a glow from nothing); a layer left out draws nothing whatever its fields.

    A style given concretely is checked against the spread here (its effects must not reach
    beyond ``spread`` texels from the edge, :func:`jaxfx.effects.sdf.effect_reach`), and the
    pass does not check it again; a style traced at construction is checked when rendered
    (an ``equinox.error_if`` under ``jit``). Values traced later (a fit moving the widths)
    are not checked: keep them within the spread.

    Raises:
      TypeError: ``style`` not an SDFStyle.
      ValueError: unknown ``layers``, a concrete style reaching beyond ``spread``.
    """

    prim: int = eqx.field(static=True)
    texture: jax.Array
    transform: jax.Array
    style: sdf.SDFStyle
    spread: float = eqx.field(static=True, default=4.0)
    layers: tuple[str, ...] | None = eqx.field(static=True, default=None)
    spread_checked: bool = eqx.field(static=True, init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.style, sdf.SDFStyle):
            raise TypeError(f"DecalLayer: style must be an SDFStyle, got {type(self.style).__name__}")
        if self.layers is None:
            self.layers = sdf.style_layers(self.style)
        elif isinstance(self.layers, str) or not set(self.layers) <= set(sdf.LAYERS):
            raise ValueError(f"DecalLayer: layers must be a tuple of names from {sdf.LAYERS}, got {self.layers!r}")
        else:
            self.layers = tuple(k for k in sdf.LAYERS if k in self.layers)
        # checked once here rather than per frame: the pass's run-time check under jit is an
        # error_if over the frame (about 4 % of the texture + decal passes, 1.06x -> 1.02x in
        # one interleaved run on a slow phase)
        reach = _numerics.concrete(sdf.effect_reach(self.style, self.layers))
        self.spread_checked = reach is not None
        if self.spread_checked and float(reach) > self.spread * (1 + 1e-6):
            raise ValueError(
                f"DecalLayer: the style's effects reach {float(reach):.4g} texels from the edge, beyond the "
                f"spread {self.spread:.4g}; encode with a larger spread or narrow the outline/glow/shadow/softness"
            )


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
        try:
            img = _rgb(texture_image(spec, size=texture_size))
        except OSError as e:  # a path that exists but is not an image imageio can read
            raise ValueError(f"{fn}: primitive {prim}'s texture image {spec.image}: {e}") from e
        textures.append(
            TextureLayer(
                prim=prim,
                pyramid=texture.mip_pyramid(jnp.asarray(img)),
                scale=f32(spec.scale),
                filter=spec.filter,
                wrap=spec.wrap,
            )
        )
    for prim, spec in enumerate(scene.decals):
        if spec is not None:
            try:
                decals.append(_decal_layer_of(prim, spec, texels, font))
            except OSError as e:
                raise ValueError(f"{fn}: primitive {prim}'s decal: {e}") from e
    return Materials(textures=tuple(textures), decals=tuple(decals))
