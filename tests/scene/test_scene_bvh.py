"""The BVH (jaxfx.scene.bvh): traversal against the flat loop on random scenes (the same closest
primitive, the same distance bit for bit, the same any-hit answers), the built tree's invariants
checked from outside (every primitive in one leaf, leaves no larger than asked, node boxes that
contain their primitives, skip pointers that are a preorder), and a closed form on a tessellated
sphere within its tessellation error."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfx.scene import ambient_occlusion, box, make_scene, mesh, plane, sphere, sphere_mesh, trace_gbuffer
from jaxfx.scene.bvh import build_bvh, build_wide_bvh

KEY = jax.random.key(3)


def random_scene(seed, n_tris=120, n_spheres=8, n_boxes=8, size=72):
    """A floor plane, a triangle soup, spheres and boxes scattered in [-2, 2]^2 x [0, 2]."""
    rng = np.random.default_rng(seed)
    centers = rng.uniform([-1.5, -1.5, 0.1], [1.5, 1.5, 1.5], (n_tris, 3))
    verts = (centers[:, None, :] + rng.normal(scale=0.25, size=(n_tris, 3, 3))).reshape(-1, 3)
    faces = np.arange(3 * n_tris).reshape(-1, 3)
    prims = [plane([0, 0, 0], [0, 0, 1]), mesh(verts, faces)]
    for c in rng.uniform([-2, -2, 0.2], [2, 2, 2], (n_spheres, 3)):
        prims.append(sphere(c, rng.uniform(0.05, 0.3)))
    for c in rng.uniform([-2, -2, 0.2], [2, 2, 2], (n_boxes, 3)):
        prims.append(box(c - rng.uniform(0.05, 0.3, 3), c + rng.uniform(0.05, 0.3, 3)))
    cam = {"eye": [3.5, -4.0, 3.0], "target": [0, 0, 0.8], "fov_y_deg": 55, "width": size, "height": size}
    return make_scene(cam, prims)


# 72 x 72 = 5,184 primary rays and 4 x 5,184 AO rays: more rays than the traversal's 4,096 lanes,
# so lanes whose ray is done take new ones (the refill) in both tests below
@pytest.fixture(scope="module", params=[0])
def traced(request):
    s = random_scene(request.param)
    return s, trace_gbuffer(s, bvh=False), trace_gbuffer(s, bvh=True)


def test_closest_hit_equals_flat_loop(traced):
    _, flat, fast = traced
    pid_a, pid_b = np.asarray(flat.prim_id), np.asarray(fast.prim_id)
    assert 0.1 < np.mean(pid_a > 0) < 1.0  # the view holds many bounded primitives and some floor / sky
    np.testing.assert_array_equal(pid_a, pid_b)
    for name in ("depth", "position", "world_normal", "uv"):
        np.testing.assert_array_equal(np.asarray(getattr(flat, name)), np.asarray(getattr(fast, name)), err_msg=name)


def test_any_hit_equals_flat_loop(traced):
    s, gb, _ = traced
    a = ambient_occlusion(KEY, s, gb, samples=4, max_distance=1.0, bvh=False)
    b = ambient_occlusion(KEY, s, gb, samples=4, max_distance=1.0, bvh=True)
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
    assert 0.05 < float(1 - np.mean(np.asarray(a[0]))) < 0.95  # the rays do get occluded, not all of them


def test_tree_invariants():
    rng = np.random.default_rng(5)
    lo = rng.uniform(-1, 1, (500, 3))
    hi = lo + rng.uniform(0, 0.2, (500, 3))
    lo[:40] = lo[0]  # a cluster of identical boxes must still split (by position)
    hi[:40] = hi[0]
    t = build_bvh(lo, hi, leaf_size=3)
    count, first, skip, right = t["count"], t["first"], t["skip"], t["right"]
    n = len(count)
    assert np.sort(t["order"]).tolist() == list(range(500))  # each primitive in exactly one leaf
    assert count.max() <= 3 and count.sum() == 500
    # boxes by a plain recursive union, then containment and the preorder skip pointers
    box_lo, box_hi = np.full((n, 3), np.inf), np.full((n, 3), -np.inf)

    def walk(k):
        if count[k]:
            prims = t["order"][first[k] : first[k] + count[k]]
            box_lo[k], box_hi[k] = lo[prims].min(0), hi[prims].max(0)
            return k + 1
        end = walk(k + 1)
        assert right[k] == end
        end = walk(right[k])
        box_lo[k], box_hi[k] = np.minimum(box_lo[k + 1], box_lo[right[k]]), np.maximum(box_hi[k + 1], box_hi[right[k]])
        return end

    assert walk(0) == n
    for k in range(n):
        assert skip[k] == (k + 1 if count[k] else skip[right[k]])
    assert skip[0] == n
    with pytest.raises(ValueError, match="build_bvh: lo and hi must be finite"):
        build_bvh(np.full((2, 3), np.nan), np.ones((2, 3)))


def test_wide_tree_invariants():
    """The 8-wide tree from outside: every primitive in exactly one leaf of at most ``leaf_size``,
    every row but the root the child of exactly one row, children consecutive and at most
    ``width``, breadth-first levels (children one level down), and the refit order: inner rows
    deepest level first, so every row comes after all of its inner descendants."""
    rng = np.random.default_rng(7)
    lo = rng.uniform(-1, 1, (700, 3))
    hi = lo + rng.uniform(0, 0.1, (700, 3))
    lo[:50], hi[:50] = lo[0], hi[0]  # a cluster of identical boxes
    t = build_wide_bvh(lo, hi, width=8, leaf_size=4)
    child, count, first = t["child"], t["count"], t["first"]
    r = len(child)
    leaf = child < 0
    assert np.sort(t["order"]).tolist() == list(range(700))
    assert count[leaf].max() <= 4 and count[leaf].min() >= 1 and count[leaf].sum() == 700
    assert count[~leaf].max() <= 8 and count[~leaf].min() >= 2
    parents = np.full(r, -1)
    for k in np.flatnonzero(~leaf):
        kids = np.arange(child[k], child[k] + count[k])
        assert np.all(parents[kids] == -1)  # no row has two parents
        parents[kids] = k
    assert parents[0] == -1 and np.all(parents[1:] >= 0) and np.all(parents[1:] < np.arange(1, r))
    entries = np.concatenate([np.arange(first[k], first[k] + count[k]) for k in np.flatnonzero(leaf)])
    assert np.sort(entries).tolist() == list(range(700))  # leaves cover the entries once
    for k in np.flatnonzero(leaf):
        assert np.all(t["ref_row"][first[k] : first[k] + count[k]] == k)
    depth = np.zeros(r, int)
    for k in range(1, r):
        depth[k] = depth[parents[k]] + 1
    assert np.all(np.diff(depth) >= 0)  # breadth first
    refit = t["refit_rows"]
    assert sorted(refit.tolist()) == np.flatnonzero(~leaf).tolist()
    position = np.empty(r, int)
    position[refit] = np.arange(len(refit))
    for k in refit:
        p = parents[k]
        assert p < 0 or position[p] > position[k]
    assert t["depth"] == depth[~leaf].max() and sum(t["levels"]) == len(refit)
    with pytest.raises(ValueError, match="build_wide_bvh: width must be an int in 2..8"):
        build_wide_bvh(lo, hi, width=9)


def test_tessellated_sphere_depth_and_ao_closed_form():
    """A unit sphere of 12 * 24^2 triangles seen from above the floor: the depth of the mesh is
    the analytic sphere's within the tessellation's sagitta, and floor AO under it matches the
    sphere closed form 1 - cos(theta) (r / d)^2 of docs/references.md#ambient-occlusion."""
    verts, faces = sphere_mesh(24, center=(0.0, 0.0, 1.5), radius=0.5)
    # largest distance between a triangle and the sphere: the sagitta r (1 - cos(a)) of the cap a
    # triangle's circumcircle cuts; the longest triangle edge of the cube-sphere grid is a cell
    # diagonal, which spans at most 2 sqrt(2) / n radians (at a face centre), so a <= sqrt(2) / n
    sagitta = 0.5 * (1 - np.cos(np.sqrt(2) / 24))
    cam = {"eye": [0, -0.01, 6], "target": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 60, "width": 40, "height": 40}
    tess = make_scene(cam, [plane([0, 0, 0], [0, 0, 1]), mesh(verts, faces)])
    exact = make_scene(cam, [plane([0, 0, 0], [0, 0, 1]), sphere([0, 0, 1.5], 0.5)])
    gt, ge = trace_gbuffer(tess), trace_gbuffer(exact)
    # where the surface faces the camera (view normal z > 1/2) a ray's depth error is at most
    # sagitta / (n . view) <= 2 sagitta (plus float32 rounding)
    on = (np.asarray(gt.prim_id) == 1) & (np.asarray(ge.prim_id) == 1) & (np.asarray(ge.normal)[..., 2] > 0.5)
    assert on.sum() > 20
    dz = np.abs(np.asarray(gt.depth) - np.asarray(ge.depth))[on]
    assert dz.max() <= 2 * sagitta + 1e-5, (dz.max(), sagitta)
    n = 256
    v, _ = ambient_occlusion(KEY, tess, gt, samples=n)
    p = np.asarray(gt.position, np.float64)
    rel = np.array([0, 0, 1.5]) - p
    dist = np.linalg.norm(rel, axis=-1)
    cos_t = rel[..., 2] / dist
    truth = np.clip(1 - cos_t * (0.5 / dist) ** 2, 0, 1)
    # the closed form holds where the whole sphere is above the floor point's horizon
    above = np.arccos(np.clip(cos_t, -1, 1)) + np.arcsin(np.clip(0.5 / dist, 0, 1)) < np.pi / 2 - 1e-3
    floor = (np.asarray(gt.prim_id) == 0) & above
    sigma = np.sqrt(truth * (1 - truth) / n)
    err = np.abs(np.asarray(v, np.float64) - truth)[floor]
    assert np.all(err <= 5 * sigma[floor] + 1 / n + 2 * sagitta)
    assert abs(np.mean((np.asarray(v, np.float64) - truth)[floor])) < 0.01


