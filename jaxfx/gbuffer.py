"""G-buffer pytree; normal+depth packing; downsampling for reduced-resolution effects.

A G-buffer holds one frame's geometry as seen by a :class:`jaxfx.camera.Camera`: linear
view-space depth (``+inf`` where nothing is hit), unit view-space normals facing the camera,
and optional world-space normals, world positions, surface uv, primitive ids and albedo.

Packing (:func:`pack_normal_depth`) stores the normal in two octahedral-mapped channels
(Cigolle et al. 2014, "A Survey of Efficient Representations for Independent Unit Vectors")
and depth in a third, the "one texture for normals and depth" of the classic SSAO article.
Round-trip error (measured in ``tests/test_gbuffer.py`` over 200k random unit vectors):
float32 channels: <= 1e-6 rad; ``bits=16`` quantised channels: <= 7e-5 rad (0.004 deg);
``bits=10``: <= 4.2e-3 rad (0.24 deg); ``bits=8``: <= 1.7e-2 rad (0.97 deg). Depth is kept as is.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxfx import _checks
from jaxfx._numerics import compute_dtype, safe_divide, scaled3

__all__ = [
    "GBuffer",
    "octahedral_encode",
    "octahedral_decode",
    "pack_normal_depth",
    "unpack_normal_depth",
    "downsample",
    "DEPTH_MODES",
]

DEPTH_MODES = ("min", "max", "nearest")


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
      mask:         (H, W) bool, True where something was hit (by default where depth is
                    finite and > 0).

    Build with ``GBuffer(depth, normal, mask=None, ...)``; the mask is derived from depth
    when not given. Raises ``TypeError`` for non-floating arrays (``prim_id``: non-integer)
    and ``ValueError`` for shapes other than the above. A batch of G-buffers (leading frame axis on every array) is what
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
            if arr is None:
                continue
            if name == "prim_id":
                if not jnp.issubdtype(jnp.result_type(arr), jnp.integer):
                    raise TypeError(f"{fn}: prim_id must be an integer array, got {jnp.result_type(arr)}")
            else:
                _checks.check_floating(fn, name, arr)  # integer positions had been used as they came
            if tuple(jnp.shape(arr)) != depth.shape + trail:
                raise ValueError(f"{fn}: {name} must have shape {depth.shape + trail}, got {jnp.shape(arr)}")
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


def _sign(x: jax.Array) -> jax.Array:
    """+1 for x >= 0 (including -0.0 and 0), -1 otherwise (the octahedral fold needs sign(0) = 1)."""
    return jnp.where(x >= 0, jnp.asarray(1.0, x.dtype), jnp.asarray(-1.0, x.dtype))


def octahedral_encode(n: jax.Array) -> jax.Array:
    """Octahedral map of unit vectors (..., 3) to (..., 2) in [-1, 1]^2.

    ``p = n.xy / (|x| + |y| + |z|)``, folded over the diagonals for ``z < 0``. A zero vector
    maps to (0, 0) (decoded as +z). Finite gradients everywhere.

    Args:
      n: (..., 3) floating vectors (unit length expected; only the direction matters).
    Returns:
      (..., 2) in [-1, 1]^2, n's dtype (half precision computed in float32).
    Raises:
      ValueError: no trailing axis of size 3; TypeError: non-floating n.
    """
    fn = "octahedral_encode"
    n = _checks.as_array(fn, "n", n)
    _checks.check_floating(fn, "n", n)
    _checks.check_trailing(fn, "n", n, 3)
    n = jnp.asarray(n)
    out_dtype = n.dtype
    n = n.astype(compute_dtype(out_dtype))
    # on planes, not reductions over the trailing axis of 3 (as octahedral_decode); divided by
    # the largest |component| first: no overflow in the L1 sum
    (sx, sy, sz), _ = scaled3((n[..., 0], n[..., 1], n[..., 2]))
    l1 = jnp.abs(sx) + jnp.abs(sy) + jnp.abs(sz)
    x = safe_divide(sx, l1)
    y = safe_divide(sy, l1)
    fold = sz < 0
    fx = (1.0 - jnp.abs(y)) * _sign(x)
    fy = (1.0 - jnp.abs(x)) * _sign(y)
    return jnp.stack([jnp.where(fold, fx, x), jnp.where(fold, fy, y)], axis=-1).astype(out_dtype)


def octahedral_decode(e: jax.Array) -> jax.Array:
    """Inverse of :func:`octahedral_encode`: (..., 2) in [-1, 1]^2 to unit vectors (..., 3).

    Inputs outside the square are clamped into it (NaN decodes as +z).

    Args:
      e: (..., 2) floating octahedral coordinates.
    Returns:
      (..., 3) unit vectors in e's dtype (half precision computed in float32).
    Raises:
      ValueError: no trailing axis of size 2; TypeError: non-floating e.
    """
    fn = "octahedral_decode"
    e = _checks.as_array(fn, "e", e)
    _checks.check_floating(fn, "e", e)
    _checks.check_trailing(fn, "e", e, 2)
    e = jnp.asarray(e)
    out_dtype = e.dtype
    e = e.astype(compute_dtype(out_dtype))
    e = jnp.clip(jnp.where(jnp.isnan(e), jnp.zeros((), e.dtype), e), -1.0, 1.0)
    x, y = e[..., 0], e[..., 1]
    z = 1.0 - jnp.abs(x) - jnp.abs(y)
    fold = z < 0
    x, y = (
        jnp.where(fold, (1.0 - jnp.abs(y)) * _sign(x), x),
        jnp.where(fold, (1.0 - jnp.abs(x)) * _sign(y), y),
    )
    # on planes: a sum over a trailing axis of 3 compiles to a slow library fusion on XLA:CPU
    # (docs/performance.md#planes-not-channels)
    inv = jax.lax.rsqrt(x * x + y * y + z * z)  # |v|^2 >= 1/3
    return jnp.stack([x * inv, y * inv, z * inv], axis=-1).astype(out_dtype)


def pack_normal_depth(normal: jax.Array, depth: jax.Array, *, bits: int | None = None) -> jax.Array:
    """Pack unit normals (H, W, 3) and linear depth (H, W) into one (H, W, 3) texture.

    Channels: octahedral normal mapped to [0, 1] (two channels) and depth unchanged (sky
    stays ``+inf``). With ``bits`` (1..16) the two normal channels are quantised to
    ``2^bits - 1`` levels, as an 8/10/16-bit render target would store them (the error
    table is in the module docstring). Works on any leading shape (...), not only (H, W).

    Args:
      normal: (..., 3) unit normals; depth: (...) of the same dtype; bits: 1..16 or None.
    Returns:
      (..., 3) packed texture in the inputs' dtype.
    Raises:
      ValueError: shapes or dtypes that do not match, bits out of range.
      TypeError: non-floating inputs, bits not an integer.
    """
    fn = "pack_normal_depth"
    normal = _checks.as_array(fn, "normal", normal)
    depth = _checks.as_array(fn, "depth", depth)
    _checks.check_floating(fn, "normal", normal)
    _checks.check_trailing(fn, "normal", normal, 3)
    _checks.check_floating(fn, "depth", depth)
    normal, depth = jnp.asarray(normal), jnp.asarray(depth)
    if depth.shape != normal.shape[:-1] or depth.dtype != normal.dtype:
        raise ValueError(
            f"{fn}: depth must have shape {normal.shape[:-1]} and dtype {normal.dtype}, got {depth.dtype}{depth.shape}"
        )
    e = 0.5 * octahedral_encode(normal.astype(compute_dtype(normal.dtype))) + 0.5
    if bits is not None:
        bits = _checks.check_positive_int(fn, "bits", bits)
        if bits > 16:
            raise ValueError(f"{fn}: bits must be in 1..16, got {bits}")
        scale = float(2**bits - 1)
        e = jnp.round(e * scale) / scale
    return jnp.concatenate([e.astype(depth.dtype), depth[..., None]], axis=-1)


def unpack_normal_depth(packed: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Inverse of :func:`pack_normal_depth`: (..., 3) to ``(normal (..., 3), depth (...))``.

    Args:
      packed: (..., 3) floating packed texture.
    Returns:
      ``(normal (..., 3), depth (...))`` in packed's dtype.
    Raises:
      ValueError: no trailing axis of size 3; TypeError: non-floating input.
    """
    fn = "unpack_normal_depth"
    packed = _checks.as_array(fn, "packed", packed)
    _checks.check_floating(fn, "packed", packed)
    _checks.check_trailing(fn, "packed", packed, 3)
    packed = jnp.asarray(packed)
    e = 2.0 * packed[..., :2].astype(compute_dtype(packed.dtype)) - 1.0
    return octahedral_decode(e).astype(packed.dtype), packed[..., 2]


