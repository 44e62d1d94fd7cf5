"""``fit_ssao``, ``fit_denoiser``, ``fit_joint`` and the exhaustive ``grid_search`` baseline
(docs/design.md#fitting, docs/references.md#fitting-with-optimistix)."""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

from jaxfx.effects import paramfile
from jaxfx.effects.bilateral import BilateralParams
from jaxfx.fit import space as sp
from jaxfx.fit.core import FitScene, Problem, RenderSpec

__all__ = [
    "FitResult",
    "GridResult",
    "DEFAULT_ANNEAL",
    "DEFAULT_OPTIONS",
    "fit_ssao",
    "fit_denoiser",
    "fit_joint",
    "grid_search",
    "default_grid",
    "evaluate",
    "gaussian_half_kernel",
]

DEFAULT_ANNEAL = (0.1, 0.03, 0.01)
# sample counts of the fits (the estimators' own defaults, hbao and gtao a little lighter)
DEFAULT_OPTIONS = {
    "crytek": (("samples", 16),),
    "hemisphere": (("samples", 16),),
    "sao": (("samples", 11),),
    "hbao": (("directions", 8), ("steps", 6)),
    "gtao": (("slices", 3), ("steps", 3)),
}
_INFLUENCE = 1e-6  # a Jacobian column below this fraction of the largest is "no influence"


@dataclasses.dataclass
class FitResult:
    """What a fit returns.

    Attributes:
      estimator: the SSAO estimator.
      params: fitted params dict in reach units: ``"ssao"`` (the estimator's Module) and, for
        denoiser fits, ``"ao_kernel"`` (half-kernel ``(r + 1,)``) or ``"bilateral"``.
      start: the start params dict.
      fields: the fitted fields' paths; ``frozen``: those frozen for no influence;
      influence: ``{path: Jacobian column norm / largest}`` at the start.
      searched: ``{path: (before, after, [(value, rmse), ...])}`` of the 1-D searched fields.
      loss_before, loss_after: masked RMSE (hard estimator, over the fitted scenes: root of the
        mean of per-scene mean squares).
      steps: solver steps, all stages. result: the last stage's optimistix result name;
      message: a sentence; success: the last stage successful, every solve finite, loss lowered.
      stages: per anneal stage ``{"softness", "steps", "result", "rmse_hard"}``.
      history: per solver step ``{"stage", "step", "rmse", "rmse_eval", "step_size"}``.
      per_scene: ``{name: {"split": "fit"|"holdout", "before", "after", "pixels", "nan_pixels"}}``.
      nan_pixels: fitted-scene pixels masked for a NaN truth.
      wall_time: seconds (compiles included); spec: the :class:`RenderSpec`.
    """

    estimator: str
    params: dict[str, Any]
    start: dict[str, Any]
    fields: tuple[str, ...]
    frozen: tuple[str, ...]
    influence: dict[str, float]
    searched: dict[str, Any]
    loss_before: float
    loss_after: float
    steps: int
    result: str
    message: str
    success: bool
    stages: list[dict[str, Any]]
    history: list[dict[str, Any]]
    per_scene: dict[str, dict[str, Any]]
    nan_pixels: int
    wall_time: float
    spec: RenderSpec

    def holdout_rmse(self, which: str = "after") -> float:
        """Root mean square over the held-out scenes of their RMSE (``which``: before/after)."""
        v = [s[which] for s in self.per_scene.values() if s["split"] == "holdout"]
        return float(math.sqrt(np.mean(np.square(v)))) if v else float("nan")

    def summary(self) -> dict[str, Any]:
        """JSON-ready notes (stored under ``"fit"`` in a params file)."""
        return {
            "fields": list(self.fields),
            "frozen": list(self.frozen),
            "loss_before": self.loss_before,
            "loss_after": self.loss_after,
            "holdout_before": self.holdout_rmse("before"),
            "holdout_after": self.holdout_rmse("after"),
            "steps": self.steps,
            "result": self.result,
            "success": self.success,
            "wall_time_s": round(self.wall_time, 2),
            "options": [list(o) for o in self.spec.options],
            "per_scene": self.per_scene,
        }

    def save(self, path: Any, *, notes: dict[str, Any] | None = None) -> Any:
        """Write the fitted params as a params file (:func:`jaxfx.effects.paramfile.save_params`)."""
        kernel = self.params.get("ao_kernel")
        return paramfile.save_params(
            path,
            self.estimator,
            self.params["ssao"],
            bilateral=self.params.get("bilateral") if self.spec.denoise == "bilateral" else None,
            ao_kernel=None if kernel is None or self.spec.denoise != "kernel" else np.abs(kernel),
            fit=self.summary() | (notes or {}),
        )


