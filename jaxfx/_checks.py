"""Trace-time argument checks shared by every public function.

Each check raises ``ValueError``/``TypeError`` whose message names the function, the
argument, what was expected and what came, e.g.
``ValueError("sample: uv must have a trailing axis of size 2, got shape (4, 3)")``.
They look only at static information (shapes, dtypes, Python option values), so they
work unchanged under ``jit`` and ``vmap``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import jax.numpy as jnp
import numpy as np


def _shape(x: Any) -> tuple[int, ...]:
    return tuple(np.shape(x))


def check_floating(fn: str, name: str, x: Any) -> None:
    """Raise TypeError unless ``x`` has a floating dtype."""
    dtype = jnp.result_type(x)
    if not jnp.issubdtype(dtype, jnp.floating):
        raise TypeError(f"{fn}: {name} must have a floating dtype, got {dtype}")


def check_ndim(fn: str, name: str, x: Any, ndims: Iterable[int], *, what: str | None = None) -> None:
    """Raise ValueError unless ``x.ndim`` is one of ``ndims``."""
    ndims = tuple(ndims)
    shape = _shape(x)
    if len(shape) not in ndims:
        expected = what or " or ".join(f"rank {n}" for n in ndims)
        raise ValueError(f"{fn}: {name} must be {expected}, got shape {shape}")


def check_trailing(fn: str, name: str, x: Any, size: int) -> None:
    """Raise ValueError unless ``x`` has at least one axis and its last axis has ``size``."""
    shape = _shape(x)
    if len(shape) == 0 or shape[-1] != size:
        raise ValueError(f"{fn}: {name} must have a trailing axis of size {size}, got shape {shape}")


def check_shape(fn: str, name: str, x: Any, shape: tuple[int, ...], *, what: str | None = None) -> None:
    """Raise ValueError unless ``x.shape == shape``."""
    got = _shape(x)
    if got != tuple(shape):
        raise ValueError(f"{fn}: {name} must have shape {what or tuple(shape)}, got {got}")


def check_choice(fn: str, name: str, value: Any, choices: Iterable[str]) -> None:
    """Raise ValueError unless ``value`` is one of ``choices``."""
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"{fn}: {name} must be one of {choices}, got {value!r}")


def check_positive_int(fn: str, name: str, value: Any, *, minimum: int = 1) -> int:
    """Return ``value`` as int; raise unless it is a Python integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{fn}: {name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{fn}: {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_positive(fn: str, name: str, value: Any, *, allow_zero: bool = False) -> None:
    """Raise ValueError if a *concrete* scalar/array ``value`` is not positive.

    Traced values are not inspected (use ``equinox.error_if`` for those).
    """
    try:
        arr = np.asarray(value)
    except Exception:  # a tracer: cannot be checked at trace time
        return
    if arr.dtype == object:
        return
    ok = np.all(arr >= 0) if allow_zero else np.all(arr > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        shown = arr.item() if arr.ndim == 0 else arr
        raise ValueError(f"{fn}: {name} must be {bound}, got {shown}")


def check_image(fn: str, image: Any, name: str = "image") -> Any:
    """``image`` as a floating array of shape (H, W) or (H, W, C) with non-zero sizes."""
    check_floating(fn, name, image)
    check_ndim(fn, name, image, (2, 3), what="(H, W) or (H, W, C)")
    image = jnp.asarray(image)
    if 0 in image.shape:
        raise ValueError(f"{fn}: {name} must have non-zero sizes, got shape {image.shape}")
    return image


def check_uv(fn: str, uv: Any) -> Any:
    """``uv`` as a floating array whose last axis has size 2 (texture coordinates)."""
    check_floating(fn, "uv", uv)
    check_trailing(fn, "uv", uv, 2)
    return jnp.asarray(uv)


def float_dtype(*xs: Any) -> Any:
    """The floating result dtype of the inputs (float32 unless a float64 input is present)."""
    dt = jnp.result_type(*[x for x in xs if x is not None]) if xs else jnp.float32
    if not jnp.issubdtype(dt, jnp.floating):
        dt = jnp.result_type(float)
    return dt
