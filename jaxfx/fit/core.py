"""The fitting machinery: scenes with ground truth, the rendered residuals, the optimistix solve
with an influence check, annealed softness, 1-D searches and the exhaustive grid baseline
(docs/design.md#fitting, docs/references.md#fitting-with-optimistix).
"""

from __future__ import annotations

import dataclasses
import functools
import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from jaxfx.camera import Camera, with_resolution
from jaxfx.effects.paramfile import default_reach, to_world
from jaxfx.fit import space as sp
from jaxfx.io import read_npz, write_npz
from jaxfx.pipeline import Frame, PipelineConfig, default_params, render_frame
from jaxfx.scene.procedural import expand_scene_names

__all__ = [
    "FitFrame",
    "FitScene",
    "RenderSpec",
    "SOLVERS",
    "DENOISERS",
    "prepare_scene",
    "prepare_scenes",
    "with_ground_truth",
    "render",
    "pipeline_config",
    "pipeline_inputs",
    "Problem",
    "SolveResult",
    "result_name",
]

SOLVERS = ("levenberg_marquardt", "dogleg", "gauss_newton")
DENOISERS = ("none", "gaussian", "kernel", "bilateral")
_RESULT_NAMES = {int(item._value): name for name, item in optx.RESULTS._name_to_item.items()}


def result_name(result: Any) -> str:
    """The name of an optimistix result code.

    Args:
      result: an ``optx.RESULTS`` item (e.g. ``Solution.result``).

    Returns:
      ``"successful"``, ``"max_steps_reached"``, ``"nonlinear_max_steps_reached"``, ...

    Raises:
      KeyError: not a result code of this optimistix.
    """
    return _RESULT_NAMES[int(np.asarray(result._value))]


def _result_message(result: Any) -> str:
    msg = optx.RESULTS[result]
    return msg.splitlines()[0] if msg else "converged"


# ---------------------------------------------------------------------------------------
# scenes


class FitFrame(eqx.Module):
    """One frame's arrays for a fit (a pytree; no names, so frames of one size share programs).

    Fields: ``camera``; ``depth`` (H, W) linear view depth (inf = sky); ``normal`` (H, W, 3)
    view-space normals; ``gt`` (H, W) ground-truth visibility (masked pixels hold 1);
    ``weight`` (H, W) per-pixel residual weight, 0 where masked (sky, border band, NaN truth);
    ``reach`` () the ground truth's ray bound ``D`` (world units).
    """

    camera: Camera
    depth: jax.Array
    normal: jax.Array
    gt: jax.Array
    weight: jax.Array
    reach: jax.Array


@dataclasses.dataclass(frozen=True)
class FitScene:
    """A named :class:`FitFrame` with its bookkeeping: ``stderr`` (H, W) of the truth,
    ``valid`` (H, W) bool fitted pixels, ``nan_pixels`` hit pixels left out for a NaN truth."""

    name: str
    frame: FitFrame
    stderr: Any
    valid: Any
    nan_pixels: int

    @property
    def pixels(self) -> int:
        """Number of fitted (valid) pixels."""
        return int(np.sum(np.asarray(self.valid)))

    @property
    def stem(self) -> str:
        """The name made safe for a file name (``random:3`` -> ``random_3``)."""
        return _file_stem(self.name)


