"""Separable filters at full resolution: :func:`separable` (any kernels) and :func:`gaussian`
(docs/references.md#gaussian-blur, docs/performance.md#separable-filters-and-fusion).
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from jaxfx import _checks
from jaxfx._numerics import compute_dtype, concrete
from jaxfx.effects.blur._kernels import GAUSSIAN_METHODS, check_kernel, check_sigma
from jaxfx.effects.blur._passes import gaussian_passes, separable_passes
from jaxfx.effects.blur._stencil import border_mode, check_cval

__all__ = ["separable", "gaussian"]


def _is_symmetric(kernel: Any) -> bool:
    """True when ``kernel`` is concrete and exactly symmetric (then pairs share a multiply)."""
    k = concrete(kernel)
    return k is not None and bool(np.array_equal(k, k[::-1]))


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
    ``image`` and both kernels. ``border`` is one of :data:`BORDERS` (:mod:`jaxfx.effects.blur` docstring;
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
    mode = border_mode(fn, border)
    check_cval(fn, cval)
    cd = compute_dtype(image.dtype)
    kx = check_kernel(fn, "kernel_x", kernel_x, cd)
    ky = kx if kernel_y is None else check_kernel(fn, "kernel_y", kernel_y, cd)
    sym_x = _is_symmetric(kernel_x)
    sym_y = sym_x if kernel_y is None else _is_symmetric(kernel_y)
    return separable_passes(image.astype(cd), kx, ky, mode, cval, sym_x, sym_y).astype(image.dtype)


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
    mode = border_mode(fn, border)
    _checks.check_choice(fn, "method", method, GAUSSIAN_METHODS)
    check_cval(fn, cval)
    s_val = check_sigma(fn, sigma)
    if radius is None and s_val is None:
        raise ValueError(f"{fn}: radius must be given when sigma is traced, got radius=None")
    return gaussian_passes(fn, image, sigma, s_val, radius, mode, method, cval)
