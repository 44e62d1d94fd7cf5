"""The passes of :func:`~jaxfx.pipeline.render_frame`, each under ``jax.named_scope("jaxfx/<pass>")``,
and the pruning rule that picks them (docs/design.md#pipeline). Shared by ``render`` (the frame)
and ``evaluate`` (which times each pass on its own)."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _numerics, texture
from jaxfx.effects import bilateral, blur, sdf, ssao
from jaxfx.gbuffer import GBuffer
from jaxfx.pipeline.config import PipelineConfig
from jaxfx.pipeline.frame import Frame
from jaxfx.pipeline.materials import DecalLayer, TextureLayer
from jaxfx.pipeline.params import PipelineParams


def needs(config: PipelineConfig) -> set[str]:
    """The passes that the requested outputs need: a subset of :data:`~jaxfx.pipeline.PASSES` and
    ``"albedo"``, ``"ao"`` (the intermediate images to build); a pass not in it is not traced."""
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


def ssao_pass(frame: Frame, config: PipelineConfig, params: PipelineParams) -> jax.Array:
    """The ``jaxfx/ssao`` pass: raw SSAO visibility ``(H, W)`` of the frame (the depth's dtype), with the
    config's estimator, its ``ssao_options`` and ``half_resolution`` (and the traced
    ``params.ssao_softness`` when ``config.smooth_ssao``)."""
    with jax.named_scope("jaxfx/ssao"):
        gb = GBuffer(frame.depth, frame.normal, frame.mask)
        options = dict(config.ssao_options)
        if config.smooth_ssao:
            options["softness"] = params.ssao_softness
        return ssao.ssao(
            gb,
            frame.camera,
            params.ssao,
            estimator=config.estimator,
            half_resolution=config.half_resolution,
            **options,
        )


def _kernel(half: jax.Array, dtype: Any) -> jax.Array:
    """The symmetric kernel ``(2r + 1,)`` of half weights ``(r + 1,)`` (centre first), summing to 1.

    Raises:
      ValueError: weights whose kernel sums to 0 or less (concrete; traced: ``eqx.error_if`` when
        the program runs), which normalised would be all NaN.
    """
    half = jnp.asarray(half).astype(dtype)
    full = jnp.concatenate([half[:0:-1], half])
    total = jnp.sum(full)
    message = "render_frame: params.ao_kernel's symmetric kernel must sum to > 0"
    value = _numerics.concrete(total)
    if value is not None and not value > 0:
        raise ValueError(f"{message}, got weights {np.asarray(half).tolist()}")
    return full / eqx.error_if(total, ~(total > 0), message)


def denoise_pass(ao_raw: jax.Array, frame: Frame, config: PipelineConfig, params: PipelineParams) -> jax.Array:
    """The ``jaxfx/denoise`` pass: ``ao_raw`` ``(H, W)`` denoised by ``config.denoise`` of radius
    ``config.denoise_radius`` pixels (sky pixels exactly 1).

    Raises:
      ValueError: a ``"kernel"`` denoiser whose ``params.ao_kernel`` is not ``(denoise_radius + 1,)``
        or whose kernel does not sum to > 0.
    """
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


def _vec3(params: PipelineParams, name: str, dtype: Any) -> jax.Array:
    """``params.<name>`` as a ``(3,)`` array of ``dtype``; a ValueError naming it for another shape
    (indexing a shorter one would repeat its last entry)."""
    v = jnp.asarray(getattr(params, name), dtype)
    if v.shape != (3,):
        raise ValueError(f"render_frame: params.{name} must be (3,), got shape {v.shape}")
    return v


def albedo_pass(frame: Frame, config: PipelineConfig, params: PipelineParams, materials: Any, need: set[str]):
    """The albedo ``(H, W, 3)`` (compute dtype): the frame's, else ``params.albedo``, through the
    ``jaxfx/texture`` and ``jaxfx/sdf`` passes where ``need`` (:func:`needs`) holds them."""
    dtype = _numerics.compute_dtype(frame.depth.dtype)
    if frame.albedo is not None:
        albedo = frame.albedo.astype(dtype)
    else:
        albedo = jnp.broadcast_to(_vec3(params, "albedo", dtype), frame.shape + (3,))
    if "texture" in need and materials.textures:
        with jax.named_scope("jaxfx/texture"):
            if _one_pass(materials.textures, config.mip_filter):
                albedo = _texture_layers(albedo, frame, materials.textures)
            else:
                for layer in materials.textures:
                    albedo = _texture_layer(albedo, frame, layer, config.mip_filter)
    if "sdf" in need and materials.decals:
        with jax.named_scope("jaxfx/sdf"):
            for layer in materials.decals:
                albedo = _decal_layer(albedo, frame, layer)
    return albedo


def _one_pass(layers, mip_filter: str) -> bool:
    """Whether :func:`_texture_layers` can sample every layer in one pass: trilinear
    minification, filters it has, one layer per primitive, RGB textures of one dtype."""
    prims = [layer.prim for layer in layers]
    return (
        mip_filter == "trilinear"
        and len(set(prims)) == len(prims)
        and all(layer.filter in texture.LAYER_FILTERS for layer in layers)
        and len({(np.shape(layer.pyramid[0])[2:], jnp.result_type(layer.pyramid[0])) for layer in layers}) == 1
        and all(np.ndim(layer.pyramid[0]) == 3 for layer in layers)
    )


def _texture_layers(albedo: jax.Array, frame: Frame, layers) -> jax.Array:
    """``albedo`` times each pixel's own layer's texture, all layers in one pass
    (:func:`jaxfx.texture.sample_layers`): the per-layer result of :func:`_texture_layer`
    to rounding, at the cost of one layer (docs/performance.md#the-whole-frame)."""
    dtype = albedo.dtype
    index = jnp.full(frame.prim_id.shape, -1, jnp.int32)
    for i, layer in enumerate(layers):
        index = jnp.where(frame.prim_id == layer.prim, jnp.int32(i), index)
    tex = texture.sample_layers(
        [tuple(jnp.asarray(t) for t in layer.pyramid) for layer in layers],
        [layer.scale for layer in layers],
        [layer.filter for layer in layers],
        [layer.wrap for layer in layers],
        index,
        frame.uv,
        dtype=dtype,
    )
    return jnp.where((index >= 0)[..., None], albedo * tex, albedo)


def _texture_layer(albedo: jax.Array, frame: Frame, layer: TextureLayer, mip_filter: str) -> jax.Array:
    """``albedo`` times the layer's texture on its primitive's pixels."""
    dtype = albedo.dtype
    uv = frame.uv.astype(dtype) * jnp.asarray(layer.scale, dtype).reshape(1, 1, 2)
    pyramid = tuple(jnp.asarray(t, dtype) for t in layer.pyramid)
    ddx, ddy = texture.uv_derivatives_quad(uv)
    lod = texture.lod_from_derivatives(ddx, ddy, pyramid[0].shape[:2])
    # uv and lod in buffers of their own: fused into the samplers, the scaling, the quad
    # differences and the log2 would be recomputed for every tap of every channel
    uv, lod = _numerics.materialize((uv, lod))
    on = (frame.prim_id == layer.prim)[..., None]
    minified = texture.sample_mip(pyramid, uv, lod, filter=mip_filter, wrap=layer.wrap)
    if layer.filter == "linear" and mip_filter == "trilinear":
        # at lod <= 0 the trilinear sample is level 0's bilinear one (weight 0 on level 1),
        # the same taps and arithmetic as the magnified sample: one sampler, not two
        return jnp.where(on, albedo * minified, albedo)
    magnified = texture.sample(pyramid[0], uv, filter=layer.filter, wrap=layer.wrap)
    tex = jnp.where((lod > 0)[..., None], minified, magnified)
    return jnp.where(on, albedo * tex, albedo)


def _decal_layer(albedo: jax.Array, frame: Frame, layer: DecalLayer) -> jax.Array:
    """The layer's SDF decal composited ("over") onto ``albedo`` on its primitive's pixels.

    :func:`jaxfx.effects.sdf.decal` with ``onto``: only the tiles of the frame the decal can
    reach are shaded and composited, the rest of ``albedo`` is not touched (2.8x faster than
    shading every pixel, for two decals on 2% of a 960x540 frame). Compacting the pixels
    inside the decal's widened rectangle instead (a ``jnp.nonzero`` gather, then a scatter
    back) cost more than shading the whole frame (docs/performance.md#the-whole-frame)."""
    dtype = albedo.dtype
    suv = frame.uv.astype(dtype)
    a = jnp.asarray(layer.transform, dtype)
    tex = jnp.asarray(layer.texture, dtype)
    on = frame.prim_id == layer.prim  # the decal takes its uv derivatives from 2 x 2 quads
    check = not layer.spread_checked  # a concrete style was checked when the layer was built
    return sdf.decal(
        tex, suv, a, on, params=layer.style, spread=layer.spread, layers=layer.layers, check_spread=check, onto=albedo
    )


def composite_pass(albedo: jax.Array, ao: jax.Array, frame: Frame, params: PipelineParams) -> jax.Array:
    """The ``jaxfx/composite`` pass: ``albedo * (ambient * ao + direct * max(0, n . l))`` ``(H, W, 3)``,
    the sky colour where the mask is off (compute dtype)."""
    with jax.named_scope("jaxfx/composite"):
        dtype = _numerics.compute_dtype(frame.depth.dtype)
        # The passes' last steps in buffers of their own: fused into this (H, W, 3) loop, the
        # denoiser's last pass and the albedo's gathers ran once per colour channel.
        albedo, ao = _numerics.materialize((albedo, ao))
        n = frame.normal.astype(dtype)
        light, _ = _numerics.normalize3(tuple(_vec3(params, "light_dir", dtype)[i] for i in range(3)))
        lambert = jnp.clip(_numerics.dot3(tuple(n[..., i] for i in range(3)), light), 0.0, 1.0)
        shade = jnp.asarray(params.ambient, dtype) * ao.astype(dtype) + jnp.asarray(params.direct, dtype) * lambert
        lit = albedo.astype(dtype) * shade[..., None]
        sky = jnp.broadcast_to(_vec3(params, "sky", dtype), lit.shape)
        return jnp.where(frame.mask[..., None], lit, sky)


def post_pass(color: jax.Array, config: PipelineConfig, params: PipelineParams) -> jax.Array:
    """The ``jaxfx/post`` pass: ``color`` ``(H, W, 3)`` Gaussian-blurred by ``params.post_sigma`` pixels,
    ``config.post_radius`` taps each side."""
    with jax.named_scope("jaxfx/post"):
        return blur.gaussian(color, params.post_sigma, radius=config.post_radius)
