"""Gaussian taps, kernel and sigma checks, and kernel folding for short axes
(package-private; docs/references.md#gaussian-blur).
"""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.special import erf, erfc

from jaxfx import _checks, _numerics

__all__ = [
    "GAUSSIAN_METHODS",
    "SIGMA_FLOOR",
    "check_kernel",
    "check_sigma",
    "fold",
    "sigma_array",
    "gaussian_taps",
    "folded_gaussian",
]

GAUSSIAN_METHODS = ("sampled", "integrated")
# Below this sigma every off-centre weight of a kernel is exactly 0 in float32 and float64
# (sampled: exp(-1 / (2 * 0.01**2)) = exp(-5000); integrated: erfc(0.5 / (0.01 * sqrt 2)) =
# erfc(35.4), below the smallest float64), so flooring sigma here keeps 1/sigma**2 and
# d/dsigma finite for any positive sigma without changing a single weight.
SIGMA_FLOOR = 0.01
# Above this radius a folded Gaussian's tails are summed in closed form, not tap by tap.
_DIRECT_RADIUS = 2**22
# a concrete sigma's periodic kernel folded tap by tap up to this radius (as scipy folds it;
# about 0.1 s at trace time), uniform beyond
_EXACT_FOLD_RADIUS = 2**16


def check_kernel(fn: str, name: str, kernel: Any, dtype: Any) -> jax.Array:
    """``kernel`` checked (1D, odd length 2r+1, real) and cast to ``dtype``; errors name ``fn`` and ``name``."""
    kernel = _checks.as_array(fn, name, kernel)
    shape = tuple(np.shape(kernel))
    if len(shape) != 1:
        raise ValueError(f"{fn}: {name} must be a 1D array of odd length 2r+1, got shape {shape}")
    if shape[0] % 2 == 0:
        raise ValueError(f"{fn}: {name} must have odd length 2r+1, got length {shape[0]}")
    kd = jnp.result_type(kernel)
    if not (jnp.issubdtype(kd, jnp.floating) or jnp.issubdtype(kd, jnp.integer)):
        raise TypeError(f"{fn}: {name} must be real (floating or integer), got {kd}")
    return jnp.asarray(kernel).astype(dtype)


def check_sigma(fn: str, sigma: Any) -> float | None:
    """Validate ``sigma`` (a positive real scalar); return it as a float when it is concrete."""
    s = _checks.real_scalar(fn, "sigma", sigma)
    if s is None:
        return None
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"{fn}: sigma must be a finite number > 0, got {s}")
    return s


# ---------------------------------------------------------------------------- folding


def _fold_radius(n: int, mode: str) -> int:
    """The most taps each side a kernel needs on an axis of ``n`` pixels with ``mode``:
    the extension repeats with period ``P`` (``reflect`` 2n, ``mirror`` 2n - 2, ``wrap`` n)
    or is constant beyond the edge pixel (``nearest``: n - 1; ``constant``: n, where every
    tap is ``cval``), so longer kernels fold onto this many taps without changing a value."""
    if mode == "reflect":
        return n
    if mode == "mirror":
        return max(n - 1, 0)
    if mode == "wrap":
        return n // 2
    return n - 1 if mode == "nearest" else n


