"""Strict numerics for every test (docs/design.md#tests): rank promotion and implicit dtype promotion
raise, and warnings are errors (pyproject's filterwarnings).

The suite's time is XLA compilation of many small programs, and most of a compile is LLVM's
backend optimisation. The tests compile with ``--xla_backend_optimization_level=0``: XLA's own
HLO passes (fusion, layout, the programs the HLO tests inspect) are the same, only LLVM's
machine-code optimisation is skipped, with IEEE semantics kept at every level (XLA:CPU does not
enable fast math). Set ``JAXFX_TEST_XLA_OPT=default`` to run the suite at XLA's default level.
"""

import os

if os.environ.get("JAXFX_TEST_XLA_OPT", "0") != "default":  # before jax creates its CPU client
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

import jax  # noqa: E402
import numpy as np
import pytest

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
