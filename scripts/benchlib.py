"""Timing helpers shared by the benchmark sections (scripts/bench_*.py).

Each section module defines ``cases(quick: bool) -> list[Case]``; ``scripts/bench.py``
collects them, times every case in one process and prints one table with ratios to the
section's reference peer. Times are medians of repeats after a warm-up (compile) call;
compile time is reported apart.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable
from typing import Any

import jax


@dataclasses.dataclass
class Case:
    """One timed row: ``fn()`` is called repeatedly; ``group`` rows share a reference.

    ``reference=True`` marks the row the group's ratios are taken against (e.g. cv2).
    ``work`` (optional) is a count of units per call (pixels, rays, samples) for a
    throughput column, with ``unit`` its name (e.g. "Mpix", "Mray").
    """

    group: str
    name: str
    fn: Callable[[], Any]
    reference: bool = False
    work: float | None = None
    unit: str = ""
    note: str = ""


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
