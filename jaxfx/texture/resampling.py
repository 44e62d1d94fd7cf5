"""Separable resampling with static taps: :func:`resize` (docs/references.md#texture-sampling,
docs/performance.md#gathers-convolutions-and-resize).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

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


def _resize_axis(x: jax.Array, axis: int, n_out: int, filter: str, wrap: str) -> jax.Array:
    """Resample ``x`` along ``axis`` to ``n_out`` pixels with static taps and weights.

    When ``n_out / n_in = a / b`` with a small period ``a`` (2x up, 2x down, 3/2, ...),
    output phase ``p`` (outputs ``p, p + a, ...``) has constant weights and its taps are
    strided slices of the wrap-padded input; the phases are interleaved by a reshape.
    This avoids a gather across the axis, which is much slower
    (docs/performance.md#gathers-convolutions-and-resize).
    Other ratios gather whole rows/columns with static indices.
    """
    n_in = x.shape[axis]
    dtype = x.dtype
    first, weights = _axis_taps(n_in, n_out, filter)
    ntap = len(weights)
    g = math.gcd(n_in, n_out)
    a, b = n_out // g, n_in // g
    if a > 8:
        acc = None
        for t, wgt in enumerate(weights):
            i, _ = wrap_index(jnp.asarray(first + t, jnp.int32), n_in, wrap=wrap)
            shape = [1] * x.ndim
            shape[axis] = n_out
            term = jnp.take(x, i, axis=axis) * jnp.asarray(wgt.reshape(shape), dtype)
            acc = term if acc is None else acc + term
        return acc
    m = -(-n_out // a)  # outputs per phase (after padding n_out up to m * a)
    lo = max(0, -int(first.min()))
    need = [int(first[p]) + (m - 1) * b + ntap for p in range(a) if p < n_out]
    hi = max(0, max(need) - n_in)
    pad = [(0, 0)] * x.ndim
    pad[axis] = (lo, hi)
    xp = jnp.pad(x, pad, mode=_NUMPY_PAD[wrap])
    phases = []
    for p in range(a):
        start = int(first[p]) + lo if p < n_out else lo
        acc = None
        for t in range(ntap):
            wgt = float(weights[t][p]) if p < n_out else 0.0
            s = jax.lax.slice_in_dim(xp, start + t, start + t + (m - 1) * b + 1, stride=b, axis=axis)
            term = s * jnp.asarray(wgt, dtype)
            acc = term if acc is None else acc + term
        phases.append(acc)
    out = jnp.stack(phases, axis=axis + 1)
    out = out.reshape(x.shape[:axis] + (m * a,) + x.shape[axis + 1 :])
    return jax.lax.slice_in_dim(out, 0, n_out, axis=axis)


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
    # columns first: the interleave along W is the dearer one, do it on fewer rows when
    # upsampling (rows last: interleaving whole rows is a cheap copy)
    out_dtype = image.dtype
    image = image.astype(compute_dtype(out_dtype))
    if h2 >= image.shape[0]:
        out = _resize_axis(_resize_axis(image, 1, w2, filter, wrap), 0, h2, filter, wrap)
    else:
        out = _resize_axis(_resize_axis(image, 0, h2, filter, wrap), 1, w2, filter, wrap)
    return out.astype(out_dtype)
