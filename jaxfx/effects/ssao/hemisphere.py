"""Normal-oriented hemisphere SSAO (Chapman 2013 / LearnOpenGL), with the normal comparison.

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
from jaxfx.effects.ssao.params import HemisphereParams

__all__ = ["hemisphere"]


def _radical_inverse(i: np.ndarray, base: int) -> np.ndarray:
    """Van der Corput radical inverse of non-negative integers ``i`` in ``base``."""
    i = np.asarray(i, np.int64).copy()
    out = np.zeros(i.shape, np.float64)
    scale = 1.0 / base
    while np.any(i > 0):
        out += (i % base) * scale
        i //= base
        scale /= base
    return out


def _hemisphere_kernel(n: int) -> np.ndarray:
    """Tangent-space kernel (n, 3): cosine-distributed directions on a Fibonacci spiral,
    lengths ``lerp(0.1, 1, v^2)`` (Chapman's clustering toward the centre) with ``v`` the
    base-2 radical inverse of ``k + 1`` (decorrelated from the direction)."""
    k = np.arange(n)
    u = (k + 0.5) / n
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(u)
    d = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - u)], axis=-1)
    v = _radical_inverse(k + 1, 2)
    return d * (0.1 + 0.9 * v * v)[:, None]


def hemisphere(
    inputs: Any,
    camera: Camera,
    params: HemisphereParams | None = None,
    *,
    samples: int = 16,
    noise: str = "tile4",
    key: Any = None,
    softness: Any = 0.0,
) -> jax.Array:
    """Normal-oriented hemisphere SSAO (Chapman 2013 / LearnOpenGL): visibility (H, W).

    ``samples`` kernel points in the hemisphere of ``params.radius`` around the normal
    (rotated per pixel about the normal by the noise) are projected and the depth there is
    fetched. A sample is occluded when the fetched surface is in front of it by more than
    ``bias R`` *and* the fetched point is above the receiver's tangent plane by more than
    ``bias R`` (the normal comparison: planes never occlude themselves); it counts with the
    range-check weight ``falloff(|z_p - z_s| / R)``. ``V = (1 - mean)^power``.
    An unoccluded plane gives exactly 1 at any angle.

    Example: ``v = hemisphere(gbuffer, cam, HemisphereParams(radius=0.3))``.

    Args:
        inputs, camera: the G-buffer and its camera, as for :func:`jaxfx.effects.ssao.ssao`.
        params: a :class:`~jaxfx.effects.ssao.HemisphereParams` (default: its defaults).
        samples: kernel points (1..4096).
        noise, key, softness: the noise pattern, its PRNG key and the smooth-comparison
            temperature, as for :func:`jaxfx.effects.ssao.ssao`.

    Returns:
        Visibility ``(H, W)`` in [0, 1] (1 = unoccluded, sky exactly 1), in the depth's dtype.

    Raises:
        TypeError, ValueError: as for :func:`jaxfx.effects.ssao.ssao` (counts out of range included).
    """
    fn = "hemisphere"
    n = _core.check_count(fn, "samples", samples, 4096)
    setup = _core.setup(fn, inputs, camera, params, HemisphereParams, noise, key, softness)
    p, noise_planes = setup.params, setup.noise
    kernel = _hemisphere_kernel(n)

    def tile(fr, c, s):
        dtype = fr.z.dtype
        (tx, ty, tz), (bx, by, bz) = _core.tangent_frame(fr, c, s)
        f = fr.f
        # screen numerators (f x, f y) and depth of p and of the three kernel axes
        sx0, sy0 = f * fr.px, f * fr.py
        axes = ((f * tx, f * ty, -tz), (f * bx, f * by, -bz), (f * fr.nx, f * fr.ny, -fr.nz))
        dot_a, dot_b, dot_c, pn = fr.pixel_dot()
        pn = pn + p.bias

        def sample(k):
            kx, ky, kz = _core.scalars(kernel, k, dtype)
            (ax, ay, ad), (bx_, by_, bd), (nx_, ny_, nd) = axes
            sx = sx0 + kx * ax + ky * bx_ + kz * nx_
            sy = sy0 + kx * ay + ky * by_ + kz * ny_
            dk = kx * ad + ky * bd + kz * nd  # sample depth minus the pixel's

            def finish(fetched):
                zs, row, col = fetched
                above = zs * (col * dot_a - row * dot_b + dot_c) - pn  # (q - p).n - bias
                dz = fr.z - zs
                # in front of the sample by more than the bias: a difference of depths, so it
                # holds where z + dk rounds to z (far in radius units)
                occ = _math.both_positive(dz + (dk - p.bias), above, softness)
                return occ * p.falloff(jnp.abs(dz))

            return (sx, sy, fr.z + dk), finish

        fetch = functools.partial(_core.fetch_projected_many, fr)
        acc = _core.sum_samples(n, sample, fetch, jnp.zeros_like(fr.z), batched=_math.is_hard(softness))
        return _math.safe_pow(jnp.maximum(1.0 - acc / n, 0.0), p.power)

    return _core.run(fn, setup, p.radius, tile, noise_planes.rotation(1.0))
