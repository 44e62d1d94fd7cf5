""":func:`render_frame` over a batch of frames and/or parameter sets: chunked ``vmap``, a host or
device loop, sharding over a mesh and ``jax.distributed`` (docs/design.md#pipeline,
docs/performance.md#batches).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks
from jaxfx.pipeline.config import PipelineConfig
from jaxfx.pipeline.frame import Frame
from jaxfx.pipeline.params import PipelineParams, default_params
from jaxfx.pipeline.render import render_frame
from jaxfx.xla import compute_jit

__all__ = [
    "render_batch",
]


def _frame_split(frames: Frame) -> tuple[Any, int]:
    """The bool tree of a batched Frame's leaves that carry the batch axis (the camera's only
    when it is batched, e.g. an orbit) and the batch size."""
    fn = "render_batch"
    if frames.depth.ndim != 3:
        raise ValueError(f"{fn}: frames.depth must be (N, H, W) (stack_frames), got shape {frames.depth.shape}")
    n = frames.depth.shape[0]
    cam_batched = np.ndim(frames.camera.eye) == 2
    batched = jax.tree_util.tree_map(lambda _: True, frames)
    batched = eqx.tree_at(lambda f: f.camera, batched, jax.tree_util.tree_map(lambda _: cam_batched, frames.camera))
    for x, b in zip(jax.tree_util.tree_leaves(frames), jax.tree_util.tree_leaves(batched), strict=True):
        if b and np.shape(x)[:1] != (n,):
            raise ValueError(
                f"{fn}: every batched frame array must have the batch size {n} first, got shape {np.shape(x)}"
            )
    return batched, n


def _pad(x: jax.Array, n: int, total: int) -> jax.Array:
    """``x`` with its leading axis of ``n`` padded to ``total`` by repeating the last entry."""
    if total == n:
        return x
    return jnp.concatenate([x, jnp.repeat(x[-1:], total - n, axis=0)])


def render_batch(
    frames: Frame,
    config: PipelineConfig,
    params: PipelineParams | None = None,
    materials: Any = None,
    *,
    batch_params: bool = False,
    batch_frames: bool = True,
    chunk_size: int | None = None,
    loop: str = "host",
    mesh: jax.sharding.Mesh | None = None,
) -> dict[str, jax.Array]:
    """:func:`render_frame` over a batch: ``jax.vmap`` over frames and/or parameter sets, one
    compilation for the batch (docs/performance.md#batches).

    The batch is cut into chunks of ``chunk_size`` items (the last one padded), each chunk
    vmapped (a chunk of 1 is the single-frame program itself), and the chunks run one after
    another: ``loop="host"`` (default) calls the one compiled chunk program from Python per
    chunk; ``loop="device"`` runs them inside one program with ``lax.map``. Called inside your
    own ``jit`` (its inputs traced), the host loop runs as the device loop in the same chunks
    (a Python loop there would unroll into a program per chunk: 16 frames of 960x540 compiled
    as 16 copies). A chunk of 1 runs the single-frame program, not a ``vmap`` of one. Memory
    is bounded by one chunk's temporaries either way. The default chunk
    with the host loop is ``max(1, 16384 // (H W))`` frames: measured on CPU, a vmapped SSAO
    frame of 96 x 96 costs about 3x a single frame (its gathers become batched gathers, and
    ``lax.map`` adds to that), so frames of that size and up run one by one through the
    single-frame program, while small frames, where the per-call overhead dominates, are
    vmapped (docs/performance.md#batches). With a ``mesh`` the batch axis is sharded over the
    mesh's devices (its first axis): each device renders its share; results equal the unsharded
    run. Under ``jax.distributed`` (several processes, each with its devices) pass a mesh over
    ``jax.devices()`` and the same inputs on every process; the result is a global array, each
    process holding its devices' shards (gather with
    ``jax.experimental.multihost_utils.process_allgather``). Its programs are compiled with
    :data:`jaxfx.xla.COMPUTE_OPTIONS` (512-bit vectors where the CPU has AVX-512: the whole
    frame 1.18x faster there, no pass slower; docs/performance.md#cpu-features); jit
    :func:`render_frame` yourself with :func:`jaxfx.xla.compute_jit` for the same.

    Args:
      frames: a :class:`Frame` whose arrays have a leading batch axis (:func:`stack_frames`;
        the camera batched too, e.g. an orbit, or shared), or one frame when ``batch_frames``
        is False.
      config: the :class:`PipelineConfig` (static).
      params: :class:`PipelineParams`, batched on a leading axis when ``batch_params``; None:
        :func:`default_params` of ``config``, built inside the compiled program (its constants
        known while tracing, as in :func:`render_frame`).
      materials: as for :func:`render_frame` (shared by the batch).
      batch_params: params leaves carry the batch axis (N parameter sets).
      batch_frames: frames carry the batch axis (default). With both, item i pairs frame i with
        parameter set i.
      chunk_size: items per vmapped chunk (default ``max(1, 16384 // (H W))`` with
        ``loop="host"``, also inside a ``jit``; the whole batch with ``loop="device"``, per
        device with a mesh).
      loop: ``"host"`` or ``"device"`` (a mesh always uses ``"device"``).
      mesh: a ``jax.sharding.Mesh`` to shard the batch over (its first axis name).

    Returns:
      dict: each output of ``config.outputs`` with a leading batch axis ``(N, ...)``.

    Raises:
      ValueError: frames without a batch axis, batches of different sizes, a chunk size < 1,
        nothing batched.
    """
    fn = "render_batch"
    # params=None stays None: render_frame builds the defaults inside the program, where their
    # constants let integer exponents compile to multiplications (SSAO falloffs, the bilateral's
    # normal power; docs/performance.md#the-whole-frame). Batched defaults have no batch axis
    # (the check below says so).
    if params is None and batch_params:
        params = default_params(config) if isinstance(config, PipelineConfig) else None
    if not isinstance(frames, Frame):
        raise TypeError(f"{fn}: frames must be a jaxfx.pipeline.Frame (stack_frames), got {type(frames).__name__}")
    if not (batch_frames or batch_params):
        raise ValueError(f"{fn}: batch_frames and batch_params are both False: nothing to batch")
    sizes = []
    if batch_frames:
        sizes.append(_frame_split(frames)[1])
    if batch_params:
        leaves = jax.tree_util.tree_leaves(params)
        ns = {np.shape(x)[0] if np.ndim(x) else None for x in leaves}
        if len(ns) != 1 or None in ns:
            raise ValueError(f"{fn}: with batch_params every params leaf needs the same leading batch axis, got {ns}")
        sizes.append(ns.pop())
    if len(set(sizes)) != 1:
        raise ValueError(f"{fn}: frames hold {sizes[0]} items but params {sizes[1]}: batch sizes must match")
    n = sizes[0]
    _checks.check_choice(fn, "loop", loop, ("host", "device"))
    n_dev = 1 if mesh is None else int(mesh.devices.shape[0])
    # inside a caller's jit a Python loop would be unrolled into one program per chunk (16
    # frames of 960x540: 16 copies of the frame, compiled for a minute): loop on the device,
    # in the host loop's chunks
    traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves((frames, params, materials)))
    if chunk_size is None:
        h, w = frames.shape
        host_chunk = max(1, 16384 // (h * w))
        chunk_size = host_chunk if (loop == "host" and mesh is None) else -(-n // n_dev)
    if mesh is not None or traced:
        loop = "device"
    chunk = _checks.check_positive_int(fn, "chunk_size", chunk_size)
    if loop == "host":
        return _host_loop(frames, config, params, materials, batch_frames, batch_params, min(chunk, n), n)
    per = chunk * n_dev
    total = -(-n // per) * per
    run = _batch_program(config, batch_frames, batch_params, chunk, n_dev, total, n, mesh)
    if mesh is not None and not all(d.process_index == jax.process_index() for d in mesh.devices.flat):
        frames, params, materials = _global_inputs(mesh, (frames, params, materials))
    return run(frames, params, materials)


def _over_items(item: Any, xs: tuple, size: int) -> Any:
    """``item`` over the leading axis (of ``size``) of every leaf of ``xs``: ``jax.vmap``, or
    for a single item the single-item program itself with the axis put back (a ``vmap`` of
    one would turn its gathers into batched gathers)."""
    if size == 1:
        return jax.tree_util.tree_map(lambda v: v[None], item(*jax.tree_util.tree_map(lambda x: x[0], xs)))
    return jax.vmap(item)(*xs)


def _sliceable(x: Any) -> Any:
    """A batched leaf as the host loop slices it: a CPU array as a numpy view of its memory
    (its slices are views too, and XLA:CPU takes aligned host memory as an argument without a
    copy), anything else as it is (a slice of a jax.Array is a copy: 25 MB per 960x540 frame)."""
    if isinstance(x, jax.Array) and x.is_fully_addressable and len(x.devices()) == 1:
        if next(iter(x.devices())).platform == "cpu":
            return np.asarray(x)
    return x


def _host_loop(frames, config, params, materials, batch_frames, batch_params, chunk, n):
    """The chunks one after another from Python, each through one compiled chunk program."""
    key = ("host", config, batch_frames, batch_params, chunk)
    if key not in _PROGRAMS:

        def chunk_fn(frames, params, materials):
            if batch_frames:
                batched, shared = eqx.partition(frames, _frame_split(frames)[0])
            else:
                batched, shared = None, frames
            p_b = params if batch_params else None

            def item(fb, pb):
                f = eqx.combine(fb, shared) if batch_frames else frames
                return render_frame(f, config, pb if batch_params else params, materials)

            return _over_items(item, (batched, p_b), chunk)

        _PROGRAMS[key] = compute_jit(chunk_fn)
    run = _PROGRAMS[key]
    if batch_frames:
        f_batched, f_shared = eqx.partition(frames, _frame_split(frames)[0])
        f_batched = jax.tree_util.tree_map(_sliceable, f_batched)
    if batch_params:
        params = jax.tree_util.tree_map(_sliceable, params)
    total = -(-n // chunk) * chunk
    outs = []
    for start in range(0, total, chunk):

        def piece(x, start=start):
            x = x[start : start + chunk]
            return x if x.shape[0] == chunk else _pad(x, x.shape[0], chunk)

        f = eqx.combine(jax.tree_util.tree_map(piece, f_batched), f_shared) if batch_frames else frames
        p = jax.tree_util.tree_map(piece, params) if batch_params else params
        outs.append(run(f, p, materials))
    return {k: jnp.concatenate([o[k] for o in outs])[:n] for k in outs[0]}


def _global_inputs(mesh, trees):
    """Replicated global arrays of every process's (identical) inputs, for a multi-process mesh."""
    rep = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())

    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return x
        host = np.asarray(x)
        return jax.make_array_from_callback(host.shape, rep, lambda idx: host[idx])

    return tuple(jax.tree_util.tree_map(one, t) for t in trees)


_PROGRAMS: dict[Any, Any] = {}


def _batch_program(config, batch_frames, batch_params, chunk, n_dev, total, n, mesh):
    """The jitted batch function (cached per static description)."""
    key = (config, batch_frames, batch_params, chunk, n_dev, total, n, mesh)
    if key in _PROGRAMS:
        return _PROGRAMS[key]
    axis = None if mesh is None else mesh.axis_names[0]
    per = chunk * n_dev
    steps = total // per
    P = jax.sharding.PartitionSpec

    def constrain(x, spec):
        if mesh is None:
            return x
        return jax.lax.with_sharding_constraint(x, jax.sharding.NamedSharding(mesh, spec))

    def split(x):
        # (n, ...) -> (steps, n_dev * chunk, ...): each step's items shared by the devices
        x = _pad(jnp.asarray(x), n, total).reshape((steps, per) + np.shape(x)[1:])
        return constrain(x, P(None, axis))

    def body(frames, params, materials):
        if batch_frames:
            f_batched, f_shared = eqx.partition(frames, _frame_split(frames)[0])
            f_batched = jax.tree_util.tree_map(split, f_batched)
        else:
            f_batched, f_shared = None, frames
        p_batched = jax.tree_util.tree_map(split, params) if batch_params else None

        def item(fb, pb):
            f = eqx.combine(fb, f_shared) if batch_frames else frames
            return render_frame(f, config, pb if batch_params else params, materials)

        def step(xs):
            return _over_items(item, xs, per)

        xs = (f_batched, p_batched)
        out = _over_items(lambda *x: step(x), xs, 1) if steps == 1 else jax.lax.map(step, xs)
        return {k: constrain(v.reshape((total,) + v.shape[2:]), P(axis))[:n] for k, v in out.items()}

    prog = compute_jit(body)
    _PROGRAMS[key] = prog
    return prog
