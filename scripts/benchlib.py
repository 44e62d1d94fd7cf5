"""Timing helpers shared by the benchmark sections (scripts/bench_*.py).

Each section module defines ``cases(quick: bool) -> list[Case]``; ``scripts/bench.py``
collects them, times every case in one process and prints one table with ratios to the
section's reference peer. Times are medians of repeats after a warm-up (compile) call;
compile time is reported apart.

:func:`machine_info` / :func:`machine_line` (the package's :mod:`jaxfx.report.machine`, so
bench and report describe machines alike) give the machine every run prints and writes beside
its rows (CPU model, cores, vector extensions, jax/jaxlib versions, allocator, XLA flags), and
:func:`copy_bandwidth` measures the memory bandwidth that ``Case.bytes`` rows are bounded by
(docs/performance.md#bounds).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import io
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxfx.io import atomic_write
from jaxfx.report import machine_info, machine_line
from jaxfx.xla import COMPUTE_OPTIONS

__all__ = [
    "Case",
    "block",
    "copy_bandwidth",
    "machine_info",
    "machine_line",
    "pass_shares",
    "pipeline_cases",
    "time_call",
    "time_interleaved",
    "write_between_markers",
]


@dataclasses.dataclass
class Case:
    """One timed row: ``fn()`` is called repeatedly; ``group`` rows share a reference.

    ``reference=True`` marks the row the group's ratios are taken against (e.g. cv2).
    ``work`` (optional) is a count of units per call (pixels, rays, samples) for a
    throughput column, with ``unit`` its name (e.g. "Mpix", "Mray"). ``bytes`` (optional) is
    the least memory traffic one call must move (every input read once, the output written
    once): with the measured copy bandwidth it gives the row's memory-bandwidth bound.
    """

    group: str
    name: str
    fn: Callable[[], Any]
    reference: bool = False
    work: float | None = None
    unit: str = ""
    note: str = ""
    bytes: float | None = None


@functools.cache
def baseline(rev: str):
    """jaxfx as of commit ``rev``, imported as the package ``jaxfx_<rev>`` (its own imports
    renamed), or None where the tree cannot be exported (no git checkout). The benchmark
    sections time it beside today's jaxfx in one run (their ``before (<rev>)`` rows)."""
    root = Path(__file__).resolve().parent.parent
    name = f"jaxfx_{rev}"
    try:
        tar = subprocess.run(["git", "-C", str(root), "archive", rev, "jaxfx"], capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    dest = Path(tempfile.mkdtemp(prefix="jaxfx-baseline-"))
    with tarfile.open(fileobj=io.BytesIO(tar)) as tf:
        tf.extractall(dest, filter="data")
    (dest / "jaxfx").rename(dest / name)
    for f in (dest / name).rglob("*.py"):
        text = f.read_text()
        text = re.sub(r"\bjaxfx\b(?=[.:])", name, text)
        text = re.sub(r"from jaxfx import", f"from {name} import", text)
        text = re.sub(r"^import jaxfx$", f"import {name}", text, flags=re.M)
        f.write_text(text)
    sys.path.insert(0, str(dest))
    return importlib.import_module(name)


def block(x: Any) -> Any:
    """Wait for every array in ``x`` (JAX dispatch is asynchronous)."""
    return jax.block_until_ready(x)


def time_call(fn: Callable[[], Any], *, repeats: int = 7, min_time: float = 0.2) -> tuple[float, float]:
    """Return ``(first_call_s, median_s)``: the first call (compile + run) and the median
    of at least ``repeats`` later calls (more while their total is below ``min_time``)."""
    t0 = time.perf_counter()
    block(fn())
    first = time.perf_counter() - t0
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < repeats or (time.perf_counter() - start < min_time and len(times) < 200):
        t0 = time.perf_counter()
        block(fn())
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times)


def time_interleaved(
    fns: list[Callable[[], Any]], *, rounds: int = 7, per_round: int = 3, min_time: float = 0.3
) -> list[tuple[float, float] | BaseException]:
    """For every ``fn``: ``(first_call_s, median_s)``, or the exception its warm-up raised.

    One warm-up (compile) call each, then ``rounds`` rounds (more while all rounds together
    took under ``min_time``, up to 50) in which every fn runs ``per_round`` timed
    calls in turn. Interleaving puts a group's rows through the same slow and fast phases of
    a shared machine, so their ratios hold even when one phase is 1.5x slower than the next
    (a median of consecutive calls of one row can land entirely inside such a phase).
    """
    firsts: list[float | BaseException] = []
    for fn in fns:
        t0 = time.perf_counter()
        try:
            block(fn())
        except Exception as exc:  # a peer failing must not hide the other rows
            firsts.append(exc)
            continue
        firsts.append(time.perf_counter() - t0)
    live = [i for i, f in enumerate(firsts) if not isinstance(f, BaseException)]
    times: dict[int, list[float]] = {i: [] for i in live}
    done = 0
    start = time.perf_counter()
    while live and (done < rounds or (time.perf_counter() - start < min_time and done < 50)):
        for i in live:
            for _ in range(per_round):
                t0 = time.perf_counter()
                block(fns[i]())
                times[i].append(time.perf_counter() - t0)
        done += 1
    return [f if isinstance(f, BaseException) else (f, statistics.median(times[i])) for i, f in enumerate(firsts)]


