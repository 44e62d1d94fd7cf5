"""Ray-primitive intersection kernels and the flat (all-primitives) loops (package-private).

Shared by :mod:`jaxfx.scene.raytrace` (G-buffer, AO) and :mod:`jaxfx.scene.bvh` (the
traversal). Every kernel takes the parameters of one primitive (scalars, or per-ray arrays
gathered from a primitive table) and rays as tuples of planes ``(x, y, z)``; the robustness
rules are in :mod:`jaxfx.scene.raytrace`'s docstring and docs/references.md#ray-tracing.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _numerics
from jaxfx._numerics import cross3, dot3, normalize3, safe_atan2, safe_divide, safe_sqrt, unit3
from jaxfx.scene.primitives import Scene

__all__ = [
    "Geom",
    "KINDS",
    "split_params",
    "geometry",
    "tiny_sqrt",
    "HIT",
    "OCC",
    "present",
    "foreach",
    "any_hit_flat",
    "shade",
    "closest_flat",
]


class Geom(NamedTuple):
    """Per kind an (N, k) parameter matrix in the scene dtype (row = primitive)."""

    sphere: jax.Array | None  # cx, cy, cz, r
    plane: jax.Array | None  # px, py, pz, nx, ny, nz
    box: jax.Array | None  # lo x, y, z, hi x, y, z
    tri: jax.Array | None  # v0 xyz, e1 xyz, e2 xyz, uv0 uv, uv1 uv, uv2 uv
    ids: tuple[jax.Array | None, ...]  # per kind (N,) int32 primitive index


KINDS = ("sphere", "plane", "box", "tri")


def split_params(row: jax.Array) -> tuple[jax.Array, ...]:
    """Parameters of one primitive (k,) -> k scalars (or (C, k) -> k arrays (C,))."""
    return tuple(row[..., j] for j in range(row.shape[-1]))


def geometry(scene: Scene, dtype: Any) -> Geom:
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
    return Geom(sph, pl, bx, tri, ids)


def tiny_sqrt(dtype: Any) -> float:
    return float(np.sqrt(np.finfo(dtype).tiny))


# --- intersection kernels: scalar (or per-ray) params, rays (C,); return t (finite), valid, aux ---


def _sphere_scaled(g, o):
    """The origin's offset from the centre and the radius divided by ``s``, a power of two near
    the largest of them, and ``s``: the squares below then neither overflow nor underflow
    (exact; the hit distances are scaled back by ``s``)."""
    cx, cy, cz, r = g[:4]
    f = (o[0] - cx, o[1] - cy, o[2] - cz)
    m = jnp.maximum(jnp.maximum(jnp.abs(f[0]), jnp.abs(f[1])), jnp.maximum(jnp.abs(f[2]), jnp.abs(r)))
    s = _numerics.pow2_scale(m)
    inv = 1.0 / s
    return (f[0] * inv, f[1] * inv, f[2] * inv), r * inv, s


def hit_sphere(g, o, d, tmin, *, wide=False):
    """``wide``: the offsets scaled first (:func:`_sphere_scaled`), for the winner's shading
    (its derivatives overflowed for spheres of 1e-15); the search keeps the plain squares,
    which cost nothing extra (the scaling in every ray-sphere test made AO 1.5-1.9x slower)."""
    if wide:
        f, r, s = _sphere_scaled(g, o)
    else:
        cx, cy, cz, r = g[:4]
        f, s = (o[0] - cx, o[1] - cy, o[2] - cz), None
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
    if s is not None:
        t0, t1 = t0 * s, t1 * s
    t = jnp.where(t0 > tmin, t0, t1)
    return t, (disc >= 0) & (t > tmin), None


def hit_plane(g, o, d, tmin):
    p, n = g[:3], g[3:6]
    den = dot3(n, d)
    num = (p[0] - o[0]) * n[0] + (p[1] - o[1]) * n[1] + (p[2] - o[2]) * n[2]
    ok = jnp.abs(den) > tiny_sqrt(den.dtype)
    t = num / jnp.where(ok, den, 1.0)
    return t, ok & (t > tmin), None


def hit_box(g, o, d, tmin):
    lo, hi = g[:3], g[3:6]
    tiny = tiny_sqrt(d[0].dtype)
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


def hit_tri(g, o, d, tmin, *, wide: bool = False):
    """Moller-Trumbore. The determinant scales with the triangle's area, so only a zero (or
    subnormal: XLA:CPU flushes it) one is degenerate: a triangle of edges 1e-15 still hits.
    ``wide``: the barycentrics and ``t`` by :func:`jaxfx._numerics.safe_divide_wide`, whose
    derivative stays finite for determinants below 1e-19 (the reciprocal's ``1 / det^2``
    overflows there); the winner's shading uses it, the search the one reciprocal."""
    v0, e1, e2 = g[0:3], g[3:6], g[6:9]
    pv = cross3(d, e2)
    det = dot3(e1, pv)
    ok = jnp.abs(det) >= _numerics.tiny(det.dtype)
    s = (o[0] - v0[0], o[1] - v0[1], o[2] - v0[2])
    qv = cross3(s, e1)
    if wide:
        den = jnp.where(ok, det, 1.0)
        u, v, t = (_numerics.safe_divide_wide(x, den) for x in (dot3(s, pv), dot3(d, qv), dot3(e2, qv)))
    else:
        inv = 1.0 / jnp.where(ok, det, 1.0)
        u, v, t = dot3(s, pv) * inv, dot3(d, qv) * inv, dot3(e2, qv) * inv
    tol = 64.0 * float(np.finfo(det.dtype).eps)
    inside = (u >= -tol) & (v >= -tol) & (u + v <= 1.0 + tol)
    return t, ok & inside & (t > tmin), (u, v)


