"""Ground-truth-based AO (Jimenez et al. 2016, following XeGTAO 1.30): slice horizons and the
closed-form cosine-weighted integral.

A frame tile goes through four named steps: :func:`_view_vector`, :func:`_slice_planes`
(each slice's screen step and the normal's component in the slice), :func:`_march_horizons`
(the two horizon sines per slice) and :func:`_slice_integrals` (visibility of each slice
against its unoccluded value). See docs/ssao.md#estimators-and-defaults and
docs/references.md#ambient-occlusion.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _numerics
from jaxfx.camera import Camera
from jaxfx.effects.ssao import _core, _math, _noise
from jaxfx.effects.ssao.params import GTAOParams

__all__ = ["gtao"]

_GOLDEN = 0.6180339887498948482
_MIN_OFFSET_PX = 1.3  # XeGTAO's minimum sample offset, pixels


def gtao(
    inputs: Any,
    camera: Camera,
    params: GTAOParams | None = None,
    *,
    slices: int = 3,
    steps: int = 3,
    noise: str = "tile4",
    key: Any = None,
    softness: Any = 0.0,
) -> jax.Array:
    """Ground-truth-based AO (Jimenez et al. 2016, following XeGTAO 1.30): visibility (H, W).

    ``slices`` slice directions at ``pi (k + noise)/slices``; in each, ``steps`` samples per
    side at screen distance ``(((j + jitter)/steps)^power + 1.3/r_px) r_px`` (XeGTAO's step
    noise and minimum offset), snapped to pixels. Each side's horizon is the maximum over its
    samples of the elevation above the tangent plane ``sin e = (q - p).n/|q - p|``, lerped
    toward the tangent by the falloff, converted to the in-slice angle with
    ``sin(delta) = sin(e)/|n_p|`` (exact for in-slice points; planes stay exactly at their
    tangent). With ``gamma`` the projected-normal angle, ``h0 = gamma - pi/2 + delta0`` and
    ``h1 = gamma + pi/2 - delta1``, a slice contributes
    ``|n_p| (a(h0) + a(h1))``, ``a(h) = (cos gamma + 2 h sin gamma - cos(2h - gamma))/4``.
    The sum over slices is divided by the same sum for unoccluded horizons
    (``|n_p| (cos gamma + gamma sin gamma)`` per slice; XeGTAO divides by the slice count, of
    which this is the expectation): unoccluded planes give exactly 1 per pixel at any tilt.
    ``V = sat(V)^final_power``. With final power 1 and a hard falloff at R this estimates the
    cosine-weighted visibility of rays bounded by ``R = radius x radius_multiplier``.

    Example: ``v = gtao(gbuffer, cam, slices=3, steps=3)``.

    Args:
        inputs, camera: the G-buffer and its camera, as for :func:`jaxfx.effects.ssao.ssao`.
        params: a :class:`~jaxfx.effects.ssao.GTAOParams` (default: its defaults).
        slices: slice directions (1..64).
        steps: samples per side of a slice (1..1024).
        noise, key, softness: the noise pattern, its PRNG key and the smooth-comparison
            temperature, as for :func:`jaxfx.effects.ssao.ssao`.

    Returns:
        Visibility ``(H, W)`` in [0, 1] (1 = unoccluded, sky exactly 1), in the depth's dtype.

    Raises:
        TypeError, ValueError: as for :func:`jaxfx.effects.ssao.ssao` (counts out of range included).
    """
    fn = "gtao"
    n_slices = _core.check_count(fn, "slices", slices, 64)
    n_steps = _core.check_count(fn, "steps", steps, 1024)
    setup = _core.setup(fn, inputs, camera, params, GTAOParams, noise, key, softness)
    p, noise_planes, tan = setup.params, setup.noise, setup.tan_half_fov
    weight = _falloff_weight(p)
    angle = math.pi * np.arange(n_slices) / n_slices
    # in the compute dtype: numpy float64 scalars are not weakly typed and would widen float32 under x64
    turn = np.stack([np.cos(angle), np.sin(angle)], -1).astype(tan.dtype)
    step_distances = _gtao_step_distances(noise_planes, p.sample_distribution_power, n_slices, n_steps, tan.dtype)

    def tile(frame, c0, s0, jitter):
        r_px = frame.f / frame.z
        min_step = _MIN_OFFSET_PX * frame.z / frame.f  # the minimum offset, in units of r_px
        near2 = frame.near2()
        distance = step_distances(frame, jitter)
        view = _view_vector(frame)
        slice_planes = _slice_planes(frame, view, r_px, c0, s0, turn)
        sines = _march_horizons(frame, slice_planes, distance, min_step, near2, weight, n_steps, softness)
        occluded, unoccluded = _slice_integrals(view, slice_planes, sines)
        ok = unoccluded > 0
        vis = jnp.where(ok, occluded / jnp.where(ok, unoccluded, 1.0), 1.0)
        return _math.safe_pow(jnp.clip(vis, 0.0, 1.0), p.final_power)

    planes = noise_planes.rotation(0.5 / n_slices) + (noise_planes.b,)
    return _core.run(fn, setup, p.radius * p.radius_multiplier, tile, planes)


class _View(NamedTuple):
    """The unit view vector ``V = -p/|p|`` and the normal's component along it."""

    x: jax.Array
    y: jax.Array
    z: jax.Array
    n_dot_v_raw: jax.Array  # n.V, signed
    n_dot_v: jax.Array  # max(n.V, 0)


