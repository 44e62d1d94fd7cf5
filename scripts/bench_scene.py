"""Benchmark section: the jaxfx.scene ray tracer, primary and AO rays per second.

Rows: the G-buffer (one primary ray per pixel) and ground-truth AO of every built-in scene,
and AO against primitive count (spheres, boxes, mesh triangles over a floor) to show how time
grows. Throughput is in Mray/s; AO counts the rays of hit pixels (sky pixels are traced too
but not counted). No peer renderer (an Embree-based one) is installed here, so these rows
have no reference.

Alone: ``LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4 python scripts/bench_scene.py [--quick]``
"""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchlib import Case  # noqa: E402

from jaxfx.scene import BUILTIN_SCENES, ambient_occlusion, box, gbuffer, load_scene, make_scene, mesh, plane, sphere  # noqa: E402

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
    return out


if __name__ == "__main__":
    import statistics
    import time

    from benchlib import block, time_call

    quick = "--quick" in sys.argv
    for case in cases(quick):
        first, med = time_call(case.fn, repeats=3)
        cpu = []  # process CPU seconds (all threads): a load-independent measure of the work
        for _ in range(3):
            t0 = time.process_time()
            block(case.fn())
            cpu.append(time.process_time() - t0)
        cpu_s = statistics.median(cpu)
        rate = (
            f"{case.work / med:7.1f} {case.unit}/s wall {case.work / cpu_s:7.1f} {case.unit}/cpu-s" if case.work else ""
        )
        print(
            f"{case.group:45s} {case.name:28s} first {first:5.2f}s median {med * 1e3:7.1f} ms {rate}  {case.note}",
            flush=True,
        )
