"""Benchmark section: the jaxfx.scene ray tracer, primary and AO rays per second.

Rows: the G-buffer (one primary ray per pixel) and ground-truth AO of every built-in scene,
and AO against primitive count (spheres, boxes, mesh triangles over a floor) to show how time
grows. Throughput is in Mray/s; AO counts the rays of hit pixels (sky pixels are traced too
but not counted).

The Embree section (``--embree``, also in ``cases``): occlusion rays on the same triangles and
the same ray set for jaxfx (:func:`jaxfx.scene.occluded`, BVH and, where it finishes, the flat
loop) and Embree 4 through ``embreex`` (the peer, reference row), over bumpy sphere meshes of
about 1k / 10k / 100k / 1M triangles (:func:`jaxfx.scene.sphere_mesh`); rays per second wall and
per CPU-second, the same run; plus BVH build time and memory. Rays: origins on the surface
(random triangles, random barycentrics, pushed 1e-4 along the outward normal), directions
cosine distributed about the normal, unbounded, as AO rays are.

Alone: ``LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4 python scripts/bench_scene.py``
``[--quick] [--embree] [--baseline DIR]``

``--baseline DIR`` (with ``--embree``): DIR holds an earlier jaxfx (``git archive REV jaxfx | tar -x -C
DIR``); each size then also times that version's ``occluded`` on the same triangles and rays, in a
subprocess of the same run (the "before" row of a faster rewrite).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchlib import Case  # noqa: E402

from jaxfx.scene import (  # noqa: E402
    BUILTIN_SCENES,
    ambient_occlusion,
    box,
    gbuffer,
    load_scene,
    make_scene,
    mesh,
    occluded,
    plane,
    sphere,
    sphere_mesh,
)
from jaxfx.scene.bvh import tables_nbytes  # noqa: E402

KEY = jax.random.key(0)


def _many(kind: str, n: int, size: int):
    """A floor and ``n`` primitives of ``kind`` (random, non-overlapping enough) seen from above."""
    rng = np.random.default_rng(n)
    prims = [plane([0, 0, 0], [0, 0, 1])]
    if kind == "triangles":
        # one mesh of n triangles: a bumpy height field patch
        k = max(1, int(np.sqrt(n / 2)))
        g = np.linspace(-2, 2, k + 1)
        x, y = np.meshgrid(g, g)
        z = 0.3 + 0.2 * rng.random(x.shape)
        verts = np.stack([x, y, z], -1).reshape(-1, 3)
        faces = []
        for i in range(k):
            for j in range(k):
                a = i * (k + 1) + j
                faces += [[a, a + 1, a + k + 2], [a, a + k + 2, a + k + 1]]
        prims.append(mesh(verts, faces))
    for _ in range(n if kind != "triangles" else 0):
        c = rng.uniform([-2.5, -2.5, 0.2], [2.5, 2.5, 1.2])
        prims.append(sphere(c, 0.25) if kind == "spheres" else box(c - 0.2, c + 0.2))
    cam = {"eye": [0.0, -5.0, 4.0], "target": [0.0, 0.0, 0.3], "fov_y_deg": 50, "width": size, "height": size}
    return make_scene(cam, prims)


def _ao_cases(group: str, name: str, scene, samples: int, note: str = "") -> list[Case]:
    gb = jax.block_until_ready(gbuffer(scene))
    rays = int(np.asarray(gb.mask).sum()) * samples
    f = jax.jit(lambda k, s, g: ambient_occlusion(k, s, g, samples=samples)[0])
    return [Case(group, name, lambda: f(KEY, scene, gb), work=rays / 1e6, unit="Mray", note=note)]


# cube-sphere resolutions: 12 n^2 triangles = 972, 2,028, 4,800, 10,092, 101,568, 1,002,252
EMBREE_RESOLUTIONS = (9, 13, 20, 29, 92, 289)


def ray_set(verts: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` AO-like rays off the mesh surface: (n, 3) float32 origins and unit directions."""
    rng = np.random.default_rng(seed)
    tri = rng.integers(0, len(faces), n)
    a, b, c = (verts[faces[tri, k]] for k in range(3))
    u, v = rng.random((2, n, 1))
    flip = (u + v) > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    p = a + u * (b - a) + v * (c - a)
    nrm = np.cross(b - a, c - a)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    t1 = np.cross(nrm, np.where(np.abs(nrm[:, :1]) > 0.9, [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]))
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(nrm, t1)
    r1, r2 = rng.random((2, n, 1))
    d = np.sqrt(r1) * np.cos(2 * np.pi * r2) * t1 + np.sqrt(r1) * np.sin(2 * np.pi * r2) * t2 + np.sqrt(1 - r1) * nrm
    return (p + 1e-4 * nrm).astype(np.float32), (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


_BASELINE = """
import json, statistics, sys, time
import jax, numpy as np
import jaxfx
from jaxfx.scene import make_scene, mesh, occluded
z = np.load(sys.argv[1])
cam = {"eye": [0, -4, 0], "target": [0, 0, 0], "fov_y_deg": 45, "width": 8, "height": 8}
scene = make_scene(cam, [mesh(z["verts"], z["faces"])])
o, d = z["o"], z["d"]
f = jax.jit(lambda s, o, d: occluded(s, o, d, bvh=True))
t0 = time.perf_counter()
occ = np.asarray(f(scene, o, d))
first = time.perf_counter() - t0
wall, cpu = [], []
for _ in range(3):
    t0, c0 = time.perf_counter(), time.process_time()
    jax.block_until_ready(f(scene, o, d))
    wall.append(time.perf_counter() - t0)
    cpu.append(time.process_time() - c0)
print(json.dumps({"file": jaxfx.__file__, "first": first, "wall": statistics.median(wall),
                  "cpu": statistics.median(cpu), "occluded": float(occ.mean())}))
"""


def baseline_row(src: str, verts: np.ndarray, faces: np.ndarray, o: np.ndarray, d: np.ndarray) -> dict:
    """Time ``occluded(bvh=True)`` of the jaxfx checkout at ``src`` (an earlier version, e.g.
    ``git archive 8f58cef jaxfx | tar -x -C DIR``) on the same triangles and rays, in a
    subprocess (the same run, one size at a time between the current rows)."""
    import json
    import os
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "rays.npz")
        np.savez(path, verts=verts, faces=faces, o=o, d=d)
        env = {**os.environ, "PYTHONPATH": str(Path(src).resolve())}
        cmd = [sys.executable, "-c", _BASELINE, path]
        out = subprocess.run(cmd, env=env, cwd=tmp, capture_output=True, text=True, check=True)
    row = json.loads(out.stdout.strip().splitlines()[-1])
    if not row["file"].startswith(str(Path(src).resolve())):
        raise RuntimeError(f"baseline imported jaxfx from {row['file']}, not from {src}")
    return row


