"""Separable resampling with static taps: :func:`resize` (docs/references.md#texture-sampling,
docs/performance.md#gathers-convolutions-and-resize).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks
from jaxfx._numerics import compute_dtype
from jaxfx.texture._taps import bspline_weights, catmull_rom_weights
from jaxfx.texture.addressing import wrap_index
from jaxfx.texture.sampling import FILTERS

__all__ = ["resize"]

_NUMPY_PAD = {"repeat": "wrap", "mirror": "symmetric", "clamp": "edge"}


def _axis_taps(n_in: int, n_out: int, filter: str) -> tuple[np.ndarray, list[np.ndarray]]:
    """Static taps of a 1D resampling at the output pixel centres (index coordinate
    ``(k + 0.5) N / n - 0.5``): the first tap's input index (n_out,) and one weight
    array (n_out,) per tap, for ``filter``."""
    coord = (np.arange(n_out) + 0.5) * n_in / n_out - 0.5
    if filter == "nearest":
        return np.floor(coord + 0.5).astype(np.int64), [np.ones(n_out)]
    i0 = np.floor(coord).astype(np.int64)
    f = coord - i0
    if filter == "linear":
        return i0, [1.0 - f, f]
    wfn = bspline_weights if filter == "bspline" else catmull_rom_weights
    return i0 - 1, [np.asarray(wk) for wk in wfn(f)]


class _Plan(NamedTuple):
    """How a 1D resampling splits into output phases (:func:`_phase_plan`)."""

    pad: tuple[int, int]  # input texels added before and after (wrap-mode padding)
    phases: list[tuple[int, list[float]]]  # per phase: first padded tap index, weight per tap
    stride: int  # b: input texels between a phase's consecutive outputs
    length: int  # m = ceil(n_out / a): outputs per phase


def _phase_plan(n_in: int, n_out: int, filter: str) -> _Plan | None:
    """How a 1D resampling from ``n_in`` to ``n_out`` pixels splits into output phases. With
    ``n_out / n_in = a / b``, phase ``p`` holds outputs ``p, p + a, ...`` (``m = ceil(n_out /
    a)`` of them, zero weights past ``n_out``); its taps ``t`` are the strided slices ``start +
    t + b k`` of the padded input, with constant weights. ``None`` when the period ``a``
    exceeds 8 (no phase structure worth using)."""
    first, weights = _axis_taps(n_in, n_out, filter)
    ntap = len(weights)
    g = math.gcd(n_in, n_out)
    a, b = n_out // g, n_in // g
    if a > 8:
        return None
    m = -(-n_out // a)
    lo = max(0, -int(first.min()))
    hi = max(0, max(int(first[p]) + (m - 1) * b + ntap for p in range(min(a, n_out))) - n_in)
    phases = []
    for p in range(a):
        if p < n_out:
            phases.append((int(first[p]) + lo, [float(w[p]) for w in weights]))
        else:
            phases.append((lo, [0.0] * ntap))
    return _Plan((lo, hi), phases, b, m)


def _phases(xp: jax.Array, axis: int, plan: _Plan) -> list[jax.Array]:
    """The phases of ``plan`` from the padded input ``xp``, not yet interleaved: each a
    weighted sum of strided slices along ``axis`` (no gather across the axis, which is much
    slower: docs/performance.md#gathers-convolutions-and-resize)."""
    span = (plan.length - 1) * plan.stride + 1
    out = []
    for start, weights in plan.phases:
        acc = None
        for t, wgt in enumerate(weights):
            s = jax.lax.slice_in_dim(xp, start + t, start + t + span, stride=plan.stride, axis=axis)
            term = s * jnp.asarray(wgt, xp.dtype)
            acc = term if acc is None else acc + term
        out.append(acc)
    return out


def _pad(x: jax.Array, pads: dict[int, tuple[int, int]], wrap: str) -> jax.Array:
    width = [pads.get(axis, (0, 0)) for axis in range(x.ndim)]
    return jnp.pad(x, width, mode=_NUMPY_PAD[wrap])


def _gather_axis(x: jax.Array, axis: int, n_out: int, filter: str, wrap: str) -> jax.Array:
    """Resample ``x`` along ``axis`` by gathering whole rows/columns with static indices
    (ratios without a small period)."""
    first, weights = _axis_taps(x.shape[axis], n_out, filter)
    acc = None
    for t, wgt in enumerate(weights):
        i, _ = wrap_index(jnp.asarray(first + t, jnp.int32), x.shape[axis], wrap=wrap)
        shape = [1] * x.ndim
        shape[axis] = n_out
        term = jnp.take(x, i, axis=axis) * jnp.asarray(wgt.reshape(shape), x.dtype)
        acc = term if acc is None else acc + term
    return acc


def _interleave(phases: list[jax.Array], axis: int, n_out: int) -> jax.Array:
    """Phases (each ``m`` long along ``axis``) into one axis of ``n_out``: output ``k`` is
    phase ``k % a`` at ``k // a``."""
    out = jnp.stack(phases, axis=axis + 1)
    shape = phases[0].shape
    out = out.reshape(shape[:axis] + (shape[axis] * len(phases),) + shape[axis + 1 :])
    return jax.lax.slice_in_dim(out, 0, n_out, axis=axis)


def _resize_2d(image: jax.Array, h2: int, w2: int, filter: str, wrap: str) -> jax.Array:
    """Both axes resampled. When both ratios have a small period and the image has no channel
    axis, the input is padded once and every (row phase, column phase) pair is computed from it
    and all are interleaved in one step: one pass over the output, no intermediate image (2x up
    to 1080p, grey: 1.6-1.8x faster than one axis after the other; with 3 or 4 channels it
    measured 0.8-1.3x, so those keep the two passes; docs/performance.md#gathers-convolutions-and-resize)."""
    sizes = (h2, w2)
    plans = [_phase_plan(image.shape[axis], sizes[axis], filter) for axis in (0, 1)]
    if image.ndim == 2 and plans[0] is not None and plans[1] is not None:
        xp = _pad(image, {0: plans[0].pad, 1: plans[1].pad}, wrap)
        grid = jnp.stack([jnp.stack(_phases(r, 1, plans[1]), axis=2) for r in _phases(xp, 0, plans[0])], axis=1)
        s = grid.shape  # (m_r, a_r, m_c, a_c)
        return grid.reshape(s[0] * s[1], s[2] * s[3])[:h2, :w2]
    # one axis at a time (the other axis keeps its input size, so its plan holds); columns
    # first when upsampling: the interleave along W is the dearer one, done on fewer rows
    # (rows last: interleaving whole rows is a cheap copy)
    out = image
    for axis in (1, 0) if h2 >= image.shape[0] else (0, 1):
        plan = plans[axis]
        if plan is None:
            out = _gather_axis(out, axis, sizes[axis], filter, wrap)
        else:
            out = _interleave(_phases(_pad(out, {axis: plan.pad}, wrap), axis, plan), axis, sizes[axis])
    return out


def resize(image: jax.Array, shape: Sequence[int], *, filter: str = "linear", wrap: str = "clamp") -> jax.Array:
    """Resample ``image`` (H, W) or (H, W, C) to ``shape = (H2, W2)`` with ``filter``.

    Output pixel ``(i, j)`` is ``sample(image, uv)`` at its own centre
    ``uv = ((j + 0.5)/W2, (i + 0.5)/H2)`` (the docs/design.md#conventions convention, as
    ``jax.image.resize`` with ``antialias=False``), computed separably with static taps,
    which is much faster than a gather. No antialiasing: for large reductions build a
    :func:`mip_pyramid` instead. ``wrap`` is ``clamp`` by default (``border`` is not
    offered here: use :func:`sample` for that).

    Args:
      image: (H, W) or (H, W, C) floating image.
      shape: output ``(H2, W2)``, integers >= 1.
      filter: one of :data:`FILTERS`; wrap: ``clamp``, ``repeat`` or ``mirror``.
    Returns:
      (H2, W2) or (H2, W2, C) in the image's dtype (half precision computed in float32).
    Raises:
      ValueError, TypeError: a bad image, shape, filter or wrap.
    """
    fn = "resize"
    image = _checks.check_image(fn, image)
    try:
        dims = tuple(shape)
    except TypeError:
        raise TypeError(f"{fn}: shape must be (H, W), got {shape!r}") from None
    if len(dims) != 2:
        raise ValueError(f"{fn}: shape must be (H, W), got {dims!r}")
    h2 = _checks.check_size(fn, "shape[0]", dims[0])
    w2 = _checks.check_size(fn, "shape[1]", dims[1])
    _checks.check_choice(fn, "filter", filter, FILTERS)
    _checks.check_choice(fn, "wrap", wrap, ("repeat", "mirror", "clamp"))
    out_dtype = image.dtype
    out = _resize_2d(image.astype(compute_dtype(out_dtype)), h2, w2, filter, wrap)
    return out.astype(out_dtype)
