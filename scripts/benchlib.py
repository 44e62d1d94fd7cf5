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
