"""Depth/normal-aware cross-bilateral blur and joint bilateral upsampling (REFERENCES §3).

The SSAO denoiser of the frame pipeline. Conventions, stated once:

* ``values`` (what is filtered, e.g. AO) are ``(H, W)`` or ``(H, W, C)``; ``depth`` is linear
  view-space depth ``(H, W)`` (> 0; ``+inf``, NaN or ``<= 0`` mean sky); ``normals`` are unit
  view-space normals ``(H, W, 3)`` (DESIGN §3). Guides are cast to the values' dtype, and
  the output has the values' shape and dtype.
* Weight of neighbour ``q`` for pixel ``p`` (offset ``d = q - p`` in pixels):

  ``w = exp(-|d|^2 / (2 sigma_space^2)) * exp(-rel^2 / (2 depth_sigma^2)) * max(0, n_p . n_q)^normal_power``

  with the *relative* depth difference ``rel = (z_q - z_p) / z_p`` (XeGTAO/ASSAO: an
  absolute threshold is too sharp far away and too blurry close by). With
  ``slope_compensation`` the centre depth is first extrapolated along the local depth
  slope, ``rel = (z_q - z_p - g . d) / z_p``, where ``g`` per axis is the one-sided depth
  difference of smaller magnitude (so it never takes the slope across an edge); then a
  tilted plane is not cut into bands. Result: ``sum_q w v_q / sum_q w``.
* Sky pixels and taps outside the image have weight 0: they never bleed into their
  neighbours. A sky pixel, and a pixel whose weights all underflow (possible only through
  the normal term, e.g. zero normals), keeps its own value. Outputs and gradients are
  finite for every finite input, including ``depth_sigma`` -> 0 and huge depth differences
  (``rel`` is clipped to ``+-1e3``, sigmas are floored at tiny values that change no weight).
* ``separable=True`` filters along X then along Y with the same guides (the classic SSAO
  blur; 2(2r+1) taps); it approximates the ``(2r+1)^2`` 2D filter (exact for constant
  depth and normals; it leaks around corners of depth edges).

Parameters live in :class:`BilateralParams` (an ``eqx.Module`` a fit can optimise); the
radius (taps each side) is a static keyword option.
"""

from __future__ import annotations

import functools
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxfx import _checks
from jaxfx.effects.blur import _check_image, _own_buffer, _stencil

__all__ = ["BilateralParams", "cross_bilateral", "joint_upsample"]

_REL_CLIP = 1e3  # |rel| beyond this weighs exp(-(1e3)^2 / 2 sigma^2): 0 for any sigma < 50
_SPACE_FLOOR = 0.02  # pixels: exp(-1 / (2 * 0.02^2)) = 0 already
_DEPTH_FLOOR = 1e-6  # keeps (rel / sigma)^2 <= 1e18 and its sigma-derivative finite


class BilateralParams(eqx.Module):
    """Differentiable parameters of the bilateral weights (module docstring).

    Fields (scalars, Python numbers or arrays; cast to the values' dtype):
      sigma_space:  spatial Gaussian standard deviation in pixels (of the output grid),
                    default 2.5 (HBAO's ``(radius + 1) / 2`` for the default radius 4).
      depth_sigma:  standard deviation of the relative depth difference ``|dz| / z``,
                    default 0.05 (5% of the depth weighs ``exp(-1/2)``).
      normal_power: exponent ``k`` of ``max(0, n_p . n_q)^k``, default 8 (0 disables).
    Concrete values are checked (> 0; ``normal_power`` >= 0) when the Module is built.
    """

    sigma_space: Any = 2.5
    depth_sigma: Any = 0.05
    normal_power: Any = 8.0

    def __check_init__(self):
        _checks.check_positive("BilateralParams", "sigma_space", self.sigma_space)
        _checks.check_positive("BilateralParams", "depth_sigma", self.depth_sigma)
        _checks.check_positive("BilateralParams", "normal_power", self.normal_power, allow_zero=True)