def _file_stem(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", name) or "scene"


def _weights(valid: np.ndarray, stderr: np.ndarray, weighting: str) -> np.ndarray:
    if weighting == "none":
        w = valid.astype(np.float64)
    else:
        # 1 / sqrt(floor^2 + stderr^2), mean 1 over the valid pixels; the floor keeps
        # unoccluded pixels (stderr 0) from dominating
        w = np.where(valid, 1.0 / np.sqrt(0.02**2 + np.square(stderr)), 0.0)
    n = max(int(valid.sum()), 1)
    return w / max(w.sum() / n, 1e-30)


def with_ground_truth(
    scene: FitScene, gt: Any, stderr: Any = None, *, border: int = 0, weighting: str = "none"
) -> FitScene:
    """``scene`` with another ground truth ``gt`` (H, W) (e.g. made by an estimator with known
    params). NaN pixels are masked and counted; ``stderr`` defaults to zeros.

    Args:
      scene: a :class:`FitScene`.
      gt: visibility (H, W), NaN allowed (masked).
      stderr: its standard error (H, W) or None.
      border: screen-border band in pixels left out of the fit.
      weighting: ``"none"`` or ``"stderr"`` (weights ``1/sqrt(0.02^2 + stderr^2)``).

    Returns:
      The new :class:`FitScene`.

    Raises:
      ValueError: ``gt`` of another shape, unknown weighting.
    """
    fr = scene.frame
    gt = np.asarray(gt, np.float64)
    if gt.shape != fr.depth.shape:
        raise ValueError(f"with_ground_truth: gt must be {fr.depth.shape}, got {gt.shape}")
    se = np.zeros_like(gt) if stderr is None else np.asarray(stderr, np.float64)
    return _make_scene(scene.name, fr.camera, fr.depth, fr.normal, gt, se, fr.reach, border, weighting)


def _make_scene(name, camera, depth, normal, gt, stderr, reach, border, weighting) -> FitScene:
    if weighting not in ("none", "stderr"):
        raise ValueError(f"prepare_scene: weighting must be 'none' or 'stderr', got {weighting!r}")
    dtype = jnp.asarray(depth).dtype
    d = np.asarray(depth)
    hit = np.isfinite(d) & (d > 0)
    bad = hit & ~np.isfinite(gt)
    valid = hit & ~bad
    if border > 0:
        band = np.zeros_like(valid)
        band[border:-border, border:-border] = True
        valid &= band
    w = _weights(valid, np.nan_to_num(stderr), weighting)
    frame = FitFrame(
        camera=camera,
        depth=jnp.asarray(depth),
        normal=jnp.asarray(normal),
        gt=jnp.asarray(np.where(valid, gt, 1.0), dtype),
        weight=jnp.asarray(w, dtype),
        reach=jnp.asarray(reach, dtype),
    )
    return FitScene(name, frame, np.where(valid, stderr, 0.0), valid, int(bad.sum()))


def _at_size(camera: Camera, size: tuple[int, int]) -> Camera:
    """``camera`` rendering ``size = (width, height)`` pixels, the same pose and vertical field of
    view (:func:`~jaxfx.camera.with_resolution` where the aspect stays, which it checks)."""
    w, h = int(size[0]), int(size[1])
    if w < 1 or h < 1 or abs(w / h - camera.aspect) <= 1e-9 * camera.aspect:
        return with_resolution(camera, w, h)  # its checks of the sizes
    return dataclasses.replace(camera, width=w, height=h)


def prepare_scene(
    scene: Any,
    *,
    size: tuple[int, int] | None = (128, 128),
    reach: float | None = None,
    gt_samples: int = 256,
    seed: int | None = None,
    border: int | None = None,
    weighting: str = "none",
    dtype: Any = None,
    name: str | None = None,
    cache: Any = None,
) -> FitScene:
    """Trace a scene's G-buffer and its ground truth bounded at the reach ``D``.

    Args:
      scene: a built-in scene name, a procedural ``random:N``, a JSON path or a
        :class:`jaxfx.scene.Scene`.
      size: ``(width, height)`` to render at (None: the scene's own). Another aspect than the
        camera's keeps its vertical field of view (the horizontal one follows, as
        ``jaxfx demo --width/--height``), so scenes of any aspect fit together at one size.
      reach: ``D`` in world units; default the scene's ``ao.max_distance``, else 0.15 x the
        median hit depth.
      gt_samples: rays per pixel of the ground truth.
      seed: PRNG seed (default the scene's ``ao.seed``).
      border: screen-border band left out, pixels (default ``min(H, W) // 16``).
      weighting: ``"none"`` or ``"stderr"`` (see :func:`with_ground_truth`).
      dtype: float dtype of the scene (default float32).
      name: the scene's name in reports (default the built-in name or file stem).
      cache: a directory where the ground truth is stored and looked up (npz per scene, size,
        reach, samples, seed and dtype), or None.

    Returns:
      A :class:`FitScene`.

    Raises:
      ValueError: invalid scene or options (from :mod:`jaxfx.scene`).
    """
    from jaxfx.scene import Scene, ambient_occlusion, gbuffer, load_scene

    if isinstance(scene, Scene):
        sc, label = scene, name or "scene"
    else:
        sc, label = load_scene(scene, dtype=dtype), name or str(scene).rsplit("/", 1)[-1].removesuffix(".json")
    if size is not None:
        sc = eqx.tree_at(lambda s: s.camera, sc, _at_size(sc.camera, size))
    gb = gbuffer(sc)
    d = np.asarray(gb.depth)
    hit = np.isfinite(d) & (d > 0)
    if reach is None:
        reach = default_reach(d[hit], sc.ao.max_distance)
    seed = sc.ao.seed if seed is None else seed
    cached = None
    if cache is not None:
        h, w = sc.camera.shape
        key = f"{_file_stem(label)}_{w}x{h}_D{float(reach):.6g}_n{gt_samples}_s{seed}_{np.dtype(sc.dtype).name}"
        cached = Path(cache) / f"{key}.npz"
    if cached is not None and cached.exists():
        z = read_npz(cached)
        gt, se = z["gt"], z["stderr"]
    else:
        gt, se = ambient_occlusion(jax.random.key(seed), sc, gb, samples=gt_samples, max_distance=float(reach))
        if cached is not None:
            cached.parent.mkdir(parents=True, exist_ok=True)
            write_npz(cached, gt=np.asarray(gt), stderr=np.asarray(se))
    h, w = sc.camera.shape
    band = max(1, min(h, w) // 16) if border is None else border
    return _make_scene(
        label,
        sc.camera,
        gb.depth,
        gb.normal,
        np.asarray(gt, np.float64),
        np.asarray(se, np.float64),
        reach,
        band,
        weighting,
    )


def prepare_scenes(scenes: Sequence[Any], **kwargs: Any) -> list[FitScene]:
    """:func:`prepare_scene` of each of ``scenes`` with the same keyword options.

    Args:
      scenes: names, paths or Scenes; ``random:A-B`` stands for the procedural scenes
        ``random:A`` .. ``random:B`` (:func:`jaxfx.scene.expand_scene_names`).
      kwargs: the options of :func:`prepare_scene`.

    Returns:
      The :class:`FitScene` s, in order.

    Raises:
      ValueError: as :func:`prepare_scene`, or a bad ``random:A-B`` range.
    """
    return [prepare_scene(s, **kwargs) for s in expand_scene_names(scenes)]


# ---------------------------------------------------------------------------------------
# rendering


@dataclasses.dataclass(frozen=True)
class RenderSpec:
    """What is rendered (static, hashable): ``estimator`` and its keyword ``options``
    (``(("samples", 8),)``), the ``denoise`` pass (one of :data:`DENOISERS`) and its
    ``denoise_radius`` (taps each side)."""

    estimator: str
    options: tuple[tuple[str, Any], ...] = ()
    denoise: str = "none"
    denoise_radius: int = 4


@functools.cache
def pipeline_config(spec: RenderSpec, *, smooth: bool = False) -> Any:
    """The :class:`jaxfx.pipeline.PipelineConfig` that renders ``spec``.

    Args:
      spec: the :class:`RenderSpec`.
      smooth: the smooth estimator with the traced ``params.ssao_softness``
        (``smooth_ssao``), else the hard one (the demo's program).

    Returns:
      The config: the estimator and its options, the denoiser and its radius, output ``"ao"``.

    Raises:
      ValueError: from :class:`~jaxfx.pipeline.PipelineConfig` (e.g. an unknown estimator).
    """
    return PipelineConfig(
        estimator=spec.estimator,
        ssao_options=spec.options,
        denoise=spec.denoise,
        denoise_radius=spec.denoise_radius,
        outputs=("ao",),
        smooth_ssao=smooth,
    )


def pipeline_inputs(spec: RenderSpec, frame: FitFrame, params: dict[str, Any], *, softness: Any = 0.0):
    """The pipeline's ``(Frame, PipelineConfig, PipelineParams)`` of a fit's frame and params.

    Args:
      spec: the :class:`RenderSpec`; frame: a :class:`FitFrame`; params: the params dict in
        reach units (see :func:`render`); softness: 0 (the Python number: the hard program) or
        the smooth estimator's softness (a number or scalar array: the smooth program).

    Returns:
      ``(frame, config, params)`` for :func:`jaxfx.pipeline.render_frame`: the SSAO params in
      world units (``frame.reach``), the denoiser's entries of ``params`` where present, the
      other fields :func:`jaxfx.pipeline.default_params`'.

    Raises:
      ValueError, TypeError: from the pipeline.
    """
    hard = isinstance(softness, (int, float)) and not isinstance(softness, bool) and softness == 0
    config = pipeline_config(spec, smooth=not hard)
    dt = frame.depth.dtype
    pp = default_params(config)
    changes: dict[str, Any] = {"ssao": to_world(params["ssao"], frame.reach)}
    for k in ("bilateral", "ao_kernel", "ao_sigma"):
        if k in params:
            changes[k] = params[k]
    if not hard:
        changes["ssao_softness"] = jnp.asarray(softness, dt)
    pp = dataclasses.replace(pp, **changes)
    fr = Frame(frame.depth, frame.normal, camera=frame.camera)
    return fr, config, pp


def render(spec: RenderSpec, frame: FitFrame, params: dict[str, Any], *, softness: Any = 0.0) -> jax.Array:
    """The AO image (H, W) of ``frame`` for params in reach units, rendered by
    :func:`jaxfx.pipeline.render_frame` itself (output ``"ao"``: the SSAO pass, then
    ``spec.denoise``). A nonzero or traced ``softness`` runs the smooth estimator with it as
    ``params.ssao_softness`` (``smooth_ssao``), so the annealed stages of a fit share one compiled
    program; the Python number 0 runs the hard program the demo runs.

    Args:
      spec: the :class:`RenderSpec`.
      frame: a :class:`FitFrame` (its ``reach`` turns the radius into world units).
      params: ``{"ssao": Module}`` plus ``"bilateral"`` (BilateralParams), ``"ao_kernel"``
        (half-kernel ``(r + 1,)``, positive) or ``"ao_sigma"`` as the denoiser needs.
      softness: the estimator's softness (0: hard), a number or scalar array.

    Returns:
      Visibility (H, W) in the frame's dtype.

    Raises:
      ValueError, TypeError: from the pipeline and the effects (e.g. params of another estimator).
    """
    return render_frame(*pipeline_inputs(spec, frame, params, softness=softness))["ao"]


# ---------------------------------------------------------------------------------------
# the solve


def _recorder_verbose(**kwargs: Any) -> None:
    """optimistix ``verbose`` callable: every step's numbers go to the host recorder."""
    keys = ("num_steps", "accepted_steps", "loss_this_step", "loss_last_accepted_step", "step_size")
    jax.debug.callback(_RECORD.push, *[kwargs[k][1] for k in keys], ordered=True)


class _Recorder:
    """Host-side sink of the per-step callbacks of the running solve."""

    def __init__(self) -> None:
        self.rows: list[dict[str, float]] = []
        self.sink: Callable[[dict[str, float]], None] | None = None

    def push(self, step, accepted, loss_eval, loss_acc, step_size) -> None:
        row = {
            "step": int(step) + 1,
            "accepted_steps": int(accepted),
            "loss_eval": float(loss_eval),
            "loss": float(loss_acc),
            "step_size": float(step_size),
        }
        self.rows.append(row)
        if self.sink is not None:
            self.sink(row)


_RECORD = _Recorder()


@functools.cache
def _solver(name: str, rtol: float, atol: float) -> Any:
    if name == "levenberg_marquardt":
        return optx.LevenbergMarquardt(rtol=rtol, atol=atol, verbose=_recorder_verbose)
    if name == "dogleg":
        return optx.Dogleg(rtol=rtol, atol=atol, verbose=_recorder_verbose)
    if name == "gauss_newton":
        return optx.GaussNewton(rtol=rtol, atol=atol, verbose=_recorder_verbose)
    raise ValueError(f"fit: solver must be one of {SOLVERS}, got {name!r}")


class _Args(eqx.Module):
    """Everything the residuals read that is not the fitted vector (arrays only: changing any
    of them reuses the compiled program)."""

    frames: tuple[FitFrame, ...]
    base: dict[str, Any]  # the params dict the fitted fields are written into
    y_fixed: jax.Array  # values of frozen / searched fields (unconstrained)
    free: jax.Array  # bool (n,)
    softness: jax.Array
    inv_scale: jax.Array  # 1 / (initial RMS): residuals O(1)
    residual_scale: jax.Array  # a user's extra factor (the stiff-case tests)


@dataclasses.dataclass(frozen=True)
class SolveResult:
    """One optimistix solve: ``y`` (n,) numpy, ``result`` name, ``message``, ``steps``,
    ``success`` (result successful and ``y`` finite)."""

    y: np.ndarray
    result: str
    message: str
    steps: int
    success: bool


class Problem:
    """A fit problem: render ``spec`` on ``frames`` with params ``base`` whose ``space`` fields
    are fitted. Compiled programs (solve, Jacobian, losses) are built once per problem
    structure and shared by every problem of the same structure (sizes, spec, space, solver).

    Args:
      spec: :class:`RenderSpec`.
      space: the :class:`~jaxfx.fit.space.Space` of fitted fields.
      frames: the :class:`FitFrame` s fitted together (any sizes).
      base: the params dict (reach units) the fields are written into.
      solver: one of :data:`SOLVERS`; ``rtol``, ``atol``: its tolerances; ``max_steps``: cap.
      residual_scale: extra factor on the residuals (removed again by the normalisation).
    """

    def __init__(
        self,
        spec: RenderSpec,
        space: sp.Space,
        frames: Sequence[FitFrame],
        base: dict[str, Any],
        *,
        solver: str = "levenberg_marquardt",
        rtol: float = 1e-5,
        atol: float = 1e-6,
        max_steps: int = 40,
        residual_scale: float = 1.0,
    ):
        if solver not in SOLVERS:
            raise ValueError(f"fit: solver must be one of {SOLVERS}, got {solver!r}")
        self.spec, self.space, self.frames, self.base = spec, space, tuple(frames), base
        self.solver, self.rtol, self.atol, self.max_steps = solver, float(rtol), float(atol), int(max_steps)
        self.dtype = self.frames[0].depth.dtype
        self.residual_scale = residual_scale

    # --- arrays -----------------------------------------------------------------------
    def args(self, y_fixed: Any, free: Any, softness: float, inv_scale: float = 1.0) -> _Args:
        """The solver's ``args`` (arrays of the problem's dtype)."""
        dt = self.dtype
        return _Args(
            self.frames,
            jax.tree_util.tree_map(lambda x: jnp.asarray(x, dt), self.base),
            jnp.asarray(y_fixed, dt),
            jnp.asarray(free, bool),
            jnp.asarray(softness, dt),
            jnp.asarray(inv_scale, dt),
            jnp.asarray(self.residual_scale, dt),
        )

    def params_of(self, y: Any) -> dict[str, Any]:
        """The params dict (numpy scalars, reach units) of an unconstrained vector."""
        vals = self.space.decode(jnp.asarray(y, self.dtype))
        out = sp.apply(self.base, vals)
        return jax.tree_util.tree_map(lambda x: np.asarray(x), out)

    # --- compiled programs --------------------------------------------------------------
    def _key(self) -> tuple:
        shapes = tuple((f.camera.width, f.camera.height) for f in self.frames)
        treedef = jax.tree_util.tree_structure(self.base)
        return (self.spec, self.space, shapes, str(treedef), str(self.dtype))

    def solve(self, y0: Any, args: _Args, sink: Callable[[dict], None] | None = None) -> tuple[SolveResult, list]:
        """One ``optx.least_squares`` solve from ``y0`` (``throw=False``; the result inspected).

        Returns:
          ``(SolveResult, history rows)``; a non-finite ``y`` is a failure whatever the code.
        """
        fn = _solve_program(self._key() + (self.solver, self.rtol, self.atol, self.max_steps), self)
        _RECORD.rows, _RECORD.sink = [], sink
        try:
            y, result, steps = fn(jnp.asarray(y0, self.dtype), args)
            jax.block_until_ready(y)
        finally:
            _RECORD.sink = None
        rows = list(_RECORD.rows)
        y = np.asarray(y, np.float64)
        name = result_name(result)
        finite = bool(np.all(np.isfinite(y)))
        message = _result_message(result) if finite else "the solve produced non-finite parameters"
        return SolveResult(y, name, message, int(steps), finite and name == "successful"), rows

    def jacobian_norms(self, y: Any, args: _Args) -> np.ndarray:
        """Column norms (n,) of the residuals' Jacobian at ``y`` (``jax.jacfwd``)."""
        return np.asarray(_programs(self._key(), self)["jac"](jnp.asarray(y, self.dtype), args), np.float64)

    def losses(self, ys: Any, args: _Args) -> np.ndarray:
        """Mean-square residual (normalised units, hard estimator) of each row of ``ys`` (k, n): one compiled
        program evaluates :data:`BATCH` parameter sets at once (vmapped), called per chunk."""
        ys = np.asarray(ys, np.float64)
        k = ys.shape[0]
        pad = -k % BATCH
        ys = np.concatenate([ys, np.repeat(ys[:1], pad, axis=0)]) if pad else ys
        run = _programs(self._key(), self)["batch"]
        out = [run(jnp.asarray(ys[i : i + BATCH], self.dtype), args) for i in range(0, len(ys), BATCH)]
        return np.concatenate([np.asarray(o, np.float64) for o in out])[:k]

    def scene_rmse(self, y: Any, args: _Args) -> np.ndarray:
        """Per frame: the (weighted) masked RMSE of the rendered AO (hard) against the truth."""
        return np.asarray(_programs(self._key(), self)["rmse"](jnp.asarray(y, self.dtype), args)[0], np.float64)

    def loss(self, y: Any, args: _Args) -> float:
        """The hard loss of one vector ``y`` (as :meth:`losses`), from the same compiled program as
        :meth:`scene_rmse` (so a fit without scans or searches never builds the batch program)."""
        return float(_programs(self._key(), self)["rmse"](jnp.asarray(y, self.dtype), args)[1])


def _count(fr: FitFrame) -> jax.Array:
    return jnp.maximum(jnp.sum(fr.weight > 0).astype(fr.weight.dtype), 1.0)


def _render_all(spec: RenderSpec, frames: Sequence[FitFrame], params: dict[str, Any], softness: Any) -> list:
    """The AO of every frame: frames of one size go through one ``render_frame`` vmapped over
    them (the program's size and compile time do not grow with the frame count)."""
    groups: dict[tuple, list[int]] = {}
    for i, fr in enumerate(frames):
        groups.setdefault((fr.camera.width, fr.camera.height, str(fr.depth.dtype)), []).append(i)
    out: list = [None] * len(frames)
    for idx in groups.values():
        if len(idx) == 1:
            out[idx[0]] = render(spec, frames[idx[0]], params, softness=softness)
            continue
        stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *(frames[i] for i in idx))
        aos = jax.vmap(lambda fr: render(spec, fr, params, softness=softness))(stacked)
        for k, i in enumerate(idx):
            out[i] = aos[k]
    return out


def _residuals(
    spec: RenderSpec, space: sp.Space, y: jax.Array, a: _Args, *, hard: bool = False
) -> tuple[jax.Array, ...]:
    """Weighted residuals per frame: the smooth estimator at ``a.softness`` (the solve, the
    Jacobian), or with ``hard`` the hard program (the losses of scans, searches and the grid)."""
    y_full = jnp.where(a.free, y, a.y_fixed)
    params = sp.apply(a.base, space.decode(y_full))
    out = []
    n = len(a.frames)
    aos = _render_all(spec, a.frames, params, 0.0 if hard else a.softness)
    for fr, ao in zip(a.frames, aos, strict=True):
        w = fr.weight * (a.inv_scale * a.residual_scale * jax.lax.rsqrt(_count(fr) * n))
        out.append(jnp.where(fr.weight > 0, (ao - fr.gt) * w, 0.0))
    return tuple(out)


def _frame_rmse(spec: RenderSpec, space: sp.Space, y: jax.Array, a: _Args) -> tuple[jax.Array, jax.Array]:
    """Per frame the (weighted) masked RMSE ``(F,)``, and the loss (sum of squared residuals) of
    the same hard render ``()``."""
    y_full = jnp.where(a.free, y, a.y_fixed)
    params = sp.apply(a.base, space.decode(y_full))
    out, loss = [], 0.0
    n = len(a.frames)
    aos = _render_all(spec, a.frames, params, 0.0)  # the hard program (the demo's)
    for fr, ao in zip(a.frames, aos, strict=True):
        e = jnp.where(fr.weight > 0, jnp.square(ao - fr.gt) * fr.weight, 0.0)
        out.append(jnp.sqrt(jnp.sum(e) / _count(fr)))
        w = fr.weight * (a.inv_scale * a.residual_scale * jax.lax.rsqrt(_count(fr) * n))
        loss = loss + jnp.sum(jnp.square(jnp.where(fr.weight > 0, (ao - fr.gt) * w, 0.0)))
    return jnp.stack(out), loss


_PROGRAMS: dict[tuple, dict[str, Any]] = {}
BATCH = 16  # parameter sets evaluated together (vmapped) by the batch program


def _programs(key: tuple, problem: Problem) -> dict[str, Any]:
    """The compiled programs of a problem structure (built once, then shared)."""
    if key in _PROGRAMS:
        return _PROGRAMS[key]
    spec, space = problem.spec, problem.space

    def residuals(y, a):
        return _residuals(spec, space, y, a)

    def jac(y, a):
        j = jax.jacfwd(residuals)(y, a)
        return jnp.sqrt(sum(jnp.sum(jnp.square(c), axis=(0, 1)) for c in j))

    def loss(y, a):  # hard: scans, searches, the grid and the normalisation score the demo's program
        return sum(jnp.sum(jnp.square(r)) for r in _residuals(spec, space, y, a, hard=True))

    def batch(ys, a):
        return jax.vmap(loss, in_axes=(0, None))(ys, a)

    progs = {
        "jac": jax.jit(jac),
        "batch": jax.jit(batch),
        "rmse": jax.jit(lambda y, a: _frame_rmse(spec, space, y, a)),
    }
    _PROGRAMS[key] = progs
    return progs


def _solve_program(key: tuple, problem: Problem) -> Any:
    """The compiled ``optx.least_squares`` solve of a problem structure and solver settings."""
    if key in _PROGRAMS:
        return _PROGRAMS[key]["solve"]
    solver = _solver(problem.solver, problem.rtol, problem.atol)
    max_steps, spec, space = problem.max_steps, problem.spec, problem.space

    def residuals(y, a):
        return _residuals(spec, space, y, a)

    def solve(y0, a):
        sol = optx.least_squares(residuals, solver, y0, a, max_steps=max_steps, throw=False)
        return sol.value, sol.result, sol.stats["num_steps"]

    _PROGRAMS[key] = {"solve": jax.jit(solve)}
    return _PROGRAMS[key]["solve"]


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """Run ``fn`` and time it.

    Args:
      fn: a function of no arguments.

    Returns:
      ``(fn(), seconds)``, the result blocked on (``jax.block_until_ready``).

    Raises:
      Whatever ``fn`` raises.
    """
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t0


__all__ += ["timed"]
