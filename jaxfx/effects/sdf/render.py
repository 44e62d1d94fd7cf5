"""Alpha-tested magnification of SDF textures with anti-aliasing and effects (outline, glow,
drop shadow), and the Porter-Duff "over" that composites the result (Green 2007;
docs/references.md#signed-distance-fields).

:func:`render` returns *premultiplied* RGBA ``(..., 4)``; style colours are straight RGBA.
Half-precision inputs are computed in float32 and the result converted back.
"""

from __future__ import annotations

import functools
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks, _numerics
from jaxfx import texture as _texture
from jaxfx.effects._fusion import own_buffer
from jaxfx.effects.sdf import _args
from jaxfx.effects.sdf import encode as _encode

__all__ = ["SDFStyle", "LAYERS", "style_layers", "effect_reach", "render", "over"]


_STYLE_FIELDS = (
    "color",
    "outline_color",
    "glow_color",
    "shadow_color",
    "dilate",
    "softness",
    "outline_inner",
    "outline_outer",
    "glow_width",
    "shadow_softness",
    "aa_width",
    "shadow_offset",
)
LAYERS = _args.LAYERS
"""The optional layers of an :class:`SDFStyle` that :func:`render` can leave out of its program,
``("glow", "shadow")`` (the fill and the outline are always computed)."""
_DUV_MAX = 1e14  # uv per pixel; see _render_core
_WIDTHS = ("dilate", "softness", "outline_inner", "outline_outer", "glow_width", "shadow_softness")


class SDFStyle(eqx.Module):
    """Look of an SDF glyph (Green 2007 §3-4). Differentiable fields (Python numbers or
    arrays; colours are *straight* (not premultiplied) RGBA in [0, 1]):

      color:           fill colour, default opaque white ``(1, 1, 1, 1)``.
      dilate:          moves the edge outwards by this distance (bold; negative thins),
                       default 0.
      softness:        extra edge blur, the width of the alpha ramp added to the
                       anti-aliasing width, default 0 (soft edges).
      outline_inner:   width of the outline band inside the edge, default 0.
      outline_outer:   width of the outline band outside the edge, default 0.
      outline_color:   default opaque black.
      glow_width:      outer glow, fading with a smoothstep over this distance outside
                       the glyph (and its outline), default 0.
      glow_color:      default ``(1, 0.8, 0.2, 0)``: alpha 0, no glow.
      shadow_offset:   drop shadow displacement ``(du, dv)`` in texture uv, default
                       ``(0.02, 0.03)``.
      shadow_softness: width of the shadow's alpha ramp, default 1.
      shadow_color:    default ``(0, 0, 0, 0)``: alpha 0, no shadow.
      aa_width:        anti-aliasing ramp in *screen pixels* (1 = a box filter over a
                       pixel, exact coverage of a straight edge), default 1.

    Distances and widths are in texels of the SDF texture, or in screen pixels with
    ``render(..., units="pixels")``.

    Raises:
      TypeError: a field that is not a number or array of numbers.
      ValueError: colours not RGBA (4,) in [0, 1], ``shadow_offset`` not (2,), widths
        not finite scalars >= 0, non-finite ``dilate`` or offset (concrete fields only).
    """

    color: Any = (1.0, 1.0, 1.0, 1.0)
    dilate: Any = 0.0
    softness: Any = 0.0
    outline_inner: Any = 0.0
    outline_outer: Any = 0.0
    outline_color: Any = (0.0, 0.0, 0.0, 1.0)
    glow_width: Any = 0.0
    glow_color: Any = (1.0, 0.8, 0.2, 0.0)
    shadow_offset: Any = (0.02, 0.03)
    shadow_softness: Any = 1.0
    shadow_color: Any = (0.0, 0.0, 0.0, 0.0)
    aa_width: Any = 1.0

    def __check_init__(self):
        for name in ("color", "outline_color", "glow_color", "shadow_color"):
            if np.shape(getattr(self, name)) != (4,):
                raise ValueError(f"SDFStyle: {name} must be RGBA (4,), got shape {np.shape(getattr(self, name))}")
            c = _args_concrete("SDFStyle", name, getattr(self, name))
            if c is not None and not np.all((c >= 0) & (c <= 1)):
                raise ValueError(f"SDFStyle: {name} must be straight RGBA in [0, 1], got {c}")
        if np.shape(self.shadow_offset) != (2,):
            raise ValueError(f"SDFStyle: shadow_offset must be (2,), got shape {np.shape(self.shadow_offset)}")
        for name in _WIDTHS + ("aa_width",):
            if np.ndim(getattr(self, name)) != 0:
                raise ValueError(f"SDFStyle: {name} must be a scalar, got shape {np.shape(getattr(self, name))}")
        for name in ("softness", "outline_inner", "outline_outer", "glow_width", "shadow_softness", "aa_width"):
            _args.check_finite("SDFStyle", name, getattr(self, name), positive=True, allow_zero=True)
        for name in ("dilate", "shadow_offset"):
            _args.check_finite("SDFStyle", name, getattr(self, name))


