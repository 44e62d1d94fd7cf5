"""Gaussian kernels, separable filtering and linear-sampling tap plans (docs/references.md#gaussian-blur).

Conventions, stated once:

* Images are ``(H, W)`` or ``(H, W, C)``, floating point, channels last; the output has the
  input's shape and dtype. Kernels are 1D arrays of odd length ``2r + 1`` (``r`` = radius in
  pixels), cast to the image dtype.
* Filtering is *correlation*, as :func:`scipy.ndimage.correlate1d`:
  ``out[i] = sum_k w[k + r] x[i + k]`` for ``k = -r..r`` (the same as convolution for the
  symmetric Gaussian). :func:`separable` is the X pass (along columns) followed by the
  Y pass (along rows), as the two-pass shader does. (Inside, the Y pass runs first wherever
  the two orders are the same operation, i.e. every border except ``constant`` with a
  non-zero ``cval``: results differ from X-then-Y by float rounding only.)
* Border modes (``border=``), scipy's names first, default ``"reflect"`` (scipy's default):

  ========================  =======================================  =====================
  name                      extension of ``a b c d``                 same as
  ========================  =======================================  =====================
  ``reflect``               ``c b a | a b c d | d c b``              GL MIRRORED_REPEAT
  ``mirror``                ``d c b | a b c d | c b a``              OpenCV BORDER_REFLECT_101
  ``nearest``               ``a a a | a b c d | d d d``              GL CLAMP_TO_EDGE
  ``wrap``                  ``b c d | a b c d | a b c``              GL REPEAT
  ``constant``              ``k k k | a b c d | k k k`` (``cval``)   GL CLAMP_TO_BORDER
  ========================  =======================================  =====================

  GL aliases are accepted under their *own* names: ``mirrored_repeat`` (= ``reflect``),
  ``repeat`` (= ``wrap``), ``clamp_to_edge`` and ``clamp`` (= ``nearest``),
  ``clamp_to_border`` and ``border`` (= ``constant``). Note the clash this avoids:
  :mod:`jaxfx.texture` calls GL MIRRORED_REPEAT ``"mirror"``, while here ``"mirror"`` keeps
  scipy's meaning (the edge pixel is *not* repeated). Kernels longer than the image keep
  extending periodically, as scipy does.

Performance (docs/performance.md): taps are shifted slices (no ``conv_general_dilated``), an
``(H, W, C)`` image is viewed as ``H x (W C)`` so horizontal taps are shifts by ``k C``, and
only the ``r`` border pixels at each end take a small gathered block. The first pass writes
two spare rows, so the horizontal pass runs on the flattened rows (XLA:CPU will not fuse a
concatenation along the minor axis) and rewrites its ``r`` end columns in place. The
intermediate between the passes is forced into its own buffer
(:func:`jaxfx.effects._fusion.own_buffer`), so XLA cannot fuse the first pass into every tap of
the second. At 1080p float32 the 9-tap blur is
two loop fusions over the image and nothing else (scripts/bench_blur.py has the timings).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.special import erf, erfc

from jaxfx import _checks, texture
from jaxfx._numerics import compute_dtype, concrete
from jaxfx.effects._fusion import own_buffer

__all__ = [
    "BORDERS",
    "GAUSSIAN_METHODS",
    "default_radius",
    "gaussian_kernel",
    "separable",
    "gaussian",
    "linear_taps",
    "separable_linear",
    "gaussian_downsampled",
]

SCIPY_BORDERS = ("reflect", "mirror", "nearest", "wrap", "constant")
GL_ALIASES = {
    "mirrored_repeat": "reflect",
    "repeat": "wrap",
    "clamp_to_edge": "nearest",
    "clamp": "nearest",
    "clamp_to_border": "constant",
    "border": "constant",
}
BORDERS = SCIPY_BORDERS + tuple(GL_ALIASES)
GAUSSIAN_METHODS = ("sampled", "integrated")

# scipy-name -> jaxfx.texture wrap name, for the modes jaxfx.texture.wrap_index implements
_TEXTURE_WRAP = {"reflect": "mirror", "wrap": "repeat", "nearest": "clamp", "constant": "border"}
# Below this sigma every off-centre weight of a kernel is exactly 0 in float32 and float64
# (sampled: exp(-1 / (2 * 0.01**2)) = exp(-5000); integrated: erfc(0.5 / (0.01 * sqrt 2)) =
# erfc(35.4), below the smallest float64), so flooring sigma here keeps 1/sigma**2 and
# d/dsigma finite for any positive sigma without changing a single weight.
_SIGMA_FLOOR = 0.01
# Kernels of more taps than this each side run as a loop over the taps (one program whatever
# the radius) instead of unrolled shifted slices (compile time grows with the unrolled count).
_UNROLL_RADIUS = 32
# Above this radius a folded Gaussian's tails are summed in closed form, not tap by tap.
_DIRECT_RADIUS = 2**22


# ---------------------------------------------------------------------------- borders


def _border_mode(fn: str, border: str) -> str:
    """The scipy name of ``border`` (a scipy name or one of the GL aliases)."""
    _checks.check_choice(fn, "border", border, BORDERS)
    return GL_ALIASES.get(border, border)


def _border_index(i: np.ndarray, n: int, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Static source indices in ``[0, n)`` of (possibly outside) pixel indices ``i``, and
    whether each is inside (False only for ``constant`` taps outside the image)."""
    i = np.asarray(i, np.int64)
    if mode == "mirror":  # scipy 'mirror' (reflect-101): period 2n - 2
        if n == 1:
            return np.zeros_like(i), np.ones(i.shape, bool)
        m = np.mod(i, 2 * n - 2)
        return np.where(m < n, m, 2 * n - 2 - m), np.ones(i.shape, bool)
    with jax.ensure_compile_time_eval():
        idx, inside = texture.wrap_index(jnp.asarray(i, jnp.int32), n, wrap=_TEXTURE_WRAP[mode])
    return np.asarray(idx), np.asarray(inside)


