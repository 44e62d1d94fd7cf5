"""Parameters of the SSAO estimators: one ``equinox.Module`` per estimator, defaults from
the published implementations (docs/ssao.md#estimators-and-defaults).

Every field is a differentiable scalar (or a falloff Module); ``radius`` is in view-space
units and every other length is relative to it.
"""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks
from jaxfx._numerics import concrete
from jaxfx.effects.ssao._core import check_finite_fields, param_field
from jaxfx.effects.ssao.falloff import AbstractFalloff, LinearFalloff, PolynomialFalloff, SmoothstepFalloff

__all__ = ["CrytekParams", "HemisphereParams", "SAOParams", "HBAOParams", "GTAOParams"]


class _Params(eqx.Module):
    """Every concrete field finite (trace-time), ``radius > 0``; traced fields are checked
    when the estimator runs (``eqx.error_if``, docs/ssao.md#conventions)."""

    def __check_init__(self):
        falloff = getattr(self, "falloff", None)
        if not isinstance(falloff, AbstractFalloff):  # it is called per sample: fail here, by name
            raise TypeError(
                f"{type(self).__name__}: falloff must be a falloff Module (e.g. LinearFalloff()), "
                f"got {type(falloff).__name__}"
            )
        check_finite_fields(self)
        _checks.check_positive(type(self).__name__, "radius", self.radius)

    def range_check(self) -> tuple[Any, str] | None:
        """``(ok, message)``: a bool array, True where the fields other than the radius are in
        their ranges (the traced values' run-time check, ``eqx.error_if``; concrete ones are
        checked at construction), or None where there is nothing to check."""
        return None


class CrytekParams(_Params):
    """Parameters of :func:`~jaxfx.effects.ssao.crytek` (defaults: Mittring 2007's shader).

    ``radius``: sphere radius (view-space units; default 0.5). ``falloff``: range check,
    a weight of the relative depth difference ``t = max(z_p - z_s, 0) / z_s`` of the
    fetched occluder in front of the pixel; each sample's accessibility is pulled toward
    1/2 by ``1 - w``. Default ``LinearFalloff(0, 1)`` = the original ``lerp(test, 0.5,
    sat((z_p - z_s)/z_s))``. ``contrast``: ``AO = sat(A + contrast A^2)`` (default 1).
    """

    radius: jax.Array = param_field(0.5)
    falloff: AbstractFalloff = eqx.field(default_factory=lambda: LinearFalloff(start=0.0, end=1.0))
    contrast: jax.Array = param_field(1.0)


class HemisphereParams(_Params):
    """Parameters of :func:`~jaxfx.effects.ssao.hemisphere` (defaults: Chapman 2013 / LearnOpenGL).

    ``radius``: hemisphere radius (view-space units; 0.5). ``bias``: depth and normal
    comparison bias, in units of the radius (0.05, LearnOpenGL's 0.025 at radius 0.5).
    ``falloff``: range check of ``t = |z_p - z_s| / R`` (default :class:`SmoothstepFalloff`
    ``(1, 3)``, matching ``smoothstep(0, 1, R/|z_p - z_s|)`` at R and 2R). ``power``:
    ``V = (1 - occlusion)^power`` (1).
    """

    radius: jax.Array = param_field(0.5)
    bias: jax.Array = param_field(0.05)
    falloff: AbstractFalloff = eqx.field(default_factory=SmoothstepFalloff)
    power: jax.Array = param_field(1.0)


