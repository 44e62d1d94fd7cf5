"""Border extension, the 1D stencil and the two-pass schedule of the separable filters
(package-private; docs/performance.md#separable-filters-and-fusion).

Taps are shifted slices (no ``conv_general_dilated``), an ``(H, W, C)`` image is viewed as
``H x (W C)`` so horizontal taps are shifts by ``k C``, and only the ``r`` border pixels at
each end take a small gathered block. The first pass writes two spare rows, so the
horizontal pass runs on the flattened rows (XLA:CPU will not fuse a concatenation along the
minor axis) and rewrites its ``r`` end columns in place; the intermediate between the passes
is forced into its own buffer (:func:`jaxfx.effects._fusion.own_buffer`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxfx import _checks, texture
from jaxfx._numerics import concrete
from jaxfx.effects._fusion import own_buffer

__all__ = [
    "SCIPY_BORDERS",
    "GL_ALIASES",
    "BORDERS",
    "Tap",
    "border_mode",
    "border_index",
    "take_pixels",
    "pixel_mask",
    "stencil",
    "check_cval",
    "two_pass",
    "commutes",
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

# scipy-name -> jaxfx.texture wrap name, for the modes jaxfx.texture.wrap_index implements
_TEXTURE_WRAP = {"reflect": "mirror", "wrap": "repeat", "nearest": "clamp", "constant": "border"}


# ---------------------------------------------------------------------------- borders


def border_mode(fn: str, border: str) -> str:
    """The scipy name of ``border`` (a scipy name or one of the GL aliases)."""
    _checks.check_choice(fn, "border", border, BORDERS)
    return GL_ALIASES.get(border, border)


def border_index(i: np.ndarray, n: int, mode: str) -> tuple[np.ndarray, np.ndarray]:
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


def take_pixels(a: jax.Array, idx: np.ndarray, unit: int, axis: int) -> jax.Array:
    """Pixels ``idx`` (static) of ``a`` along ``axis``, where one pixel is ``unit``
    consecutive entries of that axis."""
    ax = axis % a.ndim
    n = a.shape[ax] // unit
    split = a.shape[:ax] + (n, unit) + a.shape[ax + 1 :]
    got = jnp.take(a.reshape(split), jnp.asarray(idx, jnp.int32), axis=ax, mode="clip")
    return got.reshape(a.shape[:ax] + (len(idx) * unit,) + a.shape[ax + 1 :])


def pixel_mask(mask: np.ndarray, unit: int, axis: int, ndim: int) -> np.ndarray:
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
    idx, inside = border_index(np.arange(lo - r, hi + r), n, mode)
    blocks = []
    for a, u, cv in zip(arrays, units, cvals, strict=False):
        b = take_pixels(a, idx, u, axis)
        if not inside.all():
            keep = jnp.asarray(pixel_mask(inside, u, axis, a.ndim))
            b = jnp.where(keep, b, jnp.asarray(cv).astype(b.dtype))
        blocks.append(b)
    return combine(_shifted(blocks, units, axis, r, hi - lo))


def stencil(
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
            return stencil(image_rows, units, axis, r, mode, cvals, combine)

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


def check_cval(fn: str, cval: Any) -> None:
    """``cval`` (the value outside the image for ``constant``) must be a real scalar."""
    if isinstance(cval, jax.core.Tracer):
        if np.ndim(cval) != 0:
            raise ValueError(f"{fn}: cval must be a scalar, got shape {np.shape(cval)}")
        return
    _checks.real_scalar(fn, "cval", cval)


def two_pass(image, pass_x, pass_y, args_x, args_y, radius_x: int, *, y_first: bool) -> jax.Array:
    """X pass then Y pass on the ``H x (W C)`` view of ``image``, the intermediate in its
    own buffer (:func:`jaxfx.effects._fusion.own_buffer`).

    With ``y_first`` (allowed when the two orders are the same operation: every linear
    filter except ``constant`` borders with a non-zero ``cval``) the Y pass runs first and
    leaves spare rows, so the X pass needs no concatenation along the minor axis
    (:func:`stencil`); the result differs from X-then-Y only by float rounding.
    """
    h, w = image.shape[:2]
    c = image.shape[2] if image.ndim == 3 else 1
    view = image.reshape(h, w * c)
    if y_first:  # the flat X pass puts its input in a buffer of its own (stencil)
        spare = max(1, -(-radius_x // w))
        t = pass_y(view, *args_y, axis=-2, unit=1, pad_rows=spare)
        out = pass_x(t, *args_x, axis=-1, unit=c, padded=spare)
    else:
        t = pass_x(view, *args_x, axis=-1, unit=c)
        out = own_buffer(functools.partial(pass_y, axis=-2, unit=1), t, *args_y)
    return out.reshape(image.shape)


def commutes(mode: str, cval: Any) -> bool:
    """Whether Y-then-X equals X-then-Y for any kernels (not so for a non-zero ``cval``)."""
    if mode != "constant":
        return True
    c = concrete(cval)
    return c is not None and bool(np.all(c == 0))
