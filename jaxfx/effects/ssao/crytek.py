"""Crytek SSAO (Mittring 2007, CryEngine 2): sphere samples tested against depth alone.

See docs/ssao.md#estimators-and-defaults and docs/references.md#ambient-occlusion.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx.camera import Camera
from jaxfx.effects.ssao import _core, _math
from jaxfx.effects.ssao.params import CrytekParams

__all__ = ["crytek"]


def _crytek_kernel(n: int) -> np.ndarray:
    """Mittring's kernel: cube-corner directions with lengths growing by ``1 + 2.4/n`` per
    sample (normalised so the last is 1); each ring of 8 turned by a further 90/rings deg."""
    corners = np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    corners /= math.sqrt(3.0)
    growth = 1.0 + 2.4 / n
    rings = -(-n // 8)
    out = np.zeros((n, 3))
    for k in range(n):
        c = corners[k % 8]
        a = (k // 8) * (0.5 * math.pi / rings)
        d = np.array([c[0] * math.cos(a) - c[1] * math.sin(a), c[0] * math.sin(a) + c[1] * math.cos(a), c[2]])
        out[k] = d * growth ** (k + 1 - n)
    return out


def crytek(
    inputs: Any,
    camera: Camera,
    params: CrytekParams | None = None,
    *,
    samples: int = 16,
    noise: str = "tile4",
    key: Any = None,
    softness: Any = 0.0,
) -> jax.Array:
    """Crytek SSAO (Mittring 2007): visibility (H, W) in [0, 1] from depth only.

    ``samples`` points on a view-space sphere of ``params.radius`` around each pixel
    (Mittring's cube-corner kernel with growing lengths, rotated about the view axis per
    pixel by the noise) are projected; a sample is accessible when the scene depth there is
    behind it. The range check pulls each sample toward 1/2 by
    ``1 - falloff((z_p - z_s)_+ / z_s)``; ``A = mean``, ``AO = sat(A + contrast A^2)``.
    Normals are not used (a GBuffer's are ignored). Flat surfaces come out grey: exactly
    0.75 facing the camera, about 0.75 tilted (docs/references.md#ambient-occlusion, "grey flats").

    Example: ``v = crytek(depth, cam)``.

    Args:
        inputs, camera: the G-buffer and its camera, as for :func:`jaxfx.effects.ssao.ssao`.
        params: a :class:`~jaxfx.effects.ssao.CrytekParams` (default: its defaults).
        samples: sphere samples (1..4096).
        noise, key, softness: the noise pattern, its PRNG key and the smooth-comparison
            temperature, as for :func:`jaxfx.effects.ssao.ssao`.

    Returns:
        Visibility ``(H, W)`` in [0, 1] (1 = unoccluded, sky exactly 1), in the depth's dtype.

    Raises:
        TypeError, ValueError: as for :func:`jaxfx.effects.ssao.ssao` (counts out of range included).
    """
    fn = "crytek"
    n = _core.check_count(fn, "samples", samples, 4096)
    setup = _core.setup(fn, inputs, camera, params, CrytekParams, noise, key, softness, normals=False)
    p, noise_planes = setup.params, setup.noise
    kernel = _crytek_kernel(n)

    def tile(fr, c, s):
        dtype = fr.z.dtype
        fc, fs = fr.f * c, fr.f * s
        sx0, sy0 = fr.f * fr.px, fr.f * fr.py

        def sample(k):
            kx, ky, kz = _core.scalars(kernel, k, dtype)
            point = (sx0 + (kx * fc - ky * fs), sy0 + (kx * fs + ky * fc), fr.z - kz)

            def finish(fetched):
                zs = fetched[0]
                # accessible when the scene is behind the sample: zs > z - kz, written as a
                # difference of depths so it holds where z - kz rounds to z (far in radius units)
                vis = _math.step((zs - fr.z) + kz, softness)
                w = p.falloff(jnp.maximum(fr.z - zs, 0.0) / zs)
                return 0.5 + w * (vis - 0.5)

            return point, finish

        fetch = functools.partial(_core.fetch_projected_many, fr)
        big_a = _core.sum_samples(n, sample, fetch, jnp.zeros_like(fr.z), batched=_math.is_hard(softness)) / n
        return big_a + p.contrast * big_a * big_a

    # batched tiles under vmap: its light samples gain more from sharing launches (_core.tiled)
    return _core.run(fn, setup, p.radius, tile, noise_planes.rotation(1.0), sequential_batch=False)