def fold(w: jax.Array, n: int, mode: str) -> jax.Array:
    """Kernel ``w`` (length 2r+1) folded onto ``2R + 1`` taps, ``R = _fold_radius(n, mode)``,
    with the same result on an axis of ``n`` pixels (a symmetric kernel stays symmetric).

    Periodic modes sum the weights of taps ``k`` that are equal modulo the period (for an
    even period the tap half a period away is split between ``-R`` and ``R``); ``nearest``
    and ``constant`` add every weight beyond ``R`` onto the outermost tap. Static slices and
    reshapes only: the program does not grow with ``r``."""
    r = (w.shape[0] - 1) // 2
    big_r = _fold_radius(n, mode)
    if r <= big_r:
        return w
    if big_r == 0:  # one pixel (nearest): every tap reads it (the two tails below would overlap)
        return jnp.sum(w, keepdims=True)
    if mode in ("nearest", "constant"):
        lo = jnp.sum(w[: r - big_r + 1], keepdims=True)
        hi = jnp.sum(w[r + big_r :], keepdims=True)
        return jnp.concatenate([lo, w[r - big_r + 1 : r + big_r], hi])
    period = {"reflect": 2 * n, "mirror": 2 * n - 2, "wrap": n}[mode]  # >= 2 here (R > 0)
    left = (-r) % period  # zeros in front so that position 0 is an offset = 0 mod period
    total = -(-(left + 2 * r + 1) // period) * period
    f = jnp.pad(w, (left, total - left - 2 * r - 1)).reshape(-1, period).sum(axis=0)  # f[q]: offsets = q
    folded = jnp.concatenate([f[period - big_r :], f[: big_r + 1]])  # offsets -R..R
    if period % 2 == 0:  # offset R = -R (mod period): half the weight at each end
        half = jnp.asarray(0.5, w.dtype)
        folded = folded.at[0].multiply(half).at[-1].multiply(half)
    return folded


def sigma_array(fn: str, sigma: Any, s_val: float | None, dtype: Any) -> jax.Array:
    """``sigma`` as an array of ``dtype``, checked (traced: ``eqx.error_if``) and floored."""
    s = jnp.asarray(sigma).astype(dtype)
    if s_val is None:
        s = eqx.error_if(s, ~(s > 0), f"{fn}: sigma must be > 0")
    return jnp.maximum(s, jnp.asarray(SIGMA_FLOOR, dtype))


def gaussian_taps(s: jax.Array, r: int, method: str, start: int | None = None, count: int | None = None) -> jax.Array:
    """Unnormalised weights of offsets ``start .. start + count - 1`` (default ``-r..r``);
    the offsets come from an ``iota``, so no constant of the kernel's size enters the program."""
    start = -r if start is None else start
    count = 2 * r + 1 if count is None else count
    k = (lax.iota(jnp.int32, count) + start).astype(s.dtype)
    if method == "sampled":
        return jnp.exp(-0.5 * jnp.square(k / s))
    a = jnp.abs(k)
    return _mass((a - 0.5) / s * _RSQRT2, (a + 0.5) / s * _RSQRT2, _RSQRT2 / s)


_RSQRT2 = 1.0 / math.sqrt(2.0)


def _mass(lo: jax.Array, hi: jax.Array, h: jax.Array) -> jax.Array:
    """``0.5 (erf(hi) - erf(lo))`` for ``lo <= hi``, ``hi >= 0``, without cancellation
    (``erfc(lo) - erfc(hi)`` near 0 is a difference of two numbers near 1: a sigma of 1e5 had
    made the kernel 0.6 % off uniform, 1e7 wrong). ``h`` is the width ``hi - lo`` formed
    exactly by the caller (the difference of the rounded ends cancels: 7e-4 relative in the
    tails at sigma 2000). A narrow interval (``h < 1e-2``, a wide Gaussian) by the midpoint
    rule with its second-order term, ``e^{-m^2} (h + (2 m^2 - 1) h^3 / 12) / sqrt(pi)``
    (relative error about ``h^4``); wider ones from ``erfc`` in the tail and ``erf`` nearer 0."""
    m = 0.5 * (hi + lo)
    mid = jnp.exp(-m * m) * (h + (2 * m * m - 1) * (h * h * h) / 12) * (1.0 / math.sqrt(math.pi))
    tail = lo >= 0.5
    wide = jnp.where(tail, erfc(jnp.where(tail, lo, 0.5)) - erfc(hi), erf(hi) - erf(jnp.minimum(lo, 0.5)))
    return jnp.where(h < 1e-2, mid, 0.5 * wide)


def normalised(w: jax.Array) -> jax.Array:
    """``w / sum(w)``; uniform where every weight is 0 (a sigma so large that each tap's
    share underflows: its limit)."""
    w = w / _numerics.pow2_scale(jnp.max(w))  # exact: tiny weights' 1 / total^2 overflowed in the gradient
    total = jnp.sum(w)
    ok = total > 0
    return jnp.where(ok, w / jnp.where(ok, total, jnp.ones_like(total)), jnp.full_like(w, 1.0 / w.shape[0]))


def folded_gaussian(s: jax.Array, s_val: float | None, r: int, n: int, mode: str, method: str) -> jax.Array:
    """The normalised Gaussian kernel of radius ``r`` folded for an axis of ``n`` pixels
    (:func:`fold`): equal in effect to :func:`gaussian_kernel`, with at most
    ``2 _fold_radius(n, mode) + 1`` taps.

    Sums over the folded tails take O(r) time in one vectorised op up to ``_DIRECT_RADIUS``.
    A concrete sigma's periodic kernel is folded tap by tap, as scipy folds its truncated
    kernel, up to ``_EXACT_FOLD_RADIUS``; beyond it it is uniform once ``sigma >= 2 P``: by
    Poisson summation the untruncated folded weights differ from ``1 / P`` by
    ``exp(-2 pi^2 sigma^2 / P^2) < 1e-34``, and the 4-sigma cut moves them by about one tail
    tap, ``exp(-8) / (sigma sqrt(2 pi))``, under 1e-8 there; a huge sigma gives the mean.
    The ``nearest``/``constant`` tails are summed in closed form (the normal CDF; the
    trapezoid rule for ``sampled``, exact to ``O(1 / sigma^2)``).
    """
    big_r = _fold_radius(n, mode)
    if r <= big_r:
        w = gaussian_taps(s, r, method)
        return normalised(w)
    period = {"reflect": 2 * n, "mirror": 2 * n - 2, "wrap": n}.get(mode)
    if big_r == 0:
        return jnp.ones((1,), s.dtype)
    if period is not None and s_val is not None and s_val >= 2 * period and r > _EXACT_FOLD_RADIUS:
        w = jnp.full((2 * big_r + 1,), 1.0 / period, s.dtype)
        if period % 2 == 0:
            w = w.at[0].set(0.5 / period).at[-1].set(0.5 / period)
        return w
    if r <= _DIRECT_RADIUS or period is not None:
        w = fold(gaussian_taps(s, r, method), n, mode)
        return normalised(w)
    inner = gaussian_taps(s, r, method, start=-(big_r - 1), count=2 * big_r - 1)
    if method == "sampled":  # sum_{j=R}^{r} exp(-j^2 / 2 s^2) by the trapezoid rule
        scale = s * math.sqrt(2.0)
        g = jnp.exp(-0.5 * jnp.square(float(big_r) / s)) + jnp.exp(-0.5 * jnp.square(float(r) / s))
        tail = s * math.sqrt(math.pi / 2) * (erf(float(r) / scale) - erf(float(big_r) / scale)) + 0.5 * g
    else:  # the masses of pixels R..r telescope
        lo, hi = (big_r - 0.5) / s * _RSQRT2, (float(r) + 0.5) / s * _RSQRT2  # as gaussian_taps
        tail = _mass(lo, hi, float(r - big_r + 1) / s * _RSQRT2)
    w = jnp.concatenate([tail[None], inner, tail[None]])
    return normalised(w)