def downsample(gbuffer: GBuffer, *, depth_mode: str = "min") -> GBuffer:
    """Half-resolution G-buffer (H/2, W/2) for effects run at reduced resolution.

    Low-resolution pixel ``(i, j)`` stands for the 2 x 2 block of pixels ``2i..2i+1`` x
    ``2j..2j+1``; its uv centre is the block's centre, so the same camera at half the
    width and height (:func:`jaxfx.camera.with_resolution`) describes it exactly. One
    pixel of the block is *chosen* and every field (depth, normal, position, uv, ids,
    albedo, mask) is taken from that pixel: nothing is averaged across an edge.

    ``depth_mode``: ``"min"`` (nearest surface; sky only if the whole block is sky),
    ``"max"`` (farthest), or ``"nearest"`` (the top-left pixel, point sampling).
    H and W must be even.

    Args:
      gbuffer: a single-frame :class:`GBuffer` (H, W even); depth_mode: as above.
    Returns:
      A :class:`GBuffer` of (H/2, W/2), every field's dtype kept.
    Raises:
      TypeError: not a GBuffer; ValueError: odd sizes, a batch, unknown depth_mode.
    """
    fn = "downsample"
    if not isinstance(gbuffer, GBuffer):
        raise TypeError(f"{fn}: gbuffer must be a GBuffer, got {type(gbuffer).__name__}")
    _checks.check_choice(fn, "depth_mode", depth_mode, DEPTH_MODES)
    h, w = gbuffer.shape
    if h % 2 or w % 2 or gbuffer.depth.ndim != 2:
        raise ValueError(
            f"{fn}: gbuffer must be a single frame with even (H, W), got depth shape {gbuffer.depth.shape}"
        )
    d = gbuffer.depth
    blocks = d.reshape(h // 2, 2, w // 2, 2).transpose(0, 2, 1, 3).reshape(h // 2, w // 2, 4)
    if depth_mode == "nearest":
        choice = jnp.zeros((h // 2, w // 2), jnp.int32)
    else:
        # sky (inf/NaN) sorts last for "min" and first for "max"
        key = jnp.where(jnp.isfinite(blocks) & (blocks > 0), blocks, jnp.inf)
        choice = (
            jnp.argmin(key, axis=-1)
            if depth_mode == "min"
            else jnp.argmax(jnp.where(jnp.isfinite(key), key, -jnp.inf), axis=-1)
        )
        choice = choice.astype(jnp.int32)
    rows = 2 * jnp.arange(h // 2, dtype=jnp.int32)[:, None] + choice // 2
    cols = 2 * jnp.arange(w // 2, dtype=jnp.int32)[None, :] + choice % 2

    def pick(x):
        if x is None:
            return None
        # "nearest": the top-left pixels as strided slices, 1.9-2.4x faster than the gather at 1080p
        return x[0::2, 0::2] if depth_mode == "nearest" else x[rows, cols]

    return GBuffer(
        pick(gbuffer.depth),
        pick(gbuffer.normal),
        pick(gbuffer.mask),
        world_normal=pick(gbuffer.world_normal),
        position=pick(gbuffer.position),
        uv=pick(gbuffer.uv),
        prim_id=pick(gbuffer.prim_id),
        albedo=pick(gbuffer.albedo),
    )
