"""SDF decals: a texture placed on a surface by an affine map of its uv, shaded per screen
pixel with :func:`~jaxfx.effects.sdf.render.render` (docs/references.md#signed-distance-fields).
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks, _numerics
from jaxfx.effects._fusion import own_buffer
from jaxfx.effects.sdf import _args
from jaxfx.effects.sdf.render import SDFStyle, effect_reach, over, render, style_layers

__all__ = ["decal_transform", "decal"]


def decal_transform(center: Any, size: Any, *, rotation: Any = 0.0, dtype: Any = None) -> jax.Array:
    """Affine map (2, 3) from a surface's uv to decal uv for a decal centred at ``center``
    (2,) in surface uv, ``size`` (2,) its extent ``(du, dv)`` in surface uv, turned by
    ``rotation`` radians (counter-clockwise in uv): ``decal_uv = A @ (uv, 1)`` with
    ``A = [R(-rotation) / size | 0.5 - R(-rotation) center / size]``. Differentiable.

    Args:
      center: (2,) decal centre in surface uv.
      size: (2,) decal extent ``(du, dv)`` in surface uv, > 0.
      rotation: scalar, radians.
      dtype: float dtype of the map (default float32; half precision computed in float32).
    Returns:
      (2, 3) affine map, ``dtype``.
    Raises:
      TypeError: inputs that are not numbers, a bad ``dtype``.
      ValueError: shapes other than (2,) / scalar, non-finite values, ``size`` <= 0 or below
        ``sqrt(tiny)`` of the compute dtype (1.1e-19 in float32).
    """
    fn = "decal_transform"
    out_dt = _numerics.output_dtype(fn, dtype)
    dt = _numerics.compute_dtype(out_dt)
    c = _args.as_array(fn, "center", center).astype(dt)
    s = _args.as_array(fn, "size", size).astype(dt)
    if c.shape != (2,) or s.shape != (2,):
        raise ValueError(f"{fn}: center and size must be (2,), got {c.shape} and {s.shape}")
    if np.ndim(rotation) != 0:
        raise ValueError(f"{fn}: rotation must be a scalar (radians), got shape {np.shape(rotation)}")
    _args.check_finite(fn, "center", center)
    _args.check_finite(fn, "size", size, positive=True)
    _args.check_finite(fn, "rotation", rotation)
    # 1 / size must stay a finite number with a finite derivative in the compute dtype: a
    # size of 1e-38 flushed to 0 in float32 (a NaN map), 1e-19 had NaN derivatives
    smallest = float(np.sqrt(np.finfo(dt).tiny))
    known = _numerics.concrete(size, np.float64)
    if known is not None and np.min(known) < smallest:
        raise ValueError(
            f"{fn}: size must be >= {smallest:.3g} in {np.dtype(dt).name} (sqrt of the smallest normal), got {size!r}"
        )
    s = jnp.maximum(s, jnp.asarray(smallest, dt))  # a traced size: clipped there
    th = jnp.asarray(rotation, dt)
    cos, sin = jnp.cos(th), jnp.sin(th)
    rot = jnp.stack([jnp.stack([cos, sin]), jnp.stack([-sin, cos])])  # R(-theta)
    lin = rot / s[:, None]
    return jnp.concatenate([lin, (0.5 - lin @ c)[:, None]], axis=1).astype(out_dt)


def _affine(suv: jax.Array, a: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The decal uv planes ``(u, v)`` of the surface uv ``suv`` (..., 2) under ``a`` (2, 3), for
    the shading (:func:`_decal_uv`) and the tiles' flags (:func:`_sees_decal`)."""
    x, y = suv[..., 0], suv[..., 1]
    return tuple(a[i, 0] * x + a[i, 1] * y + a[i, 2] for i in range(2))


@functools.partial(jax.jit, static_argnames="decal_space")
def _decal_uv(suv, a, duv_dx, duv_dy, *, decal_space=False):
    """Decal uv and its screen derivatives, ``(uv, ddx, ddy)``, each a (2, ...) stack of its u
    and v planes shaped like ``suv[..., 0]``. The derivatives: where ``duv_dx`` is None the
    decal uv's own quad differences (a GPU's ``dFdx`` of the decal uv), of its two planes
    written once, one per 2 x 2 quad (2, H // 2, W // 2), which :func:`_pixels` spreads over
    the quad's pixels inside their readers (against six full planes written first: the 1080p
    decal 1.05-1.08x; against the surface uv's quads through the affine map 1.05-1.09x
    before that). With ``decal_space``, ``duv_dx``/``duv_dy`` themselves; else the surface
    uv's derivatives through ``transform[:, :2]``."""
    u, v = _affine(suv, a)
    if duv_dx is None:
        uv = _numerics.materialize(jnp.stack([u, v]))
        return (uv, *_numerics.quad_differences(uv, 1, per_quad=True))
    if decal_space:
        return jnp.stack([u, v]), jnp.moveaxis(duv_dx, -1, 0), jnp.moveaxis(duv_dy, -1, 0)

    def apply(d):  # (..., 2) -> the planes of A[:, :2] d
        return jnp.stack([a[0, 0] * d[..., 0] + a[0, 1] * d[..., 1], a[1, 0] * d[..., 0] + a[1, 1] * d[..., 1]])

    return jnp.stack([u, v]), apply(duv_dx), apply(duv_dy)


