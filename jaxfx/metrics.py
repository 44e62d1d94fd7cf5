"""Error metrics: masked RMSE / MAE / PSNR, and the edge metrics of alpha-tested shapes
(docs/references.md#signed-distance-fields: IoU, mis-filled area fraction, edge displacement).

Conventions, stated once:

* ``pred`` and ``target`` have the same shape (any rank); the computation runs in
  ``pred``'s floating dtype (``target`` is cast to it).
* ``mask`` (optional) selects or weights the pixels: bool or float weights >= 0, of
  ``pred``'s shape or of a leading part of it (an (H, W) mask for (H, W, C) images
  weighs every channel of a pixel). An empty mask gives 0 error (and PSNR ``+inf``).
* Shape metrics take bool masks of equal shape (a rendered, alpha-tested shape against
  its high-resolution reference). Distances are in pixels of those masks times ``scale``
  (pass ``1/R`` for texels of a texture magnified R times).

A low leaf: it imports only :mod:`jaxfx.distance` (the exact distance transform of the edge
metrics) and the private numerics, so anything may use it. Half-precision inputs are computed
in float32 and the results returned in the input dtype.
Everything is jit- and vmap-compatible; RMSE/MAE/PSNR are differentiable with finite
gradients everywhere (double-``where`` at zero error).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxfx import _numerics, distance

__all__ = [
    "rmse",
    "mae",
    "psnr",
    "iou",
    "misfilled_fraction",
    "inner_boundary",
    "EdgeStats",
    "edge_displacement_map",
    "edge_displacement",
]


def _as_array(fn: str, name: str, x: Any) -> jax.Array:
    try:
        return jnp.asarray(x)
    except (TypeError, ValueError):
        raise TypeError(f"{fn}: {name} must be an array or array-like of numbers, got {type(x).__name__}") from None


def _prepare(fn: str, pred: Any, target: Any, mask: Any):
    """Inputs checked and in the compute dtype (float32 for half precision), and the output dtype."""
    pred, target = _as_array(fn, "pred", pred), _as_array(fn, "target", target)
    if not jnp.issubdtype(pred.dtype, jnp.floating):
        raise TypeError(f"{fn}: pred must have a floating dtype, got {pred.dtype}")
    if pred.shape != target.shape:
        raise ValueError(f"{fn}: target must have pred's shape {pred.shape}, got {target.shape}")
    out = pred.dtype
    ct = _numerics.compute_dtype(out)
    pred, target = pred.astype(ct), target.astype(ct)
    if mask is None:
        return pred, target, None, out
    mask = _as_array(fn, "mask", mask)
    if mask.shape != pred.shape[: mask.ndim]:
        raise ValueError(f"{fn}: mask must have shape {pred.shape} or a leading part of it, got {mask.shape}")
    if not (mask.dtype == jnp.bool_ or jnp.issubdtype(mask.dtype, jnp.floating)):
        raise TypeError(f"{fn}: mask must be bool or float weights, got {mask.dtype}")
    w = mask.astype(ct).reshape(mask.shape + (1,) * (pred.ndim - mask.ndim))
    return pred, target, jnp.broadcast_to(w, pred.shape), out


def _mean(x: jax.Array, w: jax.Array | None) -> jax.Array:
    if w is None:
        return jnp.mean(x) if x.size else jnp.zeros((), x.dtype)  # nothing compared: 0 error
    total = jnp.sum(w)
    ok = total > 0
    xw = jnp.where(w > 0, x * w, jnp.zeros_like(x))  # weight 0: left out, whatever x is (inf, NaN)
    return jnp.where(ok, jnp.sum(xw) / jnp.where(ok, total, jnp.ones_like(total)), jnp.zeros_like(total))


def _scaled_mse(pred: jax.Array, target: jax.Array, w: jax.Array | None) -> tuple[jax.Array, jax.Array]:
    """``(ms, m)`` with the mean square error ``ms m^2``: ``m`` the power of two at or below
    the largest ``|pred - target|`` where the weights are > 0 (1 where there is none or it is
    0), so that ``ms`` neither overflows (errors of 1e20 in float32) nor underflows (1e-25).
    ``m`` is a constant of the derivative: the scaled forms are homogeneous, so their gradients
    are the unscaled ones.

    Where ``m`` lies in ``[2^-40, 2^40]`` the plain squares are safe and ``ms`` is their mean
    over ``m^2`` (the same value: ``e / m`` is exact). A ``lax.cond`` picks that branch, whose
    reduction reads ``pred`` and ``target`` themselves: the squares of ``e / m`` with a traced
    ``m`` compiled to a loop that wrote them out before XLA's reduction, 10x the time of the
    plain sum at 1080p RGB."""
    e = pred - target
    a = jnp.abs(e) if w is None else jnp.where(w > 0, jnp.abs(e), jnp.zeros_like(e))
    m = _numerics.pow2_scale(jnp.max(a) if a.size else jnp.zeros((), e.dtype))

    def plain(p, t, w):
        d = p - t
        return _mean(d * d, w) / (m * m)

    def scaled(p, t, w):
        u = (p - t) / m
        return _mean(u * u, w)

    fast = (m >= 2.0**-40) & (m <= 2.0**40)
    return lax.cond(fast, plain, scaled, pred, target, w), m


def _check_positive_scalar(fn: str, name: str, value: Any) -> None:
    """Raise unless ``value`` is a real scalar that is finite and > 0 (when it is concrete)."""
    if isinstance(value, (str, bytes, bool)) or np.ndim(value) != 0:
        raise TypeError(f"{fn}: {name} must be a real scalar > 0, got {value!r}")
    try:
        c = _numerics.concrete(value, np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{fn}: {name} must be a real scalar > 0, got {value!r}") from None
    if c is not None and not (np.isfinite(c) and c > 0):
        raise ValueError(f"{fn}: {name} must be finite and > 0, got {value!r}")


def rmse(pred: jax.Array, target: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Root-mean-square error ``sqrt(sum w (pred - target)^2 / sum w)`` over ``mask``.

    Args:
      pred, target: arrays of one shape (any rank; e.g. (H, W) or (H, W, C)).
      mask: optional bool or float weights, ``pred``'s shape or a leading part of it.
    Returns:
      scalar in ``pred``'s dtype (0 for an empty mask); finite gradient at zero error.
    Raises:
      TypeError: a non-float ``pred``, a mask that is not bool or float, inputs that are
        not numbers.
      ValueError: ``target`` or ``mask`` of the wrong shape.
    """
    pred, target, w, out = _prepare("rmse", pred, target, mask)
    ms, m = _scaled_mse(pred, target, w)
    return (m * _numerics.safe_sqrt(ms)).astype(out)