def _args_concrete(fn: str, name: str, value: Any) -> np.ndarray | None:
    """A concrete style field as float64 (``None`` when traced), checked finite."""
    _args.check_finite(fn, name, value)
    return _numerics.concrete(value, np.float64)


def _is_zero(x: Any) -> bool:
    """True when ``x`` is concretely 0 (a layer that can be left out of the program)."""
    c = _numerics.concrete(x)
    return c is not None and bool(np.all(c == 0))


def style_layers(params: SDFStyle = SDFStyle()) -> tuple[str, ...]:
    """The optional layers (:data:`LAYERS`) that ``params`` draws: ``"glow"`` unless its
    alpha or its width is concretely 0, ``"shadow"`` unless its alpha is concretely 0. A
    traced field counts as drawing (its value is not known while tracing). This is what
    :func:`render` computes with ``layers=None``.

    Args:
      params: an :class:`SDFStyle`.
    Returns:
      tuple of layer names, in :data:`LAYERS` order.
    Raises:
      TypeError: ``params`` not an :class:`SDFStyle`.
    """
    if not isinstance(params, SDFStyle):
        raise TypeError(f"style_layers: params must be an SDFStyle, got {type(params).__name__}")
    on = {
        "glow": not _is_zero(params.glow_color[3]) and not _is_zero(params.glow_width),
        "shadow": not _is_zero(params.shadow_color[3]),
    }
    return tuple(k for k in LAYERS if on[k])


def effect_reach(params: SDFStyle = SDFStyle(), layers: tuple[str, ...] | None = None) -> Any:
    """How far from the edge, in the style's distance units, the effects of ``params``
    read the distance field: ``max(outline_inner - dilate, dilate + outline_outer +
    max(glow_width if a glow is drawn, shadow_softness / 2 if a shadow is drawn)) +
    softness / 2``.

    A texture encoded with ``spread`` represents distances up to ``spread`` texels only;
    beyond, the field saturates and the effect is clipped (:func:`render` checks this).

    Args:
      params: an :class:`SDFStyle`.
      layers: the optional layers drawn, as :func:`render`'s ``layers`` (None: those whose
        alpha is not 0).
    Returns:
      scalar (a numpy value when the fields are concrete, else a JAX array).
    Raises:
      TypeError: ``params`` not an :class:`SDFStyle`.
      ValueError: ``layers`` not a tuple of names from :data:`LAYERS`.
    """
    if not isinstance(params, SDFStyle):
        raise TypeError(f"effect_reach: params must be an SDFStyle, got {type(params).__name__}")
    drawn = LAYERS if layers is None else _args.check_layers("effect_reach", layers)
    names = (
        "shadow_color",
        "shadow_softness",
        "glow_color",
        "glow_width",
        "dilate",
        "outline_outer",
        "outline_inner",
        "softness",
    )
    vals = [_numerics.concrete(getattr(params, k)) for k in names]
    xp = np if all(v is not None for v in vals) else jnp  # numpy: decided at trace time
    f = dict(zip(names, vals, strict=False)) if xp is np else {k: jnp.asarray(getattr(params, k)) for k in names}
    shadow = xp.where(f["shadow_color"][3] > 0, 0.5 * f["shadow_softness"], 0.0) if "shadow" in drawn else 0.0
    glow = xp.where(f["glow_color"][3] > 0, f["glow_width"], 0.0) if "glow" in drawn else 0.0
    outer = f["dilate"] + f["outline_outer"] + xp.maximum(glow, shadow)
    inner = f["outline_inner"] - f["dilate"]
    return xp.maximum(xp.maximum(inner, outer), 0.0) + 0.5 * f["softness"]


