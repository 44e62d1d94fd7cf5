"""Fitting SSAO falloffs, radii and denoiser weights to ray-traced ground truth with optimistix
(docs/design.md#fitting, docs/references.md#fitting-with-optimistix).

    scenes = prepare_scenes(["sphere_on_plane", "corner"], size=(128, 128), reach=0.5)
    held = prepare_scenes(["cornell_box"], size=(128, 128), reach=0.5)
    res = fit_ssao(scenes, estimator="hemisphere", holdout=held, progress=print)
    res.save("hemisphere.json")          # reach units; jaxfx.effects.paramfile.load_params reads it

Parameters are stored and fitted in units of the reach ``D`` of the ground truth (the radius
as a fraction of it; :mod:`jaxfx.effects.paramfile`), in an unconstrained space that keeps each
in its meaningful range (:mod:`jaxfx.fit.space`). :func:`grid_search` is the exhaustive baseline.

Modules: :mod:`~jaxfx.fit.core` (scenes, rendering, the solve), :mod:`~jaxfx.fit.space`,
:mod:`~jaxfx.fit.fitting` (:func:`fit_ssao`, :func:`fit_joint`, :func:`evaluate`),
:mod:`~jaxfx.fit.denoiser` (:func:`fit_denoiser`), :mod:`~jaxfx.fit.grid` (:func:`grid_search`),
:mod:`~jaxfx.fit.result` (:class:`FitResult`), :mod:`~jaxfx.fit.command` (``jaxfx fit``).
"""

from jaxfx.fit import space
from jaxfx.fit.core import (
    DENOISERS,
    SOLVERS,
    FitFrame,
    FitScene,
    Problem,
    RenderSpec,
    SolveResult,
    prepare_scene,
    prepare_scenes,
    render,
    with_ground_truth,
)
from jaxfx.fit.denoiser import fit_denoiser, gaussian_half_kernel
from jaxfx.fit.fitting import DEFAULT_ANNEAL, DEFAULT_OPTIONS, STAGED_ANNEAL, evaluate, fit_joint, fit_ssao
from jaxfx.fit.grid import GridResult, default_grid, grid_search
from jaxfx.fit.result import FitResult

__all__ = [
    "space",
    "DENOISERS",
    "SOLVERS",
    "DEFAULT_ANNEAL",
    "STAGED_ANNEAL",
    "DEFAULT_OPTIONS",
    "FitFrame",
    "FitScene",
    "FitResult",
    "GridResult",
    "Problem",
    "RenderSpec",
    "SolveResult",
    "prepare_scene",
    "prepare_scenes",
    "with_ground_truth",
    "render",
    "fit_ssao",
    "fit_denoiser",
    "fit_joint",
    "grid_search",
    "default_grid",
    "evaluate",
    "gaussian_half_kernel",
]
