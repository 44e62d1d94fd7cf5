"""Depth/normal-aware cross-bilateral blur and joint bilateral upsampling (docs/references.md#bilateral-filtering).

The SSAO denoiser of the frame pipeline. Conventions, stated once:

* ``values`` (what is filtered, e.g. AO) are ``(H, W)`` or ``(H, W, C)``; ``depth`` is linear
  view-space depth ``(H, W)`` (> 0; ``+inf``, NaN or ``<= 0`` mean sky); ``normals`` are unit
  view-space normals ``(H, W, 3)`` (docs/design.md#conventions). Guides are cast to the values' dtype, and
  the output has the values' shape and dtype.
* Weight of neighbour ``q`` for pixel ``p`` (offset ``d = q - p`` in pixels):

  ``w = exp(-|d|^2 / (2 sigma_space^2)) * exp(-rel^2 / (2 depth_sigma^2)) * max(0, n_p . n_q)^normal_power``

  with the *relative* depth difference ``rel = (z_q - z_p) / z_p`` (XeGTAO/ASSAO: an
  absolute threshold is too sharp far away and too blurry close by). With
  ``slope_compensation`` the centre depth is first extrapolated along the local depth
  slope, ``rel = (z_q - z_p - g . d) / z_p``, where ``g`` per axis is the one-sided depth
  difference of smaller magnitude (so it never takes the slope across an edge); then a
  tilted plane is not cut into bands. Result: ``sum_q w v_q / sum_q w``.
* Sky pixels and taps outside the image have weight 0 and their values are never read
  (even a NaN there stays put): they never bleed into their neighbours. A sky pixel keeps
  its own value. The centre always weighs 1 (it is its own
  neighbour), so a pixel whose neighbours' weights all underflow keeps its value too.
  Outputs and gradients are finite for every finite input, including sigmas -> 0 or up
  to the largest float and huge depth differences (``rel`` is clipped to ``+-1e6``;
  ``sigma_space`` is clipped to [0.02, 1e18] pixels and ``depth_sigma`` to [1e-6, 1e18],
  bounds that change no weight; a weight sum below ``sqrt(tiny)`` (1e-18 in float32) counts
  as underflowed). Depth is divided by its largest surface value first (``rel`` does not
  change), so every finite depth works, from the smallest normal number to the largest,
  also within one frame (XLA:CPU reads subnormal numbers as 0, i.e. as sky).
* Normals are renormalised (after dividing by their largest component, so tiny and huge
  ones too); zero-length (subnormal ones included: XLA:CPU reads them as 0) or non-finite
  normals count as ``(0, 0, 1)``, facing the camera.
* float16 and bfloat16 inputs are filtered in float32 and the result rounded to their dtype.
* ``separable=True`` filters along X then along Y with the same guides (the classic SSAO
  blur; 2(2r+1) taps); it approximates the ``(2r+1)^2`` 2D filter and leaks around corners
  of depth edges. Measured on smooth depth (32 x 32 noise values in [0, 1], radius 4,
  default parameters; tests/effects/test_bilateral.py holds the bounds): constant depth,
  and a plane with ``slope_compensation``, are exact (the weights become purely spatial);
  a curved bowl with slope compensation differs by < 0.005; a plane tilted by 5% / 3% of
  the depth per pixel without slope compensation by up to 0.034 (< 0.05).

Parameters live in :class:`BilateralParams` (an ``eqx.Module`` a fit can optimise); the
radius (taps each side) is a static keyword option.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxfx import _checks, _numerics
from jaxfx._numerics import compute_dtype, unit3_or_up
from jaxfx.effects._fusion import own_buffer

__all__ = ["BilateralParams", "cross_bilateral", "joint_upsample"]

_FAR = 1e30  # the depth that stands for sky and off-image taps in the tap loops: finite, so
# no inf * 0 reaches a gradient; any centre depth < 1e24 sees it at rel > 1e6 (weight 0)
_REL_CLIP = 1e6  # |rel| is clipped here: (1e6 / sigma)^2 / 2 underflows exp for sigma < 2.6e4
_SPACE_FLOOR = 0.02  # pixels: exp(-1 / (2 * 0.02^2)) = 0 already
_DEPTH_FLOOR = 1e-6  # keeps (rel / sigma)^2 <= 1e18 and its sigma-derivative finite
_SIGMA_CEIL = 1e18  # both sigmas: 1 / (2 sigma^2) <= 5e-37 leaves every weight's factor exactly 1
# (|rel| <= 1e6, |d|^2 < 1e11), and sigma^2 stays finite (sigma 3e38 had a NaN gradient)


class BilateralParams(eqx.Module):
    """Differentiable parameters of the bilateral weights (module docstring).

    Fields (scalars, Python numbers or arrays; cast to the values' dtype):
      sigma_space:  spatial Gaussian standard deviation in pixels (of the output grid),
                    default 2.5 (HBAO's ``(radius + 1) / 2`` for the default radius 4).
      depth_sigma:  standard deviation of the relative depth difference ``|dz| / z``,
                    default 0.05 (5% of the depth weighs ``exp(-1/2)``).
      normal_power: exponent ``k`` of ``max(0, n_p . n_q)^k``, default 8 (0 disables the
                    normal test: ``0^0 = 1``; any ``k > 0`` drops the neighbours that face
                    away, ``n_p . n_q <= 0``, however small ``k`` is).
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
    def of(params: BilateralParams, dtype: Any) -> _Weights:
        def scalar(name: str, floor: float | None) -> Any:
            """The field in ``dtype``; a value known while tracing stays a numpy scalar (so
            :func:`_normal_factor` can specialise on the power)."""
            v = getattr(params, name)
            if np.ndim(v) != 0:
                raise ValueError(f"BilateralParams: {name} must be a scalar, got shape {np.shape(v)}")
            xp = jnp if _numerics.static_scalar(v) is None else np
            v = xp.asarray(v).astype(dtype)
            if floor is None:
                return v
            lo, hi = xp.asarray(floor, dtype), xp.asarray(_SIGMA_CEIL, dtype)
            return np.clip(v, lo, hi) if xp is np else _numerics.clamp(v, lo, hi)

        s = scalar("sigma_space", _SPACE_FLOOR)
        d = scalar("depth_sigma", _DEPTH_FLOOR)
        return _Weights(0.5 / jnp.square(s), 0.5 / jnp.square(d), scalar("normal_power", None))


# ---------------------------------------------------------------------------- weights


def _dot3(a: jax.Array, b: jax.Array) -> jax.Array:
    """Per-pixel dot product of planar 3-vectors ``(..., 3, rows, cols)`` -> ``(..., 1, rows,
    cols)`` as three plane products (a reduction over the plane axis in the tap loop is far
    slower: docs/performance.md#planes-not-channels)."""
    return (
        a[..., 0:1, :, :] * b[..., 0:1, :, :]
        + a[..., 1:2, :, :] * b[..., 1:2, :, :]
        + a[..., 2:3, :, :] * b[..., 2:3, :, :]
    )


@jax.custom_jvp
def _inverse(z: jax.Array) -> jax.Array:
    """``1 / z`` for ``z > 0``, with the derivative ``-(dz / z) / z``: JAX's rule
    ``-dz / z^2`` overflows for ``z < 1e-19`` (float32), and times a clipped tap's zero
    slope that was NaN for depths that span 1e19:1 in one frame."""
    return 1 / z


@_inverse.defjvp
def _inverse_jvp(primals, tangents):
    (z,), (dz,) = primals, tangents
    inv = _inverse(z)
    return inv, -(dz * inv) * inv


def _centre(z_p: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Whether the centre is a surface pixel, and ``1 / z_p`` (0 on sky)."""
    valid = z_p < _FAR
    one = jnp.ones((), z_p.dtype)
    return valid, jnp.where(valid, _inverse(jnp.where(valid, z_p, one)), jnp.zeros((), z_p.dtype))


def _weight(wts: _Weights, dist2: Any, z_q, inv_p, offset, n_p, n_q, *, two_sided: bool) -> jax.Array:
    """Weight of a tap at squared distance ``dist2`` with guide depth ``z_q``:
    ``rel = z_q / z_p - offset`` (``offset`` = 1, or 1 + slope . d / z_p), one ``exp``.

    Without slope compensation ``rel >= -1``, so only its upper end needs the clip. Sky
    and off-image taps hold ``_FAR``: their ``rel`` exceeds the clip, their weight is 0."""
    rel = z_q * inv_p - offset
    clip = jnp.asarray(_REL_CLIP, rel.dtype)
    rel = jnp.clip(rel, -clip, clip) if two_sided else jnp.minimum(rel, clip)
    log_w = -(wts.half_inv_space2 * dist2) - wts.half_inv_depth2 * (rel * rel)
    if n_p is None:
        return jnp.exp(log_w)
    return _normal_factor(wts, n_p, n_q, log_w)


def _normal_factor(wts: _Weights, n_p, n_q, log_w) -> jax.Array:
    """``exp(log_w) max(0, n_p . n_q)^k``: 0 for neighbours that do not face alike when
    ``k > 0``; ``k = 0`` is ``0^0 = 1``, the normal test off (every neighbour kept).

    A power known while tracing (the default 8, or any integer 0..8 not passed as a traced
    argument) compiles to ``exp(log_w) c^k`` by multiplications: one ``log`` per tap fewer,
    the separable 960x540 radius-4 filter 1.3-1.6x faster, the full 2-D window 3.5x
    (docs/performance.md#the-whole-frame). Traced powers (a fit) keep ``exp(log_w + k log c)``
    and its gradient in ``k``."""
    k = _numerics.static_int(wts.power, 0, 8)
    if k == 0:
        return jnp.exp(log_w)
    c = _dot3(n_p, n_q)
    front = c > 0
    if k is not None:
        return jnp.where(front, jnp.exp(log_w) * _numerics.int_power(c, k), jnp.zeros((), c.dtype))
    log_c = jnp.log(jnp.where(front, c, jnp.ones((), c.dtype)))
    keep = front | (wts.power == 0)
    return jnp.where(keep, jnp.exp(log_w + wts.power * log_c), jnp.zeros((), c.dtype))


def _finish(num, den, v_p, valid_p, scale=None):
    """``num / den`` (times ``scale``, the values' :func:`_scaled_values` factor, if given) on
    surface pixels whose weights sum above ``sqrt(tiny)``; otherwise the fallback ``v_p``
    (the pixel's own value, or the nearest low-res sample). Below that sum every weight has
    underflowed in all but name, and cutting there keeps the quotient's derivative
    ``num / den^2`` finite."""
    floor = float(np.sqrt(np.finfo(den.dtype).tiny)) * 10
    ok = valid_p & (den > floor)
    q = num / jnp.where(ok, den, jnp.ones((), den.dtype))
    return jnp.where(ok, q if scale is None else q * scale, v_p)


# ---------------------------------------------------------------------------- guides


def _planes(x: jax.Array) -> jax.Array:
    """``(H, W)`` -> ``(1, H, W)``, ``(H, W, C)`` -> ``(C, H, W)``.

    Planar inside: docs/performance.md#planes-not-channels.
    """
    return x[None] if x.ndim == 2 else jnp.moveaxis(x, -1, 0)


def _unplanes(x: jax.Array, ndim: int) -> jax.Array:
    return x[0] if ndim == 2 else jnp.moveaxis(x, 0, -1)


def _guide_depth(depth: jax.Array) -> jax.Array:
    """Depth with every invalid value (non-finite or <= 0: sky) replaced by ``_FAR``."""
    ok = jnp.isfinite(depth) & (depth > 0)
    return jnp.where(ok, depth, jnp.asarray(_FAR, depth.dtype))


def _slope(z: jax.Array, axis: int) -> jax.Array:
    """Per-pixel depth slope along ``axis`` (depth units per pixel) of a guide depth: of the
    two one-sided differences to surface neighbours, the one of smaller magnitude (ties:
    the forward one); 0 without a surface neighbour or on sky."""
    n = z.shape[axis]
    far = jnp.full(z.shape[: axis % z.ndim] + (1,) + z.shape[axis % z.ndim + 1 :], _FAR, z.dtype)
    ahead = jnp.concatenate([lax.slice_in_dim(z, 1, n, axis=axis), far], axis=axis)
    behind = jnp.concatenate([far, lax.slice_in_dim(z, 0, n - 1, axis=axis)], axis=axis)
    ok_c, ok_a, ok_b = z < _FAR, ahead < _FAR, behind < _FAR
    zero = jnp.zeros((), z.dtype)
    d_a = jnp.where(ok_c & ok_a, ahead - z, zero)
    d_b = jnp.where(ok_c & ok_b, z - behind, zero)
    use_a = ok_c & ok_a & (~ok_b | (jnp.abs(d_a) <= jnp.abs(d_b)))
    return jnp.where(use_a, d_a, jnp.where(ok_c & ok_b, d_b, zero))


def _check_guides(fn: str, values: Any, depth: Any, normals: Any):
    """Checked values, depth and normals (unit planes (3, H, W)), all in the compute dtype of the
    values."""
    values = _checks.check_image(fn, values, "values")
    hw = values.shape[:2]
    cd = compute_dtype(values.dtype)
    depth = _checks.as_array(fn, "depth", depth)
    _checks.check_floating(fn, "depth", depth)
    _checks.check_shape(fn, "depth", depth, hw, what=f"(H, W) = {hw} like values")
    depth = jnp.asarray(depth).astype(cd)
    if normals is not None:
        normals = _checks.as_array(fn, "normals", normals)
        _checks.check_floating(fn, "normals", normals)
        _checks.check_shape(fn, "normals", normals, hw + (3,), what=f"(H, W, 3) = {hw + (3,)}")
        normals = _unit_normals(jnp.asarray(normals).astype(cd))
    return values.astype(cd), depth, normals


def _unit_normals(n: jax.Array) -> jax.Array:
    """(H, W, 3) normals as unit-length planes (3, H, W); zero-length or non-finite ones become
    (0, 0, 1). Combined and written as planes: reductions over a trailing axis of 3 compile to
    slow library fusions on XLA:CPU, and an (H, W, 3) result was interleaved and then transposed
    to planes again (docs/performance.md#planes-not-channels)."""
    return _numerics.materialize(jnp.stack(unit3_or_up((n[..., 0], n[..., 1], n[..., 2]))))


def _scaled_depth(*depths: jax.Array) -> tuple[jax.Array, ...]:
    """Depths scaled by the power of two at or above their common largest surface value:
    exact (so ``rel`` is bit for bit unchanged), and every finite depth lands in (0, 1], far
    below the ``_FAR`` sentinel. Invalid depth (sky) stays invalid."""
    oks = [jnp.isfinite(d) & (d > 0) for d in depths]
    big = jnp.max(
        jnp.stack([jnp.max(jnp.where(ok, d, jnp.zeros((), d.dtype))) for d, ok in zip(depths, oks, strict=True)])
    )
    big = lax.stop_gradient(jnp.where(big > 0, big, jnp.ones((), big.dtype)))  # rel does not depend on it
    _, e = jnp.frexp(big)  # big = m 2^e, m in [0.5, 1)
    half = e // 2  # two factors 2^-half, 2^-(e - half): each a normal number
    f1 = jnp.ldexp(jnp.ones((), big.dtype), -half)
    f2 = jnp.ldexp(jnp.ones((), big.dtype), half - e)
    # the two scalars in buffers: else XLA:CPU fuses frexp, the integer division and ldexp
    # into every pixel's loop of the padding that reads them (8 ns a pixel at 960x540)
    f1, f2 = _numerics.materialize((f1, f2))
    tiny = jnp.asarray(jnp.finfo(big.dtype).tiny, big.dtype)  # a depth 1e-38 of the largest: kept positive
    return tuple(
        jnp.where(ok, jnp.maximum(d * f1 * f2, tiny), jnp.asarray(jnp.inf, d.dtype))
        for d, ok in zip(depths, oks, strict=True)
    )


# ---------------------------------------------------------------------------- cross bilateral


def _combine(tap, radius: int, wts: _Weights, two_sided: bool):
    """One separable bilateral pass over taps ``-radius..radius``: ``tap(k)`` returns
    ``(values, guide depth, normals or None, slope along the pass or None)`` at offset ``k``."""
    v_p, z_p, n_p, g_p = tap(0)
    valid_p, inv_p = _centre(z_p)
    slope = None if g_p is None else g_p * inv_p
    num, den = v_p, jnp.ones_like(z_p)  # the centre weighs 1: it is its own neighbour
    for k in range(-radius, radius + 1):
        if k == 0:
            continue
        v_q, z_q, n_q, _ = tap(k)
        offset = 1.0 if slope is None else 1.0 + slope * k
        w = _weight(wts, float(k * k), z_q, inv_p, offset, n_p, n_q, two_sided=two_sided)
        num = num + w * v_q
        den = den + w
    return _finish(num, den, v_p, valid_p)


def _separable_bilateral(v, z, n, wts, radius, slope):
    """X pass then Y pass on planar arrays padded once with off-image values (v 0, depth
    ``_FAR``): taps are plain slices and the border needs no special case.

    The X pass runs on the flattened padded rows (taps never leave their row: the padding
    is ``radius`` wide) and also filters the padding rows, which are sky and so stay 0 /
    ``_FAR``; its output goes into a buffer of its own
    (:func:`jaxfx.effects._fusion.own_buffer`), and the Y pass reads it with row slices.
    """
    r = radius
    h, w = z.shape[-2:]
    rows, cols = h + 2 * r, w + 2 * r  # the X pass output: image plus padding

    def pad(a, fill):  # one spare row above and below for the flat taps
        if a is None:
            return None
        # the guides' arithmetic in a buffer of its own first: fused into the pad's loop over
        # every output element it ran at 1.6 ns an element, a plain pad at 0.3
        return jnp.pad(_numerics.materialize(a), ((0, 0), (r + 1, r + 1), (r, r)), constant_values=fill)

    g_x = _slope(z, -1) if slope else None
    g_y = _slope(z, -2) if slope else None
    vp, zp, np_, gxp = pad(v, 0.0), pad(z, _FAR), pad(n, 0.0), pad(g_x, 0.0)

    def x_pass(vp, zp, np_, gxp):
        def flat(a, k):
            if a is None:
                return None
            f = a.reshape(a.shape[0], -1)
            return lax.slice_in_dim(f, cols + k, cols + k + rows * cols, axis=-1).reshape(a.shape[0], rows, cols)

        return _combine(lambda k: (flat(vp, k), flat(zp, k), flat(np_, k), flat(gxp, 0)), r, wts, slope)

    vx = own_buffer(x_pass, vp, zp, np_, gxp)
    zc, nc = zp[:, 1 : rows + 1], None if np_ is None else np_[:, 1 : rows + 1]
    gyc = None if g_y is None else jnp.pad(g_y, ((0, 0), (r, r), (r, r)))

    def y_tap(k):
        def at(a, dk):
            return None if a is None else a[:, r + dk : r + dk + h, r : r + w]

        return at(vx, k), at(zc, k), at(nc, k), at(gyc, 0)

    return _combine(y_tap, r, wts, slope)


def _full_bilateral(v, z, n, wts, radius, slope):
    """The (2r+1)^2 filter: a fori_loop over window rows, the 2r+1 columns unrolled."""
    h, w = z.shape[-2:]
    r = radius
    pad = ((0, 0), (r, r), (r, r))
    vp = jnp.pad(v, pad)
    zp = jnp.pad(z, pad, constant_values=_FAR)
    n_pad = None if n is None else jnp.pad(n, pad)
    valid_p, inv_p = _centre(z)
    slope_x = _slope(z, -1) * inv_p if slope else None
    slope_y = _slope(z, -2) * inv_p if slope else None
    dtype = v.dtype

    def row(i, carry):
        num, den = carry
        dy = (i - r).astype(dtype)

        def rows_of(a):
            return lax.dynamic_slice_in_dim(a, i, h, axis=-2)

        v_r, z_r = rows_of(vp), rows_of(zp)
        n_r = None if n_pad is None else rows_of(n_pad)
        for dx in range(-r, r + 1):

            def cols(a, dx=dx):
                return lax.slice_in_dim(a, r + dx, r + dx + w, axis=-1)

            offset = 1.0 if slope_x is None else 1.0 + slope_x * dx + slope_y * dy
            n_q = None if n_r is None else cols(n_r)
            wgt = _weight(wts, dy * dy + dx * dx, cols(z_r), inv_p, offset, n, n_q, two_sided=slope)
            if dx == 0:  # the centre is counted once, with weight 1, before the loop
                wgt = jnp.where(i == r, jnp.zeros((), dtype), wgt)
            num = num + wgt * cols(v_r)
            den = den + wgt
        return num, den

    num, den = lax.fori_loop(0, 2 * r + 1, row, (v, jnp.ones(z.shape, dtype)))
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
    optionally ``normals`` (module docstring for the weights; docs/references.md#bilateral-filtering).

    ``values`` ``(H, W)`` or ``(H, W, C)`` (e.g. raw SSAO), ``depth`` ``(H, W)`` linear
    view-space depth (``+inf`` = sky), ``normals`` ``(H, W, 3)`` unit view-space normals or
    None (no normal term). ``radius`` (taps each side, >= 1, default 4: 9 taps) and
    ``separable`` (X pass then Y pass, default; False: the full 2D window) are static;
    ``slope_compensation`` extrapolates the centre depth along its slope before comparing.
    Taps outside the image are left out (weight 0), as sky taps are. Returns the values'
    shape and dtype; differentiable in values, depth, normals and ``params``.

    Example: ``ao = cross_bilateral(ao_raw, gbuf.depth, gbuf.normal, BilateralParams(depth_sigma=0.02))``.

    Args:
      values: ``(H, W)`` or ``(H, W, C)`` floating values to filter.
      depth: ``(H, W)`` linear depth; normals: ``(H, W, 3)`` or None.
      params: :class:`BilateralParams`; radius, separable, slope_compensation: as above.
    Returns:
      The values' shape and dtype.
    Raises:
      ValueError: shapes that do not match, radius < 1.
      TypeError: non-floating arrays, params not a BilateralParams, non-bool flags.
    """
    fn = "cross_bilateral"
    out_dtype = _checks.dtype_of(fn, "values", values)
    values, depth, normals = _check_guides(fn, values, depth, normals)
    (depth,) = _scaled_depth(depth)
    r = _checks.check_positive_int(fn, "radius", radius)
    if not isinstance(separable, bool) or not isinstance(slope_compensation, bool):
        raise TypeError(
            f"{fn}: separable and slope_compensation must be bools, got {separable!r}, {slope_compensation!r}"
        )
    if not isinstance(params, BilateralParams):
        raise TypeError(f"{fn}: params must be a BilateralParams, got {type(params).__name__}")
    wts = _Weights.of(params, values.dtype)
    v = _planes(values)
    z = _guide_depth(depth)[None]
    n = normals  # (3, H, W) planes, or None
    sky = z >= _FAR
    zero = jnp.zeros((), v.dtype)
    # sky values never reach a neighbour, not even as 0 * NaN; the sky keeps its own
    v_in, scale = _scaled_values(jnp.where(sky, zero, v))
    out = (_separable_bilateral if separable else _full_bilateral)(v_in, z, n, wts, r, slope_compensation)
    return _unplanes(jnp.where(sky, v, out * scale), values.ndim).astype(out_dtype)


def _scaled_values(v: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(v / s, s)`` with ``s`` a power of two, 1 unless the largest ``|v|`` exceeds 256, else
    that largest's power of two (:func:`jaxfx._numerics.pow2_scale`) over 256. Exact, so the
    filtered values are bit for bit those of ``v``: the weighted sums of values near the
    largest float (1e37 and up in float32, 81 taps) no longer overflow to inf, and the
    gradients' sums, which carry ``s`` times the output's cotangent, have 256 to spare."""
    scale = jnp.maximum(_numerics.pow2_scale(jnp.max(jnp.abs(v))) * (2.0**-8), jnp.ones((), v.dtype))
    scale = _numerics.materialize(scale)  # as _scaled_depth's factors: not recomputed per pixel
    return v / scale, scale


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
    # the block sums in a buffer of their own: fused into their consumers, the masked normals
    # were written out at full resolution and the sums recomputed for every output channel
    s = _numerics.materialize(m[:, 0::2, 0::2] + m[:, 0::2, 1::2] + m[:, 1::2, 0::2] + m[:, 1::2, 1::2])
    norm2 = _dot3(s, s)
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
    full-resolution depth (and normals), docs/references.md#bilateral-filtering.

    ``low_values`` ``(h, w)`` or ``(h, w, C)`` and ``low_depth`` ``(h, w)`` are at half
    resolution, ``high_depth`` ``(H, W)`` and ``high_normals`` ``(H, W, 3)`` (optional) at
    full resolution, with ``h`` = ``ceil(H/2)`` or ``floor(H/2)`` (likewise ``w``; both
    name the same grid). Grid convention (docs/design.md#conventions pixel centres): low-res pixel ``k``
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

    Args:
      low_values, low_depth: half-resolution values and depth; high_depth, high_normals:
        full-resolution guides (normals optional); params: :class:`BilateralParams`;
        radius: low-res taps each side (>= 1).
    Returns:
      ``(H, W)`` or ``(H, W, C)`` in the values' dtype (half precision computed in float32).
    Raises:
      ValueError: sizes that do not match (low must be ceil or floor of half), radius < 1.
      TypeError: non-floating arrays, params not a BilateralParams.
    """
    fn = "joint_upsample"
    low_values = _checks.check_image(fn, low_values, "low_values")
    out_dtype = low_values.dtype
    hl, wl = low_values.shape[:2]
    low_depth = _checks.as_array(fn, "low_depth", low_depth)
    high_depth = _checks.as_array(fn, "high_depth", high_depth)
    _checks.check_floating(fn, "low_depth", low_depth)
    _checks.check_shape(fn, "low_depth", low_depth, (hl, wl), what=f"(h, w) = {(hl, wl)} like low_values")
    _checks.check_floating(fn, "high_depth", high_depth)
    _checks.check_ndim(fn, "high_depth", high_depth, (2,), what="(H, W)")
    h, w = np.shape(high_depth)
    _check_low(fn, "low_values.shape[0]", hl, h)
    _check_low(fn, "low_values.shape[1]", wl, w)
    if high_normals is not None:
        high_normals = _checks.as_array(fn, "high_normals", high_normals)
        _checks.check_floating(fn, "high_normals", high_normals)
        _checks.check_shape(fn, "high_normals", high_normals, (h, w, 3), what=f"(H, W, 3) = {(h, w, 3)}")
    if not isinstance(params, BilateralParams):
        raise TypeError(f"{fn}: params must be a BilateralParams, got {type(params).__name__}")
    big_r = _checks.check_positive_int(fn, "radius", radius)
    dtype = compute_dtype(out_dtype)
    low_values = low_values.astype(dtype)
    low_depth, high_depth = _scaled_depth(jnp.asarray(low_depth).astype(dtype), jnp.asarray(high_depth).astype(dtype))
    if high_normals is not None:
        high_normals = _unit_normals(jnp.asarray(high_normals).astype(dtype))
    wts = _Weights.of(params, dtype)
    hc, wc = (h + 1) // 2, (w + 1) // 2  # the ceil grid; a floor grid lacks its last row/column

    v = _planes(low_values)
    near = jnp.pad(v, ((0, 0), (0, hc - hl), (0, wc - wl)), mode="edge")  # the fallback sample
    pad = ((0, 0), (big_r, big_r), (big_r, big_r))
    # the guide depth in a buffer of its own before the padding (as _separable_bilateral's
    # guides): fused into the pad's loop over every output element it ran at 3 ns an element
    z_l = jnp.pad(
        _pad_to(_numerics.materialize(_guide_depth(jnp.asarray(low_depth).astype(dtype)))[None], hc, wc, _FAR),
        pad,
        constant_values=_FAR,
    )
    v_sky_zero = jnp.where(_guide_depth(jnp.asarray(low_depth).astype(dtype))[None] < _FAR, v, jnp.zeros((), dtype))
    v_sky_zero, scale = _scaled_values(v_sky_zero)
    v_l = jnp.pad(_pad_to(v_sky_zero, hc, wc, 0.0), pad)  # low-res sky values reach no one
    z_h = _pad_to(_guide_depth(jnp.asarray(high_depth).astype(dtype))[None], 2 * hc, 2 * wc, _FAR)
    if high_normals is not None:  # read by the phase split and, 12 times a block, by the box normals
        z_h = _numerics.materialize(z_h)
    n_h = n_l = None
    if high_normals is not None:
        n_h = _pad_to(high_normals, 2 * hc, 2 * wc, 0.0)
        n_l = jnp.pad(_box_normals(n_h, z_h < _FAR), pad)

    def by_phase(a):  # (P, 2hc, 2wc) -> (4, P, hc, wc): one transpose, then contiguous reads
        return a.reshape(a.shape[0], hc, 2, wc, 2).transpose(2, 4, 0, 1, 3).reshape(4, a.shape[0], hc, wc)

    def phases(v_l, z_l, z_h, n_h, n_l):
        """The four full-res phases (2i + py, 2j + px), stacked on a leading axis."""

        def low_tap(a, oy, ox):
            return a[:, big_r + oy : big_r + oy + hc, big_r + ox : big_r + ox + wc]

        out = []
        for py in (0, 1):
            for px in (0, 1):
                z_p = z_h[2 * py + px]
                n_p = None if n_h is None else n_h[2 * py + px]
                valid_p, inv_p = _centre(z_p)
                num = den = None
                for oy in range(-big_r + py, big_r + py):
                    for ox in range(-big_r + px, big_r + px):
                        dist2 = (2 * oy + 0.5 - py) ** 2 + (2 * ox + 0.5 - px) ** 2
                        n_q = None if n_l is None else low_tap(n_l, oy, ox)
                        wgt = _weight(wts, dist2, low_tap(z_l, oy, ox), inv_p, 1.0, n_p, n_q, two_sided=False)
                        v_q = low_tap(v_l, oy, ox)
                        num = wgt * v_q if num is None else num + wgt * v_q
                        den = wgt if den is None else den + wgt
                out.append(_finish(num, den, near, valid_p, scale))
        return jnp.stack(out)

    # computed into a buffer of their own (fused into the interleave, each output element
    # would branch over the phases: 5x slower), then interleaved by one transpose. (Running
    # the phases side by side on a leading axis compiles 2x faster but runs 1.3x slower.)
    c = v.shape[0]
    ph = own_buffer(phases, v_l, z_l, by_phase(z_h), None if n_h is None else by_phase(n_h), n_l)
    out = ph.reshape(2, 2, c, hc, wc).transpose(2, 3, 0, 4, 1).reshape(c, 2 * hc, 2 * wc)[:, :h, :w]
    return _unplanes(out, low_values.ndim).astype(out_dtype)
