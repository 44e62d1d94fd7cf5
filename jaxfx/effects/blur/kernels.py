"""Gaussian kernels: :func:`gaussian_kernel` and :func:`default_radius` (docs/references.md#gaussian-blur)."""

from __future__ import annotations

from typing import Any

import jax

from jaxfx import _checks
from jaxfx._numerics import compute_dtype, output_dtype
from jaxfx.effects.blur._kernels import GAUSSIAN_METHODS, check_sigma, gaussian_taps, normalised, sigma_array

__all__ = ["default_radius", "gaussian_kernel"]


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
    s = check_sigma(fn, sigma)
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
      TypeError: sigma not a real number, radius not an integer, dtype not a float dtype.
    """
    fn = "gaussian_kernel"
    _checks.check_choice(fn, "method", method, GAUSSIAN_METHODS)
    s_val = check_sigma(fn, sigma)
    if radius is None:
        if s_val is None:
            raise ValueError(f"{fn}: radius must be given when sigma is traced, got radius=None")
        radius = default_radius(s_val)
    r = _checks.check_positive_int(fn, "radius", radius)
    dtype = _checks.float_dtype(sigma) if dtype is None else output_dtype(fn, dtype)
    cd = compute_dtype(dtype)
    if s_val is not None:  # a constant of the program (evaluated now, not by XLA)
        with jax.ensure_compile_time_eval():
            w = gaussian_taps(sigma_array(fn, s_val, s_val, cd), r, method)
            return normalised(w).astype(dtype)
    w = gaussian_taps(sigma_array(fn, sigma, s_val, cd), r, method)
    return normalised(w).astype(dtype)
