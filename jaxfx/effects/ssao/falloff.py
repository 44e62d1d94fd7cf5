"""Falloff families of the SSAO estimators: the weight ``w(t)`` of a normalised sample distance.

Every params Module of :mod:`jaxfx.effects.ssao` has a ``falloff`` field holding one of these;
every field is differentiable (fit them with optimistix). See docs/ssao.md#estimators-and-defaults.
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxfx import _checks
from jaxfx.effects.ssao._core import check_finite_fields, param_field
from jaxfx.effects.ssao._math import safe_pow

__all__ = ["AbstractFalloff", "PolynomialFalloff", "LinearFalloff", "SmoothstepFalloff"]


class AbstractFalloff(eqx.Module):
    """Attenuation ``w(t)`` in [0, 1] of a normalised sample distance ``t >= 0``
    (distance divided by the estimator's radius). Subclasses are the falloff families; their
    fields must be finite."""

    def __check_init__(self):
        check_finite_fields(self)

    def range_check(self) -> tuple[Any, str] | None:
        """``(ok, message)`` for the fields' ranges beyond finiteness (checked at construction
        when concrete, by the estimators with ``eqx.error_if`` when traced), or None."""
        return None

    @abc.abstractmethod
    def __call__(self, t: jax.Array) -> jax.Array:
        """Weights for distances ``t`` (any shape), same shape and dtype."""


class PolynomialFalloff(AbstractFalloff):
    """Polynomial window ``w(t) = max(0, 1 - t^power)^exponent``: 1 at 0, 0 from ``t = 1``.

    ``power=2, exponent=1`` is HBAO's ``W(r) = 1 - r^2/R^2``; ``power=2, exponent=3`` is
    SAO's ``(R^2 - v.v)^3 / R^6``. Both fields are differentiable (power > 0, exponent > 0).
    """

    power: jax.Array = param_field(2.0)
    exponent: jax.Array = param_field(1.0)

    def __check_init__(self):
        _checks.check_positive("PolynomialFalloff", "power", self.power)
        _checks.check_positive("PolynomialFalloff", "exponent", self.exponent)

    def range_check(self) -> tuple[Any, str] | None:  # noqa: D102 (see AbstractFalloff)
        ok = jnp.all(self.power > 0) & jnp.all(self.exponent > 0)
        return ok, "PolynomialFalloff: power and exponent must be > 0"

    def __call__(self, t: jax.Array) -> jax.Array:
        base = 1.0 - safe_pow(t, self.power)
        return safe_pow(jnp.maximum(base, 0.0), self.exponent)


def _linear_decay(t: jax.Array, start: jax.Array, end: jax.Array) -> jax.Array:
    """``clip((end - t) / (end - start), 0, 1)``: 1 up to ``start``, linear down to 0 at ``end``.
    When ``end - start`` is below ``1e-6 |end|`` the decay is that narrow (a hard cut at
    ``end`` for every practical purpose)."""
    start, end = jnp.asarray(start, t.dtype), jnp.asarray(end, t.dtype)
    width = jnp.maximum(end - start, 1e-6 * jnp.abs(end) + jnp.finfo(t.dtype).tiny)
    inv = 1.0 / width  # a scalar: one divide per call, not one per sample
    return jnp.clip(end * inv - t * inv, 0.0, 1.0)


class LinearFalloff(AbstractFalloff):
    """Linear range ``w(t) = clip((end - t) / (end - start), 0, 1)``: 1 up to ``start``,
    0 from ``end`` (a hard cut at ``end`` if ``end <= start``: a ramp ``1e-6 end`` wide).

    Defaults are XeGTAO's: falloff range 0.615 of the radius, i.e. ``start = 1 - 0.615``,
    ``end = 1``. Fields differentiable.
    """

    start: jax.Array = param_field(1.0 - 0.615)
    end: jax.Array = param_field(1.0)

    def __call__(self, t: jax.Array) -> jax.Array:
        return _linear_decay(t, self.start, self.end)


class SmoothstepFalloff(AbstractFalloff):
    """Smoothstep range ``w(t) = s^2 (3 - 2 s)`` with ``s`` the :class:`LinearFalloff`
    ramp from ``start`` (w = 1) to ``end`` (w = 0); C1, so it suits fitting. Defaults
    ``start = 1, end = 3``: equal to LearnOpenGL's ``smoothstep(0, 1, R/|dz|)`` range check
    at ``|dz| = R`` (1) and ``|dz| = 2R`` (1/2), and 0 (instead of a long tail) beyond 3R.
    """

    start: jax.Array = param_field(1.0)
    end: jax.Array = param_field(3.0)

    def __call__(self, t: jax.Array) -> jax.Array:
        s = _linear_decay(t, self.start, self.end)
        return s * s * (3.0 - 2.0 * s)
