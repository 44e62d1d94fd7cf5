"""Screen-space ambient occlusion: five estimators behind one interface, with fittable falloffs.

Every estimator reads one frame's geometry - a :class:`~jaxfx.gbuffer.GBuffer`, depth
``(H, W)`` alone, or the packed normal+depth texture ``(H, W, 3)`` - and the
:class:`~jaxfx.camera.Camera` that rendered it, and returns visibility ``(H, W)`` in ``[0, 1]``
(1 = unoccluded; sky pixels are exactly 1) in the dtype of the depth:

* :func:`crytek` (Mittring 2007): depth only, sphere samples, the classic grey flats (0.75).
* :func:`hemisphere` (Chapman 2013 / LearnOpenGL): normal-oriented kernel with the normal
  comparison (planes never occlude themselves).
* :func:`sao` (McGuire et al. 2012): spiral taps, ``max(0, (v.n - bias)/(v.v + eps))``.
* :func:`hbao` (Bavoil & Sainz 2008): horizon marches along screen directions.
* :func:`gtao` (Jimenez et al. 2016, as XeGTAO 1.30): the cosine-weighted slice integral;
  with ``final_power=1`` it estimates the ray-traced ground truth's quantity.

:func:`ssao` dispatches by name or by params class; ``half_resolution=True`` runs on
:func:`jaxfx.gbuffer.downsample` and upsamples with
:func:`jaxfx.effects.bilateral.joint_upsample`. ``radius`` is in view-space units and every
other length parameter is relative to it (scale invariance). Options (sample counts,
``noise``, ``key``, ``softness``) are keyword-only and static; params are differentiable.
Conventions, defaults, accuracy and speed: docs/ssao.md; the formulas:
docs/references.md#ambient-occlusion.

Package map: one module per estimator (:mod:`.crytek`, :mod:`.hemisphere`, :mod:`.sao`,
:mod:`.hbao`, :mod:`.gtao`), :mod:`.falloff` and :mod:`.params` beside them, the shared frame
machinery in the private ``_core`` (tiles, fetches), ``_math`` and ``_noise``.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxfx import _checks
from jaxfx.camera import Camera, normals_from_depth, with_resolution
from jaxfx.effects.bilateral import joint_upsample
from jaxfx.effects.ssao import _core
from jaxfx.effects.ssao._noise import NOISES
from jaxfx.effects.ssao.crytek import crytek
from jaxfx.effects.ssao.falloff import AbstractFalloff, LinearFalloff, PolynomialFalloff, SmoothstepFalloff
from jaxfx.effects.ssao.gtao import gtao
from jaxfx.effects.ssao.hbao import hbao
from jaxfx.effects.ssao.hemisphere import hemisphere
from jaxfx.effects.ssao.params import CrytekParams, GTAOParams, HBAOParams, HemisphereParams, SAOParams
from jaxfx.effects.ssao.sao import sao
from jaxfx.gbuffer import GBuffer, downsample

__all__ = [
    "AbstractFalloff",
    "PolynomialFalloff",
    "LinearFalloff",
    "SmoothstepFalloff",
    "CrytekParams",
    "HemisphereParams",
    "SAOParams",
    "HBAOParams",
    "GTAOParams",
    "ESTIMATORS",
    "NOISES",
    "crytek",
    "hemisphere",
    "sao",
    "hbao",
    "gtao",
    "ssao",
    "default_params",
    "fitted_params",
]

_ESTIMATORS = {
    "crytek": (crytek, CrytekParams),
    "hemisphere": (hemisphere, HemisphereParams),
    "sao": (sao, SAOParams),
    "hbao": (hbao, HBAOParams),
    "gtao": (gtao, GTAOParams),
}
ESTIMATORS = tuple(_ESTIMATORS)


def fitted_params(estimator: str, *, reach: Any = None) -> eqx.Module:
    """The params Module of ``estimator`` fitted to ray-traced ground truth (shipped with jaxfx).

    The fits (``scripts/fit_ssao.py``, docs/design.md#fitting) store the radius as a fraction
    of the ground truth's reach ``D``; the other lengths are relative to the radius already.

    Args:
        estimator: one of :data:`ESTIMATORS`.
        reach: the reach ``D`` of the scene it is applied to, in world units (> 0); ``None``
            returns the params in reach units (radius as a fraction of ``D``).

    Returns:
        The estimator's params Module (e.g. :class:`HemisphereParams`), radius in world units
        when ``reach`` is given.

    Raises:
        ValueError: unknown estimator, no shipped fit for it, or ``reach`` not a positive number.
    """
    from jaxfx.effects import paramfile  # paramfile builds on this package

    d = paramfile.fitted_params(estimator)
    return d["ssao"] if reach is None else paramfile.to_world(d["ssao"], reach)


def default_params(estimator: str) -> eqx.Module:
    """The default params Module of an estimator.

    Args:
        estimator: one of :data:`ESTIMATORS`.

    Returns:
        A fresh params Module (e.g. :class:`GTAOParams` for ``"gtao"``) with the defaults.

    Raises:
        ValueError: ``estimator`` is not one of :data:`ESTIMATORS`.
    """
    _checks.check_choice("default_params", "estimator", estimator, ESTIMATORS)
    return _ESTIMATORS[estimator][1]()


def ssao(
    inputs: Any,
    camera: Camera,
    params: eqx.Module | None = None,
    *,
    estimator: str | None = None,
    half_resolution: bool = False,
    **options: Any,
) -> jax.Array:
    """Screen-space ambient occlusion: visibility (H, W) in [0, 1], sky 1 (docs/references.md#ambient-occlusion).

    Dispatches to the estimator named by ``estimator`` (``"crytek"``, ``"hemisphere"``,
    ``"sao"``, ``"hbao"``, ``"gtao"``); when it is None the estimator is the one whose params
    class ``params`` is, and ``"gtao"`` when both are None. ``options`` are that estimator's
    keyword options (sample/direction/slice/step counts, ``noise``, ``key``, ``softness``).

    ``half_resolution=True`` (H and W even): run on :func:`jaxfx.gbuffer.downsample` of the
    G-buffer (nearest-surface pixel of each 2x2 block) with the half-resolution camera and
    upsample with :func:`jaxfx.effects.bilateral.joint_upsample` guided by the full-resolution
    depth and normals (about 4x cheaper, softer contact shadows).

    Example: ``v = ssao(gbuffer, cam, estimator="hbao", directions=4, steps=4)``.

    Args:
        inputs: a :class:`~jaxfx.gbuffer.GBuffer` (depth + unit view-space normals), depth
            ``(H, W)`` alone (view-space units; normals reconstructed), or packed normal+depth
            ``(H, W, 3)``; any float dtype (half precision is computed in float32).
        camera: the :class:`~jaxfx.camera.Camera` that rendered it (same ``(H, W)``).
        params: the estimator's params Module, or None for its defaults.
        estimator: one of :data:`ESTIMATORS`, or None (from ``params``' class; gtao).
        half_resolution: run at half resolution and upsample (H and W even).
        **options: the estimator's keyword options: its counts (see each estimator), and for
            every estimator ``noise`` (``"tile4"``: 4x4 Bayer tile, ``"hilbert"``: R2 along a
            64x64 Hilbert curve, or ``"random"``, which needs ``key``), ``key`` (a PRNG key, only
            with ``noise="random"``) and ``softness`` (0: hard comparisons, or a finite number /
            scalar array > 0: their smooth forms, for fitting).

    Returns:
        Visibility ``(H, W)`` in [0, 1] (1 = unoccluded, sky exactly 1), in the depth's dtype.

    Raises:
        TypeError: wrong input, camera or params types, non-integer counts, options the
            estimator does not take.
        ValueError: shapes that do not match the camera, counts out of range, odd (H, W) with
            ``half_resolution``, unknown noise, a key without ``noise="random"``, or a params
            field that is not finite or out of range (traced fields: ``eqx.error_if`` when the
            program runs, docs/ssao.md#conventions).
    """
    fn = "ssao"
    if estimator is None:
        found = [name for name, (_, cls) in _ESTIMATORS.items() if isinstance(params, cls)]
        if params is not None and not found:
            raise TypeError(f"{fn}: params must be one of the estimators' params classes, got {type(params).__name__}")
        estimator = found[0] if found else "gtao"
    _checks.check_choice(fn, "estimator", estimator, ESTIMATORS)
    run, _ = _ESTIMATORS[estimator]
    if not half_resolution:
        return run(inputs, camera, params, **options)
    h, w = camera.shape
    geo = _core.geometry(fn, inputs, camera)
    if h % 2 or w % 2:
        raise ValueError(f"{fn}: half_resolution needs even (H, W), got {(h, w)}")
    if isinstance(inputs, GBuffer):  # every floating field in the compute dtype
        compute = jnp.dtype(geo.depth.dtype)
        full = jax.tree_util.tree_map(
            lambda x: x.astype(compute) if jnp.issubdtype(x.dtype, jnp.floating) else x, inputs
        )
        full = eqx.tree_at(lambda g: g.normal, full, geo.normal)  # sanitised
    else:
        normal = geo.normal
        if normal is None:  # from depth, in units of the radius (as the estimators do)
            radius = (default_params(estimator) if params is None else params).radius
            normal = normals_from_depth(camera, jnp.where(geo.sky, jnp.inf, geo.depth / radius))
        full = GBuffer(jnp.where(geo.sky, jnp.inf, geo.depth), normal)
    low = downsample(full)
    ao_low = run(low, with_resolution(camera, w // 2, h // 2), params, **options)
    out = joint_upsample(ao_low, low.depth, full.depth, full.normal)
    sky = ~(jnp.isfinite(full.depth) & (full.depth > 0)) | ~full.mask
    return jnp.where(sky, 1.0, jnp.clip(out, 0.0, 1.0)).astype(geo.dtype)