def _ramp(d: jax.Array, width: jax.Array) -> jax.Array:
    """Coverage of an edge at signed distance ``d`` by a ramp of ``width`` (0: a step)."""
    ok = width > 0
    safe = jnp.where(ok, width, jnp.ones_like(width))
    return jnp.where(ok, _numerics.clamp(d / safe + 0.5, 0.0, 1.0), (d >= 0).astype(d.dtype))


def _smoothstep(e0: jax.Array, e1: jax.Array, x: jax.Array) -> jax.Array:
    span = e1 - e0
    ok = span > 0
    t = _numerics.clamp((x - e0) / jnp.where(ok, span, jnp.ones_like(span)), 0.0, 1.0)
    return jnp.where(ok, t * t * (3 - 2 * t), (x >= e1).astype(x.dtype))


def _clipped_pair(v: jax.Array, bound: float) -> jax.Array:
    """``(..., 2)`` ``v`` clipped to ``[-bound, bound]``, each component a plane of its own
    (see :func:`_render_core`)."""
    return jnp.stack([_numerics.clamp(v[..., i], -bound, bound) for i in (0, 1)], axis=-1)


def _lead(v: jax.Array, ndim: int) -> jax.Array:
    """``v`` with leading unit axes up to ``ndim`` (explicit broadcasting)."""
    return v.reshape((1,) * (ndim - v.ndim) + v.shape)


def over(top: jax.Array, bottom: jax.Array) -> jax.Array:
    """Porter-Duff "over" of premultiplied colours: ``top + (1 - top_alpha) bottom``.

    Used to composite :func:`render` and :func:`decal` output onto a frame.

    Args:
      top: (..., 4) premultiplied RGBA.
      bottom: (..., 4) premultiplied RGBA or (..., 3) opaque RGB, its leading shape equal
        to (or broadcastable with) ``top``'s.
    Returns:
      (..., C) with ``bottom``'s C, the inputs' promoted dtype (half precision computed in
      float32).
    Raises:
      TypeError: non-float inputs.
      ValueError: ``top`` not (..., 4), ``bottom`` not (..., 3|4), leading shapes that do
        not broadcast.
    """
    fn = "over"
    top = _args.as_float_array(fn, "top", top)
    bottom = _args.as_float_array(fn, "bottom", bottom)
    _checks.check_trailing(fn, "top", top, 4)
    if bottom.ndim == 0 or bottom.shape[-1] not in (3, 4):
        raise ValueError(f"{fn}: bottom must be (..., 3) RGB or (..., 4) RGBA, got shape {bottom.shape}")
    try:
        np.broadcast_shapes(top.shape[:-1], bottom.shape[:-1])
    except ValueError:
        raise ValueError(
            f"{fn}: top (..., 4) and bottom (..., C) must have the same (or broadcastable) leading shape, "
            f"got {top.shape} and {bottom.shape}"
        ) from None
    dt = jnp.result_type(top, bottom)
    ct = _numerics.compute_dtype(dt)
    t, b = top.astype(ct), bottom.astype(ct)
    return (t[..., : b.shape[-1]] + (1 - t[..., 3:4]) * b).astype(dt)