class _Weights(eqx.Module):
    """The parameters as arrays of one dtype, in the form the tap loops use."""

    half_inv_space2: jax.Array  # 1 / (2 sigma_space^2)
    half_inv_depth2: jax.Array  # 1 / (2 depth_sigma^2)
    power: jax.Array

    @staticmethod
    def of(params: BilateralParams, dtype: Any) -> "_Weights":
        def scalar(name: str, floor: float | None) -> jax.Array:
            v = getattr(params, name)
            if np.ndim(v) != 0:
                raise ValueError(f"BilateralParams: {name} must be a scalar, got shape {np.shape(v)}")
            v = jnp.asarray(v).astype(dtype)
            return v if floor is None else jnp.maximum(v, jnp.asarray(floor, dtype))

        s = scalar("sigma_space", _SPACE_FLOOR)
        d = scalar("depth_sigma", _DEPTH_FLOOR)
        return _Weights(0.5 / jnp.square(s), 0.5 / jnp.square(d), scalar("normal_power", None))


# ---------------------------------------------------------------------------- weights


def _log_weight(wts: _Weights, dist2: Any, rel: jax.Array) -> jax.Array:
    """Log of the spatial x depth weight for a squared pixel distance and relative depth."""
    rel = jnp.clip(rel, -_REL_CLIP, _REL_CLIP)
    return -(wts.half_inv_space2 * dist2) - wts.half_inv_depth2 * jnp.square(rel)


def _tap_weight(wts, log_w, valid, n_p, n_q):
    """``exp(log_w) * max(0, n_p . n_q)^k`` where ``valid`` (and the normals face), else 0."""
    if n_p is None:
        return jnp.where(valid, jnp.exp(log_w), jnp.zeros((), log_w.dtype))
    c = jnp.sum(n_p * n_q, axis=0, keepdims=True)
    front = c > 0
    log_c = jnp.log(jnp.where(front, c, jnp.ones((), c.dtype)))
    return jnp.where(valid & front, jnp.exp(log_w + wts.power * log_c), jnp.zeros((), log_w.dtype))


def _finish(num, den, v_p, valid_p):
    """``num / den``, or the pixel's own value for sky pixels and underflowed weights."""
    ok = valid_p & (den > 0)
    return jnp.where(ok, num / jnp.where(ok, den, jnp.ones((), den.dtype)), v_p)


def _centre(z_p):
    valid = jnp.isfinite(z_p)
    z_safe = jnp.where(valid, z_p, jnp.ones((), z_p.dtype))
    return valid, z_safe, 1.0 / z_safe


def _rel(z_q, valid_q, z_safe, inv_z, predicted):
    """``(z_q - predicted) / z_p`` with sky taps replaced by a harmless finite value."""
    return (jnp.where(valid_q, z_q, z_safe) - predicted) * inv_z


# ---------------------------------------------------------------------------- guides


def _planes(x: jax.Array) -> jax.Array:
    """``(H, W)`` -> ``(1, H, W)``, ``(H, W, C)`` -> ``(C, H, W)`` (planar inside, PERFORMANCE §3)."""
    return x[None] if x.ndim == 2 else jnp.moveaxis(x, -1, 0)


def _unplanes(x: jax.Array, ndim: int) -> jax.Array:
    return x[0] if ndim == 2 else jnp.moveaxis(x, 0, -1)


def _sky_depth(depth: jax.Array) -> jax.Array:
    """Depth with every invalid value (non-finite or <= 0) replaced by ``+inf``."""
    ok = jnp.isfinite(depth) & (depth > 0)
    return jnp.where(ok, depth, jnp.asarray(jnp.inf, depth.dtype))