def _view_vector(frame: _core.Frame) -> _View:
    """The unit vector from each pixel's point to the camera, and ``n.V``."""
    inv_len, _ = _numerics.safe_rsqrt(
        frame.px * frame.px + frame.py * frame.py + frame.z * frame.z, floor=_numerics.tiny(frame.z.dtype)
    )
    vx, vy, vz = -frame.px * inv_len, -frame.py * inv_len, frame.z * inv_len
    n_dot_v_raw = frame.nx * vx + frame.ny * vy + frame.nz * vz
    return _View(vx, vy, vz, n_dot_v_raw, jnp.maximum(n_dot_v_raw, 0.0))


class _SlicePlane(NamedTuple):
    """One slice: the normal's component along the slice's in-plane direction ``o`` and the
    screen step (pixels per unit of radius, y down) of its direction."""

    n_dot_o: jax.Array
    step_x: jax.Array
    step_y: jax.Array


def _slice_planes(
    frame: _core.Frame, view: _View, r_px: jax.Array, c0: jax.Array, s0: jax.Array, turn: np.ndarray
) -> list[_SlicePlane]:
    """Slice ``k``: screen direction ``d = (c, s, 0)`` at angle ``pi (k + a) / slices`` (the
    noise angle turned by ``pi k / slices``); the slice plane is ``span(V, o)`` with ``o`` the
    unit part of ``d`` orthogonal to ``V``: ``|d - (d.V) V|^2 = 1 - (d.V)^2``, and ``n.o``
    follows without forming ``o``. ``r_px``: the screen radius (pixels)."""
    out = []
    for ck, sk in turn:
        c, s = c0 * ck - s0 * sk, s0 * ck + c0 * sk
        dv = c * view.x + s * view.y
        inv_o = jax.lax.rsqrt(jnp.maximum(1.0 - dv * dv, _math.FLOOR))
        n_dot_o = (frame.nx * c + frame.ny * s - dv * view.n_dot_v_raw) * inv_o
        out.append(_SlicePlane(n_dot_o, r_px * c, -r_px * s))
    return out


def _falloff_weight(p: GTAOParams) -> Any:
    """``weight(q, d2, inv) -> w``: the falloff of a fetched sample's distance ``|d'|``.

    With a constant zero thin-occluder compensation (the default, not traced) ``|d'| = |d|``
    is ``d2 / |d|`` from the elevation's inverse root (no root per sample); otherwise
    ``|d'|^2 = d2 + ((1 + thin)^2 - 1) dz^2``."""
    if _numerics.static_scalar(p.thin_occluder_compensation) == 0.0:
        return lambda q, d2, inv: p.falloff(d2 * inv)
    thick2 = jnp.square(1.0 + p.thin_occluder_compensation) - 1.0
    return lambda q, d2, inv: p.falloff(jnp.sqrt(jnp.maximum(d2 + thick2 * q.dz * q.dz, _math.FLOOR)))


def _march_horizons(
    frame: _core.Frame,
    slice_planes: list[_SlicePlane],
    distance: Any,
    min_step: jax.Array,
    near2: jax.Array,
    weight: Any,
    n_steps: int,
    softness: Any,
) -> tuple[jax.Array, ...]:
    """The horizon sines of every slice's two sides, ``(side -, side +) x slices``: the
    maximum over the steps of the falloff-weighted elevation sine (0 = the tangent plane).
    Step ``j`` of slice ``k`` sits at ``distance(k, j) + min_step`` screen radii. Every
    slice's two sides march together: one loop over steps, ``2 x slices`` maxima."""

    def step(j, maxima):
        ts = [distance(k, j) + min_step for k in range(len(slice_planes))]

        def pixels():  # from the step distances: evaluated inside the index buffer's cond and after it
            out = []
            for t, sp in zip(ts, slice_planes, strict=True):
                ox, oy = t * sp.step_x, t * sp.step_y
                for sign in (-1.0, 1.0):
                    out.append(_core.offset_pixels(frame, sign * ox, sign * oy))
            return out

        out = []
        for i, q in enumerate(_core.fetch_many(frame, pixels)):
            e, d2, inv = _core.elevation(frame, q, near2)
            out.append(_math.smax(weight(q, d2, inv) * e, maxima[i], softness))
        return tuple(out)

    zero = jnp.zeros_like(frame.z)
    return jax.lax.fori_loop(0, n_steps, step, (zero,) * (2 * len(slice_planes)))


