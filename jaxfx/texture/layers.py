"""Several mipmapped textures sampled in one pass, each pixel from its own texture: the
pipeline's texture pass (docs/performance.md#the-whole-frame), for any frame whose pixels each
name their texture (a material or primitive index).

A frame's textured primitives each carry a texture (a mip pyramid), a uv scale, a
magnification filter and a wrap mode. Sampling each texture over the whole frame and keeping
its primitive's pixels costs one full pass per texture, and a minified and a magnified sample
per pixel of each. :func:`sample_layers` instead puts every level of every texture, padded
with its own wrap-mode ring, into one atlas and gives each pixel the few 2 x 2 block gathers
its own texture needs: trilinear (2 blocks) where minified, the magnification filter where
magnified (linear and nearest: the trilinear path's own first block at level 0; the
B-spline: 4 blocks, computed only on the 32-pixel tiles that have such pixels). The taps,
weights and their sums are those of :func:`jaxfx.texture.sample_mip` and
:func:`jaxfx.texture.sample`, so the result is theirs to rounding (the level of detail is
taken from the unscaled uv differences times the scale, not from the differences of scaled
uv).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks, _numerics
from jaxfx.texture import _taps
from jaxfx.texture.addressing import WRAPS
from jaxfx.texture.mip import uv_derivatives_quad

__all__ = ["LAYER_FILTERS", "sample_layers"]

LAYER_FILTERS = ("nearest", "linear", "bspline")
"""The magnification filters :func:`sample_layers` takes (minification is always trilinear)."""
_WRAP_CODE = {"repeat": 0, "mirror": 1, "clamp": 2, "border": 3}


class _Multi(_taps.Padded):
    """:class:`~jaxfx.texture._taps.Padded` over an atlas of several textures: sizes, first
    rows and the wrap mode are per-pixel arrays (``wraps``: the static set of modes present)."""

    def __init__(self, atlas, h, w, row0, code, wraps, pow2):
        super().__init__(atlas, h, w, row0, wraps[0], 0.0, pow2)
        self.traced = True
        self.code, self.wraps = code, wraps

    def _start(self, i, n):
        if len(self.wraps) == 1:
            return super()._start(i, n)
        start, flip = None, None
        for wrap in self.wraps:
            self.wrap = wrap
            s, f = super()._start(i, n)
            here = self.code == _WRAP_CODE[wrap]
            start = s if start is None else jnp.where(here, s, start)
            if f is not None:
                f = f & here
                flip = f if flip is None else flip | f
        return start, flip


def _scaled(s, n, code, wraps, dtype, pow2):
    """:func:`~jaxfx.texture._taps._scaled` with a per-pixel wrap mode: ``s n`` reduced
    modulo the period of ``repeat``/``mirror`` pixels, clipped to +-2^22 texels."""
    finite = jnp.isfinite(s)
    s = jnp.where(finite, s, 0.0).astype(dtype)
    x = s * n.astype(dtype)
    periodic = [w for w in wraps if w in ("repeat", "mirror")]
    if periodic:
        whole = jnp.abs(s) >= float(2 ** (jnp.finfo(dtype).nmant + 1))
        period = n if periodic == ["repeat"] else jnp.where(code == _WRAP_CODE["mirror"], 2 * n, n)
        p = period.astype(dtype)
        r = jnp.where(whole, 0.0, x)
        r = r - p * jnp.trunc(r / p) if pow2 else jnp.fmod(r, p)
        if len(periodic) < len(wraps):  # clamp / border pixels keep s n
            on = code == _WRAP_CODE[periodic[0]]
            if len(periodic) == 2:
                on = on | (code == _WRAP_CODE[periodic[1]])
            r = jnp.where(on, r, x)
        x = r
    return _numerics.clamp(x, -_taps.COORD_LIMIT, _taps.COORD_LIMIT), finite


def sample_layers(
    pyramids: Sequence[Sequence[jax.Array]],
    scales: Sequence[Any],
    filters: Sequence[str],
    wraps: Sequence[str],
    layer: jax.Array,
    uv: jax.Array,
    *,
    dtype: Any = None,
) -> jax.Array:
    """Each pixel's own texture, sampled as :func:`~jaxfx.texture.sample_mip` (trilinear) where
    it is minified and as :func:`~jaxfx.texture.sample` with its texture's filter where it is
    magnified, every texture in one pass (module docstring).

    The level of detail is the one :func:`~jaxfx.texture.lod_from_derivatives` gives for the
    quad differences (:func:`~jaxfx.texture.uv_derivatives_quad`) of ``uv`` times the pixel's
    texture's scale; a quad that straddles two textures' pixels gives each pixel its own
    texture's scale and size. The result is the per-texture ``sample_mip`` / ``sample`` pair's
    to rounding.

    Args:
      pyramids: K mip pyramids, each a sequence of levels ``(h, w, C)`` (as
        :func:`~jaxfx.texture.mip_pyramid` returns), all with the same C; float.
      scales: K uv scales, each ``(2,)`` (the texture is sampled at ``uv * scale``).
      filters: K magnification filters, each one of :data:`LAYER_FILTERS`.
      wraps: K wrap modes, each one of :data:`~jaxfx.texture.WRAPS` (``border`` reads 0).
      layer: ``(H, W)`` integer: each pixel's texture index in ``0 .. K - 1``; other values
        read texture ``0`` or ``K - 1`` (clipped): mask such pixels yourself.
      uv: ``(H, W, 2)`` float surface uv.
      dtype: the dtype to compute and return in; default the textures' (half precision
        computed in float32 and rounded once).

    Returns:
      ``(H, W, C)`` in ``dtype``; 0 where ``uv`` is not finite.

    Raises:
      TypeError: pyramids that are not sequences of float arrays, a non-integer ``layer``, a
        non-float ``uv``, a bad ``dtype``.
      ValueError: sequences of different lengths, levels that are not ``(h, w, C)`` with one
        C, a scale that is not ``(2,)``, an unknown filter or wrap mode, ``uv`` not
        ``layer.shape + (2,)``, a frame under 2 x 2 pixels (its quads give the level of detail).
    """
    fn = "sample_layers"
    if not isinstance(pyramids, (list, tuple)) or not pyramids:
        raise TypeError(f"{fn}: pyramids must be a non-empty list of mip pyramids, got {type(pyramids).__name__}")
    k = len(pyramids)
    for name, seq in (("scales", scales), ("filters", filters), ("wraps", wraps)):
        if not isinstance(seq, (list, tuple)) or len(seq) != k:
            got = len(seq) if isinstance(seq, (list, tuple)) else type(seq).__name__
            raise ValueError(f"{fn}: {name} must be a list of one entry per pyramid ({k}), got {got}")
    levels, channels = [], None
    for i, p in enumerate(pyramids):
        if not isinstance(p, (list, tuple)) or not p:
            raise TypeError(f"{fn}: pyramids[{i}] must be a non-empty sequence of levels, got {type(p).__name__}")
        lv = []
        for j, t in enumerate(p):
            t = _checks.as_array(fn, f"pyramids[{i}][{j}]", t)
            _checks.check_floating(fn, f"pyramids[{i}][{j}]", t)
            _checks.check_ndim(fn, f"pyramids[{i}][{j}]", t, (3,), what="(h, w, C)")
            channels = t.shape[2] if channels is None else channels
            if t.shape[2] != channels or 0 in t.shape:
                raise ValueError(f"{fn}: every level must be (h, w, {channels}) with h, w > 0, got pyramids[{i}][{j}] "
                                 f"of shape {t.shape}")  # fmt: skip
            lv.append(jnp.asarray(t))
        levels.append(tuple(lv))
    scale_arrays = []
    for i, s in enumerate(scales):
        s = _checks.as_array(fn, f"scales[{i}]", s)
        _checks.check_shape(fn, f"scales[{i}]", s, (2,))
        scale_arrays.append(jnp.asarray(s))
    for i, f in enumerate(filters):
        _checks.check_choice(fn, f"filters[{i}]", f, LAYER_FILTERS)
    for i, w in enumerate(wraps):
        _checks.check_choice(fn, f"wraps[{i}]", w, WRAPS)
    layer = _checks.as_array(fn, "layer", layer)
    if not jnp.issubdtype(layer.dtype, jnp.integer):
        raise TypeError(f"{fn}: layer must be an integer array, got {layer.dtype}")
    _checks.check_ndim(fn, "layer", layer, (2,), what="(H, W)")
    uv = _checks.check_uv(fn, uv)
    want = tuple(layer.shape) + (2,)
    _checks.check_shape(fn, "uv", uv, want, what=f"layer.shape + (2,) = {want}")
    if min(layer.shape) < 2:  # the level of detail comes from 2 x 2 quads
        raise ValueError(f"{fn}: layer and uv must be at least 2 x 2 pixels (the level of detail's quads), got {want}")
    out_dt = jnp.result_type(*[p[0] for p in levels]) if dtype is None else _numerics.output_dtype(fn, dtype)
    dt = _numerics.compute_dtype(out_dt)
    out = _sample_layers(
        levels, scale_arrays, tuple(filters), tuple(wraps), jnp.asarray(layer).astype(jnp.int32), uv, dtype=dt
    )
    return out.astype(out_dt)


def _sample_layers(pyramids, scales, filters, wraps, layer, uv, *, dtype):
    """:func:`sample_layers` on checked inputs, in the compute dtype ``dtype``."""
    K = len(pyramids)
    k = jnp.clip(layer, 0, K - 1)
    present = tuple(dict.fromkeys(wraps))
    levels_n = np.array([len(p) for p in pyramids], np.int32)
    blocks, row0, hs, ws, r = [], [], [], [], 0
    width = max(int(t.shape[1]) for p in pyramids for t in p) + 2 * _taps.RING
    for p, wrap in zip(pyramids, wraps, strict=True):
        lmax = int(levels_n.max())
        for l in range(lmax):
            t = p[min(l, len(p) - 1)].astype(dtype)
            if l < len(p):
                q = _taps.padded_level(t, wrap, jnp.zeros((), dtype))
                fill = [(0, 0), (0, width - q.shape[1])] + [(0, 0)] * (q.ndim - 2)
                blocks.append(jnp.pad(q, fill))
                row0.append(r)
                r += q.shape[0]
            else:  # beyond this texture's chain: never read (lambda is clipped to its levels)
                row0.append(row0[-1])
            hs.append(t.shape[0])
            ws.append(t.shape[1])
    atlas = _numerics.materialize(jnp.concatenate(blocks, axis=0))
    lmax = int(levels_n.max())
    sizes = np.array([hs, ws], np.int32)
    pow2 = bool(np.all((sizes & (sizes - 1)) == 0))

    # textures of one shape (the common case: a material set of one size) have the same level
    # sizes whatever the texture, and first rows a texture's height of padded levels apart:
    # tables over the level alone (9 entries, not 27) and one multiply-add for the row
    # (the pipeline's texture pass 1.09x, 0.76-1.22x in a slow phase; the same values)
    same = len({tuple(int(t.shape[0]) for t in p) + tuple(int(t.shape[1]) for t in p) for p in pyramids}) == 1
    per = (row0[lmax] - row0[0]) if same and K > 1 else 0

    # and where those sizes halve from a power of two (a full mip chain of a 2^n texture), a
    # level's size and first row are shifts of level 0's, not chains of selects over the table
    # (checked against the table, level by level, while tracing)
    halving = None
    if same:
        lv = np.arange(lmax)
        h0, w0 = hs[0], ws[0]
        h_of, w_of = np.maximum(h0 >> lv, 1), np.maximum(w0 >> lv, 1)
        r_of = 2 * h0 - ((2 * h0) >> lv) + 2 * _taps.RING * lv
        if (h_of == hs[:lmax]).all() and (w_of == ws[:lmax]).all() and (r_of == np.asarray(row0[:lmax])).all():
            halving = (h0, w0)

    def level(l, k):  # per-pixel (h, w, row0) of level l of the pixel's texture k
        if halving is not None:
            l = jnp.broadcast_to(jnp.asarray(l, jnp.int32), k.shape)
            h0, w0 = (jnp.int32(n) for n in halving)
            h = jnp.maximum(jnp.right_shift(h0, l), 1)
            w = jnp.maximum(jnp.right_shift(w0, l), 1)
            r0 = 2 * h0 - jnp.right_shift(2 * h0, l) + jnp.int32(2 * _taps.RING) * l
            return h, w, r0 + k * per
        if same:
            l = jnp.broadcast_to(jnp.asarray(l, jnp.int32), k.shape)
            return _lookup(hs[:lmax], l), _lookup(ws[:lmax], l), _lookup(row0[:lmax], l) + k * per
        i = k * lmax + l
        return _lookup(hs, i), _lookup(ws, i), _lookup(row0, i)

    # each pixel's scale as two planes of selects over the K textures, not a gather of a
    # stacked (K, 2) table into an (H, W, 2) array (the same values)
    sc = [jnp.asarray(s, dtype).reshape(2) for s in scales]

    def scale_plane(c):
        out = jnp.broadcast_to(sc[0][c], k.shape)
        for i in range(1, K):
            out = jnp.where(k == i, sc[i][c], out)
        return out

    su, sv = scale_plane(0), scale_plane(1)
    uvd = uv.astype(dtype)
    # level of detail: quad differences of uv times the pixel's scale (a quad may straddle
    # two primitives; each pixel takes its own texture's scale, as the per-texture pass does)
    # the quad differences in buffers of their own: fused with the per-pixel scale and sizes,
    # XLA:CPU emitted the level of detail as a 6-7x slower loop (its quad broadcast and the
    # per-pixel planes in one fusion); apart, the two fusions take 2 ms at 960x540
    ddx, ddy = _numerics.materialize(uv_derivatives_quad(uv.astype(dtype)))
    h0, w0, _ = level(0, k)
    lod = _taps.lod_planes(
        ddx[..., 0] * su,
        ddx[..., 1] * sv,
        ddy[..., 0] * su,
        ddy[..., 1] * sv,
        w0.astype(dtype),
        h0.astype(dtype),
    )
    u, v, lod = _numerics.materialize((uvd[..., 0] * su, uvd[..., 1] * sv, lod))
    one = jnp.asarray(1.0, dtype)

    def coords(l, shift, u, v, k):
        h, w, r0 = level(l, k)
        code = _lookup([_WRAP_CODE[w] for w in wraps], k)
        pl = _Multi(atlas, h, w, r0, code, present, pow2)
        x, fx = _scaled(u, pl.w, code, present, dtype, pow2)
        y, fy = _scaled(v, pl.h, code, present, dtype, pow2)
        # the scaled coordinates in buffers of their own: fused into the (H, W, C) output, the
        # per-pixel size lookups and the wrap of each level ran again for every channel
        # (texture pass 1.11x, 1.04-1.42x, faster apart)
        x, y = _numerics.materialize((x - shift, y - shift))
        return pl, x, y, fx & fy

    def bilinear(pl, x, y, snap=None):  # snap: pixels whose fractions are 0 (nearest)
        ix, ax = _taps.floor_frac(x)
        iy, ay = _taps.floor_frac(y)
        if snap is not None:
            ax, ay = jnp.where(snap, 0.0, ax), jnp.where(snap, 0.0, ay)
        return pl.block(iy, ix, (one - ax) * (one - ay), ax * (one - ay), (one - ax) * ay, ax * ay)

    magnified = ~(lod > 0)
    fcode = _lookup([LAYER_FILTERS.index(f) for f in filters], k)
    # nearest where magnified is the trilinear path's own first block: level 0 (lambda is 0
    # there, and so the weight of the second level), the coordinates unshifted, fractions 0:
    # texel floor(s n) bit for bit, two selects a pixel instead of a pass of its own over the
    # pixels that need it (docs/performance.md#the-whole-frame)
    snap = magnified & (fcode == LAYER_FILTERS.index("nearest")) if "nearest" in filters else None

    # minified: trilinear between the pixel's levels floor(lambda) and the next
    n_k = _lookup(levels_n, k).astype(dtype)
    lam = jnp.clip(jnp.where(jnp.isnan(lod), 0.0, lod), 0.0, n_k - 1)
    l0 = jnp.floor(lam)
    t = (lam - l0)[..., None]
    l0i = l0.astype(jnp.int32)
    l1i = jnp.minimum(l0i + 1, n_k.astype(jnp.int32) - 1)
    pl, x, y, finite = coords(l0i, 0.5 if snap is None else jnp.where(snap, 0.0, 0.5), u, v, k)
    a = bilinear(pl, x, y, snap)
    pl1, x1, y1, _ = coords(l1i, 0.5, u, v, k)
    b = bilinear(pl1, x1, y1)
    out = a + t * (b - a)

    def bspline(u, v, k):  # 4 bilinear blocks (GPU Gems 2, ch. 20)
        pl0, x0, y0, _ = coords(jnp.zeros_like(k), 0.0, u, v, k)

        def axis(c):
            i = jnp.floor(c)
            w0_, w1_, w2_, w3_ = _taps.bspline_weights(c - i)
            g0, g1 = w0_ + w1_, w2_ + w3_
            return (g0, i - 1.0 + w1_ / g0), (g1, i + 1.0 + w3_ / g1)

        acc = None
        for gy, cy in axis(y0 - 0.5):
            for gx, cx in axis(x0 - 0.5):
                term = bilinear(pl0, cx, cy) * (gx * gy)[..., None]
                acc = term if acc is None else acc + term
        return acc

    if "bspline" in filters:
        out = _where_needed(magnified & (fcode == LAYER_FILTERS.index("bspline")), bspline, (u, v, k), out)
    return jnp.where(finite[..., None], out, jnp.zeros((), dtype))


def _lookup(values, i: jax.Array) -> jax.Array:
    """``values[i]`` (int32, ``i`` in range) for a short static table: selects over its distinct
    values, not a gather. The layers' ~20 gathers from tables of up to 27 entries, fused into
    the per-pixel index chains, cost the texture pass 1.12-1.26x (docs/performance.md)."""
    values = np.asarray(values, np.int32).reshape(-1)
    if values.size > 64:
        return jnp.asarray(values)[i]
    out = jnp.full(i.shape, values[0], jnp.int32)
    for v in dict.fromkeys(values[1:].tolist()):
        if v == values[0]:
            continue
        hit = functools.reduce(jnp.logical_or, [i == j for j in np.flatnonzero(values == v)])
        out = jnp.where(hit, jnp.int32(v), out)
    return out


def _where_needed(need: jax.Array, fn, args: tuple, out: jax.Array, *, tile: int = 32) -> jax.Array:
    """``where(need, fn(*args), out)`` with ``fn`` run only on the ``tile`` x ``tile`` tiles of
    the frame that hold a pixel in ``need`` ``(H, W)`` (:func:`jaxfx._numerics.culled_tiles`,
    the decals' loop): each taken tile's inputs cut, ``fn`` run on them and the tile written
    back (XLA updates ``out`` in place); a skipped tile costs a loop step.
    ``fn`` is per pixel (each output pixel depends on its own input pixels only) and takes and
    returns ``(th, tw, ...)`` tiles of ``args`` (each ``(H, W)`` plus trailing axes); ``out``
    is ``(H, W, C)``. A filter that a few pixels of one primitive need then costs about those
    pixels' tiles, not the frame. Under ``vmap`` the tile predicate is one for the batch, so
    the ``cond`` stays a ``cond``.

    This replaced a compaction of the needed pixels (``jnp.nonzero`` with a static size, a
    gather, ``fn``, a scatter back), whose prefix sum over the frame alone cost more than
    the B-spline on the pixels it found (docs/performance.md#the-whole-frame)."""

    def draw(res, cut, put):
        # overlapping edge tiles: a pixel already drawn is drawn again to the same value
        return put(res, jnp.where(cut(need)[..., None], fn(*(cut(a) for a in args)), cut(res)))

    # one tile a step: the B-spline's block gathers read slower in larger loops (groups of 2,
    # 4, 8 tiles: the texture pass 0.93x, 0.95x, 0.89x)
    return _numerics.culled_tiles(draw, out, need, tile, group=1)