def _rms(v: Sequence[float]) -> float:
    return float(math.sqrt(np.mean(np.square(np.asarray(v, np.float64))))) if len(v) else float("nan")


def _check_scenes(fn: str, scenes: Any, what: str) -> list[FitScene]:
    scenes = list(scenes)
    for s in scenes:
        if not isinstance(s, FitScene):
            raise TypeError(f"{fn}: {what} must be FitScene s (jaxfx.fit.prepare_scene), got {type(s).__name__}")
    return scenes


def evaluate(spec: RenderSpec, params: dict[str, Any], scenes: Sequence[FitScene]) -> dict[str, float]:
    """Masked RMSE (hard estimator) of ``params`` (reach units) on each scene.

    Args:
      spec: what is rendered; params: the params dict; scenes: :class:`FitScene` s.

    Returns:
      ``{name: rmse}`` (weighted when the scenes were prepared with ``weighting="stderr"``).

    Raises:
      TypeError: scenes that are not FitScene s.
    """
    out = {}
    for s in _check_scenes("evaluate", scenes, "scenes"):
        prob = Problem(spec, sp.Space(()), [s.frame], params)
        out[s.name] = float(prob.scene_rmse(np.zeros(0), prob.args(np.zeros(0), np.zeros(0, bool), 0.0))[0])
    return out


