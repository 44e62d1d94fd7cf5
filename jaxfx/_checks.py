"""Trace-time argument checks shared by every public function.

Each check raises ``ValueError``/``TypeError`` whose message names the function, the
argument, what was expected and what came, e.g.
``ValueError("sample: uv must have a trailing axis of size 2, got shape (4, 3)")``.
They look only at static information (shapes, dtypes, Python option values), so they
work unchanged under ``jit`` and ``vmap``.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


def as_array(fn: str, name: str, x: Any) -> Any:
    """``x`` as an array: JAX arrays (and tracers) and numpy arrays unchanged, array-likes
    (Python numbers, nested lists and tuples of numbers) through :func:`numpy.asarray`.

    Raises:
      TypeError: ``x`` is None, a string, or not a rectangular nest of numbers.
    """
    if isinstance(x, (jax.Array, np.ndarray, np.generic)):
        return x
    if x is None or isinstance(x, (str, bytes)):
        raise TypeError(f"{fn}: {name} must be an array or nested lists of numbers, got {type(x).__name__}")
    try:
        arr = np.asarray(x)
    except (ValueError, TypeError):
        arr = None
    if arr is None or arr.dtype.kind not in "biufc":
        raise TypeError(f"{fn}: {name} must be an array or nested lists of numbers, got {type(x).__name__} {x!r:.60}")
    return arr


def _shape(x: Any) -> tuple[int, ...]:
    return tuple(np.shape(x))


def dtype_of(fn: str, name: str, x: Any) -> Any:
    """The dtype ``x`` will have as a JAX array (see :func:`as_array` for what is accepted)."""
    return jnp.result_type(as_array(fn, name, x))


def check_floating(fn: str, name: str, x: Any) -> None:
    """Raise TypeError unless ``x`` has a (real) floating dtype."""
    dtype = dtype_of(fn, name, x)
    if not jnp.issubdtype(dtype, jnp.floating):
        raise TypeError(f"{fn}: {name} must have a floating dtype, got {dtype}")


def real_scalar(fn: str, name: str, value: Any) -> float | None:
    """Check that ``value`` is a real scalar; return it as a float when it is concrete.

    Traced values give ``None`` (they cannot be inspected at trace time). Booleans, strings,
    complex numbers and arrays with axes raise ``TypeError``/``ValueError`` naming ``name``.
    """
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{fn}: {name} must be a real number, got {value!r}")
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{fn}: {name} must be a real number, got {type(value).__name__} {value!r}")
    arr = as_array(fn, name, value)
    if np.ndim(arr) != 0:
        raise ValueError(f"{fn}: {name} must be a scalar, got shape {np.shape(arr)}")
    dtype = jnp.result_type(arr)
    if not (jnp.issubdtype(dtype, jnp.floating) or jnp.issubdtype(dtype, jnp.integer)):
        raise TypeError(f"{fn}: {name} must be a real number, got {dtype} {value!r}")
    if isinstance(arr, jax.core.Tracer):
        return None
    return float(np.asarray(arr))


def check_finite_scalar(
    fn: str, name: str, value: Any, *, minimum: float | None = None, strict: bool = True
) -> float | None:
    """:func:`real_scalar` that also rejects a concrete non-finite value or one below
    ``minimum`` (``> minimum`` when ``strict``, else ``>=``); ``None`` when traced."""
    v = real_scalar(fn, name, value)
    if v is None:
        return None
    if not np.isfinite(v):
        raise ValueError(f"{fn}: {name} must be finite, got {v}")
    if minimum is not None and (v <= minimum if strict else v < minimum):
        raise ValueError(f"{fn}: {name} must be {'>' if strict else '>='} {minimum}, got {v}")
    return v


def check_size(fn: str, name: str, value: Any) -> int:
    """An image size: an integer >= 1 (a float with an integral value, e.g. ``4.0``, is
    accepted; ``4.5`` is not, rather than being truncated)."""
    if isinstance(value, (float, np.floating)) and np.isfinite(value) and float(value).is_integer():
        value = int(value)
    return check_positive_int(fn, name, value)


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

    Traced values and None (an unset option) are not inspected (use ``equinox.error_if`` for
    traced ones). Strings, booleans, complex numbers raise ``TypeError``; NaN and infinities
    raise ``ValueError``.
    """
    if isinstance(value, jax.core.Tracer) or value is None:  # traced: cannot be checked at trace time
        return
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise TypeError(f"{fn}: {name} must be a real number, got {type(value).__name__} {value!r}")
    arr = np.asarray(as_array(fn, name, value))
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{fn}: {name} must be a real number, got {arr.dtype} {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{fn}: {name} must be finite, got {arr.item() if arr.ndim == 0 else arr}")
    ok = np.all(arr >= 0) if allow_zero else np.all(arr > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        shown = arr.item() if arr.ndim == 0 else arr
        raise ValueError(f"{fn}: {name} must be {bound}, got {shown}")


def check_image(fn: str, image: Any, name: str = "image") -> Any:
    """``image`` as a floating array of shape (H, W) or (H, W, C) with non-zero sizes."""
    image = as_array(fn, name, image)
    check_floating(fn, name, image)
    check_ndim(fn, name, image, (2, 3), what="(H, W) or (H, W, C)")
    image = jnp.asarray(image)
    if 0 in image.shape:
        raise ValueError(f"{fn}: {name} must have non-zero sizes, got shape {image.shape}")
    return image


def check_uv(fn: str, uv: Any) -> Any:
    """``uv`` as a floating array whose last axis has size 2 (texture coordinates)."""
    uv = as_array(fn, "uv", uv)
    check_floating(fn, "uv", uv)
    check_trailing(fn, "uv", uv, 2)
    return jnp.asarray(uv)


def float_dtype(*xs: Any) -> Any:
    """The floating result dtype of the inputs (float32 unless a float64 input is present)."""
    dt = jnp.result_type(*[as_array("jaxfx", "argument", x) for x in xs if x is not None]) if xs else jnp.float32
    if not jnp.issubdtype(dt, jnp.floating):
        dt = jnp.result_type(float)
    return dt


def check_dtype(fn: str, dtype: Any) -> Any:
    """``dtype`` as a numpy dtype; raise TypeError unless it is a real floating dtype.

    Args:
      fn: the calling function's name (for the message).
      dtype: anything :func:`jax.numpy.dtype` accepts.
    Returns:
      The dtype.
    Raises:
      TypeError: not a dtype, or not floating (e.g. ``int32``).
    """
    try:
        dt = jnp.dtype(dtype)
    except TypeError:
        raise TypeError(f"{fn}: dtype must be a floating dtype, got {dtype!r}") from None
    if not jnp.issubdtype(dt, jnp.floating):
        raise TypeError(f"{fn}: dtype must be a floating dtype, got {dt}")
    return dt


def usage_error(command: str, e: Exception) -> int:
    """Print ``e`` as one line on stderr for the CLI subcommand ``command`` (e.g. ``"jaxfx fit"``),
    prefixed with it unless the message already names a ``jaxfx`` command; returns the exit
    status 2 (bad arguments or inputs)."""
    print(str(e) if str(e).startswith("jaxfx") else f"{command}: {e}", file=sys.stderr)
    return 2
