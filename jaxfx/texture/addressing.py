"""Texel addressing: pixel-centre uv (:func:`uv_grid`) and the GL wrap modes on integer texel
indices (:func:`wrap_index`) (docs/references.md#texture-sampling).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks
from jaxfx._numerics import compute_dtype

__all__ = ["WRAPS", "uv_grid", "wrap_index"]

WRAPS = ("repeat", "mirror", "clamp", "border")


def uv_grid(height: int, width: int, *, dtype: Any = jnp.float32) -> jax.Array:
    """uv of every pixel centre: ``((j + 0.5)/W, (i + 0.5)/H)``.

    Args:
      height, width: image size in pixels, integers >= 1.
      dtype: a floating dtype (half precision is computed in float32, then rounded).
    Returns:
      (H, W, 2) uv in ``dtype``.
    Raises:
      TypeError, ValueError: sizes not integers >= 1, or a non-floating dtype.
    """
    height = _checks.check_size("uv_grid", "height", height)
    width = _checks.check_size("uv_grid", "width", width)
    dtype = _checks.check_dtype("uv_grid", dtype)
    cd = compute_dtype(dtype)
    u = (jnp.arange(width, dtype=cd) + 0.5) / width
    v = (jnp.arange(height, dtype=cd) + 0.5) / height
    return jnp.stack(jnp.broadcast_arrays(u[None, :], v[:, None]), axis=-1).astype(dtype)


def wrap_index(i: jax.Array, n: Any, *, wrap: str) -> tuple[jax.Array, jax.Array]:
    """Wrap integer texel indices ``i`` into ``[0, n)``; returns ``(index, inside)``.

    ``n`` is the axis size (a Python int, or an integer array broadcastable with ``i``).
    ``inside`` is False only for ``wrap="border"`` taps outside ``[0, n-1]``, which take the
    border value. Modes (docs/references.md#texture-sampling): ``repeat`` ``i mod n``; ``mirror`` (MIRRORED_REPEAT)
    ``(n-1) - mirror((i mod 2n) - n)`` with ``mirror(k) = k if k >= 0 else -(1+k)``;
    ``clamp`` (CLAMP_TO_EDGE) ``clip(i, 0, n-1)``; ``border`` (CLAMP_TO_BORDER).

    Args:
      i: integer array of indices (any shape).
      n: axis size >= 1 (a traced ``n`` below 1 is treated as 1).
      wrap: one of :data:`WRAPS`.
    Returns:
      ``(index, inside)``: ``i``'s shape, index in ``[0, n)``, inside bool.
    Raises:
      ValueError: a concrete ``n`` < 1 (an empty axis has no index to return), unknown wrap.
      TypeError: non-integer ``i`` or ``n``.
    """
    fn = "wrap_index"
    _checks.check_choice(fn, "wrap", wrap, WRAPS)
    i = jnp.asarray(_checks.as_array(fn, "i", i))
    if not jnp.issubdtype(i.dtype, jnp.integer):
        raise TypeError(f"{fn}: i must be an integer array, got {i.dtype}")
    n_arr = _checks.as_array(fn, "n", n)
    if not jnp.issubdtype(jnp.result_type(n_arr), jnp.integer):
        raise TypeError(f"{fn}: n must be an integer size, got {jnp.result_type(n_arr)}")
    if not isinstance(n_arr, jax.core.Tracer) and np.any(np.asarray(n_arr) < 1):
        raise ValueError(f"{fn}: n must be >= 1, got {np.asarray(n_arr).tolist()}")
    n = jnp.maximum(jnp.asarray(n_arr, i.dtype), 1)
    if wrap == "repeat":
        return jnp.mod(i, n), jnp.ones(i.shape, bool)
    if wrap == "mirror":
        m = jnp.mod(i, 2 * n) - n
        m = jnp.where(m >= 0, m, -(1 + m))
        return (n - 1) - m, jnp.ones(i.shape, bool)
    inside = (i >= 0) & (i <= n - 1)
    return jnp.clip(i, 0, n - 1), (inside if wrap == "border" else jnp.ones(i.shape, bool))