def _take_pixels(a: jax.Array, idx: np.ndarray, unit: int, axis: int) -> jax.Array:
    """Pixels ``idx`` (static) of ``a`` along ``axis``, where one pixel is ``unit``
    consecutive entries of that axis."""
    ax = axis % a.ndim
    n = a.shape[ax] // unit
    split = a.shape[:ax] + (n, unit) + a.shape[ax + 1 :]
    got = jnp.take(a.reshape(split), jnp.asarray(idx, jnp.int32), axis=ax, mode="clip")
    return got.reshape(a.shape[:ax] + (len(idx) * unit,) + a.shape[ax + 1 :])


def _pixel_mask(mask: np.ndarray, unit: int, axis: int, ndim: int) -> np.ndarray:
    """A per-pixel mask (m,) spread to ``unit`` entries per pixel, shaped to broadcast
    along ``axis`` of a rank-``ndim`` array."""
    ax = axis % ndim
    shape = [1] * ndim
    shape[ax] = len(mask) * unit
    return np.repeat(mask, unit).reshape(shape)


Tap = Callable[[int], tuple[jax.Array, ...]]


def _shifted(blocks: Sequence[jax.Array], units: Sequence[int], axis: int, start: int, length: int) -> Tap:
    """``tap(k)``: pixels ``[start + k, start + k + length)`` of every block along ``axis``."""

    def tap(k: int) -> tuple[jax.Array, ...]:
        return tuple(
            lax.slice_in_dim(b, (start + k) * u, (start + k + length) * u, axis=axis)
            for b, u in zip(blocks, units, strict=False)
        )

    return tap


def _edge(arrays, units, axis, r, mode, cvals, combine, lo: int, hi: int) -> jax.Array:
    """Output pixels ``[lo, hi)`` of a stencil, from a small block gathered with ``mode``."""
    n = arrays[0].shape[axis] // units[0]
    idx, inside = _border_index(np.arange(lo - r, hi + r), n, mode)
    blocks = []
    for a, u, cv in zip(arrays, units, cvals, strict=False):
        b = _take_pixels(a, idx, u, axis)
        if not inside.all():
            keep = jnp.asarray(_pixel_mask(inside, u, axis, a.ndim))
            b = jnp.where(keep, b, jnp.asarray(cv).astype(b.dtype))
        blocks.append(b)
    return combine(_shifted(blocks, units, axis, r, hi - lo))


def _stencil(
    arrays: Sequence[jax.Array],
    units: Sequence[int],
    axis: int,
    radius: int,
    mode: str,
    cvals: Sequence[Any],
    combine: Callable[[Tap], jax.Array],
    *,
    pad_rows: int = 0,
    padded: int = 0,
) -> jax.Array:
    """A 1D stencil of radius ``radius`` along ``axis``: -2 (rows) or -1 (columns).

    ``arrays`` share the pixel count ``n`` along ``axis`` (array ``a`` holds ``units[a]``
    entries per pixel there). ``combine(tap)`` builds the output over a range of pixels,
    where ``tap(k)`` returns every array shifted by ``k`` pixels (``|k| <= r``) over that
    range, extended past the image with ``mode`` (``constant`` taps take ``cvals[a]``).
    The interior comes from plain shifted slices; only the ``r`` pixels at each end read a
    small gathered block.

    Rows (``axis=-2``): the pieces are joined along the rows (XLA fuses that), and
    ``pad_rows`` zero rows are added above and below the output.
    Columns (``axis=-1``): XLA:CPU never fuses a concatenation along the minor axis (it
    would copy the whole output once more), so when the arrays carry ``padded`` spare rows
    above and below the image (what a ``pad_rows`` pass leaves) the interior is computed on
    the flattened rows, one slice per tap running across row ends, and the ``r`` pixels at
    each end of every row are then recomputed and written in place. Without spare rows it
    falls back to the concatenation.
    """
    n = arrays[0].shape[axis] // units[0]
    r = radius
    edge = functools.partial(_edge, arrays, units, axis, r, mode, cvals, combine)
    if axis == -1 and padded:
        rows = arrays[0].shape[-2] - 2 * padded
        if r == 0 or n <= 2 * r or padded * n < r:
            image_rows = [lax.slice_in_dim(a, padded, padded + rows, axis=-2) for a in arrays]
            return _stencil(image_rows, units, axis, r, mode, cvals, combine)

        def columns(*padded_arrays):
            flats = [a.reshape(a.shape[:-2] + (-1,)) for a in padded_arrays]

            def flat_tap(k: int) -> tuple[jax.Array, ...]:
                out = []
                for f, a, u in zip(flats, padded_arrays, units, strict=False):
                    m = a.shape[-1]
                    start = padded * m + k * u
                    piece = lax.slice_in_dim(f, start, start + rows * m, axis=-1)
                    out.append(piece.reshape(a.shape[:-2] + (rows, m)))
                return tuple(out)

            inner = [lax.slice_in_dim(a, padded, padded + rows, axis=-2) for a in padded_arrays]
            ends = functools.partial(_edge, inner, units, axis, r, mode, cvals, combine)
            # ``whole`` is right inside each row, wrong within r pixels of its ends
            return combine(flat_tap), ends(0, r), ends(n - r, n)

        # the arrays in a buffer (each tap reads them), then ``whole`` in one: written in
        # place only while it is a buffer; fused into the update, XLA would evaluate it
        # element by element under the update's test
        whole, left, right = own_buffer(columns, *arrays)
        return own_buffer(_write_ends, whole, left, right, in_place=True)
    if r == 0:
        parts = [combine(_shifted(arrays, units, axis, 0, n))]
    elif n <= 2 * r:
        parts = [edge(0, n)]
    else:  # output pixels [0, r), [r, n - r), [n - r, n)
        parts = [edge(0, r), combine(_shifted(arrays, units, axis, r, n - 2 * r)), edge(n - r, n)]
    if pad_rows:
        shape = parts[0].shape[:-2] + (pad_rows, parts[0].shape[-1])
        zero = jnp.zeros(shape, parts[0].dtype)
        parts = [zero] + parts + [zero]
    return parts[0] if len(parts) == 1 else jnp.concatenate(parts, axis=axis)