def _fit(
    fn: str,
    spec: RenderSpec,
    space: sp.Space,
    base: dict[str, Any],
    scenes: Any,
    holdout: Any,
    *,
    anneal: Sequence[float],
    solver: str,
    max_steps: int,
    rtol: float,
    atol: float,
    search: bool,
    residual_scale: float,
    progress: Callable[[str], None] | None,
    hold: Sequence[str] = (),
    radius_scan: bool = False,
    polish: bool = False,
) -> FitResult:
    t0 = time.perf_counter()
    scenes = _check_scenes(fn, scenes, "scenes")
    holdout = _check_scenes(fn, holdout, "holdout")
    if not scenes:
        raise ValueError(f"{fn}: scenes must hold at least one FitScene, got none")
    anneal = tuple(float(s) for s in anneal) or (0.0,)
    if any(not (s >= 0 and math.isfinite(s)) for s in anneal):
        raise ValueError(f"{fn}: anneal must be softness values >= 0, got {anneal}")
    names = space.names
    nan_pixels = sum(s.nan_pixels for s in scenes)
    say = progress or (lambda _line: None)
    problem = Problem(
        spec,
        space,
        [s.frame for s in scenes],
        base,
        solver=solver,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        residual_scale=residual_scale,
    )
    y0 = space.encode(sp.values_of(space, base))
    n = len(names)
    is_search = np.array([f.search for f in space.fields], bool)
    unknown = sorted(set(hold) - set(names))
    if unknown:
        raise ValueError(f"{fn}: hold names {unknown}, which are not fitted fields {list(names)}")
    held = np.array([k in hold for k in names], bool)
    free = ~is_search & ~held  # searched (or, without search, held) fields are not gradient-fitted
    is_search = is_search & ~held
    all_free = np.ones(n, bool)
    hard0 = problem.args(y0, all_free, 0.0)

    def rmse_all(y: np.ndarray) -> list[float]:
        return [float(v) for v in problem.scene_rmse(y, hard0)]

    before = rmse_all(y0)
    loss_before = _rms(before)
    empty = [s.name for s in scenes if s.pixels == 0]
    gt_max_occ = max(float(np.max(np.where(np.asarray(s.valid), 1.0 - np.asarray(s.frame.gt), 0.0))) for s in scenes)

    start_vals = sp.values_of(space, base)

    def exact(y: np.ndarray) -> dict[str, Any]:
        # fields that did not move keep their start values bit for bit (no encode/decode round trip)
        vals = {k: float(v) for k, v in space.decode(np.asarray(y, np.float64)).items()}
        same = {f.path: bool(y[i] == y0[i]) for i, f in enumerate(space.fields)}
        for f in space.fields:
            if same[f.path] and (f.kind != "below" or same[f.other]):
                vals[f.path] = start_vals[f.path]
        dt = problem.dtype
        out = sp.apply(base, {k: np.asarray(v, dt) for k, v in vals.items()})
        return jax.tree_util.tree_map(lambda x: np.asarray(x, dt), out)

    def finish(y, steps, result, message, success, stages, history, frozen, influence, searched):
        params = exact(y)
        after = rmse_all(y)
        per = {}
        for s, b, a in zip(scenes, before, after, strict=True):
            per[s.name] = {"split": "fit", "before": b, "after": a, "pixels": s.pixels, "nan_pixels": s.nan_pixels}
        for s in holdout:
            pb = Problem(spec, space, [s.frame], base)
            args = pb.args(y0, all_free, 0.0)
            per[s.name] = {
                "split": "holdout",
                "before": float(pb.scene_rmse(y0, args)[0]),
                "after": float(pb.scene_rmse(y, args)[0]),
                "pixels": s.pixels,
                "nan_pixels": s.nan_pixels,
            }
        return FitResult(
            estimator=spec.estimator,
            params=params,
            start=exact(y0),
            fields=names,
            frozen=tuple(frozen),
            influence=influence,
            searched=searched,
            loss_before=loss_before,
            loss_after=_rms(after),
            steps=steps,
            result=result,
            message=message,
            success=success,
            stages=stages,
            history=history,
            per_scene=per,
            nan_pixels=nan_pixels,
            wall_time=time.perf_counter() - t0,
            spec=spec,
        )

    if nan_pixels:
        say(f"{fn}: {nan_pixels} hit pixels with a NaN ground truth are masked")
    if empty or gt_max_occ <= 0.0:
        why = (
            f"scene(s) {empty} have no fitted pixels"
            if empty
            else "the ground truth is 1 (unoccluded) at every fitted pixel"
        )
        msg = f"nothing to fit: {why}; the start params are returned unchanged"
        say(f"{fn}: {msg}")
        return finish(y0, 0, "nothing_to_fit", msg, False, [], [], (), {}, {})

    y = y0.copy()
    # a coarse scan of the radius (factors 2^-7 .. 2^7 of the start, hard loss) first: the
    # gradient cannot find a radius far off (samples off-screen or inside one pixel)
    scan = {}
    ir = names.index("ssao.radius") if "ssao.radius" in names else -1
    if radius_scan and ir >= 0 and not held[ir] and space.fields[ir].kind == "log":
        ys = np.repeat(y0[None], 16, axis=0)
        ys[1:, ir] = y0[ir] + np.log(2.0) * np.linspace(-7.0, 7.0, 15)
        losses = problem.losses(ys, hard0)
        j = int(np.argmin(losses))
        scan = {"ssao.radius": [(float(np.exp(v[ir])), math.sqrt(max(x, 0))) for v, x in zip(ys, losses, strict=True)]}
        if j > 0:
            y = ys[j].copy()
            say(f"{fn}: radius scan: {math.exp(y0[ir]):.4g} -> {math.exp(y[ir]):.4g} (rmse {math.sqrt(losses[j]):.5f})")

    # influence check at the start, with the first (softest) stage's softness
    norms = problem.jacobian_norms(y, problem.args(y, all_free, anneal[0]))
    finite = np.isfinite(norms)
    top = float(np.max(np.where(finite & free, norms, 0.0))) if np.any(free) else 0.0
    rel = np.where(finite, norms / top, 0.0) if top > 0 else np.zeros(n)
    influence = {k: float(r) for k, r in zip(names, rel, strict=True)}
    dead = free & ~(rel > _INFLUENCE)
    frozen = [names[i] for i in np.flatnonzero(dead)]
    free = free & ~dead
    if frozen:
        say(f"{fn}: no influence on the residuals at the start, frozen: {', '.join(frozen)}")
    if not np.any(free) and not (search and np.any(is_search)):
        msg = "no parameter influences the residuals: nothing was fitted"
        return finish(y0, 0, "no_influence", msg, False, [], [], frozen, influence, {})

    # normalise: the start's residuals have unit mean square in every stage
    l0 = float(problem.losses(y[None], problem.args(y, all_free, anneal[0]))[0])
    inv_scale = 1.0 / math.sqrt(l0) if l0 > 0 and math.isfinite(l0) else 1.0

    stages, history, steps, result, message, ok = [], [], 0, "successful", "converged", True
    if np.any(free):
        for k, soft in enumerate(anneal):
            args = problem.args(y, free, soft, inv_scale)
            scale = 1.0 / inv_scale / max(abs(residual_scale), 1e-300)

            def sink(row, k=k, scale=scale, soft=soft):
                rme = math.sqrt(max(2 * row["loss_eval"], 0)) * scale
                # the first step has no accepted point yet: its trial is the start
                rm = rme if row["step"] == 1 else math.sqrt(max(2 * row["loss"], 0)) * scale
                say(
                    f"stage {k + 1}/{len(anneal)} softness {soft:g} step {row['step']:3d}: rmse {rm:.5f} "
                    f"(trial {rme:.5f}) step size {row['step_size']:.3g}"
                )
                history.append(
                    {"stage": k, "step": row["step"], "rmse": rm, "rmse_eval": rme, "step_size": row["step_size"]}
                )

            res, _ = problem.solve(y, args, sink)
            steps += res.steps
            if np.all(np.isfinite(res.y)):
                y = np.where(free, res.y, y)
            hard = _rms(rmse_all(y))
            stages.append({"softness": soft, "steps": res.steps, "result": res.result, "rmse_hard": hard})
            say(
                f"stage {k + 1}/{len(anneal)} softness {soft:g}: {res.result} after {res.steps} steps, "
                f"hard rmse {hard:.5f}"
            )
            result, message = res.result, res.message
            # an earlier stage may stop at max_steps (the next, harder one goes on from there);
            # the last stage's code decides, and any non-finite solve is a failure
            ok = res.success if k == len(anneal) - 1 else ok
            if not np.all(np.isfinite(res.y)):
                ok, message = False, f"stage {k + 1}: {res.message}; the last finite parameters are kept"
                break

    searched: dict[str, Any] = {}
    if search:
        for i in np.flatnonzero(is_search):
            f = space.fields[i]
            vals = sp.values_of(space, problem.params_of(y))
            v = vals[f.path]
            cand = np.unique(np.clip(np.concatenate([[v], v * 2.0 ** np.linspace(-1, 1, 9)]), f.lo, f.hi))
            ys = []
            for c in cand:
                yc = space.encode(vals | {f.path: float(c)})
                yc[:i] = y[:i]  # keep the other fields exactly as fitted
                yc[i + 1 :] = y[i + 1 :]
                ys.append(yc)
            losses = problem.losses(np.stack(ys), hard0)
            j = int(np.argmin(losses))
            here = int(np.argmin(np.abs(cand - v)))
            if losses[j] < losses[here]:  # else the fitted vector stays exactly as it was
                y = ys[j]
            else:
                j = here
            searched[f.path] = (
                float(v),
                float(cand[j]),
                [(float(c), math.sqrt(max(x, 0))) for c, x in zip(cand, losses, strict=True)],
            )
            say(
                f"{fn}: 1-D search of {f.path}: {v:.4g} -> {cand[j]:.4g} (hard rmse {math.sqrt(max(losses[j], 0)):.5f})"
            )

    if polish and np.any(free):
        # the soft surrogate's minimum is not the hard one's: one sweep of bounded 1-D searches
        # of every gradient-fitted field on the hard loss (16 values each, one batch program call)
        for i in np.flatnonzero(free):
            f = space.fields[i]
            ys = np.repeat(y[None], 16, axis=0)
            ys[1:, i] = y[i] + np.linspace(-1.5, 1.5, 15) * (0.35 if f.kind == "log" else 1.0)
            losses = problem.losses(ys, hard0)
            j = int(np.argmin(losses))
            if j > 0 and losses[j] < losses[0]:
                y = ys[j].copy()
        say(f"{fn}: hard 1-D polish: rmse {_rms(rmse_all(y)):.5f}")
    after = _rms(rmse_all(y))
    if not after < loss_before:
        message = (
            f"{message}; the fit did not lower the hard loss ({loss_before:.5f} -> {after:.5f}): start params kept"
        )
        y, ok = y0, False
    searched.update({f"{k} (scan, then fitted)": (v[0][0], float(np.exp(y[ir])), v) for k, v in scan.items()})
    say(f"{fn}: rmse {loss_before:.5f} -> {min(after, loss_before):.5f}, {steps} steps, {result}")
    return finish(y, steps, result, message, ok, stages, history, frozen, influence, searched)


