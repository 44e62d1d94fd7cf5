"""Fitting SSAO falloffs, radii and denoiser weights to ray-traced ground truth with optimistix
(docs/design.md#fitting, docs/references.md#fitting-with-optimistix).

    scenes = prepare_scenes(["sphere_on_plane", "corner"], size=(128, 128), reach=0.5)
    held = prepare_scenes(["cornell_box"], size=(128, 128), reach=0.5)
    res = fit_ssao(scenes, estimator="hemisphere", holdout=held, progress=print)
    res.save("hemisphere.json")          # reach units; jaxfx.effects.paramfile.load_params reads it

Parameters are stored and fitted in units of the reach ``D`` of the ground truth (the radius
as a fraction of it; :mod:`jaxfx.effects.paramfile`), in an unconstrained space that keeps each
in its meaningful range (:mod:`jaxfx.fit.space`). :func:`grid_search` is the exhaustive baseline.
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
from jaxfx.fit.fitting import (
    DEFAULT_ANNEAL,
    DEFAULT_OPTIONS,
    FitResult,
    GridResult,
    default_grid,
    evaluate,
    fit_denoiser,
    fit_joint,
    fit_ssao,
    gaussian_half_kernel,
    grid_search,
)

__all__ = [
    "space",
    "DENOISERS",
    "SOLVERS",
    "DEFAULT_ANNEAL",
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
