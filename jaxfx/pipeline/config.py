"""The pipeline's static configuration: :class:`PipelineConfig` and the names it chooses from
(docs/design.md#pipeline).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from jaxfx import _checks, texture
from jaxfx.effects import ssao

__all__ = [
    "OUTPUTS",
    "DENOISERS",
    "PASSES",
    "PipelineConfig",
]

OUTPUTS = ("color", "ao", "ao_raw", "albedo")
"""Names ``render_frame`` can return: shaded colour ``(H, W, 3)``, denoised AO ``(H, W)``, raw
SSAO ``(H, W)``, the albedo after texture and decal passes ``(H, W, 3)``."""

DENOISERS = ("none", "gaussian", "kernel", "bilateral", "bilateral_2d")
"""AO denoise choices of :class:`PipelineConfig`."""

PASSES = ("texture", "sdf", "ssao", "denoise", "composite", "post")
"""The passes in order; each runs under ``jax.named_scope("jaxfx/<pass>")``."""


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """Static description of a frame's passes (hashable: pass it as a ``jit`` static argument).

    Attributes:
      estimator: SSAO estimator (one of :data:`jaxfx.effects.ssao.ESTIMATORS`) or None for no
        SSAO (AO is 1 everywhere, no SSAO and no denoise pass).
      ssao_options: the estimator's keyword options as ``((name, value), ...)``, e.g.
        ``(("samples", 16), ("softness", 0.05))``; a Mapping is accepted and sorted.
      half_resolution: run SSAO on the 2x2-downsampled G-buffer and upsample jointly (even H, W).
      denoise: one of :data:`DENOISERS` (default ``"bilateral"``).
      denoise_radius: taps each side of the denoiser (pixels, >= 1; default 4).
      texture: run the texture pass (needs ``materials``, uv and prim_id).
      decals: run the SDF decal pass (needs ``materials``, uv and prim_id).
      post_blur: Gaussian-blur the colour at the end.
      post_radius: taps each side of the post blur (pixels, >= 1; default 2).
      mip_filter: how the texture pass samples where a texture is minified (one of
        :data:`jaxfx.texture.MIP_FILTERS`, default ``"trilinear"``); where it is magnified the
        texture's own filter (the scene's) samples level 0.
      outputs: names from :data:`OUTPUTS` to return (default ``("color",)``).
      smooth_ssao: the SSAO pass runs the smooth estimator with the traced softness
        ``params.ssao_softness`` (its smooth comparisons, ``softness`` of
        :func:`jaxfx.effects.ssao.ssao`): one compiled program serves every softness, as a fit
        that anneals it toward 0 needs. At softness 0 the values are the hard estimator's up to
        rounding (a max taken as ``b + max(a - b, 0)``). Default False: the hard estimator, and
        ``params.ssao_softness`` is not read.

    Raises:
      ValueError: an unknown estimator, denoiser or output name, a radius < 1, an empty
        ``outputs``, options that are not ``(str, hashable)`` pairs, or ``smooth_ssao`` with a
        ``softness`` in ``ssao_options``.
    """

    estimator: str | None = "gtao"
    ssao_options: tuple[tuple[str, Any], ...] = ()
    half_resolution: bool = False
    denoise: str = "bilateral"
    denoise_radius: int = 4
    texture: bool = False
    decals: bool = False
    post_blur: bool = False
    post_radius: int = 2
    mip_filter: str = "trilinear"
    outputs: tuple[str, ...] = ("color",)
    smooth_ssao: bool = False

    def __post_init__(self):
        fn = "PipelineConfig"
        if self.estimator is not None:
            _checks.check_choice(fn, "estimator", self.estimator, ssao.ESTIMATORS)
        opts = self.ssao_options
        if isinstance(opts, Mapping):
            opts = tuple(sorted(opts.items()))
        try:
            opts = tuple((k, v) for k, v in opts)
        except (TypeError, ValueError):
            raise ValueError(f"{fn}: ssao_options must be (name, value) pairs, got {self.ssao_options!r}") from None
        for k, v in opts:
            if not isinstance(k, str):
                raise ValueError(f"{fn}: ssao_options names must be strings, got {k!r}")
            if k in ("estimator", "half_resolution"):
                raise ValueError(f"{fn}: ssao_options must not set {k!r}; it is a PipelineConfig field")
            try:
                hash(v)
            except TypeError:
                raise ValueError(f"{fn}: ssao_options value of {k!r} must be hashable, got {v!r}") from None
        object.__setattr__(self, "ssao_options", opts)
        _checks.check_choice(fn, "denoise", self.denoise, DENOISERS)
        _checks.check_choice(fn, "mip_filter", self.mip_filter, texture.MIP_FILTERS)
        for name in ("denoise_radius", "post_radius"):
            _checks.check_positive_int(fn, name, getattr(self, name))
        if self.smooth_ssao is True and "softness" in dict(opts):
            raise ValueError(
                f"{fn}: smooth_ssao takes the softness from params.ssao_softness; ssao_options must not set it"
            )
        for name in ("half_resolution", "texture", "decals", "post_blur", "smooth_ssao"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{fn}: {name} must be a bool, got {getattr(self, name)!r}")
        outputs = (self.outputs,) if isinstance(self.outputs, str) else tuple(self.outputs)
        if not outputs:
            raise ValueError(f"{fn}: outputs must name at least one of {OUTPUTS}, got ()")
        for o in outputs:
            _checks.check_choice(fn, "outputs", o, OUTPUTS)
        object.__setattr__(self, "outputs", tuple(dict.fromkeys(outputs)))

    def replace(self, **changes: Any) -> PipelineConfig:
        """A copy with ``changes`` applied (and checked)."""
        return dataclasses.replace(self, **changes)
