"""Parameter spaces of the fits: which fields of which Module are fitted, and how each is kept
in its meaningful range by a change of variables (docs/design.md#fitting).

The solver sees one flat unconstrained vector ``y``; :meth:`Space.decode` maps it to values:

* ``"log"``: ``v = exp(y)`` (positive: radii, epsilons, intensities, powers, sigmas).
* ``"sigmoid"``: ``v = lo + (hi - lo) sigmoid(y)`` (bounded: biases, angles, thin-occluder
  compensation in ``[0, hi]``, the 1-D searched fields).
* ``"below"``: ``v = other sigmoid(y)`` with ``other`` another field's value: a falloff's
  ``start`` in ``[0, end)``, so start < end always holds.

Every field knows its Module path (``"ssao.falloff.start"``, ``"bilateral.depth_sigma"``,
``"ao_kernel.2"``). ``search`` fields (no gradient: pixel-snapped sample positions) are left out
of the gradient fit and found by a bounded 1-D search around it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx.effects import ssao

__all__ = ["Field", "Space", "ssao_space", "bilateral_space", "kernel_space", "default_reach_params", "KINDS"]

KINDS = ("log", "sigmoid", "below")
_EDGE = 1e-3  # encoded values keep this fraction of a bounded range away from its ends


@dataclasses.dataclass(frozen=True)
class Field:
    """One fitted scalar: ``path`` (dotted, from the top of the params dict), ``kind`` (one of
    :data:`KINDS`), bounds ``lo``/``hi`` for ``"sigmoid"``, the path of the upper field for
    ``"below"`` (``other``), and ``search=True`` for fields without gradient (1-D search)."""

    path: str
    kind: str
    lo: float = 0.0
    hi: float = 1.0
    other: str | None = None
    search: bool = False


@dataclasses.dataclass(frozen=True)
class Space:
    """An ordered tuple of :class:`Field` (hashable: a static argument of compiled fits).

    ``below`` fields must come after the field they refer to."""

    fields: tuple[Field, ...]

    @property
    def names(self) -> tuple[str, ...]:
        """The fields' paths, in order."""
        return tuple(f.path for f in self.fields)

    def __len__(self) -> int:
        return len(self.fields)

    def decode(self, y: jax.Array) -> dict[str, jax.Array]:
        """Values ``{path: scalar}`` of the unconstrained vector ``y`` ``(n,)``."""
        out: dict[str, jax.Array] = {}
        for i, f in enumerate(self.fields):
            yi = y[i]
            if f.kind == "log":
                out[f.path] = jnp.exp(yi)
            elif f.kind == "sigmoid":
                out[f.path] = f.lo + (f.hi - f.lo) * jax.nn.sigmoid(yi)
            else:
                out[f.path] = out[f.other] * jax.nn.sigmoid(yi)
        return out

    def encode(self, values: dict[str, Any]) -> np.ndarray:
        """The unconstrained vector (float64 numpy ``(n,)``) of ``values`` ``{path: number}``;
        values at or beyond a bound are pulled inside it by 0.1% of the range."""
        y = np.zeros(len(self.fields))
        for i, f in enumerate(self.fields):
            v = float(values[f.path])
            if f.kind == "log":
                y[i] = math.log(max(v, 1e-12))
            else:
                lo, hi = (f.lo, f.hi) if f.kind == "sigmoid" else (0.0, float(values[f.other]))
                s = min(max((v - lo) / (hi - lo), _EDGE), 1.0 - _EDGE)
                y[i] = math.log(s / (1.0 - s))
        return y


def _get(tree: Any, path: str) -> Any:
    node = tree
    for part in path.split("."):
        node = node[int(part)] if part.isdigit() else (node[part] if isinstance(node, dict) else getattr(node, part))
    return node


def values_of(space: Space, params: dict[str, Any]) -> dict[str, float]:
    """The values of the fields of ``space`` in a params dict.

    Args:
      space: the fields. params: ``{"ssao": Module, ...}``.

    Returns:
      ``{path: float}``.

    Raises:
      KeyError, AttributeError: a path not in ``params``.
    """
    return {f.path: float(np.asarray(_get(params, f.path))) for f in space.fields}