def fit_ssao(
    scenes: Sequence[FitScene],
    *,
    estimator: str,
    holdout: Sequence[FitScene] = (),
    start: Any = None,
    options: Any = None,
    anneal: Sequence[float] = DEFAULT_ANNEAL,
    solver: str = "levenberg_marquardt",
    max_steps: int = 30,
    rtol: float = 1e-5,
    atol: float = 1e-6,
    search: bool = True,
    hold: Sequence[str] = (),
    radius_scan: bool = True,
    polish: bool = False,
    residual_scale: float = 1.0,
    progress: Callable[[str], None] | None = None,
) -> FitResult:
    """Fit an SSAO estimator's params (reach units) to the scenes' ray-traced ground truth.

    Levenberg-Marquardt (``optx.least_squares``, ``throw=False``) in the unconstrained space
    of :func:`jaxfx.fit.space.ssao_space`, one solve per softness of ``anneal`` (smooth toward
    hard), after a Jacobian check at the start that freezes fields without influence; fields
    without gradient are then found by a bounded 1-D search (hard loss); the result is
    evaluated with the hard estimator.

    Args:
      scenes: the fitted :class:`~jaxfx.fit.core.FitScene` s (any sizes).
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS`.
      holdout: scenes only evaluated (before / after).
      start: start params Module (reach units); default the published defaults at the reach
        (:func:`jaxfx.fit.space.default_reach_params`, gtao with final power 1).
      options: the estimator's keyword options (default :data:`DEFAULT_OPTIONS`), a dict or pairs.
      anneal: softness per stage (0 = the hard estimator).
      solver: ``"levenberg_marquardt"``, ``"dogleg"`` or ``"gauss_newton"``.
      max_steps: steps per stage; rtol, atol: the solver's tolerances.
      search: 1-D search the ``search`` fields (else they are held).
      hold: paths of fields held at the start value (e.g. ``("ssao.radius",)``); the
        compiled programs are the same as without.
      polish: after the fit, one sweep of bounded 1-D searches of every gradient-fitted field
        on the hard loss (16 values each, in the unconstrained space: log fields over
        ``x e^[-0.53, 0.53]``).
      radius_scan: before the gradient fit, scan the radius over factors ``2^-7 .. 2^7`` of
        the start (hard loss) and start from the best (a radius far off has no gradient).
      residual_scale: a factor on every residual (normalised away; for tests).
      progress: called with one line per solver step and stage.

    Returns:
      A :class:`FitResult`.

    Raises:
      ValueError: unknown estimator / solver, no scenes, bad anneal.
      TypeError: scenes that are not FitScene s.
    """
    from jaxfx.effects import ssao

    if estimator not in ssao.ESTIMATORS:
        raise ValueError(f"fit_ssao: estimator must be one of {ssao.ESTIMATORS}, got {estimator!r}")
    start = sp.default_reach_params(estimator) if start is None else start
    opts = DEFAULT_OPTIONS[estimator] if options is None else tuple(sorted(dict(options).items()))
    spec = RenderSpec(estimator, tuple(opts))
    return _fit(
        "fit_ssao",
        spec,
        sp.ssao_space(estimator, start),
        {"ssao": start},
        scenes,
        holdout,
        anneal=anneal,
        solver=solver,
        max_steps=max_steps,
        rtol=rtol,
        atol=atol,
        search=search,
        residual_scale=residual_scale,
        progress=progress,
        hold=tuple(hold),
        radius_scan=radius_scan,
        polish=polish,
    )


