"""Gaussian blur at reduced resolution: :func:`gaussian_downsampled` (docs/references.md#gaussian-blur)."""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxfx import _checks, texture
from jaxfx._numerics import compute_dtype, materialize
from jaxfx.effects.blur._kernels import GAUSSIAN_METHODS, SIGMA_FLOOR, check_sigma
from jaxfx.effects.blur._passes import gaussian_passes
from jaxfx.effects.blur._stencil import border_index, border_mode, check_cval, pixel_mask
from jaxfx.effects.blur.filters import gaussian
from jaxfx.effects.blur.kernels import default_radius

__all__ = ["gaussian_downsampled"]


def _upsample_variance(factor: int) -> float:
    """Mean variance (pixels^2) that bilinear upsampling by ``factor`` adds: output phase
    ``p`` lies ``a_p = frac((p + 0.5) / f - 0.5)`` of a low-res pixel past a sample, and
    a 2-tap lerp there has variance ``f^2 a_p (1 - a_p)``."""
    a = np.mod((np.arange(factor) + 0.5) / factor - 0.5, 1.0)
    return float(factor**2 * np.mean(a * (1 - a)))


def _reduced_sigma_floor(factor: int) -> float:
    """Smallest sigma the reduced path can reach: box + upsampling variance alone."""
    return math.sqrt((factor**2 - 1) / 12 + _upsample_variance(factor))


_RESIZE_WRAP = {"reflect": "mirror", "wrap": "repeat"}  # others upsample with clamp


