"""G-buffer pytree; normal+depth packing; downsampling for reduced-resolution effects.

WORK IN PROGRESS - the GBuffer class below is final, the functions are being written.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxfx import _checks

__all__ = ["GBuffer"]


class GBuffer(eqx.Module):
    """Per-pixel geometry of one frame (all arrays share the leading (H, W)).

    Fields:
      depth:        (H, W) float, linear view-space depth (world units, > 0); ``+inf`` = sky.
      normal:       (H, W, 3) float, unit *view-space* normals facing the camera;
                    ``(0, 0, 1)`` on sky pixels.
      world_normal: (H, W, 3) float or None, unit world-space normals facing the camera.
      position:     (H, W, 3) float or None, world-space hit positions (sky: 0).
      uv:           (H, W, 2) float or None, per-primitive surface uv (texturing), sky: 0.
      prim_id:      (H, W) int32 or None, index of the primitive hit, -1 on sky.
      albedo:       (H, W, 3) float or None, surface albedo in [0, 1], sky: 0.
      mask:         (H, W) bool, True where something was hit (= isfinite(depth) by default).

    Build with ``GBuffer(depth, normal, mask=None, ...)``; the mask is derived from depth
    when not given. A batch of G-buffers (leading frame axis on every array) is what
    ``jax.vmap`` maps over.
    """

    depth: jax.Array
    normal: jax.Array
    mask: jax.Array
    world_normal: jax.Array | None = None
    position: jax.Array | None = None
    uv: jax.Array | None = None
    prim_id: jax.Array | None = None
    albedo: jax.Array | None = None

    def __init__(
        self,
        depth: Any,
        normal: Any,
        mask: Any = None,
        *,
        world_normal: Any = None,
        position: Any = None,
        uv: Any = None,
        prim_id: Any = None,
        albedo: Any = None,
    ):
        fn = "GBuffer"
        _checks.check_floating(fn, "depth", depth)
        _checks.check_floating(fn, "normal", normal)
        depth = jnp.asarray(depth)
        normal = jnp.asarray(normal)
        hw = depth.shape[-2:] if depth.ndim >= 2 else depth.shape
        if depth.ndim < 2:
            raise ValueError(f"{fn}: depth must be (H, W), got shape {depth.shape}")
        if normal.shape != depth.shape + (3,):
            raise ValueError(f"{fn}: normal must have shape {depth.shape + (3,)}, got {normal.shape}")
        if mask is None:
            mask = jnp.isfinite(depth) & (depth > 0)
        mask = jnp.asarray(mask)
        if mask.shape != depth.shape or mask.dtype != jnp.bool_:
            raise ValueError(f"{fn}: mask must be a bool array of shape {depth.shape}, got {mask.dtype}{mask.shape}")
        for name, arr, trail in (
            ("world_normal", world_normal, (3,)),
            ("position", position, (3,)),
            ("uv", uv, (2,)),
            ("albedo", albedo, (3,)),
            ("prim_id", prim_id, ()),
        ):
            if arr is not None and tuple(jnp.shape(arr)) != depth.shape + trail:
                raise ValueError(f"{fn}: {name} must have shape {depth.shape + trail}, got {jnp.shape(arr)}")
        del hw
        self.depth = depth
        self.normal = normal
        self.mask = mask
        self.world_normal = None if world_normal is None else jnp.asarray(world_normal)
        self.position = None if position is None else jnp.asarray(position)
        self.uv = None if uv is None else jnp.asarray(uv)
        self.prim_id = None if prim_id is None else jnp.asarray(prim_id, jnp.int32)
        self.albedo = None if albedo is None else jnp.asarray(albedo)

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the frame."""
        return tuple(self.depth.shape[-2:])
