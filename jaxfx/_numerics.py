"""Guarded elementwise numerics shared by every layer (private).

Each helper is finite, with a finite gradient, for every finite input, including exact zeros:
the argument of the risky operation is replaced by a harmless value where it is out of range
(the double-``where`` pattern), so neither the value nor its derivative can become NaN.
See docs/design.md#conventions (numerics).

One name, one meaning: ``floor`` is always the threshold at or below which the guarded branch
is taken (``0`` by default; SSAO uses ``tiny`` so that a subnormal never reaches a root).
Vectors are arrays with the components on the last axis (:func:`safe_norm`) or tuples of
planes ``(x, y, z)`` (the ``*3`` names), which the hot loops use because a small component
axis innermost is slow on CPU (docs/performance.md#planes-not-channels).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

Vec3 = tuple[jax.Array, jax.Array, jax.Array]


def tiny(dtype: Any) -> float:
    """The smallest positive normal number of ``dtype``."""
    return float(jnp.finfo(dtype).tiny)


def safe_sqrt(x: jax.Array, *, floor: float = 0.0) -> jax.Array:
    """``sqrt(x)`` where ``x > floor``, else 0; the gradient is 0 (not inf/NaN) there."""
    ok = x > floor
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, jnp.ones_like(x))), jnp.zeros_like(x))


def safe_rsqrt(x: jax.Array, *, floor: float = 0.0) -> tuple[jax.Array, jax.Array]:
    """``(1/sqrt(x), ok)`` with ``ok = x > floor``; the root is 0 where not ``ok``."""
    ok = x > floor
    return jnp.where(ok, jax.lax.rsqrt(jnp.where(ok, x, jnp.ones_like(x))), jnp.zeros_like(x)), ok


def safe_divide(num: jax.Array, den: jax.Array, *, fallback: Any = 0.0) -> jax.Array:
    """``num / den`` where ``den != 0``, else ``fallback``; no NaN in value or gradient."""
    ok = den != 0
    out = num / jnp.where(ok, den, jnp.ones_like(den))
    return jnp.where(ok, out, jnp.asarray(fallback, out.dtype))


def _wide_root(den: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(sqrt|den|, sign(den) sqrt|den|, den != 0)``, the root 1 where ``den == 0``."""
    ok = den != 0
    root = jnp.sqrt(jnp.abs(jnp.where(ok, den, jnp.ones_like(den))))
    return root, jnp.where(den < 0, -root, root), ok


@jax.custom_jvp
def safe_divide_wide(num: jax.Array, den: jax.Array) -> jax.Array:
    """``num / den`` for every finite ``den``, up to the dtype's largest number; 0 where
    ``den == 0``.

    XLA:CPU computes a quotient as ``num * (1 / den)`` and flushes subnormals to zero, so
    for ``|den| > 1 / tiny`` (8.5e37 in float32) a plain division gives 0 even for
    ``num == den``. Dividing twice by ``sqrt(|den|)`` keeps both reciprocals normal.

    The derivative is ``(d num - q d den) / den`` with the quotient ``q``, divided the same
    way. JAX's own rule for a quotient squares the divisor (``num / den^2``), which overflows
    for ``|den| < 1e-19`` where the derivative is finite: ``c / m`` with ``|c| <= m``, the
    normalisations here, has derivatives of at most ``1 / m`` (1e26 at ``m = 1e-26``).
    """
    root, signed, ok = _wide_root(den)
    out = (num / root) / signed
    return jnp.where(ok, out, jnp.zeros_like(out))


@safe_divide_wide.defjvp
def _safe_divide_wide_jvp(primals, tangents):
    (num, den), (d_num, d_den) = primals, tangents
    root, signed, ok = _wide_root(den)  # once, for the quotient and its tangent
    q = jnp.where(ok, (num / root) / signed, 0.0)
    dq = ((d_num - q * d_den) / root) / signed  # linear in the tangents, so reverse mode works
    return q, jnp.where(ok, dq, jnp.zeros_like(dq))