def _slope(z: jax.Array, axis: int) -> jax.Array:
    """Per-pixel depth slope along ``axis`` (pixels): of the two one-sided differences to
    valid neighbours, the one of smaller magnitude; 0 without a valid neighbour."""
    n = z.shape[axis]
    inf = jnp.full(z.shape[:axis % z.ndim] + (1,) + z.shape[axis % z.ndim + 1 :], jnp.inf, z.dtype)
    ahead = jnp.concatenate([lax.slice_in_dim(z, 1, n, axis=axis), inf], axis=axis)
    behind = jnp.concatenate([inf, lax.slice_in_dim(z, 0, n - 1, axis=axis)], axis=axis)
    ok_c, ok_a, ok_b = jnp.isfinite(z), jnp.isfinite(ahead), jnp.isfinite(behind)
    zero = jnp.zeros((), z.dtype)
    d_a = jnp.where(ok_c & ok_a, ahead - jnp.where(ok_c, z, zero), zero)
    d_b = jnp.where(ok_c & ok_b, jnp.where(ok_c, z, zero) - jnp.where(ok_b, behind, zero), zero)
    use_a = ok_c & ok_a & (~ok_b | (jnp.abs(d_a) <= jnp.abs(d_b)))
    return jnp.where(use_a, d_a, jnp.where(ok_c & ok_b, d_b, zero))


def _check_guides(fn: str, values: Any, depth: Any, normals: Any):
    values = _check_image(fn, values, "values")
    hw = values.shape[:2]
    _checks.check_floating(fn, "depth", depth)
    _checks.check_shape(fn, "depth", depth, hw, what=f"(H, W) = {hw} like values")
    depth = jnp.asarray(depth).astype(values.dtype)
    if normals is not None:
        _checks.check_floating(fn, "normals", normals)
        _checks.check_shape(fn, "normals", normals, hw + (3,), what=f"(H, W, 3) = {hw + (3,)}")
        normals = jnp.asarray(normals).astype(values.dtype)
    return values, depth, normals


# ---------------------------------------------------------------------------- cross bilateral


def _pass(v, z, n, s, wts, *, axis: int, unit: int, radius: int, pad_rows: int = 0, padded: int = 0):
    """One separable bilateral pass along ``axis`` of planar arrays ``(P, rows, cols)``;
    ``n`` (normals) and ``s`` (slopes along ``axis``) may be None."""
    arrays = [a for a in (v, z, n, s) if a is not None]
    cvals = [0.0, jnp.inf] + [0.0] * (len(arrays) - 2)
    has_n, has_s = n is not None, s is not None

    def combine(tap):
        def parts(k):
            got = list(tap(k))
            v_k, z_k = got[0], got[1]
            n_k = got[2] if has_n else None
            s_k = got[-1] if has_s else None
            return v_k, z_k, n_k, s_k

        v_p, z_p, n_p, s_p = parts(0)
        valid_p, z_safe, inv_z = _centre(z_p)
        num = den = None
        for k in range(-radius, radius + 1):
            v_q, z_q, n_q, _ = parts(k)
            valid_q = jnp.isfinite(z_q)
            predicted = z_safe if s_p is None else z_safe + s_p * k
            log_w = _log_weight(wts, float(k * k), _rel(z_q, valid_q, z_safe, inv_z, predicted))
            w = _tap_weight(wts, log_w, valid_q, n_p, n_q)
            num = w * v_q if num is None else num + w * v_q
            den = w if den is None else den + w
        return _finish(num, den, v_p, valid_p)

    return _stencil(arrays, [1] * len(arrays), axis, radius, "constant", cvals, combine, pad_rows=pad_rows, padded=padded)


def _padded_rows(x: jax.Array, spare: int, fill: float) -> jax.Array:
    """``x`` (planar) with ``spare`` rows of ``fill`` above and below (room for the flat X pass)."""
    pad = jnp.full(x.shape[:-2] + (spare, x.shape[-1]), fill, x.dtype)
    return jnp.concatenate([pad, x, pad], axis=-2)


