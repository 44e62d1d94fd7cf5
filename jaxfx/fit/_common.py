"""Helpers shared by the fit modules (package-private): the default anneal and sample counts,
the scene check, the RMS over scenes and the :class:`~jaxfx.fit.core.RenderSpec` of a fit's
estimator and options (docs/design.md#fitting)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxfx.effects import ssao
from jaxfx.fit.core import FitScene, RenderSpec

# fit_ssao: one stage at softness 0.03, then the hard 1-D polish. On the 27 default fit scenes
# it reached a lower fit-scene loss than the three-stage anneal for hemisphere and sao and the
# same within 1e-4 for the others, in less wall time (jaxfx/data/fitted/README.md), and it is
# the configuration that beats the exhaustive grid. STAGED_ANNEAL, the three stages, was
# fit_ssao's default before; fit_joint keeps it (its denoiser weights were not compared), and
# the scripts that compare the two configurations name it
DEFAULT_ANNEAL = (0.03,)
STAGED_ANNEAL = (0.1, 0.03, 0.01)
# sample counts of the fits (the estimators' own defaults, hbao and gtao a little lighter)
DEFAULT_OPTIONS = {
    "crytek": (("samples", 16),),
    "hemisphere": (("samples", 16),),
    "sao": (("samples", 11),),
    "hbao": (("directions", 8), ("steps", 6)),
    "gtao": (("slices", 3), ("steps", 3)),
}


def rms(v: Sequence[float]) -> float:
    """Root mean square of ``v`` in float64 (NaN for an empty sequence)."""
    return float(math.sqrt(np.mean(np.square(np.asarray(v, np.float64))))) if len(v) else float("nan")


def check_scenes(fn: str, scenes: Any, what: str) -> list[FitScene]:
    """``scenes`` as a list; raises ``TypeError`` (naming ``fn`` and the argument ``what``) for an
    item that is not a :class:`~jaxfx.fit.core.FitScene`."""
    scenes = list(scenes)
    for s in scenes:
        if not isinstance(s, FitScene):
            raise TypeError(f"{fn}: {what} must be FitScene s (jaxfx.fit.prepare_scene), got {type(s).__name__}")
    return scenes


def render_spec(fn: str, estimator: str, options: Any, denoise: str = "none", radius: int = 4) -> RenderSpec:
    """The :class:`~jaxfx.fit.core.RenderSpec` of a fit: ``options`` (a dict or pairs; default
    :data:`DEFAULT_OPTIONS` of the estimator) sorted into pairs; raises ``ValueError`` (naming
    ``fn``) for an unknown estimator."""
    if estimator not in ssao.ESTIMATORS:
        raise ValueError(f"{fn}: estimator must be one of {ssao.ESTIMATORS}, got {estimator!r}")
    opts = DEFAULT_OPTIONS[estimator] if options is None else tuple(sorted(dict(options).items()))
    return RenderSpec(estimator, tuple(opts), denoise, int(radius))