def pow2_scale(m: jax.Array) -> jax.Array:
    """The power of two at or below ``m > 0`` (1 where ``m`` is 0 or not finite), kept where its
    reciprocal is a normal number: dividing by it is exact, and XLA:CPU, which divides by a
    broadcast scalar as a multiplication by its reciprocal, does not flush that to 0 (past
    2^126 in float32). A constant of the derivative (stopped)."""
    m = lax.stop_gradient(m)
    m = jnp.where((m > 0) & jnp.isfinite(m), m, jnp.ones_like(m))
    fi = jnp.finfo(m.dtype)
    return jnp.ldexp(jnp.ones_like(m), jnp.clip(jnp.frexp(m)[1] - 1, fi.minexp, fi.maxexp - 2))


def safe_norm(v: jax.Array, *, axis: int = -1, keepdims: bool = False) -> jax.Array:
    """Euclidean length over ``axis``; 0 (with gradient 0) for the zero vector. The components
    are scaled by a power of two near the largest first (:func:`pow2_scale`), so lengths of
    1e20 or 1e-25 in float32 neither overflow nor underflow in the squares."""
    m = pow2_scale(jnp.max(jnp.abs(v), axis=axis, keepdims=True))
    u = v / m
    return safe_sqrt(jnp.sum(u * u, axis=axis, keepdims=keepdims)) * (m if keepdims else jnp.squeeze(m, axis))


def safe_atan2(y: jax.Array, x: jax.Array) -> jax.Array:
    """``atan2(y, x)``, 0 at ``x = y = 0`` with a zero gradient there."""
    ok = (x != 0) | (y != 0)
    return jnp.where(ok, jnp.arctan2(jnp.where(ok, y, 0.0), jnp.where(ok, x, 1.0)), jnp.zeros_like(x))


def clamp(x: jax.Array, lo: Any, hi: Any) -> jax.Array:
    """``x`` clipped to ``[lo, hi]`` (Python or 0-d bounds), as :func:`jax.lax.clamp`.

    The value is ``jnp.clip``'s; the derivative is one select (1 strictly inside, 0 outside
    and at the bounds), where ``jnp.clip``'s minimum/maximum share a tie 0.5/0.5 with a
    compare, two selects and a divide per bound. Under ``jvp``/``linearize`` XLA:CPU wrote
    those as planes of their own: four full-frame fusions in an anti-aliased SDF decal
    (docs/performance.md#the-whole-frame)."""
    x = jnp.asarray(x)
    return lax.clamp(jnp.asarray(lo, x.dtype), x, jnp.asarray(hi, x.dtype))


def dot3(a: Vec3, b: Vec3) -> jax.Array:
    """Dot product of two vectors given as tuples of planes."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross3(a: Vec3, b: Vec3) -> Vec3:
    """Cross product of two vectors given as tuples of planes."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def normalize3(v: Vec3, *, floor: float = 0.0) -> tuple[Vec3, jax.Array]:
    """``(v / |v|, ok)`` for a tuple of planes, with ``ok = |v|^2 > floor``; 0 where not ``ok``."""
    inv, ok = safe_rsqrt(dot3(v, v), floor=floor)
    return (v[0] * inv, v[1] * inv, v[2] * inv), ok


def unit3(v: Vec3) -> tuple[Vec3, jax.Array]:
    """``(v / |v|, ok)`` for a tuple of planes of any scale, with ``ok`` where ``v != 0``; 0 where
    not ``ok``. Each component is divided by the largest ``|component|`` first
    (:func:`safe_divide_wide`), so every square stays in range (1e-30 and 1e38 give the same
    direction; subnormal components read as 0 on XLA:CPU)."""
    s, ok = scaled3(v)
    u, _ = normalize3(s)
    return u, ok


def scaled3(v: Vec3) -> tuple[Vec3, jax.Array]:
    """``(v / max_i |v_i|, ok)`` with ``ok = max_i |v_i| > 0``: :func:`unit3`'s first step,
    ``|scaled|^2`` in [1, 3] where ``ok`` (0 elsewhere); for sums and dots of components that
    must stay finite at any scale."""
    m = jnp.maximum(jnp.maximum(jnp.abs(v[0]), jnp.abs(v[1])), jnp.abs(v[2]))
    return tuple(safe_divide_wide(c, m) for c in v), m > 0