def gaussian_downsampled(
    image: jax.Array,
    sigma: Any,
    *,
    factor: int = 2,
    radius: int | None = None,
    border: str = "reflect",
    method: str = "sampled",
    cval: Any = 0.0,
) -> jax.Array:
    """Approximate :func:`gaussian` for large ``sigma`` at reduced resolution: box-average
    ``factor x factor`` blocks, blur the small image, upsample bilinearly.

    The low-resolution blur has ``sigma_low = sqrt(sigma^2 - v_box - v_up) / factor`` (low-res
    pixels), where ``v_box = (f^2 - 1) / 12`` and ``v_up`` (0.75 for ``f = 2``) are the
    variances (full-res pixels^2) that the box and the bilinear upsampling add, so the total
    matches ``sigma``; ``sigma`` must exceed ``sqrt(v_box + v_up)`` (1.0 for ``f = 2``).
    ``radius`` counts *low-res* taps (default :func:`default_radius` of ``sigma_low``). Work
    drops by about ``factor^3`` (``factor^2`` fewer pixels, ``factor`` x fewer taps).
    Block ``k`` covers full-res pixels ``[k f, k f + f)`` (its centre maps to full-res index
    ``k f + (f - 1)/2``, docs/design.md#conventions); a size that ``f`` does not divide is first extended with
    ``border``. Upsampling (:func:`jaxfx.texture.resize` to the padded size, then cropped)
    wraps with ``mirror``/``repeat`` for ``reflect``/``wrap`` and clamps otherwise.

    Error against ``gaussian(image, sigma)`` (float64, 128 x 128, ``factor=2``, default
    radii, ``reflect``), as a fraction of the input's range: uniform white noise
    ``sigma=2``: max 0.044, RMS 0.011; ``sigma=4``: max 0.010, RMS 0.0028; ``sigma=8``: max
    0.0020, RMS 0.0006. A unit step edge: max 0.015 / 0.0037 / 0.0009 for ``sigma`` 2 / 4 / 8.
    Smooth content (wavelength 8 sigma): max 0.0071 / 0.0009 / 0.0001. So it pays from
    ``sigma`` about 4 on.

    Borders, so that every mode converges like the interior: ``reflect`` and ``wrap`` extend
    the block averages exactly (the edge is a block edge) when ``f`` divides the size.
    ``nearest`` and ``constant`` blur one block more on each side, the block means of the
    full-resolution extension (the edge rows' and columns' means, or ``cval``): the
    low-resolution mode continues it exactly and the outer half-blocks upsample against a
    computed neighbour. ``mirror``, and ``reflect`` / ``wrap`` on a size ``f`` does not divide,
    have no block-level equivalent: their edge strips are extended at full resolution as far
    as the low-resolution taps and the upsampling reach, ``(radius + 1) f`` pixels (when that
    is at most the image's smaller side; beyond it the block averages are extended by the
    mode). Max error of 256 x 262 noise (``factor=2``, ``sigma`` 8 / 32): 0.0026-0.0047 /
    0.0001-0.0004 for every mode; 37 x 51 noise at ``sigma=8``: 0.0018-0.0029 (the odd size's
    reflection about a padded edge had read 0.03).

    Args:
      image: ``(H, W)`` or ``(H, W, C)`` floating image.
      sigma: real scalar > the floor above; traced is allowed with ``radius`` (a traced sigma
        at or below the floor fails through :func:`equinox.error_if`, see
        :func:`gaussian_kernel`).
      factor: block size, a Python int >= 1 (1 is :func:`gaussian`); radius, border,
        method, cval: as :func:`gaussian` (radius in low-res taps).
    Returns:
      The image's shape and dtype (half precision computed in float32).
    Raises:
      ValueError: sigma at or below the floor, factor < 1, and :func:`gaussian`'s errors.
      TypeError: as :func:`gaussian`.
    """
    fn = "gaussian_downsampled"
    image = _checks.check_image(fn, image)
    mode = border_mode(fn, border)
    _checks.check_choice(fn, "method", method, GAUSSIAN_METHODS)
    check_cval(fn, cval)
    f = _checks.check_positive_int(fn, "factor", factor)
    s_val = check_sigma(fn, sigma)
    if f == 1:
        return gaussian(image, sigma, radius=radius, border=border, method=method, cval=cval)
    floor = _reduced_sigma_floor(f)
    if s_val is not None and s_val <= floor:
        raise ValueError(f"{fn}: sigma must be > {floor:.4g} for factor {f}, got {s_val}")
    out_dtype = image.dtype
    dtype = compute_dtype(out_dtype)
    image = image.astype(dtype)
    s = jnp.asarray(sigma).astype(dtype)
    if s_val is None:
        s = eqx.error_if(s, ~(s > floor), f"{fn}: sigma must be > {floor:.4g} for factor {f}")
    # sigma^2 finite: beyond 1e18 the low-res kernel is uniform already (3e38 had a NaN gradient)
    s = jnp.minimum(s, jnp.asarray(1e18, dtype))
    extra = jnp.asarray(floor**2, dtype)
    s_low = jnp.sqrt(jnp.maximum(jnp.square(s) - extra, jnp.asarray(SIGMA_FLOOR**2, dtype))) / f
    if radius is None:
        if s_val is None:
            raise ValueError(f"{fn}: radius must be given when sigma is traced, got radius=None")
        radius = default_radius(math.sqrt(s_val**2 - floor**2) / f)
    radius = _checks.check_positive_int(fn, "radius", radius)
    h, w = image.shape[:2]
    hl, wl = -(-h // f), -(-w // f)
    s_low_val = None if s_val is None else math.sqrt(s_val**2 - floor**2) / f

    def blur(a, m=mode):
        return gaussian_passes(fn, a, s_low, s_low_val, radius, m, method, cval, positive=True)

    # the image extended at full resolution, its edge strips' block means blurred with the
    # interior's and cropped, where no mode of the block averages continues the extension:
    if mode in ("nearest", "constant"):
        # one block more on each side: every block beyond it is the same (the edge pixel's
        # line, or cval), so the low-resolution mode continues it exactly, and the outer
        # half-blocks upsample towards a computed block where they had clamped
        margin, low_mode = f, mode
    elif mode == "mirror" or h % f or w % f:
        # mirror's extension is one pixel off the blocks, and an edge inside a block has none:
        # extended as far as the low-res taps and the upsampling reach (if the image is that big)
        margin, low_mode = (radius + 1) * f, "nearest"
        margin = margin if margin <= min(h, w) else 0
    else:
        margin = 0
    if margin:
        low = materialize(_extended_blocks(image, f, margin, mode, cval))
        up = texture.resize(blur(low, low_mode), (low.shape[0] * f, low.shape[1] * f))
        return up[margin : margin + h, margin : margin + w].astype(out_dtype)
    x = image
    for axis, n, n_pad in ((0, h, hl * f), (1, w, wl * f)):
        if n_pad > n:  # extend with the border mode up to a multiple of f
            x = jnp.concatenate([x, _border_pixels(x, n, n_pad, axis, mode, cval)], axis=axis)
    # in a buffer of its own: fused into the blur, the box was recomputed for every tap (the
    # reflect path at 1080p RGB, sigma 16, had taken 2x as long as with it)
    low = materialize(_box(x, f, 0, 1) * jnp.asarray(1.0 / f**2, dtype))
    up = texture.resize(blur(low), (hl * f, wl * f), filter="linear", wrap=_RESIZE_WRAP.get(mode, "clamp"))
    return up[:h, :w].astype(out_dtype)


def _extended_blocks(x: jax.Array, f: int, margin: int, mode: str, cval: Any) -> jax.Array:
    """Block means of ``x`` extended by ``mode`` (scipy's semantics) by ``margin`` pixels (a
    multiple of ``f``) before each axis and, after it, up to a multiple of ``f`` and
    ``margin`` more. Only the edge strips are extended at full resolution; the whole blocks
    inside are averaged where they lie (an extension of the whole image, a copy fused into the
    box, had made the blur 1.6x slower)."""
    h, w = x.shape[:2]

    def pieces(n: int) -> list[tuple[int, int]]:
        inner = n - n % f
        return [(-margin, 0), (0, inner), (inner, -(-n // f) * f + margin)]

    rows = []
    for r0, r1 in pieces(h):
        if r1 <= r0:
            continue
        band = _border_pixels(x, r0, r1, 0, mode, cval)
        cols = [_box(_border_pixels(band, c0, c1, 1, mode, cval), f, 0, 1) for c0, c1 in pieces(w) if c1 > c0]
        rows.append(jnp.concatenate(cols, axis=1) if len(cols) > 1 else cols[0])
    low = jnp.concatenate(rows, axis=0) if len(rows) > 1 else rows[0]
    return low * jnp.asarray(1.0 / f**2, x.dtype)


def _border_pixels(a: jax.Array, lo: int, hi: int, axis: int, mode: str, cval: Any) -> jax.Array:
    """Pixels ``lo .. hi - 1`` of ``a`` along ``axis``, those outside extended by ``mode``."""
    n = a.shape[axis]
    if 0 <= lo and hi <= n:
        return lax.slice_in_dim(a, lo, hi, axis=axis)
    idx, inside = border_index(np.arange(lo, hi), n, mode)
    out = jnp.take(a, jnp.asarray(idx, jnp.int32), axis=axis, mode="clip")
    if not inside.all():
        keep = jnp.asarray(pixel_mask(inside, 1, axis, a.ndim))
        out = jnp.where(keep, out, jnp.asarray(cval).astype(a.dtype))
    return out


def _box(x: jax.Array, f: int, *axes: int) -> jax.Array:
    """Sums of ``f`` consecutive pixels along ``axes`` (0 and/or 1; sizes multiples of ``f``):
    strided slices along rows, a reshape along columns (no reduction over a small inner axis)."""
    for axis in axes:
        n = x.shape[axis] // f
        if axis == 0:
            x = sum(lax.slice_in_dim(x, p, n * f, stride=f, axis=0) for p in range(f))
        else:
            x = x.reshape(x.shape[:1] + (n, f) + x.shape[2:])
            x = sum(lax.index_in_dim(x, p, axis=2, keepdims=False) for p in range(f))
    return x
