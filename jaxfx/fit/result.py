"""What a gradient fit returns: :class:`FitResult`, with the RMSE before and after, per scene,
and the params file it writes (docs/design.md#fitting)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from jaxfx.effects import paramfile
from jaxfx.fit.core import RenderSpec

__all__ = ["FitResult"]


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