def unit3_or_up(v: Vec3, bad: jax.Array | None = None) -> Vec3:
    """:func:`unit3` of ``v`` with ``(0, 0, 1)`` where ``v`` is zero, has a non-finite
    component, or ``bad`` holds: the sanitised normals of the bilateral's guides and of SSAO,
    whole planes written once (the callers stack them).

    The per-pixel reciprocal length and the keep test go to buffers of their own first
    (:func:`materialize`): each output plane of a stack is its own loop, and fused into the
    three the length (the largest component, six divisions, a root) ran three times; the
    same values (docs/performance.md#the-whole-frame)."""
    finite = jnp.isfinite(v[0]) & jnp.isfinite(v[1]) & jnp.isfinite(v[2])
    s, ok = scaled3(tuple(jnp.where(finite, c, 0.0) for c in v))  # a non-finite component zeroes v
    inv, _ = safe_rsqrt(dot3(s, s))  # normalize3's factor, kept apart
    keep = ok if bad is None else ok & ~bad
    inv, keep = materialize((inv, keep))
    return tuple(jnp.where(keep, c * inv, e) for c, e in zip(s, (0.0, 0.0, 1.0), strict=True))


def orthonormal_basis(n: Vec3) -> tuple[Vec3, Vec3]:
    """Tangent ``t`` and bitangent ``b`` with ``(t, b, n)`` right-handed and orthonormal.

    ``n`` is a unit vector as a tuple of planes. The branchless construction of Duff et al.,
    "Building an Orthonormal Basis, Revisited" (JCGT 2017): continuous except across
    ``n_z = 0``'s sign flip, exact to rounding, no normalisation needed.
    """
    nx, ny, nz = n
    sign = jnp.where(nz >= 0, 1.0, -1.0).astype(nz.dtype)
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    return (1.0 + sign * nx * nx * a, sign * b, -sign * nx), (b, sign + ny * ny * a, -ny)


def concrete(x: Any, dtype: Any = None) -> np.ndarray | None:
    """``x`` as a numpy array when its value is known at trace time, else ``None`` (a tracer)."""
    try:
        return np.asarray(x) if dtype is None else np.asarray(x, dtype)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def static_scalar(p: Any) -> float | None:
    """``p`` as a float when it is a concrete (not traced) numeric scalar, else None."""
    v = concrete(p)
    if v is None or v.ndim != 0 or not np.issubdtype(v.dtype, np.number):
        return None
    return float(v)


def static_int(p: Any, lo: int, hi: int) -> int | None:
    """``p`` as an int when it is a concrete (not traced) scalar equal to one of ``lo .. hi``.

    Exponents known while tracing (defaults, closed-over constants) can then compile to
    multiplications instead of ``exp(p log x)`` (:func:`int_power`)."""
    k = static_scalar(p)
    return int(k) if k is not None and k == round(k) and lo <= k <= hi else None


def int_power(x: jax.Array, k: int) -> jax.Array:
    """``x ** k`` for a Python int ``k >= 1`` as ``k - 1`` multiplications: no ``exp``/``log``
    (each a polynomial evaluation per element on XLA:CPU), finite gradients everywhere."""
    out = x
    for _ in range(k - 1):
        out = out * x
    return out