def _write_ends(whole: jax.Array, left: jax.Array, right: jax.Array) -> jax.Array:
    """``whole`` with its first and last columns replaced by ``left`` and ``right``."""
    zeros = (0,) * (whole.ndim - 1)
    whole = lax.dynamic_update_slice(whole, left, zeros + (0,))
    return lax.dynamic_update_slice(whole, right, zeros + (whole.shape[-1] - right.shape[-1],))


# ---------------------------------------------------------------------------- checks


def _check_kernel(fn: str, name: str, kernel: Any, dtype: Any) -> jax.Array:
    kernel = _checks.as_array(fn, name, kernel)
    shape = tuple(np.shape(kernel))
    if len(shape) != 1:
        raise ValueError(f"{fn}: {name} must be a 1D array of odd length 2r+1, got shape {shape}")
    if shape[0] % 2 == 0:
        raise ValueError(f"{fn}: {name} must have odd length 2r+1, got length {shape[0]}")
    kd = jnp.result_type(kernel)
    if not (jnp.issubdtype(kd, jnp.floating) or jnp.issubdtype(kd, jnp.integer)):
        raise TypeError(f"{fn}: {name} must be real (floating or integer), got {kd}")
    return jnp.asarray(kernel).astype(dtype)


def _is_symmetric(kernel: Any) -> bool:
    """True when ``kernel`` is concrete and exactly symmetric (then pairs share a multiply)."""
    k = concrete(kernel)
    return k is not None and bool(np.array_equal(k, k[::-1]))


def _check_sigma(fn: str, sigma: Any) -> float | None:
    """Validate ``sigma`` (a positive real scalar); return it as a float when it is concrete."""
    s = _checks.real_scalar(fn, "sigma", sigma)
    if s is None:
        return None
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"{fn}: sigma must be a finite number > 0, got {s}")
    return s


def _check_cval(fn: str, cval: Any) -> None:
    """``cval`` (the value outside the image for ``constant``) must be a real scalar."""
    if isinstance(cval, jax.core.Tracer):
        if np.ndim(cval) != 0:
            raise ValueError(f"{fn}: cval must be a scalar, got shape {np.shape(cval)}")
        return
    _checks.real_scalar(fn, "cval", cval)


# ---------------------------------------------------------------------------- folding


def _fold_radius(n: int, mode: str) -> int:
    """The most taps each side a kernel needs on an axis of ``n`` pixels with ``mode``:
    the extension repeats with period ``P`` (``reflect`` 2n, ``mirror`` 2n - 2, ``wrap`` n)
    or is constant beyond the edge pixel (``nearest``: n - 1; ``constant``: n, where every
    tap is ``cval``), so longer kernels fold onto this many taps without changing a value."""
    if mode == "reflect":
        return n
    if mode == "mirror":
        return max(n - 1, 0)
    if mode == "wrap":
        return n // 2
    return n - 1 if mode == "nearest" else n