def _separable_bilateral(v, z, n, wts, radius, slope):
    h, w = z.shape[-2:]
    spare = max(1, -(-radius // w))
    s_x = _slope(z, -1) if slope else None
    s_y = _slope(z, -2) if slope else None
    rows = functools.partial(_padded_rows, spare=spare)
    vx = _pass(
        rows(v, fill=0.0), rows(z, fill=jnp.inf), None if n is None else rows(n, fill=0.0),
        None if s_x is None else rows(s_x, fill=0.0), wts, axis=-1, unit=1, radius=radius, padded=spare,
    )
    # vx comes out of the flat X pass's in-place update: already a buffer of its own
    return _pass(vx, z, n, s_y, wts, axis=-2, unit=1, radius=radius)


def _full_bilateral(v, z, n, wts, radius, slope):
    """The (2r+1)^2 filter: a fori_loop over window rows, the 2r+1 columns unrolled."""
    h, w = z.shape[-2:]
    r = radius
    pad = ((0, 0), (r, r), (r, r))
    vp = jnp.pad(v, pad)
    zp = jnp.pad(z, pad, constant_values=jnp.inf)
    np_ = None if n is None else jnp.pad(n, pad)
    valid_p, z_safe, inv_z = _centre(z)
    s_x = _slope(z, -1) if slope else None
    s_y = _slope(z, -2) if slope else None
    dtype = v.dtype

    def row(i, carry):
        num, den = carry
        dy = i - r

        def rows_of(a):
            return lax.dynamic_slice_in_dim(a, i, h, axis=-2)

        v_r, z_r = rows_of(vp), rows_of(zp)
        n_r = None if np_ is None else rows_of(np_)
        dyf = dy.astype(dtype)
        for dx in range(-r, r + 1):
            v_q = lax.slice_in_dim(v_r, r + dx, r + dx + w, axis=-1)
            z_q = lax.slice_in_dim(z_r, r + dx, r + dx + w, axis=-1)
            n_q = None if n_r is None else lax.slice_in_dim(n_r, r + dx, r + dx + w, axis=-1)
            valid_q = jnp.isfinite(z_q)
            predicted = z_safe if s_x is None else z_safe + s_x * dx + s_y * dyf
            rel = _rel(z_q, valid_q, z_safe, inv_z, predicted)
            log_w = _log_weight(wts, dyf * dyf + dx * dx, rel)
            wgt = _tap_weight(wts, log_w, valid_q, n, n_q)
            num = num + wgt * v_q
            den = den + wgt
        return num, den

    zeros = jnp.zeros(v.shape, dtype), jnp.zeros(z.shape, dtype)
    num, den = lax.fori_loop(0, 2 * r + 1, row, zeros)
    return _finish(num, den, v, valid_p)


def cross_bilateral(
    values: jax.Array,
    depth: jax.Array,
    normals: jax.Array | None = None,
    params: BilateralParams = BilateralParams(),
    *,
    radius: int = 4,
    separable: bool = True,
    slope_compensation: bool = False,
) -> jax.Array:
    """Depth/normal-aware (joint) bilateral blur of ``values`` guided by ``depth`` and
    optionally ``normals`` (module docstring for the weights; REFERENCES §3).

    ``values`` ``(H, W)`` or ``(H, W, C)`` (e.g. raw SSAO), ``depth`` ``(H, W)`` linear
    view-space depth (``+inf`` = sky), ``normals`` ``(H, W, 3)`` unit view-space normals or
    None (no normal term). ``radius`` (taps each side, >= 1, default 4: 9 taps) and
    ``separable`` (X pass then Y pass, default; False: the full 2D window) are static;
    ``slope_compensation`` extrapolates the centre depth along its slope before comparing.
    Taps outside the image are left out (weight 0), as sky taps are. Returns the values'
    shape and dtype; differentiable in values, depth, normals and ``params``.

    Example: ``ao = cross_bilateral(ao_raw, gbuf.depth, gbuf.normal, BilateralParams(depth_sigma=0.02))``.
    """
    fn = "cross_bilateral"
    values, depth, normals = _check_guides(fn, values, depth, normals)
    r = _checks.check_positive_int(fn, "radius", radius)
    if not isinstance(separable, bool) or not isinstance(slope_compensation, bool):
        raise TypeError(f"{fn}: separable and slope_compensation must be bools, got {separable!r}, {slope_compensation!r}")
    if not isinstance(params, BilateralParams):
        raise TypeError(f"{fn}: params must be a BilateralParams, got {type(params).__name__}")
    wts = _Weights.of(params, values.dtype)
    v = _planes(values)
    z = _sky_depth(depth)[None]
    n = None if normals is None else _planes(normals)
    run = _separable_bilateral if separable else _full_bilateral
    return _unplanes(run(v, z, n, wts, r, slope_compensation), values.ndim)


# ---------------------------------------------------------------------------- upsampling


def _check_low(fn: str, name: str, n_low: int, n_high: int) -> None:
    if n_low not in (n_high // 2, (n_high + 1) // 2) or n_low == 0:
        raise ValueError(
            f"{fn}: {name} must be ceil(n/2) = {(n_high + 1) // 2} or floor(n/2) = {n_high // 2} "
            f"for a full-resolution size {n_high}, got {n_low}"
        )


def _pad_to(x: jax.Array, rows: int, cols: int, fill: float) -> jax.Array:
    """Planar ``x`` extended with ``fill`` at the bottom/right to ``(rows, cols)``."""
    return jnp.pad(x, ((0, 0), (0, rows - x.shape[-2]), (0, cols - x.shape[-1])), constant_values=fill)


def _box_normals(n: jax.Array, valid: jax.Array) -> jax.Array:
    """Unit mean of the valid normals of each 2x2 block (planar, even sizes); 0 if none."""
    m = jnp.where(valid, n, jnp.zeros((), n.dtype))
    s = m[:, 0::2, 0::2] + m[:, 0::2, 1::2] + m[:, 1::2, 0::2] + m[:, 1::2, 1::2]
    norm2 = jnp.sum(jnp.square(s), axis=0, keepdims=True)
    ok = norm2 > 0
    return jnp.where(ok, s * lax.rsqrt(jnp.where(ok, norm2, jnp.ones((), s.dtype))), jnp.zeros((), s.dtype))


def joint_upsample(
    low_values: jax.Array,
    low_depth: jax.Array,
    high_depth: jax.Array,
    high_normals: jax.Array | None = None,
    params: BilateralParams = BilateralParams(sigma_space=1.0),
    *,
    radius: int = 1,
) -> jax.Array:
    """Joint bilateral upsampling (Kopf et al. 2007) of a half-resolution result guided by
    full-resolution depth (and normals), REFERENCES §3.

    ``low_values`` ``(h, w)`` or ``(h, w, C)`` and ``low_depth`` ``(h, w)`` are at half
    resolution, ``high_depth`` ``(H, W)`` and ``high_normals`` ``(H, W, 3)`` (optional) at
    full resolution, with ``h`` = ``ceil(H/2)`` or ``floor(H/2)`` (likewise ``w``; both
    name the same grid). Grid convention (DESIGN §3 pixel centres): low-res pixel ``k``
    covers full-res pixels ``2k, 2k+1`` and its centre lies at full-res index coordinate
    ``2k + 0.5``. Each full-res pixel ``p`` takes the ``2 radius x 2 radius`` low-res
    samples around it (the bilinear footprint for ``radius=1``) with the weights of the
    module docstring: the distance ``d`` is measured in *full-res* pixels (0.5 and 1.5 for
    ``radius=1``; default ``sigma_space`` 1.0, close to bilinear), ``rel`` compares the
    low-res sample's depth with ``p``'s, and the normal term compares ``p``'s normal with
    the unit mean of the full-res normals of the sample's 2x2 block. Low-res sky samples and
    samples past the edge weigh 0. A sky pixel, or one whose weights all underflow, takes
    its nearest low-res sample (the one that covers it): no NaN, no halo.
    Returns ``(H, W)`` or ``(H, W, C)`` in the values' dtype; differentiable in every array
    input and ``params``.
    """
    fn = "joint_upsample"
    low_values = _check_image(fn, low_values, "low_values")
    hl, wl = low_values.shape[:2]
    _checks.check_floating(fn, "low_depth", low_depth)
    _checks.check_shape(fn, "low_depth", low_depth, (hl, wl), what=f"(h, w) = {(hl, wl)} like low_values")
    _checks.check_floating(fn, "high_depth", high_depth)
    _checks.check_ndim(fn, "high_depth", high_depth, (2,), what="(H, W)")
    h, w = np.shape(high_depth)
    _check_low(fn, "low_values.shape[0]", hl, h)
    _check_low(fn, "low_values.shape[1]", wl, w)
    if high_normals is not None:
        _checks.check_floating(fn, "high_normals", high_normals)
        _checks.check_shape(fn, "high_normals", high_normals, (h, w, 3), what=f"(H, W, 3) = {(h, w, 3)}")
    if not isinstance(params, BilateralParams):
        raise TypeError(f"{fn}: params must be a BilateralParams, got {type(params).__name__}")
    big_r = _checks.check_positive_int(fn, "radius", radius)
    dtype = low_values.dtype
    wts = _Weights.of(params, dtype)
    hc, wc = (h + 1) // 2, (w + 1) // 2  # the ceil grid; a floor grid lacks its last row/column

    v = _planes(low_values)
    near = jnp.pad(v, ((0, 0), (0, hc - hl), (0, wc - wl)), mode="edge")  # the fallback sample
    pad = ((0, 0), (big_r, big_r), (big_r, big_r))
    v_l = jnp.pad(_pad_to(v, hc, wc, 0.0), pad)
    z_l = jnp.pad(_pad_to(_sky_depth(jnp.asarray(low_depth).astype(dtype))[None], hc, wc, jnp.inf), pad, constant_values=jnp.inf)
    z_h = _pad_to(_sky_depth(jnp.asarray(high_depth).astype(dtype))[None], 2 * hc, 2 * wc, jnp.inf)
    n_h = n_l = None
    if high_normals is not None:
        n_h = _pad_to(_planes(jnp.asarray(high_normals).astype(dtype)), 2 * hc, 2 * wc, 0.0)
        n_l = jnp.pad(_box_normals(n_h, jnp.isfinite(z_h)), pad)

    def low_tap(a, oy, ox):
        return a[:, big_r + oy : big_r + oy + hc, big_r + ox : big_r + ox + wc]

    rows = []
    for py in (0, 1):
        cols = []
        for px in (0, 1):
            z_p = z_h[:, py::2, px::2]
            n_p = None if n_h is None else n_h[:, py::2, px::2]
            valid_p, z_safe, inv_z = _centre(z_p)
            num = den = None
            for oy in range(-big_r + py, big_r + py):
                for ox in range(-big_r + px, big_r + px):
                    dist2 = (2 * oy + 0.5 - py) ** 2 + (2 * ox + 0.5 - px) ** 2
                    z_q = low_tap(z_l, oy, ox)
                    valid_q = jnp.isfinite(z_q)
                    log_w = _log_weight(wts, dist2, _rel(z_q, valid_q, z_safe, inv_z, z_safe))
                    n_q = None if n_l is None else low_tap(n_l, oy, ox)
                    wgt = _tap_weight(wts, log_w, valid_q, n_p, n_q)
                    v_q = low_tap(v_l, oy, ox)
                    num = wgt * v_q if num is None else num + wgt * v_q
                    den = wgt if den is None else den + wgt
            cols.append(_finish(num, den, near, valid_p))
        rows.append(jnp.stack(cols, axis=-1).reshape(v.shape[0], hc, 2 * wc))
    out = jnp.stack(rows, axis=-2).reshape(v.shape[0], 2 * hc, 2 * wc)[:, :h, :w]
    return _unplanes(out, low_values.ndim)
