"""Elementwise arithmetic of the SSAO estimators (private): a vectorisable ``atan2`` pair,
the smooth forms of hard comparisons, and powers that specialise on constant exponents.

See docs/performance.md#sample-loops for why these are written out instead of calling
``jnp.arctan2`` or ``x ** p``.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _numerics

# Floor under the arguments of rsqrt / reciprocals / sqrt taken with ``max`` instead of a
# double ``where``: one op instead of three, and the derivative at the floor (floor^-1.5,
# floor^-2) still fits in float32, so clamped pixels get a zero, finite gradient.
FLOOR = 1e-18

_PAIR_FLOOR = 1e-12  # 1/floor^3 (the reciprocal's derivative at both floors) fits in float32


# ---------------------------------------------------------------------------------------
# vectorisable inverse trigonometry (XLA:CPU's atan2/asin are scalar calls)


def _atan_coefficients(degree: int) -> np.ndarray:
    """Odd polynomial ``atan(t) ~ t sum c_i t^(2i)`` on [0, 1], fitted once by least squares
    (relative error) on Chebyshev nodes. Max abs error: degree 9 2.1e-9, degree 7 8.8e-8
    (below float32's rounding of angles up to pi/2, 1.2e-7)."""
    k = np.arange(2000)
    t = 0.5 - 0.5 * np.cos(np.pi * (k + 0.5) / 2000)
    basis = np.stack([t ** (2 * i) for i in range(degree + 1)], axis=-1)
    c, *_ = np.linalg.lstsq(basis, np.arctan(t) / t, rcond=None)
    return c


_ATAN = _atan_coefficients(9)
_ATAN32 = _atan_coefficients(7)


def _atan_poly(t: jax.Array) -> jax.Array:
    """``atan(t)`` for ``t`` in [0, 1] (coefficients by dtype: float32 needs fewer)."""
    # numpy float64 scalars are not weakly typed: in t's dtype, or float32 widens under x64
    coef = (_ATAN32 if t.dtype == jnp.float32 else _ATAN).astype(t.dtype)
    t2 = t * t
    poly = jnp.zeros_like(t) + coef[-1]
    for c in coef[-2::-1]:
        poly = poly * t2 + c
    return t * poly


def atan2_right_pair(y1: jax.Array, x1: jax.Array, y2: jax.Array, x2: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(arctan2(y1, x1), arctan2(y2, x2))`` for ``x1, x2 >= 0`` (right half-plane, so
    ``|angle| <= pi/2``), with one shared reciprocal instead of two divides. Abs error
    < 3e-9 in float64, 1.2e-7 in float32 (the polynomial's; smooth and vectorised, unlike
    XLA:CPU's atan2). A pair with ``max(|y|, x)`` under 1e-12 (a degenerate pixel) gets an
    inexact but finite angle, with finite gradients, and does not disturb the other pair."""
    a1, a2 = jnp.abs(y1), jnp.abs(y2)
    h1 = jnp.maximum(jnp.maximum(a1, x1), _PAIR_FLOOR)
    h2 = jnp.maximum(jnp.maximum(a2, x2), _PAIR_FLOOR)
    r = 1.0 / (h1 * h2)
    out = []
    for y, a, x, t in ((y1, a1, x1, jnp.minimum(a1, x1) * h2 * r), (y2, a2, x2, jnp.minimum(a2, x2) * h1 * r)):
        v = _atan_poly(t)
        v = jnp.where(a > x, 0.5 * math.pi - v, v)
        out.append(jnp.where(y < 0, -v, v))
    return out[0], out[1]


# ---------------------------------------------------------------------------------------
# smooth forms of hard comparisons (softness 0 -> exactly the hard form)


def is_hard(softness: Any) -> bool:
    """True when ``softness`` is the Python number 0: the hard program is compiled."""
    return isinstance(softness, (int, float)) and not isinstance(softness, bool) and softness == 0


def check_softness(fn: str, softness: Any) -> None:
    """Raise unless ``softness`` is a finite number >= 0 or a scalar array (checked if concrete)."""
    if isinstance(softness, (bool, str, bytes)) or softness is None:
        raise TypeError(f"{fn}: softness must be a number >= 0 or a scalar array, got {softness!r}")
    if isinstance(softness, (int, float)):
        if not (softness >= 0 and math.isfinite(softness)):
            raise ValueError(f"{fn}: softness must be a finite number >= 0, got {softness!r}")
        return
    if np.ndim(softness) != 0:
        raise ValueError(f"{fn}: softness must be a scalar, got shape {np.shape(softness)}")
    dt = jnp.result_type(softness)
    if not (jnp.issubdtype(dt, jnp.integer) or jnp.issubdtype(dt, jnp.floating)):
        raise TypeError(f"{fn}: softness must be a real number >= 0 or a scalar array, got {softness!r}")
    value = _numerics.concrete(softness)
    if value is not None and not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{fn}: softness must be a finite number >= 0, got {value}")


def step(x: jax.Array, softness: Any) -> jax.Array:
    """Heaviside ``x > 0`` as 0/1, or ``sigmoid(x / softness)`` for softness > 0."""
    hard = (x > 0).astype(x.dtype)
    if is_hard(softness):
        return hard
    t = jnp.asarray(softness, x.dtype)
    on = t > 0
    return jnp.where(on, jax.nn.sigmoid(x / jnp.where(on, t, 1.0)), hard)


def relu(x: jax.Array, softness: Any) -> jax.Array:
    """``max(x, 0)``, or ``softness * softplus(x / softness)`` for softness > 0."""
    hard = jnp.maximum(x, 0.0)
    if is_hard(softness):
        return hard
    t = jnp.asarray(softness, x.dtype)
    on = t > 0
    ts = jnp.where(on, t, 1.0)
    return jnp.where(on, ts * jax.nn.softplus(x / ts), hard)


def smax(a: jax.Array, b: jax.Array, softness: Any) -> jax.Array:
    """``max(a, b)``, or its softplus-smoothed form ``b + relu_soft(a - b)``."""
    if is_hard(softness):
        return jnp.maximum(a, b)
    return b + relu(a - b, softness)


def both_positive(x: jax.Array, y: jax.Array, softness: Any) -> jax.Array:
    """Both ``x > 0`` and ``y > 0`` as 0/1 (or the product of their smooth steps)."""
    if is_hard(softness):
        return ((x > 0) & (y > 0)).astype(x.dtype)
    return step(x, softness) * step(y, softness)


# ---------------------------------------------------------------------------------------
# powers


def safe_pow(x: jax.Array, p: jax.Array) -> jax.Array:
    """``x ** p`` for ``x >= 0`` with finite gradients at ``x = 0`` (0 there).

    An exponent known when tracing (a constant, not a traced parameter) that is a small
    integer compiles to multiplications instead of ``exp(p log x)``: two of those per sample
    were most of sao's and hbao's time. Traced exponents (a fit) take the general form."""
    k = _numerics.static_int(p, 1, 8)
    if k is not None:
        return _numerics.int_power(x, k)
    ok = x > 0
    return jnp.where(ok, jnp.exp(jnp.asarray(p, x.dtype) * jnp.log(jnp.where(ok, x, 1.0))), 0.0)