def _slice_integrals(
    view: _View, slice_planes: list[_SlicePlane], sines: tuple[jax.Array, ...]
) -> tuple[jax.Array, jax.Array]:
    """``(sum of |n_p| (a(h0) + a(h1)), the same sum for unoccluded horizons)`` over slices.

    Per slice, with ``n_o = n.o`` and ``n_v = n.V`` (so ``|n_p| sin g = n_o``,
    ``|n_p| cos g = n_v``), ``u_i = sin(delta_i) = clip(max_i / |n_p|)`` and ``c_i = cos(delta_i)``:
    ``|n_p| (a(h0) + a(h1)) = (n_v (2 - u0^2 - u1^2) + n_o (2 g + d0 - d1 + u1 c1 - u0 c0)) / 2``
    with ``g = atan2(n_o, n_v)`` and ``d0 - d1 = atan2(u0 c1 - c0 u1, c0 c1 + u0 u1)``, both in
    the right half-plane; unoccluded, the slice gives ``n_v + g n_o``."""
    n_dot_v = view.n_dot_v
    occluded = unoccluded = jnp.zeros_like(n_dot_v)
    for k, sp in enumerate(slice_planes):
        a = sp.n_dot_o
        inv_pn = jax.lax.rsqrt(jnp.maximum(a * a + n_dot_v * n_dot_v, _math.FLOOR))
        u0 = jnp.clip(sines[2 * k] * inv_pn, 0.0, 1.0)
        u1 = jnp.clip(sines[2 * k + 1] * inv_pn, 0.0, 1.0)
        cos0 = jnp.sqrt(jnp.maximum(1.0 - u0 * u0, _math.FLOOR))
        cos1 = jnp.sqrt(jnp.maximum(1.0 - u1 * u1, _math.FLOOR))
        gamma, d01 = _math.atan2_right_pair(a, n_dot_v, u0 * cos1 - cos0 * u1, cos0 * cos1 + u0 * u1)
        occluded = occluded + 0.5 * (
            n_dot_v * (2.0 - u0 * u0 - u1 * u1) + a * (2.0 * gamma + d01 + u1 * cos1 - u0 * cos0)
        )
        unoccluded = unoccluded + (n_dot_v + gamma * a)
    return occluded, unoccluded


def _gtao_step_distances(noise_planes: _noise.Noise, power: jax.Array, n_slices: int, n_steps: int, dtype: Any) -> Any:
    """``step_of(frame_tile, jitter) -> distance(k, j)``: the distance (units of the screen
    radius, before the minimum offset) of step ``j`` of slice ``k``,
    ``((j + frac(b + (k + j steps) golden)) / steps)^power`` with XeGTAO's step noise.

    Tiled noise repeats every ``P`` pixels: with a traced power (a fit) the ``slices x steps x
    P^2`` distances are computed once per call and each step gathers its value from that
    small table. Key noise, and an integer power known while tracing (the default 2: a few
    multiplications, cheaper than XLA:CPU's element-by-element gather; gtao 1.12-1.15x at
    960x540), evaluate the power per pixel and step."""
    base = np.mod((np.arange(n_slices)[:, None] + np.arange(n_steps)[None, :] * n_steps) * _GOLDEN, 1.0)  # (k, j)
    if noise_planes.table is None or _numerics.static_int(power, 1, 8) is not None:
        tiled = noise_planes.table is not None

        def per_pixel(frame, b):
            def distance(k, j):
                jitter = b + jnp.asarray(base, dtype)[k, j]
                jitter = jitter - jnp.floor(jitter)  # frac (jnp.mod is a scalar call on CPU)
                d = _math.safe_pow((j.astype(dtype) + jitter) / n_steps, power)
                # tiled: rounded on its own as the table's value was (max(d, 0) = d keeps the
                # product out of a fused multiply-add with the offset added next)
                return jnp.maximum(d, 0.0) if tiled else d

            return distance

        return per_pixel
    cells = jnp.asarray(_noise.TABLES[noise_planes.table][1], dtype)  # (P, P) step jitter of each cell
    period = cells.shape[0]
    jitter = cells.reshape(1, 1, -1) + jnp.asarray(base[:, :, None], dtype)
    jitter = jitter - jnp.floor(jitter)
    steps = jnp.asarray(np.arange(n_steps)[None, :, None], dtype)
    table = _math.safe_pow((steps + jitter) / n_steps, power).reshape(-1)  # (k, j, cell) flat

    def tabled(frame, b):
        del b  # the table holds it
        cell = (frame.row.astype(jnp.int32) % period) * period + frame.col.astype(jnp.int32) % period

        def distance(k, j):
            return table.at[(k * n_steps + j) * period * period + cell].get(mode="promise_in_bounds")

        return distance

    return tabled
