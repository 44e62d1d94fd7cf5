"""Screen-space ambient occlusion: five estimators behind one interface, with fittable falloffs.

Every estimator reads one frame's geometry and returns visibility ``(H, W)`` in ``[0, 1]``
(1 = unoccluded; sky pixels are exactly 1), in the dtype of the depth:

* ``crytek`` (Mittring 2007, CryEngine 2): depth only, 16 sphere samples, range check,
  ``AO = sat(A + contrast A^2)``. It shows the classic grey flats: on a surface facing the
  camera half of every sphere is behind the surface, ``A = 1/2`` and the output is exactly
  ``0.75``; on tilted planes it stays near 0.75 (the range check pulls samples toward 1/2).
* ``hemisphere`` (Chapman 2013 / LearnOpenGL): normal-oriented hemisphere kernel rotated per
  pixel, bias, range check, plus the *normal comparison*: an occluder counts only when the
  fetched point lies above the receiver's tangent plane, which removes the self-occlusion of
  flat surfaces seen at an angle (the classic article's remark).
* ``sao`` (McGuire et al. 2011/2012, Alchemy AO / Scalable AO): spiral taps,
  ``w(|v|) max(0, (v.n - bias)/(v.v + eps))``, ``A = max(0, 1 - intensity 5/N sum)^power``.
* ``hbao`` (Bavoil & Sainz 2008): horizon search along screen directions, attenuation
  ``W(r) = 1 - r^2/R^2``, tangent (angle) bias, ``AO = 1 - strength / (1 - sin bias) mean``.
* ``gtao`` (Jimenez et al. 2016, as XeGTAO 1.30): cosine-weighted slice integral
  ``|n_p| (a(h0) + a(h1))`` with the closed-form inner integral; radius multiplier 1.457,
  falloff range 0.615, sample distribution power 2, thin-occluder compensation 0, final
  power 2.2. With final power 1 it estimates the same quantity as the ray-traced ground truth
  (cosine-weighted visibility bounded by the effective radius).

Conventions, stated once:

* **Inputs**: a :class:`~jaxfx.gbuffer.GBuffer` (linear depth + unit view-space normals), or
  depth ``(H, W)`` alone (normals from :func:`jaxfx.camera.normals_from_depth`), or the packed
  normal+depth texture ``(H, W, 3)`` of :func:`jaxfx.gbuffer.pack_normal_depth`; and the
  :class:`~jaxfx.camera.Camera` that rendered it (same ``(H, W)``). Depth that is not finite
  and positive (or ``mask`` False) is sky: output 1, and it never occludes anything.
* **Units**: ``radius`` is in view-space (world) units. Every other length parameter (bias,
  epsilon, falloff distances) is *relative to the radius*, so scaling the scene and the
  radius together leaves the result unchanged. Screen radii are ``R H / (2 tan(fov/2) z)``
  pixels (docs/references.md#ambient-occlusion).
* **Falloff**: each params Module has a ``falloff`` field, a weight ``w(t)`` of the
  normalised distance ``t`` (see each estimator for which distance): :class:`PolynomialFalloff`
  ``max(0, 1 - t^p)^q``, :class:`LinearFalloff` and :class:`SmoothstepFalloff` (1 below
  ``start``, 0 beyond ``end``). Every field is differentiable; fit them with optimistix.
* **Noise**: the per-pixel kernel rotation / slice angle and step jitter come from
  ``noise="tile4"`` (4x4 Bayer tile of 16 rotations, as the classic 4x4 rotation texture),
  ``"hilbert"`` (XeGTAO's R2 sequence along a 64x64 Hilbert curve, low-discrepancy), or
  ``"random"`` with a ``key``. Same inputs, same output, bit for bit.
* **Fetches** are nearest (point) fetches of the depth at pixel centres; the fetched point is
  reconstructed at that pixel's centre. Off-screen samples are **clamped** to the border
  pixel (a real scene point, so they can only under-occlude); nothing wraps.
* **softness**: 0 (default, a Python number) compiles the hard estimator. A positive number
  or a scalar array replaces hard depth comparisons by ``sigmoid(x / softness)`` and maxima
  by softplus-smoothed maxima (``x`` in radius units for depth tests, unitless for elevation
  sines); a traced softness equal to 0 selects the hard values (equal to float rounding:
  it is another compiled program). Use it for fitting.
* Gradients are finite everywhere. Sample positions are snapped to pixels, so parameters that
  only move samples (``gtao``'s ``sample_distribution_power``) have zero gradient; the radius
  and every falloff, bias and power parameter have real gradients.
* **Speed** (docs/ssao.md, scripts/bench_ssao.py): ``jit`` SSAO programs with
  :data:`jaxfx.xla.COMPUTE_OPTIONS` (512-bit vectors: 1.1-1.4x here). Params that are not
  traced (closed over, or the defaults) are constants while tracing: integer falloff or
  power exponents among them compile to multiplications instead of ``exp``/``log`` (sao and
  hbao 2x), and gtao's zero thin-occluder compensation drops a root per sample. Params passed
  as traced arguments (a fit) keep the general form; both give the same values.

Lower resolution: ``ssao(..., half_resolution=True)`` runs the estimator on
:func:`jaxfx.gbuffer.downsample` and upsamples with
:func:`jaxfx.effects.bilateral.joint_upsample` guided by the full-resolution depth/normals.
The denoiser (bilateral X then Y) is :mod:`jaxfx.effects.bilateral`'s.

Reference: docs/references.md#ambient-occlusion; the classic SSAO article (``sources/gamerendering-articles.md``).
"""

from __future__ import annotations

