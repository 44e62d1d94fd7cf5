"""Scalable Ambient Obscurance (McGuire, Mara, Luebke 2012; the Alchemy AO family): spiral taps.

See docs/ssao.md#estimators-and-defaults and docs/references.md#ambient-occlusion.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _numerics
from jaxfx.camera import Camera
from jaxfx.effects.ssao import _core, _math
from jaxfx.effects.ssao.params import SAOParams

__all__ = ["sao"]


def _spiral_turns(n: int) -> int:
    """Turns of SAO's spiral: the integer nearest ``0.618 n`` coprime with ``n`` (7 for 11)."""
    target = n * (math.sqrt(5.0) - 1.0) / 2.0
    cands = sorted(range(1, max(2, 2 * n)), key=lambda t: (abs(t - target), t))
    return next(t for t in cands if math.gcd(t, n) == 1)


def sao(
    inputs: Any,
    camera: Camera,
    params: SAOParams | None = None,
    *,
    samples: int = 11,
    noise: str = "tile4",
    key: Any = None,
    softness: Any = 0.0,
) -> jax.Array:
    """Scalable Ambient Obscurance (McGuire, Mara, Luebke 2012; Alchemy AO family).

    Tap ``i`` of ``samples`` lies on a spiral at screen distance ``alpha_i r_px``
    (``alpha_i = (i + 0.5)/N``, ``r_px`` the screen radius of ``params.radius``) and angle
    ``2 pi alpha_i turns + 2 pi noise``; with ``v`` the view-space offset to the fetched
    point (radius units) it adds ``falloff(|v|) max(0, (v.n - bias) / (v.v + epsilon))``.
    ``V = max(0, 1 - intensity (5/N) sum)^power``. An unoccluded plane gives exactly 1.

    Example: ``v = sao(gbuffer, cam, samples=16)``.

    Args:
        inputs, camera: the G-buffer and its camera, as for :func:`jaxfx.effects.ssao.ssao`.
        params: a :class:`~jaxfx.effects.ssao.SAOParams` (default: its defaults).
        samples: spiral taps (1..4096).
        noise, key, softness: the noise pattern, its PRNG key and the smooth-comparison
            temperature, as for :func:`jaxfx.effects.ssao.ssao`.

    Returns:
        Visibility ``(H, W)`` in [0, 1] (1 = unoccluded, sky exactly 1), in the depth's dtype.

    Raises:
        TypeError, ValueError: as for :func:`jaxfx.effects.ssao.ssao` (counts out of range included).
    """
    fn = "sao"
    n = _core.check_count(fn, "samples", samples, 4096)
    setup = _core.setup(fn, inputs, camera, params, SAOParams, noise, key, softness)
    p, noise_planes = setup.params, setup.noise
    turns = _spiral_turns(n)
    alpha = (np.arange(n) + 0.5) / n
    theta = 2.0 * math.pi * alpha * turns
    taps = np.stack([alpha * np.cos(theta), alpha * np.sin(theta)], axis=-1)

    def tile(fr, c, s):
        dtype = fr.z.dtype
        r_px = fr.f / fr.z
        c, s = r_px * c, r_px * s
        floor = _numerics.tiny(dtype)

        def sample(k):
            ux, uy = _core.scalars(taps, k, dtype)

            def finish(q):
                vv = q.dx * q.dx + q.dy * q.dy + q.dz * q.dz
                vn = q.dx * fr.nx + q.dy * fr.ny + q.dz * fr.nz
                w = p.falloff(_numerics.safe_sqrt(vv, floor=floor))
                return w * _math.relu((vn - p.bias) / (vv + p.epsilon), softness)

            return _core.offset_pixels(fr, c * ux - s * uy, s * ux + c * uy), finish

        fetch = functools.partial(_core.fetch_many, fr)
        acc = _core.sum_samples(n, sample, fetch, jnp.zeros_like(fr.z), batched=_math.is_hard(softness))
        v = jnp.maximum(1.0 - p.intensity * (5.0 / n) * acc, 0.0)
        return _math.safe_pow(v, p.power)

    # batched tiles under vmap: its light samples gain more from sharing launches (_core.tiled)
    return _core.run(fn, setup, p.radius, tile, noise_planes.rotation(1.0), sequential_batch=False)
