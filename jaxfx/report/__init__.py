"""Error against run time: a sweep of pipeline configurations against ray-traced ground truth.

:func:`run_report` renders every configuration of the sweep (estimator, samples per pixel,
full or half resolution, denoiser, default or fitted params) through
:func:`jaxfx.pipeline.render_frame` on every scene, and measures against the scene's
ray-traced ground-truth AO (:func:`jaxfx.scene.ambient_occlusion`, the scene's own ``"ao"``
settings) over the hit pixels: RMSE, MAE and bias (mean of estimate - truth). Each
configuration is also timed per frame at 960x540 (``--quick``: a smaller frame, stated in the
report): the median of interleaved repeats after compilation (all configurations take turns,
so a slow phase of a shared machine slows them all), compile time apart, batch size 1.

:func:`write_report` writes ``report.csv`` (one row per configuration and scene),
``report.json`` (the rows, the per-configuration summary, the ground truth's own curve and
the machine), ``report.md`` (Pareto-optimal configurations marked) and ``pareto.png`` (error
against ms, log time axis, one colour per estimator, the front drawn, default and fitted
params told apart; skipped with a note when matplotlib is missing). The ground truth's curve
is its cost: the mean standard error of the ray-traced AO and its RMSE against a high-sample
reference, against rays per pixel and trace time (docs/design.md#reports).

The ``jaxfx report`` command is :func:`add_report_parser` / :func:`cmd_report`.

Modules: :mod:`~jaxfx.report.sweep` (the configurations, their params and errors),
:mod:`~jaxfx.report.pareto` (the front), :mod:`~jaxfx.report.machine` (the machine record),
:mod:`~jaxfx.report.write` (the record and its files), :mod:`~jaxfx.report.command` (the run
and the CLI).
"""

from jaxfx.report.command import add_report_parser, cmd_report, run_report
from jaxfx.report.machine import load_note, machine_info, machine_line
from jaxfx.report.pareto import pareto_mask
from jaxfx.report.sweep import (
    SweepPoint,
    evaluate_point,
    fitted_denoiser,
    fitted_denoiser_source,
    point_params,
    reach,
    ssao_options,
    sweep,
)
from jaxfx.report.write import Report, write_report

__all__ = [
    "SweepPoint",
    "Report",
    "sweep",
    "ssao_options",
    "pareto_mask",
    "reach",
    "evaluate_point",
    "fitted_denoiser",
    "fitted_denoiser_source",
    "point_params",
    "machine_info",
    "load_note",
    "machine_line",
    "run_report",
    "write_report",
    "add_report_parser",
    "cmd_report",
]