import abc
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import _checks
from jaxfx.camera import Camera, normals_from_depth, with_resolution
from jaxfx.effects import _ssao_core as core
from jaxfx.effects.bilateral import joint_upsample
from jaxfx.gbuffer import GBuffer, downsample, unpack_normal_depth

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
]

NOISES = core.NOISES


def _array(x: Any) -> Any:
    """Field converter: JAX arrays (and tracers) as they are; numbers become numpy arrays of
    JAX's default float dtype (what ``jnp.asarray`` would give), so a params Module built
    inside a ``jit`` (the defaults) keeps values known while tracing."""
    if isinstance(x, (jax.Array, jax.core.Tracer)):
        return x
    return np.asarray(x, dtype=jnp.result_type(float))


def _field(default: float) -> Any:
    return eqx.field(default=default, converter=_array)


def _static_scalar(p: Any) -> float | None:
    """``p`` as a float when it is a concrete (not traced) numeric scalar, else None."""
    if isinstance(p, jax.core.Tracer):
        return None
    v = np.asarray(p)
    if v.ndim != 0 or not np.issubdtype(v.dtype, np.number):
        return None
    return float(v)


def _static_small_int(p: Any) -> int | None:
    """``p`` as an int when it is a concrete (not traced) scalar equal to 1, 2, ..., 8."""
    k = _static_scalar(p)
    return int(k) if k is not None and k == round(k) and 1 <= k <= 8 else None


def _safe_pow(x: jax.Array, p: jax.Array) -> jax.Array:
    """``x ** p`` for ``x >= 0`` with finite gradients at ``x = 0`` (0 there).

    An exponent known when tracing (a constant, not a traced parameter) that is a small
    integer compiles to multiplications instead of ``exp(p log x)``: two of those per sample
    were most of sao's and hbao's time. Traced exponents (a fit) take the general form."""
    k = _static_small_int(p)
    if k is not None:
        out = x
        for _ in range(k - 1):
            out = out * x
        return out
    ok = x > 0
    return jnp.where(ok, jnp.exp(jnp.asarray(p, x.dtype) * jnp.log(jnp.where(ok, x, 1.0))), 0.0)


# ---------------------------------------------------------------------------------------
# falloff families


class AbstractFalloff(eqx.Module):
    """Attenuation ``w(t)`` in [0, 1] of a normalised sample distance ``t >= 0``
    (distance divided by the estimator's radius). Subclasses are the falloff families."""

    @abc.abstractmethod
    def __call__(self, t: jax.Array) -> jax.Array:
        """Weights for distances ``t`` (any shape), same shape and dtype."""


class PolynomialFalloff(AbstractFalloff):
    """Polynomial window ``w(t) = max(0, 1 - t^power)^exponent``: 1 at 0, 0 from ``t = 1``.

    ``power=2, exponent=1`` is HBAO's ``W(r) = 1 - r^2/R^2``; ``power=2, exponent=3`` is
    SAO's ``(R^2 - v.v)^3 / R^6``. Both fields are differentiable (power > 0, exponent > 0).
    """

    power: jax.Array = _field(2.0)
    exponent: jax.Array = _field(1.0)

    def __check_init__(self):
        _checks.check_positive("PolynomialFalloff", "power", self.power)
        _checks.check_positive("PolynomialFalloff", "exponent", self.exponent)

    def __call__(self, t: jax.Array) -> jax.Array:
        base = 1.0 - _safe_pow(t, self.power)
        return _safe_pow(jnp.maximum(base, 0.0), self.exponent)


def _ramp(t: jax.Array, start: jax.Array, end: jax.Array) -> jax.Array:
    """``clip((end - t) / (end - start), 0, 1)``; when ``end - start`` is below ``1e-6 |end|``
    the ramp is that narrow (a hard cut at ``end`` for every practical purpose)."""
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

    start: jax.Array = _field(1.0 - 0.615)
    end: jax.Array = _field(1.0)

    def __call__(self, t: jax.Array) -> jax.Array:
        return _ramp(t, self.start, self.end)


class SmoothstepFalloff(AbstractFalloff):
    """Smoothstep range ``w(t) = s^2 (3 - 2 s)`` with ``s`` the :class:`LinearFalloff`
    ramp from ``start`` (w = 1) to ``end`` (w = 0); C1, so it suits fitting. Defaults
    ``start = 1, end = 3``: equal to LearnOpenGL's ``smoothstep(0, 1, R/|dz|)`` range check
    at ``|dz| = R`` (1) and ``|dz| = 2R`` (1/2), and 0 (instead of a long tail) beyond 3R.
    """

    start: jax.Array = _field(1.0)
    end: jax.Array = _field(3.0)

    def __call__(self, t: jax.Array) -> jax.Array:
        s = _ramp(t, self.start, self.end)
        return s * s * (3.0 - 2.0 * s)


# ---------------------------------------------------------------------------------------
# parameters


class _Params(eqx.Module):
    def __check_init__(self):
        _checks.check_positive(type(self).__name__, "radius", self.radius)


class CrytekParams(_Params):
    """Parameters of :func:`crytek` (defaults: Mittring 2007's shader).

    ``radius``: sphere radius (view-space units; default 0.5). ``falloff``: range check,
    a weight of the relative depth difference ``t = max(z_p - z_s, 0) / z_s`` of the
    fetched occluder in front of the pixel; each sample's accessibility is pulled toward
    1/2 by ``1 - w``. Default ``LinearFalloff(0, 1)`` = the original ``lerp(test, 0.5,
    sat((z_p - z_s)/z_s))``. ``contrast``: ``AO = sat(A + contrast A^2)`` (default 1).
    """

    radius: jax.Array = _field(0.5)
    falloff: AbstractFalloff = eqx.field(default_factory=lambda: LinearFalloff(start=0.0, end=1.0))
    contrast: jax.Array = _field(1.0)