def _fold(w: jax.Array, n: int, mode: str) -> jax.Array:
    """Kernel ``w`` (length 2r+1) folded onto ``2R + 1`` taps, ``R = _fold_radius(n, mode)``,
    with the same result on an axis of ``n`` pixels (a symmetric kernel stays symmetric).

    Periodic modes sum the weights of taps ``k`` that are equal modulo the period (for an
    even period the tap half a period away is split between ``-R`` and ``R``); ``nearest``
    and ``constant`` add every weight beyond ``R`` onto the outermost tap. Static slices and
    reshapes only: the program does not grow with ``r``."""
    r = (w.shape[0] - 1) // 2
    big_r = _fold_radius(n, mode)
    if r <= big_r:
        return w
    if mode in ("nearest", "constant"):
        lo = jnp.sum(w[: r - big_r + 1], keepdims=True)
        hi = jnp.sum(w[r + big_r :], keepdims=True)
        return jnp.concatenate([lo, w[r - big_r + 1 : r + big_r], hi])
    period = {"reflect": 2 * n, "mirror": 2 * n - 2, "wrap": n}[mode]
    if period <= 1:  # one pixel: every tap reads it
        return jnp.sum(w, keepdims=True)
    left = (-r) % period  # zeros in front so that position 0 is an offset = 0 mod period
    total = -(-(left + 2 * r + 1) // period) * period
    f = jnp.pad(w, (left, total - left - 2 * r - 1)).reshape(-1, period).sum(axis=0)  # f[q]: offsets = q
    folded = jnp.concatenate([f[period - big_r :], f[: big_r + 1]])  # offsets -R..R
    if period % 2 == 0:  # offset R = -R (mod period): half the weight at each end
        half = jnp.asarray(0.5, w.dtype)
        folded = folded.at[0].multiply(half).at[-1].multiply(half)
    return folded


# ---------------------------------------------------------------------------- kernels


def default_radius(sigma: float, *, truncate: float = 4.0) -> int:
    """Default kernel radius in pixels for a Gaussian of ``sigma`` pixels.

    ``max(1, int(truncate * sigma + 0.5))`` with ``truncate = 4``: scipy's rule for
    :func:`scipy.ndimage.gaussian_filter` (and, to within one tap, OpenCV's automatic
    ``ksize`` for float images), so :func:`gaussian` with its defaults equals
    ``scipy.ndimage.gaussian_filter(image, sigma)`` per channel. At 4 sigma the
    truncated tails hold 6e-5 of the mass.

    Args:
      sigma: standard deviation in pixels, a concrete finite number > 0.
      truncate: kernel half-width in standard deviations, a finite number > 0.
    Returns:
      The radius (taps each side), a Python int >= 1.
    Raises:
      ValueError: sigma or truncate not finite and > 0, or sigma traced.
      TypeError: sigma or truncate not a real number.
    """
    fn = "default_radius"
    s = _check_sigma(fn, sigma)
    if s is None:
        raise ValueError(f"{fn}: sigma must be a concrete number, got a traced value")
    t = _checks.check_finite_scalar(fn, "truncate", truncate, minimum=0.0)
    if t is None:
        raise ValueError(f"{fn}: truncate must be a concrete number, got a traced value")
    return max(1, int(t * s + 0.5))


def gaussian_kernel(sigma: Any, *, radius: int | None = None, method: str = "sampled", dtype: Any = None) -> jax.Array:
    """Normalised 1D Gaussian weights of standard deviation ``sigma`` (pixels), length 2r+1.

    ``method="sampled"``: ``w_k = exp(-k^2 / 2 sigma^2) / sum_{|j| <= r} exp(-j^2 / 2 sigma^2)``
    (docs/references.md#gaussian-blur). ``method="integrated"``: ``w_k`` is the Gaussian's mass over pixel
    ``[k - 1/2, k + 1/2]`` (differences of the normal CDF, via ``erfc`` in the tails),
    renormalised over the taps; it is closer to a continuous Gaussian for small sigma.

    ``radius`` (taps each side, a Python int >= 1) defaults to :func:`default_radius`,
    ``int(4 sigma + 0.5)``. ``sigma`` may be a traced array (differentiable) when ``radius``
    is given. The classic 9-tap shader kernel is ``gaussian_kernel(2.7, radius=4)``:
    ``[0.1630, 0.1522, 0.1239, 0.0879, 0.0544]`` from the centre out, which rounds to the
    shader's ``0.16, 0.15, 0.12, 0.09, 0.05``; note that this kernel is truncated at
    ``4 / 2.7 = 1.48 sigma``, so its own standard deviation is only 2.15 pixels.

    Args:
      sigma: standard deviation in pixels, > 0; a Python number or a scalar array (traced
        is allowed when ``radius`` is given; a traced sigma <= 0 fails through
        :func:`equinox.error_if`, which under ``jit`` surfaces as an ``EqxRuntimeError``,
        or as ``JaxRuntimeError`` naming it, depending on ``EQX_ON_ERROR``).
      radius: taps each side, a Python int >= 1 (default :func:`default_radius`).
      method: ``"sampled"`` or ``"integrated"``.
      dtype: of the result; defaults to sigma's floating dtype (float32 for a Python number
        unless x64). Half precision is computed in float32 and rounded at the end.
    Returns:
      ``(2 r + 1,)`` weights summing to 1; element ``r`` is the centre tap.
    Raises:
      ValueError: sigma not a finite number > 0 (concrete), radius < 1, unknown method, or
        a traced sigma without ``radius``.
      TypeError: sigma not a real number, radius not an integer.
    """
    fn = "gaussian_kernel"
    _checks.check_choice(fn, "method", method, GAUSSIAN_METHODS)
    s_val = _check_sigma(fn, sigma)
    if radius is None:
        if s_val is None:
            raise ValueError(f"{fn}: radius must be given when sigma is traced, got radius=None")
        radius = default_radius(s_val)
    r = _checks.check_positive_int(fn, "radius", radius)
    dtype = _checks.float_dtype(sigma) if dtype is None else jnp.dtype(dtype)
    cd = compute_dtype(dtype)
    if s_val is not None:  # a constant of the program (evaluated now, not by XLA)
        with jax.ensure_compile_time_eval():
            w = _gaussian_taps(_sigma_array(fn, s_val, s_val, cd), r, method)
            return (w / jnp.sum(w)).astype(dtype)
    w = _gaussian_taps(_sigma_array(fn, sigma, s_val, cd), r, method)
    return (w / jnp.sum(w)).astype(dtype)


def _sigma_array(fn: str, sigma: Any, s_val: float | None, dtype: Any) -> jax.Array:
    """``sigma`` as an array of ``dtype``, checked (traced: ``eqx.error_if``) and floored."""
    s = jnp.asarray(sigma).astype(dtype)
    if s_val is None:
        s = eqx.error_if(s, ~(s > 0), f"{fn}: sigma must be > 0")
    return jnp.maximum(s, jnp.asarray(_SIGMA_FLOOR, dtype))


def _gaussian_taps(s: jax.Array, r: int, method: str, start: int | None = None, count: int | None = None) -> jax.Array:
    """Unnormalised weights of offsets ``start .. start + count - 1`` (default ``-r..r``);
    the offsets come from an ``iota``, so no constant of the kernel's size enters the program."""
    start = -r if start is None else start
    count = 2 * r + 1 if count is None else count
    k = (lax.iota(jnp.int32, count) + start).astype(s.dtype)
    if method == "sampled":
        return jnp.exp(-0.5 * jnp.square(k / s))
    scale = s * math.sqrt(2.0)
    a = jnp.abs(k)
    hi = (a + 0.5) / scale
    lo = (a - 0.5) / scale
    return jnp.where(a == 0, erf(hi), 0.5 * (erfc(lo) - erfc(hi)))


def _folded_gaussian(s: jax.Array, s_val: float | None, r: int, n: int, mode: str, method: str) -> jax.Array:
    """The normalised Gaussian kernel of radius ``r`` folded for an axis of ``n`` pixels
    (:func:`_fold`): equal in effect to :func:`gaussian_kernel`, with at most
    ``2 _fold_radius(n, mode) + 1`` taps.

    Sums over the folded tails take O(r) time in one vectorised op up to ``_DIRECT_RADIUS``;
    beyond it the periodic modes are uniform once ``sigma >= 2 P`` (by Poisson summation the
    folded weights differ from ``1 / P`` by ``exp(-2 pi^2 sigma^2 / P^2) < 1e-34``: a huge
    sigma gives the mean), and the ``nearest``/``constant`` tails are summed in closed form
    (the normal CDF; the trapezoid rule for ``sampled``, exact to ``O(1 / sigma^2)``).
    """
    big_r = _fold_radius(n, mode)
    if r <= big_r:
        w = _gaussian_taps(s, r, method)
        return w / jnp.sum(w)
    period = {"reflect": 2 * n, "mirror": 2 * n - 2, "wrap": n}.get(mode)
    if big_r == 0:
        return jnp.ones((1,), s.dtype)
    if period is not None and s_val is not None and s_val >= 2 * period:
        w = jnp.full((2 * big_r + 1,), 1.0 / period, s.dtype)
        if period % 2 == 0:
            w = w.at[0].set(0.5 / period).at[-1].set(0.5 / period)
        return w
    if r <= _DIRECT_RADIUS or period is not None:
        w = _fold(_gaussian_taps(s, r, method), n, mode)
        return w / jnp.sum(w)
    inner = _gaussian_taps(s, r, method, start=-(big_r - 1), count=2 * big_r - 1)
    scale = s * math.sqrt(2.0)
    if method == "sampled":  # sum_{j=R}^{r} exp(-j^2 / 2 s^2) by the trapezoid rule
        g = jnp.exp(-0.5 * jnp.square(float(big_r) / s)) + jnp.exp(-0.5 * jnp.square(float(r) / s))
        tail = s * math.sqrt(math.pi / 2) * (erf(float(r) / scale) - erf(float(big_r) / scale)) + 0.5 * g
    else:  # the masses of pixels R..r telescope
        tail = 0.5 * (erfc((big_r - 0.5) / scale) - erfc((float(r) + 0.5) / scale))
    w = jnp.concatenate([tail[None], inner, tail[None]])
    return w / jnp.sum(w)


# ---------------------------------------------------------------------------- passes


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

    return _stencil([x], [unit], axis, r, mode, [cval], combine, pad_rows=pad_rows, padded=padded)


def _loop_pass(x, w, cval, *, axis: int, unit: int, mode: str, pad_rows: int = 0, padded: int = 0):
    """:func:`_taps_pass` for long kernels: the border-extended axis is gathered once and a
    ``fori_loop`` adds one shifted slice per tap, so the program is the same for every radius
    (docs/performance.md#compile-time). Spare rows are honoured as :func:`_stencil` does."""
    if padded:
        x = lax.slice_in_dim(x, padded, x.shape[-2] - padded, axis=-2)
    ax = axis % x.ndim
    r = (w.shape[0] - 1) // 2
    n = x.shape[ax] // unit
    idx, inside = _border_index(np.arange(-r, n + r), n, mode)
    xp = _take_pixels(x, idx, unit, ax)
    if not inside.all():
        keep = jnp.asarray(_pixel_mask(inside, unit, ax, x.ndim))
        xp = jnp.where(keep, xp, jnp.asarray(cval).astype(x.dtype))

    def body(k, acc):
        return acc + w[k] * lax.dynamic_slice_in_dim(xp, k * unit, n * unit, axis=ax)

    out = lax.fori_loop(0, 2 * r + 1, body, jnp.zeros_like(x))
    if pad_rows:
        zero = jnp.zeros(out.shape[:-2] + (pad_rows, out.shape[-1]), out.dtype)
        out = jnp.concatenate([zero, out, zero], axis=-2)
    return out


def _two_pass(image, pass_x, pass_y, args_x, args_y, radius_x: int, *, y_first: bool) -> jax.Array:
    """X pass then Y pass on the ``H x (W C)`` view of ``image``, the intermediate in its
    own buffer (:func:`jaxfx.effects._fusion.own_buffer`).

    With ``y_first`` (allowed when the two orders are the same operation: every linear
    filter except ``constant`` borders with a non-zero ``cval``) the Y pass runs first and
    leaves spare rows, so the X pass needs no concatenation along the minor axis
    (:func:`_stencil`); the result differs from X-then-Y only by float rounding.
    """
    h, w = image.shape[:2]
    c = image.shape[2] if image.ndim == 3 else 1
    view = image.reshape(h, w * c)
    if y_first:  # the flat X pass puts its input in a buffer of its own (_stencil)
        spare = max(1, -(-radius_x // w))
        t = pass_y(view, *args_y, axis=-2, unit=1, pad_rows=spare)
        out = pass_x(t, *args_x, axis=-1, unit=c, padded=spare)
    else:
        t = pass_x(view, *args_x, axis=-1, unit=c)
        out = own_buffer(functools.partial(pass_y, axis=-2, unit=1), t, *args_y)
    return out.reshape(image.shape)


def _commutes(mode: str, cval: Any) -> bool:
    """Whether Y-then-X equals X-then-Y for any kernels (not so for a non-zero ``cval``)."""
    if mode != "constant":
        return True
    c = concrete(cval)
    return c is not None and bool(np.all(c == 0))


def _separable(image, kx, ky, mode, cval, sym_x, sym_y):
    """The two passes of :func:`separable` in ``image``'s dtype, each kernel folded first
    (:func:`_fold`) so that no pass has more taps than its axis can tell apart."""
    kx, ky = _fold(kx, image.shape[1], mode), _fold(ky, image.shape[0], mode)
    cv = jnp.asarray(cval).astype(image.dtype)
    px = functools.partial(_taps_pass, mode=mode, symmetric=sym_x)
    py = functools.partial(_taps_pass, mode=mode, symmetric=sym_y)
    r_x = (kx.shape[0] - 1) // 2
    return _two_pass(image, px, py, (kx, cv), (ky, cv), r_x, y_first=_commutes(mode, cval))


def separable(
    image: jax.Array,
    kernel_x: jax.Array,
    kernel_y: jax.Array | None = None,
    *,
    border: str = "reflect",
    cval: Any = 0.0,
) -> jax.Array:
    """Separable filter: correlate along X (columns) with ``kernel_x``, then along Y (rows)
    with ``kernel_y`` (default: ``kernel_x``).

    ``image`` is ``(H, W)`` or ``(H, W, C)`` (each channel filtered alike); kernels are 1D of
    odd length ``2r + 1`` with arbitrary weights (not renormalised: these are what a fit
    learns), radius in pixels, cast to the image dtype. Equals
    ``scipy.ndimage.correlate1d`` along axis 1 then axis 0 with the same ``mode``; differentiable in
    ``image`` and both kernels. ``border`` is one of :data:`BORDERS` (module docstring;
    default ``"reflect"``, scipy's default, = GL MIRRORED_REPEAT); ``cval`` is the value
    outside the image for ``"constant"``. Returns the image's shape and dtype.

    Example: ``separable(ao, w, w)`` with ``w = gaussian_kernel(sigma, radius=4)`` and a
    traced ``sigma`` is what a fit of the blur differentiates.

    Args:
      image: ``(H, W)`` or ``(H, W, C)`` floating image (array-like accepted).
      kernel_x: ``(2 r + 1,)`` real weights along X; kernel_y: along Y (default kernel_x).
      border: one of :data:`BORDERS`; cval: real scalar outside the image for ``constant``.
    Returns:
      The filtered image, ``image``'s shape and dtype (half precision computed in float32).
      Kernels longer than an axis can use are folded onto the taps that axis can tell apart
      (same result), and long kernels run as a loop, so compile time does not grow with ``r``.
    Raises:
      ValueError: wrong shapes, even kernel length, unknown border, non-scalar cval.
      TypeError: non-floating image, complex or non-numeric kernel or cval.
    """
    fn = "separable"
    image = _checks.check_image(fn, image)
    mode = _border_mode(fn, border)
    _check_cval(fn, cval)
    cd = compute_dtype(image.dtype)
    kx = _check_kernel(fn, "kernel_x", kernel_x, cd)
    ky = kx if kernel_y is None else _check_kernel(fn, "kernel_y", kernel_y, cd)
    sym_x = _is_symmetric(kernel_x)
    sym_y = sym_x if kernel_y is None else _is_symmetric(kernel_y)
    return _separable(image.astype(cd), kx, ky, mode, cval, sym_x, sym_y).astype(image.dtype)


def gaussian(
    image: jax.Array,
    sigma: Any,
    *,
    radius: int | None = None,
    border: str = "reflect",
    method: str = "sampled",
    cval: Any = 0.0,
) -> jax.Array:
    """Gaussian blur of ``image`` (``(H, W)`` or ``(H, W, C)``) with standard deviation
    ``sigma`` pixels, as two separable passes of :func:`gaussian_kernel`.

    ``radius`` (taps each side) defaults to :func:`default_radius`, ``int(4 sigma + 0.5)``,
    so with the defaults this equals ``scipy.ndimage.gaussian_filter(image, sigma)`` on
    each channel (``mode="reflect"``, ``truncate=4``); pass ``radius=4`` for the classic
    9-tap ``sigma = 2.7`` shader. ``border`` is one of :data:`BORDERS`, default
    ``"reflect"`` (scipy's; OpenCV's default is ``"mirror"``, dm_pix pads with zeros:
    ``"constant"``). ``sigma`` may be traced (differentiable) when ``radius`` is given.
    Returns the image's shape and dtype.

    Example: ``blurred = gaussian(frame, 2.7, radius=4, border="mirror")`` (OpenCV's
    ``GaussianBlur(frame, (9, 9), 2.7)``).

    A kernel longer than the image is folded onto the taps the border mode can tell apart
    (:func:`separable`), so any sigma is cheap: with ``reflect``, ``mirror`` or ``wrap`` a
    huge sigma gives the image's mean; with ``nearest`` the mean of the two edge pixels.

    Args:
      image: ``(H, W)`` or ``(H, W, C)`` floating image (array-like accepted).
      sigma: standard deviation in pixels, a real scalar > 0 (traced: see
        :func:`gaussian_kernel`).
      radius: taps each side (Python int >= 1), default :func:`default_radius`.
      border: one of :data:`BORDERS`; method: one of :data:`GAUSSIAN_METHODS`;
      cval: real scalar outside the image for ``constant``.
    Returns:
      The blurred image, ``image``'s shape and dtype (half precision computed in float32).
    Raises:
      ValueError: bad shapes, sigma not finite and > 0, unknown border/method, non-scalar
        cval, a traced sigma without ``radius``.
      TypeError: non-floating image, sigma or cval not a real number.
    """
    fn = "gaussian"
    image = _checks.check_image(fn, image)
    mode = _border_mode(fn, border)
    _checks.check_choice(fn, "method", method, GAUSSIAN_METHODS)
    _check_cval(fn, cval)
    s_val = _check_sigma(fn, sigma)
    if radius is None and s_val is None:
        raise ValueError(f"{fn}: radius must be given when sigma is traced, got radius=None")
    return _gaussian(fn, image, sigma, s_val, radius, mode, method, cval)


def _gaussian(fn, image, sigma, s_val, radius, mode, method, cval, *, positive=False):
    """:func:`gaussian` after its checks: per-axis folded kernels, computed in float32 for
    half precision. ``positive``: a traced sigma is > 0 by construction (no runtime check)."""
    r = default_radius(s_val) if radius is None else _checks.check_positive_int(fn, "radius", radius)
    cd = compute_dtype(image.dtype)

    def kernels(s):
        kx = _folded_gaussian(s, s_val, r, image.shape[1], mode, method)
        ky = kx if image.shape[0] == image.shape[1] else _folded_gaussian(s, s_val, r, image.shape[0], mode, method)
        return kx, ky

    if s_val is not None:  # constants of the program (evaluated now, not by XLA)
        with jax.ensure_compile_time_eval():
            kx, ky = kernels(_sigma_array(fn, s_val, s_val, cd))
    else:
        kx, ky = kernels(_sigma_array(fn, sigma, 1.0 if positive else None, cd))
    return _separable(image.astype(cd), kx, ky, mode, cval, True, True).astype(image.dtype)


# ---------------------------------------------------------------------------- linear taps


def _linear_plan(w: jax.Array) -> list[tuple[int, int, jax.Array, jax.Array]]:
    """The bilinear-fetch plan of kernel ``w`` (length 2r+1): one ``(base, step, weight,
    frac)`` per fetch, the fetch reading ``x[base] + frac (x[base + step] - x[base])``.

    The centre tap is fetched alone; taps ``k, k+1`` (and ``-k, -k-1``) for ``k = 1, 3, 5,
    ...`` merge into one fetch of weight ``W = w_k + w_{k+1}`` at ``frac = w_{k+1} / W``
    (docs/references.md#gaussian-blur); for odd ``r`` the last tap is fetched alone (its partner weighs 0).
    """
    r = (w.shape[0] - 1) // 2
    zero = jnp.zeros((), w.dtype)
    plan = [(0, 1, w[r], zero)]
    for step in (1, -1):
        for base in range(1, r + 1, 2):
            b = step * base
            wa = w[r + b]
            wb = w[r + b + step] if base + 1 <= r else zero
            total = wa + wb
            nonzero = total != 0
            frac = jnp.where(nonzero, wb / jnp.where(nonzero, total, 1), zero)
            plan.append((b, step, total, frac))
    return plan


def _check_mergeable(fn: str, name: str, kernel: Any) -> None:
    """Raise unless every merged pair of taps of a concrete ``kernel`` has one sign."""
    k = concrete(kernel)
    if k is None:
        return
    r = (len(k) - 1) // 2
    for base in range(1, r, 2):
        for b, c in ((r + base, r + base + 1), (r - base, r - base - 1)):
            if k[b] * k[c] < 0:
                raise ValueError(
                    f"{fn}: {name} taps {b - r} and {c - r} must have the same sign to merge into "
                    f"one bilinear fetch, got {k[b]} and {k[c]}"
                )


def linear_taps(kernel: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Linear-sampling plan of a 1D kernel: ``(offsets, weights)`` of bilinear fetches.

    A GPU bilinear fetch at ``k + a`` returns ``(1 - a) x[k] + a x[k+1]``, so taps ``k`` and
    ``k+1`` merge into one fetch of weight ``W = w_k + w_{k+1}`` at offset
    ``(k w_k + (k+1) w_{k+1}) / W`` (docs/references.md#gaussian-blur, "linear sampling"). ``kernel`` is
    ``(2r + 1,)`` (centre at index ``r``); the result has ``1 + 2 ceil(r / 2)`` fetches,
    sorted by offset (pixels; the centre fetch at 0), e.g. for
    ``gaussian_kernel(2.7, radius=4)`` offsets ``[-3.38223, -1.44874, 0, 1.44874, 3.38223]``
    with weights ``[0.14235, 0.27614, 0.16303, 0.27614, 0.14235]``: 5 fetches instead of 9.
    Asymmetric kernels get their own left half. The plan is exact only when the two taps of
    each pair have the same sign (a fetch interpolates, it cannot extrapolate): a concrete
    kernel that breaks this raises ``ValueError``. Differentiable in ``kernel``; keeps its
    floating dtype. :func:`separable_linear` filters with this plan.

    Args:
      kernel: ``(2 r + 1,)`` real weights (array-like accepted).
    Returns:
      ``(offsets, weights)``, each ``(1 + 2 ceil(r / 2),)``, offsets in pixels, in the
      kernel's floating dtype (half precision computed in float32).
    Raises:
      ValueError: not 1D of odd length, or a concrete kernel with a mixed-sign pair.
      TypeError: complex or non-numeric kernel.
    """
    fn = "linear_taps"
    kernel = _checks.as_array(fn, "kernel", kernel)
    dtype = _checks.float_dtype(kernel)
    w = _check_kernel(fn, "kernel", kernel, compute_dtype(dtype))
    _check_mergeable(fn, "kernel", kernel)
    plan = sorted(_linear_plan(w), key=lambda p: p[0])
    offsets = jnp.stack([base + step * frac for base, step, _, frac in plan])
    weights = jnp.stack([total for _, _, total, _ in plan])
    return offsets.astype(dtype), weights.astype(dtype)


def _linear_pass(x, w, cval, *, axis: int, unit: int, mode: str, pad_rows: int = 0, padded: int = 0):
    """Filter ``x`` along ``axis`` with the bilinear fetches of ``_linear_plan(w)``."""
    r = (w.shape[0] - 1) // 2
    plan = _linear_plan(w)

    def combine(tap: Tap) -> jax.Array:
        acc = None
        for base, step, total, frac in plan:
            lo = tap(base)[0]
            if base == 0 or abs(base + step) > r:  # a lone tap: the fetch lands on the texel
                fetch = lo
            else:
                fetch = lo + frac * (tap(base + step)[0] - lo)
            acc = total * fetch if acc is None else acc + total * fetch
        return acc

    return _stencil([x], [unit], axis, r, mode, [cval], combine, pad_rows=pad_rows, padded=padded)


def separable_linear(
    image: jax.Array,
    kernel_x: jax.Array,
    kernel_y: jax.Array | None = None,
    *,
    border: str = "reflect",
    cval: Any = 0.0,
) -> jax.Array:
    """:func:`separable` computed as a shader with linear sampling does it: each pass
    makes the bilinear fetches of :func:`linear_taps` (``1 + 2 ceil(r/2)`` per pixel instead
    of ``2r + 1``), each fetch wrapping its two integer taps with ``border``.

    Equal to :func:`separable` with the same arguments to rounding, at the borders too,
    whenever the plan is exact (paired taps of equal sign, e.g. every Gaussian). ``image``
    ``(H, W)`` or ``(H, W, C)``; returns its shape and dtype; differentiable in the image and
    kernels. On a CPU it saves no memory traffic; it exists to reproduce (and fit) the GPU
    shader's arithmetic.

    Args:
      image: ``(H, W)`` or ``(H, W, C)`` floating image; kernel_x, kernel_y, border, cval: as
        :func:`separable`.
    Returns:
      The filtered image in ``image``'s shape and dtype (half precision computed in float32).
    Raises:
      ValueError, TypeError: as :func:`separable`, and a concrete kernel whose merged pair
        of taps has mixed signs.
    """
    fn = "separable_linear"
    image = _checks.check_image(fn, image)
    mode = _border_mode(fn, border)
    _check_cval(fn, cval)
    cd = compute_dtype(image.dtype)
    kx = _check_kernel(fn, "kernel_x", kernel_x, cd)
    ky = kx if kernel_y is None else _check_kernel(fn, "kernel_y", kernel_y, cd)
    _check_mergeable(fn, "kernel_x", kernel_x)
    if kernel_y is not None:
        _check_mergeable(fn, "kernel_y", kernel_y)
    cv = jnp.asarray(cval).astype(cd)
    p = functools.partial(_linear_pass, mode=mode)
    r_x = (kx.shape[0] - 1) // 2
    out = _two_pass(image.astype(cd), p, p, (kx, cv), (ky, cv), r_x, y_first=_commutes(mode, cval))
    return out.astype(image.dtype)


# ---------------------------------------------------------------------------- reduced resolution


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
    ``sigma`` about 4 on. Sizes that ``factor`` does not divide are off by up to 0.03 within
    ``2 sigma`` of the bottom/right border (37 x 51 noise, ``sigma=8``): the extension there
    reflects about the padded edge, not the image's.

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
    mode = _border_mode(fn, border)
    _checks.check_choice(fn, "method", method, GAUSSIAN_METHODS)
    _check_cval(fn, cval)
    f = _checks.check_positive_int(fn, "factor", factor)
    s_val = _check_sigma(fn, sigma)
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
    extra = jnp.asarray(floor**2, dtype)
    s_low = jnp.sqrt(jnp.maximum(jnp.square(s) - extra, jnp.asarray(_SIGMA_FLOOR**2, dtype))) / f
    if radius is None:
        if s_val is None:
            raise ValueError(f"{fn}: radius must be given when sigma is traced, got radius=None")
        radius = default_radius(math.sqrt(s_val**2 - floor**2) / f)
    radius = _checks.check_positive_int(fn, "radius", radius)
    h, w = image.shape[:2]
    hl, wl = -(-h // f), -(-w // f)
    x = image
    for axis, n, n_pad in ((0, h, hl * f), (1, w, wl * f)):
        if n_pad > n:  # extend with the border mode up to a multiple of f
            idx, inside = _border_index(np.arange(n, n_pad), n, mode)
            ext = jnp.take(x, jnp.asarray(idx, jnp.int32), axis=axis, mode="clip")
            if not inside.all():
                keep = jnp.asarray(_pixel_mask(inside, 1, axis, x.ndim))
                ext = jnp.where(keep, ext, jnp.asarray(cval).astype(dtype))
            x = jnp.concatenate([x, ext], axis=axis)
    # box average: strided slices (no reduction over a small inner axis)
    tail = x.shape[2:]
    x = sum(lax.slice_in_dim(x, p, hl * f, stride=f, axis=0) for p in range(f))
    x = x.reshape((hl, wl, f) + tail)
    x = sum(lax.index_in_dim(x, p, axis=2, keepdims=False) for p in range(f))
    low = x * jnp.asarray(1.0 / f**2, dtype)
    s_low_val = None if s_val is None else math.sqrt(s_val**2 - floor**2) / f
    low = _gaussian(fn, low, s_low, s_low_val, radius, mode, method, cval, positive=True)
    up = texture.resize(low, (hl * f, wl * f), filter="linear", wrap=_RESIZE_WRAP.get(mode, "clamp"))
    return up[:h, :w].astype(out_dtype)