def test_rejects_bad_bvh_option():
    s = random_scene(0, n_tris=2, n_spheres=0, n_boxes=0, size=4)
    with pytest.raises(TypeError, match="trace_gbuffer: bvh must be True, False or None"):
        trace_gbuffer(s, bvh="yes")
    assert jnp.isfinite(trace_gbuffer(s, bvh=True).depth).any()


def test_any_hit_takes_open_rays_in_morton_order_then_closed_ones():
    # the order only steers speed (which rays share the lanes): checked here against a Morton
    # code written in numpy, since every answer is the same in any order
    from jaxfx.scene import bvh

    rng = np.random.default_rng(0)
    n = 1000  # 10 bits of ray index: 21 bits of Morton code are kept, 7 per axis
    p = rng.uniform(-1.0, 3.0, (3, n)).astype(np.float32)
    closed = rng.random(n) < 0.3
    perm = np.asarray(bvh._morton_order(tuple(jnp.asarray(x) for x in p), jnp.asarray(closed)))
    assert np.array_equal(np.sort(perm), np.arange(n))
    k = int((~closed).sum())
    assert not closed[perm[:k]].any() and np.array_equal(perm[k:], np.flatnonzero(closed))
    lo, hi = p[:, ~closed].min(axis=1), p[:, ~closed].max(axis=1)
    q = np.clip((p - lo[:, None]) * (np.float32(1023.0) / (hi - lo))[:, None], 0, 1023).astype(np.int64) >> 3
    code = sum(((q[ax] >> b) & 1) << (3 * b + 2 - ax) for ax in range(3) for b in range(7))
    keys = code[perm[:k]] * n + perm[:k]  # by cell, then by ray
    assert np.all(np.diff(keys) > 0)