class HemisphereParams(_Params):
    """Parameters of :func:`hemisphere` (defaults: Chapman 2013 / LearnOpenGL).

    ``radius``: hemisphere radius (view-space units; 0.5). ``bias``: depth and normal
    comparison bias, in units of the radius (0.05, LearnOpenGL's 0.025 at radius 0.5).
    ``falloff``: range check of ``t = |z_p - z_s| / R`` (default :class:`SmoothstepFalloff`
    ``(1, 3)``, matching ``smoothstep(0, 1, R/|z_p - z_s|)`` at R and 2R). ``power``:
    ``V = (1 - occlusion)^power`` (1).
    """

    radius: jax.Array = _field(0.5)
    bias: jax.Array = _field(0.05)
    falloff: AbstractFalloff = eqx.field(default_factory=SmoothstepFalloff)
    power: jax.Array = _field(1.0)


class SAOParams(_Params):
    """Parameters of :func:`sao` (defaults: McGuire et al. 2012's G3D shader at R = 1 m).

    ``radius``: disk radius (view-space units; 0.5). ``bias``: ``v.n`` bias in units of the
    radius (0.012). ``epsilon``: in units of the radius squared (0.01). ``intensity``
    (1; SAO's ``intensity / R^6`` with the window's ``R^6`` taken by the falloff, times R to
    be scale-free). ``falloff`` of ``t = |v| / R``: default ``PolynomialFalloff(2, 3)`` =
    SAO's ``(R^2 - v.v)^3 / R^6``. ``power``: Alchemy's contrast exponent k (1).
    """

    radius: jax.Array = _field(0.5)
    bias: jax.Array = _field(0.012)
    epsilon: jax.Array = _field(0.01)
    intensity: jax.Array = _field(1.0)
    falloff: AbstractFalloff = eqx.field(default_factory=lambda: PolynomialFalloff(power=2.0, exponent=3.0))
    power: jax.Array = _field(1.0)


class HBAOParams(_Params):
    """Parameters of :func:`hbao` (defaults: NVIDIA SDK 10 HBAO sample).

    ``radius``: search radius (view-space units; 0.5). ``angle_bias``: tangent bias in radians
    (30 degrees). ``strength``: contrast (1.25; divided by ``1 - sin(angle_bias)`` as the SDK
    does). ``falloff`` ``W`` of ``t = r / R``: default ``PolynomialFalloff(2, 1)`` =
    ``1 - r^2/R^2``. Samples with ``W = 0`` (beyond the radius) do not raise the horizon.
    """

    radius: jax.Array = _field(0.5)
    angle_bias: jax.Array = _field(math.radians(30.0))
    strength: jax.Array = _field(1.25)
    falloff: AbstractFalloff = eqx.field(default_factory=lambda: PolynomialFalloff(power=2.0, exponent=1.0))


class GTAOParams(_Params):
    """Parameters of :func:`gtao` (defaults: XeGTAO 1.30's ``XE_GTAO_DEFAULT_*``).

    ``radius``: effect radius (view-space units; 0.5); ``radius_multiplier`` (1.457) scales
    it to the effective radius ``R``. ``falloff`` of ``t = |d'| / R`` with
    ``d' = (dx, dy, dz (1 + thin_occluder_compensation))`` the view-space offset to the
    sample: default ``LinearFalloff(1 - 0.615, 1)`` (falloff range 0.615); the sample's
    horizon is lerped toward the tangent by ``1 - w``. ``sample_distribution_power`` (2.0):
    step ``k`` sits at ``((k + jitter)/steps)^power`` of the screen radius (zero gradient:
    positions are snapped to pixels). ``thin_occluder_compensation`` (0.0).
    ``final_power`` (2.2): ``V^final_power``; 1 gives the ground-truth quantity.
    """

    radius: jax.Array = _field(0.5)
    radius_multiplier: jax.Array = _field(1.457)
    falloff: AbstractFalloff = eqx.field(default_factory=LinearFalloff)
    sample_distribution_power: jax.Array = _field(2.0)
    thin_occluder_compensation: jax.Array = _field(0.0)
    final_power: jax.Array = _field(2.2)

    def __check_init__(self):
        _checks.check_positive("GTAOParams", "radius_multiplier", self.radius_multiplier)


# ---------------------------------------------------------------------------------------
# shared prologue


