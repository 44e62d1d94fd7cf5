"""Argument checks shared by the modules of :mod:`jaxfx.effects.sdf` (private).

Each raises ``ValueError`` / ``TypeError`` whose message names the function, the argument,
what was expected and what came. Traced values are not inspected (they pass).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks, _numerics


def as_array(fn: str, name: str, x: Any) -> jax.Array:
    """``x`` (an array or array-like of numbers) as a JAX array; ``TypeError`` otherwise."""
    if isinstance(x, jax.Array):
        return x
    try:
        a = np.asarray(x)
        if a.dtype == object or a.dtype.kind in "USVMm":  # objects, strings, bytes, dates
            raise TypeError
        return jnp.asarray(a)
    except (TypeError, ValueError):
        raise TypeError(f"{fn}: {name} must be an array or array-like of numbers, got {type(x).__name__}") from None


def as_float_array(fn: str, name: str, x: Any) -> jax.Array:
    """``x`` as a JAX array of a floating dtype; ``TypeError`` otherwise."""
    a = as_array(fn, name, x)
    _checks.check_floating(fn, name, a)
    return a


def check_finite(fn: str, name: str, value: Any, *, positive: bool = False, allow_zero: bool = False) -> None:
    """Raise ``ValueError`` unless a concrete ``value`` is finite (and > 0, or >= 0)."""
    try:
        arr = _numerics.concrete(value, np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{fn}: {name} must be a real number or array of them, got {value!r}") from None
    if arr is None:
        return
    bad = ~np.isfinite(arr)
    if positive:
        bad |= (arr < 0) if allow_zero else (arr <= 0)
    if np.any(bad):
        what = "finite" + ((" and >= 0" if allow_zero else " and > 0") if positive else "")
        shown = arr.item() if arr.ndim == 0 else arr
        raise ValueError(f"{fn}: {name} must be {what}, got {shown}")


def check_spread(fn: str, spread: Any) -> None:
    """The encoded distance range: a real scalar, finite and > 0 where concrete."""
    if np.ndim(spread) != 0:
        raise ValueError(f"{fn}: spread must be a scalar, got shape {np.shape(spread)}")
    check_finite(fn, "spread", spread, positive=True)


LAYERS = ("glow", "shadow")


def check_layers(fn: str, layers: Any) -> tuple[str, ...]:
    """``layers`` (names of a style's optional layers) as a tuple in :data:`LAYERS` order, or a
    ``ValueError`` naming ``fn``."""
    if isinstance(layers, str) or not isinstance(layers, (tuple, list)) or not set(layers) <= set(LAYERS):
        raise ValueError(f"{fn}: layers must be a tuple of names from {LAYERS} (or None), got {layers!r}")
    return tuple(k for k in LAYERS if k in layers)