def gaussian_half_kernel(radius: int, sigma: float | None = None) -> np.ndarray:
    """Half-kernel of a sampled Gaussian.

    Args:
      radius: taps each side. sigma: standard deviation in pixels (default ``(radius + 1) / 2``).

    Returns:
      ``(radius + 1,)`` weights, centre first, centre 1.

    Raises:
      Nothing beyond numpy's errors.
    """
    s = (radius + 1) / 2 if sigma is None else sigma
    return np.exp(-0.5 * np.square(np.arange(radius + 1) / s))


def _denoise_setup(denoiser: str, radius: int, start: Any) -> tuple[sp.Space, dict[str, Any]]:
    if denoiser == "kernel":
        k = gaussian_half_kernel(radius) if start is None else np.asarray(start, np.float64)
        if k.shape != (radius + 1,) or not np.all(k > 0):
            raise ValueError(f"fit_denoiser: start must be {radius + 1} positive half-kernel weights, got {start!r}")
        return sp.kernel_space(radius), {"ao_kernel": (k / k[0]).astype(np.float32)}
    if denoiser == "bilateral":
        b = BilateralParams() if start is None else start
        if not isinstance(b, BilateralParams):
            raise TypeError(f"fit_denoiser: start must be a BilateralParams, got {type(b).__name__}")
        b = BilateralParams(
            *(np.asarray(getattr(b, k), np.float32) for k in ("sigma_space", "depth_sigma", "normal_power"))
        )
        return sp.bilateral_space(), {"bilateral": b}
    raise ValueError(f"fit_denoiser: denoiser must be 'kernel' or 'bilateral', got {denoiser!r}")