def ao_ray_offset(position: jax.Array, eye: jax.Array, *, axis: int = -1) -> jax.Array:
    """How far an AO ray's origin is pushed along the normal to avoid self-hits.

    ``max(2e-6 max_i |p_i|, 2e-5 |p - eye|)`` for world positions ``p`` with the components on
    ``axis`` seen from the camera at ``eye`` (3,): the first term clears float32 rounding of large
    coordinates (about 6e-8 relative), the second the error of a hit point found at distance
    ``|p - eye|`` along a primary ray. Both scale with the scene, so ground truth is the same for a
    scene of any size (a scene scaled by ``s`` with its reach gives the same AO).
    See docs/references.md#ambient-occlusion.
    """
    p = jnp.moveaxis(jnp.asarray(position), axis, -1)
    dt = p.dtype
    p = p.astype(compute_dtype(dt))  # half precision: in float32, the result rounded
    e = jnp.reshape(jnp.asarray(eye, p.dtype), (1,) * (p.ndim - 1) + (3,))
    # scaled before the difference and the length: finite for every finite p and eye
    dist = safe_norm(2e-5 * p - 2e-5 * e, axis=-1)
    return jnp.maximum(2e-6 * jnp.max(jnp.abs(p), axis=-1), dist).astype(dt)


HALF_DTYPES = (jnp.float16, jnp.bfloat16)


def compute_dtype(dtype: Any) -> Any:
    """The dtype an effect computes in for inputs of ``dtype``: float32 for half precision.

    jaxfx's policy for float16 and bfloat16 (docs/design.md#conventions): every effect accepts
    them, computes in float32 (half precision has 3-4 significant digits and overflows at 65504,
    too little for depths, squared distances and weight sums), and returns the input dtype.
    float32 and float64 compute in themselves.
    """
    dtype = jnp.dtype(dtype)
    return jnp.dtype(jnp.float32) if any(dtype == jnp.dtype(h) for h in HALF_DTYPES) else dtype


def output_dtype(fn: str, dtype: Any) -> Any:
    """The float dtype a ``dtype=`` option names, checked: ``None`` gives JAX's default float
    (float32; float64 under x64); float16, bfloat16, float32 and float64 are accepted (half
    precision is computed in :func:`compute_dtype` and returned in ``dtype``).

    Raises ``TypeError`` naming ``fn`` for anything else, and for float64 without x64.
    """
    try:
        dt = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)
    except TypeError:
        raise TypeError(f"{fn}: dtype must be a float dtype, got {dtype!r}") from None
    if dt not in (jnp.dtype(jnp.float32), jnp.dtype(jnp.float64)) + tuple(jnp.dtype(h) for h in HALF_DTYPES):
        raise TypeError(f"{fn}: dtype must be float16, bfloat16, float32 or float64, got {dt}")
    if dt == jnp.float64 and not jax.config.jax_enable_x64:
        raise TypeError(f"{fn}: dtype float64 needs jax_enable_x64, got dtype={dtype!r}")
    return dt


def check_mask(fn: str, mask: Any, name: str = "mask") -> jax.Array:
    """``mask`` (an array or array-like) as an (H, W) bool array with non-zero sizes.

    Raises ``ValueError`` for another rank or an empty axis, ``TypeError`` for a non-bool
    dtype; the message names ``fn`` and ``name``.
    """
    shape = np.shape(mask)
    if len(shape) != 2:
        raise ValueError(f"{fn}: {name} must be (H, W), got shape {shape}")
    mask = jnp.asarray(mask)
    if mask.dtype != jnp.bool_:
        raise TypeError(f"{fn}: {name} must be a bool array, got {mask.dtype}")
    if 0 in mask.shape:
        raise ValueError(f"{fn}: {name} must have non-zero sizes, got shape {mask.shape}")
    return mask


def _varying_axes(x: Any) -> frozenset:
    """The manual mesh axes (inside ``shard_map``) that the arrays of ``x`` vary over; empty
    outside ``shard_map`` or where this JAX does not type them."""
    axes: set = set()
    for leaf in jax.tree.leaves(x):
        aval = leaf if isinstance(leaf, jax.ShapeDtypeStruct) else jax.typeof(leaf)
        axes |= set(getattr(getattr(aval, "manual_axis_type", None), "varying", ()))
    return frozenset(axes)


