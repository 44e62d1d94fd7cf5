"""Small helpers shared by the pipeline's modules (docs/design.md#pipeline)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


def f32(x: Any) -> Any:
    """``x`` as a float32 array (the dtype of every default parameter and material array).

    A value known in Python (numbers, lists, numpy arrays) becomes a numpy array, also inside
    a ``jit`` (where ``jnp.asarray`` would stage it as a traced value): defaults built while
    tracing then stay constants, so integer exponents compile to multiplications (the SSAO
    falloffs, the bilateral's normal power). JAX arrays and traced values stay JAX arrays.

    Args:
      x: an array-like of any shape.

    Returns:
      ``x`` in float32, same shape (numpy for Python values, else a jax.Array).
    """
    if isinstance(x, (jax.Array, jax.core.Tracer)):
        return jnp.asarray(x, jnp.float32)
    return np.asarray(x, np.float32)
