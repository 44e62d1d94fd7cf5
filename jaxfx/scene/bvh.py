"""A bounding-volume hierarchy over a scene's bounded primitives: built in numpy, traversed in JAX.

Layout and traversal are described in docs/references.md#ray-tracing; in short:

* **What is in it.** Every triangle of every mesh, every sphere and every box (infinite planes
  stay outside and are always tested, by the flat loop of :mod:`jaxfx.scene._intersect`).
* **Build** (:func:`build_bvh`, numpy, once per scene): binned SAH (16 bins per axis, all three
  axes), level by level: every node of a level is split in one vectorised pass, so the build
  costs O(n log n) numpy work with a Python loop over levels, not over nodes. A node of at most
  ``leaf_size`` primitives is a leaf; a node whose centroids all coincide is split in half by
  index (so every leaf has at most ``leaf_size`` primitives and the depth is bounded).
* **Layout** (:class:`BVH`, flat int32 arrays, N nodes in depth-first preorder, M references):
  ``count[k]`` (0 for an inner node, else the leaf's primitive count), ``first[k]`` (a leaf's
  first entry in the reference arrays), ``skip[k]`` (the preorder index of the first node after
  ``k``'s subtree; ``N`` = done), ``right[k]`` (an inner node's second child; the first is
  ``k + 1``), ``ref_kind`` / ``ref_index`` (M,) (the kind and the row within its kind of each
  leaf entry). Node *boxes* are not stored: :func:`node_bounds` refits them in JAX from the
  scene's current arrays at every trace (leaves by ``segment_min``/``segment_max``, then inner
  nodes level by level), so a scene whose geometry is replaced (``eqx.tree_at``, ``vmap`` over
  sphere centres) stays exact; only the tree's quality depends on the geometry it was built for.
  Each primitive's box is widened by ``1e-4`` of its extent plus ``2e-6`` of its largest
  coordinate, more than the triangle test's barycentric tolerance, so a hit the flat loop finds
  is never culled.
* **Traversal** (stackless, by skip pointers): each ray carries only its current node. A node
  whose box the ray enters at ``t <= t_best`` (closest hit) or ``t < t_max`` (any hit) goes on to
  ``k + 1`` (an inner node) or tests its primitives and goes on to ``skip[k]`` (a leaf); a missed
  box also goes on to ``skip[k]``. So the per-ray state is O(1) (no stack to bound), and the loop
  is one ``while_loop`` over a chunk of rays (the vectorised form of a per-ray loop ``vmap``-ed:
  the chunk runs until its last ray is done). Closest hit keeps the strict "nearest, then lower
  primitive index" rule of the flat loop with the same intersection kernels, so the hit, its
  distance and its primitive are the flat loop's; any hit stops a ray at its first occluder.

Memory: 16 bytes per node (4 int32) and 12 per leaf entry (kind, row, leaf); with the default
``leaf_size = 2`` (measured best of 1, 2, 4, 8, 16: the loop's cost is per step, so small
leaves win) a mesh of T triangles has about ``1.2 T`` nodes. While a trace runs the refitted
boxes (24 bytes per node in float32) and the leaf-ordered triangle table (36 bytes per triangle)
are held too. The per-ray state is one int32 (the current node) beside the ray.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx.scene._intersect import HIT, KINDS, OCC, Geom, split_params, tiny_sqrt

__all__ = ["BVH", "build_bvh", "scene_bvh", "node_bounds", "closest_hit", "any_hit", "BVH_KINDS"]

BVH_KINDS = ("sphere", "box", "tri")
"""The primitive kinds the hierarchy holds (planes are infinite and stay outside)."""

_BINS = 16


class BVH(eqx.Module):
    """The topology of a bounding-volume hierarchy as flat int32 arrays (see the module docstring).

    ``count``, ``first``, ``skip``, ``right`` (N,) per node in depth-first preorder; ``ref_kind``
    (M,) the index in ``KINDS`` (``"sphere"``, ``"plane"``, ``"box"``, ``"tri"``) and ``ref_index``
    (M,) the row within that kind of each leaf entry; ``ref_leaf`` (M,) the leaf holding it.
    ``refit_nodes`` are the inner nodes, deepest level first, ``levels`` (static) the number of
    them on each level; ``leaf_size`` (static) the most primitives in a leaf.
    """

    count: jax.Array
    first: jax.Array
    skip: jax.Array
    right: jax.Array
    ref_kind: jax.Array
    ref_index: jax.Array
    ref_leaf: jax.Array
    refit_nodes: jax.Array
    levels: tuple[int, ...] = eqx.field(static=True)
    leaf_size: int = eqx.field(static=True)

    @property
    def num_nodes(self) -> int:
        """Number of nodes N."""
        return int(self.count.shape[0])

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays of the hierarchy."""
        return sum(int(np.asarray(x).nbytes) for x in jax.tree_util.tree_leaves(self))