def apply(params: dict[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    """A copy of the params dict with fields replaced (works under tracing).

    Args:
      params: ``{"ssao": Module, ...}``. values: ``{path: value}`` (numbers, arrays or tracers).

    Returns:
      The new params dict (the input is unchanged).

    Raises:
      KeyError, AttributeError: a path not in ``params``.
    """
    out = dict(params)
    by_top: dict[str, dict[str, Any]] = {}
    for path, v in values.items():
        top, _, rest = path.partition(".")
        by_top.setdefault(top, {})[rest] = v
    for top, sub in by_top.items():
        node = out[top]
        if top == "ao_kernel":
            k = jnp.asarray(node)
            for rest, v in sub.items():
                k = k.at[int(rest)].set(jnp.asarray(v, k.dtype))
            out[top] = k
            continue
        for rest, v in sub.items():
            parts = rest.split(".")
            node = eqx.tree_at(lambda m, parts=parts: _get(m, ".".join(parts)), node, jnp.asarray(v))
        out[top] = node
    return out


def _falloff_fields(prefix: str, falloff: Any, *, fixed_end: bool = False) -> list[Field]:
    if isinstance(falloff, ssao.PolynomialFalloff):
        return [Field(f"{prefix}.power", "log"), Field(f"{prefix}.exponent", "log")]
    if isinstance(falloff, (ssao.LinearFalloff, ssao.SmoothstepFalloff)):
        end = [] if fixed_end else [Field(f"{prefix}.end", "log")]
        return [*end, Field(f"{prefix}.start", "below", other=f"{prefix}.end")]
    raise TypeError(f"ssao_space: falloff must be one of the ssao falloff classes, got {type(falloff).__name__}")


def ssao_space(estimator: str, params: Any = None) -> Space:
    """The fitted fields of ``estimator``'s params (``params``: its Module, for the falloff class).

    Args:
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS`.
      params: the params Module whose falloff family is fitted (default: the estimator's).

    Returns:
      The :class:`Space` (paths under ``"ssao."``): radius (log, reach units), biases
      (sigmoid in [0, 0.5] of the radius; hbao's angle in [0, 1.2] rad), epsilons, intensities,
      strengths, contrasts and powers (log), falloff ``power``/``exponent`` (log) or ``end`` (log)
      and ``start`` (below end), gtao's thin-occluder compensation (sigmoid in [0, 4]).
      gtao's ``sample_distribution_power`` (in [0.5, 4]) and crytek's ``radius`` are ``search``
      fields. gtao's ``radius_multiplier`` and falloff ``end`` are held (the radius covers them).

    Raises:
      ValueError: unknown estimator. TypeError: unknown falloff class.
    """
    if estimator not in ssao.ESTIMATORS:
        raise ValueError(f"ssao_space: estimator must be one of {ssao.ESTIMATORS}, got {estimator!r}")
    p = ssao.default_params(estimator) if params is None else params
    fo = _falloff_fields("ssao.falloff", p.falloff, fixed_end=estimator == "gtao")
    if estimator == "gtao" and not isinstance(p.falloff, ssao.PolynomialFalloff):
        fo = [Field("ssao.falloff.start", "sigmoid", 0.0, 1.0)]

    def log(*names: str) -> list[Field]:
        return [Field(f"ssao.{n}", "log") for n in names]

    bias = Field("ssao.bias", "sigmoid", 0.0, 0.5)
    table = {
        "crytek": [Field("ssao.radius", "sigmoid", 0.1, 4.0, search=True), *fo, *log("contrast")],
        "hemisphere": [*log("radius"), bias, *fo, *log("power")],
        "sao": [*log("radius"), bias, *log("epsilon", "intensity"), *fo, *log("power")],
        "hbao": [*log("radius"), Field("ssao.angle_bias", "sigmoid", 0.0, 1.2), *log("strength"), *fo],
        "gtao": [
            *log("radius"),
            *fo,
            Field("ssao.thin_occluder_compensation", "sigmoid", 0.0, 4.0),
            *log("final_power"),
            Field("ssao.sample_distribution_power", "sigmoid", 0.5, 4.0, search=True),
        ],
    }
    return Space(tuple(table[estimator]))


def bilateral_space() -> Space:
    """The bilateral denoiser's fitted fields.

    Returns:
      ``bilateral.sigma_space``, ``bilateral.depth_sigma``, ``bilateral.normal_power`` (log).

    Raises:
      Nothing.
    """
    return Space(tuple(Field(f"bilateral.{k}", "log") for k in ("sigma_space", "depth_sigma", "normal_power")))


def kernel_space(radius: int) -> Space:
    """The fitted fields of a symmetric separable kernel of ``2 radius + 1`` taps.

    Args:
      radius: taps each side (>= 1).

    Returns:
      ``ao_kernel.1 .. ao_kernel.radius`` (log), relative to the centre weight, held at 1
      (the pass normalises, so only ratios matter).

    Raises:
      Nothing.
    """
    return Space(tuple(Field(f"ao_kernel.{i}", "log") for i in range(1, radius + 1)))


def default_reach_params(estimator: str, *, final_power_one: bool = True) -> eqx.Module:
    """The estimator's published defaults at the reach: radius (times ``radius_multiplier`` for
    gtao) equal to the reach, i.e. ``radius = 1`` (gtao ``1 / 1.457``) in reach units.

    Args:
      estimator: one of :data:`jaxfx.effects.ssao.ESTIMATORS`.
      final_power_one: gtao's ``final_power`` 1 (the ground truth's quantity) instead of 2.2.

    Returns:
      The params Module, radius in reach units.

    Raises:
      ValueError: unknown estimator.
    """
    p = ssao.default_params(estimator)
    mult = float(np.asarray(getattr(p, "radius_multiplier", 1.0)))
    p = eqx.tree_at(lambda m: m.radius, p, np.asarray(1.0 / mult, np.asarray(p.radius).dtype))
    if estimator == "gtao" and final_power_one:
        p = eqx.tree_at(lambda m: m.final_power, p, np.asarray(1.0, np.asarray(p.final_power).dtype))
    return p


__all__ += ["values_of", "apply"]
