"""The report's sweep: its configurations, their pipeline configs and params, and their errors.

A :class:`SweepPoint` is one configuration (estimator, samples per pixel, resolution,
denoiser, default or fitted params); :func:`sweep` lists the report's points,
:func:`evaluate_point` renders one through :func:`jaxfx.pipeline.render_frame` and measures it
against ground truth (masked RMSE, MAE, bias). Fitted params come from the estimator's
shipped params file (:func:`jaxfx.effects.paramfile.fitted_params`, reach units, scaled by
:func:`reach`); the ``"fitted"`` denoiser is a shipped denoiser fit: the ``ao_kernel`` (the
``"kernel"`` denoiser) or ``bilateral`` params of that file, else of the estimator's own
denoiser fit (``fitted:<estimator>_kernel``, then ``fitted:<estimator>_bilateral``), offered
only where one exists (docs/design.md#reports).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import metrics, pipeline
from jaxfx.effects import ssao as ssao_mod
from jaxfx.effects.paramfile import default_reach

__all__ = [
    "SweepPoint",
    "sweep",
    "ssao_options",
    "reach",
    "evaluate_point",
    "fitted_denoiser",
    "fitted_denoiser_source",
    "point_params",
    "render_fn",
    "release_render_fns",
]

SAMPLE_COUNTS = (4, 8, 16, 32, 64)
QUICK_SAMPLE_COUNTS = (4, 16)
REPORT_DENOISERS = ("none", "gaussian", "bilateral", "bilateral_2d", "fitted")


@dataclasses.dataclass(frozen=True)
class SweepPoint:
    """One configuration of the sweep.

    Attributes:
      estimator: SSAO estimator name (:data:`jaxfx.effects.ssao.ESTIMATORS`).
      samples: depth samples per pixel (4 to 64; :func:`ssao_options` maps it to the
        estimator's own options).
      half_resolution: SSAO at half resolution, jointly upsampled.
      denoise: the pipeline's denoiser (``"none"``, ``"gaussian"``, ``"bilateral"``,
        ``"bilateral_2d"``, ``"kernel"``) or ``"fitted"`` (the fitted params file's denoiser,
        :func:`fitted_denoiser`).
      params: ``"default"`` or ``"fitted"`` (the fitted params file of the estimator).
    """

    estimator: str
    samples: int
    half_resolution: bool = False
    denoise: str = "bilateral"
    params: str = "default"

    @property
    def label(self) -> str:
        """A short unique name, e.g. ``gtao-16-full-bilateral-default``."""
        res = "half" if self.half_resolution else "full"
        return f"{self.estimator}-{self.samples}-{res}-{self.denoise}-{self.params}"

    def config(self, outputs: Sequence[str] = ("ao",)) -> pipeline.PipelineConfig:
        """The :class:`jaxfx.pipeline.PipelineConfig` of this point (AO output only by default)."""
        denoise, radius = self.denoise, {}
        if denoise == "fitted":
            denoise, r = fitted_denoiser(self.estimator) or ("none", None)
            radius = {} if r is None else {"denoise_radius": r}
        return pipeline.PipelineConfig(
            estimator=self.estimator,
            ssao_options=ssao_options(self.estimator, self.samples),
            half_resolution=self.half_resolution,
            denoise=denoise,
            outputs=tuple(outputs),
            **radius,
        )


def ssao_options(estimator: str, samples: int) -> tuple[tuple[str, Any], ...]:
    """The estimator's keyword options for about ``samples`` depth samples per pixel.

    crytek, hemisphere and sao take ``samples`` as it is; hbao ``directions x steps`` and
    gtao ``2 sides x slices x steps`` are the nearest factorisations (4 -> hbao 2x2, gtao
    1x2; 16 -> 4x4, 2x4; 64 -> 8x8, 4x8).

    Args:
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS`.
      samples: samples per pixel (>= 1).

    Returns:
      tuple: ``((name, value), ...)`` for :class:`jaxfx.pipeline.PipelineConfig`.

    Raises:
      ValueError: an unknown estimator or ``samples < 1``.
    """
    if estimator not in ssao_mod.ESTIMATORS:
        raise ValueError(f"ssao_options: estimator must be one of {ssao_mod.ESTIMATORS}, got {estimator!r}")
    if int(samples) < 1:
        raise ValueError(f"ssao_options: samples must be >= 1, got {samples!r}")
    n = int(samples)
    if estimator == "hbao":
        d = max(1, round(math.sqrt(n)))
        return (("directions", d), ("steps", max(1, round(n / d))))
    if estimator == "gtao":
        per_side = max(1, n // 2)
        slices = max(1, round(math.sqrt(per_side / 2)))
        return (("slices", slices), ("steps", max(1, round(per_side / slices))))
    return (("samples", n),)


def _fitted_file(estimator: str) -> dict[str, Any] | None:
    """The shipped fitted params of ``estimator`` (``jaxfx.effects.paramfile.fitted_params``,
    reach units), or None where this installation has none."""
    try:
        from jaxfx.effects import paramfile  # the fit layer's params files, where present
    except ImportError:
        return None
    try:
        path = paramfile.fitted_path(estimator)
        return paramfile.fitted_params(estimator) if path.exists() else None
    except (FileNotFoundError, ValueError, OSError):
        return None


def _denoiser_file(estimator: str) -> tuple[str, dict[str, Any]] | None:
    """``(name, params)`` of the shipped fit the ``"fitted"`` denoiser of ``estimator`` reads:
    the estimator's own fitted params file where it carries ``ao_kernel`` or ``bilateral``, else
    its first shipped denoiser fit (``<estimator>_kernel``, ``<estimator>_bilateral``), else None."""
    carries = lambda d: d is not None and (d.get("ao_kernel") is not None or d.get("bilateral") is not None)  # noqa: E731
    own = _fitted_file(estimator)
    if carries(own):
        return estimator, own
    try:
        from jaxfx.effects import paramfile
    except ImportError:
        return None
    for kind in paramfile.DENOISED_FITS:
        name = f"{estimator}_{kind}"
        try:
            d = paramfile.fitted_params(name)
        except (FileNotFoundError, ValueError, OSError):
            continue
        if carries(d):
            return name, d
    return None


def fitted_denoiser(estimator: str) -> tuple[str, int | None] | None:
    """The pipeline denoiser the ``"fitted"`` denoiser of ``estimator`` stands for.

    Args:
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS`.

    Returns:
      ``("kernel", radius)`` where the shipped fit it reads (the estimator's fitted params
      file, else its shipped denoiser fit ``fitted:<estimator>_kernel`` or ``_bilateral``)
      carries ``ao_kernel`` (``radius = len(ao_kernel) - 1``), ``("bilateral", None)`` (the
      config's own radius) where it carries ``bilateral``, else None: no fitted denoiser was
      shipped.

    Raises:
      Nothing of its own: an unknown estimator or an unreadable file gives None.
    """
    found = _denoiser_file(estimator)
    if found is None:
        return None
    fitted = found[1]
    if fitted.get("ao_kernel") is not None:
        return "kernel", len(fitted["ao_kernel"]) - 1
    return "bilateral", None


def fitted_denoiser_source(estimator: str) -> str | None:
    """The shipped fit (``fitted:NAME``) that :func:`fitted_denoiser` reads, or None."""
    found = _denoiser_file(estimator)
    return None if found is None else f"fitted:{found[0]}"


def _denoiser_samples(estimator: str) -> int | None:
    """The samples per pixel a shipped denoiser fit of ``estimator`` was made at (its ``fit``
    record), where that is known."""
    found = _denoiser_file(estimator)
    fit = {} if found is None else (found[1].get("fit") or {})
    n = fit.get("samples")
    return int(n) if isinstance(n, (int, float)) and n >= 1 else None


def reach(frame: pipeline.Frame, max_distance: float | None) -> float:
    """The reach ``D`` fitted params are scaled by (the fit's definition): the scene's
    ``ao.max_distance``, else 0.15 x the median depth of the hit pixels.

    Args:
      frame: the frame (depth and mask).
      max_distance: the scene's AO ray length, or None (unbounded).

    Returns:
      float: D in world units.
    """
    return default_reach(np.asarray(frame.depth)[np.asarray(frame.mask)], max_distance)


def sweep(
    *,
    quick: bool = False,
    estimators: Sequence[str] | None = None,
    samples: Sequence[int] | None = None,
    denoisers: Sequence[str] | None = None,
    fitted: bool = True,
) -> list[SweepPoint]:
    """The configurations of the report.

    Full: every estimator x samples (4, 8, 16, 32, 64) x full / half resolution x denoiser
    (none, gaussian, bilateral, bilateral_2d, and fitted where the estimator's fitted params file
    carries a denoiser), and the fitted params at 16 samples with the
    bilateral denoiser where a fitted params file exists. Quick: samples 4 and 16, full
    resolution for all and half resolution at 16 samples with the bilateral denoiser,
    denoisers none and bilateral.

    Args:
      quick: the small sweep.
      estimators, samples, denoisers: replace the sweep's own lists. The ``"fitted"``
        denoiser is kept only for estimators whose fitted params file carries one
        (:func:`fitted_denoiser`).
      fitted: add the fitted-params points where fit results exist.

    Returns:
      list[SweepPoint]: in a stable order (estimator, samples, resolution, denoiser).

    Raises:
      ValueError: an unknown estimator or denoiser.
    """
    ests = tuple(estimators or ssao_mod.ESTIMATORS)
    for e in ests:
        if e not in ssao_mod.ESTIMATORS:
            raise ValueError(f"sweep: estimators must be from {ssao_mod.ESTIMATORS}, got {e!r}")
    dens = tuple(denoisers or (("none", "bilateral") if quick else REPORT_DENOISERS))
    for d in dens:
        if d not in (*pipeline.DENOISERS, "fitted"):
            raise ValueError(f"sweep: denoisers must be from {(*pipeline.DENOISERS, 'fitted')}, got {d!r}")
    counts = tuple(samples or (QUICK_SAMPLE_COUNTS if quick else SAMPLE_COUNTS))
    out = []
    for e in ests:
        mine = tuple(d for d in dens if d != "fitted" or (fitted and fitted_denoiser(e) is not None))
        for n in counts:
            for half in (False, True):
                for d in mine:
                    if half and quick and (n != max(counts) or d != mine[-1]):
                        continue
                    out.append(SweepPoint(e, n, half, d))
        if fitted and _fitted_file(e) is not None:
            n_fit = 16 if 16 in counts else max(counts)
            for d in dict.fromkeys(("bilateral", *mine[:1], *(("fitted",) if "fitted" in mine else ()))):
                out.append(SweepPoint(e, n_fit, False, d, "fitted"))
            n_den = _denoiser_samples(e)
            if "fitted" in mine and n_den is not None and n_den != n_fit:  # the denoiser fit's own setting
                out.append(SweepPoint(e, n_den, False, "fitted", "fitted"))
    return out


def point_params(
    point: SweepPoint, config: pipeline.PipelineConfig, frame: pipeline.Frame, max_distance: float | None
) -> pipeline.PipelineParams:
    """The pipeline params of one sweep point on one frame.

    Args:
      point: the configuration.
      config: ``point.config()`` (passed in so callers build it once).
      frame: the frame its fitted radius is scaled to (:func:`reach`).
      max_distance: the scene's AO ray length, or None (unbounded).

    Returns:
      :class:`jaxfx.pipeline.PipelineParams`: the estimator's published defaults at the frame's
      reach (:func:`jaxfx.fit.space.default_reach_params`: radius times ``radius_multiplier``
      equal to the reach, gtao's final power 1, the ground truth's quantity: the fits'
      baseline), so that a scene's scale does not decide the default rows (at the published
      0.5 world units every estimator read 1 everywhere on the 555-unit Cornell box); for
      ``params="fitted"`` the
      fitted SSAO (and bilateral) params of the estimator scaled to the frame's reach; for
      the ``"fitted"`` denoiser the ``ao_kernel`` or ``bilateral`` params of the shipped fit
      :func:`fitted_denoiser_source` names.

    Raises:
      ValueError: from :func:`jaxfx.pipeline.default_params` for an invalid ``config``.
    """
    import equinox as eqx

    from jaxfx.effects import paramfile
    from jaxfx.fit.space import default_reach_params

    d = reach(frame, max_distance)
    params = pipeline.default_params(config)
    params = eqx.tree_at(lambda p: p.ssao, params, paramfile.to_world(default_reach_params(point.estimator), d))
    if point.params == "fitted" and (fitted := _fitted_file(point.estimator)) is not None:
        params = eqx.tree_at(lambda p: p.ssao, params, paramfile.to_world(fitted["ssao"], d))
        if fitted.get("bilateral") is not None:
            params = eqx.tree_at(lambda p: p.bilateral, params, fitted["bilateral"])
    if point.denoise == "fitted" and (found := _denoiser_file(point.estimator)) is not None:
        den = found[1]
        if den.get("ao_kernel") is not None:
            params = eqx.tree_at(lambda p: p.ao_kernel, params, jnp.asarray(den["ao_kernel"], jnp.float32))
        elif den.get("bilateral") is not None:
            params = eqx.tree_at(lambda p: p.bilateral, params, den["bilateral"])
    return params


def _errors(ao: Any, truth: Any, mask: Any) -> dict[str, float]:
    ao, truth, mask = jnp.asarray(ao), jnp.asarray(truth), jnp.asarray(mask)
    d = np.asarray(ao, np.float64)[np.asarray(mask)] - np.asarray(truth, np.float64)[np.asarray(mask)]
    return {
        "rmse": float(metrics.rmse(ao, truth, mask)),
        "mae": float(metrics.mae(ao, truth, mask)),
        "bias": float(d.mean()) if d.size else float("nan"),
    }


def evaluate_point(
    point: SweepPoint, frame: pipeline.Frame, truth: Any, *, max_distance: float | None = None
) -> dict[str, float]:
    """Masked RMSE, MAE and bias of one configuration's AO on one frame, against ``truth``.

    Args:
      point: the configuration.
      frame: the :class:`jaxfx.pipeline.Frame` (its mask selects the measured pixels).
      truth: ``(H, W)`` ground-truth visibility.
      max_distance: the scene's AO ray length (None: unbounded); fitted params are scaled
        to the reach it gives (:func:`reach`).

    Returns:
      dict: ``rmse``, ``mae``, ``bias`` (floats).
    """
    config = point.config()
    ao = render_fn(config)(frame, point_params(point, config, frame, max_distance))["ao"]
    return _errors(ao, truth, frame.mask)


_RENDER_CACHE: dict[pipeline.PipelineConfig, Callable] = {}


def render_fn(config: pipeline.PipelineConfig) -> Callable:
    """The jitted :func:`jaxfx.pipeline.render_frame` of ``config`` (one per config, cached).

    Args:
      config: the pipeline config (hashable).

    Returns:
      Callable: ``(frame, params) -> dict`` of the config's outputs.

    Raises:
      Nothing when built; the call raises what :func:`jaxfx.pipeline.render_frame` raises.
    """
    if config not in _RENDER_CACHE:
        _RENDER_CACHE[config] = jax.jit(lambda f, p, c=config: pipeline.render_frame(f, c, p))
    return _RENDER_CACHE[config]


def release_render_fns(configs: Sequence[pipeline.PipelineConfig]) -> None:
    """Drop the compiled programs of :func:`render_fn` for ``configs`` (they recompile if used
    again). Each compiled pipeline program holds memory mappings of its own (about 160), and a
    process may have 65,530 (Linux's default ``vm.max_map_count``), so a long sweep releases
    what it has finished with.

    Args:
      configs: pipeline configs; those without a cached program are skipped.
    """
    for c in configs:
        f = _RENDER_CACHE.pop(c, None)
        if f is not None:
            f.clear_cache()
