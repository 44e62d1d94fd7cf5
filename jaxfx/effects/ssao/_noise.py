"""Per-pixel noise of the SSAO estimators: rotation / slice angle and step jitter (private).

Three kinds (docs/ssao.md#conventions, noise):

* ``"tile4"``: the 4x4 Bayer (ordered-dither) matrix ``B``; pixel ``(i, j)`` gets
  ``a = (B[i % 4, j % 4] + 0.5) / 16`` and ``b = frac(4 a)`` (the 16 rotations appear once per
  tile, and the (a, b) pairs are stratified 16 x 4).
* ``"hilbert"``: XeGTAO's R2 sequence indexed by the Hilbert-curve index ``d`` of
  ``(j % 64, i % 64)`` on a 64x64 grid: ``a = frac(0.5 + 0.75487766624669276 d)``,
  ``b = frac(0.5 + 0.56984029099805327 d)``.
* ``"random"``: ``jax.random.uniform`` planes from a PRNG key.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks

NOISES = ("tile4", "hilbert", "random")

# 4x4 Bayer (ordered-dither) matrix: every rotation of the 16 appears once per tile.
_BAYER4 = np.array([[0, 8, 2, 10], [12, 4, 14, 6], [3, 11, 1, 9], [15, 7, 13, 5]], np.float64)


def _hilbert_index(n: int) -> np.ndarray:
    """Index of every cell of an ``n x n`` (power of two) grid along the Hilbert curve,
    shape (n, n) indexed [row, col] (the classic xy -> d conversion)."""
    idx = np.zeros((n, n), np.int64)
    for y in range(n):
        for x in range(n):
            rx = ry = 0
            d = 0
            xx, yy = x, y
            s = n // 2
            while s > 0:
                rx = 1 if (xx & s) > 0 else 0
                ry = 1 if (yy & s) > 0 else 0
                d += s * s * ((3 * rx) ^ ry)
                if ry == 0:  # rotate the quadrant
                    if rx == 1:
                        xx, yy = s - 1 - xx, s - 1 - yy
                    xx, yy = yy, xx
                s //= 2
            idx[y, x] = d
    return idx


def _noise_tables() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    a4 = (_BAYER4 + 0.5) / 16.0
    b4 = np.mod(4.0 * a4, 1.0)  # (a, b) pairs stratified 16 x 4 over the tile
    h = _hilbert_index(64).astype(np.float64)
    # XeGTAO: R2 sequence indexed by the Hilbert index of (x, y) mod 64
    ah = np.mod(0.5 + h * 0.75487766624669276005, 1.0)
    bh = np.mod(0.5 + h * 0.5698402909980532659114, 1.0)
    return {"tile4": (a4, b4), "hilbert": (ah, bh)}


# kind -> (a, b) noise planes of one period: (4, 4) for tile4, (64, 64) for hilbert
TABLES = _noise_tables()


def _tile(table: np.ndarray, height: int, width: int, dtype: Any) -> jax.Array:
    th, tw = table.shape
    reps = (-(-height // th), -(-width // tw))
    return jnp.tile(jnp.asarray(table, dtype), reps)[:height, :width]


class Noise(NamedTuple):
    """Per-pixel noise planes ``a`` (rotation / slice angle) and ``b`` (step jitter) in
    [0, 1), and where they came from (a table name, or None for a key)."""

    a: jax.Array
    b: jax.Array
    table: str | None

    def rotation(self, scale: float) -> tuple[jax.Array, jax.Array]:
        """``(cos, sin)`` planes of the angle ``2 pi scale a``. For the tables they are
        tabulated in numpy and tiled (XLA:CPU evaluates sin/cos/atan2 as scalar library
        calls: docs/performance.md#gathers-convolutions-and-resize); for key noise they are computed."""
        if self.table is None:
            angle = (2.0 * math.pi * scale) * self.a
            return jnp.cos(angle), jnp.sin(angle)
        h, w = self.a.shape
        ta = TABLES[self.table][0] * (2.0 * math.pi * scale)
        return _tile(np.cos(ta), h, w, self.a.dtype), _tile(np.sin(ta), h, w, self.a.dtype)


def noise(fn: str, kind: str, key: Any, shape: tuple[int, int], dtype: Any) -> Noise:
    """The noise planes of ``kind`` ("tile4", "hilbert" or "random" with ``key``) for a
    frame of ``shape``; deterministic for a given kind and key."""
    _checks.check_choice(fn, "noise", kind, NOISES)
    if kind == "random":
        if key is None:
            raise ValueError(f"{fn}: noise='random' needs a PRNG key, got key=None")
        ab = jax.random.uniform(key, (2,) + tuple(shape), dtype)
        return Noise(ab[0], ab[1], None)
    if key is not None:
        raise ValueError(f"{fn}: a key is only used with noise='random', got noise={kind!r} and a key")
    ta, tb = TABLES[kind]
    return Noise(_tile(ta, *shape, dtype), _tile(tb, *shape, dtype), kind)