class SAOParams(_Params):
    """Parameters of :func:`~jaxfx.effects.ssao.sao` (defaults: McGuire et al. 2012's G3D shader at R = 1 m).

    ``radius``: disk radius (view-space units; 0.5). ``bias``: ``v.n`` bias in units of the
    radius (0.012). ``epsilon``: in units of the radius squared (0.01). ``intensity``
    (1; SAO's ``intensity / R^6`` with the window's ``R^6`` taken by the falloff, times R to
    be scale-free). ``falloff`` of ``t = |v| / R``: default ``PolynomialFalloff(2, 3)`` =
    SAO's ``(R^2 - v.v)^3 / R^6``. ``power``: Alchemy's contrast exponent k (1).
    """

    radius: jax.Array = param_field(0.5)
    bias: jax.Array = param_field(0.012)
    epsilon: jax.Array = param_field(0.01)
    intensity: jax.Array = param_field(1.0)
    falloff: AbstractFalloff = eqx.field(default_factory=lambda: PolynomialFalloff(power=2.0, exponent=3.0))
    power: jax.Array = param_field(1.0)

    def __check_init__(self):
        # epsilon 0 makes the receiving pixel's own tap 0/0
        _checks.check_positive("SAOParams", "epsilon", self.epsilon)

    def range_check(self) -> tuple[Any, str] | None:  # noqa: D102 (see _Params)
        return jnp.all(self.epsilon > 0), "SAOParams: epsilon must be > 0"


class HBAOParams(_Params):
    """Parameters of :func:`~jaxfx.effects.ssao.hbao` (defaults: NVIDIA SDK 10 HBAO sample).

    ``radius``: search radius (view-space units; 0.5). ``angle_bias``: tangent bias in radians
    (30 degrees). ``strength``: contrast (1.25; divided by ``1 - sin(angle_bias)`` as the SDK
    does). ``falloff`` ``W`` of ``t = r / R``: default ``PolynomialFalloff(2, 1)`` =
    ``1 - r^2/R^2``. Samples with ``W = 0`` (beyond the radius) do not raise the horizon.
    """

    radius: jax.Array = param_field(0.5)
    angle_bias: jax.Array = param_field(math.radians(30.0))
    strength: jax.Array = param_field(1.25)
    falloff: AbstractFalloff = eqx.field(default_factory=lambda: PolynomialFalloff(power=2.0, exponent=1.0))

    def __check_init__(self):
        # the strength is divided by 1 - sin(angle_bias)
        bias = concrete(self.angle_bias)
        if bias is not None and not np.all((bias >= 0) & (bias < 0.5 * math.pi)):
            raise ValueError(f"HBAOParams: angle_bias must be in [0, pi/2) radians, got {bias}")

    def range_check(self) -> tuple[Any, str] | None:  # noqa: D102 (see _Params)
        ok = (self.angle_bias >= 0) & (self.angle_bias < 0.5 * math.pi)
        return jnp.all(ok), "HBAOParams: angle_bias must be in [0, pi/2) radians"


class GTAOParams(_Params):
    """Parameters of :func:`~jaxfx.effects.ssao.gtao` (defaults: XeGTAO 1.30's ``XE_GTAO_DEFAULT_*``).

    ``radius``: effect radius (view-space units; 0.5); ``radius_multiplier`` (1.457) scales
    it to the effective radius ``R``. ``falloff`` of ``t = |d'| / R`` with
    ``d' = (dx, dy, dz (1 + thin_occluder_compensation))`` the view-space offset to the
    sample: default ``LinearFalloff(1 - 0.615, 1)`` (falloff range 0.615); the sample's
    horizon is lerped toward the tangent by ``1 - w``. ``sample_distribution_power`` (2.0):
    step ``k`` sits at ``((k + jitter)/steps)^power`` of the screen radius (zero gradient:
    positions are snapped to pixels). ``thin_occluder_compensation`` (0.0).
    ``final_power`` (2.2): ``V^final_power``; 1 gives the ground-truth quantity.
    """

    radius: jax.Array = param_field(0.5)
    radius_multiplier: jax.Array = param_field(1.457)
    falloff: AbstractFalloff = eqx.field(default_factory=LinearFalloff)
    sample_distribution_power: jax.Array = param_field(2.0)
    thin_occluder_compensation: jax.Array = param_field(0.0)
    final_power: jax.Array = param_field(2.2)

    def __check_init__(self):
        _checks.check_positive("GTAOParams", "radius_multiplier", self.radius_multiplier)

    def range_check(self) -> tuple[Any, str] | None:  # noqa: D102 (see _Params)
        return jnp.all(self.radius_multiplier > 0), "GTAOParams: radius_multiplier must be > 0"
