"""The gradient fit's driver (package-private), shared by :func:`jaxfx.fit.fit_ssao`,
:func:`jaxfx.fit.fit_denoiser` and :func:`jaxfx.fit.fit_joint`: the radius scan, the influence
check, the annealed optimistix solves, the 1-D searches and the hard polish
(docs/design.md#fitting, docs/references.md#fitting-with-optimistix)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

from jaxfx.fit import space as sp
from jaxfx.fit._common import check_scenes, rms
from jaxfx.fit.core import Problem, RenderSpec
from jaxfx.fit.result import FitResult

INFLUENCE = 1e-6  # a Jacobian column below this fraction of the largest is "no influence"


def run_fit(
    fn: str,
    spec: RenderSpec,
    space: sp.Space,
    base: dict[str, Any],
    scenes: Any,
    holdout: Any,
    *,
    anneal: Sequence[float] = (0.0,),
    solver: str = "levenberg_marquardt",
    max_steps: int = 30,
    rtol: float = 1e-5,
    atol: float = 1e-6,
    search: bool = False,
    residual_scale: float = 1.0,
    progress: Callable[[str], None] | None = None,
    hold: Sequence[str] = (),
    radius_scan: bool = False,
    polish: bool = False,
    start_scan: Sequence[dict[str, float]] = (),
) -> FitResult:
    """Fit the fields of ``space`` (start ``base``, a params dict in reach units) to the scenes'
    ground truth; ``fn`` names the public caller in messages. The options are those of
    :func:`jaxfx.fit.fit_ssao`; the defaults are a single hard stage without searches.
    ``start_scan``: other starts (``{path: value}`` for some fields, the rest the start's), scored
    with the start on the hard loss before the fit (one batch program call of at most 16); the
    fit starts from the best (local minima of the bilateral's edge-stopping weights).

    Returns:
      A :class:`~jaxfx.fit.result.FitResult`.

    Raises:
      ValueError: no scenes, bad anneal, unknown ``hold`` names. TypeError: scenes that are not FitScene s.
    """
    t0 = time.perf_counter()
    scenes = check_scenes(fn, scenes, "scenes")
    holdout = check_scenes(fn, holdout, "holdout")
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
    loss_before = rms(before)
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
            loss_after=rms(after),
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

    if start_scan:
        cands = [y] + [space.encode(start_vals | {k: float(v) for k, v in c.items()}) for c in start_scan]
        losses = problem.losses(np.stack(cands), hard0)
        j = int(np.argmin(losses))
        chosen = dict(start_scan[j - 1]) if j > 0 else {}
        for k in dict.fromkeys(k for c in start_scan for k in c):
            pairs = zip([{}, *start_scan], losses, strict=True)
            tried = [(float(c.get(k, start_vals[k])), math.sqrt(max(x, 0))) for c, x in pairs]
            scan[f"{k} (start scan)"] = (float(start_vals[k]), float(chosen.get(k, start_vals[k])), tried)
        if j > 0:
            y = cands[j].copy()
            say(f"{fn}: start scan: {dict(start_scan[j - 1])} (rmse {math.sqrt(losses[j]):.5f})")

    # influence check at the start, with the first (softest) stage's softness
    norms = problem.jacobian_norms(y, problem.args(y, all_free, anneal[0]))
    finite = np.isfinite(norms)
    top = float(np.max(np.where(finite & free, norms, 0.0))) if np.any(free) else 0.0
    rel = np.where(finite, norms / top, 0.0) if top > 0 else np.zeros(n)
    influence = {k: float(r) for k, r in zip(names, rel, strict=True)}
    dead = free & ~(rel > INFLUENCE)
    frozen = [names[i] for i in np.flatnonzero(dead)]
    free = free & ~dead
    if frozen:
        say(f"{fn}: no influence on the residuals at the start, frozen: {', '.join(frozen)}")
    if not np.any(free) and not (search and np.any(is_search)):
        msg = "no parameter influences the residuals: nothing was fitted"
        return finish(y0, 0, "no_influence", msg, False, [], [], frozen, influence, {})

    # normalise: the start's (hard) residuals have unit mean square in every stage
    l0 = problem.loss(y, hard0)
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
            hard = rms(rmse_all(y))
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
        say(f"{fn}: hard 1-D polish: rmse {rms(rmse_all(y)):.5f}")
    after = rms(rmse_all(y))
    if not after < loss_before:
        message = (
            f"{message}; the fit did not lower the hard loss ({loss_before:.5f} -> {after:.5f}): start params kept"
        )
        y, ok = y0, False
    if "ssao.radius" in scan:
        v = scan["ssao.radius"]
        searched["ssao.radius (scan, then fitted)"] = (v[0][0], float(np.exp(y[ir])), v)
    searched.update({k: v for k, v in scan.items() if k.endswith("(start scan)")})
    say(f"{fn}: rmse {loss_before:.5f} -> {min(after, loss_before):.5f}, {steps} steps, {result}")
    return finish(y, steps, result, message, ok, stages, history, frozen, influence, searched)