def embree_cases(quick: bool, baseline: str | None = None) -> Iterator[Case]:
    """jaxfx occlusion rays against Embree on the same triangles and rays (see the docstring).

    With ``baseline`` (a directory holding an earlier jaxfx), each size first times that
    version's ``occluded`` in a subprocess; its row is printed when the size's cases are made."""
    import time

    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError:  # the bench extra is not installed: jaxfx rows only
        rtcore_scene = None
    out: list[Case] = []
    n_rays = 16384 if quick else 65536
    resolutions = EMBREE_RESOLUTIONS[:5] if quick else EMBREE_RESOLUTIONS
    for res in resolutions:
        verts, faces = sphere_mesh(res, amplitude=0.08)
        cam = {"eye": [0, -4, 0], "target": [0, 0, 0], "fov_y_deg": 45, "width": 8, "height": 8}
        t0 = time.perf_counter()
        scene = make_scene(cam, [mesh(verts, faces)])
        build_s = time.perf_counter() - t0
        o, d = ray_set(verts, faces, n_rays)
        group = f"scene occlusion {len(faces)} tris {n_rays} rays"
        held = scene.bvh.nbytes  # the tree, its packed rows and the geometry they were packed for
        note = (
            f"scene+BVH build {build_s:.1f}s, BVH {held / 2**20:.1f} MiB (of it packed rows "
            f"{tables_nbytes(scene.bvh) / 2**20:.1f} MiB), {scene.bvh.num_nodes} rows"
        )
        if baseline is not None:
            b = baseline_row(baseline, verts, faces, o, d)
            print(
                f"{group:45s} {'jaxfx before (baseline)':28s} first {b['first']:5.2f}s "
                f"median {b['wall'] * 1e3:7.1f} ms "
                f"{n_rays / 1e6 / b['wall']:7.3f} Mray/s wall {n_rays / 1e6 / b['cpu']:7.3f} Mray/cpu-s  "
                f"occluded {100 * b['occluded']:.2f}%",
                flush=True,
            )
        f = jax.jit(lambda s, o, d: occluded(s, o, d, bvh=True))
        ours = float(np.mean(np.asarray(f(scene, o, d))))
        out.append(Case(group, "jaxfx.scene.occluded bvh", lambda f=f, s=scene, o=o, d=d: f(s, o, d), work=n_rays / 1e6,
                        unit="Mray", note=f"occluded {100 * ours:.2f}%, {note}"))  # fmt: skip
        if len(faces) <= 12000:
            g = jax.jit(lambda s, o, d: occluded(s, o, d, bvh=False))
            out.append(Case(group, "jaxfx.scene.occluded flat", lambda g=g, s=scene, o=o, d=d: g(s, o, d),
                            work=n_rays / 1e6, unit="Mray"))  # fmt: skip
        if rtcore_scene is not None:
            es = rtcore_scene.EmbreeScene()
            TriangleMesh(es, verts[faces].astype(np.float32))
            es.run(o[:1], d[:1], query="OCCLUDED")  # Embree builds its BVH on the first query
            out.append(Case(group, "embree4 (embreex) occluded", lambda es=es, o=o, d=d: es.run(o, d, query="OCCLUDED"),
                            reference=True, work=n_rays / 1e6, unit="Mray"))  # fmt: skip
        yield from out
        out = []


