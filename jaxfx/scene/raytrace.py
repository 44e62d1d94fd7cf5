"""Pure-JAX ray tracing of scenes: G-buffers, ray-traced ground-truth AO, any-hit queries.

Conventions (docs/design.md#conventions, docs/references.md#ambient-occlusion), stated once:

* Primary rays start at the camera eye and go through pixel centres
  (:func:`jaxfx.camera.ray_directions`); near/far clip linear depth ``t (d·f)``: a surface
  closer than ``near`` is cut away (what lies behind it is seen), one beyond ``far`` is sky.
* Every surface is two-sided. Normals (world and view space) face the camera. Ties between
  primitives at exactly the same distance go to the lower primitive index.
* AO rays start at the hit point offset along the camera-facing normal by
  ``max(2e-6 max_i |p_i|, 2e-5 |p - eye|)`` (:func:`ao_ray_offset`: it scales with the scene),
  are cosine distributed about that normal (``r = sqrt(u1)``, ``φ = 2π u2``, local
  ``(r cos φ, r sin φ, sqrt(1 - u1))``), and a ray is occluded when it hits anything at a
  distance ``0 < t < max_distance`` from its origin.
  Visibility is ``1 - occluded / N`` with binomial standard error ``sqrt(V (1 - V) / N)``.

Implementation (docs/references.md#ray-tracing): primitives are held as a structure of arrays;
the rays of a chunk of pixels are separate x, y, z planes. Two ways to find hits, with the same
intersection kernels (:mod:`jaxfx.scene._intersect`) and so the same answers: the *flat loop*
tests each primitive against all rays in one elementwise kernel (blocks of 4 primitives
unrolled, more in a ``fori_loop``), cost linear in the primitive count; the *BVH*
(:mod:`jaxfx.scene.bvh`) holds spheres, boxes and triangles (planes are always flat-tested) and
costs about log(primitives) steps per ray. ``bvh=None`` picks the BVH from
:data:`BVH_CUTOVER` bounded primitives up for any hit, :data:`BVH_CUTOVER_GBUFFER` for the
G-buffer (measured); ``True`` / ``False`` force it. Pixels are
processed in chunks (``lax.map``), AO samples are a ``fori_loop`` inside a chunk, so memory is
bounded by the chunk and independent of the sample count. AO rays use division-free any-hit
tests and a polynomial ``cos``/``sin``.

Intersections are robust in float32: sphere roots use the stable quadratic with the
discriminant ``r² - |f - (f·d) d|²`` and ``c = (|f| - r)(|f| + r)``; slab tests treat rays
parallel to a face explicitly; triangles are Möller-Trumbore with a barycentric tolerance of
``64 ε`` so rays cannot slip between triangles sharing an edge; hits at ``t <= tmin`` (behind
the origin) are rejected. Every division and square root is guarded (double ``where``), so
values and gradients are finite.
"""

from __future__ import annotations

import functools
import math
import os
import sys
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxfx import _checks
from jaxfx._numerics import ao_ray_offset as _offset
from jaxfx._numerics import dot3, normalize3, orthonormal_basis, safe_sqrt, unit3_or_up
from jaxfx.camera import Camera, ray_directions, world_to_view_direction
from jaxfx.gbuffer import GBuffer
from jaxfx.scene._intersect import Geom, any_hit_flat, closest_flat, geometry
from jaxfx.scene.bvh import BVH, BVH_KINDS, any_hit, closest_hit, tables
from jaxfx.scene.primitives import MAX_SAMPLES, Scene
from jaxfx.xla import compute_jit

__all__ = [
    "trace_gbuffer",
    "gbuffer",
    "ambient_occlusion",
    "occluded",
    "ao_ray_offset",
    "SAMPLERS",
    "BVH_CUTOVER",
    "BVH_CUTOVER_GBUFFER",
    "AO_BATCH",
]

SAMPLERS = ("r2", "random")

