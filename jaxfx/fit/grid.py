"""The exhaustive baseline: ``grid_search`` over every combination of ``default_grid`` axes,
vmapped over parameter sets (XeGTAO's way of tuning its defaults; docs/design.md#fitting)."""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxfx.fit import space as sp
from jaxfx.fit._common import check_scenes
from jaxfx.fit.core import FitScene, Problem, RenderSpec

__all__ = ["GridResult", "default_grid", "grid_search"]


@dataclasses.dataclass
class GridResult:
    """The exhaustive baseline: ``params`` (best, reach units), ``loss`` (its RMSE, hard),
    ``axes`` ``{path: values}``, ``combos`` (k, n) values and ``losses`` (k,) RMSE of each,
    ``evaluations`` (k), ``wall_time`` (s, compile included), ``compile_time`` (s: the first
    batch, compile included, before the timed sweep; 0-ish when the program was built already)."""

    params: dict[str, Any]
    loss: float
    axes: dict[str, list[float]]
    combos: np.ndarray
    losses: np.ndarray
    evaluations: int
    wall_time: float
    compile_time: float


def default_grid(space: sp.Space, start: dict[str, Any], *, points: int = 4) -> dict[str, list[float]]:
    """Grid axes around ``start`` for the non-search fields of ``space``.

    Args:
      space: the fitted fields. start: the params dict. points: values per field.

    Returns:
      ``{path: values}``: log fields over ``start x 2^[-1.5, 1]``, bounded fields over their
      interior, ``below`` fields as fractions ``0.1 .. 0.9`` of their upper field.

    Raises:
      KeyError: a field of ``space`` missing from ``start``.
    """
    vals = sp.values_of(space, start)
    axes = {}
    for f in space.fields:
        if f.search:
            continue
        if f.kind == "log":
            axes[f.path] = list(vals[f.path] * 2.0 ** np.linspace(-1.5, 1.0, points))
        elif f.kind == "sigmoid":
            axes[f.path] = list(np.linspace(f.lo, f.hi, points + 2)[1:-1])
        else:
            axes[f.path] = list(np.linspace(0.1, 0.9, points))
    return axes


def grid_search(
    scenes: Sequence[FitScene],
    *,
    spec: RenderSpec,
    space: sp.Space,
    base: dict[str, Any],
    axes: dict[str, Sequence[float]] | None = None,
    points: int = 4,
) -> GridResult:
    """Exhaustive search over every combination of ``axes`` (hard estimator), vmapped over
    parameter sets in chunks of 16 (one compiled program); fields not in ``axes`` keep ``base``'s values.

    Args:
      scenes: the scenes scored (as the gradient fit's). spec, space, base: the problem.
      axes: ``{path: values}`` (``below`` fields as fractions of their upper field); default
        :func:`default_grid` with ``points``.

    Returns:
      A :class:`GridResult`.

    Raises:
      ValueError: a path of ``axes`` not in ``space``.
    """
    scenes = check_scenes("grid_search", scenes, "scenes")
    axes = default_grid(space, base, points=points) if axes is None else {k: list(v) for k, v in axes.items()}
    unknown = sorted(set(axes) - set(space.names))
    if unknown:
        raise ValueError(f"grid_search: axes {unknown} are not fields of the space {list(space.names)}")
    t0 = time.perf_counter()
    start_vals = sp.values_of(space, base)
    keys = list(axes)
    combos, ys = [], []
    kinds = {f.path: f for f in space.fields}
    for combo in itertools.product(*(axes[k] for k in keys)):
        vals = dict(start_vals)
        for k, v in zip(keys, combo, strict=True):
            vals[k] = v
        absolute = dict(vals)
        for k in keys:
            f = kinds[k]
            if f.kind == "below":
                absolute[k] = vals[k] * absolute[f.other]
        combos.append([absolute[k] for k in keys])
        ys.append(space.encode(absolute))
    prob = Problem(spec, space, [s.frame for s in scenes], base)
    args = prob.args(ys[0], np.ones(len(space), bool), 0.0)
    t1 = time.perf_counter()
    prob.losses(np.stack(ys[:1]), args)  # the batch program's compile (+ one batch run)
    compile_time = time.perf_counter() - t1
    losses = prob.losses(np.stack(ys), args)
    rmse = np.sqrt(np.maximum(losses, 0.0))
    j = int(np.argmin(rmse))
    return GridResult(
        params=prob.params_of(ys[j]),
        loss=float(rmse[j]),
        axes={k: [float(v) for v in axes[k]] for k in keys},
        combos=np.asarray(combos),
        losses=rmse,
        evaluations=len(ys),
        wall_time=time.perf_counter() - t0,
        compile_time=compile_time,
    )
