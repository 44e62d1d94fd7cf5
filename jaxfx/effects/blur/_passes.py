"""The correlation passes behind :func:`~jaxfx.effects.blur.separable` and
:func:`~jaxfx.effects.blur.gaussian`, after their checks (package-private;
docs/performance.md#separable-filters-and-fusion, docs/performance.md#compile-time).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxfx import _checks
from jaxfx._numerics import compute_dtype
from jaxfx.effects.blur._kernels import fold, folded_gaussian, sigma_array
from jaxfx.effects.blur._stencil import Tap, border_index, commutes, pixel_mask, stencil, take_pixels, two_pass
from jaxfx.effects.blur.kernels import default_radius

__all__ = ["separable_passes", "gaussian_passes"]

# Kernels of more taps than this each side run as a loop over the taps (one program whatever
# the radius) instead of unrolled shifted slices (compile time grows with the unrolled count).
_UNROLL_RADIUS = 32


def _taps_pass(x, w, cval, *, axis: int, unit: int, mode: str, symmetric: bool, pad_rows: int = 0, padded: int = 0):
    """Correlate ``x`` with the 1D kernel ``w`` along ``axis`` (pixels of ``unit`` entries)."""
    r = (w.shape[0] - 1) // 2
    if r > _UNROLL_RADIUS:
        return _loop_pass(x, w, cval, axis=axis, unit=unit, mode=mode, pad_rows=pad_rows, padded=padded)

    def combine(tap: Tap) -> jax.Array:
        if symmetric:  # w[r - k] == w[r + k]: one multiply per pair of taps
            acc = w[r] * tap(0)[0]
            for k in range(1, r + 1):
                acc = acc + w[r + k] * (tap(-k)[0] + tap(k)[0])
            return acc
        acc = w[0] * tap(-r)[0]
        for k in range(-r + 1, r + 1):
            acc = acc + w[r + k] * tap(k)[0]
        return acc

    return stencil([x], [unit], axis, r, mode, [cval], combine, pad_rows=pad_rows, padded=padded)


def _loop_pass(x, w, cval, *, axis: int, unit: int, mode: str, pad_rows: int = 0, padded: int = 0):
    """:func:`_taps_pass` for long kernels: the border-extended axis is gathered once and a
    ``fori_loop`` adds one shifted slice per tap, so the program is the same for every radius
    (docs/performance.md#compile-time). Spare rows are honoured as :func:`stencil` does."""
    if padded:
        x = lax.slice_in_dim(x, padded, x.shape[-2] - padded, axis=-2)
    ax = axis % x.ndim
    r = (w.shape[0] - 1) // 2
    n = x.shape[ax] // unit
    idx, inside = border_index(np.arange(-r, n + r), n, mode)
    xp = take_pixels(x, idx, unit, ax)
    if not inside.all():
        keep = jnp.asarray(pixel_mask(inside, unit, ax, x.ndim))
        xp = jnp.where(keep, xp, jnp.asarray(cval).astype(x.dtype))

    def body(k, acc):
        return acc + w[k] * lax.dynamic_slice_in_dim(xp, k * unit, n * unit, axis=ax)

    out = lax.fori_loop(0, 2 * r + 1, body, jnp.zeros_like(x))
    if pad_rows:
        zero = jnp.zeros(out.shape[:-2] + (pad_rows, out.shape[-1]), out.dtype)
        out = jnp.concatenate([zero, out, zero], axis=-2)
    return out


def separable_passes(image, kx, ky, mode, cval, sym_x, sym_y):
    """The two passes of :func:`separable` in ``image``'s dtype, each kernel folded first
    (:func:`fold`) so that no pass has more taps than its axis can tell apart."""
    kx, ky = fold(kx, image.shape[1], mode), fold(ky, image.shape[0], mode)
    cv = jnp.asarray(cval).astype(image.dtype)
    px = functools.partial(_taps_pass, mode=mode, symmetric=sym_x)
    py = functools.partial(_taps_pass, mode=mode, symmetric=sym_y)
    r_x = (kx.shape[0] - 1) // 2
    return two_pass(image, px, py, (kx, cv), (ky, cv), r_x, y_first=commutes(mode, cval))


def gaussian_passes(fn, image, sigma, s_val, radius, mode, method, cval, *, positive=False):
    """:func:`gaussian` after its checks: per-axis folded kernels, computed in float32 for
    half precision. ``positive``: a traced sigma is > 0 by construction (no runtime check)."""
    r = default_radius(s_val) if radius is None else _checks.check_positive_int(fn, "radius", radius)
    cd = compute_dtype(image.dtype)

    def kernels(s):
        kx = folded_gaussian(s, s_val, r, image.shape[1], mode, method)
        ky = kx if image.shape[0] == image.shape[1] else folded_gaussian(s, s_val, r, image.shape[0], mode, method)
        return kx, ky

    if s_val is not None:  # constants of the program (evaluated now, not by XLA)
        with jax.ensure_compile_time_eval():
            kx, ky = kernels(sigma_array(fn, s_val, s_val, cd))
    else:
        kx, ky = kernels(sigma_array(fn, sigma, 1.0 if positive else None, cd))
    return separable_passes(image.astype(cd), kx, ky, mode, cval, True, True).astype(image.dtype)