def mae(pred: jax.Array, target: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Mean absolute error ``sum w |pred - target| / sum w`` over ``mask``.

    Args:
      pred, target, mask: as :func:`rmse`.
    Returns:
      scalar in ``pred``'s dtype (0 for an empty mask).
    Raises:
      TypeError, ValueError: as :func:`rmse`.
    """
    pred, target, w, out = _prepare("mae", pred, target, mask)
    return _mean(jnp.abs(pred - target), w).astype(out)


def psnr(pred: jax.Array, target: jax.Array, mask: jax.Array | None = None, *, data_range: Any = 1.0) -> jax.Array:
    """Peak signal-to-noise ratio ``10 log10(data_range^2 / MSE)`` in dB over ``mask``
    (MSE as in :func:`rmse`; ``data_range`` 1 for images in [0, 1], 255 for 8-bit).

    Args:
      pred, target, mask: as :func:`rmse`.
      data_range: the peak value, a real scalar, finite and > 0 (a traced value <= 0 gives
        NaN).
    Returns:
      scalar in ``pred``'s dtype, ``+inf`` where the MSE is 0 (with zero gradient there).
    Raises:
      TypeError: as :func:`rmse`, or a ``data_range`` that is not a real scalar.
      ValueError: as :func:`rmse`, or a concrete ``data_range`` that is not finite and > 0.
    """
    fn = "psnr"
    pred, target, w, out = _prepare(fn, pred, target, mask)
    _check_positive_scalar(fn, "data_range", data_range)
    ms, m = _scaled_mse(pred, target, w)  # the MSE over m^2
    r = jnp.asarray(data_range, pred.dtype)
    ok = ms > 0
    # 20 log10(r / m) - 10 log10(ms): no r^2 or e^2 to overflow (data_range or errors of 1e20 in float32)
    val = 20 * (jnp.log10(jnp.where(r > 0, r, jnp.ones_like(r))) - jnp.log10(m))
    val = val - 10 * jnp.log10(jnp.where(ok, ms, jnp.ones_like(ms)))
    val = jnp.where(r > 0, val, jnp.asarray(jnp.nan, pred.dtype))  # a traced data_range <= 0
    return jnp.where(ok, val, jnp.asarray(jnp.inf, pred.dtype)).astype(out)


def _check_masks(fn: str, pred: Any, ref: Any) -> tuple[jax.Array, jax.Array]:
    pred, ref = _as_array(fn, "pred", pred), _as_array(fn, "ref", ref)
    if pred.dtype != jnp.bool_ or ref.dtype != jnp.bool_:
        raise TypeError(f"{fn}: pred and ref must be bool masks, got {pred.dtype} and {ref.dtype}")
    if pred.shape != ref.shape or pred.ndim != 2:
        raise ValueError(f"{fn}: pred and ref must be (H, W) masks of one shape, got {pred.shape} and {ref.shape}")
    if 0 in pred.shape:
        raise ValueError(f"{fn}: pred and ref must have non-zero sizes, got shape {pred.shape}")
    return pred, ref


def iou(pred: jax.Array, ref: jax.Array) -> jax.Array:
    """Intersection over union ``|pred & ref| / |pred | ref|`` of two bool masks.

    Args:
      pred, ref: (H, W) bool masks (or array-likes) of one shape.
    Returns:
      float32 scalar (1 when both are empty).
    Raises:
      TypeError: masks that are not bool.
      ValueError: masks not (H, W), of different shapes or with an empty axis.
    """
    pred, ref = _check_masks("iou", pred, ref)
    inter = jnp.sum(pred & ref, dtype=jnp.float32)
    union = jnp.sum(pred | ref, dtype=jnp.float32)
    return jnp.where(union > 0, inter / jnp.maximum(union, 1.0), jnp.ones((), jnp.float32))


def misfilled_fraction(pred: jax.Array, ref: jax.Array) -> jax.Array:
    """Fraction of the image area where two bool masks differ (the mis-filled area,
    docs/references.md#signed-distance-fields).

    Args:
      pred, ref: (H, W) bool masks of one shape.
    Returns:
      float32 scalar in [0, 1].
    Raises:
      TypeError, ValueError: as :func:`iou`.
    """
    pred, ref = _check_masks("misfilled_fraction", pred, ref)
    return jnp.mean((pred != ref).astype(jnp.float32))


def inner_boundary(mask: jax.Array) -> jax.Array:
    """Pixels of a mask that have a 4-neighbour outside it (the image border does not
    count as outside). A shape shifted by one pixel moves this set by one.

    Args:
      mask: (H, W) bool mask (or array-like).
    Returns:
      (H, W) bool.
    Raises:
      TypeError: a mask that is not bool.
      ValueError: a mask that is not (H, W).
    """
    mask = _as_array("inner_boundary", "mask", mask)
    if mask.ndim != 2:
        raise ValueError(f"inner_boundary: mask must be (H, W), got shape {mask.shape}")
    if mask.dtype != jnp.bool_:
        raise TypeError(f"inner_boundary: mask must be a bool array, got {mask.dtype}")
    p = jnp.pad(mask, 1, mode="edge")
    h, w = mask.shape
    out = jnp.zeros_like(mask)
    for di, dj in ((0, 1), (2, 1), (1, 0), (1, 2)):
        out = out | ~p[di : di + h, dj : dj + w]
    return mask & out


def edge_displacement_map(
    pred: jax.Array, ref: jax.Array, *, scale: Any = 1.0, max_distance: int = 64
) -> tuple[jax.Array, jax.Array]:
    """Per-pixel edge displacement between two (H, W) bool masks, both ways.

    Returns ``(pred_to_ref, ref_to_pred)``, (H, W) float32 each: on the
    :func:`inner_boundary` pixels of ``pred``, the exact Euclidean distance to the
    nearest boundary pixel of ``ref`` (and the converse), in pixels times ``scale``; NaN
    elsewhere. Distances are capped at ``max_distance`` pixels (the cap is reported as
    the value). A mask without boundary gives the cap.

    Args:
      pred, ref: (H, W) bool masks of one shape.
      scale: units per pixel, a real scalar, finite and > 0.
      max_distance: the cap in pixels, an int >= 1.
    Returns:
      ``(pred_to_ref, ref_to_pred)``, (H, W) float32 each.
    Raises:
      TypeError: as :func:`iou`, or a ``scale`` that is not a real scalar.
      ValueError: as :func:`iou`, a bad ``max_distance`` or ``scale``.
    """
    fn = "edge_displacement_map"
    pred, ref = _check_masks(fn, pred, ref)
    if isinstance(max_distance, bool) or not isinstance(max_distance, (int, np.integer)) or max_distance < 1:
        raise ValueError(f"{fn}: max_distance must be an int >= 1, got {max_distance!r}")
    _check_positive_scalar(fn, "scale", scale)
    return _displacement_maps(pred, ref, jnp.asarray(scale, jnp.float32), jnp.float32(max_distance))


@jax.jit
def _displacement_maps(pred, ref, s, max_distance):
    bp, br = inner_boundary(pred), inner_boundary(ref)
    nan = jnp.float32(jnp.nan)
    cap = max_distance  # traced: one program for every cap
    to_ref = jnp.where(bp, jnp.minimum(distance.distance_transform(~br, dtype=jnp.float32), cap) * s, nan)
    to_pred = jnp.where(br, jnp.minimum(distance.distance_transform(~bp, dtype=jnp.float32), cap) * s, nan)
    return to_ref, to_pred


class EdgeStats(NamedTuple):
    """Edge displacement statistics (units of :func:`edge_displacement`'s ``scale``).

    Attributes:
      mean: mean displacement over both masks' boundary pixels.
      p99: its 99th percentile.
      max: its maximum.
    """

    mean: jax.Array
    p99: jax.Array
    max: jax.Array


def edge_displacement(pred: jax.Array, ref: jax.Array, *, scale: Any = 1.0, max_distance: int = 64) -> EdgeStats:
    """Symmetric edge displacement of a shape ``pred`` against its reference ``ref``
    ((H, W) bool): mean, 99th percentile and maximum over the boundary pixels of both of
    the distance to the other's boundary (:func:`edge_displacement_map`), in pixels times
    ``scale`` (``1/R`` gives texels of a texture magnified ``R`` times). Identical masks
    give 0; a one-pixel shift gives 1 pixel.

    Args:
      pred, ref, scale, max_distance: as :func:`edge_displacement_map`.
    Returns:
      :class:`EdgeStats` of float32 scalars (all 0 when neither mask has a boundary).
    Raises:
      TypeError, ValueError: as :func:`edge_displacement_map`.
    """
    a, b = edge_displacement_map(pred, ref, scale=scale, max_distance=max_distance)
    return _edge_stats(a, b)


@jax.jit
def _edge_stats(a: jax.Array, b: jax.Array) -> EdgeStats:
    v = jnp.concatenate([a.ravel(), b.ravel()])
    have = jnp.any(~jnp.isnan(v))
    v0 = jnp.where(have, v, jnp.zeros_like(v))
    return EdgeStats(
        mean=jnp.nanmean(v0),
        p99=jnp.nanpercentile(v0, 99.0),
        max=jnp.nanmax(v0),
    )