def varying_like(x: Any, ref: Any) -> Any:
    """``x`` (an array or pytree) typed as varying over the manual mesh axes that ``ref`` (arrays
    or ``jax.ShapeDtypeStruct``) varies over (``jax.lax.pcast``): inside ``shard_map`` a value
    made from constants or by a callback is typed as replicated, and control flow (``lax.cond``,
    ``lax.platform_dependent``, loop carries) needs its branches to agree with the ones computed
    from the sharded inputs. A no-op outside ``shard_map``."""
    want = _varying_axes(ref)
    if not want:
        return x

    def cast(y):
        missing = tuple(sorted(want - _varying_axes(y)))
        return jax.lax.pcast(y, missing, to="varying") if missing else y

    return jax.tree.map(cast, x)


def loop_carry(body: Any, state: Any) -> Any:
    """``state`` typed (:func:`varying_like`) as ``body(state)`` returns it, for a loop's initial
    carry: inside ``shard_map`` a carry that starts from constants is replicated while the
    body's result varies with the sharded inputs, and loops need the two types equal."""
    mesh = getattr(jax.sharding, "get_abstract_mesh", None)
    if mesh is not None and not getattr(mesh(), "manual_axes", ()):
        return state  # not inside shard_map: no second trace of the body
    out = jax.eval_shape(body, state)
    return jax.tree.map(varying_like, state, out)


def materialize(x: Any) -> Any:
    """``x`` (an array or pytree) written to buffers of its own before its consumers read it.

    XLA:CPU fuses a cheap producer (a padding, a stack of planes) into every consumer, and
    into a gather's operand that means recomputing the producer per gathered element
    (docs/performance.md#texture-sampling). An operand of a ``lax.cond`` whose predicate XLA
    cannot prove (a constant ``True`` behind ``lax.optimization_barrier``) must exist as a
    buffer, so passing ``x`` through one such ``cond`` (taken branch: identity) materialises it; fusion never
    crosses into the branch. The same trick as ``jaxfx.effects._fusion.own_buffer``, for the
    layers below effects. Differentiable; under ``vmap`` the predicate stays unbatched.
    """
    taken = lax.optimization_barrier(jnp.ones((), bool))
    zeros = lambda y: jax.tree.map(jnp.zeros_like, y)  # noqa: E731  (identical branches would be folded away)
    return lax.cond(taken, lambda y: y, zeros, x)


def quad_differences(x: jax.Array, axis: int = 0, *, per_quad: bool = False) -> tuple[jax.Array, jax.Array]:
    """``(ddx, ddy)``: finite differences of ``x`` over the 2 x 2 quads of its axes ``axis``
    (rows) and ``axis + 1`` (columns), as a GPU's coarse ``dFdx`` / ``dFdy``: every element
    of the quad (rows 2a, 2a+1; columns 2b, 2b+1) gets ``x[2a, 2b+1] - x[2a, 2b]`` and
    ``x[2a+1, 2b] - x[2a, 2b]``; an odd last row / column reuses its neighbour quad's. Both
    sizes >= 2. With ``per_quad``, one value per quad (``h // 2`` x ``w // 2`` along those
    axes), for :func:`spread_quads` to copy to the pixels where they are read. Strided slices
    and repeats, no gathers (XLA:CPU gathers even static index arrays element by element)."""
    h, w = x.shape[axis], x.shape[axis + 1]
    q = _axes_slice(x, axis, slice(0, h - h % 2), slice(0, w - w % 2))
    corner = _axes_slice(q, axis, slice(0, None, 2), slice(0, None, 2))
    ddx = _axes_slice(q, axis, slice(0, None, 2), slice(1, None, 2)) - corner
    ddy = _axes_slice(q, axis, slice(1, None, 2), slice(0, None, 2)) - corner
    if per_quad:
        return ddx, ddy
    return spread_quads(ddx, axis, h, w), spread_quads(ddy, axis, h, w)


def spread_quads(d: jax.Array, axis: int, h: int, w: int) -> jax.Array:
    """Per-quad values ``d`` (:func:`quad_differences` with ``per_quad``) copied to their
    quads' pixels along axes ``axis`` and ``axis + 1``: ``h`` x ``w`` there, an odd last row /
    column a copy of the one before."""
    r, c = axis, axis + 1
    d = jnp.repeat(jnp.repeat(d, 2, axis=r), 2, axis=c)
    if h % 2:
        d = jnp.concatenate([d, _axes_slice(d, axis, slice(-1, None), slice(None))], axis=r)
    if w % 2:
        d = jnp.concatenate([d, _axes_slice(d, axis, slice(None), slice(-1, None))], axis=c)
    return d


