"""A wide bounding-volume hierarchy over a scene's bounded primitives: built in numpy, traversed in JAX.

Layout and traversal are described in docs/references.md#ray-tracing (measurements in
docs/performance.md ("Ray tracing")); in short:

* **What is in it.** Every triangle of every mesh, every sphere and every box (infinite planes
  stay outside and are always tested, by the flat loop of :mod:`jaxfx.scene._intersect`).
* **Build** (numpy, once per scene). :func:`build_bvh`: a binary tree by binned SAH (16 bins
  per axis, all three axes), level by level: every node of a level is split in one vectorised
  pass, so the build costs O(n log n) numpy work with a Python loop over levels. A node of at
  most ``leaf_size`` primitives is a leaf; a node whose centroids all coincide is split in half
  by index (every leaf has at most ``leaf_size`` primitives, the depth is bounded).
  :func:`build_wide_bvh` collapses it into a tree of up to ``width = 8`` children per node: a
  wide node takes a binary node's two children and keeps replacing its inner child of largest
  surface area by that child's two children until it has 8 or only leaves.
* **Layout** (:class:`BVH`, flat int32 arrays, R *rows* numbered breadth first, root 0; a row
  is an inner node or a leaf of up to ``leaf_size = 4`` primitives; the children of a row are
  consecutive rows): ``child`` (an inner row's first child, ``-1`` for a leaf), ``count`` (its
  children / primitives), ``first`` (a leaf's first entry), and per leaf entry ``ref_kind`` /
  ``ref_index`` / ``ref_row``. :func:`tables` packs what one traversal step reads into one
  float row and one int row per tree row, so a step is two row gathers: an inner row holds its
  children's boxes as six planes of 8 (lo x of the 8 children, lo y, ..., hi z: one slab test of
  all 8 children is elementwise work on the gathered row), a leaf row its primitives' parameters
  (9 floats a slot: a triangle's ``v0, e1, e2``; a sphere or box uses 4 or 6), the float row
  stored as complex pairs of neighbouring floats (half the elements to gather); the int row holds
  the first child, the count, then the slots' kinds, primitive ids and rows within their kind,
  stored as complex pairs of neighbouring int32 too (their bits). The
  scene's BVH keeps the rows packed for the geometry it was built with (``packed``, and that
  geometry, ``built``); a trace whose geometry differs (``eqx.tree_at``, ``vmap`` over sphere
  centres) refits them in JAX (:func:`node_bounds`: leaves by ``segment_min``/``segment_max``,
  inner rows level by level) and packs them anew, so it stays exact; only the tree's quality
  depends on the geometry it was built for. Each primitive's box is widened by ``1e-4`` of its
  extent plus ``2e-6`` of its largest coordinate, more than the triangle test's barycentric
  tolerance, so a hit the flat loop finds is never culled.
* **Traversal** (a short stack per ray): a step tests the current row: an inner row's children
  by slab tests (hit where the ray enters the box at ``t <= t_best``, closest hit, or
  ``t < t_max``, any hit), and pushes the children hit as one stack entry: the first child row
  and up to 8 four-bit child numbers packed in a uint32 in visiting order (nearest entry first
  for closest hit; by slot for any hit); a leaf row's primitives by the intersection kernels of
  the flat loop. Then the next row is popped from the top entry (an entry used up gives way to
  the one below, so one pop per step suffices). The stack holds one entry per tree level
  (``depth`` of them), so the per-ray state is bounded. Closest hit keeps the strict "nearest,
  then lower primitive id" rule of the flat loop with the same kernels, so the hit, its distance
  and its primitive are the flat loop's (bit for bit in the tests; the two are separate programs,
  and where XLA contracts a kernel's multiply and add differently in them a distance can differ
  in its last bit, or a ray grazing the edge between two triangles hit one in one program and
  neither in the other: 3 of 65,536 primary rays at 99k triangles); any hit stops a ray at its
  first occluder.
* **Lanes** (:data:`LANES` = 4096 rays in flight): one ``while_loop`` steps all lanes at once;
  a lane whose ray is done becomes idle (its result is written at the next refill, in one
  scatter for all such lanes), and once a quarter of the lanes
  (or all) is idle they take the next rays from a counter (lane refill), so no batch of rays
  waits for its slowest ray; once every ray is taken and at most an eighth of the lanes is
  live, those lanes move into a loop an eighth as wide (the drain), so the last, longest rays
  no longer step all lanes. Any-hit rays are taken in Morton order of their origins (lanes
  then work in one region of the scene at a time), rays already occluded or with ``tmax <= 0``
  not at all. The expensive part of a step (the gathers, the slab and primitive tests) sits
  behind a ``lax.cond``: without it XLA:CPU fuses that work into each of its consumers (the
  stack updates, the refill) and computes it about ten times per step.

Memory: the tree is 12 bytes per row and 12 per primitive (R is about T / 2.6 for T triangles),
its packed rows (:func:`tables_nbytes`: ``max(6 width, 9 leaf_size)`` floats, rounded up to
even, and ``2 + 3 leaf_size`` int32 per row, 248 bytes in float32) and the built geometry (9
floats and an id per primitive); a trace of moved geometry holds a second set of packed rows,
and per lane the ray, its best hit and its stack (8 bytes a level, an entry as one complex64).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _numerics
from jaxfx.scene._intersect import HIT, KINDS, OCC, Geom, tiny_sqrt

__all__ = [
    "BVH",
    "BVH_KINDS",
    "LANES",
    "Tables",
    "any_hit",
    "build_bvh",
    "build_wide_bvh",
    "closest_hit",
    "node_bounds",
    "scene_bvh",
    "tables",
    "tables_nbytes",
]

BVH_KINDS = ("sphere", "box", "tri")
"""The primitive kinds the hierarchy holds (planes are infinite and stay outside)."""

_BINS = 16


class BVH(eqx.Module):
    """The topology of a wide bounding-volume hierarchy as flat int32 arrays (module docstring).

    Per row (R rows, breadth first, root 0): ``child`` (an inner row's first child row, ``-1``
    for a leaf row), ``count`` (an inner row's children, consecutive rows from ``child``; a leaf
    row's primitives), ``first`` (a leaf row's first entry). Per leaf entry (M): ``ref_kind``
    (the index in ``KINDS``: ``"sphere"``, ``"plane"``, ``"box"``, ``"tri"``), ``ref_index`` (the
    row within that kind), ``ref_row`` (the leaf row holding it). ``refit_rows`` are the inner
    rows, deepest level first, ``levels`` (static) the number of them on each level, ``depth``
    (static) the deepest inner row's level; ``width`` and ``leaf_size`` (static) the most
    children of a row and the most primitives in a leaf. ``packed`` are the traversal's rows
    (:class:`Tables` ``f`` and ``i``) for the geometry the scene was built with, ``built`` that
    geometry (per kind of :data:`BVH_KINDS` its table and its ids, ``None`` where absent): a
    trace whose geometry equals it uses ``packed`` and skips the refit (:func:`tables`). Both
    ``None`` in a hierarchy made without them.
    """

    child: jax.Array
    count: jax.Array
    first: jax.Array
    ref_kind: jax.Array
    ref_index: jax.Array
    ref_row: jax.Array
    refit_rows: jax.Array
    packed: tuple[jax.Array, jax.Array] | None
    built: tuple[jax.Array | None, ...] | None
    levels: tuple[int, ...] = eqx.field(static=True)
    depth: int = eqx.field(static=True)
    width: int = eqx.field(static=True)
    leaf_size: int = eqx.field(static=True)

    @property
    def num_nodes(self) -> int:
        """Number of rows R (inner nodes and leaves)."""
        return int(self.count.shape[0])

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays of the hierarchy: the tree, its packed rows
        (:func:`tables_nbytes`) and the geometry they were packed for."""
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