def fit_denoiser(
    scenes: Sequence[FitScene],
    *,
    estimator: str,
    ssao_params: Any,
    denoiser: str = "kernel",
    radius: int = 4,
    options: Any = None,
    holdout: Sequence[FitScene] = (),
    start: Any = None,
    solver: str = "levenberg_marquardt",
    max_steps: int = 40,
    progress: Callable[[str], None] | None = None,
) -> FitResult:
    """Fit the denoiser applied to (low-sample) SSAO so the denoised AO matches the truth.

    Args:
      scenes: fitted scenes; holdout: evaluated only.
      estimator: the SSAO estimator; ssao_params: its params Module (reach units), held.
      denoiser: ``"kernel"`` (a symmetric separable ``2 radius + 1``-tap kernel, normalised;
        start: a Gaussian of sigma ``(radius + 1)/2``) or ``"bilateral"`` (the cross-bilateral
        blur's ``sigma_space``, ``depth_sigma``, ``normal_power``; start its defaults).
      radius: taps each side. options: the estimator's options (e.g. ``{"samples": 4}``).
      start: start half-kernel ``(radius + 1,)`` or BilateralParams.
      solver, max_steps, progress: as :func:`fit_ssao`.

    Returns:
      A :class:`FitResult` (``params["ao_kernel"]`` or ``params["bilateral"]``).

    Raises:
      ValueError: unknown denoiser / estimator, bad start. TypeError: bad scenes or start.
    """
    space, extra = _denoise_setup(denoiser, radius, start)
    opts = DEFAULT_OPTIONS[estimator] if options is None else tuple(sorted(dict(options).items()))
    spec = RenderSpec(estimator, tuple(opts), denoiser, int(radius))
    return _fit(
        "fit_denoiser",
        spec,
        space,
        {"ssao": ssao_params} | extra,
        scenes,
        holdout,
        anneal=(0.0,),
        solver=solver,
        max_steps=max_steps,
        rtol=1e-5,
        atol=1e-6,
        search=False,
        residual_scale=1.0,
        progress=progress,
    )


def fit_joint(
    scenes: Sequence[FitScene],
    *,
    estimator: str,
    denoiser: str = "kernel",
    radius: int = 4,
    options: Any = None,
    holdout: Sequence[FitScene] = (),
    start: Any = None,
    denoiser_start: Any = None,
    anneal: Sequence[float] = DEFAULT_ANNEAL,
    solver: str = "levenberg_marquardt",
    max_steps: int = 30,
    search: bool = True,
    progress: Callable[[str], None] | None = None,
) -> FitResult:
    """Fit estimator and denoiser together (the SSAO fields of :func:`fit_ssao` plus the
    denoiser's of :func:`fit_denoiser`), scored on the denoised AO.

    Args:
      As :func:`fit_ssao` and :func:`fit_denoiser` (``start``: SSAO params, ``denoiser_start``:
      the denoiser's).

    Returns:
      A :class:`FitResult` with ``params["ssao"]`` and the denoiser's entry.

    Raises:
      ValueError, TypeError: as :func:`fit_ssao` and :func:`fit_denoiser`.
    """
    start = sp.default_reach_params(estimator) if start is None else start
    dspace, extra = _denoise_setup(denoiser, radius, denoiser_start)
    space = sp.Space(sp.ssao_space(estimator, start).fields + dspace.fields)
    opts = DEFAULT_OPTIONS[estimator] if options is None else tuple(sorted(dict(options).items()))
    spec = RenderSpec(estimator, tuple(opts), denoiser, int(radius))
    return _fit(
        "fit_joint",
        spec,
        space,
        {"ssao": start} | extra,
        scenes,
        holdout,
        anneal=anneal,
        solver=solver,
        max_steps=max_steps,
        rtol=1e-5,
        atol=1e-6,
        search=search,
        residual_scale=1.0,
        progress=progress,
    )