def _axes_slice(a: jax.Array, axis: int, rows: slice, cols: slice) -> jax.Array:
    """``a`` sliced by ``rows`` along ``axis`` and ``cols`` along ``axis + 1``."""
    idx = [slice(None)] * a.ndim
    idx[axis], idx[axis + 1] = rows, cols
    return a[tuple(idx)]


def transpose2d(x: jax.Array) -> jax.Array:
    """``x.T`` of an (H, W) array, written to its own buffer. XLA:CPU moves a transpose into
    its consumer's loop, where each element is a strided read: fused into an elementwise
    consumer, a 1024^2 int32 transpose took 3 ms; alone, 0.9 ms; as a transpose of 32 x 32
    tiles (a 4-d transpose XLA runs block by block), 0.3 ms (docs/performance.md#edt).
    Tiles of the largest power of two up to 32 that divides both sides (below 4, the plain
    transpose)."""
    h, w = x.shape
    b = 32
    while b >= 4 and (h % b or w % b):
        b //= 2
    x = materialize(x)  # a producer fused into the transpose makes it a strided loop again
    y = x.reshape(h // b, b, w // b, b).transpose(2, 3, 0, 1).reshape(w, h) if b >= 4 else x.T
    return materialize(y)


# ---------------------------------------------------------------------------- tiles


@jax.custom_batching.custom_vmap
def union_of_batch(x: jax.Array) -> jax.Array:
    """``x`` (a bool array); under ``vmap``, its OR over the batch (unbatched, ``x``'s shape
    without the batch axis). Tile flags through it stay one set for a batch, so the loop over
    the flagged tiles stays a loop (one order, one trip count) where batched flags would
    turn every step into a select over the whole image (3.7x one pass, measured with 4
    frames of 960x540 SDF decals). The input is a bool mask: no gradient passes through it."""
    return x


@union_of_batch.def_vmap
def _union_of_batch_vmap(axis_size, in_batched, x):
    return (jnp.any(x, axis=0) if in_batched[0] else x), False


def tile_starts(h: int, w: int, tile: int) -> tuple[np.ndarray, int, int]:
    """``(starts (n, 2) int32, th, tw)``: the top-left corners of ``th x tw`` tiles
    (``min(tile, h) x min(tile, w)``) covering an ``h x w`` frame, row-major; the last tile of a
    row or column is moved back to end at the frame's edge (overlapping its neighbour)."""
    th, tw = min(tile, h), min(tile, w)
    starts = [(min(r, h - th), min(c, w - tw)) for r in range(0, h, th) for c in range(0, w, tw)]
    return np.array(starts, np.int32), th, tw


def cut_tile(x: jax.Array | None, r: Any, c: Any, th: int, tw: int) -> jax.Array | None:
    """The ``th x tw`` tile of ``x`` ``(H, W, ...)`` at row ``r``, column ``c`` (None stays None)."""
    return None if x is None else lax.dynamic_slice(x, (r, c) + (0,) * (x.ndim - 2), (th, tw) + x.shape[2:])


def tile_flags(mask: jax.Array, starts: np.ndarray, th: int, tw: int) -> jax.Array:
    """``(n,)`` bool: whether each tile of :func:`tile_starts` may hold a ``True`` of ``mask``
    ``(..., H, W)`` (leading axes, e.g. a batch, kept: ``(..., n)``), from one reduction over a
    grid of ``th x tw`` cells instead of one per tile inside the loop. A tile moved back to end
    at the frame's edge overlaps at most two cells a side and takes their union: it may be
    flagged with no ``True`` of its own, never missed."""
    h, w = mask.shape[-2:]
    ny, nx = -(-h // th), -(-w // tw)
    pad = [(0, 0)] * (mask.ndim - 2) + [(0, ny * th - h), (0, nx * tw - w)]
    cells = jnp.pad(mask, pad).reshape(mask.shape[:-2] + (ny, th, nx, tw)).any(axis=(-3, -1))
    r, c = starts[:, 0], starts[:, 1]
    ra, rb, ca, cb = r // th, (r + th - 1) // th, c // tw, (c + tw - 1) // tw
    return cells[..., ra, ca] | cells[..., ra, cb] | cells[..., rb, ca] | cells[..., rb, cb]


GROUP = 8  # tiles drawn per step of :func:`culled_tiles`


def culled_tiles(
    draw: Any, init: Any, mask: jax.Array, tile: int, *, everywhere: Any = None, group: int = GROUP
) -> Any:
    """``draw(res, cut, put) -> res`` over the ``tile x tile`` tiles (:func:`tile_starts`) of
    the ``(H, W)`` frame that may hold a ``True`` of ``mask`` (every tile where the traced
    bool ``everywhere`` holds), ``group`` of them at a time (default :data:`GROUP`); the other
    tiles are skipped, ``init`` is the first ``res``. ``cut(x)`` is the group's tiles of an
    ``(H, W, ...)`` array side by side, ``(th, group tw, ...)`` (None stays None), and
    ``put(res, v)`` writes such a row of tiles into ``res`` ``(H, W, C)``. A per-pixel
    ``draw`` sees an image of ``th`` rows; with ``th`` and ``tw`` even its 2 x 2 quads are
    those of each tile. Side by side rather than one below the other, the draw's loops run
    along rows of ``group tw`` elements (the 1080p decal 1.02-1.06x, bit for bit,
    docs/performance.md#culled-tiles).

    The flags come from one reduction before the loop (:func:`tile_flags`) and the flagged
    tiles' indices from one compaction of them (``jnp.nonzero``; the last group is filled up
    with the last flagged tile, drawn again to the same values). A ``lax.scan`` over the
    groups, each step a ``lax.cond`` (taken while flagged tiles are left): its branch cuts
    the group's inputs, draws and writes the tiles in place. One tile a step cost the 1080p
    decal a loop step and about 15 kernel launches of 1,024 elements per tile, each split
    over the two cores, for every one of the 2,040 tiles; groups of 8 over the flagged
    tiles only, with the decal's texture read by taps (its block gathers slow down in the
    larger loops), are 1.6x faster (docs/performance.md#culled-tiles). Under
    ``vmap`` the flags are one set for the batch (:func:`union_of_batch`), so ``draw`` must
    leave an item's ``res`` unchanged where its own mask does not need a tile, and give the
    same values where an edge tile overlapping its neighbour (or a repeated tile) draws a
    pixel twice. The SDF decals' and the texture layers' culling."""
    starts, th, tw = tile_starts(*mask.shape, tile)
    flags = union_of_batch(tile_flags(mask, starts, th, tw))
    if everywhere is not None:
        flags = flags | union_of_batch(jnp.asarray(everywhere))
    n = starts.shape[0]
    k = min(group, n)
    steps = -(-n // k)
    count = jnp.sum(flags, dtype=jnp.int32)
    (order,) = jnp.nonzero(flags, size=steps * k, fill_value=0)
    order = jnp.where(jnp.arange(steps * k) < count, order, order[jnp.maximum(count - 1, 0)])
    rows, cols = jnp.asarray(starts[:, 0])[order], jnp.asarray(starts[:, 1])[order]

    def step(res, s):
        r, c = lax.dynamic_slice(rows, (s * k,), (k,)), lax.dynamic_slice(cols, (s * k,), (k,))

        def cut(x):
            return None if x is None else jnp.concatenate([cut_tile(x, r[j], c[j], th, tw) for j in range(k)], axis=1)

        def put(res, v):
            for j in range(k):
                res = lax.dynamic_update_slice(res, v[:, j * tw : (j + 1) * tw], (r[j], c[j], 0))
            return res

        return lax.cond(s * k < count, lambda res: draw(res, cut, put), lambda res: res, res), None

    return lax.scan(step, init, jnp.arange(steps, dtype=jnp.int32))[0]
