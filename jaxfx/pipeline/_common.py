"""Small helpers shared by the pipeline's modules (docs/design.md#pipeline)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp


def f32(x: Any) -> jax.Array:
    """``x`` as a float32 array (the dtype of every default parameter and material array).

    Args:
      x: an array-like of any shape.

    Returns:
      jax.Array: ``x`` in float32, same shape.
    """
    return jnp.asarray(x, jnp.float32)
