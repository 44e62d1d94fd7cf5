"""Helpers of scripts/ that other work relies on: scripts/profile_thunks.py's per-thunk times."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))

from profile_thunks import fusion_elements, thunk_times  # noqa: E402


def test_thunk_times_name_the_programs_thunks():
    x = jnp.arange(4096, dtype=jnp.uint32)[::-1]
    f = jax.jit(lambda v: jnp.sort(v) + 1)
    rows = thunk_times(lambda: f(x), calls=2)
    names = [name for name, _, _ in rows]
    assert any("sort" in name for name in names), names  # the sort thunk of the compiled HLO
    assert all(ms >= 0 and runs >= 0 for _, ms, runs in rows)
    assert rows == sorted(rows, key=lambda r: -r[1])  # longest first


def test_fusion_elements_match_the_profiled_thunks():
    # --hlo divides each thunk's time by its output elements: the profile's names must be the
    # compiled module's instruction names, with their shapes
    x = jnp.arange(4096, dtype=jnp.float32).reshape(64, 64)
    f = jax.jit(lambda v: jnp.sort(v, axis=1)[:, :16] * 2.0)
    elems = fusion_elements(f.lower(x).compile().as_text())
    rows = thunk_times(lambda: f(x), calls=2)
    timed = {name: elems[name] for name, _, _ in rows if name in elems}
    sorts = [name for name in timed if "sort" in name]
    assert sorts and all(timed[name] == 64 * 64 for name in sorts), (rows, elems)
    assert all(n in (64 * 16, 64 * 64) for n in timed.values()), timed  # the sort, the scaled slice