def _geometry(fn: str, inputs: Any, camera: Camera, *, normals: bool = True) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(depth (H, W), normal (H, W, 3), sky (H, W) bool) from any accepted input form;
    with ``normals=False`` depth alone is not differentiated into normals (crytek)."""
    if not isinstance(camera, Camera):
        raise TypeError(f"{fn}: camera must be a jaxfx.camera.Camera, got {type(camera).__name__}")
    hw = camera.shape
    mask = None
    if isinstance(inputs, GBuffer):
        depth, normal, mask = inputs.depth, inputs.normal, inputs.mask
        _checks.check_shape(fn, "gbuffer.depth", depth, hw, what=f"(H, W) = {hw} (the camera's)")
    else:
        _checks.check_floating(fn, "inputs", inputs)
        x = jnp.asarray(inputs)
        if x.ndim == 2:
            _checks.check_shape(fn, "depth", x, hw, what=f"(H, W) = {hw} (the camera's)")
            depth = x
            normal = normals_from_depth(camera, x) if normals else jnp.zeros(hw + (3,), x.dtype)
        elif x.ndim == 3 and x.shape[-1] == 3:
            _checks.check_shape(fn, "packed", x, hw + (3,), what=f"(H, W, 3) = {hw + (3,)}")
            normal, depth = unpack_normal_depth(x)
        else:
            raise ValueError(
                f"{fn}: inputs must be a GBuffer, depth (H, W) or packed normal+depth (H, W, 3) "
                f"with (H, W) = {hw}, got shape {x.shape}"
            )
    _checks.check_floating(fn, "depth", depth)
    _checks.check_floating(fn, "normal", normal)
    _checks.check_shape(fn, "normal", normal, hw + (3,), what=f"(H, W, 3) = {hw + (3,)}")
    if normal.dtype != depth.dtype:
        raise TypeError(f"{fn}: normal dtype must equal depth dtype {depth.dtype}, got {normal.dtype}")
    sky = ~(jnp.isfinite(depth) & (depth > 0))
    if mask is not None:
        sky = sky | ~mask
    normal = jnp.where(sky[..., None], jnp.asarray([0.0, 0.0, 1.0], depth.dtype), normal)
    return depth, normal, sky


def _cast(params: eqx.Module, dtype: Any) -> Any:
    """Every field in ``dtype``; fields that are not traced stay concrete (numpy), so
    constants known while tracing (e.g. integer falloff exponents) can specialise the
    program (:func:`_safe_pow`)."""

    def one(x: Any) -> Any:
        return jnp.asarray(x, dtype) if isinstance(x, jax.core.Tracer) else np.asarray(x, dtype)

    return jax.tree_util.tree_map(one, params)


def _check_params(fn: str, params: Any, cls: type) -> Any:
    if params is None:
        return cls()
    if not isinstance(params, cls):
        raise TypeError(f"{fn}: params must be a {cls.__name__}, got {type(params).__name__}")
    return params


def _setup(fn, inputs, camera, params, cls, noise, key, softness, *, normals=True):
    """Checks and conversions shared by the estimators: (geometry, params in the dtype,
    noise planes, tan_half_fov)."""
    params = _check_params(fn, params, cls)
    depth, normal, sky = _geometry(fn, inputs, camera, normals=normals)
    core.check_softness(fn, softness)
    dtype = depth.dtype
    p = _cast(params, dtype)
    return (
        (depth, normal, sky),
        p,
        core.noise(fn, noise, key, camera.shape, dtype),
        jnp.asarray(camera.tan_half_fov, dtype),
    )


def _run(fn, geometry, radius, tan_half_fov, kernel, planes):
    """Run ``kernel(frame_tile, *planes) -> visibility tile`` in radius units over tiles;
    sky pixels get 1, everything is clipped to [0, 1]."""
    depth, normal, sky = geometry
    radius = eqx.error_if(radius, ~(radius > 0), f"{fn}: radius must be > 0")

    def finished(fr, *rest):
        return jnp.where(fr.sky, 1.0, jnp.clip(kernel(fr, *rest), 0.0, 1.0))

    return core.tiled(finished, depth, normal, sky, radius, tan_half_fov, planes).astype(depth.dtype)


def _scalars(table: np.ndarray, k: jax.Array, dtype: Any) -> list[jax.Array]:
    """Row ``k`` of a static (N, C) table as C scalars (inside a fori_loop body)."""
    row = jnp.asarray(table, dtype)[k]
    return [row[c] for c in range(table.shape[1])]


def _occluded(x: jax.Array, y: jax.Array, softness: Any) -> jax.Array:
    """Both ``x > 0`` and ``y > 0`` (or the product of their smooth steps)."""
    if core.is_hard(softness):
        return ((x > 0) & (y > 0)).astype(x.dtype)
    return core.step(x, softness) * core.step(y, softness)


# ---------------------------------------------------------------------------------------
# crytek


def _crytek_kernel(n: int) -> np.ndarray:
    """Mittring's kernel: cube-corner directions with lengths growing by ``1 + 2.4/n`` per
    sample (normalised so the last is 1); each ring of 8 turned by a further 90/rings deg."""
    corners = np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    corners /= math.sqrt(3.0)
    growth = 1.0 + 2.4 / n
    rings = -(-n // 8)
    out = np.zeros((n, 3))
    for k in range(n):
        c = corners[k % 8]
        a = (k // 8) * (0.5 * math.pi / rings)
        d = np.array([c[0] * math.cos(a) - c[1] * math.sin(a), c[0] * math.sin(a) + c[1] * math.cos(a), c[2]])
        out[k] = d * growth ** (k + 1 - n)
    return out


def crytek(
    inputs: Any,
    camera: Camera,
    params: CrytekParams | None = None,
    *,
    samples: int = 16,
    noise: str = "tile4",
    key: Any = None,
    softness: Any = 0.0,
) -> jax.Array:
    """Crytek SSAO (Mittring 2007): visibility (H, W) in [0, 1] from depth only.

    ``samples`` points on a view-space sphere of ``params.radius`` around each pixel
    (Mittring's cube-corner kernel with growing lengths, rotated about the view axis per
    pixel by the noise) are projected; a sample is accessible when the scene depth there is
    behind it. The range check pulls each sample toward 1/2 by
    ``1 - falloff((z_p - z_s)_+ / z_s)``; ``A = mean``, ``AO = sat(A + contrast A^2)``.
    Normals are not used (a GBuffer's are ignored). Flat surfaces come out grey: exactly
    0.75 facing the camera, about 0.75 tilted (docs/references.md#ambient-occlusion, "grey flats").

    ``inputs``: GBuffer, depth (H, W) or packed (H, W, 3); ``camera``: its camera.
    Options: ``samples`` (>= 1), ``noise``, ``key``, ``softness`` (module docstring).
    Example: ``v = crytek(depth, cam)``.
    """
    fn = "crytek"
    n = _checks.check_positive_int(fn, "samples", samples)
    geometry, p, nse, tan = _setup(fn, inputs, camera, params, CrytekParams, noise, key, softness, normals=False)
    kernel = _crytek_kernel(n)

    def tile(fr, c, s):
        dtype = fr.z.dtype
        fc, fs = fr.f * c, fr.f * s
        sx0, sy0 = fr.f * fr.px, fr.f * fr.py

        def body(k, acc):
            kx, ky, kz = _scalars(kernel, k, dtype)
            ds = fr.z - kz
            zs, _, _ = core.fetch_projected(fr, sx0 + (kx * fc - ky * fs), sy0 + (kx * fs + ky * fc), ds)
            vis = core.step(zs - ds, softness)
            w = p.falloff(jnp.maximum(fr.z - zs, 0.0) / zs)
            return acc + (0.5 + w * (vis - 0.5))

        big_a = jax.lax.fori_loop(0, n, jax.checkpoint(body), jnp.zeros_like(fr.z), unroll=min(n, 8)) / n
        return big_a + p.contrast * big_a * big_a

    return _run(fn, geometry, p.radius, tan, tile, nse.rotation(1.0))


# ---------------------------------------------------------------------------------------
# normal-oriented hemisphere


def _hemisphere_kernel(n: int) -> np.ndarray:
    """Tangent-space kernel (n, 3): cosine-distributed directions on a Fibonacci spiral,
    lengths ``lerp(0.1, 1, v^2)`` (Chapman's clustering toward the centre) with ``v`` the
    base-2 radical inverse of ``k + 1`` (decorrelated from the direction)."""
    k = np.arange(n)
    u = (k + 0.5) / n
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(u)
    d = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - u)], axis=-1)
    v = core.radical_inverse(k + 1, 2)
    return d * (0.1 + 0.9 * v * v)[:, None]


def hemisphere(
    inputs: Any,
    camera: Camera,
    params: HemisphereParams | None = None,
    *,
    samples: int = 16,
    noise: str = "tile4",
    key: Any = None,
    softness: Any = 0.0,
) -> jax.Array:
    """Normal-oriented hemisphere SSAO (Chapman 2013 / LearnOpenGL): visibility (H, W).

    ``samples`` kernel points in the hemisphere of ``params.radius`` around the normal
    (rotated per pixel about the normal by the noise) are projected and the depth there is
    fetched. A sample is occluded when the fetched surface is in front of it by more than
    ``bias R`` *and* the fetched point is above the receiver's tangent plane by more than
    ``bias R`` (the normal comparison: planes never occlude themselves); it counts with the
    range-check weight ``falloff(|z_p - z_s| / R)``. ``V = (1 - mean)^power``.
    An unoccluded plane gives exactly 1 at any angle.

    ``inputs``: GBuffer, depth (H, W) or packed (H, W, 3); ``camera``: its camera.
    Options: ``samples`` (>= 1), ``noise``, ``key``, ``softness`` (module docstring).
    Example: ``v = hemisphere(gbuffer, cam, HemisphereParams(radius=0.3))``.
    """
    fn = "hemisphere"
    n = _checks.check_positive_int(fn, "samples", samples)
    geometry, p, nse, tan = _setup(fn, inputs, camera, params, HemisphereParams, noise, key, softness)
    kernel = _hemisphere_kernel(n)

    def tile(fr, c, s):
        dtype = fr.z.dtype
        (tx, ty, tz), (bx, by, bz) = core.tangent_frame(fr, c, s)
        f = fr.f
        # screen numerators (f x, f y) and depth of p and of the three kernel axes
        sx0, sy0, d0 = f * fr.px, f * fr.py, fr.z - p.bias
        axes = ((f * tx, f * ty, -tz), (f * bx, f * by, -bz), (f * fr.nx, f * fr.ny, -fr.nz))
        dot_a, dot_b, dot_c, pn = fr.pixel_dot()
        pn = pn + p.bias

        def body(k, acc):
            kx, ky, kz = _scalars(kernel, k, dtype)
            (ax, ay, ad), (bx_, by_, bd), (nx_, ny_, nd) = axes
            sx = sx0 + kx * ax + ky * bx_ + kz * nx_
            sy = sy0 + kx * ay + ky * by_ + kz * ny_
            ds_b = d0 + kx * ad + ky * bd + kz * nd  # sample depth minus the bias
            zs, row, col = core.fetch_projected(fr, sx, sy, ds_b + p.bias)
            above = zs * (col * dot_a - row * dot_b + dot_c) - pn  # (q - p).n - bias
            occ = _occluded(ds_b - zs, above, softness)
            return acc + occ * p.falloff(jnp.abs(fr.z - zs))

        acc = jax.lax.fori_loop(0, n, jax.checkpoint(body), jnp.zeros_like(fr.z), unroll=min(n, 8))
        return _safe_pow(jnp.maximum(1.0 - acc / n, 0.0), p.power)

    return _run(fn, geometry, p.radius, tan, tile, nse.rotation(1.0))


# ---------------------------------------------------------------------------------------
# SAO


def _spiral_turns(n: int) -> int:
    """Turns of SAO's spiral: the integer nearest ``0.618 n`` coprime with ``n`` (7 for 11)."""
    target = n * (math.sqrt(5.0) - 1.0) / 2.0
    cands = sorted(range(1, max(2, 2 * n)), key=lambda t: (abs(t - target), t))
    return next(t for t in cands if math.gcd(t, n) == 1)


def sao(
    inputs: Any,
    camera: Camera,
    params: SAOParams | None = None,
    *,
    samples: int = 11,
    noise: str = "tile4",
    key: Any = None,
    softness: Any = 0.0,
) -> jax.Array:
    """Scalable Ambient Obscurance (McGuire, Mara, Luebke 2012; Alchemy AO family).

    Tap ``i`` of ``samples`` lies on a spiral at screen distance ``alpha_i r_px``
    (``alpha_i = (i + 0.5)/N``, ``r_px`` the screen radius of ``params.radius``) and angle
    ``2 pi alpha_i turns + 2 pi noise``; with ``v`` the view-space offset to the fetched
    point (radius units) it adds ``falloff(|v|) max(0, (v.n - bias) / (v.v + epsilon))``.
    ``V = max(0, 1 - intensity (5/N) sum)^power``. An unoccluded plane gives exactly 1.

    ``inputs``: GBuffer, depth (H, W) or packed (H, W, 3); ``camera``: its camera.
    Options: ``samples`` (>= 1), ``noise``, ``key``, ``softness`` (module docstring).
    Example: ``v = sao(gbuffer, cam, samples=16)``.
    """
    fn = "sao"
    n = _checks.check_positive_int(fn, "samples", samples)
    geometry, p, nse, tan = _setup(fn, inputs, camera, params, SAOParams, noise, key, softness)
    turns = _spiral_turns(n)
    alpha = (np.arange(n) + 0.5) / n
    theta = 2.0 * math.pi * alpha * turns
    taps = np.stack([alpha * np.cos(theta), alpha * np.sin(theta)], axis=-1)

    def tile(fr, c, s):
        dtype = fr.z.dtype
        r_px = fr.f / fr.z
        c, s = r_px * c, r_px * s

        def body(k, acc):
            ux, uy = _scalars(taps, k, dtype)
            q = core.offset_fetch(fr, c * ux - s * uy, s * ux + c * uy)
            vv = q.dx * q.dx + q.dy * q.dy + q.dz * q.dz
            vn = q.dx * fr.nx + q.dy * fr.ny + q.dz * fr.nz
            w = p.falloff(core.safe_sqrt(vv))
            return acc + w * core.relu((vn - p.bias) / (vv + p.epsilon), softness)

        acc = jax.lax.fori_loop(0, n, jax.checkpoint(body), jnp.zeros_like(fr.z), unroll=min(n, 8))
        v = jnp.maximum(1.0 - p.intensity * (5.0 / n) * acc, 0.0)
        return _safe_pow(v, p.power)

    return _run(fn, geometry, p.radius, tan, tile, nse.rotation(1.0))


# ---------------------------------------------------------------------------------------
# HBAO


def hbao(
    inputs: Any,
    camera: Camera,
    params: HBAOParams | None = None,
    *,
    directions: int = 8,
    steps: int = 6,
    noise: str = "tile4",
    key: Any = None,
    softness: Any = 0.0,
) -> jax.Array:
    """Horizon-based AO (Bavoil & Sainz 2008, NVIDIA SDK 10): visibility (H, W).

    Along ``directions`` screen directions (angle ``2 pi (k + noise)/D``) it marches
    ``steps`` pixel-snapped samples at ``(s + jitter) r_px/(steps + 1) + 1`` pixels. With
    elevations measured as ``sin e = (q - p).n / |q - p|`` (above the tangent plane, so flats
    are exactly unoccluded under nearest fetches) and the horizon starting at the tangent
    bias ``sin(angle_bias)``, every sample that rises above the horizon adds
    ``W(r) (sin e - sin h)`` and raises it (only samples with ``W > 0``, i.e. inside the
    radius). ``V = 1 - strength / (1 - sin(angle_bias)) mean_over_directions``.

    ``inputs``: GBuffer, depth (H, W) or packed (H, W, 3); ``camera``: its camera.
    Options: ``directions``, ``steps`` (>= 1), ``noise``, ``key``, ``softness``.
    Example: ``v = hbao(gbuffer, cam, directions=8, steps=6)``.
    """
    fn = "hbao"
    nd = _checks.check_positive_int(fn, "directions", directions)
    ns = _checks.check_positive_int(fn, "steps", steps)
    geometry, p, nse, tan = _setup(fn, inputs, camera, params, HBAOParams, noise, key, softness)
    sin_bias = jnp.sin(p.angle_bias)
    turn = np.stack([np.cos(2.0 * math.pi * np.arange(nd) / nd), np.sin(2.0 * math.pi * np.arange(nd) / nd)], -1)

    def tile(fr, c0, s0, b):
        dtype = fr.z.dtype
        step_px = (fr.f / fr.z) / (ns + 1)
        near2 = fr.near2()

        def direction(k, acc):
            # angle 2 pi (k + a) / D: the noise angle turned by the constant 2 pi k / D
            ck, sk = _scalars(turn, k, dtype)
            c, s = step_px * (c0 * ck - s0 * sk), -step_px * (s0 * ck + c0 * sk)  # screen y is down
            first = b + 1.0 / step_px  # (jitter + 1 px) in steps

            def march(j, carry):
                horizon, ao = carry
                dist = j.astype(dtype) + first
                e, d2, inv = core.elevation(fr, core.offset_fetch(fr, dist * c, dist * s), near2)
                w = p.falloff(d2 * inv)
                ao = ao + w * core.relu(e - horizon, softness)
                horizon = jnp.where(w > 0, core.smax(e, horizon, softness), horizon)
                return horizon, ao

            init = (jnp.broadcast_to(sin_bias, fr.z.shape), jnp.zeros_like(fr.z))
            return acc + jax.lax.fori_loop(0, ns, march, init, unroll=min(ns, 8))[1]

        # checkpointed loop bodies: reverse mode recomputes a body from its carry instead of
        # stacking every sample's residual planes (hbao value_and_grad 1.17 s -> 0.2 s)
        acc = jax.lax.fori_loop(0, nd, jax.checkpoint(direction), jnp.zeros_like(fr.z))
        return 1.0 - p.strength / (1.0 - sin_bias) * (acc / nd)

    return _run(fn, geometry, p.radius, tan, tile, nse.rotation(1.0 / nd) + (nse.b,))


# ---------------------------------------------------------------------------------------
# GTAO

_GOLDEN = 0.6180339887498948482


def gtao(
    inputs: Any,
    camera: Camera,
    params: GTAOParams | None = None,
    *,
    slices: int = 3,
    steps: int = 3,
    noise: str = "tile4",
    key: Any = None,
    softness: Any = 0.0,
) -> jax.Array:
    """Ground-truth-based AO (Jimenez et al. 2016, following XeGTAO 1.30): visibility (H, W).

    ``slices`` slice directions at ``pi (k + noise)/slices``; in each, ``steps`` samples per
    side at screen distance ``(((j + jitter)/steps)^power + 1.3/r_px) r_px`` (XeGTAO's step
    noise and minimum offset), snapped to pixels. Each side's horizon is the maximum over its
    samples of the elevation above the tangent plane ``sin e = (q - p).n/|q - p|``, lerped
    toward the tangent by the falloff, converted to the in-slice angle with
    ``sin(delta) = sin(e)/|n_p|`` (exact for in-slice points; planes stay exactly at their
    tangent). With ``gamma`` the projected-normal angle, ``h0 = gamma - pi/2 + delta0`` and
    ``h1 = gamma + pi/2 - delta1``, a slice contributes
    ``|n_p| (a(h0) + a(h1))``, ``a(h) = (cos gamma + 2 h sin gamma - cos(2h - gamma))/4``.
    The sum over slices is divided by the same sum for unoccluded horizons
    (``|n_p| (cos gamma + gamma sin gamma)`` per slice; XeGTAO divides by the slice count, of
    which this is the expectation): unoccluded planes give exactly 1 per pixel at any tilt.
    ``V = sat(V)^final_power``. With final power 1 and a hard falloff at R this estimates the
    cosine-weighted visibility of rays bounded by ``R = radius x radius_multiplier``.

    ``inputs``: GBuffer, depth (H, W) or packed (H, W, 3); ``camera``: its camera.
    Options: ``slices``, ``steps`` (per side, >= 1), ``noise``, ``key``, ``softness``.
    Example: ``v = gtao(gbuffer, cam, slices=3, steps=3)``.
    """
    fn = "gtao"
    nsl = _checks.check_positive_int(fn, "slices", slices)
    nst = _checks.check_positive_int(fn, "steps", steps)
    geometry, p, nse, tan = _setup(fn, inputs, camera, params, GTAOParams, noise, key, softness)
    # a constant 0 (the default, not traced): the falloff distance is |d| itself, no root
    thin_zero = _static_scalar(p.thin_occluder_compensation) == 0.0
    thick2 = jnp.square(1.0 + p.thin_occluder_compensation) - 1.0  # dz^2 weight otherwise
    angle = math.pi * np.arange(nsl) / nsl
    turn = np.stack([np.cos(angle), np.sin(angle)], -1)
    step_of = _gtao_step_distances(nse, p.sample_distribution_power, nsl, nst, tan.dtype)

    def tile(fr, c0, s0, b):
        r_px = fr.f / fr.z
        min_s = 1.3 * fr.z / fr.f  # XeGTAO's 1.3-pixel minimum offset, in units of r_px
        near2 = fr.near2()
        distance = step_of(fr, b)
        # view vector V = -p / |p|
        inv_len, _ = core.safe_rsqrt(fr.px * fr.px + fr.py * fr.py + fr.z * fr.z)
        vx, vy, vz = -fr.px * inv_len, -fr.py * inv_len, fr.z * inv_len
        n_dot_v_raw = fr.nx * vx + fr.ny * vy + fr.nz * vz
        n_dot_v = jnp.maximum(n_dot_v_raw, 0.0)
        # Slice k: screen direction d = (c, s, 0) at angle pi (k + a) / slices (the noise
        # angle turned by pi k / slices); the slice plane is span(V, o) with o the unit part
        # of d orthogonal to V: |d - (d.V) V|^2 = 1 - (d.V)^2, and n.o follows without o.
        n_dot_o, screen_step = [], []
        for ck, sk in turn:
            c, s = c0 * ck - s0 * sk, s0 * ck + c0 * sk
            dv = c * vx + s * vy
            inv_o = jax.lax.rsqrt(jnp.maximum(1.0 - dv * dv, core.FLOOR))
            n_dot_o.append((fr.nx * c + fr.ny * s - dv * n_dot_v_raw) * inv_o)
            screen_step.append((r_px * c, -r_px * s))  # pixels per unit of radius (y down)

        # Every slice's two sides march together: one loop over steps, 2 x slices maxima.
        def march(j, maxima):
            out = []
            for k, (step_x, step_y) in enumerate(screen_step):
                t = distance(k, j) + min_s
                ox, oy = t * step_x, t * step_y
                for side, sign in enumerate((-1.0, 1.0)):
                    q = core.offset_fetch(fr, sign * ox, sign * oy)
                    e, d2, inv = core.elevation(fr, q, near2)
                    if thin_zero:  # |d| = d2 / |d| from the elevation's inverse root
                        w = p.falloff(d2 * inv)
                    else:
                        w = p.falloff(jnp.sqrt(jnp.maximum(d2 + thick2 * q.dz * q.dz, core.FLOOR)))
                    out.append(core.smax(w * e, maxima[2 * k + side], softness))
            return tuple(out)

        zero = jnp.zeros_like(fr.z)
        maxima = jax.lax.fori_loop(0, nst, march, (zero,) * (2 * nsl))
        # Per slice, with n_o = n.o and n_v = n.V (so |n_p| sin g = n_o, |n_p| cos g = n_v),
        # u_i = sin(delta_i) = clip(max_i / |n_p|) and c_i = cos(delta_i):
        # |n_p| (a(h0) + a(h1)) = (n_v (2 - u0^2 - u1^2) + n_o (2 g + d0 - d1 + u1 c1 - u0 c0)) / 2
        # with g = atan2(n_o, n_v) and d0 - d1 = atan2(u0 c1 - c0 u1, c0 c1 + u0 u1), both in the
        # right half-plane; unoccluded, the slice gives n_v + g n_o.
        num = den = zero
        for k in range(nsl):
            a = n_dot_o[k]
            inv_pn = jax.lax.rsqrt(jnp.maximum(a * a + n_dot_v * n_dot_v, core.FLOOR))
            u0 = jnp.clip(maxima[2 * k] * inv_pn, 0.0, 1.0)
            u1 = jnp.clip(maxima[2 * k + 1] * inv_pn, 0.0, 1.0)
            cos0 = jnp.sqrt(jnp.maximum(1.0 - u0 * u0, core.FLOOR))
            cos1 = jnp.sqrt(jnp.maximum(1.0 - u1 * u1, core.FLOOR))
            gamma, d01 = core.atan2_right_pair(a, n_dot_v, u0 * cos1 - cos0 * u1, cos0 * cos1 + u0 * u1)
            num = num + 0.5 * (n_dot_v * (2.0 - u0 * u0 - u1 * u1) + a * (2.0 * gamma + d01 + u1 * cos1 - u0 * cos0))
            den = den + (n_dot_v + gamma * a)
        ok = den > 0
        vis = jnp.where(ok, num / jnp.where(ok, den, 1.0), 1.0)
        return _safe_pow(jnp.clip(vis, 0.0, 1.0), p.final_power)

    return _run(fn, geometry, p.radius * p.radius_multiplier, tan, tile, nse.rotation(0.5 / nsl) + (nse.b,))


def _gtao_step_distances(nse: core.Noise, power: jax.Array, nsl: int, nst: int, dtype: Any) -> Any:
    """``step_of(frame_tile, b) -> distance(k, j)``: the distance (units of the screen
    radius, before the minimum offset) of step ``j`` of slice ``k``,
    ``((j + frac(b + (k + j steps) golden)) / steps)^power`` with XeGTAO's step noise.

    Tiled noise repeats every ``P`` pixels, so the ``slices x steps x P^2`` distances are
    computed once per call (the power is a traced parameter) and each step gathers its value
    from that small table; only key noise evaluates the power per pixel and step."""
    base = np.mod((np.arange(nsl)[:, None] + np.arange(nst)[None, :] * nst) * _GOLDEN, 1.0)  # (k, j)
    if nse.table is None:

        def per_pixel(fr, b):
            def distance(k, j):
                jitter = b + jnp.asarray(base, dtype)[k, j]
                jitter = jitter - jnp.floor(jitter)  # frac (jnp.mod is a scalar call on CPU)
                return _safe_pow((j.astype(dtype) + jitter) / nst, power)

            return distance

        return per_pixel
    cells = jnp.asarray(core.TABLES[nse.table][1], dtype)  # (P, P) step jitter of each cell
    period = cells.shape[0]
    jitter = cells.reshape(1, 1, -1) + jnp.asarray(base[:, :, None], dtype)
    jitter = jitter - jnp.floor(jitter)
    steps = jnp.asarray(np.arange(nst)[None, :, None], dtype)
    table = _safe_pow((steps + jitter) / nst, power).reshape(-1)  # (k, j, cell) flat

    def tabled(fr, b):
        del b  # the table holds it
        cell = (fr.row.astype(jnp.int32) % period) * period + fr.col.astype(jnp.int32) % period

        def distance(k, j):
            return table.at[(k * nst + j) * period * period + cell].get(mode="promise_in_bounds")

        return distance

    return tabled


# ---------------------------------------------------------------------------------------
# one interface

_ESTIMATORS = {
    "crytek": (crytek, CrytekParams),
    "hemisphere": (hemisphere, HemisphereParams),
    "sao": (sao, SAOParams),
    "hbao": (hbao, HBAOParams),
    "gtao": (gtao, GTAOParams),
}
ESTIMATORS = tuple(_ESTIMATORS)


def default_params(estimator: str) -> eqx.Module:
    """The default params Module of ``estimator`` (one of :data:`ESTIMATORS`)."""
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

    ``inputs``: GBuffer, depth (H, W) or packed normal+depth (H, W, 3); ``camera``: its camera.
    Example: ``v = ssao(gbuffer, cam, estimator="hbao", directions=4, steps=4)``.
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
    if not isinstance(inputs, GBuffer):
        depth, normal, _ = _geometry(fn, inputs, camera)
        inputs = GBuffer(depth, normal)
    else:
        _geometry(fn, inputs, camera)
    h, w = camera.shape
    if h % 2 or w % 2:
        raise ValueError(f"{fn}: half_resolution needs even (H, W), got {(h, w)}")
    low = downsample(inputs)
    ao_low = run(low, with_resolution(camera, w // 2, h // 2), params, **options)
    out = joint_upsample(ao_low, low.depth, inputs.depth, inputs.normal)
    sky = ~(jnp.isfinite(inputs.depth) & (inputs.depth > 0)) | ~inputs.mask
    return jnp.where(sky, 1.0, jnp.clip(out, 0.0, 1.0)).astype(inputs.depth.dtype)