def _texel_scale(duv_dx: jax.Array, duv_dy: jax.Array, tex_hw: tuple[int, int]) -> jax.Array:
    """Texels per screen pixel ``max(|J e_x|, |J e_y|)`` (the mip-LOD footprint)."""
    # planes, not a size-2 axis: XLA:CPU hands a reduction over a trailing axis of 2 to a
    # library call that cost half the decal (docs/performance.md#the-whole-frame)
    su, sv = jnp.asarray(tex_hw[1], duv_dx.dtype), jnp.asarray(tex_hw[0], duv_dx.dtype)
    a = (duv_dx[..., 0] * su) ** 2 + (duv_dx[..., 1] * sv) ** 2
    b = (duv_dy[..., 0] * su) ** 2 + (duv_dy[..., 1] * sv) ** 2
    r2 = jnp.maximum(a, b)
    ok = r2 > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, r2, jnp.ones_like(r2))), jnp.zeros_like(r2))


def render(
    texture: jax.Array,
    uv: jax.Array,
    duv_dx: jax.Array | None = None,
    duv_dy: jax.Array | None = None,
    params: SDFStyle = SDFStyle(),
    *,
    spread: Any,
    combine: str | None = None,
    units: str = "texels",
    pixels_per_texel: Any = None,
    wrap: str = "clamp",
    check_spread: bool = True,
    layers: tuple[str, ...] | None = None,
) -> jax.Array:
    """Alpha-tested magnification of an SDF texture with anti-aliasing and effects
    (Green 2007; docs/references.md#signed-distance-fields). Returns premultiplied RGBA (..., 4).

    The texture is fetched bilinearly (linear data) with :func:`jaxfx.texture.sample`;
    channels are combined (``combine``: median for MSDF, min/max) and decoded to the
    signed distance ``d`` in texels. Without screen-space information the result is the
    plain alpha test ``d >= 0`` (a > 0.5). Anti-aliasing needs one of:

    * ``duv_dx``, ``duv_dy`` (..., 2): uv change per screen pixel (exact ones from
      :func:`jaxfx.texture.uv_derivatives`, i.e. ``jax.jvp`` of the uv mapping). The
      screen-space gradient of ``d`` is then exact, ``jax.jvp`` of the fetch along them,
      and alpha is a ramp of ``aa_width`` pixels over ``d / |grad d|`` (the pixel
      distance to the edge; GPU shaders approximate ``|grad d|`` with ``fwidth``).
    * ``pixels_per_texel`` (scalar or (...)): a given magnification; ``d`` in pixels is
      ``d * pixels_per_texel``.

    Effects (:class:`SDFStyle`): soft edges, an outline band, an outer glow and a drop
    shadow (a second lookup at ``uv - shadow_offset``), composited shadow < glow <
    outline < fill with "over". Widths are in texels, or in screen pixels with
    ``units="pixels"`` (converted per pixel with the texel footprint, which needs
    ``duv_dx``/``duv_dy`` or ``pixels_per_texel``).

    Spread: an effect reaching further than ``spread`` texels from the edge would read a
    saturated field. With ``check_spread`` (default) that is reported, not silently
    clipped: a ``ValueError`` at trace time when the widths (and, for pixel units, the
    screen scale) are concrete, else an ``equinox.error_if`` runtime error under ``jit``;
    only pixels whose uv lies inside the texture count. :func:`effect_reach` gives the
    reach of a style.

    Layers: the fill and the outline are always computed; the glow and the shadow (the
    second lookup) only where drawn. By default (``layers=None``) that is decided from the
    style (:func:`style_layers`): a layer whose alpha is concretely 0 is left out of the
    program, but a traced style (an argument of your ``jit``) computes both. Pass
    ``layers`` to fix them: a tuple of names from :data:`LAYERS`, exactly those computed (a
    layer left out draws nothing and gets no gradient, whatever its fields).

    Args:
      texture: (h, w) or (h, w, C) SDF texture in [0, 1] (:func:`encode`, ...).
      uv: (..., 2) texture coordinates of each output pixel.
      duv_dx, duv_dy: optional (..., 2) screen-space uv derivatives.
      params: :class:`SDFStyle`.
      spread: the spread the texture was encoded with (texels, > 0).
      combine: channel combination (see :func:`decode`); default: none for one channel,
        ``"median"`` for three.
      units: ``"texels"`` or ``"pixels"`` for the style's widths.
      pixels_per_texel: screen magnification when no derivatives are given.
      wrap: texture wrap mode (``"border"`` for decals: outside is far outside).
      check_spread: report effects wider than the spread (see above).
      layers: the optional layers to compute (see above); None: :func:`style_layers`.
    Returns:
      (..., 4) premultiplied RGBA, the texture's dtype (half precision computed in
      float32); differentiable in the texture, uv, the derivatives and the style.
    Raises:
      TypeError: non-float texture, uv or derivatives, uv of another dtype than the
        texture, ``params`` not an :class:`SDFStyle`.
      ValueError: shapes other than the above, an unknown ``units``, ``wrap`` or
        ``combine`` (or one the channels do not allow), ``spread`` or
        ``pixels_per_texel`` not finite and > 0, conflicting screen-scale arguments, and
        effects reaching beyond the spread (see above), ``layers`` not a tuple of names
        from :data:`LAYERS`.
    """
    fn = "render"
    texture = _checks.check_image(fn, _args.as_float_array(fn, "texture", texture), "texture")
    uv = _checks.check_uv(fn, _args.as_float_array(fn, "uv", uv))
    out_dt = texture.dtype
    if uv.dtype != out_dt:
        raise TypeError(f"{fn}: uv must have the texture's dtype {out_dt}, got {uv.dtype}")
    dt = _numerics.compute_dtype(out_dt)
    if not isinstance(params, SDFStyle):
        raise TypeError(f"{fn}: params must be an SDFStyle, got {type(params).__name__}")
    _checks.check_choice(fn, "units", units, ("texels", "pixels"))
    _checks.check_choice(fn, "wrap", wrap, _texture.WRAPS)
    _args.check_spread(fn, spread)
    channels = 1 if texture.ndim == 2 else texture.shape[2]
    if combine is None:
        if channels == 3:
            combine = "median"
        elif channels != 1:
            raise ValueError(
                f"{fn}: combine must be given for a texture with {channels} channels ('median', 'min' or 'max')"
            )
    else:
        _checks.check_choice(fn, "combine", combine, ("median", "min", "max"))
        if channels == 1 or (combine == "median" and channels != 3):
            need = "3 channels" if combine == "median" else "more than one channel"
            raise ValueError(f"{fn}: combine={combine!r} needs a texture with {need}, got shape {texture.shape}")
    tex = (texture[..., 0] if (texture.ndim == 3 and channels == 1) else texture).astype(dt)
    uv = uv.astype(dt)
    if (duv_dx is None) != (duv_dy is None):
        raise ValueError(f"{fn}: give both duv_dx and duv_dy or neither")
    have_derivs = duv_dx is not None
    if have_derivs:
        for name, dv in (("duv_dx", duv_dx), ("duv_dy", duv_dy)):
            _checks.check_shape(fn, name, _args.as_float_array(fn, name, dv), uv.shape)
        duv_dx, duv_dy = jnp.asarray(duv_dx, dt), jnp.asarray(duv_dy, dt)
    if have_derivs and pixels_per_texel is not None:
        raise ValueError(f"{fn}: give duv_dx/duv_dy or pixels_per_texel, not both")
    if units == "pixels" and not have_derivs and pixels_per_texel is None:
        raise ValueError(f"{fn}: units='pixels' needs duv_dx/duv_dy or pixels_per_texel")
    if pixels_per_texel is not None:
        _args.check_finite(fn, "pixels_per_texel", pixels_per_texel, positive=True)
        want = tuple(uv.shape[:-1])
        try:
            fits = np.broadcast_shapes(np.shape(pixels_per_texel), want) == want
        except ValueError:
            fits = False
        if not fits:
            raise ValueError(
                f"{fn}: pixels_per_texel must be a scalar or broadcast to uv's pixels {want}, "
                f"got shape {np.shape(pixels_per_texel)}"
            )
    layers = style_layers(params) if layers is None else _args.check_layers(fn, layers)
    # the spread check, decided at trace time where the numbers are known
    runtime_check = False
    if check_spread:
        reach, s = _numerics.concrete(effect_reach(params, layers)), _numerics.concrete(spread)
        scale = (
            1.0
            if units == "texels"
            else (
                None
                if have_derivs
                else _numerics.concrete(1 / np.asarray(pixels_per_texel, np.float64))
                if _numerics.concrete(pixels_per_texel) is not None
                else None
            )
        )
        if reach is not None and float(reach) == 0:
            pass
        elif reach is not None and s is not None and scale is not None:
            r = np.asarray(reach * scale)
            if np.any(r > s * (1 + 1e-6)):
                valid = _numerics.concrete(jnp.all((uv >= 0) & (uv <= 1), axis=-1), bool)
                if valid is None:
                    runtime_check = True
                elif np.any(valid & (r > s * (1 + 1e-6))):
                    raise ValueError(
                        f"{fn}: the effects of params reach up to {float(np.max(r)):.4g} texels from the edge, "
                        f"beyond the encoded spread {float(s):.4g}; encode with a larger spread or narrow "
                        "the outline/glow/shadow/softness"
                    )
        else:
            runtime_check = True
    arrays = {k: jnp.asarray(getattr(params, k), dt) for k in _STYLE_FIELDS}
    ppt = None if pixels_per_texel is None else jnp.asarray(pixels_per_texel, dt)
    out = _render_core(
        tex,
        uv,
        duv_dx,
        duv_dy,
        ppt,
        arrays,
        jnp.asarray(spread, dt),
        combine=combine,
        units=units,
        wrap=wrap,
        layers=layers,
        runtime_check=runtime_check,
    )
    return out.astype(out_dt)


