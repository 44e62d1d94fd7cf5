"""Strict numerics for every test (docs/design.md#tests): rank promotion and implicit dtype promotion
raise, and warnings are errors (pyproject's filterwarnings). Programs compile at XLA's backend
optimisation level 0 (LLVM without optimisation passes), which cuts the suite's time, mostly
compilation, by a fifth; tests/test_examples.py runs the examples at the default level, and an
``XLA_FLAGS`` that names a level itself is left as it is."""

import os

import numpy as np
import pytest

OPT_FLAG = "--xla_backend_optimization_level"
if OPT_FLAG not in os.environ.get("XLA_FLAGS", ""):  # before jax starts its backend
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {OPT_FLAG}=0".strip()

import jax  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_numpy_dtype_promotion", "strict")


@pytest.fixture
def rng():
    """A fresh numpy Generator with a fixed seed, so every test is reproducible."""
    return np.random.default_rng(0)


@pytest.fixture
def x64():
    """Run the test body with 64-bit floats enabled (restored afterwards)."""
    with jax.enable_x64(True):
        yield
