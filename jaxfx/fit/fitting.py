"""``fit_ssao`` and ``fit_joint`` (estimator, or estimator and denoiser together) and
``evaluate`` (docs/design.md#fitting, docs/references.md#fitting-with-optimistix).

:func:`jaxfx.fit.fit_denoiser` lives in :mod:`jaxfx.fit.denoiser`, the exhaustive baseline in
:mod:`jaxfx.fit.grid`, what a fit returns in :mod:`jaxfx.fit.result`."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from jaxfx.fit import space as sp
from jaxfx.fit._common import DEFAULT_ANNEAL, DEFAULT_OPTIONS, STAGED_ANNEAL, check_scenes, render_spec
from jaxfx.fit._driver import run_fit
from jaxfx.fit.core import FitScene, Problem, RenderSpec
from jaxfx.fit.denoiser import denoiser_space
from jaxfx.fit.result import FitResult

__all__ = ["FitResult", "DEFAULT_ANNEAL", "STAGED_ANNEAL", "DEFAULT_OPTIONS", "fit_ssao", "fit_joint", "evaluate"]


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
    for s in check_scenes("evaluate", scenes, "scenes"):
        prob = Problem(spec, sp.Space(()), [s.frame], params)
        out[s.name] = float(prob.scene_rmse(np.zeros(0), prob.args(np.zeros(0), np.zeros(0, bool), 0.0))[0])
    return out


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
    polish: bool = True,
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
      anneal: softness per stage (0 = the hard estimator); default :data:`DEFAULT_ANNEAL`,
        one stage at 0.03 (with the polish, on the 27 default fit scenes: a lower fit loss
        than the three stages 0.1, 0.03, 0.01 for hemisphere and sao, the same within 1e-4
        for the others, in less time).
      solver: ``"levenberg_marquardt"``, ``"dogleg"`` or ``"gauss_newton"``.
      max_steps: steps per stage; rtol, atol: the solver's tolerances.
      search: 1-D search the ``search`` fields (else they are held).
      hold: paths of fields held at the start value (e.g. ``("ssao.radius",)``); the
        compiled programs are the same as without.
      polish: (default on) after the fit, one sweep of bounded 1-D searches of every gradient-fitted field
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
    spec = render_spec("fit_ssao", estimator, options)
    start = sp.default_reach_params(estimator) if start is None else start
    return run_fit(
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
    anneal: Sequence[float] = STAGED_ANNEAL,
    solver: str = "levenberg_marquardt",
    max_steps: int = 30,
    search: bool = True,
    progress: Callable[[str], None] | None = None,
) -> FitResult:
    """Fit estimator and denoiser together (the SSAO fields of :func:`fit_ssao` plus the
    denoiser's of :func:`fit_denoiser`), scored on the denoised AO.

    Args:
      As :func:`fit_ssao` and :func:`fit_denoiser` (``start``: SSAO params, ``denoiser_start``:
      the denoiser's); ``anneal`` defaults to :data:`STAGED_ANNEAL`, three stages 0.1, 0.03,
      0.01, and there is no polish.

    Returns:
      A :class:`FitResult` with ``params["ssao"]`` and the denoiser's entry.

    Raises:
      ValueError, TypeError: as :func:`fit_ssao` and :func:`fit_denoiser`.
    """
    spec = render_spec("fit_joint", estimator, options, denoiser, radius)
    start = sp.default_reach_params(estimator) if start is None else start
    dspace, extra = denoiser_space(denoiser, radius, denoiser_start, fn="fit_joint")
    space = sp.Space(sp.ssao_space(estimator, start).fields + dspace.fields)
    return run_fit(
        "fit_joint",
        spec,
        space,
        {"ssao": start} | extra,
        scenes,
        holdout,
        anneal=anneal,
        solver=solver,
        max_steps=max_steps,
        search=search,
        progress=progress,
    )