def test_packed_rows_are_the_refit_and_moved_geometry_is_refitted():
    # the scene's BVH holds its rows packed for the geometry it was built with (a trace of that
    # geometry skips the refit); geometry replaced afterwards must be refitted, not traced
    # against the stale rows: checked against the flat loop on the moved scene, under jit and vmap
    import equinox as eqx

    from jaxfx.scene import bvh as bvh_mod
    from jaxfx.scene import occluded
    from jaxfx.scene._intersect import geometry

    s = random_scene(1, n_tris=60, n_spheres=4, n_boxes=4, size=8)
    assert s.bvh.packed is not None
    geom = geometry(s, s.mesh_vertices.dtype)
    assert bool(bvh_mod._same_geometry(s.bvh.built, bvh_mod._built_geometry(geom)))  # the packed rows are taken
    cached = bvh_mod.tables(s.bvh, geom)
    fresh = bvh_mod.tables(
        eqx.tree_at(lambda b: (b.packed, b.built), s.bvh, (None, None), is_leaf=lambda x: x is None), geom
    )
    np.testing.assert_array_equal(np.asarray(cached.f), np.asarray(fresh.f))
    np.testing.assert_array_equal(np.asarray(cached.i).view(np.int32), np.asarray(fresh.i).view(np.int32))  # bits

    rng = np.random.default_rng(2)
    o = jnp.asarray(rng.uniform([-2, -2, 0.1], [2, 2, 1.5], (2000, 3)), jnp.float32)
    d = jnp.asarray(rng.normal(size=(2000, 3)), jnp.float32)
    shifts = jnp.asarray([[0.0, 0.0, 0.0], [0.5, -0.4, 0.3]], jnp.float32)

    def trace(shift, bvh):
        moved = eqx.tree_at(
            lambda q: (q.mesh_vertices, q.sphere_center),
            s,
            (s.mesh_vertices + shift[None], s.sphere_center + shift[None]),
        )
        return occluded(moved, o, d, max_distance=1.5, bvh=bvh)

    fast = jax.jit(jax.vmap(lambda sh: trace(sh, True)))(shifts)
    for k in range(2):
        flat = np.asarray(jax.jit(lambda sh: trace(sh, False))(shifts[k]))
        np.testing.assert_array_equal(np.asarray(fast[k]), flat)
        np.testing.assert_array_equal(np.asarray(jax.jit(lambda sh: trace(sh, True))(shifts[k])), flat)
    assert np.mean(np.asarray(fast[0]) != np.asarray(fast[1])) > 0.05  # the move does change the answers


