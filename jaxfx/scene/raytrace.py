"""Pure-JAX ray tracing of analytic scenes: G-buffers and ray-traced ground-truth AO.

Conventions (docs/design.md#conventions-§4, docs/references.md#ambient-occlusion), stated once:

* Primary rays start at the camera eye and go through pixel centres
  (:func:`jaxfx.camera.ray_directions`); near/far clip linear depth ``t (d·f)``: a surface
  closer than ``near`` is cut away (what lies behind it is seen), one beyond ``far`` is sky.
* Every surface is two-sided. Normals (world and view space) face the camera. Ties between
  primitives at exactly the same distance go to the lower primitive index.
* AO rays start at the hit point offset along the camera-facing normal by
  ``max(1e-4, 2e-6 max_i |p_i|)`` (:func:`ao_ray_offset`), are cosine distributed about that
  normal (``r = sqrt(u1)``, ``φ = 2π u2``, local ``(r cos φ, r sin φ, sqrt(1 - u1))``), and a
  ray is occluded when it hits anything at a distance ``0 < t < max_distance`` from its origin.
  Visibility is ``1 - occluded / N`` with binomial standard error ``sqrt(V (1 - V) / N)``.

Implementation: primitives are held as a structure of arrays; the rays of a chunk of pixels
are separate x, y, z planes, and each primitive is tested against all of them in one
elementwise kernel (blocks of 4 primitives unrolled, more in a ``fori_loop`` over blocks), so
cost grows linearly with the number of primitives (a mesh costs one unit per triangle; there is
no acceleration structure). Pixels are processed in chunks (``lax.map``), AO samples are a
``fori_loop`` inside a chunk, so memory is bounded by the chunk and independent of the sample
count. AO rays use division-free any-hit tests and a polynomial ``cos``/``sin``.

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
import sys
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks
from jaxfx._numerics import ao_ray_offset as _offset
from jaxfx._numerics import cross3, dot3, normalize3, orthonormal_basis, safe_atan2, safe_sqrt
from jaxfx.camera import Camera, ray_directions, world_to_view_direction
from jaxfx.gbuffer import GBuffer
from jaxfx.scene.primitives import Scene
from jaxfx.xla import compute_jit

__all__ = ["trace_gbuffer", "gbuffer", "ambient_occlusion", "ao_ray_offset", "SAMPLERS"]

SAMPLERS = ("r2", "random")

# R2 low-discrepancy sequence (Roberts 2018): alpha = (1/g, 1/g^2), g the plastic number,
# as 0.32 fixed point so that frac(shift + k alpha) is exact in uint32 arithmetic.
_PLASTIC = 1.32471795724474602596
_R2 = tuple(int(round((x % 1.0) * 2.0**32)) % 2**32 for x in (1.0 / _PLASTIC, 1.0 / _PLASTIC**2))


class _Geom(NamedTuple):
    """Per kind an (N, k) parameter matrix in the scene dtype (row = primitive)."""

    sphere: jax.Array | None  # cx, cy, cz, r
    plane: jax.Array | None  # px, py, pz, nx, ny, nz
    box: jax.Array | None  # lo x, y, z, hi x, y, z
    tri: jax.Array | None  # v0 xyz, e1 xyz, e2 xyz, uv0 uv, uv1 uv, uv2 uv
    ids: tuple[jax.Array | None, ...]  # per kind (N,) int32 primitive index


_KINDS = ("sphere", "plane", "box", "tri")


def _split(row: jax.Array) -> tuple[jax.Array, ...]:
    """Parameters of one primitive (k,) -> k scalars (or (C, k) -> k arrays (C,))."""
    return tuple(row[..., j] for j in range(row.shape[-1]))


def _geometry(scene: Scene, dtype: Any) -> _Geom:
    c = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    sph = pl = bx = tri = None
    if scene.sphere_radius.shape[0]:
        sph = jnp.concatenate([c(scene.sphere_center), c(scene.sphere_radius)[:, None]], axis=1)
    if scene.plane_point.shape[0]:
        pl = jnp.concatenate([c(scene.plane_point), c(scene.plane_normal)], axis=1)
    if scene.box_min.shape[0]:
        bx = jnp.concatenate([c(scene.box_min), c(scene.box_max)], axis=1)
    if scene.tri_faces.shape[0]:
        v = c(scene.mesh_vertices)[scene.tri_faces]  # (Nt, 3, 3)
        uv = c(scene.tri_uv).reshape(-1, 6)
        tri = jnp.concatenate([v[:, 0], v[:, 1] - v[:, 0], v[:, 2] - v[:, 0], uv], axis=1)
    ids = tuple(x if x.shape[0] else None for x in (scene.sphere_id, scene.plane_id, scene.box_id, scene.tri_id))
    return _Geom(sph, pl, bx, tri, ids)


def _tiny(dtype: Any) -> float:
    return float(np.sqrt(np.finfo(dtype).tiny))


# --- intersection kernels: scalar (or per-ray) params, rays (C,); return t (finite), valid, aux ---


def _hit_sphere(g, o, d, tmin):
    cx, cy, cz, r = g[:4]
    f = (o[0] - cx, o[1] - cy, o[2] - cz)
    b = dot3(f, d)
    h = (f[0] - b * d[0], f[1] - b * d[1], f[2] - b * d[2])
    disc = r * r - dot3(h, h)
    sq = safe_sqrt(disc)
    fl = safe_sqrt(dot3(f, f))
    c = (fl - r) * (fl + r)
    q = -b - jnp.where(b >= 0, sq, -sq)
    qnz = q != 0
    tb = jnp.where(qnz, c / jnp.where(qnz, q, 1.0), 0.0)
    t0, t1 = jnp.minimum(q, tb), jnp.maximum(q, tb)
    t = jnp.where(t0 > tmin, t0, t1)
    return t, (disc >= 0) & (t > tmin), None


def _hit_plane(g, o, d, tmin):
    p, n = g[:3], g[3:6]
    den = dot3(n, d)
    num = (p[0] - o[0]) * n[0] + (p[1] - o[1]) * n[1] + (p[2] - o[2]) * n[2]
    ok = jnp.abs(den) > _tiny(den.dtype)
    t = num / jnp.where(ok, den, 1.0)
    return t, ok & (t > tmin), None


def _hit_box(g, o, d, tmin):
    lo, hi = g[:3], g[3:6]
    tiny = _tiny(d[0].dtype)
    tn, tf = [], []
    for k in range(3):
        ok = jnp.abs(d[k]) > tiny
        inv = 1.0 / jnp.where(ok, d[k], 1.0)
        ta, tb = (lo[k] - o[k]) * inv, (hi[k] - o[k]) * inv
        inside = (o[k] >= lo[k]) & (o[k] <= hi[k])
        tn.append(jnp.where(ok, jnp.minimum(ta, tb), jnp.where(inside, -jnp.inf, jnp.inf)))
        tf.append(jnp.where(ok, jnp.maximum(ta, tb), jnp.where(inside, jnp.inf, -jnp.inf)))
    t_in = jnp.maximum(jnp.maximum(tn[0], tn[1]), tn[2])
    t_out = jnp.minimum(jnp.minimum(tf[0], tf[1]), tf[2])
    entered = t_in > tmin
    t = jnp.where(entered, t_in, t_out)
    return t, (t_in <= t_out) & (t > tmin), (entered, tn, tf)


def _hit_tri(g, o, d, tmin):
    v0, e1, e2 = g[0:3], g[3:6], g[6:9]
    pv = cross3(d, e2)
    det = dot3(e1, pv)
    ok = jnp.abs(det) > _tiny(det.dtype)
    inv = 1.0 / jnp.where(ok, det, 1.0)
    s = (o[0] - v0[0], o[1] - v0[1], o[2] - v0[2])
    u = dot3(s, pv) * inv
    qv = cross3(s, e1)
    v = dot3(d, qv) * inv
    t = dot3(e2, qv) * inv
    tol = 64.0 * float(np.finfo(det.dtype).eps)
    inside = (u >= -tol) & (v >= -tol) & (u + v <= 1.0 + tol)
    return t, ok & inside & (t > tmin), (u, v)


_HIT = {"sphere": _hit_sphere, "plane": _hit_plane, "box": _hit_box, "tri": _hit_tri}


def _present(geom: _Geom):
    for k, kind in enumerate(_KINDS):
        g = getattr(geom, kind)
        if g is not None:
            yield k, kind, g


_BLOCK = 4  # AO: primitives per unrolled block; kinds with more loop over blocks (fori_loop)


def _foreach(g: jax.Array, step, state, block: int = _BLOCK):
    """``state = step(params, i, state)`` for every primitive ``i`` of one kind, where
    ``params`` are its scalar parameters. Up to ``block`` primitives are unrolled into one
    elementwise kernel over the rays; more run as a ``fori_loop`` over blocks of
    ``block`` (the last block padded with copies of the last primitive, which change
    neither an any-hit nor a strict nearest-hit test), so kernels and compile time stay small
    for any primitive count."""
    n = g.shape[0]
    if n <= block:
        for i in range(n):
            state = step(_split(g[i]), i, state)
        return state
    blocks = -(-n // block)
    pad = blocks * block - n
    gp = jnp.concatenate([g, jnp.repeat(g[-1:], pad, axis=0)]) if pad else g

    def body(b, st):
        for j in range(block):
            i = jnp.minimum(b * block + j, n - 1)
            st = step(_split(jax.lax.dynamic_index_in_dim(gp, i, keepdims=False)), i, st)
        return st

    return jax.lax.fori_loop(0, blocks, body, state)


# Occlusion (any-hit) kernels for AO rays: same geometry as the _hit_* kernels, written
# without divisions (the comparisons are multiplied through by the denominators' magnitude),
# returning only "hit at 0 < t < tmax". ``ray`` holds o, d, inv_d (3 each) and tmax.


def _occ_sphere(g, ray):
    cx, cy, cz, r = g[:4]
    o, d = ray["o"], ray["d"]
    f = (o[0] - cx, o[1] - cy, o[2] - cz)
    b = dot3(f, d)
    h = (f[0] - b * d[0], f[1] - b * d[1], f[2] - b * d[2])
    disc = r * r - dot3(h, h)
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    t0, t1 = -b - sq, -b + sq
    first = jnp.where(t0 > 0, t0, t1)
    return (disc >= 0) & (t1 > 0) & (first < ray["tmax"])


def _occ_plane(g, ray):
    p, n = g[:3], g[3:6]
    o = ray["o"]
    den = dot3(n, ray["d"])
    num = (p[0] - o[0]) * n[0] + (p[1] - o[1]) * n[1] + (p[2] - o[2]) * n[2]
    # t = num / den in (0, tmax)  <=>  num, den of one sign and |num| < tmax |den|
    return (num * den > 0) & (jnp.abs(num) < ray["tmax"] * jnp.abs(den))


def _occ_box(g, ray):
    lo, hi = g[:3], g[3:6]
    o, inv = ray["o"], ray["inv_d"]
    t_in, t_out = None, None
    for k in range(3):
        ta, tb = (lo[k] - o[k]) * inv[k], (hi[k] - o[k]) * inv[k]
        tn, tf = jnp.minimum(ta, tb), jnp.maximum(ta, tb)
        t_in = tn if t_in is None else jnp.maximum(t_in, tn)
        t_out = tf if t_out is None else jnp.minimum(t_out, tf)
    first = jnp.where(t_in > 0, t_in, t_out)
    return (t_in <= t_out) & (t_out > 0) & (first < ray["tmax"])


def _occ_tri(g, ray):
    v0, e1, e2 = g[0:3], g[3:6], g[6:9]
    o, d = ray["o"], ray["d"]
    pv = cross3(d, e2)
    det = dot3(e1, pv)
    sgn = jnp.where(det >= 0, 1.0, -1.0).astype(det.dtype)
    adet = det * sgn
    s = (o[0] - v0[0], o[1] - v0[1], o[2] - v0[2])
    u = dot3(s, pv) * sgn
    qv = cross3(s, e1)
    v = dot3(d, qv) * sgn
    t = dot3(e2, qv) * sgn
    tol = (64.0 * float(np.finfo(det.dtype).eps)) * adet
    inside = (u >= -tol) & (v >= -tol) & (u + v <= adet + tol)
    return (adet > _tiny(det.dtype)) & inside & (t > 0) & (t < ray["tmax"] * adet)


_OCC = {"sphere": _occ_sphere, "plane": _occ_plane, "box": _occ_box, "tri": _occ_tri}


def _any_hit(geom: _Geom, o, d, tmax) -> jax.Array:
    """(C,) bool: does the ray (origins o, unit directions d) hit anything at 0 < t < tmax?"""
    tiny = _tiny(d[0].dtype)
    # rays parallel to a slab get a huge finite inverse (no inf * 0 = NaN); a ray lying exactly
    # in a box face plane counts as missing that box
    inv = tuple(1.0 / jnp.where(jnp.abs(x) > tiny, x, jnp.where(x >= 0, tiny, -tiny)) for x in d)
    ray = {"o": o, "d": d, "inv_d": inv, "tmax": tmax}
    occ = jnp.zeros(o[0].shape, bool)
    for _, kind, g in _present(geom):
        test = _OCC[kind]

        def step(params, i, acc, test=test):
            return acc | test(params, ray)

        occ = _foreach(g, step, occ)
    return occ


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


def _shade(kind, g, o, d, tmin, dtype):
    """Hit of the winning primitive of ``kind`` (params gathered per pixel, shape (C,)):
    returns t, unit outward world normal (3,) and uv (2,)."""
    t, _, aux = _HIT[kind](g, o, d, tmin)
    p = tuple(o[i] + t * d[i] for i in range(3))
    if kind == "sphere":
        n = normalize3((p[0] - g[0], p[1] - g[1], p[2] - g[2]))[0]
        u = 0.5 + safe_atan2(n[1], n[0]) * (0.5 / math.pi)
        v = safe_atan2(safe_sqrt(n[0] * n[0] + n[1] * n[1]), n[2]) * (1.0 / math.pi)
        uv = (u, v)
    elif kind == "plane":
        n = g[3:6]
        use_z = jnp.abs(n[1]) > 0.9
        zero, one = jnp.zeros_like(n[0]), jnp.ones_like(n[0])
        e = (zero, jnp.where(use_z, zero, one), jnp.where(use_z, one, zero))
        t1 = normalize3(cross3(e, n))[0]
        t2 = cross3(n, t1)
        rel = (p[0] - g[0], p[1] - g[1], p[2] - g[2])
        uv = (dot3(rel, t1), dot3(rel, t2))
    elif kind == "box":
        entered, tn, tf = aux
        lo, hi = g[:3], g[3:6]
        sel = [jnp.where(entered, tn[k], -tf[k]) for k in range(3)]
        ax0 = (sel[0] >= sel[1]) & (sel[0] >= sel[2])
        ax1 = ~ax0 & (sel[1] >= sel[2])
        ax2 = ~ax0 & ~ax1
        axes = (ax0, ax1, ax2)
        n = tuple(jnp.where(a, 1.0, 0.0).astype(dtype) for a in axes)
        rel = [(p[k] - lo[k]) / (hi[k] - lo[k]) for k in range(3)]
        uv = (
            jnp.where(ax0, rel[1], jnp.where(ax1, rel[2], rel[0])),
            jnp.where(ax0, rel[2], jnp.where(ax1, rel[0], rel[1])),
        )
    else:
        bu, bv = aux
        n = normalize3(cross3(g[3:6], g[6:9]))[0]
        w = 1.0 - bu - bv
        uv = (w * g[9] + bu * g[11] + bv * g[13], w * g[10] + bu * g[12] + bv * g[14])
    return t, n, uv


def _closest(geom: _Geom, o, d, tmin, tmax, dtype):
    """Nearest hit at tmin < t < tmax for rays (3 of (C,)); returns t, world normal facing
    the ray origin, uv, primitive id (-1 = none) and the hit mask."""
    shape = o[0].shape
    o_, d_ = jax.lax.stop_gradient((o, d))
    tmin_, tmax_ = jax.lax.stop_gradient((tmin, tmax))
    state = (jnp.full(shape, jnp.inf, dtype), jnp.full(shape, -1, jnp.int32), jnp.zeros(shape, jnp.int32))
    for k, kind, g in _present(geom):
        hit, ids = _HIT[kind], geom.ids[k]

        def step(params, i, st, hit=hit, ids=ids):
            best_t, best_id, best_i = st
            t, valid, _ = hit(params, o_, d_, tmin_)
            pid = ids[i]
            take = valid & (t < tmax_) & ((t < best_t) | ((t == best_t) & (pid < best_id)))
            return jnp.where(take, t, best_t), jnp.where(take, pid, best_id), jnp.where(take, i, best_i)

        state = _foreach(jax.lax.stop_gradient(g), step, state, block=1)
    _, best_id, best_i = state
    hit = best_id >= 0
    zero = jnp.zeros(shape, dtype)
    t_out, n_out, uv_out = zero, (zero, zero, zero), (zero, zero)
    for k, kind, g in _present(geom):
        ids = geom.ids[k]
        idx = jnp.clip(best_i, 0, ids.shape[0] - 1)
        mine = hit & (ids[idx] == best_id)  # the winner is of this kind (ids are unique)
        gp = _split(g[idx])  # one gather of (C, k) rows
        t, n, uv = _shade(kind, gp, o, d, tmin, dtype)
        t_out = jnp.where(mine, t, t_out)
        n_out = tuple(jnp.where(mine, a, b) for a, b in zip(n, n_out, strict=False))
        uv_out = tuple(jnp.where(mine, a, b) for a, b in zip(uv, uv_out, strict=False))
    flip = dot3(n_out, d) > 0
    n_out = tuple(jnp.where(flip, -x, x) for x in n_out)
    return t_out, n_out, uv_out, best_id, hit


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


# --- G-buffer ---------------------------------------------------------------------------------


@compute_jit(static_argnames=("chunk", "progress"))
def _gbuffer_impl(geom: _Geom, camera: Camera, albedo: jax.Array, *, chunk: int, progress: bool):
    dtype = camera.eye.dtype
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
        t, nrm, uv, pid, hit = _closest(geom, o, d, tmin, tmax, dtype)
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


def trace_gbuffer(scene: Scene, *, chunk_size: int = 65536, progress: bool = False) -> GBuffer:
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
    ``progress`` prints a progress line to stderr.
    Differentiable with respect to the scene's arrays (``equinox.filter_grad``), finite
    everywhere. Works under ``jit`` and ``vmap``.

    Example: ``gb = trace_gbuffer(load_scene("sphere_on_plane"))``.
    """
    return _trace_gbuffer("trace_gbuffer", scene, chunk_size, progress)


