"""Texture sampling with GL/Vulkan semantics (REFERENCES §1).

WORK IN PROGRESS - being written now.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from jaxfx import _checks

WRAPS = ("repeat", "mirror", "clamp", "border")


def uv_grid(height: int, width: int, *, dtype: Any = jnp.float32) -> jax.Array:
    """uv of every pixel centre, shape (H, W, 2): ``((j + 0.5)/W, (i + 0.5)/H)``."""
    height = _checks.check_positive_int("uv_grid", "height", height)
    width = _checks.check_positive_int("uv_grid", "width", width)
    u = (jnp.arange(width, dtype=dtype) + 0.5) / width
    v = (jnp.arange(height, dtype=dtype) + 0.5) / height
    return jnp.stack(jnp.broadcast_arrays(u[None, :], v[:, None]), axis=-1)


def wrap_index(i: jax.Array, n: int, *, wrap: str) -> tuple[jax.Array, jax.Array]:
    """Wrap integer texel indices ``i`` into ``[0, n)``; returns ``(index, inside)``.

    ``inside`` is False only for ``wrap="border"`` taps outside ``[0, n-1]`` (they take the
    border value). Modes: ``repeat`` (i mod n), ``mirror`` (GL MIRRORED_REPEAT),
    ``clamp`` (CLAMP_TO_EDGE), ``border`` (CLAMP_TO_BORDER).
    """
    _checks.check_choice("wrap_index", "wrap", wrap, WRAPS)
    i = jnp.asarray(i)
    if wrap == "repeat":
        return jnp.mod(i, n), jnp.ones(i.shape, bool)
    if wrap == "mirror":
        m = jnp.mod(i, 2 * n) - n
        m = jnp.where(m >= 0, m, -(1 + m))
        return (n - 1) - m, jnp.ones(i.shape, bool)
    inside = (i >= 0) & (i <= n - 1)
    return jnp.clip(i, 0, n - 1), inside if wrap == "border" else jnp.ones(i.shape, bool)