def _segment_reduce(ufunc, fill: float, keys: np.ndarray, vals: np.ndarray, n: int) -> np.ndarray:
    """``out[k] = ufunc.reduce(vals[keys == k])`` for k < n (``fill`` where empty), by one sort
    (much faster than ``ufunc.at``)."""
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    out = np.full((n,) + vals.shape[1:], fill)
    out[k[starts]] = ufunc.reduceat(vals[order], starts, axis=0)
    return out


def _sah_split(lo, hi, c, pa, loc, cmin, cmax, split, bins):
    """One binned-SAH split of every node in ``split`` (local ids); returns per primitive of
    those nodes (in the order of ``pa``) whether it goes right."""
    s_of = np.full(len(cmin), -1, np.int64)
    s_of[split] = np.arange(len(split))
    s = s_of[loc]
    m, ns = len(pa), len(split)
    ext = cmax[split] - cmin[split]
    scale = np.where(ext > 0, bins / np.where(ext > 0, ext, 1.0), 0.0)
    b = np.clip(((c[pa] - cmin[split][s]) * scale[s]).astype(np.int64), 0, bins - 1)  # (m, 3)
    key = ((s[:, None] * 3 + np.arange(3)) * bins + b).ravel()
    cnt = np.bincount(key, minlength=ns * 3 * bins).reshape(ns, 3, bins)
    blo = _segment_reduce(np.minimum, np.inf, key, np.repeat(lo[pa], 3, axis=0), ns * 3 * bins)
    bhi = _segment_reduce(np.maximum, -np.inf, key, np.repeat(hi[pa], 3, axis=0), ns * 3 * bins)
    blo, bhi = blo.reshape(ns, 3, bins, 3), bhi.reshape(ns, 3, bins, 3)

    def area(a, z):
        e = np.maximum(z - a, 0.0)
        e = np.where(np.isfinite(e), e, 0.0)
        return e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0]

    lc = np.cumsum(cnt, axis=2)
    la = area(np.minimum.accumulate(blo, axis=2), np.maximum.accumulate(bhi, axis=2))
    rc = np.cumsum(cnt[..., ::-1], axis=2)[..., ::-1]
    ra = area(np.minimum.accumulate(blo[..., ::-1, :], axis=2)[..., ::-1, :],
              np.maximum.accumulate(bhi[..., ::-1, :], axis=2)[..., ::-1, :])  # fmt: skip
    cost = lc[..., :-1] * la[..., :-1] + rc[..., 1:] * ra[..., 1:]
    cost = np.where((lc[..., :-1] > 0) & (rc[..., 1:] > 0), cost, np.inf).reshape(ns, -1)
    best = np.argmin(cost, axis=1)
    ok = np.isfinite(cost[np.arange(ns), best])
    axis, at = best // (bins - 1), best % (bins - 1)
    right = b[np.arange(m), axis[s]] > at[s]
    if not ok.all():  # all centroids of the node in one bin: halve it by position
        bad = ~ok[s]
        order = np.argsort(s[bad], kind="stable")
        ss = s[bad][order]
        start = np.searchsorted(ss, ss, side="left")
        rank = np.empty(len(ss), np.int64)
        rank[order] = np.arange(len(ss)) - start
        half = np.bincount(s[bad], minlength=ns)[s[bad]] // 2
        right[bad] = rank >= half
    return s, right