@functools.partial(jax.jit, static_argnames=("combine", "units", "wrap", "layers", "runtime_check"))
def _render_core(tex, uv, duv_dx, duv_dy, ppt, p, spread, *, combine, units, wrap, layers, runtime_check):
    """The arithmetic of :func:`render` (jitted: one compile per shape, also for eager
    callers; inlined into an enclosing jit)."""
    dt = tex.dtype

    def distance(uv):
        v = _texture.sample(tex, uv, filter="linear", wrap=wrap, border=0.0)
        return _encode.decode(v, spread=spread, combine=combine)

    if duv_dx is not None:
        # uv derivatives beyond 1e14 a pixel (footprints of 1e14 texture repeats) leave every
        # ramp within 1e-9 of 0.5; clipped there, no square or tangent overflows (1e37 had NaN
        # gradients, and alpha 0.25 with a 1024^2 texture; 1e14 squared times a 16k texture's
        # size squared is 3e36). Clipped per component and stacked again: one clip of the
        # (..., 2) array made the 1080p decal 1.6x slower, this form reads even
        duv_dx, duv_dy = (_clipped_pair(v, _DUV_MAX) for v in (duv_dx, duv_dy))
        # one fetch, two exact directional derivatives: jax.linearize shares the primal
        # (measured faster than two jax.jvp calls and than a vmap over the tangents)
        d, along = jax.linearize(distance, uv)
        dd_dx, dd_dy = along(duv_dx), along(duv_dy)
        rho = _texel_scale(duv_dx, duv_dy, tex.shape[:2])  # texels per pixel
        # |grad d| in texels per pixel; it vanishes on ridges of the field (the middle of
        # a stroke) and where it saturates: a floor of 1e-3 min(rho, 1) keeps it smooth (no
        # switch to another width, so alpha stays continuous in the texture) and non-zero.
        # At most 1e-3 texels: where every tap reads the border (a decal's far field, slope
        # 0) the ramp stays inside the spread however large the footprint; 1e-3 rho had made
        # it thousands of texels wide at a plane's horizon, a smear of alpha ~0.5 there
        g2 = dd_dx * dd_dx + dd_dy * dd_dy + (1e-3 * jnp.minimum(rho, 1.0)) ** 2
        ok = g2 > 0
        aa = p["aa_width"] * jnp.where(ok, jnp.sqrt(jnp.where(ok, g2, jnp.ones_like(g2))), jnp.zeros_like(g2))
    else:
        d = distance(uv)
        if ppt is not None:
            rho = 1 / ppt
            aa = p["aa_width"] * rho
        else:
            rho = None
            aa = jnp.zeros((), dt)
    to_tex = rho if units == "pixels" else jnp.ones((), dt)
    d_shadow = distance(uv - _lead(p["shadow_offset"], uv.ndim)) if "shadow" in layers else None

    def compose(d, aa, to_tex, d_shadow):
        w = {k: p[k] * to_tex for k in _WIDTHS}
        de = d + w["dilate"]
        width = aa + w["softness"]
        outer = _ramp(de + w["outline_outer"], width)
        inner = _ramp(de - w["outline_inner"], width)
        # fill and outline share the coverage `outer`; the fill's share of it is inner /
        # outer (1 without an outline band: the outline colour never shows at a plain
        # edge). Layers stay separate (...) planes (docs/performance.md#planes-not-channels) until the output.
        has = outer > 0
        share = jnp.where(has, inner / jnp.where(has, outer, jnp.ones_like(outer)), jnp.zeros_like(outer))
        fc, oc = p["color"], p["outline_color"]
        alpha = (oc[3] + share * (fc[3] - oc[3])) * outer
        # premultiplied RGBA = sum of coverage planes times RGBA rows: the fill and outline
        # rgb (oc + share (fc - oc)) alpha, then each layer below ("over": top + (1 - top
        # alpha) bottom) its colour times its visible alpha
        one, zero = jnp.ones((), dt), jnp.zeros((), dt)
        row = lambda rgb, a: jnp.stack([rgb[0], rgb[1], rgb[2], a])  # noqa: E731  (an RGBA row)
        planes = [alpha, share * alpha]
        rows = [row(oc, one), row(fc - oc, zero)]
        below = []  # (colour, alpha plane), top to bottom
        if "glow" in layers:
            glow = p["glow_color"][3] * _smoothstep(-(w["outline_outer"] + w["glow_width"]), -w["outline_outer"], de)
            # a width of 0 is no glow, as style_layers leaves it out when the width is known (the
            # smoothstep's limit, a step at the edge, had shown under the fill's ramp when traced)
            glow = jnp.where(w["glow_width"] > 0, glow, jnp.zeros((), dt))
            below.append((p["glow_color"], glow))
        if "shadow" in layers:
            ds = d_shadow + w["dilate"] + w["outline_outer"]
            shadow = p["shadow_color"][3] * _ramp(ds, width + w["shadow_softness"])
            below.append((p["shadow_color"], shadow))
        total = alpha
        for col, la in below:
            seen = (1 - total) * la
            planes.append(seen)
            rows.append(row(col, one))
            total = total + seen
        # the planes written once, stacked in one buffer, then one loop over the (..., 4)
        # output, which had computed every ramp and division once per channel (the 1080p
        # decal 1.06-1.14x; the planes in buffers apart 0.97-1.00x,
        # docs/performance.md#culled-tiles)
        planes = _numerics.materialize(jnp.stack(planes))
        out = planes[0][..., None] * _lead(rows[0], planes.ndim)
        for q, r in zip(planes[1:], rows[1:], strict=True):
            out = out + q[..., None] * _lead(r, planes.ndim)
        return out

    # the fetched planes get buffers of their own: otherwise XLA:CPU fuses the gathers
    # into each of the 4 interleaved output channels (measured 10x slower at 1080p)
    out = own_buffer(compose, d, aa, to_tex, d_shadow)
    if runtime_check:
        style = SDFStyle(**{k: p[k] for k in _STYLE_FIELDS})
        reach = jnp.asarray(effect_reach(style, layers), dt) * to_tex
        valid = (uv[..., 0] >= 0) & (uv[..., 0] <= 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= 1)  # planes
        bad = jnp.any((reach > spread * (1 + 1e-6)) & valid)
        out = eqx.error_if(
            out,
            bad,
            "render: the effects of params reach beyond the encoded spread; encode with a larger spread "
            "or narrow the outline/glow/shadow/softness",
        )
    return out