def copy_bandwidth(nbytes: int = 64 << 20, *, repeats: int = 7) -> float:
    """Measured memory bandwidth in bytes/s: ``numpy.copyto`` of ``nbytes`` (default 64 MiB,
    far above the caches), counted as ``2 * nbytes`` moved (one read, one write); the fastest
    of ``repeats`` copies after one warm-up copy (a bound is what the machine can reach, and a
    shared machine's slow phases only ever lower it)."""
    src = np.ones(nbytes // 4, np.float32)
    dst = np.empty_like(src)
    np.copyto(dst, src)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        np.copyto(dst, src)
        times.append(time.perf_counter() - t0)
    return 2.0 * src.nbytes / min(times)


SSAO_BASELINE = "2aac47e"
"""The ssao and pipeline sections' ``before`` rows: jaxfx before the SSAO samples shared their
index buffers and gathers and the frame's passes lost their slow fusions (docs/ssao.md,
docs/performance.md#the-whole-frame), timed beside today's in one run. Until 2026-12-24 13:00
these rows ran 5dd3fc5, before the SSAO sample index got a buffer of its own."""


def textured_frame(pkg: Any, w: int, h: int) -> tuple[Any, Any, Any, Any]:
    """``(pipeline module, scene, frame, materials)`` of the built-in ``textured`` scene at
    ``w x h`` through ``pkg`` (a :func:`baseline` package, or None / jaxfx itself), for the
    whole-frame rows of the ``pipeline`` section and of ``bench_texture``."""
    name = "jaxfx" if pkg is None else pkg.__name__
    pipeline = importlib.import_module(f"{name}.pipeline")
    camera_from_dict = importlib.import_module(f"{name}.camera").camera_from_dict
    sc = importlib.import_module(f"{name}.scene")
    d = sc.scene_to_dict(sc.builtin_scene("textured"))
    d["camera"]["width"], d["camera"]["height"] = w, h
    scene = sc.scene_from_dict({**d, "camera": camera_from_dict(d["camera"])})
    frame = pipeline.frame_from_gbuffer(sc.gbuffer(scene), scene.camera)
    return pipeline, scene, frame, pipeline.materials_from_scene(scene)


def frame_jit(fn: Callable) -> Callable:
    """``jax.jit(fn)`` with :data:`jaxfx.xla.COMPUTE_OPTIONS`, as ``render_batch`` compiles its
    programs: the whole-frame rows (also of the baseline packages: the same options either
    side, so a ``before`` ratio is the code's)."""
    return jax.jit(fn, compiler_options=COMPUTE_OPTIONS)


def full_and_pruned(pipeline: Any, scene: Any) -> tuple[Any, Any]:
    """The whole-frame configurations timed: full (texture + decals + gtao + bilateral, colour
    out) and pruned (gtao + bilateral, AO out only)."""
    full = pipeline.config_from_scene(scene, outputs=("color",), estimator="gtao", denoise="bilateral")
    return full, pipeline.PipelineConfig(estimator="gtao", denoise="bilateral", outputs=("ao",))


PASS_STEPS = (
    ("composite only", dict(estimator=None, texture=False, decals=False)),
    ("+ texture", dict(estimator=None, decals=False)),
    ("+ decals", dict(estimator=None)),
    ("+ gtao", dict(denoise="none")),
    ("+ bilateral denoise (= full)", dict()),
)
"""The passes added one at a time to the full configuration (``full.replace(**change)``): the
successive differences are each pass's share of the full frame."""


def pipeline_cases(quick: bool) -> list[Case]:
    """The ``pipeline`` section: whole frames of :mod:`jaxfx.pipeline` on the ``textured``
    scene at 960x540 (``quick``: 480x270).

    Groups: frames per second at batch 1 and 16 (``quick``: 4) for the full configuration
    (texture + SDF decals + gtao + bilateral denoise + composite, colour out) and a pruned one
    (gtao + bilateral, AO out only); and the passes added one at a time (composite alone,
    + texture, + decals, + gtao, + bilateral denoise = full), whose successive differences
    are each pass's share of the full frame (``bench.py`` writes the shares into the notes).
    The two frame groups hold a ``batch 1 before (<rev>)`` row: the same frame through jaxfx at
    :data:`SSAO_BASELINE` (skipped outside a git checkout).
    Raises ImportError where this checkout has no pipeline.
    """
    h, w = (270, 480) if quick else (540, 960)
    n = 4 if quick else 16
    pipeline, scene, frame, materials = textured_frame(None, w, h)
    full, pruned = full_and_pruned(pipeline, scene)
    batch = pipeline.stack_frames([frame] * n)
    old = baseline(SSAO_BASELINE)
    if old is not None:
        o_pl, o_scene, o_frame, o_mat = textured_frame(old, w, h)
        o_cfgs = full_and_pruned(o_pl, o_scene)
    out: list[Case] = []
    px = 4.0 * h * w
    g_in = px * (1 + 3 + 1 + 2 + 1)  # depth, normal, mask, uv, prim_id (float32 / int32 each)
    for k, (tag, cfg, out_bytes) in enumerate(
        (("full", full, 3 * px), ("pruned (gtao + bilateral, AO only)", pruned, px))
    ):
        params = pipeline.default_params(cfg)
        # compiled as render_batch compiles its programs (jaxfx.xla's options: 512-bit vectors
        # on AVX-512), and once at XLA's default beside it
        f1 = frame_jit(lambda fr, pr, c=cfg: pipeline.render_frame(fr, c, pr, materials))
        f1_default = jax.jit(lambda fr, pr, c=cfg: pipeline.render_frame(fr, c, pr, materials))
        # called from Python, as a user does: the host loop runs the single-frame program per
        # frame at this size (inside a jit it would be the device loop, lax.map)
        fb = lambda fr, pr, c=cfg: pipeline.render_batch(fr, c, pr, materials)  # noqa: E731
        group = f"pipeline {tag} {w}x{h}"
        out.append(
            Case(group, "batch 1", lambda f=f1, p=params: f(frame, p), work=1, unit="frames", bytes=g_in + out_bytes)
        )
        if tag == "full":
            out.append(
                Case(
                    group,
                    "batch 1, XLA default",
                    lambda f=f1_default, p=params: f(frame, p),
                    work=1,
                    unit="frames",
                    bytes=g_in + out_bytes,
                )
            )
        if old is not None:
            o_f = frame_jit(lambda fr, pr, c=o_cfgs[k]: o_pl.render_frame(fr, c, pr, o_mat))
            out.append(
                Case(
                    group,
                    f"batch 1 before ({SSAO_BASELINE})",
                    lambda f=o_f, p=o_pl.default_params(o_cfgs[k]), fr=o_frame: f(fr, p),
                    work=1,
                    unit="frames",
                    bytes=g_in + out_bytes,
                )
            )
        out.append(
            Case(
                group,
                f"batch {n} (per call = {n} frames)",
                lambda f=fb, p=params: f(batch, p),
                work=n,
                unit="frames",
                bytes=n * (g_in + out_bytes),
            )
        )
    group = f"pipeline passes {w}x{h}"
    for name, change in PASS_STEPS:
        cfg = full.replace(**change)
        params = pipeline.default_params(cfg)
        f = frame_jit(lambda fr, pr, c=cfg: pipeline.render_frame(fr, c, pr, materials))
        out.append(Case(group, name, lambda f=f, p=params: f(frame, p), work=1, unit="frames"))
    return out


def pass_shares(rows: list[dict[str, Any]]) -> None:
    """Write each pass's share of the full frame into the notes of the ``pipeline passes``
    rows (successive differences of the cumulative configurations), in place."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if r["group"].startswith("pipeline passes"):
            groups.setdefault(r["group"], []).append(r)
    for rs in groups.values():
        total = rs[-1]["median_ms"]
        prev = 0.0
        for r in rs:
            delta = r["median_ms"] - prev
            r["note"] = f"pass {delta:+.2f} ms = {100 * delta / total:.0f} % of the full frame"
            prev = r["median_ms"]


def write_between_markers(doc: Path, start: str, end: str, body: str, *, title: str) -> None:
    """Replace the text between the ``start`` and ``end`` marker lines of ``doc`` with ``body``
    (atomically). A missing file is created as ``# title`` with the markers; a file without
    the markers gets them appended. The generated tables of docs/*.md live between such markers."""
    text = doc.read_text() if doc.exists() else f"# {title}\n\n{start}\n{end}\n"
    if start not in text or end not in text:
        text = text.rstrip("\n") + f"\n\n{start}\n{end}\n"
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    out = head + f"{start}\n{body}\n{end}" + tail
    atomic_write(doc, lambda f: f.write(out.encode()))