# R2 low-discrepancy sequence (Roberts 2018): alpha = (1/g, 1/g^2), g the plastic number,
# as 0.32 fixed point so that frac(shift + k alpha) is exact in uint32 arithmetic.
_PLASTIC = 1.32471795724474602596
_R2 = tuple(int(round((x % 1.0) * 2.0**32)) % 2**32 for x in (1.0 / _PLASTIC, 1.0 / _PLASTIC**2))


def _cos_sin_turns(u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(cos 2πu, sin 2πu)`` for u in [0, 1), vectorisable: quadrant reduction and Taylor
    polynomials on [-π/4, π/4] (error below 1 ulp of float32; more terms for float64)."""
    q = jnp.round(4.0 * u)
    a = (u - 0.25 * q) * (2.0 * math.pi)  # in [-π/4, π/4]
    a2 = a * a
    terms = 7 if jnp.finfo(u.dtype).bits > 32 else 4
    sn, cs = jnp.ones_like(a), jnp.ones_like(a)
    for k in range(terms, 0, -1):  # Horner: sin = a (1 - a²/(2·3) (1 - a²/(4·5) ...))
        sn = 1.0 - a2 * sn / ((2 * k) * (2 * k + 1))
        cs = 1.0 - a2 * cs / ((2 * k - 1) * (2 * k))
    sn = a * sn
    quad = q.astype(jnp.int32) & 3
    c = jnp.where(quad == 0, cs, jnp.where(quad == 1, -sn, jnp.where(quad == 2, -cs, sn)))
    s = jnp.where(quad == 0, sn, jnp.where(quad == 1, cs, jnp.where(quad == 2, -sn, -cs)))
    return c, s


# --- chunking ---------------------------------------------------------------------------------


def _chunks(x: jax.Array, size: int) -> jax.Array:
    """(k, P) -> (n, k, size), zero padded."""
    k, p = x.shape
    n = -(-p // size)
    x = jnp.pad(x, ((0, 0), (0, n * size - p)))
    return jnp.moveaxis(x.reshape(k, n, size), 1, 0)


def _unchunk(y: jax.Array, p: int, shape: tuple[int, int]) -> jax.Array:
    """(n, k, size) -> (H, W, k)."""
    k = y.shape[1]
    y = jnp.moveaxis(y, 0, 1).reshape(k, -1)[:, :p]
    return jnp.moveaxis(y.reshape((k,) + shape), 0, -1)


def _chunk_size(fn: str, chunk_size: Any, pixels: int) -> int:
    size = _checks.check_positive_int(fn, "chunk_size", chunk_size)
    return min(size, pixels)


def _map(body, xs):
    """``lax.map`` over chunks; a single chunk is traced directly (no loop to compile or
    differentiate through)."""
    if jax.tree_util.tree_leaves(xs)[0].shape[0] == 1:
        out = body(jax.tree_util.tree_map(lambda x: x[0], xs))
        return jax.tree_util.tree_map(lambda x: x[None], out)
    return jax.lax.map(body, xs)


def _progress(label: str, total: int, i: Any) -> None:
    done = int(i) + 1
    end = "\n" if done == total else ""
    print(f"\r{label}: {done}/{total} chunks ({100 * done // total}%)", end=end, file=sys.stderr, flush=True)


def _check_scene(fn: str, scene: Any) -> Scene:
    if not isinstance(scene, Scene):
        raise TypeError(f"{fn}: scene must be a jaxfx.scene.Scene, got {type(scene).__name__}")
    return scene


# --- acceleration -----------------------------------------------------------------------------

BVH_CUTOVER = 700
"""Any-hit queries (AO, :func:`occluded`) with ``bvh=None`` use the BVH from this many bounded
primitives (spheres, boxes, triangles) up.

Measured with occlusion rays on bumpy sphere meshes (docs/performance.md ("Ray tracing")): the flat
loop is faster at 588 triangles, the BVH at 972."""

BVH_CUTOVER_GBUFFER = 64
"""The G-buffer (closest hit) with ``bvh=None`` uses the BVH from this many bounded primitives up
(measured as :data:`BVH_CUTOVER`: the flat loop, one primitive per step, is faster at 48
triangles, the BVH at 108)."""


def _bounded(scene: Scene) -> int:
    return int(scene.sphere_radius.shape[0] + scene.box_min.shape[0] + scene.tri_faces.shape[0])


def _pick_bvh(fn: str, scene: Scene, bvh: Any, *, cutover: int = BVH_CUTOVER) -> BVH | None:
    if bvh is not None and not isinstance(bvh, bool):
        raise TypeError(f"{fn}: bvh must be True, False or None (automatic), got {type(bvh).__name__} {bvh!r}")
    if scene.bvh is None or bvh is False:
        return None
    return scene.bvh if bvh or _bounded(scene) >= cutover else None


def _accel_closest(bvh: BVH | None, geom: Geom):
    if bvh is None:
        return None, ()
    tab = tables(bvh, geom)

    def accel(o, d, tmin, tmax, state):
        return closest_hit(tab, o, d, tmin, tmax, state)

    return accel, BVH_KINDS


def _accel_any(bvh: BVH | None, geom: Geom):
    if bvh is None:
        return None, ()
    tab = tables(bvh, geom)
    return (lambda ray, occ: any_hit(tab, ray, occ)), BVH_KINDS


# --- G-buffer ---------------------------------------------------------------------------------


@compute_jit(static_argnames=("chunk", "progress"))
def _gbuffer_impl(geom: Geom, bvh: BVH | None, camera: Camera, albedo: jax.Array, *, chunk: int, progress: bool):
    dtype = camera.eye.dtype
    accel, skip = _accel_closest(bvh, geom)
    h, w = camera.shape
    p = h * w
    dirs = ray_directions(camera).reshape(p, 3).T
    xs = _chunks(dirs, chunk)
    n = xs.shape[0]
    eye, fwd = camera.eye, camera.forward

    def body(args):
        i, dch = args
        d = (dch[0], dch[1], dch[2])
        o = tuple(jnp.broadcast_to(eye[k], d[0].shape) for k in range(3))
        df = dot3(d, fwd)
        tmin, tmax = camera.near / df, camera.far / df
        t, nrm, uv, pid, hit = closest_flat(geom, o, d, tmin, tmax, dtype, skip=skip, accel=accel)
        pos = jnp.stack([jnp.where(hit, o[k] + t * d[k], 0.0) for k in range(3)])
        depth = jnp.where(hit, t * df, jnp.inf)
        if progress:
            jax.debug.callback(functools.partial(_progress, "jaxfx gbuffer", n), i)
        floats = jnp.concatenate([depth[None], jnp.stack(nrm), pos, jnp.stack(uv)])
        return floats, pid, hit

    floats, pid, hit = _map(body, (jnp.arange(n), xs))
    floats = _unchunk(floats, p, (h, w))
    pid = _unchunk(pid[:, None], p, (h, w))[..., 0]
    mask = _unchunk(hit[:, None], p, (h, w))[..., 0]
    depth = floats[..., 0]
    m3 = mask[..., None]
    sky_world = -camera.forward
    world_normal = jnp.where(m3, floats[..., 1:4], sky_world)
    normal = jnp.where(m3, world_to_view_direction(camera, world_normal), jnp.asarray([0.0, 0.0, 1.0], dtype))
    position = floats[..., 4:7]
    uv = jnp.where(m3, floats[..., 7:9], 0.0)
    alb = jnp.where(m3, albedo[jnp.maximum(pid, 0)], 0.0) if albedo.shape[0] else jnp.zeros((h, w, 3), dtype)
    return GBuffer(depth, normal, mask, world_normal=world_normal, position=position, uv=uv, prim_id=pid, albedo=alb)


def trace_gbuffer(scene: Scene, *, chunk_size: int = 65536, progress: bool = False, bvh: bool | None = None) -> GBuffer:
    """Ray-trace the G-buffer of ``scene`` seen by its camera (docs/design.md#scene-format).

    One primary ray per pixel centre. Returns a :class:`~jaxfx.gbuffer.GBuffer` of shape
    (H, W) = ``scene.camera.shape`` in the scene's dtype with

    * ``depth`` (H, W): linear view depth (world units), ``+inf`` where nothing is hit
      between the near and far clip planes;
    * ``normal`` (H, W, 3): unit view-space normal facing the camera, ``(0, 0, 1)`` on sky;
    * ``world_normal`` (H, W, 3): the same normal in world space (sky: ``-forward``, the
      world image of view ``(0, 0, 1)``);
    * ``position`` (H, W, 3): world-space hit point (sky: 0);
    * ``uv`` (H, W, 2): the primitive's surface uv (rules in :mod:`jaxfx.scene.primitives`;
      sky: 0);
    * ``prim_id`` (H, W) int32: index of the primitive hit, -1 on sky;
    * ``albedo`` (H, W, 3): the primitive's albedo (sky: 0); ``mask`` (H, W): hit.

    ``chunk_size`` pixels are traced at a time (memory is O(chunk_size)); the result does
    not depend on it beyond float rounding (a few ulps where the compiled arithmetic differs);
    ``progress`` prints a progress line to stderr. ``bvh``: ``True`` / ``False`` force / forbid
    the BVH, ``None`` (default) uses it from :data:`BVH_CUTOVER_GBUFFER` bounded primitives up; the
    G-buffer is the same either way (bit for bit in the tests).

    Raises: ``TypeError`` for a non-Scene or a non-bool ``bvh``; ``ValueError`` for a bad
    ``chunk_size`` or a frame whose G-buffer cannot fit in the available memory (checked before
    tracing).
    Differentiable with respect to the scene's arrays (``equinox.filter_grad``), finite
    everywhere. Works under ``jit`` and ``vmap``.

    Example: ``gb = trace_gbuffer(load_scene("sphere_on_plane"))``.
    """
    return _trace_gbuffer("trace_gbuffer", scene, chunk_size, progress, bvh)


gbuffer = trace_gbuffer
"""Alias of :func:`trace_gbuffer` (the name it had first)."""


GBUFFER_BYTES_PER_PIXEL = 17
"""Scene-dtype numbers per pixel of a traced G-buffer (depth, 2 normals, position, uv, albedo,
prim_id, mask), about twice that while it is assembled."""


def _available_memory() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _check_frame_memory(fn: str, camera: Camera) -> None:
    """Refuse a frame whose G-buffer cannot fit in memory, before anything is traced."""
    h, w = camera.shape
    need = 2 * GBUFFER_BYTES_PER_PIXEL * jnp.dtype(camera.eye.dtype).itemsize * h * w
    have = _available_memory()
    if have is not None and need > have:
        raise ValueError(
            f"{fn}: a {w} x {h} frame needs about {need / 1e9:.1f} GB for its G-buffer, more than the "
            f"{have / 1e9:.1f} GB of memory available; trace a smaller frame, or tiles of it (cameras "
            f"of the same eye with a narrower field of view), one at a time"
        )


def _trace_gbuffer(fn: str, scene: Any, chunk_size: Any, progress: Any, bvh: Any) -> GBuffer:
    scene = _check_scene(fn, scene)
    _check_frame_memory(fn, scene.camera)
    chunk = _chunk_size(fn, chunk_size, scene.camera.width * scene.camera.height)
    dtype = scene.camera.eye.dtype
    return _gbuffer_impl(
        geometry(scene, dtype),
        _pick_bvh(fn, scene, bvh, cutover=BVH_CUTOVER_GBUFFER),
        scene.camera,
        jnp.asarray(scene.albedo, dtype),
        chunk=chunk,
        progress=bool(progress),
    )


# --- ambient occlusion ------------------------------------------------------------------------


def ao_ray_offset(position: jax.Array, eye: jax.Array) -> jax.Array:
    """Distance by which an AO ray origin is moved off the surface along its normal.

    ``max(2e-6 max_i |p_i|, 2e-5 |p - eye|)``: relative to the largest coordinate (float32
    rounding of far-off scenes) and to the distance from the camera (the hit point's own error),
    so it scales with the scene and ground truth is the same at any scene scale
    (docs/references.md#ambient-occlusion).

    Args:
        position: world positions (..., 3), floating (a G-buffer's ``position``).
        eye: the camera position (3,) the positions were traced from (``scene.camera.eye``).

    Returns:
        (...) offsets in world units, in the dtype of ``position``.

    Raises:
        TypeError: ``position`` is not floating.
        ValueError: its last axis is not 3, or ``eye`` is not a 3-vector.
    """
    fn = "ao_ray_offset"
    _checks.check_floating(fn, "position", position)
    _checks.check_trailing(fn, "position", position, 3)
    if jnp.shape(eye) != (3,):
        raise ValueError(f"{fn}: eye must be a 3-vector (the camera position), got shape {jnp.shape(eye)}")
    return _offset(jnp.asarray(position), eye, axis=-1)


def _uniform(bits: jax.Array, dtype: Any) -> jax.Array:
    """uint32 -> [0, 1) in ``dtype`` (24 bits for float32, 32 for float64)."""
    if jnp.finfo(dtype).bits <= 32:
        return (bits >> 8).astype(dtype) * jnp.asarray(2.0**-24, dtype)
    return bits.astype(dtype) * jnp.asarray(2.0**-32, dtype)


@compute_jit(static_argnames=("samples", "chunk", "sampler", "progress"))
def _ao_impl(
    key,
    geom: Geom,
    bvh: BVH | None,
    eye,
    position,
    normal,
    mask,
    tmax,
    *,
    samples: int,
    chunk: int,
    sampler: str,
    progress: bool,
):
    dtype = position.dtype
    accel, skip = _accel_any(bvh, geom)
    h, w = mask.shape
    p = h * w
    idx = jnp.arange(p, dtype=jnp.int32)
    pos = _chunks(position.reshape(p, 3).T, chunk)
    nrm = _chunks(normal.reshape(p, 3).T, chunk)
    msk = _chunks(mask.reshape(1, p), chunk)[:, 0]
    pix = _chunks(idx[None], chunk)[:, 0]
    n_chunks = pos.shape[0]
    a1, a2 = jnp.uint32(_R2[0]), jnp.uint32(_R2[1])
    block = _sample_block(samples, chunk) if bvh is not None else 1

    def body(args):
        i, pc, nc, mc, ic = args
        nv = (nc[0], nc[1], nc[2])
        eps = _offset(pc, eye, axis=0)
        o = tuple(pc[k] + eps * nv[k] for k in range(3))
        tv, bv = orthonormal_basis(nv)
        keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, ic)
        if sampler == "r2":
            shift = jax.vmap(lambda k_: jax.random.bits(k_, (2,), jnp.uint32))(keys)
        tm = jnp.where(mc, tmax, 0.0)  # sky pixels trace nothing (no t in (0, 0))

        def direction(s):
            """Directions of samples ``s`` ((B, 1) int) of every pixel of the chunk: (B, C) planes."""
            if sampler == "r2":
                su = s.astype(jnp.uint32)
                b1, b2 = shift[None, :, 0] + su * a1, shift[None, :, 1] + su * a2
            else:
                draw = jax.vmap(lambda k_, s_: jax.random.bits(jax.random.fold_in(k_, s_), (2,), jnp.uint32), (0, None))
                bits = jax.vmap(lambda s_: draw(keys, s_))(s[:, 0])  # (B, C, 2)
                b1, b2 = bits[..., 0], bits[..., 1]
            u1, u2 = _uniform(b1, dtype), _uniform(b2, dtype)
            r = jnp.sqrt(u1)
            cphi, sphi = _cos_sin_turns(u2)
            x, y, z = r * cphi, r * sphi, jnp.sqrt(1.0 - u1)
            return tuple(x * tv[k][None, :] + y * bv[k][None, :] + z * nv[k][None, :] for k in range(3))

        def sample(j, count):
            # ``block`` samples of every pixel of the chunk are traced as one batch of rays (the
            # BVH's lanes stay busy over more rays); a ray's answer does not depend on its batch
            s = j * block + jnp.arange(block, dtype=jnp.int32)[:, None]
            d = tuple(x.reshape(-1) for x in direction(s))
            rep = lambda x: jnp.broadcast_to(x[None, :], (block,) + x.shape).reshape(-1)  # noqa: E731
            occ = any_hit_flat(geom, tuple(rep(x) for x in o), d, rep(tm), skip=skip, accel=accel)
            return count + jnp.sum(occ.reshape(block, -1).astype(jnp.int32), axis=0, dtype=jnp.int32)

        zeros = jnp.zeros(mc.shape, jnp.int32)
        # a chunk of sky only traces nothing
        count = jax.lax.cond(jnp.any(mc), lambda: jax.lax.fori_loop(0, samples // block, sample, zeros), lambda: zeros)
        if progress:
            jax.debug.callback(functools.partial(_progress, "jaxfx ambient_occlusion", n_chunks), i)
        return count

    count = _map(body, (jnp.arange(n_chunks), pos, nrm, msk, pix))
    count = count.reshape(-1)[:p].reshape(h, w)
    vis = 1.0 - count.astype(dtype) / samples
    err = safe_sqrt(vis * (1.0 - vis) / samples)
    return jnp.where(mask, vis, 1.0), jnp.where(mask, err, 0.0)


AO_BATCH = 65536
"""With the BVH, AO traces up to this many rays at a time: whole blocks of samples of a chunk."""


def _sample_block(samples: int, chunk: int) -> int:
    """The largest divisor of ``samples`` whose block of ``chunk`` pixels is at most ``AO_BATCH`` rays."""
    cap = max(1, AO_BATCH // chunk)
    return max(b for b in range(1, min(samples, cap) + 1) if samples % b == 0)


def _is_key(x: Any) -> bool:
    if isinstance(x, Scene):
        return False
    dt = getattr(x, "dtype", None)
    if dt is None:
        return False
    if jnp.issubdtype(dt, jax.dtypes.prng_key):
        return jnp.ndim(x) == 0
    return dt == jnp.uint32 and tuple(jnp.shape(x)) == (2,)


def ambient_occlusion(
    key: jax.Array,
    scene: Scene,
    gbuffer: GBuffer | None = None,
    *,
    samples: int,
    max_distance: float | jax.Array | None = None,
    chunk_size: int = 16384,
    sampler: str = "r2",
    progress: bool = False,
    bvh: bool | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Ray-traced ground-truth ambient occlusion of ``scene``.

    See docs/references.md#ambient-occlusion and docs/design.md#conventions.

    ``V(x) = (1/π) ∫ v(x, ω) max(0, n·ω) dω`` estimated with ``samples`` cosine-distributed
    rays per pixel from the G-buffer hit points (``gbuffer``, traced from ``scene`` when
    ``None``; it needs ``position`` and ``world_normal``). Rays start at the point offset by
    :func:`ao_ray_offset` along the camera-facing normal; a ray is occluded when it hits a
    primitive at ``0 < t < max_distance`` (world units; ``None`` = unbounded). Returns
    ``(visibility, stderr)``, each (H, W) in the scene's dtype: visibility in [0, 1]
    (1 = unoccluded) and its binomial standard error ``sqrt(V (1 - V) / samples)``. Sky pixels
    are 1 with error 0.

    Arguments: a PRNG ``key`` (``jax.random.key`` or a legacy ``PRNGKey``) first, as everywhere
    in jaxfx, then the scene; the old order ``(scene, key)`` raises a ``TypeError`` saying so.

    Options: ``sampler="r2"`` (default) draws the ``samples`` directions of a pixel from the
    R2 low-discrepancy sequence shifted by a random offset per pixel (Cranley-Patterson
    rotation): unbiased, with an actual error at or below the reported binomial error (so the
    error stays an honest, conservative bound); ``"random"`` draws independent uniforms (the
    error then is exactly binomial). The random numbers of pixel ``(i, j)`` come from
    ``fold_in(key, i W + j)``, so the result is deterministic for a key, and ``chunk_size``
    (pixels traced at a time) does not change the random numbers: the image is the same for
    any chunk size (bit for bit in the tests; memory is ``O(chunk_size)``,
    independent of ``samples``; at 1920 x 1080 in float32 the AO step holds 52 MB of inputs,
    75 MB of temporaries and 17 MB of output for any sample count, 256 included, beside the
    135 MB G-buffer, which needs 136 MB of temporaries while it is traced). ``progress``
    prints a progress line to stderr. ``bvh`` as for :func:`trace_gbuffer` (the image is the
    same either way, bit for bit in the tests).
    Works under ``jit`` and ``vmap``; gradients are zero (visibility is piecewise constant).

    Raises: ``TypeError`` for the old ``(scene, key)`` order, a non-key, a non-Scene or a bad
    ``gbuffer``; ``ValueError`` for ``samples`` outside ``1..2**24``, a bad ``sampler``,
    ``max_distance`` or ``chunk_size``.

    Example::

        ao, err = ambient_occlusion(jax.random.key(0), scene, samples=256, max_distance=1.0)
    """
    fn = "ambient_occlusion"
    if isinstance(key, Scene) and _is_key(scene):
        raise TypeError(
            f"{fn}: arguments are (key, scene, gbuffer, ...), got (scene, key): "
            f"call ambient_occlusion(key, scene, ...) (a PRNG key comes first in jaxfx)"
        )
    scene = _check_scene(fn, scene)
    if not _is_key(key):
        raise TypeError(
            f"{fn}: key must be a PRNG key (jax.random.key(...) or PRNGKey), got "
            f"{type(key).__name__} {getattr(key, 'dtype', '')}{tuple(jnp.shape(key)) if hasattr(key, 'shape') else ''}"
        )
    samples = _checks.check_positive_int(fn, "samples", samples)
    if samples > MAX_SAMPLES:
        raise ValueError(f"{fn}: samples must be <= {MAX_SAMPLES} (2**24), got {samples}")
    _checks.check_choice(fn, "sampler", sampler, SAMPLERS)
    dtype = scene.camera.eye.dtype
    if gbuffer is None:
        gbuffer = _trace_gbuffer(fn, scene, 65536, progress, bvh)
    if not isinstance(gbuffer, GBuffer):
        raise TypeError(f"{fn}: gbuffer must be a GBuffer or None, got {type(gbuffer).__name__}")
    if gbuffer.position is None or gbuffer.world_normal is None:
        raise ValueError(f"{fn}: gbuffer must have position and world_normal (e.g. from jaxfx.scene.gbuffer), got None")
    _checks.check_shape(
        fn, "gbuffer.depth", gbuffer.depth, scene.camera.shape, what=f"the camera's (H, W) = {scene.camera.shape}"
    )
    if max_distance is None:
        tmax = jnp.asarray(jnp.inf, dtype)
    else:
        _checks.check_positive(fn, "max_distance", max_distance)
        _checks.check_ndim(fn, "max_distance", max_distance, (0,), what="a scalar")
        tmax = jnp.asarray(max_distance, dtype)
        # traced (concrete values were checked above): <= 0 would silently give AO 1 everywhere
        tmax = eqx.error_if(tmax, ~(tmax > 0), f"{fn}: max_distance must be > 0")
    chunk = _chunk_size(fn, chunk_size, scene.camera.width * scene.camera.height)
    position = jnp.asarray(gbuffer.position, dtype)
    normal = jnp.asarray(gbuffer.world_normal, dtype)
    mask = gbuffer.mask & jnp.all(jnp.isfinite(position), axis=-1) & jnp.all(jnp.isfinite(normal), axis=-1)
    position = jnp.where(mask[..., None], position, 0.0)
    # renormalised (any length; zero ones face +z), as the SSAO estimators do: the sample
    # frame assumes unit normals, and a user's G-buffer normals of length 0.5 had read AO 0.44
    # for 0.5 at a crease
    normal = jnp.stack(unit3_or_up((normal[..., 0], normal[..., 1], normal[..., 2]), ~mask), axis=-1)
    return _ao_impl(
        key,
        geometry(scene, dtype),
        _pick_bvh(fn, scene, bvh),
        jnp.asarray(scene.camera.eye, dtype),
        position,
        normal,
        mask,
        tmax,
        samples=samples,
        chunk=chunk,
        sampler=sampler,
        progress=bool(progress),
    )


@compute_jit(static_argnames=("chunk",))
def _occluded_impl(geom: Geom, bvh: BVH | None, origins, directions, tmax, *, chunk: int):
    accel, skip = _accel_any(bvh, geom)
    n = origins.shape[0]
    o_c, d_c = _chunks(origins.T, chunk), _chunks(directions.T, chunk)
    t_c = _chunks(jnp.broadcast_to(tmax, (n,))[None], chunk)[:, 0]

    def body(args):
        oc, dc, tc = args
        d, _ = normalize3((dc[0], dc[1], dc[2]))
        return any_hit_flat(geom, (oc[0], oc[1], oc[2]), d, tc, skip=skip, accel=accel)

    return _map(body, (o_c, d_c, t_c)).reshape(-1)[:n]


def occluded(
    scene: Scene,
    origins: jax.Array,
    directions: jax.Array,
    *,
    max_distance: float | jax.Array | None = None,
    chunk_size: int = 65536,
    bvh: bool | None = None,
) -> jax.Array:
    """Any-hit queries for arbitrary rays: does the ray meet a primitive at ``0 < t < max_distance``?

    The test the AO rays use (docs/references.md#ray-tracing), for rays you make yourself, e.g.
    shadow rays or a benchmark's ray set.

    Args:
        scene: the :class:`Scene` (its camera is not used).
        origins: (N, 3) ray origins (world units), floating.
        directions: (N, 3) ray directions (normalised here; a zero direction hits nothing).
        max_distance: scalar or (N,) reach along the unit direction (world units; ``None`` =
            unbounded).
        chunk_size: rays traced at a time (memory is O(chunk_size)).
        bvh: ``True`` / ``False`` to force / forbid the BVH, ``None`` to choose by size
            (:data:`BVH_CUTOVER`).

    Returns:
        (N,) bool.

    Raises:
        TypeError: ``scene`` is not a Scene, arrays are not floating, ``bvh`` is not a bool/None.
        ValueError: shapes are wrong or ``max_distance`` is not positive.
    """
    fn = "occluded"
    scene = _check_scene(fn, scene)
    dtype = scene.dtype
    for name, x in (("origins", origins), ("directions", directions)):
        _checks.check_floating(fn, name, x)
        _checks.check_trailing(fn, name, x, 3)
        _checks.check_ndim(fn, name, x, (2,), what="(N, 3)")
    o, d = jnp.asarray(origins, dtype), jnp.asarray(directions, dtype)
    if o.shape != d.shape:
        raise ValueError(f"{fn}: origins and directions must have the same shape, got {o.shape} and {d.shape}")
    if max_distance is None:
        tmax = jnp.asarray(jnp.inf, dtype)
    else:
        _checks.check_positive(fn, "max_distance", max_distance)
        tmax = jnp.asarray(max_distance, dtype)
        if tmax.shape not in ((), (o.shape[0],)):
            raise ValueError(f"{fn}: max_distance must be a scalar or (N,) = ({o.shape[0]},), got {tmax.shape}")
        # traced (concrete values were checked above), as in ambient_occlusion
        tmax = eqx.error_if(tmax, jnp.any(~(tmax > 0)), f"{fn}: max_distance must be > 0")
    if o.shape[0] == 0:
        return jnp.zeros((0,), bool)
    chunk = _chunk_size(fn, chunk_size, o.shape[0])
    hit = _occluded_impl(geometry(scene, dtype), _pick_bvh(fn, scene, bvh), o, d, tmax, chunk=chunk)
    # a zero direction hits nothing, as documented (the sphere and box tests count an origin
    # inside them as a hit whatever the direction)
    return hit & jnp.any(d != 0, axis=-1)
