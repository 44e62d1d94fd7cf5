"""The Pareto front of the report: configurations no other one beats in both cost and error."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["pareto_mask"]


def pareto_mask(cost: Sequence[float], error: Sequence[float]) -> list[bool]:
    """Which points are Pareto-optimal when both ``cost`` and ``error`` are minimised.

    A point is on the front when no other point is at most as costly and at most as wrong
    and strictly better in one of them. Ties (equal cost and error) are all on the front.
    Non-finite points are never on it.

    Args:
      cost: (N,) e.g. ms per frame.
      error: (N,) e.g. RMSE.

    Returns:
      list[bool]: (N,) True on the front.

    Raises:
      ValueError: the two have different lengths.
    """
    c = np.asarray(cost, np.float64)
    e = np.asarray(error, np.float64)
    if c.shape != e.shape or c.ndim != 1:
        raise ValueError(f"pareto_mask: cost and error must be (N,) of one length, got {c.shape} and {e.shape}")
    ok = np.isfinite(c) & np.isfinite(e)
    order = np.lexsort((e, c))  # by cost, then error
    front = np.zeros(c.shape, bool)
    best = math.inf
    i = 0
    while i < len(order):
        j = i + 1  # a run of equal cost (a NaN cost is a run of its own)
        while j < len(order) and c[order[j]] == c[order[i]]:
            j += 1
        run = [k for k in order[i:j] if ok[k]]
        if run:
            low = min(e[k] for k in run)
            if low < best:
                for k in run:
                    front[k] = e[k] == low
                best = low
        i = j
    return front.tolist()
