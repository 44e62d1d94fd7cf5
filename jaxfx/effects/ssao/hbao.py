"""Horizon-based AO (Bavoil & Sainz 2008, NVIDIA SDK 10): horizon marches along screen directions.

See docs/ssao.md#estimators-and-defaults and docs/references.md#ambient-occlusion.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx.camera import Camera
from jaxfx.effects.ssao import _core, _math
from jaxfx.effects.ssao.params import HBAOParams

__all__ = ["hbao"]

_CHUNK = 8  # march steps whose depths are fetched together


def hbao(
    inputs: Any,
    camera: Camera,
    params: HBAOParams | None = None,
    *,
    directions: int = 8,
    steps: int = 6,
    noise: str = "tile4",
    key: Any = None,
    softness: Any = 0.0,
) -> jax.Array:
    """Horizon-based AO (Bavoil & Sainz 2008, NVIDIA SDK 10): visibility (H, W).

    Along ``directions`` screen directions (angle ``2 pi (k + noise)/D``) it marches
    ``steps`` pixel-snapped samples at ``(s + jitter) r_px/(steps + 1) + 1`` pixels. With
    elevations measured as ``sin e = (q - p).n / |q - p|`` (above the tangent plane, so flats
    are exactly unoccluded under nearest fetches) and the horizon starting at the tangent
    bias ``sin(angle_bias)``, every sample that rises above the horizon adds
    ``W(r) (sin e - sin h)`` and raises it (only samples with ``W > 0``, i.e. inside the
    radius). ``V = 1 - strength / (1 - sin(angle_bias)) mean_over_directions``.

    Example: ``v = hbao(gbuffer, cam, directions=8, steps=6)``.

    Args:
        inputs, camera: the G-buffer and its camera, as for :func:`jaxfx.effects.ssao.ssao`.
        params: a :class:`~jaxfx.effects.ssao.HBAOParams` (default: its defaults).
        directions: screen directions (1..1024).
        steps: samples per direction (1..1024).
        noise, key, softness: the noise pattern, its PRNG key and the smooth-comparison
            temperature, as for :func:`jaxfx.effects.ssao.ssao`.

    Returns:
        Visibility ``(H, W)`` in [0, 1] (1 = unoccluded, sky exactly 1), in the depth's dtype.

    Raises:
        TypeError, ValueError: as for :func:`jaxfx.effects.ssao.ssao` (counts out of range included).
    """
    fn = "hbao"
    nd = _core.check_count(fn, "directions", directions, 1024)
    ns = _core.check_count(fn, "steps", steps, 1024)
    setup = _core.setup(fn, inputs, camera, params, HBAOParams, noise, key, softness)
    p, noise_planes = setup.params, setup.noise
    sin_bias = jnp.sin(p.angle_bias)
    turn = np.stack([np.cos(2.0 * math.pi * np.arange(nd) / nd), np.sin(2.0 * math.pi * np.arange(nd) / nd)], -1)

    def tile(fr, c0, s0, b):
        dtype = fr.z.dtype
        step_px = (fr.f / fr.z) / (ns + 1)
        near2 = fr.near2()

        def direction(k, acc):
            # angle 2 pi (k + a) / D: the noise angle turned by the constant 2 pi k / D
            ck, sk = _core.scalars(turn, k, dtype)
            c, s = step_px * (c0 * ck - s0 * sk), -step_px * (s0 * ck + c0 * sk)  # screen y is down
            first = b + 1.0 / step_px  # (jitter + 1 px) in steps

            def march(first_step, count, carry):
                # ``count`` steps from ``first_step``: their depths fetched together (one index
                # buffer, one gather), then the horizon updated step by step
                horizon, ao = carry

                def pixels():  # evaluated inside the index buffer's cond and after it
                    dists = [(first_step + i).astype(dtype) + first for i in range(count)]
                    return [_core.offset_pixels(fr, d * c, d * s) for d in dists]

                for q in _core.fetch_many(fr, pixels):
                    e, d2, inv = _core.elevation(fr, q, near2)
                    w = p.falloff(d2 * inv)
                    ao = ao + w * _math.relu(e - horizon, softness)
                    horizon = jnp.where(w > 0, _math.smax(e, horizon, softness), horizon)
                return horizon, ao

            carry = (jnp.broadcast_to(sin_bias, fr.z.shape), jnp.zeros_like(fr.z))
            if not _math.is_hard(softness):  # a fit: one fetch per step (as _core.sum_samples)
                step = lambda j, cr: march(j, 1, cr)  # noqa: E731
                return acc + jax.lax.fori_loop(0, ns, step, carry, unroll=min(ns, _CHUNK))[1]
            chunks, rest = divmod(ns, _CHUNK)
            if chunks:
                carry = jax.lax.fori_loop(0, chunks, lambda i, cr: march(i * _CHUNK, _CHUNK, cr), carry)
            if rest:
                carry = march(jnp.asarray(chunks * _CHUNK, jnp.int32), rest, carry)
            return acc + carry[1]

        # checkpointed loop bodies: reverse mode recomputes a body from its carry instead of
        # stacking every sample's residual planes (hbao value_and_grad 1.17 s -> 0.2 s)
        acc = jax.lax.fori_loop(0, nd, jax.checkpoint(direction), jnp.zeros_like(fr.z))
        return 1.0 - p.strength / (1.0 - sin_bias) * (acc / nd)

    return _core.run(fn, setup, p.radius, tile, noise_planes.rotation(1.0 / nd) + (noise_planes.b,))