HIT = {"sphere": hit_sphere, "plane": hit_plane, "box": hit_box, "tri": hit_tri}


def present(geom: Geom):
    for k, kind in enumerate(KINDS):
        g = getattr(geom, kind)
        if g is not None:
            yield k, kind, g


BLOCK = 4  # AO: primitives per unrolled block; kinds with more loop over blocks (fori_loop)


def foreach(g: jax.Array, step, state, block: int = BLOCK):
    """``state = step(params, i, state)`` for every primitive ``i`` of one kind, where
    ``params`` are its scalar parameters. Up to ``block`` primitives are unrolled into one
    elementwise kernel over the rays; more run as a ``fori_loop`` over blocks of
    ``block`` (the last block padded with copies of the last primitive, which change
    neither an any-hit nor a strict nearest-hit test), so kernels and compile time stay small
    for any primitive count."""
    n = g.shape[0]
    if n <= block:
        for i in range(n):
            state = step(split_params(g[i]), i, state)
        return state
    blocks = -(-n // block)
    pad = blocks * block - n
    gp = jnp.concatenate([g, jnp.repeat(g[-1:], pad, axis=0)]) if pad else g

    def body(b, st):
        for j in range(block):
            i = jnp.minimum(b * block + j, n - 1)
            st = step(split_params(jax.lax.dynamic_index_in_dim(gp, i, keepdims=False)), i, st)
        return st

    return jax.lax.fori_loop(0, blocks, body, _numerics.loop_carry(lambda st: body(0, st), state))


# Occlusion (any-hit) kernels for AO rays: same geometry as the _hit_* kernels, written
# without divisions (the comparisons are multiplied through by the denominators' magnitude),
# returning only "hit at 0 < t < tmax". ``ray`` holds o, d, inv_d (3 each) and tmax.


def occ_sphere(g, ray):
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


def occ_plane(g, ray):
    p, n = g[:3], g[3:6]
    o = ray["o"]
    den = dot3(n, ray["d"])
    num = (p[0] - o[0]) * n[0] + (p[1] - o[1]) * n[1] + (p[2] - o[2]) * n[2]
    # t = num / den in (0, tmax)  <=>  num, den of one sign and |num| < tmax |den|
    return (num * den > 0) & (jnp.abs(num) < ray["tmax"] * jnp.abs(den))


def occ_box(g, ray):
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


def occ_tri(g, ray):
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
    return (adet >= _numerics.tiny(det.dtype)) & inside & (t > 0) & (t < ray["tmax"] * adet)


OCC = {"sphere": occ_sphere, "plane": occ_plane, "box": occ_box, "tri": occ_tri}


def any_hit_flat(geom: Geom, o, d, tmax, *, skip: tuple[str, ...] = (), accel=None) -> jax.Array:
    """(C,) bool: does the ray (origins o, unit directions d) hit anything at 0 < t < tmax?

    The kinds in ``skip`` are left to ``accel(ray, occluded) -> occluded`` (the BVH), which
    runs after the flat loop over the other kinds."""
    tiny = tiny_sqrt(d[0].dtype)
    # rays parallel to a slab get a huge finite inverse (no inf * 0 = NaN); a ray lying exactly
    # in a box face plane counts as missing that box
    inv = tuple(1.0 / jnp.where(jnp.abs(x) > tiny, x, jnp.where(x >= 0, tiny, -tiny)) for x in d)
    ray = {"o": o, "d": d, "inv_d": inv, "tmax": tmax}
    occ = jnp.zeros(o[0].shape, bool)
    for _, kind, g in present(geom):
        if kind in skip:
            continue
        test = OCC[kind]

        def step(params, i, acc, test=test):
            return acc | test(params, ray)

        occ = foreach(g, step, occ)
    return occ if accel is None else accel(ray, occ)


def shade(kind, g, o, d, tmin, dtype):
    """Hit of the winning primitive of ``kind`` (params gathered per pixel, shape (C,)):
    returns t, unit outward world normal (3,) and uv (2,)."""
    wide = {"wide": True} if kind in ("tri", "sphere") else {}
    t, _, aux = HIT[kind](g, o, d, tmin, **wide)
    p = tuple(o[i] + t * d[i] for i in range(3))
    # normals by unit3 (divided by the largest component first): normalize3's squares
    # underflow for a scene at 1e-10 and its rsqrt's derivative overflows well before
    if kind == "sphere":
        n = unit3((p[0] - g[0], p[1] - g[1], p[2] - g[2]))[0]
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
        # a box thin enough to be flat in the scene's dtype (valid in float64) has a span 0:
        # its uv reads 0 there, with a finite derivative (a plain division gave NaN everywhere)
        rel = [safe_divide(p[k] - lo[k], hi[k] - lo[k]) for k in range(3)]
        uv = (
            jnp.where(ax0, rel[1], jnp.where(ax1, rel[2], rel[0])),
            jnp.where(ax0, rel[2], jnp.where(ax1, rel[0], rel[1])),
        )
    else:
        bu, bv = aux
        n = unit3(cross3(g[3:6], g[6:9]))[0]
        w = 1.0 - bu - bv
        uv = (w * g[9] + bu * g[11] + bv * g[13], w * g[10] + bu * g[12] + bv * g[14])
    return t, n, uv


def closest_flat(geom: Geom, o, d, tmin, tmax, dtype, *, skip: tuple[str, ...] = (), accel=None):
    """Nearest hit at tmin < t < tmax for rays (3 of (C,)); returns t, world normal facing
    the ray origin, uv, primitive id (-1 = none) and the hit mask.

    The kinds in ``skip`` are searched by ``accel(o, d, tmin, tmax, state) -> state`` (the BVH)
    after the flat loop over the other kinds; ``state`` is ``(best_t, best_id, best_i)``."""
    shape = o[0].shape
    o_, d_ = jax.lax.stop_gradient((o, d))
    tmin_, tmax_ = jax.lax.stop_gradient((tmin, tmax))
    state = (jnp.full(shape, jnp.inf, dtype), jnp.full(shape, -1, jnp.int32), jnp.zeros(shape, jnp.int32))
    for k, kind, g in present(geom):
        if kind in skip:
            continue
        hit, ids = HIT[kind], geom.ids[k]

        def step(params, i, st, hit=hit, ids=ids):
            best_t, best_id, best_i = st
            t, valid, _ = hit(params, o_, d_, tmin_)
            pid = ids[i]
            take = valid & (t < tmax_) & ((t < best_t) | ((t == best_t) & (pid < best_id)))
            return jnp.where(take, t, best_t), jnp.where(take, pid, best_id), jnp.where(take, i, best_i)

        state = foreach(jax.lax.stop_gradient(g), step, state, block=1)
    if accel is not None:
        state = accel(o_, d_, tmin_, tmax_, state)
    _, best_id, best_i = state
    hit = best_id >= 0
    zero = jnp.zeros(shape, dtype)
    t_out, n_out, uv_out = zero, (zero, zero, zero), (zero, zero)
    for k, kind, g in present(geom):
        ids = geom.ids[k]
        idx = jnp.clip(best_i, 0, ids.shape[0] - 1)
        mine = hit & (ids[idx] == best_id)  # the winner is of this kind (ids are unique)
        gp = split_params(g[idx])  # one gather of (C, k) rows
        t, n, uv = shade(kind, gp, o, d, tmin, dtype)
        t_out = jnp.where(mine, t, t_out)
        n_out = tuple(jnp.where(mine, a, b) for a, b in zip(n, n_out, strict=False))
        uv_out = tuple(jnp.where(mine, a, b) for a, b in zip(uv, uv_out, strict=False))
    flip = dot3(n_out, d) > 0
    n_out = tuple(jnp.where(flip, -x, x) for x in n_out)
    return t_out, n_out, uv_out, best_id, hit
