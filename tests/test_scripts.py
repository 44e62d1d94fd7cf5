"""Helpers of scripts/ that other work relies on: scripts/profile_thunks.py's per-thunk times."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))

from profile_thunks import thunk_times  # noqa: E402


def test_thunk_times_name_the_programs_thunks():
    x = jnp.arange(4096, dtype=jnp.uint32)[::-1]
    f = jax.jit(lambda v: jnp.sort(v) + 1)
    rows = thunk_times(lambda: f(x), calls=2)
    names = [name for name, _, _ in rows]
    assert any("sort" in name for name in names), names  # the sort thunk of the compiled HLO
    assert all(ms >= 0 and runs >= 0 for _, ms, runs in rows)
    assert rows == sorted(rows, key=lambda r: -r[1])  # longest first