def check_embree_agrees(quick: bool = True) -> float:
    """Fraction of rays where jaxfx and Embree disagree on occlusion (rays grazing an edge may)."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    verts, faces = sphere_mesh(29, amplitude=0.08)
    cam = {"eye": [0, -4, 0], "target": [0, 0, 0], "fov_y_deg": 45, "width": 8, "height": 8}
    scene = make_scene(cam, [mesh(verts, faces)])
    o, d = ray_set(verts, faces, 8192)
    es = rtcore_scene.EmbreeScene()
    TriangleMesh(es, verts[faces].astype(np.float32))
    ours = np.asarray(occluded(scene, o, d, bvh=True))
    theirs = es.run(o, d, query="OCCLUDED") != -1
    return float(np.mean(ours != theirs)), float(np.mean(ours))


def cases(quick: bool) -> list[Case]:
    samples = 16 if quick else 64
    out: list[Case] = []
    for name in BUILTIN_SCENES:
        s = load_scene(name)
        h, w = s.shape
        g = jax.jit(gbuffer)
        out.append(
            Case(
                f"scene primary {name} {w}x{h}",
                "jaxfx.scene.gbuffer",
                lambda g=g, s=s: g(s),
                work=h * w / 1e6,
                unit="Mray",
                note=f"{s.num_primitives} primitives",
            )
        )
        out += _ao_cases(
            f"scene AO {name} {w}x{h} {samples}spp",
            "jaxfx.scene.ambient_occlusion",
            s,
            samples,
            note=f"{s.num_primitives} primitives",
        )
    size = 128 if quick else 256
    counts = {
        "spheres": (1, 8, 32) if quick else (1, 4, 16, 64),
        "boxes": (1, 8, 32) if quick else (1, 4, 16, 64),
        "triangles": (2, 32, 128) if quick else (2, 32, 128, 512),
    }
    for kind, ns in counts.items():
        for n in ns:
            out += _ao_cases(
                f"scene AO scaling {kind} {size}x{size} {samples}spp",
                f"floor + {n} {kind}",
                _many(kind, n, size),
                samples,
            )
    return out + list(embree_cases(quick))


if __name__ == "__main__":
    import statistics
    import time

    from benchlib import block, time_call

    quick = "--quick" in sys.argv
    baseline = sys.argv[sys.argv.index("--baseline") + 1] if "--baseline" in sys.argv else None
    if "--embree" in sys.argv:
        disagree, frac = check_embree_agrees()
        print(f"jaxfx vs embree occlusion: {100 * frac:.1f}% of rays occluded, disagreement {100 * disagree:.3f}%")
    todo = embree_cases(quick, baseline) if "--embree" in sys.argv else cases(quick)
    for case in todo:  # a generator: the Embree section times each size's rows as they are made
        first, med = time_call(case.fn, repeats=3)
        cpu = []  # process CPU seconds (all threads): a load-independent measure of the work
        for _ in range(3):
            t0 = time.process_time()
            block(case.fn())
            cpu.append(time.process_time() - t0)
        cpu_s = statistics.median(cpu)
        rate = (
            f"{case.work / med:7.3f} {case.unit}/s wall {case.work / cpu_s:7.3f} {case.unit}/cpu-s" if case.work else ""
        )
        print(
            f"{case.group:45s} {case.name:28s} first {first:5.2f}s median {med * 1e3:7.1f} ms {rate}  {case.note}",
            flush=True,
        )