gbuffer = trace_gbuffer
"""Alias of :func:`trace_gbuffer` (the name it had first)."""


def _trace_gbuffer(fn: str, scene: Any, chunk_size: Any, progress: Any) -> GBuffer:
    scene = _check_scene(fn, scene)
    chunk = _chunk_size(fn, chunk_size, scene.camera.width * scene.camera.height)
    dtype = scene.camera.eye.dtype
    return _gbuffer_impl(
        _geometry(scene, dtype), scene.camera, jnp.asarray(scene.albedo, dtype), chunk=chunk, progress=bool(progress)
    )


# --- ambient occlusion ------------------------------------------------------------------------


def ao_ray_offset(position: jax.Array) -> jax.Array:
    """Distance by which an AO ray origin is moved off the surface along its normal.

    ``max(1e-4, 2e-6 max_i |p_i|)`` (docs/references.md#ambient-occlusion).

    Args:
        position: world positions (..., 3), floating.

    Returns:
        (...) offsets in world units, in the dtype of ``position``.

    Raises:
        TypeError: ``position`` is not floating.
        ValueError: its last axis is not 3.
    """
    fn = "ao_ray_offset"
    _checks.check_floating(fn, "position", position)
    _checks.check_trailing(fn, "position", position, 3)
    return _offset(jnp.asarray(position), axis=-1)


