"""``fit_denoiser``: the separable kernel or cross-bilateral blur applied to low-sample SSAO,
fitted so the denoised AO matches the ground truth (docs/design.md#fitting)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from jaxfx.effects.bilateral import BilateralParams
from jaxfx.fit import space as sp
from jaxfx.fit._common import render_spec
from jaxfx.fit._driver import run_fit
from jaxfx.fit.core import FitScene
from jaxfx.fit.result import FitResult

__all__ = ["fit_denoiser", "denoiser_space", "gaussian_half_kernel", "BILATERAL_SCAN"]

BILATERAL_SCAN = ((0.05, 0.2, 1.0, 5.0), (8.0, 2.0, 0.5, 0.1))
"""``(depth_sigma values, normal_power values)`` of :func:`fit_denoiser`'s bilateral start scan."""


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


def denoiser_space(
    denoiser: str, radius: int, start: Any = None, *, fn: str = "denoiser_space"
) -> tuple[sp.Space, dict[str, Any]]:
    """The fitted space and start params of a denoiser.

    Args:
      denoiser: ``"kernel"`` or ``"bilateral"``. radius: taps each side (kernel).
      start: start half-kernel ``(radius + 1,)`` (default :func:`gaussian_half_kernel`) or
        :class:`~jaxfx.effects.bilateral.BilateralParams` (default its defaults).
      fn: the public function named in error messages.

    Returns:
      ``(space, params)``: :func:`jaxfx.fit.space.kernel_space` or
      :func:`~jaxfx.fit.space.bilateral_space`, and ``{"ao_kernel": (radius + 1,) float32
      weights, centre 1}`` or ``{"bilateral": BilateralParams}`` (float32 fields).

    Raises:
      ValueError: unknown denoiser, a kernel start that is not ``radius + 1`` positive weights.
      TypeError: a bilateral start that is not a BilateralParams.
    """
    if denoiser == "kernel":
        k = gaussian_half_kernel(radius) if start is None else np.asarray(start, np.float64)
        if k.shape != (radius + 1,) or not np.all(k > 0):
            raise ValueError(f"{fn}: start must be {radius + 1} positive half-kernel weights, got {start!r}")
        return sp.kernel_space(radius), {"ao_kernel": (k / k[0]).astype(np.float32)}
    if denoiser == "bilateral":
        b = BilateralParams() if start is None else start
        if not isinstance(b, BilateralParams):
            raise TypeError(f"{fn}: start must be a BilateralParams, got {type(b).__name__}")
        b = BilateralParams(
            *(np.asarray(getattr(b, k), np.float32) for k in ("sigma_space", "depth_sigma", "normal_power"))
        )
        return sp.bilateral_space(), {"bilateral": b}
    raise ValueError(f"{fn}: denoiser must be 'kernel' or 'bilateral', got {denoiser!r}")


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
    start_scan: bool = True,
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
      start_scan: for the bilateral, score 15 other starts first (``depth_sigma`` in
        ``{0.05, 0.2, 1, 5}`` x ``normal_power`` in ``{8, 2, 0.5, 0.1}``, hard loss) and fit from
        the best: the default's sharp edge-stopping is a local minimum that Levenberg-Marquardt
        does not leave (weak weights make the bilateral a plain Gaussian of ``sigma_space``).

    Returns:
      A :class:`FitResult` (``params["ao_kernel"]`` or ``params["bilateral"]``).

    Raises:
      ValueError: unknown denoiser / estimator, bad start. TypeError: bad scenes or start.
    """
    spec = render_spec("fit_denoiser", estimator, options, denoiser, radius)
    space, extra = denoiser_space(denoiser, radius, start, fn="fit_denoiser")
    base = {"ssao": ssao_params} | extra
    starts = []
    if denoiser == "bilateral" and start_scan:
        b = extra["bilateral"]
        for ds in BILATERAL_SCAN[0]:
            for npow in BILATERAL_SCAN[1]:
                if (ds, npow) != (float(b.depth_sigma), float(b.normal_power)):
                    starts.append({"bilateral.depth_sigma": ds, "bilateral.normal_power": npow})
        starts = starts[:15]
    return run_fit(
        "fit_denoiser",
        spec,
        space,
        base,
        scenes,
        holdout,
        solver=solver,
        max_steps=max_steps,
        progress=progress,
        start_scan=starts,
    )
