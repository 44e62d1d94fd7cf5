"""The pipeline's input: :class:`Frame` (a G-buffer as plain arrays and its camera),
:func:`frame_from_gbuffer` and :func:`stack_frames` for batches (docs/design.md#pipeline).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks
from jaxfx.camera import Camera, normals_from_depth
from jaxfx.gbuffer import GBuffer

__all__ = [
    "Frame",
    "frame_from_gbuffer",
    "stack_frames",
]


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
