"""The frame machinery shared by the SSAO estimators (private): input forms, radius units,
row tiles, fetches and the tangent frame.

Everything here works on separate ``(H, W)`` planes (x, y, z of positions and normals),
never on xyz-last arrays (docs/performance.md#planes-not-channels), and in *radius units*:
depths and positions are divided by the estimator's view-space radius before any sample is
taken, so every length parameter (bias, epsilon, falloff distances) is relative to the
radius and scaling the scene and the radius together changes nothing.

Projection conventions follow :mod:`jaxfx.camera`: the focal length in pixels is
``f = H / (2 tan(fov_y / 2))`` for both axes; view point ``(X, Y, Z)`` at depth ``d = -Z``
lands at continuous pixel coordinates ``(col, row) = (W/2 + f X/d, H/2 - f Y/d)`` (pixel
``(i, j)`` covers ``[j, j+1) x [i, i+1)``, its centre at ``(j + 0.5, i + 0.5)``).

Off-screen policy: sample pixel indices are *clamped* to the image (the border pixel is
fetched, a real point of the scene, so it can only under-occlude); nothing ever wraps.
Sky pixels are fetched as a point very far along their ray (``SKY_FACTOR`` times the
farthest surface), so they never occlude: depth tests see them behind every sample and
every falloff gives them weight 0.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.extend.core
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks, _numerics
from jaxfx.camera import Camera, normals_from_depth
from jaxfx.effects._fusion import own_buffer
from jaxfx.effects.ssao import _math, _noise
from jaxfx.gbuffer import GBuffer, unpack_normal_depth

SKY_FACTOR = 1e3

# Depth in radius units is clamped to [Z_MIN, Z_MAX] (docs/ssao.md#conventions, units). Beyond
# Z_MAX the radius is under 1e-12 of the depth: every sample lands on the receiving pixel or
# on a neighbour billions of radii away, so the clamped depth gives the same visibility, and
# squared distances (up to (SKY_FACTOR Z_MAX W/f)^2) stay finite in float32. Below Z_MIN the
# screen radius f/z would overflow float32.
Z_MIN = 1e-30
Z_MAX = 1e12

# Pixels per tile: the per-pixel planes of a tile stay in cache while its samples run.
# Measured at 960x540 (scripts/bench_ssao.py): whole frames were 1.3-2x slower, 4k-pixel
# tiles paid for the many more loop launches.
TILE_PIXELS = 16384


# ---------------------------------------------------------------------------------------
# options and params fields


def check_count(fn: str, name: str, value: Any, maximum: int) -> int:
    """``value`` as an int in ``[1, maximum]`` (a sample, step or slice count), else raise.

    The cap keeps tables and compiled loops bounded (a count of 1e15 would build a numpy
    table of that many samples, or unroll that many slices, before anything is traced)."""
    n = _checks.check_positive_int(fn, name, value)
    if n > maximum:
        raise ValueError(f"{fn}: {name} must be an integer in [1, {maximum}], got {n}")
    return n


def _param_array(x: Any) -> Any:
    """Field converter: JAX arrays (and tracers) as they are; numbers become numpy arrays of
    JAX's default float dtype (what ``jnp.asarray`` would give), so a params Module built
    inside a ``jit`` (the defaults) keeps values known while tracing."""
    if isinstance(x, (jax.Array, jax.core.Tracer)):
        return x
    return np.asarray(x, dtype=jnp.result_type(float))


def param_field(default: float) -> Any:
    """An ``eqx.field`` of a params Module: a differentiable scalar with ``default``."""
    return eqx.field(default=default, converter=_param_array)


def check_finite_fields(module: eqx.Module) -> None:
    """Raise ValueError naming the class and field if a concrete array field of ``module``
    (not a nested Module; traced fields are checked by :func:`run`) is not finite."""
    name = type(module).__name__
    for field in dataclasses.fields(module):
        value = getattr(module, field.name)
        if isinstance(value, eqx.Module):
            continue
        arr = _numerics.concrete(value)
        if arr is not None and np.issubdtype(arr.dtype, np.number) and not np.all(np.isfinite(arr)):
            shown = arr.item() if arr.ndim == 0 else arr
            raise ValueError(f"{name}: {field.name} must be finite, got {shown}")


# ---------------------------------------------------------------------------------------
# the frame: planes in radius units, processed in row tiles


class Frame(NamedTuple):
    """One row tile of a frame in radius units (every plane (th, W) unless noted)."""

    z: jax.Array  # depth / radius; sky pixels hold 1 (their output is replaced)
    px: jax.Array  # view-space position (px, py, -z)
    py: jax.Array
    nx: jax.Array  # unit view-space normal
    ny: jax.Array
    nz: jax.Array
    sky: jax.Array  # bool
    row: jax.Array  # (th, 1) float row index in the full frame
    col: jax.Array  # (1, W) float column index
    zflat: jax.Array  # (H*W,) the whole frame's depth for fetches, sky = far away
    f: jax.Array  # () focal length in pixels
    height: int  # of the full frame
    width: int

    def pixel_dot(self) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        """Planes ``(A, B, C, p.n)`` with ``q.n = z_q (col_q A - row_q B + C)`` for the point
        ``q`` seen at the centre of pixel (row_q, col_q) with depth z_q (a 3-op dot product)."""
        inv_f = 1.0 / self.f
        a = self.nx * inv_f
        b = self.ny * inv_f
        c = (0.5 - 0.5 * self.width) * a + (0.5 * self.height - 0.5) * b - self.nz
        return a, b, c, self.px * self.nx + self.py * self.ny - self.z * self.nz

    def near2(self) -> jax.Array:
        """Squared distance (radius units) below which ``q - p`` is rounding: 1e-3 pixel."""
        return jnp.square(1e-3 / self.f * self.z)


def _pad_rows(x: jax.Array, rows: int) -> jax.Array:
    extra = rows - x.shape[0]
    if extra == 0:
        return x
    return jnp.concatenate([x, jnp.broadcast_to(x[-1:], (extra,) + x.shape[1:])], axis=0)


def tiled(
    kernel: Any,
    z: jax.Array,
    normal: jax.Array,
    sky: jax.Array,
    tan_half_fov: jax.Array,
    planes: tuple[jax.Array, ...],
    *,
    sequential_batch: bool = True,
) -> jax.Array:
    """Run ``kernel(frame_tile, *plane_tiles) -> (th, W)`` over row tiles of the frame and
    return the (H, W) result. ``z`` (H, W): depth in radius units, 1 at sky pixels;
    ``normal`` (H, W, 3); ``planes``: extra per-pixel (H, W) inputs (noise), tiled alongside.

    Tiles of ``TILE_PIXELS`` pixels are processed one after the other (``lax.map``) so the
    sample loop inside a tile reads and writes cache-resident planes instead of streaming
    every per-pixel plane from memory once per sample. Under ``vmap``, with
    ``sequential_batch``, a frame of more than one tile keeps its tiles: the frames (or
    parameter sets) of the batch go one after the other (:func:`one_at_a_time`), where
    batching every tile made each tile's planes the batch's size (at 480x270, batch 16:
    hemisphere 1.40x, hbao 1.30x, gtao 1.24x faster so, about 16 single frames' time;
    crytek and sao, light per sample, read 0.83x and 0.95x and stay batched,
    docs/performance.md#batches).
    """
    h, w = z.shape
    if h * w <= TILE_PIXELS or not sequential_batch:  # batched: the batch's tiles share each launch
        return _tiled(kernel, z, normal, sky, tan_half_fov, planes)
    return one_at_a_time(lambda *a: _tiled(kernel, *a[:4], a[4:]), z, normal, sky, tan_half_fov, *planes)


def one_at_a_time(fn: Any, *args: jax.Array) -> Any:
    """``fn(*args)``, but under ``vmap`` a ``lax.map`` over the batch (one item at a time,
    each as the unbatched program) rather than ``fn`` batched. ``args`` are arrays; ``fn``
    may close over traced values (parameters): it is traced once to a jaxpr, whose closed-over
    values become explicit operands, batched where they are (:func:`jax.closure_convert`
    hoists only float values of ``jit`` and ``grad`` traces, not an eager ``vmap``'s).
    Derivatives are those of ``fn`` (a ``custom_jvp`` through the plain function, so reverse
    mode and ``vmap`` of ``grad`` take the batched form)."""
    closed, shape = jax.make_jaxpr(fn, return_shape=True)(*args)
    out_tree = jax.tree_util.tree_structure(shape)
    consts, n = list(closed.consts), len(args)

    def conv(*xs):  # fn(*xs[:n]) with its closed-over values xs[n:]
        flat = jax.extend.core.jaxpr_as_fun(jax.extend.core.ClosedJaxpr(closed.jaxpr, list(xs[n:])))(*xs[:n])
        return jax.tree_util.tree_unflatten(out_tree, flat)

    @jax.custom_batching.custom_vmap
    def seq(*xs):
        return conv(*xs)

    @seq.def_vmap
    def _rule(axis_size, in_batched, *xs):
        del axis_size

        def one(items):
            it = iter(items)
            return seq(*[next(it) if b else x for x, b in zip(xs, in_batched, strict=True)])

        out = jax.lax.map(one, [x for x, b in zip(xs, in_batched, strict=True) if b])
        return out, jax.tree_util.tree_map(lambda _: True, out)

    @jax.custom_jvp
    def plain(*xs):
        return seq(*xs)

    @plain.defjvp
    def _jvp(primals, tangents):
        return jax.jvp(conv, primals, tangents)

    return plain(*args, *consts)


def _tiled(kernel, z, normal, sky, tan_half_fov, planes):
    """:func:`tiled` of one frame."""
    dtype = z.dtype
    h, w = z.shape
    zfar = jnp.max(jnp.where(sky, 0.0, z))
    zsky = jax.lax.stop_gradient(SKY_FACTOR * (zfar + 1.0))
    zflat = jnp.where(sky, zsky, z).reshape(-1)
    f = h / (2.0 * tan_half_fov)
    th = max(1, min(h, TILE_PIXELS // w))
    nt = -(-h // th)
    n = jnp.moveaxis(normal, -1, 0)
    inputs = (z, n[0], n[1], n[2], sky) + tuple(planes)
    tiles = tuple(_pad_rows(x, nt * th).reshape(nt, th, w) for x in inputs)
    col = jnp.arange(w, dtype=dtype)[None, :]
    xc = (col + (0.5 - 0.5 * w)) / f
    local_rows = jnp.arange(th, dtype=dtype)[:, None]

    def one(args):
        t, zt, nxt, nyt, nzt, skyt, *rest = args
        row = local_rows + (t * th).astype(dtype)
        yc = ((0.5 * h - 0.5) - row) / f
        fr = Frame(
            z=zt,
            px=xc * zt,
            py=yc * zt,
            nx=nxt,
            ny=nyt,
            nz=nzt,
            sky=skyt,
            row=row,
            col=col,
            zflat=zflat,
            f=f,
            height=h,
            width=w,
        )
        # A branch XLA does not fold away (the tile index is a loop value): the tile's result
        # gets its own loop fusion, which XLA:CPU splits over both threads, instead of being
        # fused into the map's dynamic-update-slice, which runs on one (measured 1.0 vs 1.9
        # CPU-s per wall-s). Differentiable and vmappable (the predicate is never batched).
        # Reverse mode recomputes each tile's samples instead of storing them for the whole
        # frame (jax.checkpoint): value_and_grad 1.1-1.4x faster at 256x256, forward unchanged.
        return jax.lax.cond(t >= 0, lambda: _remat_kernel(kernel, fr, *rest), lambda: jnp.zeros_like(zt))

    if nt == 1:
        out = one((jnp.asarray(0, jnp.int32),) + tuple(x[0] for x in tiles))[None]
    else:
        out = jax.lax.map(one, (jnp.arange(nt, dtype=jnp.int32),) + tiles)
    return out.reshape(nt * th, w)[:h]


def _remat_kernel(kernel: Any, fr: Frame, *planes: jax.Array) -> jax.Array:
    """``kernel(fr, *planes)`` under :func:`jax.checkpoint` (the frame's static sizes stay
    Python ints: only the arrays are checkpoint arguments)."""
    static = {"height": fr.height, "width": fr.width}
    arrays = fr._replace(height=None, width=None)

    def run(arr: Frame, *ps: jax.Array) -> jax.Array:
        return kernel(arr._replace(**static), *ps)

    return jax.checkpoint(run)(arrays, *planes)


# ---------------------------------------------------------------------------------------
# fetches


class Fetch(NamedTuple):
    """A scene point fetched at a pixel centre, relative to the receiving pixel ``p``."""

    zs: jax.Array  # its depth (radius units)
    dx: jax.Array  # q - p, view space
    dy: jax.Array
    dz: jax.Array


def gather_depths(fr: Frame, index: Any, args: Any) -> jax.Array:
    """``fr.zflat`` at the flat pixel indices ``index(*a)`` (int32, in bounds) for every
    argument tuple ``a`` of ``args``: ``(len(args), ...)`` depths from one gather. ``args``
    is a list, or a function returning it: then it is evaluated inside the index buffer's
    ``cond`` (and again by the caller after it), so the per-sample planes are not written to
    buffers of their own as ``cond`` operands (crytek 1.25x, hemisphere 1.16x, hbao 1.12x,
    gtao 1.13-1.17x at 960x540; gtao's step distances stay buffers: recomputed inside the
    ``cond`` they made it 0.5x).

    The indices are computed in a buffer of their own (:func:`jaxfx.effects._fusion.own_buffer`)
    before the gather reads them. Fused into the gather, the whole chain (projection, clamps,
    conversion) was scalarised by LLVM on CPUs where it does not emit vector gathers (AVX2
    without fast gathers: AMD Zen, Intel before Skylake): every sample's arithmetic ran one
    lane at a time. Apart, the index and everything after the gather are vector code and only
    the loads are scalar: hemisphere 16 spp at 960x540 went 69 -> 23 ms on an AVX2 AMD EPYC
    (docs/performance.md#sample-loops). Several samples share the buffer and the gather
    (one kernel launch each, not one per sample): 1.04-1.16x more. Values bit for bit."""
    if callable(args):  # computed inside the index buffer's cond: no buffers of their own
        idx = own_buffer(lambda _: jnp.stack([index(*a).astype(jnp.int32) for a in args()]), fr.z)
        return _stacked_gather(fr.zflat, idx)
    sizes = [len(a) for a in args]
    starts = np.cumsum([0] + sizes)

    def indices(*flat):
        return jnp.stack([index(*flat[i:j]).astype(jnp.int32) for i, j in zip(starts[:-1], starts[1:], strict=True)])

    idx = own_buffer(indices, *[x for a in args for x in a])
    return _stacked_gather(fr.zflat, idx)


def _plain_gather(zflat: jax.Array, idx: jax.Array) -> jax.Array:
    return zflat.at[idx].get(mode="promise_in_bounds")


@jax.custom_batching.custom_vmap
def _vmappable_gather(zflat: jax.Array, idx: jax.Array) -> jax.Array:
    return _plain_gather(zflat, idx)


@_vmappable_gather.def_vmap
def _vmappable_gather_rule(axis_size: int, in_batched: Any, zflat: jax.Array, idx: jax.Array) -> Any:
    # one gather per sample under vmap: one gather of all the stacked indices became a batched
    # gather 2.5-3x slower (hbao and hemisphere at batch 16), per sample as fast as before
    z_b, i_b = in_batched
    one = jax.vmap(_plain_gather, in_axes=(0 if z_b else None, 0 if i_b else None))
    n = idx.shape[1] if i_b else idx.shape[0]
    rows = [one(zflat, idx[:, k] if i_b else idx[k]) for k in range(n)]
    return jnp.stack(rows, axis=1), True


@jax.custom_jvp
def _stacked_gather(zflat: jax.Array, idx: jax.Array) -> jax.Array:
    """``zflat[idx]`` for an ``(n, ...)`` index buffer: one gather, but one per sample under
    ``vmap`` (a custom batching rule). Its derivative is the plain gather of the tangent, so
    forward and reverse mode work as for ``zflat[idx]``."""
    return _vmappable_gather(zflat, idx)


@_stacked_gather.defjvp
def _stacked_gather_jvp(primals: Any, tangents: Any) -> Any:
    zflat, idx = primals
    return _stacked_gather(zflat, idx), _plain_gather(tangents[0], idx)


def _clamped(fr: Frame, row: jax.Array, col: jax.Array) -> tuple[jax.Array, jax.Array]:
    return jnp.clip(row, 0.0, fr.height - 1.0), jnp.clip(col, 0.0, fr.width - 1.0)


def fetch_many(fr: Frame, pixels: Any) -> list[Fetch]:
    """Nearest fetches at integer-valued float pixel indices ``(row, col)``, clamped to the
    image (the off-screen policy), each point reconstructed at its pixel's centre; all the
    depths in one gather (:func:`gather_depths`). ``pixels``: a list of ``(row, col)`` planes
    or a function returning one (evaluated inside the index buffer's ``cond``)."""
    h, w = fr.height, fr.width

    def index(r, c):
        r, c = _clamped(fr, r, c)
        return r.astype(jnp.int32) * w + c.astype(jnp.int32)

    zs_all = gather_depths(fr, index, pixels)
    inv_f = 1.0 / fr.f
    out = []
    for zs, (row, col) in zip(zs_all, pixels() if callable(pixels) else pixels, strict=True):
        row, col = _clamped(fr, row, col)  # again, as vector code: the index fusion keeps only the index
        qx = (col * inv_f + (0.5 - 0.5 * w) * inv_f) * zs
        qy = ((0.5 * h - 0.5) * inv_f - row * inv_f) * zs
        out.append(Fetch(zs, qx - fr.px, qy - fr.py, fr.z - zs))
    return out


def fetch_projected_many(fr: Frame, points: Any) -> list[tuple]:
    """Depths fetched where the points with screen numerators ``(sx, sy)`` (= ``f x``,
    ``f y``) at depths ``ds`` project: ``(zs, row, col)`` per point (row/col integer-valued,
    clamped), all in one gather (:func:`gather_depths`). ``points``: a list of ``(sx, sy,
    ds)`` planes or a function returning one, as :func:`fetch_many`. Points at or behind the camera are
    pushed to depth 1e-6 (radius units): they project off-screen and lie in front of every
    fetched surface, so they never occlude."""
    h, w = fr.height, fr.width

    def pixel(sx, sy, ds):
        inv = 1.0 / jnp.maximum(ds, 1e-6)
        return _clamped(fr, 0.5 * h - sy * inv, sx * inv + 0.5 * w)

    def index(sx, sy, ds):
        row, col = pixel(sx, sy, ds)
        return row.astype(jnp.int32) * w + col.astype(jnp.int32)

    zs_all = gather_depths(fr, index, points)
    out = []
    for zs, p in zip(zs_all, points() if callable(points) else points, strict=True):
        row, col = pixel(*p)  # again, as vector code: the index fusion keeps only the index
        out.append((zs, jnp.floor(row), jnp.floor(col)))
    return out


def sum_samples(n: int, sample: Any, fetch_many_fn: Any, init: jax.Array, *, batched: bool, chunk: int = 8) -> Any:
    """``init + sum_k finish_k(fetched_k)`` over samples ``k = 0 .. n-1`` in order, where
    ``sample(k) -> (request, finish)`` and ``fetch_many_fn(requests) -> fetched`` (:func:`fetch_many`
    or :func:`fetch_projected_many`).

    ``batched`` (the hard comparisons: a render): samples run ``chunk`` at a time in a
    ``fori_loop``, each chunk's depths fetched together (one index buffer and one gather,
    fewer kernels: crytek 1.11-1.16x, hemisphere 1.09x at 960x540; the requests passed as a
    function, :func:`gather_depths`), each chunk under
    :func:`jax.checkpoint`. Otherwise (a smooth form: a fit differentiates it) one fetch per
    sample, every sample's body checkpointed and the loop unrolled by ``chunk``: reverse mode
    through the batched fetches measured 0.76-0.87x. The same values either way."""
    if not batched:

        def body(k, acc):
            request, finish = sample(k)
            return acc + finish(fetch_many_fn([request])[0])

        return jax.lax.fori_loop(0, n, jax.checkpoint(body), init, unroll=min(n, chunk))
    m = min(n, chunk)

    def run(first, count, acc):
        finishes = [sample(first + i)[1] for i in range(count)]
        requests = lambda: [sample(first + i)[0] for i in range(count)]  # noqa: E731
        for finish, got in zip(finishes, fetch_many_fn(requests), strict=True):
            acc = acc + finish(got)
        return acc

    chunks, rest = divmod(n, m)
    acc = jax.lax.fori_loop(0, chunks, jax.checkpoint(lambda i, a: run(i * m, m, a)), init)
    if rest:
        acc = jax.checkpoint(lambda a: run(jnp.asarray(chunks * m, jnp.int32), rest, a))(acc)
    return acc


def offset_pixels(fr: Frame, ox: jax.Array, oy: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The pixel at the receiving pixel plus the screen offset ``(ox, oy)`` pixels (x right,
    y down), snapped to the nearest (as XeGTAO, HBAO and SAO do), as float ``(row, col)`` for
    :func:`fetch_many`."""
    # floor(x + 0.5), not jnp.round: XLA:CPU lowers round-nearest-even to a scalar call
    return jnp.floor(fr.row + 0.5 + oy), jnp.floor(fr.col + 0.5 + ox)


def elevation(fr: Frame, q: Fetch, near2: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(sin e, |q - p|^2, 1/|q - p|)``: the sine of the elevation of ``q - p`` above the
    receiver's tangent plane, the squared distance (radius units) and its inverse root.
    ``sin e`` is 0 for points of the same plane and for the receiving pixel itself (offsets
    under ``near2`` are rounding, not direction)."""
    d2 = q.dx * q.dx + q.dy * q.dy + q.dz * q.dz
    ok = d2 > near2
    inv = jnp.where(ok, jax.lax.rsqrt(jnp.where(ok, d2, 1.0)), 0.0)
    dn = q.dx * fr.nx + q.dy * fr.ny + q.dz * fr.nz
    return dn * inv, d2, inv


def tangent_frame(fr: Frame, c: jax.Array, s: jax.Array) -> tuple[_numerics.Vec3, _numerics.Vec3]:
    """Tangent ``t`` and bitangent ``b`` planes around the normal, rotated by the angle with
    cosine ``c`` and sine ``s`` (per pixel), from :func:`jaxfx._numerics.orthonormal_basis`."""
    t0, b0 = _numerics.orthonormal_basis((fr.nx, fr.ny, fr.nz))
    t = tuple(c * u + s * v for u, v in zip(t0, b0, strict=True))
    bt = tuple(c * v - s * u for u, v in zip(t0, b0, strict=True))
    return t, bt


def scalars(table: np.ndarray, k: jax.Array, dtype: Any) -> list[jax.Array]:
    """Row ``k`` of a static (N, C) table as C scalars (inside a fori_loop body)."""
    row = jnp.asarray(table, dtype)[k]
    return [row[c] for c in range(table.shape[1])]


# ---------------------------------------------------------------------------------------
# the prologue and epilogue every estimator shares


class Geometry(NamedTuple):
    """One frame's checked geometry, in the compute dtype."""

    depth: jax.Array  # (H, W), non-finite or non-positive at sky
    normal: jax.Array | None  # (H, W, 3) unit view-space normals; None: from depth, in radius units
    sky: jax.Array  # (H, W) bool
    dtype: Any  # the dtype of the output (the input depth's)


def geometry(fn: str, inputs: Any, camera: Camera, *, normals: bool = True) -> Geometry:
    """Depth, normals and sky from any accepted input form, in
    :func:`jaxfx._numerics.compute_dtype` of the depth (float32 for half precision).
    Depth alone leaves the normals to :func:`run` (from depth in radius units); with
    ``normals=False`` (crytek) they are a zero plane. A normal that is not finite is replaced
    by ``(0, 0, 1)`` (facing the camera), as the sky's is."""
    if not isinstance(camera, Camera):
        raise TypeError(f"{fn}: camera must be a jaxfx.camera.Camera, got {type(camera).__name__}")
    hw = camera.shape
    mask = None
    normal = None
    if isinstance(inputs, GBuffer):
        depth, normal, mask = inputs.depth, inputs.normal, inputs.mask
        _checks.check_shape(fn, "gbuffer.depth", depth, hw, what=f"(H, W) = {hw} (the camera's)")
    else:
        _checks.check_floating(fn, "inputs", inputs)
        x = jnp.asarray(inputs)
        if x.ndim == 2:
            _checks.check_shape(fn, "depth", x, hw, what=f"(H, W) = {hw} (the camera's)")
            depth = x
        elif x.ndim == 3 and x.shape[-1] == 3:
            _checks.check_shape(fn, "packed", x, hw + (3,), what=f"(H, W, 3) = {hw + (3,)}")
            normal, depth = unpack_normal_depth(x)
        else:
            raise ValueError(
                f"{fn}: inputs must be a GBuffer, depth (H, W) or packed normal+depth (H, W, 3) "
                f"with (H, W) = {hw}, got shape {x.shape}"
            )
    _checks.check_floating(fn, "depth", depth)
    out_dtype = jnp.dtype(depth.dtype)
    dtype = _numerics.compute_dtype(out_dtype)
    depth = depth.astype(dtype)
    sky = ~(jnp.isfinite(depth) & (depth > 0))
    if mask is not None:
        sky = sky | ~mask
    if normal is None:
        if not normals:
            normal = jnp.zeros(hw + (3,), dtype)
        return Geometry(depth, normal, sky, out_dtype)
    _checks.check_floating(fn, "normal", normal)
    _checks.check_shape(fn, "normal", normal, hw + (3,), what=f"(H, W, 3) = {hw + (3,)}")
    if normal.dtype != out_dtype:
        raise TypeError(f"{fn}: normal dtype must equal depth dtype {out_dtype}, got {normal.dtype}")
    return Geometry(depth, _sanitised_normal(normal.astype(dtype), sky), sky, out_dtype)


def _sanitised_normal(normal: jax.Array, sky: jax.Array) -> jax.Array:
    """Unit normals: each scaled by its largest component first (no overflow for huge ones),
    then normalised; ``(0, 0, 1)`` at sky pixels, where a component is not finite, and for
    the zero vector (subnormal components read as 0 on XLA:CPU)."""
    # as planes: reductions over the trailing axis of 3 compiled to library ("ynn") fusions,
    # 5.6 ms of a 960x540 frame (docs/performance.md#planes-not-channels)
    unit = _numerics.unit3_or_up(tuple(normal[..., i] for i in range(3)), bad=sky)
    return jnp.stack(unit, axis=-1).astype(normal.dtype)


def _cast(params: eqx.Module, dtype: Any) -> Any:
    """Every field in ``dtype``; fields that are not traced stay concrete (numpy), so
    constants known while tracing (e.g. integer falloff exponents) can specialise the
    program (:func:`jaxfx.effects.ssao._math.safe_pow`)."""

    def one(x: Any) -> Any:
        return jnp.asarray(x, dtype) if isinstance(x, jax.core.Tracer) else np.asarray(x, dtype)

    return jax.tree_util.tree_map(one, params)


def _check_params(fn: str, params: Any, cls: type) -> Any:
    if params is None:
        return cls()
    if not isinstance(params, cls):
        raise TypeError(f"{fn}: params must be a {cls.__name__}, got {type(params).__name__}")
    return params


def _checked_params(fn: str, params: Any, softness: Any) -> tuple[jax.Array, ...]:
    """Raise ValueError for a concrete params field that is not finite; return the traced
    fields (and a traced softness) for :func:`run`'s run-time check."""
    traced = []
    for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
        arr = _numerics.concrete(leaf)
        if arr is None:
            traced.append(leaf)
        elif not np.all(np.isfinite(arr)):
            shown = arr.item() if arr.ndim == 0 else arr
            raise ValueError(f"{fn}: params{jax.tree_util.keystr(path)} must be finite, got {shown}")
    if not _math.is_hard(softness) and _numerics.concrete(softness) is None:
        traced.append(softness)
    return tuple(traced)


class Setup(NamedTuple):
    """What :func:`setup` gives an estimator."""

    geometry: Geometry
    params: Any  # the params Module, every field in the compute dtype
    noise: _noise.Noise
    tan_half_fov: jax.Array
    camera: Camera
    traced: tuple[jax.Array, ...]  # traced params fields and softness, checked when run


def setup(fn, inputs, camera, params, cls, noise, key, softness, *, normals=True) -> Setup:
    """Checks and conversions shared by the estimators."""
    params = _check_params(fn, params, cls)
    geo = geometry(fn, inputs, camera, normals=normals)
    _math.check_softness(fn, softness)
    traced = _checked_params(fn, params, softness)
    dtype = geo.depth.dtype
    p = _cast(params, dtype)
    return Setup(
        geo,
        p,
        _noise.noise(fn, noise, key, camera.shape, dtype),
        jnp.asarray(camera.tan_half_fov, dtype),
        camera,
        traced,
    )


def run(
    fn: str,
    setup: Setup,
    radius: jax.Array,
    kernel: Any,
    planes: tuple[jax.Array, ...],
    *,
    sequential_batch: bool = True,
) -> jax.Array:
    """Run ``kernel(frame_tile, *planes) -> visibility tile`` in radius units over tiles;
    sky pixels get 1, everything is clipped to [0, 1], returned in the input's dtype.
    ``sequential_batch``: as :func:`tiled`."""
    depth, normal, sky, out_dtype = setup.geometry
    r = _numerics.concrete(radius)
    if r is not None and not np.all(r > 0):
        raise ValueError(f"{fn}: radius must be > 0, got {r.item() if r.ndim == 0 else r}")
    # Traced values are checked when the program runs: eqx.error_if raises a JaxRuntimeError
    # with this message (EQX_ON_ERROR=nan returns NaN instead, =breakpoint stops there).
    radius = eqx.error_if(radius, ~(radius > 0), f"{fn}: radius must be > 0")
    if setup.traced:
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in setup.traced]))
        radius = eqx.error_if(radius, ~finite, f"{fn}: every params field and softness must be finite")
        falloff = getattr(setup.params, "falloff", None)
        for ranged in (setup.params.range_check(), None if falloff is None else falloff.range_check()):
            if ranged is not None:  # e.g. hbao's 1 - sin(angle_bias) divides: NaN at pi/2
                radius = eqx.error_if(radius, ~ranged[0], f"{fn}: {ranged[1]}")
    z = jnp.clip(jnp.where(sky, 1.0, depth) / radius, Z_MIN, Z_MAX)
    if normal is None:  # from depth in radius units: the normals of a scaled scene are the same
        normal = normals_from_depth(setup.camera, jnp.where(sky, jnp.inf, z))
        normal = _sanitised_normal(normal, sky)

    def finished(fr, *rest):
        return jnp.where(fr.sky, 1.0, jnp.clip(kernel(fr, *rest), 0.0, 1.0))

    out = tiled(finished, z, normal, sky, setup.tan_half_fov, planes, sequential_batch=sequential_batch)
    return out.astype(out_dtype)