def _pixels(d: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Per-quad planes (2, H // 2, W // 2) of :func:`_decal_uv` spread to the quads' pixels,
    (2, H, W) (full planes pass unchanged)."""
    return d if d.shape[1:] == shape else _numerics.spread_quads(d, 1, *shape)


def decal(
    texture: jax.Array,
    surface_uv: jax.Array,
    transform: jax.Array,
    mask: jax.Array | None = None,
    duv_dx: jax.Array | None = None,
    duv_dy: jax.Array | None = None,
    params: SDFStyle = SDFStyle(),
    *,
    spread: Any,
    combine: str | None = None,
    units: str = "texels",
    check_spread: bool = True,
    layers: tuple[str, ...] | None = None,
    onto: jax.Array | None = None,
    tile: int | None = 32,
) -> jax.Array:
    """An SDF decal on a surface, per screen pixel, ready to composite (:func:`over`).

    ``surface_uv`` is the per-pixel uv of the surface (a G-buffer's ``uv``, (H, W, 2));
    ``transform`` (2, 3) (:func:`decal_transform`) maps it to decal uv, where the decal
    is ``[0, 1]^2``; outside it the texture reads 0 (far outside: transparent,
    ``wrap="border"``). Anti-aliasing uses the screen-space derivatives of the decal uv:
    ``transform[:, :2]`` times the surface's ``duv_dx``/``duv_dy`` when given (exact, e.g.
    from :func:`jaxfx.texture.uv_derivatives`), else the decal uv's finite differences over
    2 x 2 pixel quads as a GPU computes them (``dFdx``; as
    :func:`jaxfx.texture.uv_derivatives_quad` of the decal uv). ``mask``
    (H, W) bool (the G-buffer's mask, or ``prim_id == k`` for one primitive) zeroes
    the decal elsewhere. Magnifications from below 1 to 64x and more stay sharp (the
    alpha test on the interpolated distance, Green 2007).

    Culling: a decal usually covers a small part of the frame, and far outside its
    rectangle it is exactly 0 (every tap reads the border, the distance is the saturated
    ``-spread``, and the effects and the anti-aliasing ramp's floor reach less than the
    spread). The frame is cut into ``tile`` x ``tile`` pixel tiles, and a tile none of whose pixels
    has its decal uv - or the shadow's lookup - within 2 texels of ``[0, 1]^2`` (where
    ``mask`` holds) is skipped; the others are shaded 8 at a time (a ``lax.scan`` of
    ``lax.cond`` steps over the flagged tiles; under ``vmap``, a tile that one item of the
    batch sees is computed for all). The result is the one-pass result
    (the same arithmetic per pixel; odd frames take the quads of the whole frame). A style
    reaching as far as the spread (its far field is not 0: ``check_spread=False``) runs in
    one pass (traced: every tile is taken), as does ``units="pixels"``. ``onto`` composites
    the decal onto an image ("over", :func:`~jaxfx.effects.sdf.render.over`) inside the
    tiles it touches: skipped tiles are not written at all (the pipeline's decal pass; 2.8x
    faster than the one-pass decal and a separate ``over`` for two decals covering 2% of a
    960x540 frame).

    Args:
      texture: (h, w) or (h, w, C) SDF texture.
      surface_uv: (H, W, 2) surface uv.
      transform: (2, 3) surface uv -> decal uv.
      mask: optional (H, W) bool.
      duv_dx, duv_dy: optional (H, W, 2) surface uv derivatives per pixel.
      params, spread, combine, units, check_spread, layers: as :func:`render`.
      onto: optional (H, W, 3) RGB or (H, W, 4) premultiplied RGBA image to composite the
        decal onto.
      tile: tile size in pixels for culling (even; default 32), or None for one pass over
        every pixel.
    Returns:
      (H, W, 4) premultiplied RGBA, the texture's dtype (half precision computed in
      float32); with ``onto``, ``onto`` with the decal composited, ``onto``'s shape and dtype.
    Raises:
      TypeError: non-float texture, uv, transform, derivatives or ``onto``, a non-bool mask.
      ValueError: shapes other than the above, one derivative without the other, a frame
        under 2 x 2 pixels without derivatives (its quads give them), an odd or non-positive
        ``tile``, and as :func:`~jaxfx.effects.sdf.render.render`.
    """
    fn = "decal"
    surface_uv = _args.as_float_array(fn, "surface_uv", surface_uv)
    _checks.check_ndim(fn, "surface_uv", surface_uv, (3,), what="(H, W, 2)")
    _checks.check_trailing(fn, "surface_uv", surface_uv, 2)
    transform = _args.as_float_array(fn, "transform", transform)
    _checks.check_shape(fn, "transform", transform, (2, 3))
    texture = _checks.check_image(fn, _args.as_float_array(fn, "texture", texture), "texture")
    out_dt = texture.dtype
    dt = _numerics.compute_dtype(out_dt)
    texture = texture.astype(dt)
    suv = surface_uv.astype(dt)
    a = transform.astype(dt)
    if (duv_dx is None) != (duv_dy is None):
        raise ValueError(f"{fn}: give both duv_dx and duv_dy or neither")
    if duv_dx is None and min(suv.shape[:2]) < 2:
        raise ValueError(
            f"{fn}: surface_uv must be at least 2 x 2 pixels for its quad derivatives, got (H, W) = "
            f"{suv.shape[:2]} (give duv_dx and duv_dy)"
        )
    if duv_dx is not None:
        for name, dv in (("duv_dx", duv_dx), ("duv_dy", duv_dy)):
            _checks.check_shape(fn, name, _args.as_float_array(fn, name, dv), suv.shape)
        duv_dx, duv_dy = jnp.asarray(duv_dx, dt), jnp.asarray(duv_dy, dt)
    if mask is not None:
        mask = _args.as_array(fn, "mask", mask)
        _checks.check_shape(fn, "mask", mask, suv.shape[:2])
        if mask.dtype != jnp.bool_:
            raise TypeError(f"{fn}: mask must be a bool array, got {mask.dtype}")
    if not isinstance(params, SDFStyle):
        raise TypeError(f"{fn}: params must be an SDFStyle, got {type(params).__name__}")
    # the optional layers drawn, decided once for render, the far-field test and the tiles
    layers = style_layers(params) if layers is None else _args.check_layers(fn, layers)
    if onto is not None:
        onto = _args.as_float_array(fn, "onto", onto)
        if onto.shape[:2] != suv.shape[:2] or onto.ndim != 3 or onto.shape[2] not in (3, 4):
            raise ValueError(
                f"{fn}: onto must be (H, W, 3) or (H, W, 4) with surface_uv's H, W, got shape {onto.shape}"
            )
    if tile is not None:
        tile = _checks.check_positive_int(fn, "tile", tile)
        if tile < 2 or tile % 2:
            raise ValueError(f"{fn}: tile must be an even number of pixels >= 2 (whole 2 x 2 quads), got {tile}")

    h, w = suv.shape[:2]
    far_zero = _far_field_zero(params, layers, spread, units)
    one_pass = tile is None or (h <= tile and w <= tile) or far_zero is False
    decal_space = False  # duv_dx / duv_dy are the surface uv's derivatives
    if not one_pass and duv_dx is None and (h % 2 or w % 2):
        # an odd frame's last tile would start on an odd row or column: take the quads of
        # the whole frame (a tile's own quads pair the same pixels only from an even start)
        _, ddx, ddy = _decal_uv(suv, a, None, None)
        duv_dx, duv_dy = (jnp.moveaxis(_pixels(d, (h, w)), 0, -1) for d in (ddx, ddy))
        decal_space = True

    def shade(planes):
        uv, ddx, ddy = planes
        pair = lambda p: jnp.moveaxis(_pixels(p, uv.shape[1:]), 0, -1)  # noqa: E731
        return render(
            texture,
            pair(uv),
            pair(ddx),
            pair(ddy),
            params,
            spread=spread,
            combine=combine,
            units=units,
            wrap="border",
            check_spread=check_spread,
            layers=layers,
        )

    def body(suv, mask, duv_dx, duv_dy, below):
        # decal uv in a buffer of its own: XLA:CPU would otherwise recompute the affine map
        # (and the quad differences) inside every gather tap and tangent (measured 2x)
        out = own_buffer(shade, _decal_uv(suv, a, duv_dx, duv_dy, decal_space=decal_space))
        if mask is not None:
            out = jnp.where(mask[..., None], out, jnp.zeros_like(out))
        out = out.astype(out_dt)
        return out if below is None else over(out, below).astype(below.dtype)

    if one_pass:
        return body(suv, mask, duv_dx, duv_dy, onto)
    visible = _sees_decal(suv, a, _margin(texture.shape[:2], params, layers, dt), mask)
    return _culled(body, suv, mask, duv_dx, duv_dy, onto, tile, out_dt, far_zero, visible)


def _margin(tex_hw: tuple[int, int], params: SDFStyle, layers: tuple[str, ...], dt: Any) -> list[jax.Array]:
    """How far outside ``[0, 1]^2`` (in decal uv, along u and v) a pixel's taps, or the
    shadow lookup's, still read the texture: the bilinear footprint's 2 texels (plus the
    shadow's offset)."""
    margin = [jnp.asarray(2.0 / n, dt) for n in (tex_hw[1], tex_hw[0])]
    if "shadow" in layers:
        off = jnp.abs(jnp.asarray(params.shadow_offset, dt))
        margin = [margin[0] + off[0], margin[1] + off[1]]
    return margin


def _within(u: jax.Array, v: jax.Array, margin: list[jax.Array]) -> jax.Array:
    """Bool: the decal uv ``(u, v)`` is finite and within ``margin`` of ``[0, 1]^2``."""
    ok = jnp.isfinite(u) & jnp.isfinite(v)
    for d, m in ((u, margin[0]), (v, margin[1])):
        ok = ok & (d >= -m) & (d <= 1 + m)
    return ok


def _sees_decal(suv: jax.Array, a: jax.Array, margin: list[jax.Array], mask: jax.Array | None) -> jax.Array:
    """(H, W) bool: the pixel's decal uv lies within ``margin`` of ``[0, 1]^2`` (some tap reads
    the texture) and ``mask`` holds: the tiles' flags, from the surface uv."""
    visible = _within(*_affine(suv, a), margin)
    return visible if mask is None else visible & mask


def _far_field_zero(params: SDFStyle, layers: tuple[str, ...], spread, units: str) -> Any:
    """Whether :func:`decal` is 0 wherever its texture (and the shadow's lookup) reads only
    the border: its effects, and half the anti-aliasing ramp's floor, reach less than
    ``spread`` texels. There the decoded distance is the constant ``-spread``, its slope 0,
    and the ramp its floor, at most ``1e-3 aa_width`` texels wide
    (:func:`~jaxfx.effects.sdf.render.render`); a ramp of width ``w`` covers distances above
    ``-w / 2``. A bool when known while tracing, else a traced bool (the tiles test it at
    run time); False with ``units="pixels"``, whose widths grow with each pixel's footprint."""
    if units == "pixels":  # widths scale with each pixel's footprint: not bounded far away
        return False
    reach = effect_reach(params, layers) + 0.5e-3 * jnp.asarray(params.aa_width)
    c, s = _numerics.concrete(reach), _numerics.concrete(spread)
    if c is not None and s is not None:
        return bool(np.all(c < s))
    return jnp.asarray(reach) < jnp.asarray(spread)


def _culled(body, suv, mask, duv_dx, duv_dy, onto, tile, out_dt, far_zero, visible):
    """``body`` on the ``tile`` x ``tile`` tiles of the frame that can see the decal, the
    others left 0 (or ``onto``), in groups of tiles side by side (each tile's rows and
    columns even, so its quads are its own). A pixel can see it where ``visible``
    (:func:`_sees_decal`: its decal uv, or the shadow lookup's, lies within 2 texels of
    ``[0, 1]^2``, beyond which every tap reads the border and ``body`` gives 0, and ``mask``
    holds); every pixel can when ``far_zero`` (traced) is False
    (:func:`jaxfx._numerics.culled_tiles`). The last tile of a row or column is moved back to
    end at the frame's edge (overlapping its neighbour, whose pixels it computes again to the
    same values: ``onto`` is read, not the running result)."""
    h, w = suv.shape[:2]

    def draw(res, cut, put):
        # the tile's inputs cut and its result written inside the taken branch: a skipped tile
        # costs nothing and passes the result on untouched (XLA updates it in place); cut
        # outside, or written back in every step, cost the pass 1.3x and 1.22x
        return put(res, body(*(cut(v) for v in (suv, mask, duv_dx, duv_dy, onto))))

    init = onto if onto is not None else jnp.zeros((h, w, 4), out_dt)
    everywhere = None if isinstance(far_zero, bool) else ~far_zero  # traced: the field may not be 0
    return _numerics.culled_tiles(draw, init, visible, tile, everywhere=everywhere)
