"""Linear-sampling tap plans: :func:`linear_taps` and :func:`separable_linear`, the separable
filter as a shader with bilinear fetches computes it (docs/references.md#gaussian-blur).
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp

from jaxfx import _checks
from jaxfx._numerics import compute_dtype, concrete
from jaxfx.effects.blur._kernels import check_kernel
from jaxfx.effects.blur._stencil import Tap, border_mode, check_cval, commutes, stencil, two_pass

__all__ = ["linear_taps", "separable_linear"]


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
    w = check_kernel(fn, "kernel", kernel, compute_dtype(dtype))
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

    return stencil([x], [unit], axis, r, mode, [cval], combine, pad_rows=pad_rows, padded=padded)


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
    mode = border_mode(fn, border)
    check_cval(fn, cval)
    cd = compute_dtype(image.dtype)
    kx = check_kernel(fn, "kernel_x", kernel_x, cd)
    ky = kx if kernel_y is None else check_kernel(fn, "kernel_y", kernel_y, cd)
    _check_mergeable(fn, "kernel_x", kernel_x)
    if kernel_y is not None:
        _check_mergeable(fn, "kernel_y", kernel_y)
    cv = jnp.asarray(cval).astype(cd)
    p = functools.partial(_linear_pass, mode=mode)
    r_x = (kx.shape[0] - 1) // 2
    out = two_pass(image.astype(cd), p, p, (kx, cv), (ky, cv), r_x, y_first=commutes(mode, cval))
    return out.astype(image.dtype)