SHARD_WORKER = r"""
import sys
import jax, jax.numpy as jnp, numpy as np
from jax.sharding import NamedSharding, PartitionSpec as P
from jaxfx.scene import make_scene, mesh, occluded, plane, sphere_mesh

assert len(jax.devices()) == 2, jax.devices()
v, f = sphere_mesh(12, amplitude=0.05)
s = make_scene({"eye": [0, -4, 1], "target": [0, 0, 0], "fov_y_deg": 45, "width": 4, "height": 4},
               [mesh(v, f), plane([0, 0, -1.2], [0, 0, 1])])
rng = np.random.default_rng(0)
# 2 x 4,500 rays: each device's share is more than the BVH's 4,096 lanes, so its refills and
# its drain run under shard_map too
o = jnp.asarray(rng.uniform(-1.5, 1.5, (9000, 3)), jnp.float32)
d = jnp.asarray(rng.normal(size=(9000, 3)), jnp.float32)
m = jax.make_mesh((2,), ("x",))
sh = NamedSharding(m, P("x"))
out = {}
for bvh in (True, False):
    f_ = jax.jit(jax.shard_map(lambda o, d: occluded(s, o, d, max_distance=2.0, bvh=bvh), mesh=m,
                               in_specs=(P("x"), P("x")), out_specs=P("x")))
    out[str(bvh)] = np.asarray(f_(jax.device_put(o, sh), jax.device_put(d, sh)))
    out["ref" + str(bvh)] = np.asarray(occluded(s, o, d, max_distance=2.0, bvh=bvh))
np.savez(sys.argv[1], **out)
"""


def test_occluded_under_shard_map(tmp_path):
    # rays sharded over two devices with shard_map (its default check of varying manual axes):
    # the BVH's lane loop (refills and drain included), its fences and its sort, and the flat
    # loop's carry, type-check and give the unsharded answers
    import os
    import subprocess
    import sys

    script = tmp_path / "worker.py"
    script.write_text(SHARD_WORKER)
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    out = tmp_path / "out.npz"
    proc = subprocess.run([sys.executable, str(script), str(out)], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got = np.load(out)
    for bvh in ("True", "False"):
        np.testing.assert_array_equal(got[bvh], got["ref" + bvh])
    assert 0.05 < float(np.mean(got["refTrue"])) < 0.95


def test_sorting_network_sorts_every_input():
    # closest hit orders its children hit with _network: by the 0-1 principle a comparator
    # network sorts every input iff it sorts every 0/1 input; checked against sorted() for each
    # width up to the BVH's 8 (a wrong network would only cost speed, never a wrong hit)
    import itertools

    from jaxfx.scene.bvh import _network

    for n in range(1, 9):
        net = _network(n)
        assert all(0 <= a < b < n for a, b in net)
        for bits in itertools.product((0, 1), repeat=n):
            v = list(bits)
            for a, b in net:
                if v[b] < v[a]:
                    v[a], v[b] = v[b], v[a]
            assert v == sorted(bits), (n, bits)
    assert len(_network(8)) == 19  # Batcher's odd-even merge sort of 8 keys