def _uniform(bits: jax.Array, dtype: Any) -> jax.Array:
    """uint32 -> [0, 1) in ``dtype`` (24 bits for float32, 32 for float64)."""
    if jnp.finfo(dtype).bits <= 32:
        return (bits >> 8).astype(dtype) * jnp.asarray(2.0**-24, dtype)
    return bits.astype(dtype) * jnp.asarray(2.0**-32, dtype)


@compute_jit(static_argnames=("samples", "chunk", "sampler", "progress"))
def _ao_impl(key, geom: _Geom, position, normal, mask, tmax, *, samples: int, chunk: int, sampler: str, progress: bool):
    dtype = position.dtype
    h, w = mask.shape
    p = h * w
    idx = jnp.arange(p, dtype=jnp.int32)
    pos = _chunks(position.reshape(p, 3).T, chunk)
    nrm = _chunks(normal.reshape(p, 3).T, chunk)
    msk = _chunks(mask.reshape(1, p), chunk)[:, 0]
    pix = _chunks(idx[None], chunk)[:, 0]
    n_chunks = pos.shape[0]
    a1, a2 = jnp.uint32(_R2[0]), jnp.uint32(_R2[1])

    def body(args):
        i, pc, nc, mc, ic = args
        nv = (nc[0], nc[1], nc[2])
        eps = _offset(pc, axis=0)
        o = tuple(pc[k] + eps * nv[k] for k in range(3))
        tv, bv = orthonormal_basis(nv)
        keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, ic)
        if sampler == "r2":
            shift = jax.vmap(lambda k_: jax.random.bits(k_, (2,), jnp.uint32))(keys)
        tm = jnp.broadcast_to(tmax, mc.shape)

        def sample(s, count):
            if sampler == "r2":
                su = s.astype(jnp.uint32)
                b1, b2 = shift[:, 0] + su * a1, shift[:, 1] + su * a2
            else:
                bits = jax.vmap(lambda k_: jax.random.bits(jax.random.fold_in(k_, s), (2,), jnp.uint32))(keys)
                b1, b2 = bits[:, 0], bits[:, 1]
            u1, u2 = _uniform(b1, dtype), _uniform(b2, dtype)
            r = jnp.sqrt(u1)
            cphi, sphi = _cos_sin_turns(u2)
            x, y, z = r * cphi, r * sphi, jnp.sqrt(1.0 - u1)
            d = tuple(x * tv[k] + y * bv[k] + z * nv[k] for k in range(3))
            return count + _any_hit(geom, o, d, tm).astype(jnp.int32)

        zeros = jnp.zeros(mc.shape, jnp.int32)
        # a chunk of sky only traces nothing
        count = jax.lax.cond(jnp.any(mc), lambda: jax.lax.fori_loop(0, samples, sample, zeros), lambda: zeros)
        if progress:
            jax.debug.callback(functools.partial(_progress, "jaxfx ambient_occlusion", n_chunks), i)
        return count

    count = _map(body, (jnp.arange(n_chunks), pos, nrm, msk, pix))
    count = count.reshape(-1)[:p].reshape(h, w)
    vis = 1.0 - count.astype(dtype) / samples
    err = safe_sqrt(vis * (1.0 - vis) / samples)
    return jnp.where(mask, vis, 1.0), jnp.where(mask, err, 0.0)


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
    prints a progress line to stderr.
    Works under ``jit`` and ``vmap``; gradients are zero (visibility is piecewise constant).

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
    _checks.check_choice(fn, "sampler", sampler, SAMPLERS)
    dtype = scene.camera.eye.dtype
    if gbuffer is None:
        gbuffer = _trace_gbuffer(fn, scene, 65536, progress)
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
    chunk = _chunk_size(fn, chunk_size, scene.camera.width * scene.camera.height)
    position = jnp.asarray(gbuffer.position, dtype)
    normal = jnp.asarray(gbuffer.world_normal, dtype)
    mask = gbuffer.mask & jnp.all(jnp.isfinite(position), axis=-1) & jnp.all(jnp.isfinite(normal), axis=-1)
    position = jnp.where(mask[..., None], position, 0.0)
    normal = jnp.where(mask[..., None], normal, jnp.asarray([0.0, 0.0, 1.0], dtype))
    return _ao_impl(
        key,
        _geometry(scene, dtype),
        position,
        normal,
        mask,
        tmax,
        samples=samples,
        chunk=chunk,
        sampler=sampler,
        progress=bool(progress),
    )