def build_bvh(lo: Any, hi: Any, *, leaf_size: int = 2) -> dict[str, np.ndarray]:
    """Build the topology of a BVH over boxes ``lo``, ``hi`` (n, 3) with binned SAH (numpy).

    Args:
        lo: (n, 3) lower corners of the primitives' bounding boxes.
        hi: (n, 3) upper corners.
        leaf_size: the most primitives in a leaf (>= 1).

    Returns:
        A dict of int32 numpy arrays ``count``, ``first``, ``skip``, ``right`` (N,) per node in
        depth-first preorder, ``order`` (n,) the primitive of each leaf entry, ``ref_leaf`` (n,)
        the leaf of each entry, ``refit_nodes`` (inner nodes, deepest level first) and ``levels``
        (inner nodes per level, deepest first, as a tuple).

    Raises:
        ValueError: shapes are wrong, boxes are not finite, or ``leaf_size < 1``.
    """
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    if lo.ndim != 2 or lo.shape[1:] != (3,) or hi.shape != lo.shape or len(lo) == 0:
        raise ValueError(f"build_bvh: lo and hi must be (n, 3) with n >= 1, got {lo.shape} and {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("build_bvh: lo and hi must be finite")
    if isinstance(leaf_size, bool) or not isinstance(leaf_size, int) or leaf_size < 1:
        raise ValueError(f"build_bvh: leaf_size must be an int >= 1, got {leaf_size!r}")
    n = len(lo)
    c = 0.5 * (lo + hi)
    node = np.zeros(n, np.int64)
    leaf_of = np.full(n, -1, np.int64)
    left_parts, right_parts, depth_parts = [np.array([-1])], [np.array([-1])], [np.array([0])]
    total = 1
    pa = np.arange(n)
    while len(pa):
        uniq, loc = np.unique(node[pa], return_inverse=True)
        cnt = np.bincount(loc, minlength=len(uniq))
        small = cnt <= leaf_size
        at_leaf = small[loc]
        leaf_of[pa[at_leaf]] = uniq[loc[at_leaf]]
        pa, loc = pa[~at_leaf], loc[~at_leaf]
        split = np.nonzero(~small)[0]
        if not len(split):
            break
        cmin = _segment_reduce(np.minimum, np.inf, loc, c[pa], len(uniq))
        cmax = _segment_reduce(np.maximum, -np.inf, loc, c[pa], len(uniq))
        s, go_right = _sah_split(lo, hi, c, pa, loc, cmin, cmax, split, _BINS)
        parents = uniq[split]
        kids = total + 2 * np.arange(len(split))
        left_a, right_a = np.concatenate(left_parts), np.concatenate(right_parts)
        depth_a = np.concatenate(depth_parts)
        left_a[parents], right_a[parents] = kids, kids + 1
        left_parts, right_parts = [left_a, np.full(2 * len(split), -1)], [right_a, np.full(2 * len(split), -1)]
        depth_parts = [depth_a, np.repeat(depth_a[parents] + 1, 2)]
        total += 2 * len(split)
        node[pa] = kids[s] + go_right
    left_a, right_a = np.concatenate(left_parts), np.concatenate(right_parts)
    depth_a = np.concatenate(depth_parts)
    inner = left_a >= 0
    # depth-first preorder (left first), level by level: subtree sizes bottom-up, then
    # pre(left) = pre(k) + 1 and pre(right) = pre(k) + 1 + size(left) top-down
    size = np.ones(total, np.int64)
    by_level = [np.flatnonzero(inner & (depth_a == lv)) for lv in range(int(depth_a.max()) + 1)]
    for ks in by_level[::-1]:
        size[ks] = 1 + size[left_a[ks]] + size[right_a[ks]]
    pre = np.zeros(total, np.int64)
    for ks in by_level:
        pre[left_a[ks]] = pre[ks] + 1
        pre[right_a[ks]] = pre[ks] + 1 + size[left_a[ks]]
    leaf_count = np.bincount(leaf_of, minlength=total)
    count = np.zeros(total, np.int64)
    count[pre] = leaf_count
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    first = np.where(count > 0, first, 0)
    skip = np.empty(total, np.int64)
    skip[pre] = pre + size
    right = np.zeros(total, np.int64)
    inner = left_a >= 0
    right[pre[inner]] = pre[right_a[inner]]
    order = np.argsort(pre[leaf_of], kind="stable")
    ref_leaf = pre[leaf_of][order]
    inner_pre = pre[inner]
    d_inner = depth_a[inner]
    by_depth = np.lexsort((inner_pre, -d_inner))
    refit = inner_pre[by_depth]
    levels = tuple(int(x) for x in np.bincount(d_inner.max() - d_inner)) if len(d_inner) else ()
    i32 = lambda x: np.asarray(x, np.int32)  # noqa: E731
    return {
        "count": i32(count),
        "first": i32(first),
        "skip": i32(skip),
        "right": i32(right),
        "order": i32(order),
        "ref_leaf": i32(ref_leaf),
        "refit_nodes": i32(refit),
        "levels": levels,
    }


def _kind_boxes(kind: str, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounding boxes (float64) of the rows of one kind's parameter table (see ``Geom``)."""
    if kind == "sphere":
        r = np.abs(rows[:, 3:4])
        return rows[:, :3] - r, rows[:, :3] + r
    if kind == "box":
        return rows[:, :3], rows[:, 3:6]
    v0, e1, e2 = rows[:, 0:3], rows[:, 3:6], rows[:, 6:9]
    pts = np.stack([v0, v0 + e1, v0 + e2])
    return pts.min(axis=0), pts.max(axis=0)


def scene_bvh(geom: Geom, *, leaf_size: int = 2) -> BVH | None:
    """The BVH of a scene's bounded primitives, or ``None`` when it has none.

    Args:
        geom: the scene's primitive tables (:func:`jaxfx.scene._intersect.geometry`), concrete.
        leaf_size: the most primitives in a leaf.

    Returns:
        A :class:`BVH`, or ``None`` for a scene of planes only.
    """
    los, his, kinds, index = [], [], [], []
    for kind in BVH_KINDS:
        g = getattr(geom, kind)
        if g is None:
            continue
        rows = np.asarray(g, np.float64)
        lo, hi = _kind_boxes(kind, rows)
        los.append(lo)
        his.append(hi)
        kinds.append(np.full(len(rows), KINDS.index(kind), np.int32))
        index.append(np.arange(len(rows), dtype=np.int32))
    if not los:
        return None
    t = build_bvh(np.concatenate(los), np.concatenate(his), leaf_size=leaf_size)
    order = t["order"]
    return BVH(
        count=jnp.asarray(t["count"]),
        first=jnp.asarray(t["first"]),
        skip=jnp.asarray(t["skip"]),
        right=jnp.asarray(t["right"]),
        ref_kind=jnp.asarray(np.concatenate(kinds)[order]),
        ref_index=jnp.asarray(np.concatenate(index)[order]),
        ref_leaf=jnp.asarray(t["ref_leaf"]),
        refit_nodes=jnp.asarray(t["refit_nodes"]),
        levels=t["levels"],
        leaf_size=leaf_size,
    )


def node_bounds(bvh: BVH, geom: Geom) -> tuple[jax.Array, jax.Array]:
    """Refit the node boxes from the scene's current primitive tables (JAX).

    Returns:
        ``(lo, hi)``, each (N, 3) in the dtype of the tables, every primitive box widened as the
        module docstring says.
    """
    geom = jax.lax.stop_gradient(geom)
    lo_k, hi_k = [], []
    for kind in BVH_KINDS:
        g = getattr(geom, kind)
        if g is None:
            continue
        if kind == "sphere":
            r = jnp.abs(g[:, 3:4])
            lo, hi = g[:, :3] - r, g[:, :3] + r
        elif kind == "box":
            lo, hi = g[:, :3], g[:, 3:6]
        else:
            v0 = g[:, 0:3]
            v1, v2 = v0 + g[:, 3:6], v0 + g[:, 6:9]
            lo, hi = jnp.minimum(jnp.minimum(v0, v1), v2), jnp.maximum(jnp.maximum(v0, v1), v2)
        lo_k.append((kind, lo))
        hi_k.append((kind, hi))
    ref_lo = ref_hi = None
    for (kind, lo), (_, hi) in zip(lo_k, hi_k, strict=True):
        code = KINDS.index(kind)
        mine = (bvh.ref_kind == code)[:, None]
        idx = jnp.where(mine[:, 0], bvh.ref_index, 0)
        a, b = lo[idx], hi[idx]
        ref_lo = a if ref_lo is None else jnp.where(mine, a, ref_lo)
        ref_hi = b if ref_hi is None else jnp.where(mine, b, ref_hi)
    pad = 1e-4 * jnp.max(ref_hi - ref_lo, axis=1, keepdims=True) + 2e-6 * jnp.maximum(
        jnp.max(jnp.abs(ref_lo), axis=1, keepdims=True), jnp.max(jnp.abs(ref_hi), axis=1, keepdims=True)
    )
    ref_lo, ref_hi = ref_lo - pad, ref_hi + pad
    n = bvh.num_nodes
    lo = jax.ops.segment_min(ref_lo, bvh.ref_leaf, num_segments=n, indices_are_sorted=True)
    hi = jax.ops.segment_max(ref_hi, bvh.ref_leaf, num_segments=n, indices_are_sorted=True)
    start = 0
    for width in bvh.levels:
        nodes = bvh.refit_nodes[start : start + width]
        start += width
        a, b = nodes + 1, bvh.right[nodes]
        lo = lo.at[nodes].set(jnp.minimum(lo[a], lo[b]))
        hi = hi.at[nodes].set(jnp.maximum(hi[a], hi[b]))
    return lo, hi


def _inv_dir(d):
    tiny = tiny_sqrt(d[0].dtype)
    return tuple(1.0 / jnp.where(jnp.abs(x) > tiny, x, jnp.where(x >= 0, tiny, -tiny)) for x in d)


class _Tables:
    """What the traversal gathers, packed so that each step is a few row gathers: the node
    boxes (N, 6), the node records ``count, first, skip`` (N, 3), and per kind in the hierarchy
    its parameter rows in leaf-entry order (M, k), its primitive ids in that order (M,), and
    (when several kinds share the hierarchy) ``ref_kind`` to tell them apart."""

    def __init__(self, bvh: BVH, bounds, geom: Geom):
        lo, hi = bounds
        self.n = bvh.num_nodes
        self.m = int(bvh.ref_kind.shape[0])
        self.leaf_size = bvh.leaf_size
        self.box = jnp.concatenate([lo, hi], axis=1)
        self.rec = jnp.stack([bvh.count, bvh.first, bvh.skip], axis=1)
        self.kinds = []
        for code, kind, g in _kinds_in(bvh, geom):
            mine = bvh.ref_kind == code
            idx = jnp.where(mine, bvh.ref_index, 0)
            cols = 9 if kind == "tri" else g.shape[1]  # the tests need no uv
            self.kinds.append((code, kind, g[idx][:, :cols], geom.ids[code][idx], idx))
        self.ref_kind = bvh.ref_kind if len(self.kinds) > 1 else None

    def step(self, node, o, inv):
        """Gather the current nodes: (t_enter, t_exit, count, first, skip)."""
        k = jnp.minimum(node, self.n - 1)
        b, r = self.box[k], self.rec[k]
        tn = tf = None
        for ax in range(3):
            ta, tb = (b[:, ax] - o[ax]) * inv[ax], (b[:, 3 + ax] - o[ax]) * inv[ax]
            lo_k, hi_k = jnp.minimum(ta, tb), jnp.maximum(ta, tb)
            tn = lo_k if tn is None else jnp.maximum(tn, lo_k)
            tf = hi_k if tf is None else jnp.minimum(tf, hi_k)
        return tn, tf, r[:, 0], r[:, 1], r[:, 2]

    def slots(self, first, cnt, leaf):
        """For each leaf slot j and kind: (mask, params, ids, row within kind)."""
        for j in range(self.leaf_size):
            e = jnp.minimum(first + j, self.m - 1)
            slot = leaf & (j < cnt)
            rk = None if self.ref_kind is None else self.ref_kind[e]
            for code, kind, tab, ids, idx in self.kinds:
                mine = slot if rk is None else slot & (rk == code)
                yield mine, kind, tab[e], ids, idx, e


def _kinds_in(bvh: BVH, geom: Geom):
    for kind in BVH_KINDS:
        g = getattr(geom, kind)
        if g is not None:
            yield KINDS.index(kind), kind, g


def closest_hit(bvh: BVH, bounds, geom: Geom, o, d, tmin, tmax, state):
    """Nearest hit of rays (tuples of (C,) planes) among the BVH's primitives, continuing ``state``.

    ``state`` is ``(best_t, best_id, best_i)`` (C,) from the primitives outside the hierarchy
    (planes); a primitive replaces the best when it is nearer, or as near with a lower primitive
    id, exactly as in the flat loop. Returns the updated state.
    """
    geom = jax.lax.stop_gradient(geom)
    tab = _Tables(bvh, bounds, geom)
    n = tab.n
    inv = _inv_dir(d)

    def body(carry):
        node, best_t, best_id, best_i = carry
        alive = node < n
        tn, tf, cnt, first, skip = tab.step(node, o, inv)
        inside = alive & (tn <= tf) & (tf >= tmin) & (tn <= best_t) & (tn < tmax)
        leaf = inside & (cnt > 0)
        for mine, kind, params, ids, idx, e in tab.slots(first, cnt, leaf):
            t, valid, _ = HIT[kind](split_params(params), o, d, tmin)
            pid = ids[e]
            take = mine & valid & (t < tmax) & ((t < best_t) | ((t == best_t) & (pid < best_id)))
            best_t = jnp.where(take, t, best_t)
            best_id = jnp.where(take, pid, best_id)
            best_i = jnp.where(take, idx[e], best_i)
        nxt = jnp.where(inside & (cnt == 0), node + 1, skip)
        return jnp.where(alive, nxt, n), best_t, best_id, best_i

    start = jnp.zeros(o[0].shape, jnp.int32)
    out = jax.lax.while_loop(lambda c: jnp.any(c[0] < n), body, (start,) + tuple(state))
    return out[1:]


def any_hit(bvh: BVH, bounds, geom: Geom, ray: dict[str, Any], occluded: jax.Array) -> jax.Array:
    """Whether rays hit a BVH primitive at ``0 < t < tmax``; rays already ``occluded`` are not traced.

    ``ray`` holds ``o``, ``d``, ``inv_d`` (tuples of (C,) planes) and ``tmax`` (C,), as for the
    occlusion kernels of :mod:`jaxfx.scene._intersect`. A ray stops at its first occluder.
    Returns (C,) bool.
    """
    tab = _Tables(bvh, bounds, jax.lax.stop_gradient(geom))
    n = tab.n
    o, inv, tmax = ray["o"], ray["inv_d"], ray["tmax"]

    def body(carry):
        node, occ = carry
        tn, tf, cnt, first, skip = tab.step(node, o, inv)
        inside = (node < n) & (tn <= tf) & (tf > 0) & (tn < tmax)
        leaf = inside & (cnt > 0)
        for mine, kind, params, _, _, _ in tab.slots(first, cnt, leaf):
            occ = occ | (mine & OCC[kind](split_params(params), ray))
        nxt = jnp.where(inside & (cnt == 0), node + 1, skip)
        return jnp.where(occ | (node >= n), n, nxt), occ

    start = jnp.where(occluded, n, 0).astype(jnp.int32)
    return jax.lax.while_loop(lambda c: jnp.any(c[0] < n), body, (start, occluded))[1]