def _binary_boxes(t: dict[str, Any], lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boxes of the nodes of a binary tree from :func:`build_bvh` (numpy, bottom-up by level)."""
    n = len(t["count"])
    blo = _segment_reduce(np.minimum, np.inf, t["ref_leaf"], lo[t["order"]], n)
    bhi = _segment_reduce(np.maximum, -np.inf, t["ref_leaf"], hi[t["order"]], n)
    start = 0
    for width in t["levels"]:
        ks = t["refit_nodes"][start : start + width]
        start += width
        a, b = ks + 1, t["right"][ks]
        blo[ks], bhi[ks] = np.minimum(blo[a], blo[b]), np.maximum(bhi[a], bhi[b])
    return blo, bhi


def build_wide_bvh(lo: Any, hi: Any, *, width: int = 8, leaf_size: int = 4) -> dict[str, Any]:
    """Build a ``width``-wide BVH over boxes ``lo``, ``hi`` (n, 3): binned SAH, then collapsed.

    The binary tree of :func:`build_bvh` (leaves of at most ``leaf_size``) is collapsed top-down:
    a wide node starts from a binary node's two children and repeatedly replaces its inner child
    of largest surface area by that child's two children, until it has ``width`` children or
    only leaves. Rows (wide inner nodes and leaves) are numbered breadth first, so the children
    of a row are consecutive rows.

    Args:
        lo: (n, 3) lower corners of the primitives' bounding boxes.
        hi: (n, 3) upper corners.
        width: the most children of a wide node (2..8).
        leaf_size: the most primitives in a leaf (>= 1).

    Returns:
        A dict of int32 numpy arrays ``child`` (R,) (an inner row's first child row, ``-1`` for a
        leaf row), ``count`` (R,) (an inner row's children, a leaf row's primitives), ``first``
        (R,) (a leaf row's first entry), ``order`` (n,) (the primitive of each entry),
        ``ref_row`` (n,) (the leaf row of each entry), ``refit_rows`` (inner rows, deepest level
        first), and ``levels`` (inner rows per level, deepest first) and ``depth`` (the deepest
        inner row's level, root 0) as ints.

    Raises:
        ValueError: shapes are wrong, boxes are not finite, ``width`` is not in 2..8 or
            ``leaf_size < 1``.
    """
    if isinstance(width, bool) or not isinstance(width, int) or not 2 <= width <= 8:
        raise ValueError(f"build_wide_bvh: width must be an int in 2..8, got {width!r}")
    t = build_bvh(lo, hi, leaf_size=leaf_size)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    blo, bhi = _binary_boxes(t, lo, hi)
    e = np.maximum(bhi - blo, 0.0)
    area = (e[:, 0] * e[:, 1] + e[:, 1] * e[:, 2] + e[:, 2] * e[:, 0]).tolist()
    leaf = (t["count"] > 0).tolist()
    right = t["right"].tolist()
    row_bin, row_child, row_depth = [0], [-1], [0]
    r = 0
    while r < len(row_bin):  # breadth first: a row's children are appended together
        b = row_bin[r]
        if not leaf[b]:
            kids = [b + 1, right[b]]
            while len(kids) < width:
                inner = [i for i, k in enumerate(kids) if not leaf[k]]
                if not inner:
                    break
                i = max(inner, key=lambda i: area[kids[i]])
                k = kids[i]
                kids[i : i + 1] = [k + 1, right[k]]
            row_child[r] = len(row_bin)
            row_bin += kids
            row_child += [-1] * len(kids)
            row_depth += [row_depth[r] + 1] * len(kids)
        r += 1
    row_bin, child, depth = np.asarray(row_bin), np.asarray(row_child), np.asarray(row_depth)
    is_leaf = child < 0
    nxt = np.r_[child[~is_leaf][1:], len(row_bin)]  # children of consecutive inner rows are consecutive
    count = np.where(is_leaf, t["count"][row_bin], 0)
    count[~is_leaf] = nxt - child[~is_leaf]
    first = np.where(is_leaf, t["first"][row_bin], 0)
    row_of_bin = np.full(len(t["count"]), -1, np.int64)
    row_of_bin[row_bin[is_leaf]] = np.flatnonzero(is_leaf)
    inner_rows = np.flatnonzero(~is_leaf)
    d_inner = depth[inner_rows]
    refit = inner_rows[np.lexsort((inner_rows, -d_inner))]
    levels = tuple(int(x) for x in np.bincount(d_inner.max() - d_inner)) if len(d_inner) else ()
    i32 = lambda x: np.asarray(x, np.int32)  # noqa: E731
    return {
        "child": i32(child),
        "count": i32(count),
        "first": i32(first),
        "order": t["order"],
        "ref_row": i32(row_of_bin[t["ref_leaf"]]),
        "refit_rows": i32(refit),
        "levels": levels,
        "depth": int(d_inner.max()) if len(d_inner) else 0,
    }


def scene_bvh(geom: Geom, *, width: int = 8, leaf_size: int = 4) -> BVH | None:
    """The BVH of a scene's bounded primitives, or ``None`` when it has none.

    Args:
        geom: the scene's primitive tables (:func:`jaxfx.scene._intersect.geometry`), concrete.
        width: the most children of a node (2..8).
        leaf_size: the most primitives in a leaf (>= 1).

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
    t = build_wide_bvh(np.concatenate(los), np.concatenate(his), width=width, leaf_size=leaf_size)
    order = t["order"]
    bvh = BVH(
        child=jnp.asarray(t["child"]),
        count=jnp.asarray(t["count"]),
        first=jnp.asarray(t["first"]),
        ref_kind=jnp.asarray(np.concatenate(kinds)[order]),
        ref_index=jnp.asarray(np.concatenate(index)[order]),
        ref_row=jnp.asarray(t["ref_row"]),
        refit_rows=jnp.asarray(t["refit_rows"]),
        packed=None,
        built=None,
        levels=t["levels"],
        depth=t["depth"],
        width=width,
        leaf_size=leaf_size,
    )
    packed = jax.jit(_pack_rows)(bvh, geom)
    return eqx.tree_at(lambda b: (b.packed, b.built), bvh, (packed, _built_geometry(geom)), is_leaf=lambda x: x is None)


def _prim_boxes(bvh: BVH, geom: Geom) -> tuple[jax.Array, jax.Array]:
    """(M, 3) widened boxes of the leaf entries, from the scene's current tables."""
    ref_lo = ref_hi = None
    for code, kind, g in _kinds_in(geom):
        if kind == "sphere":
            r = jnp.abs(g[:, 3:4])
            lo, hi = g[:, :3] - r, g[:, :3] + r
        elif kind == "box":
            lo, hi = g[:, :3], g[:, 3:6]
        else:
            v0 = g[:, 0:3]
            v1, v2 = v0 + g[:, 3:6], v0 + g[:, 6:9]
            lo, hi = jnp.minimum(jnp.minimum(v0, v1), v2), jnp.maximum(jnp.maximum(v0, v1), v2)
        mine = (bvh.ref_kind == code)[:, None]
        idx = jnp.where(mine[:, 0], bvh.ref_index, 0)
        a, b = lo[idx], hi[idx]
        ref_lo = a if ref_lo is None else jnp.where(mine, a, ref_lo)
        ref_hi = b if ref_hi is None else jnp.where(mine, b, ref_hi)
    # maxima over the 3 columns as elementwise maxima: a reduction over a minor axis of 3 ran
    # as a library call an order of magnitude slower (60 ms of a 1M-triangle refit)
    max3 = lambda x: jnp.maximum(jnp.maximum(x[:, 0:1], x[:, 1:2]), x[:, 2:3])  # noqa: E731
    pad = 1e-4 * max3(ref_hi - ref_lo) + 2e-6 * jnp.maximum(max3(jnp.abs(ref_lo)), max3(jnp.abs(ref_hi)))
    return ref_lo - pad, ref_hi + pad


def node_bounds(bvh: BVH, geom: Geom) -> tuple[jax.Array, jax.Array]:
    """Refit the row boxes from the scene's current primitive tables (JAX).

    Args:
        bvh: the hierarchy.
        geom: the scene's primitive tables (may be traced).

    Returns:
        ``(lo, hi)``, each (R, 3) in the dtype of the tables: the box of each row's content,
        every primitive box widened as the module docstring says.
    """
    geom = jax.lax.stop_gradient(geom)
    ref_lo, ref_hi = _prim_boxes(bvh, geom)
    n = bvh.num_nodes
    lo = jax.ops.segment_min(ref_lo, bvh.ref_row, num_segments=n)
    hi = jax.ops.segment_max(ref_hi, bvh.ref_row, num_segments=n)
    start = 0
    for size in bvh.levels:
        rows = bvh.refit_rows[start : start + size]
        start += size
        kid = bvh.child[rows][:, None] + jnp.arange(bvh.width, dtype=jnp.int32)[None, :]
        ok = (jnp.arange(bvh.width, dtype=jnp.int32)[None, :] < bvh.count[rows][:, None])[..., None]
        kid = jnp.where(ok[..., 0], kid, rows[:, None])  # absent children: the row itself (still empty)
        lo = lo.at[rows].set(jnp.min(jnp.where(ok, lo[kid], jnp.inf), axis=1))
        hi = hi.at[rows].set(jnp.max(jnp.where(ok, hi[kid], -jnp.inf), axis=1))
    return lo, hi


def _kinds_in(geom: Geom):
    for kind in BVH_KINDS:
        g = getattr(geom, kind)
        if g is not None:
            yield KINDS.index(kind), kind, g


_SLOT = 9  # floats per leaf slot: a triangle's v0, e1, e2 (a sphere or a box uses the first 4 or 6)


class Tables(NamedTuple):
    """The packed rows one traversal step gathers (see the module docstring): ``f`` (R, F / 2)
    complex, the row's F floats as pairs (:func:`_pairs`; an inner row's child boxes as six
    planes of ``width``, or a leaf row's primitive parameters, ``_SLOT`` per slot), ``i``
    (R, ceil((2 + 3 leaf_size) / 2)) complex, the row's 2 + 3 leaf_size int32 as pairs of their
    bits (:func:`_int_table`: first child or ``-1``, count, then the slots' kind codes, their
    primitive ids and their rows within their kind); the static layout ``width``,
    ``leaf_size``, ``kinds`` (codes and names of the kinds present) and ``depth``."""

    f: jax.Array
    i: jax.Array
    width: int
    leaf_size: int
    kinds: tuple[tuple[int, str], ...]
    depth: int


def _built_geometry(geom: Geom) -> tuple[jax.Array | None, ...]:
    """What the packed rows are made from, as :func:`tables` compares it with :attr:`BVH.built`:
    per kind of :data:`BVH_KINDS` the columns of its table the rows hold (a triangle's ``v0,
    e1, e2``, not its uvs) and its primitive ids (``None`` where the kind is absent)."""
    out = []
    for kind in BVH_KINDS:
        g = getattr(geom, kind)
        out += [None if g is None else g[:, :_SLOT], geom.ids[KINDS.index(kind)]]
    return tuple(out)


def _same_geometry(built, now) -> jax.Array | None:
    """A traced bool, ``built == now`` element for element, or ``None`` where their shapes or
    dtypes differ (then they cannot be equal)."""
    same = None
    for a, b in zip(built, now, strict=True):
        if (a is None) != (b is None):
            return None
        if a is None:
            continue
        if a.shape != b.shape or a.dtype != b.dtype:
            return None
        eq = jnp.all(a == b)
        same = eq if same is None else same & eq
    return same


def tables(bvh: BVH, geom: Geom) -> Tables:
    """The traversal's rows for the scene's current tables (JAX).

    Where ``geom`` equals the geometry the hierarchy was built with (:attr:`BVH.built`, tested
    element for element, one pass over the tables), the rows packed then (:attr:`BVH.packed`);
    otherwise they are refitted and packed anew (:func:`node_bounds`), behind a ``lax.cond``:
    at 100k triangles the refit and packing were 15% of an occlusion trace of 65,536 rays.

    Args:
        bvh: the hierarchy.
        geom: the scene's primitive tables (may be traced; gradients are stopped).

    Returns:
        The :class:`Tables` of the traversal, fitted to ``geom``.
    """
    geom = jax.lax.stop_gradient(geom)
    same = None if bvh.packed is None else _same_geometry(bvh.built, _built_geometry(geom))
    if same is None:
        f, i = _pack_rows(bvh, geom)
    else:
        f, i = jax.lax.cond(same, lambda: tuple(bvh.packed), lambda: _pack_rows(bvh, geom))
    return Tables(f, i, bvh.width, bvh.leaf_size, tuple((c, k) for c, k, _ in _kinds_in(geom)), bvh.depth)


def _pack_rows(bvh: BVH, geom: Geom) -> tuple[jax.Array, jax.Array]:
    """The rows (:class:`Tables` ``f``, ``i``) of ``bvh`` refitted to ``geom``."""
    lo, hi = _numerics.materialize(node_bounds(bvh, geom))
    w, ls = bvh.width, bvh.leaf_size
    inner = (bvh.child >= 0)[:, None]
    kid = jnp.maximum(bvh.child, 0)[:, None] + jnp.arange(w, dtype=jnp.int32)[None, :]
    ok = jnp.arange(w, dtype=jnp.int32)[None, :] < bvh.count[:, None]
    kid = jnp.where(ok, kid, 0)
    boxes = jnp.concatenate([lo, hi], axis=1)[kid]  # (R, W, 6)
    boxes = jnp.where(ok[..., None], boxes, 0.0)
    boxes = jnp.swapaxes(boxes, 1, 2).reshape(-1, 6 * w)  # planes: lo x (W), lo y, ..., hi z
    m = bvh.ref_kind.shape[0]
    ent = jnp.minimum(bvh.first[:, None] + jnp.arange(ls, dtype=jnp.int32)[None, :], m - 1)  # (R, Ls)
    slot_ok = (~inner) & (jnp.arange(ls, dtype=jnp.int32)[None, :] < bvh.count[:, None])
    params = kind = pid = row = None
    for code, _, g in _kinds_in(geom):
        mine = bvh.ref_kind == code
        idx = jnp.where(mine, bvh.ref_index, 0)
        p = g[idx][:, : min(g.shape[1], _SLOT)]
        p = jnp.pad(p, ((0, 0), (0, _SLOT - p.shape[1])))
        i_ = geom.ids[code][idx]
        params = p if params is None else jnp.where(mine[:, None], p, params)
        pid = i_ if pid is None else jnp.where(mine, i_, pid)
    kind, row = bvh.ref_kind, bvh.ref_index
    params = _numerics.materialize(params)
    leafs = jnp.where(slot_ok[..., None], params[ent], 0.0).reshape(-1, ls * _SLOT)
    width_f = _row_floats(w, ls)
    pad = lambda x: jnp.pad(x, ((0, 0), (0, width_f - x.shape[1])))  # noqa: E731
    f = jnp.where(inner, pad(boxes), pad(leafs))
    per_slot = jnp.concatenate([jnp.where(slot_ok, kind[ent], -1), pid[ent], row[ent]], axis=1)  # (R, 3 Ls)
    head = jnp.stack([bvh.child, bvh.count], axis=1)
    i = jnp.concatenate([head, jnp.where(inner, 0, per_slot)], axis=1).astype(jnp.int32)
    return _pairs(f), _int_table(i)


def _row_floats(width: int, leaf_size: int) -> int:
    """Floats in a packed row: an inner row's ``6 width`` or a leaf row's ``9 leaf_size``,
    rounded up to even (the row is stored as pairs, :func:`_pairs`)."""
    return 2 * (-(-max(6 * width, _SLOT * leaf_size) // 2))


def _pairs(f):
    """(R, F) floats as (R, F / 2) complex numbers, each holding two neighbours (F even): a
    row gather then moves half as many elements (XLA:CPU gathers element by element)."""
    return jax.lax.complex(f[:, 0::2], f[:, 1::2])


def _col(fr, c):
    """Column ``c`` of gathered rows of :func:`_pairs`."""
    return jnp.real(fr[:, c // 2]) if c % 2 == 0 else jnp.imag(fr[:, c // 2])


def _inv_dir(d):
    tiny = tiny_sqrt(d[0].dtype)
    return tuple(1.0 / jnp.where(jnp.abs(x) > tiny, x, jnp.where(x >= 0, tiny, -tiny)) for x in d)


def _child_hits(tab: Tables, fr, ir, o, inv, near_ok):
    """Slab tests of an inner row's children: per child (t_enter, hit) where ``near_ok(tn, tf)``."""
    w = tab.width
    inner = ir[0] >= 0
    cnt = ir[1]
    tns, hits = [], []
    for j in range(w):
        tn = tf = None
        for ax in range(3):
            ta = (_col(fr, ax * w + j) - o[ax]) * inv[ax]
            tb = (_col(fr, (3 + ax) * w + j) - o[ax]) * inv[ax]
            a, b = jnp.minimum(ta, tb), jnp.maximum(ta, tb)
            tn = a if tn is None else jnp.maximum(tn, a)
            tf = b if tf is None else jnp.minimum(tf, b)
        tns.append(tn)
        hits.append(inner & (j < cnt) & (tn <= tf) & near_ok(tn, tf))
    return tns, hits


def _pack(hits, tns=None):
    """The hit children as 4-bit ``slot + 1`` codes in visiting order (nearest first where ``tns``
    is given, else by slot) in one uint32 (0: none was hit)."""
    w = len(hits)
    packed = jnp.zeros(hits[0].shape, jnp.uint32)
    if tns is None:  # by slot: child j's rank is the number of hits before it, a running count
        rank = jnp.zeros(hits[0].shape, jnp.uint32)
        for j in range(w):
            packed = packed | jnp.where(hits[j], jnp.uint32(j + 1) << (4 * rank), jnp.uint32(0))
            rank = rank + hits[j].astype(jnp.uint32)
        return packed
    # nearest first: the (entry distance, code) pairs through a sorting network (misses at +inf
    # with code 0 sort last), then packed in that order
    keys = [jnp.where(hits[j], tns[j], jnp.inf) for j in range(w)]
    codes = [jnp.where(hits[j], jnp.uint32(j + 1), jnp.uint32(0)) for j in range(w)]
    for a, b in _network(w):
        swap = keys[b] < keys[a]
        keys[a], keys[b] = jnp.where(swap, keys[b], keys[a]), jnp.where(swap, keys[a], keys[b])
        codes[a], codes[b] = jnp.where(swap, codes[b], codes[a]), jnp.where(swap, codes[a], codes[b])
    for r in range(w):
        packed = packed | (codes[r] << (4 * r))
    return packed


def _network(n):
    """Comparators ``(a, b)``, a < b, of Batcher's odd-even merge sort for ``n`` keys (19 for 8)."""
    m = 1 << max(0, (n - 1).bit_length())
    out = []
    p = 1
    while p < m:
        k = p
        while k >= 1:
            for j in range(k % p, m - k, 2 * k):
                for i in range(min(k, m - j - k)):
                    a, b = i + j, i + j + k
                    if a // (2 * p) == b // (2 * p) and b < n:
                        out.append((a, b))
            k //= 2
        p *= 2
    return out


def _morton(p, valid):
    """30-bit Morton codes (uint32) of points ``p`` (3 planes) in the box of the ``valid`` ones."""
    lo = [jnp.min(jnp.where(valid, x, jnp.inf)) for x in p]
    hi = [jnp.max(jnp.where(valid, x, -jnp.inf)) for x in p]
    code = jnp.zeros(p[0].shape, jnp.uint32)
    for ax in range(3):
        ext = hi[ax] - lo[ax]
        scale = jnp.where(ext > 0, 1023.0 / jnp.where(ext > 0, ext, 1.0), 0.0)
        q = jnp.clip(jnp.where(valid, (p[ax] - lo[ax]) * scale, 0.0), 0, 1023).astype(jnp.uint32)
        for m, sh in ((0x030000FF, 16), (0x0300F00F, 8), (0x030C30C3, 4), (0x09249249, 2)):
            q = (q | (q << sh)) & jnp.uint32(m)  # spread 10 bits to every third bit
        code = code | (q << (2 - ax))
    return code


def _morton_order(p, closed):
    """The order rays are taken in: the open ones first, in Morton order of their origins ``p``
    (3 planes), then the ``closed`` ones; ties in ray order. One sort of single uint32 keys:
    the ray index in the low bits, above it as many top bits of the Morton code as fit, and the
    top bit for closed rays. An ``argsort`` (a sort of two operands with a comparator) was a third
    of an any-hit trace: 27 of 80 ms for 65,536 rays on 4,800 triangles; this sort, 3 ms (0.9 ms
    on CPU by numpy, :func:`_sort_keys`). With up to 2^16 rays (as :func:`jaxfx.scene.occluded`
    and AO pass them) 15 Morton bits remain: 32 cells along each axis of the origins' box, far
    more than the 16 lane batches of such a call."""
    n = closed.shape[0]
    ib = max(1, (n - 1).bit_length())  # bits of the ray index
    mb = min(30, 31 - ib)  # Morton bits kept
    code = _morton(p, ~closed) >> jnp.uint32(30 - mb)
    key = (closed.astype(jnp.uint32) << jnp.uint32(31)) | (code << jnp.uint32(ib)) | jnp.arange(n, dtype=jnp.uint32)
    return (_sort_keys(key) & jnp.uint32((1 << ib) - 1)).astype(jnp.int32)


def _sort_keys(key):
    """``jnp.sort`` of (..., n) uint32 keys along the last axis; on CPU by numpy through a
    ``pure_callback`` (``lax.platform_dependent``): XLA:CPU's sort calls a comparator per
    comparison, 2.9 ms for 65,536 keys against numpy's 0.9 ms (callback included), which was
    15% of an any-hit trace at 2k triangles. Elsewhere XLA's own sort."""

    def host(k):
        return np.sort(np.asarray(k), axis=-1)

    def on_cpu(k):
        out = jax.pure_callback(host, jax.ShapeDtypeStruct(k.shape, k.dtype), k, vmap_method="expand_dims")
        return _numerics.varying_like(out, k)

    return jax.lax.platform_dependent(key, cpu=on_cpu, default=jnp.sort)


def _int_pair(a, b):
    """Two int32 arrays as one complex64 array of their bits (moves and selects keep every bit:
    no arithmetic touches them), so a select or gather moves one element where it moved two."""
    f = lambda x: jax.lax.bitcast_convert_type(x, jnp.float32)  # noqa: E731
    return jax.lax.complex(f(a), f(b))


def _int_unpair(z):
    """The two int32 arrays of :func:`_int_pair`."""
    i = lambda x: jax.lax.bitcast_convert_type(x, jnp.int32)  # noqa: E731
    return i(jnp.real(z)), i(jnp.imag(z))


def _int_table(i):
    """An (R, J) int32 table as (R, ceil(J / 2)) complex pairs of neighbouring columns
    (:func:`_int_pair`; the last column repeated where J is odd): a row gather then moves half
    the elements."""
    if i.shape[1] % 2:
        i = jnp.concatenate([i, i[:, -1:]], axis=1)
    return _int_pair(i[:, 0::2], i[:, 1::2])


def _int_rows(z):
    """Gathered rows of :func:`_int_table` (L, Z) as a tuple of their 2 Z int32 columns (L,)."""
    a, b = _int_unpair(z)
    return tuple(c for p in range(z.shape[1]) for c in (a[:, p], b[:, p]))


def _push_pop(st, push, child, packed):
    """Push the children ``packed`` of row ``child`` where ``push``, then pop the row to visit
    next. ``st = (lvl, top, stack)``: ``lvl`` (L,) entries held below the top, ``top`` a pair
    of (L,) int32 planes, the top entry (first child row, packed children still to visit as
    uint32 bits; 0 = none: the ray is done), ``stack`` (D, L) complex64 the entries below, a row
    per level, each entry's two int32 as one complex (:func:`_int_pair`). The push is one select
    over the whole stack against a level iota (one fusion, where a tuple of per-level planes was
    two fusions a level; as pairs it moves half the elements, and the pair needs no concatenation
    of the two planes, which made the fusion 5x slower: 1.08-1.10x a trace at 100k); the read of
    entry ``lvl - 1`` a chain of selects over the stack's rows, vector code, where a reduction
    over the level axis ran one lane at a time (a fifth of a step). Returns (next row, whether
    there is one, the new state)."""
    lvl, (top_c, top_p), stack = st
    depth = stack.shape[0]
    new_p = jax.lax.bitcast_convert_type(packed, jnp.int32)
    keep = push & (top_p != 0)  # the old top goes below the new one
    level = jnp.arange(depth, dtype=jnp.int32)[:, None]
    write = keep[None, :] & (lvl[None, :] == level)
    stack = jnp.where(write, _int_pair(top_c, top_p)[None, :], stack)
    lvl = lvl + keep.astype(jnp.int32)
    top_c = jnp.where(push, child, top_c)
    top_p = jnp.where(push, new_p, top_p)
    code = jax.lax.bitcast_convert_type(top_p, jnp.uint32)
    more = code != 0
    nxt = top_c + (code & jnp.uint32(15)).astype(jnp.int32) - 1
    rest = jax.lax.bitcast_convert_type(code >> 4, jnp.int32)
    down = more & (rest == 0) & (lvl > 0)  # the top is used up: the entry below becomes the top
    below = stack[0]
    for d in range(1, depth):
        below = jnp.where(lvl == d + 1, stack[d], below)
    below_c, below_p = _int_unpair(below)
    top = (jnp.where(down, below_c, top_c), jnp.where(down, below_p, rest))
    lvl = jnp.where(down, lvl - 1, lvl)
    return nxt, more, (lvl, top, stack)


def _fenced(busy, fn, *args):
    """``fn(*args)`` computed into buffers of its own, behind a ``lax.cond`` on the scalar
    ``busy`` (true wherever it is used). Without it XLA:CPU fuses ``fn``'s elementwise work into
    each of its consumers and so recomputes the box and primitive tests once per consumer (the
    stack's selects, the refill); ``optimization_barrier`` does not stop that on CPU."""
    shapes = jax.eval_shape(fn, *args)

    def nothing(*_):  # inside shard_map each output typed as varying as fn's is
        return jax.tree_util.tree_map(lambda x: _numerics.varying_like(jnp.zeros(x.shape, x.dtype), x), shapes)

    return jax.lax.cond(busy, fn, nothing, *args)


LANES = 4096
"""Rays traced side by side in one traversal loop; a lane whose ray is done takes the next ray."""


class _Lanes(NamedTuple):
    """The lane loop's state (:func:`_traverse`), per lane (last axis L) unless noted: ``k`` the
    ray it holds, ``live`` whether it is still being traced, ``n_idle`` (scalar) the lanes not
    live, ``nxt_ray`` (scalar) the next ray to take, ``row`` the row it visits next, ``st`` its
    stack (:func:`_push_pop`), ``rf`` / ``ri`` its ray's float and int state, ``pend`` whether
    its done ray's result is still to be written, ``out`` the results (C rays)."""

    k: jax.Array
    live: jax.Array
    n_idle: jax.Array
    nxt_ray: jax.Array
    row: jax.Array
    st: Any
    rf: jax.Array
    ri: jax.Array
    pend: jax.Array
    out: Any


def _traverse(tab: Tables, rays, rints, n_open, step, finish, init_out, lanes, *, written=None):
    """The lane loop shared by :func:`closest_hit` and :func:`any_hit`.

    ``rays`` (C, K) floats and ``rints`` (C, J) int32 per ray, in the order they are taken; rays
    ``0 .. n_open - 1`` are traced, ``lanes`` at a time. ``step(busy, row, rf, ri) -> (packed,
    stop, rf, ri, aux)`` is one step of the lanes (``busy`` a scalar, true: some lane is live;
    rf (K, L), ri (J, L) their rays' state), ``finish(out, k, mask, rf, ri)`` writes the
    results of the lanes in ``mask`` (their rays ``k``). A lane's ray done (``stop``: it stopped
    on a hit) is written where ``written(done, stop)`` (default: every done ray), not at once:
    a done lane keeps its ray's state until the next refill, which writes all of them in one
    scatter (a scatter of all lanes each step cost 4% of it), and the loop's end the rest.
    """
    if written is None:
        written = lambda done, stop: done  # noqa: E731
    n = rays.shape[0]
    L = n if lanes is None else max(1, min(n, lanes))
    depth = max(tab.depth, 1)

    rays_t, rints_t = rays.T, rints.T  # planar: a lane's ray is one (K, 1) slice, no transpose

    def load(k):
        kk = jnp.minimum(k, n - 1)
        return rays_t[:, kk], rints_t[:, kk]

    refill_at = max(1, L // 4)

    def flush(c: _Lanes) -> _Lanes:
        """``c`` with its pending results written."""
        return c._replace(pend=jnp.zeros_like(c.pend), out=finish(c.out, c.k, c.pend, c.rf, c.ri))

    def refill(c: _Lanes) -> _Lanes:
        """Idle lanes take the next rays (in order), after their done rays' results are written:
        their state is loaded and their stack cleared."""
        c = flush(c)
        idle = ~c.live
        kn = c.nxt_ray + jnp.cumsum(idle.astype(jnp.int32), dtype=jnp.int32) - 1
        new_rf, new_ri = load(kn)
        lvl, top, stack = c.st
        taken = jnp.minimum(c.n_idle, n_open - c.nxt_ray)  # the idle lanes that found a ray
        return c._replace(
            k=jnp.where(idle, kn, c.k),
            live=jnp.where(idle, kn < n_open, c.live),
            n_idle=c.n_idle - taken,
            nxt_ray=c.nxt_ray + c.n_idle,
            row=jnp.where(idle, 0, c.row),
            st=(jnp.where(idle, 0, lvl), tuple(jnp.where(idle, 0, x) for x in top), stack),
            rf=jnp.where(idle[None, :], new_rf, c.rf),
            ri=jnp.where(idle[None, :], new_ri, c.ri),
        )

    def body(c: _Lanes) -> _Lanes:
        width = c.live.shape[0]  # the lanes of this loop: all L, or the drain's
        packed, stop, rf, ri, child = step(c.n_idle < width, c.row, c.rf, c.ri)
        row, more, st = _push_pop(c.st, packed != 0, child, packed)
        done = c.live & (stop | ~more)
        live = c.live & ~done
        # refill in batches (the refill's gathers and prefix sum cost as much as a step): once a
        # quarter of the lanes is idle, or all are (an eighth: 1.03-1.10x slower)
        n_idle = width - jnp.sum(live.astype(jnp.int32), dtype=jnp.int32)
        want = ((n_idle >= refill_at) | (n_idle == width)) & (c.nxt_ray < n_open)
        c = c._replace(live=live, n_idle=n_idle, row=row, st=st, rf=rf, ri=ri, pend=c.pend | written(done, stop))
        return jax.lax.cond(want, refill, lambda a: a, c)

    k0 = jnp.arange(L, dtype=jnp.int32)
    rf0, ri0 = load(k0)
    z = jnp.zeros((L,), jnp.int32)
    st0 = (z, (z, z), jnp.zeros((depth, L), jnp.complex64))
    live0 = k0 < n_open
    n_idle0 = L - jnp.minimum(n_open, L)
    init = _Lanes(k0, live0, n_idle0, jnp.int32(L), z, st0, rf0, ri0, jnp.zeros((L,), bool), init_out)
    init = _numerics.varying_like(init, (rays, rints, n_open))  # inside shard_map: as the state becomes
    # the drain: once every ray is taken and at most an eighth of the lanes is live, the live
    # lanes move into a loop of that width, whose steps cost an eighth (the last rays of a
    # call, the longest, no longer step the whole width): 1.03-1.06x at 2k triangles,
    # 1.09-1.15x at 100k. A second loop to compile (about 1 s more), so only where there are
    # more rays than lanes
    drain = L // 8 if n > L and L >= 512 else 0
    if not drain:
        return flush(jax.lax.while_loop(lambda c: (c.n_idle < L) | (c.nxt_ray < n_open), body, init)).out
    c = flush(jax.lax.while_loop(lambda c: (c.nxt_ray < n_open) | (L - c.n_idle > drain), body, init))
    return flush(jax.lax.while_loop(lambda c: c.n_idle < drain, body, _compact(c, drain))).out


def _compact(c: _Lanes, m: int) -> _Lanes:
    """The lane loop's state ``c`` (its results written: no lane pending) with its live lanes
    (at most ``m``) moved to the first of ``m`` lanes, the rest idle."""
    (idx,) = jnp.nonzero(c.live, size=m, fill_value=0)
    n_live = c.live.shape[0] - c.n_idle
    pick = lambda a: a[..., idx]  # noqa: E731  (every lane array has its lanes last)
    live = pick(c.live) & (jnp.arange(m, dtype=jnp.int32) < n_live)
    return c._replace(
        k=pick(c.k),
        live=live,
        n_idle=(m - n_live).astype(jnp.int32),
        row=pick(c.row),
        st=jax.tree.map(pick, c.st),
        rf=pick(c.rf),
        ri=pick(c.ri),
        pend=_numerics.varying_like(jnp.zeros((m,), bool), live),
    )


def closest_hit(tab: Tables, o, d, tmin, tmax, state, *, lanes: int | None = LANES):
    """Nearest hit of rays (tuples of (C,) planes) among the BVH's primitives, continuing ``state``.

    ``state`` is ``(best_t, best_id, best_i)`` (C,) from the primitives outside the hierarchy
    (planes); a primitive replaces the best when it is nearer, or as near with a lower primitive
    id, exactly as in the flat loop. ``lanes`` rays are in flight at a time (``None``: all C).
    Returns the updated state.
    """
    n = o[0].shape[0]
    dt = o[0].dtype
    inv = _inv_dir(d)
    tmin = jnp.broadcast_to(tmin, (n,)).astype(dt)
    tmax = jnp.broadcast_to(tmax, (n,)).astype(dt)
    rays = jnp.stack([*o, *d, *inv, tmin, tmax, state[0].astype(dt)], axis=1)  # (C, 12)
    rints = jnp.stack([state[1], state[2]], axis=1).astype(jnp.int32)

    def tests(row, rf):
        """The expensive part of a step, into buffers of its own (``_fenced``): the packed
        children to visit and each leaf slot's hit distance (``inf`` for none)."""
        oo, dd, ii, tmin_, tmax_, best_t = rf[0:3], rf[3:6], rf[6:9], rf[9], rf[10], rf[11]
        fr, ir = tab.f[row], _int_rows(tab.i[row])
        near = lambda tn, tf: (tf >= tmin_) & (tn <= best_t) & (tn < tmax_)  # noqa: E731
        tns, hits = _child_hits(tab, fr, ir, oo, ii, near)
        leaf = ir[0] < 0
        ts = []
        for s in range(tab.leaf_size):
            sk = ir[2 + s]
            params = tuple(_col(fr, _SLOT * s + q) for q in range(_SLOT))
            t_s = None
            for code, kind in tab.kinds:
                t, valid, _ = HIT[kind](params, oo, dd, tmin_)
                t = jnp.where(leaf & (sk == code) & valid & (t < tmax_), t, jnp.inf)
                t_s = t if t_s is None else jnp.minimum(t_s, t)  # one kind per slot: at most one is finite
            ts.append(t_s)
        return _pack(hits, tns), jnp.stack(ts), ir

    def step(busy, row, rf, ri):
        packed, ts, ir = _fenced(busy, tests, row, rf)
        best_t, bid, bi = rf[11], ri[0], ri[1]
        for s in range(tab.leaf_size):
            t, pid, idx = ts[s], ir[2 + tab.leaf_size + s], ir[2 + 2 * tab.leaf_size + s]
            take = (t < best_t) | ((t == best_t) & (t < jnp.inf) & (pid < bid))
            best_t = jnp.where(take, t, best_t)
            bid = jnp.where(take, pid, bid)
            bi = jnp.where(take, idx, bi)
        rf = rf.at[11].set(best_t)
        return packed, jnp.zeros(packed.shape, bool), rf, jnp.stack([bid, bi]), ir[0]

    def finish(out, k, done, rf, ri):
        slot = jnp.where(done, k, n)
        return (
            out[0].at[slot].set(rf[11], mode="drop"),
            out[1].at[slot].set(ri[0], mode="drop"),
            out[2].at[slot].set(ri[1], mode="drop"),
        )

    init = (state[0].astype(dt), state[1].astype(jnp.int32), state[2].astype(jnp.int32))
    return _traverse(tab, rays, rints, jnp.int32(n), step, finish, init, lanes)


def any_hit(tab: Tables, ray: dict[str, Any], occluded: jax.Array, *, lanes: int | None = LANES) -> jax.Array:
    """Whether rays hit a BVH primitive at ``0 < t < tmax``; rays already ``occluded`` are not traced.

    ``ray`` holds ``o``, ``d``, ``inv_d`` (tuples of (C,) planes) and ``tmax`` (C,), as for the
    occlusion kernels of :mod:`jaxfx.scene._intersect`. A ray stops at its first occluder; the
    rays still open (not occluded, ``tmax > 0``) are traced ``lanes`` at a time (``None``: all
    C). Returns (C,) bool.
    """
    n = occluded.shape[0]
    dt = ray["o"][0].dtype
    tmax = jnp.broadcast_to(ray["tmax"], (n,)).astype(dt)
    closed = occluded | ~(tmax > 0)  # nothing to find: already occluded, or no t in (0, tmax)
    # the open rays first, in Morton order of their origins: the lanes, which take rays in this
    # order, then hold rays from one region of the scene and share the rows they gather
    perm = _morton_order(ray["o"], closed)
    rays = jnp.stack([*ray["o"], *ray["d"], *ray["inv_d"], tmax], axis=1)[perm]  # (C, 10)
    n_open = n - jnp.sum(closed.astype(jnp.int32), dtype=jnp.int32)

    # any hit needs no primitive ids: gather only the pairs of the first child and the count
    # and (with several kinds) the slots' kinds, the first of the int row
    several = len(tab.kinds) > 1
    n_pairs = -(-(2 + (tab.leaf_size if several else 0)) // 2)

    def tests(row, rf):
        oo, dd, ii, tm = rf[0:3], rf[3:6], rf[6:9], rf[9]
        fr, ir = tab.f[row], _int_rows(tab.i[row, :n_pairs])
        _, hits = _child_hits(tab, fr, ir, oo, ii, lambda tn, tf: (tf > 0) & (tn < tm))
        leaf = ir[0] < 0
        lane_ray = {"o": oo, "d": dd, "inv_d": ii, "tmax": tm}
        occ = jnp.zeros(leaf.shape, bool)
        for s in range(tab.leaf_size):
            live_slot = leaf & (s < ir[1])
            params = tuple(_col(fr, _SLOT * s + q) for q in range(_SLOT))
            for code, kind in tab.kinds:
                mine = live_slot & (ir[2 + s] == code) if several else live_slot
                occ = occ | (mine & OCC[kind](params, lane_ray))
        # one output (an inner row's packed children, 0 for a leaf row, or 15, no child code, on
        # a hit): the box and primitive tests then run as one fusion (1.06-1.10x two outputs)
        return jnp.where(occ, jnp.uint32(15), _pack(hits)), ir[0]

    def step(busy, row, rf, ri):
        code, child = _fenced(busy, tests, row, rf)
        occ = code == 15
        return jnp.where(occ, jnp.uint32(0), code), occ, rf, ri, child

    def finish(out, k, hit, rf, ri):  # ri[0]: the ray's index in the caller's order
        return out.at[jnp.where(hit, ri[0], n)].set(True, mode="drop")

    rints = perm[:, None]
    return _traverse(tab, rays, rints, n_open, step, finish, occluded, lanes, written=lambda done, stop: done & stop)


def tables_nbytes(bvh: BVH, *, dtype: Any = jnp.float32) -> int:
    """Bytes of one set of packed rows (:func:`tables`) of ``bvh``, for scene ``dtype``: the
    scene's BVH holds one (:attr:`BVH.packed`, counted in :attr:`BVH.nbytes`), a trace of moved
    geometry makes another.

    Args:
        bvh: the hierarchy.
        dtype: the scene's float dtype.

    Returns:
        ``R * (F * itemsize + 4 J)`` with ``F = max(6 width, 9 leaf_size)`` and ``J = 2 + 3
        leaf_size`` (the int row) each rounded up to even.
    """
    f = _row_floats(bvh.width, bvh.leaf_size)
    j = 2 * -(-(2 + 3 * bvh.leaf_size) // 2)
    return bvh.num_nodes * (f * jnp.dtype(dtype).itemsize + 4 * j)
