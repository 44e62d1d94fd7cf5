"""SSAO (and denoiser) parameters as JSON files, stored in units of the ground truth's reach.

A fit against ray-traced AO bounded at a reach ``D`` (world units) stores the estimator's
``radius`` as a fraction of ``D``; every other length of the SSAO params Modules (bias,
epsilon, falloff distances) is already relative to the radius, and the rest (powers,
intensities, angles) has no unit. So ``to_world(params, D)`` applies a fit of one scene to a
scene 1000x larger by giving it that scene's reach (docs/design.md#fitting).

File layout (a JSON object; every field checked, unknown fields are errors)::

    {
      "format": "jaxfx-params", "format_version": 1, "jaxfx_version": "0.1.0",
      "estimator": "gtao",                     # one of jaxfx.effects.ssao.ESTIMATORS
      "units": "reach",                        # radius as a fraction of the reach D
      "ssao": {"radius": 0.69, ..., "falloff": {"type": "LinearFalloff", "start": 0.4, "end": 1.0}},
      "bilateral": {"sigma_space": 2.5, "depth_sigma": 0.05, "normal_power": 8.0},  # optional
      "ao_kernel": [1.0, 0.8, 0.4],            # optional: half-kernel of a symmetric separable kernel
      "fit": {...}                             # optional free-form notes (scenes, losses, command)
    }

``fitted_params(estimator)`` loads the file shipped in ``jaxfx/data/fitted/<estimator>.json``
(made by ``scripts/fit_ssao.py``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from importlib import metadata, resources
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import numpy as np

from jaxfx.effects import ssao
from jaxfx.effects.bilateral import BilateralParams
from jaxfx.io import atomic_write

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "params_to_dict",
    "params_from_dict",
    "save_params",
    "load_params",
    "to_world",
    "to_reach_units",
    "default_reach",
    "fitted_params",
    "fitted_path",
    "DENOISED_FITS",
]

FORMAT = "jaxfx-params"
FORMAT_VERSION = 1

_PARAMS = {
    "crytek": ssao.CrytekParams,
    "hemisphere": ssao.HemisphereParams,
    "sao": ssao.SAOParams,
    "hbao": ssao.HBAOParams,
    "gtao": ssao.GTAOParams,
}
_FALLOFFS = {
    "PolynomialFalloff": ssao.PolynomialFalloff,
    "LinearFalloff": ssao.LinearFalloff,
    "SmoothstepFalloff": ssao.SmoothstepFalloff,
}
_TOP = ("format", "format_version", "jaxfx_version", "estimator", "units", "ssao", "bilateral", "ao_kernel", "fit")
_BILATERAL = ("sigma_space", "depth_sigma", "normal_power")


def _version() -> str:
    try:
        return metadata.version("jaxfx")
    except metadata.PackageNotFoundError:
        return "unknown"


def _scalar(where: str, v: Any) -> float:
    a = np.asarray(v)
    if a.ndim != 0 or not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{where} must be a number, got {v!r}")
    f = float(a)
    if not math.isfinite(f):
        raise ValueError(f"{where} must be finite, got {f}")
    return f


def _fields(module: eqx.Module) -> list[str]:
    return [f.name for f in dataclasses.fields(module)]


def params_to_dict(
    estimator: str, ssao_params: eqx.Module, *, bilateral: Any = None, ao_kernel: Any = None, fit: Any = None
) -> dict[str, Any]:
    """The JSON-ready dict of a params set in reach units (module docstring for the layout).

    Args:
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS`.
      ssao_params: that estimator's params Module, ``radius`` in units of the reach.
      bilateral: optional :class:`~jaxfx.effects.bilateral.BilateralParams`.
      ao_kernel: optional half-kernel weights ``(K,)``, ``K >= 2`` (centre first), positive.
      fit: optional JSON-serialisable notes stored under ``"fit"``.

    Returns:
      A dict of plain Python numbers, lists and strings.

    Raises:
      ValueError: unknown estimator, params of another estimator, non-finite values.
      TypeError: ``bilateral`` is not a BilateralParams.
    """
    fn = "params_to_dict"
    if estimator not in _PARAMS:
        raise ValueError(f"{fn}: estimator must be one of {tuple(_PARAMS)}, got {estimator!r}")
    cls = _PARAMS[estimator]
    if type(ssao_params) is not cls:
        raise ValueError(
            f"{fn}: ssao_params must be a {cls.__name__} for {estimator!r}, got {type(ssao_params).__name__}"
        )
    body: dict[str, Any] = {}
    for name in _fields(ssao_params):
        v = getattr(ssao_params, name)
        if isinstance(v, ssao.AbstractFalloff):
            body[name] = {"type": type(v).__name__} | {
                k: _scalar(f"{fn}: ssao.{name}.{k}", getattr(v, k)) for k in _fields(v)
            }
        else:
            body[name] = _scalar(f"{fn}: ssao.{name}", v)
    out: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "jaxfx_version": _version(),
        "estimator": estimator,
        "units": "reach",
        "ssao": body,
    }
    if bilateral is not None:
        if not isinstance(bilateral, BilateralParams):
            raise TypeError(f"{fn}: bilateral must be a BilateralParams, got {type(bilateral).__name__}")
        out["bilateral"] = {k: _scalar(f"{fn}: bilateral.{k}", getattr(bilateral, k)) for k in _BILATERAL}
    if ao_kernel is not None:
        k = np.asarray(ao_kernel, np.float64)
        if k.ndim != 1 or k.size < 1 or not np.all(np.isfinite(k)) or np.any(k < 0) or k.sum() <= 0:
            raise ValueError(f"{fn}: ao_kernel must be 1D finite weights >= 0 with a positive sum, got {ao_kernel!r}")
        if k.size < 2:
            raise ValueError(f"{fn}: ao_kernel needs the centre and at least one side weight, got {ao_kernel!r}")
        out["ao_kernel"] = [float(x) for x in k]
    if fit is not None:
        out["fit"] = fit
    return out


def _need(d: dict, key: str, where: str) -> Any:
    if key not in d:
        raise ValueError(f"{where}: missing field {key!r}")
    return d[key]


def _unknown(d: dict, allowed: tuple[str, ...], where: str) -> None:
    extra = sorted(set(d) - set(allowed))
    if extra:
        raise ValueError(f"{where}: unknown field(s) {extra}; expected only {list(allowed)}")


def params_from_dict(d: Any, *, source: str = "params", estimator: str | None = None) -> dict[str, Any]:
    """Parse a params dict (the layout of the module docstring) into Modules, reach units.

    Args:
      d: the parsed JSON object.
      source: the name used in error messages (a file path).
      estimator: if given, the estimator the file must be for.

    Returns:
      ``{"estimator": str, "ssao": params Module, "jaxfx_version": str}`` plus
      ``"bilateral"`` (BilateralParams), ``"ao_kernel"`` (numpy ``(K,)``) and ``"fit"`` when present.

    Raises:
      ValueError: wrong format, another estimator than ``estimator``, missing or unknown
        fields, non-finite or out-of-range numbers; the message names ``source`` and the field.
    """
    where = f"load_params: {source}"
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(d).__name__}")
    _unknown(d, _TOP, where)
    if _need(d, "format", where) != FORMAT:
        raise ValueError(f"{where}: field 'format' must be {FORMAT!r}, got {d['format']!r}")
    if _need(d, "format_version", where) != FORMAT_VERSION:
        raise ValueError(f"{where}: field 'format_version' must be {FORMAT_VERSION}, got {d['format_version']!r}")
    if _need(d, "units", where) != "reach":
        raise ValueError(f"{where}: field 'units' must be 'reach', got {d['units']!r}")
    name = _need(d, "estimator", where)
    if name not in _PARAMS:
        raise ValueError(f"{where}: field 'estimator' must be one of {tuple(_PARAMS)}, got {name!r}")
    if estimator is not None and name != estimator:
        raise ValueError(f"{where}: the file holds params of estimator {name!r}, not of {estimator!r}")
    cls = _PARAMS[name]
    body = _need(d, "ssao", where)
    if not isinstance(body, dict):
        raise ValueError(f"{where}: field 'ssao' must be an object, got {type(body).__name__}")
    template = cls()
    names = _fields(template)
    _unknown(body, tuple(names), f"{where}: field 'ssao'")
    kwargs: dict[str, Any] = {}
    for fname in names:
        v = _need(body, fname, f"{where}: field 'ssao'")
        if isinstance(getattr(template, fname), ssao.AbstractFalloff):
            if not isinstance(v, dict):
                raise ValueError(f"{where}: field 'ssao.{fname}' must be an object, got {v!r}")
            kind = _need(v, "type", f"{where}: field 'ssao.{fname}'")
            if kind not in _FALLOFFS:
                raise ValueError(f"{where}: field 'ssao.{fname}.type' must be one of {tuple(_FALLOFFS)}, got {kind!r}")
            fcls = _FALLOFFS[kind]
            fnames = _fields(fcls())
            _unknown(v, ("type", *fnames), f"{where}: field 'ssao.{fname}'")
            fk = {
                k: _scalar(f"{where}: field 'ssao.{fname}.{k}'", _need(v, k, f"{where}: field 'ssao.{fname}'"))
                for k in fnames
            }
            kwargs[fname] = _build(fcls, fk, f"{where}: field 'ssao.{fname}'")
        else:
            kwargs[fname] = _scalar(f"{where}: field 'ssao.{fname}'", v)
    out: dict[str, Any] = {
        "estimator": name,
        "ssao": _build(cls, kwargs, f"{where}: field 'ssao'"),
        "jaxfx_version": str(d.get("jaxfx_version", "unknown")),
    }
    if "bilateral" in d:
        b = d["bilateral"]
        if not isinstance(b, dict):
            raise ValueError(f"{where}: field 'bilateral' must be an object, got {b!r}")
        _unknown(b, _BILATERAL, f"{where}: field 'bilateral'")
        bk = {
            k: _scalar(f"{where}: field 'bilateral.{k}'", _need(b, k, f"{where}: field 'bilateral'"))
            for k in _BILATERAL
        }
        out["bilateral"] = _build(BilateralParams, bk, f"{where}: field 'bilateral'")
    if "ao_kernel" in d:
        k = d["ao_kernel"]
        if not isinstance(k, list) or not k:
            raise ValueError(f"{where}: field 'ao_kernel' must be a non-empty list of numbers, got {k!r}")
        arr = np.asarray([_scalar(f"{where}: field 'ao_kernel[{i}]'", x) for i, x in enumerate(k)])
        if np.any(arr < 0) or arr.sum() <= 0:
            raise ValueError(f"{where}: field 'ao_kernel' must be weights >= 0 with a positive sum, got {k!r}")
        if arr.size < 2:  # the kernel denoiser's radius is len - 1, and must be >= 1
            raise ValueError(f"{where}: field 'ao_kernel' needs the centre and at least one side weight, got {k!r}")
        out["ao_kernel"] = arr
    if "fit" in d:
        out["fit"] = d["fit"]
    return out


def _build(cls: type, kwargs: dict[str, Any], where: str) -> Any:
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{where}: {e}") from None


def save_params(
    path: str | os.PathLike,
    estimator: str,
    ssao_params: eqx.Module,
    *,
    bilateral: Any = None,
    ao_kernel: Any = None,
    fit: Any = None,
) -> Path:
    """Write a params file (JSON, reach units; :func:`params_to_dict` for the arguments).

    Args:
      path: the file to write (parent directories are created).
      estimator, ssao_params, bilateral, ao_kernel, fit: as :func:`params_to_dict`.

    Returns:
      The path written.

    Raises:
      ValueError, TypeError: as :func:`params_to_dict`.
    """
    d = params_to_dict(estimator, ssao_params, bilateral=bilateral, ao_kernel=ao_kernel, fit=fit)
    text = (json.dumps(d, indent=1) + "\n").encode()
    return atomic_write(path, lambda f: f.write(text))  # a temporary file renamed: never half written


def load_params(path: str | os.PathLike, *, estimator: str | None = None) -> dict[str, Any]:
    """Read a params file; ``"fitted:NAME"`` reads the shipped fit of estimator NAME.

    Args:
      path: a JSON file path, ``"fitted:<estimator>"`` or ``"fitted:<estimator>_<denoiser>"``
        (:func:`fitted_path`).
      estimator: if given, the estimator the file must be for.

    Returns:
      As :func:`params_from_dict`: ``"estimator"``, ``"ssao"`` (reach units) and the optional keys.

    Raises:
      ValueError: unreadable file, invalid JSON, or any field error (naming the file and field).
    """
    s = os.fspath(path)
    if s.startswith("fitted:"):
        p = fitted_path(s[len("fitted:") :])
    else:
        p = Path(s)
    try:
        text = p.read_text()
    except OSError as e:
        raise ValueError(f"load_params: cannot read {p}: {e.strerror or e}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"load_params: {p} is not valid JSON: {e}") from None
    return params_from_dict(d, source=str(p), estimator=estimator)


def _check_reach(fn: str, reach: Any) -> Any:
    if isinstance(reach, jax.core.Tracer):
        return reach
    r = _scalar(f"{fn}: reach", reach)
    if not r > 0:
        raise ValueError(f"{fn}: reach must be > 0, got {r}")
    return r


def _scale_radius(fn: str, params: Any, factor: Any) -> Any:
    if isinstance(params, dict):
        out = dict(params)
        out["ssao"] = _scale_radius(fn, _need(params, "ssao", fn), factor)
        return out
    if not isinstance(params, tuple(_PARAMS.values())):
        raise TypeError(
            f"{fn}: params must be an SSAO params Module or a load_params dict, got {type(params).__name__}"
        )
    return eqx.tree_at(lambda p: p.radius, params, params.radius * factor)


def default_reach(hit_depths: Any, max_distance: float | None = None) -> float:
    """The reach ``D`` a scene's fitted params are scaled by (the fit's definition): the
    scene's AO ray length ``max_distance`` when it has one, else 0.15 x the median depth of
    its hit pixels (1.0 when there are none). :func:`jaxfx.fit.prepare_scene` and the report
    both use it, so fitted params and the errors reported for them agree on ``D``.

    Args:
      hit_depths: the linear view depths of the hit pixels (any shape, world units).
      max_distance: the scene's ``ao.max_distance``, or None (unbounded rays).

    Returns:
      float: ``D`` in world units.
    """
    if max_distance is not None:
        return float(max_distance)
    d = np.asarray(hit_depths, np.float64).reshape(-1)
    return 0.15 * float(np.median(d)) if d.size else 1.0


def to_world(params: Any, reach: Any) -> Any:
    """Params in reach units -> the Module the effect takes for ground truth bounded at ``reach``.

    Args:
      params: an SSAO params Module (radius in units of the reach) or a :func:`load_params` dict.
      reach: the reach ``D`` in world units (> 0), a number or scalar array.

    Returns:
      The same kind of object with ``radius`` multiplied by ``reach``.

    Raises:
      ValueError: ``reach`` not a positive number. TypeError: ``params`` of another kind.
    """
    return _scale_radius("to_world", params, _check_reach("to_world", reach))


def to_reach_units(params: Any, reach: Any) -> Any:
    """Inverse of :func:`to_world`: world-unit params -> radius as a fraction of ``reach``.

    Args:
      params: an SSAO params Module in world units or a dict holding one under ``"ssao"``.
      reach: the reach ``D`` in world units (> 0).

    Returns:
      The same kind of object with ``radius`` divided by ``reach``.

    Raises:
      ValueError: ``reach`` not a positive number. TypeError: ``params`` of another kind.
    """
    return _scale_radius("to_reach_units", params, 1.0 / _check_reach("to_reach_units", reach))


DENOISED_FITS = ("kernel", "bilateral")
"""Denoisers with a shipped fit beside an estimator's: ``fitted:<estimator>_<denoiser>``."""


def fitted_path(estimator: str) -> Path:
    """Path of a shipped fitted params file: ``jaxfx/data/fitted/<name>.json``.

    Args:
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS` (the SSAO fit), or
        ``"<estimator>_<denoiser>"`` with a denoiser of :data:`DENOISED_FITS` (the estimator's
        params with that denoiser's fitted on its low-sample output, e.g. ``"hemisphere_kernel"``;
        shipped for the estimators ``scripts/fit_blur.py`` was run for).

    Returns:
      The path (for an estimator name it exists in every installed package).

    Raises:
      ValueError: an unknown name, or a denoiser fit that is not shipped.
    """
    base, _, denoiser = str(estimator).partition("_")
    if base not in _PARAMS or (denoiser and denoiser not in DENOISED_FITS):
        raise ValueError(
            f"fitted_params: name must be one of {tuple(_PARAMS)} or '<estimator>_<denoiser>' with a denoiser of "
            f"{DENOISED_FITS}, got {estimator!r}"
        )
    path = Path(str(resources.files("jaxfx") / "data" / "fitted" / f"{estimator}.json"))
    if denoiser and not path.exists():
        raise ValueError(f"fitted_params: no shipped denoiser fit {estimator!r} ({path} does not exist)")
    return path


def fitted_params(estimator: str) -> dict[str, Any]:
    """The shipped fitted params of ``estimator`` (reach units): :func:`load_params` of :func:`fitted_path`.

    Args:
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS`, or ``"<estimator>_<denoiser>"``
        (:func:`fitted_path`).

    Returns:
      ``{"estimator", "ssao", ...}`` as :func:`load_params`; apply with :func:`to_world`.

    Raises:
      ValueError: unknown estimator, or a missing / invalid shipped file.
    """
    return load_params(fitted_path(estimator), estimator=str(estimator).partition("_")[0])