# ---------------------------------------------------------------------------------------
# exhaustive grid (XeGTAO's way of tuning its defaults)


@dataclasses.dataclass
class GridResult:
    """The exhaustive baseline: ``params`` (best, reach units), ``loss`` (its RMSE, hard),
    ``axes`` ``{path: values}``, ``combos`` (k, n) values and ``losses`` (k,) RMSE of each,
    ``evaluations`` (k), ``wall_time`` (s, compile included), ``compile_time`` (s: the first
    batch, compile included, before the timed sweep; 0-ish when the program was built already)."""

    params: dict[str, Any]
    loss: float
    axes: dict[str, list[float]]
    combos: np.ndarray
    losses: np.ndarray
    evaluations: int
    wall_time: float
    compile_time: float


def default_grid(space: sp.Space, start: dict[str, Any], *, points: int = 4) -> dict[str, list[float]]:
    """Grid axes around ``start`` for the non-search fields of ``space``.

    Args:
      space: the fitted fields. start: the params dict. points: values per field.

    Returns:
      ``{path: values}``: log fields over ``start x 2^[-1.5, 1]``, bounded fields over their
      interior, ``below`` fields as fractions ``0.1 .. 0.9`` of their upper field.

    Raises:
      KeyError: a field of ``space`` missing from ``start``.
    """
    vals = sp.values_of(space, start)
    axes = {}
    for f in space.fields:
        if f.search:
            continue
        if f.kind == "log":
            axes[f.path] = list(vals[f.path] * 2.0 ** np.linspace(-1.5, 1.0, points))
        elif f.kind == "sigmoid":
            axes[f.path] = list(np.linspace(f.lo, f.hi, points + 2)[1:-1])
        else:
            axes[f.path] = list(np.linspace(0.1, 0.9, points))
    return axes


def grid_search(
    scenes: Sequence[FitScene],
    *,
    spec: RenderSpec,
    space: sp.Space,
    base: dict[str, Any],
    axes: dict[str, Sequence[float]] | None = None,
    points: int = 4,
) -> GridResult:
    """Exhaustive search over every combination of ``axes`` (hard estimator), vmapped over
    parameter sets in chunks of 16 (one compiled program); fields not in ``axes`` keep ``base``'s values.

    Args:
      scenes: the scenes scored (as the gradient fit's). spec, space, base: the problem.
      axes: ``{path: values}`` (``below`` fields as fractions of their upper field); default
        :func:`default_grid` with ``points``.

    Returns:
      A :class:`GridResult`.

    Raises:
      ValueError: a path of ``axes`` not in ``space``.
    """
    scenes = _check_scenes("grid_search", scenes, "scenes")
    axes = default_grid(space, base, points=points) if axes is None else {k: list(v) for k, v in axes.items()}
    unknown = sorted(set(axes) - set(space.names))
    if unknown:
        raise ValueError(f"grid_search: axes {unknown} are not fields of the space {list(space.names)}")
    t0 = time.perf_counter()
    start_vals = sp.values_of(space, base)
    keys = list(axes)
    combos, ys = [], []
    kinds = {f.path: f for f in space.fields}
    for combo in itertools.product(*(axes[k] for k in keys)):
        vals = dict(start_vals)
        for k, v in zip(keys, combo, strict=True):
            vals[k] = v
        absolute = dict(vals)
        for k in keys:
            f = kinds[k]
            if f.kind == "below":
                absolute[k] = vals[k] * absolute[f.other]
        combos.append([absolute[k] for k in keys])
        ys.append(space.encode(absolute))
    prob = Problem(spec, space, [s.frame for s in scenes], base)
    args = prob.args(ys[0], np.ones(len(space), bool), 0.0)
    t1 = time.perf_counter()
    prob.losses(np.stack(ys[:1]), args)  # the batch program's compile (+ one batch run)
    compile_time = time.perf_counter() - t1
    losses = prob.losses(np.stack(ys), args)
    rmse = np.sqrt(np.maximum(losses, 0.0))
    j = int(np.argmin(rmse))
    return GridResult(
        params=prob.params_of(ys[j]),
        loss=float(rmse[j]),
        axes={k: [float(v) for v in axes[k]] for k in keys},
        combos=np.asarray(combos),
        losses=rmse,
        evaluations=len(ys),
        wall_time=time.perf_counter() - t0,
        compile_time=compile_time,
    )
