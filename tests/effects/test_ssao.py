"""Tests of jaxfx.effects.ssao against independent references.

References: G-buffers of planes computed here in float64 numpy from the camera rays
(docs/design.md#scene-format), the closed-form occlusion of docs/references.md#ambient-occlusion
(crease, wall), the classic article's grey flats (exactly 1/2 of a camera-facing sphere is
behind its surface), and the numpy hemisphere and GTAO estimators of
``tests/references/ssao.py`` (written from the documented formulas, with their own kernel and
noise). Every estimator is compiled for few shapes (compiles dominate the run time): 40x30
frames in float32 under ``vmap`` and single frames, float64 single frames.
"""

from __future__ import annotations

import math
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from references import ssao as reference

from jaxfx.camera import look_at, normals_from_depth, ray_directions, world_to_view_direction
from jaxfx.effects import ssao as S
from jaxfx.gbuffer import GBuffer, pack_normal_depth

W, H = 40, 30
FLOOR = ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
WALL = ((0.0, 1.0, 0.0), (0.0, -1.0, 0.0))  # meets the floor in a 90-degree crease
VIEWS = [(0.0, -3.0, 2.0), (1.0, -1.0, 5.0), (2.5, -2.0, 0.8)]  # steep to grazing


def planes_gbuffer(eye, planes, *, dtype=np.float32, target=(0.0, 0.0, 0.0), width=W, height=H, fov=60.0):
    """(camera, GBuffer) of the nearest of infinite ``planes`` [(point, normal)] traced in
    float64 numpy (ray-plane intersections), sky where no plane is hit in front."""
    up = (0.0, 1.0, 0.0) if np.allclose(np.cross(np.subtract(target, eye), (0, 0, 1)), 0) else (0.0, 0.0, 1.0)
    cam = look_at(eye, target, up, fov_y_deg=fov, width=width, height=height, dtype=dtype)
    d = np.asarray(ray_directions(cam, dtype=jnp.float32), np.float64)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    e = np.asarray(eye, np.float64)
    t = np.full(d.shape[:2], np.inf)
    n = np.zeros(d.shape)
    for p0, nrm in planes:
        nrm = np.asarray(nrm, np.float64) / np.linalg.norm(nrm)
        with np.errstate(divide="ignore", invalid="ignore"):
            tp = ((np.asarray(p0, np.float64) - e) @ nrm) / (d @ nrm)
        hit = np.isfinite(tp) & (tp > 0) & (tp < t)
        t = np.where(hit, tp, t)
        n = np.where(hit[..., None], nrm, n)
    n = np.where((np.sum(n * d, -1) > 0)[..., None], -n, n)  # facing the camera
    fwd = np.asarray(cam.forward, np.float64)
    depth = t * (d @ fwd)
    with jax.enable_x64(True):
        nv = np.array(world_to_view_direction(cam, jnp.asarray(n, jnp.float64)), np.float64)
    nv[~np.isfinite(depth)] = (0.0, 0.0, 1.0)
    return cam, GBuffer(jnp.asarray(depth, dtype), jnp.asarray(nv, dtype))


def stack(items):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *items)


_JIT: dict = {}
# modest counts everywhere the count does not matter: every compile is cheaper and shared
OPTS = {
    "crytek": {"samples": 8},
    "hemisphere": {"samples": 8},
    "sao": {"samples": 6},
    "hbao": {"directions": 4, "steps": 3},
    "gtao": {"slices": 2, "steps": 2},
}


def run(estimator, gb, cam, params=None, *, batched=False, key=None, **options):
    """``ssao`` jitted once per (estimator, options, batched); params, camera, key traced.
    Counts default to ``OPTS``."""
    options = {**OPTS[estimator], **options}
    cache = (estimator, batched, key is None, tuple(sorted(options.items())))
    if cache not in _JIT:
        f = lambda g, c, p, k: S.ssao(g, c, p, estimator=estimator, key=k, **options)  # noqa: E731
        _JIT[cache] = jax.jit(jax.vmap(f, in_axes=(0, 0, None, None)) if batched else f)
    return _JIT[cache](gb, cam, S.default_params(estimator) if params is None else params, key)


def run_constant(estimator, gb, cam):
    """``ssao`` with the default params closed over (constants while tracing: the specialised
    program, e.g. integer falloff exponents as multiplications), camera traced; jitted once
    per estimator."""
    cache = ("constant", estimator)
    if cache not in _JIT:
        p = S.default_params(estimator)
        _JIT[cache] = jax.jit(lambda g, c: S.ssao(g, c, p, estimator=estimator, **OPTS[estimator]))
    return _JIT[cache](gb, cam)


# ---------------------------------------------------------------------------------------
# flat surfaces


@pytest.mark.parametrize("estimator", ["hemisphere", "hbao", "gtao", "sao"])
def test_unoccluded_plane_is_one_at_any_angle(estimator):
    # jit + vmap over three views (steep to grazing) of the floor alone, float32
    frames = [planes_gbuffer(v, [FLOOR]) for v in VIEWS]
    cams, gbs = stack([c for c, _ in frames]), stack([g for _, g in frames])
    v = np.asarray(run(estimator, gbs, cams, batched=True))
    assert v.dtype == np.float32 and v.shape == (3, H, W)
    # float32 rounding of points of the same plane: elevations ~1e-6, not noise
    np.testing.assert_allclose(v, 1.0, atol=2e-5)


def test_crytek_grey_flats():
    # camera-facing plane: every antipodal kernel pair (8 cube corners) has one sample
    # behind the surface, A = 1/2 exactly and sat(A + A^2) = 0.75 (the article's grey flats)
    cam, gb = planes_gbuffer((0.0, 0.0, 4.0), [FLOOR])
    v = np.asarray(run("crytek", gb, cam))
    np.testing.assert_allclose(v, 0.75, atol=1e-6)
    # tilted (view 51 deg from the normal): the range check pulls samples toward 1/2,
    # documented as "about 0.75"
    cam, gb = planes_gbuffer(VIEWS[1], [FLOOR])
    v = np.asarray(run("crytek", gb, cam))
    assert abs(v.mean() - 0.75) < 0.01 and np.all(np.abs(v - 0.75) < 0.05)
    # depth alone gives the same (crytek ignores normals)
    np.testing.assert_array_equal(np.asarray(run("crytek", gb.depth, cam)), v)


# ---------------------------------------------------------------------------------------
# closed forms with the ray tracer


@pytest.mark.slow
def test_gtao_crease_and_wall_closed_forms():
    """GTAO with final power 1, sample distribution power 1 and a hard falloff at R
    estimates the cosine-weighted visibility of rays bounded by R. Closed forms
    (docs/references.md#ambient-occlusion) for floor pixels at distance d from the wall:

    * 90-degree crease (floor + infinite wall), R = 1: O = (acos c - c sqrt(1 - c^2))/pi,
      c = d/R (the bounded infinite wall; -> (1 + cos 90)/2 = 1/2 at the crease);
    * wall of height h = 0.5, R = 2 (4h, so rays longer than R only miss the far ends of
      the wall): O = (1 - d/sqrt(d^2 + h^2))/2.

    Tolerance 0.03 on the mean error of each band of d, 0.06 on its 90th percentile: 12
    slices with the 4x4 noise leave ~0.02 per-pixel noise, pixel-snapped samples off the
    slice line bias maxima up near the wall (about -0.015), and 12 steps miss the top of
    the horizon far from it (about +0.015; all measured, see docs/ssao.md)."""
    from jaxfx.scene import box, gbuffer, make_scene, plane

    cam = look_at((3.0, -1.0, 2.5), (0.0, 0.5, 0.0), fov_y_deg=60, width=96, height=72)
    crease = gbuffer(make_scene(cam, [plane((0, 0, 0), (0, 0, 1)), plane((0, 0, 0), (1, 0, 0))]))
    wall = gbuffer(make_scene(cam, [plane((0, 0, 0), (0, 0, 1)), box((-0.3, -40, 0), (0, 40, 0.5))]))
    hard = S.LinearFalloff(start=1.0, end=1.0)
    f = jax.jit(
        lambda g, r: S.gtao(
            g,
            cam,
            S.GTAOParams(radius=r, radius_multiplier=1.0, falloff=hard, sample_distribution_power=1.0, final_power=1.0),
            slices=12,
            steps=12,
        )
    )

    def bounded_wall(d):  # R = 1
        c = np.clip(d, 0.0, 1.0)
        return (np.arccos(c) - c * np.sqrt(1.0 - c * c)) / np.pi

    def wall_of_height(d, h=0.5):
        return 0.5 * (1.0 - d / np.sqrt(d * d + h * h))

    for gb, radius, closed, bands in (
        (crease, 1.0, bounded_wall, [(0.1, 0.3), (0.3, 0.5), (0.5, 0.7), (0.7, 0.9)]),
        (wall, 2.0, wall_of_height, [(0.1, 0.3), (0.3, 0.6), (0.6, 1.0), (1.0, 1.5)]),
    ):
        v = np.asarray(f(gb, radius))
        d = np.asarray(gb.position)[..., 0]
        floor = np.asarray(gb.prim_id) == 0
        for lo, hi in bands:
            sel = floor & (d > lo) & (d < hi)
            assert sel.sum() > 100
            err = v[sel] - (1.0 - closed(d[sel]))
            assert abs(err.mean()) < 0.03, (radius, lo, err.mean())
            assert np.percentile(np.abs(err), 90) < 0.06, (radius, lo)


# ---------------------------------------------------------------------------------------
# scale invariance, float64, sky


@pytest.mark.parametrize("estimator", S.ESTIMATORS)
def test_scale_invariance_and_float64(estimator):
    with jax.enable_x64(True):
        cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL], dtype=np.float64)
        base = eqx.tree_at(lambda q: q.radius, S.default_params(estimator), 1.5)
        outs = []
        for k in (1e-3, 1.0, 1e3):
            p = eqx.tree_at(lambda q: q.radius, base, base.radius * k)
            outs.append(np.asarray(run(estimator, GBuffer(gb.depth * k, gb.normal), cam, p)))
        assert outs[0].dtype == np.float64
        assert outs[1].min() < 0.9  # there is occlusion to be invariant about
        for o in (outs[0], outs[2]):
            # only a pixel-boundary tie broken differently by one rounding could differ
            np.testing.assert_allclose(o, outs[1], atol=1e-9)


@pytest.mark.parametrize("estimator", S.ESTIMATORS)
def test_sky_never_spreads_and_vmap_matches_single_frames(estimator):
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    hole = np.zeros((H, W), bool)
    hole[10:14, 15:22] = True
    d_inf = jnp.where(hole, jnp.inf, gb.depth)
    d_nan = jnp.where(hole, jnp.nan, gb.depth)
    single = [np.asarray(run(estimator, GBuffer(d, gb.normal), cam)) for d in (d_inf, d_nan)]
    # NaN is sky exactly as +inf is, bit for bit; sky is 1; everything finite
    np.testing.assert_array_equal(single[0], single[1])
    assert np.all(single[0][hole] == 1.0) and np.all(np.isfinite(single[1]))
    batch = run(
        estimator, stack([GBuffer(d_inf, gb.normal), GBuffer(d_nan, gb.normal)]), stack([cam, cam]), batched=True
    )
    # batched code is vectorised (and FMA-contracted) differently: float32 rounding only
    np.testing.assert_allclose(np.asarray(batch), np.stack(single), atol=1e-5)


def test_hemisphere_matches_numpy_reference():
    # float32 jaxfx against the float64 reference (tests/references/ssao.py); the reference's
    # pixel snapping agrees on every sample of this frame, so only float32 rounding is left
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    ref = reference.hemisphere(np.asarray(gb.depth), np.asarray(gb.normal), float(cam.tan_half_fov), samples=8)
    v = np.asarray(run("hemisphere", gb, cam))
    assert ref.min() < 0.9  # the crease is occluded
    np.testing.assert_allclose(v, ref, atol=1e-5)


@pytest.mark.parametrize("view", [VIEWS[0], VIEWS[2]])
def test_gtao_matches_numpy_reference_float64(view):
    # float64 jaxfx (the program of test_scale_invariance_and_float64) against the reference's
    # direct form: a(h) = (cos g + 2 h sin g - cos(2h - g))/4 at h = g -+ pi/2 +- asin(u) with
    # np.arctan2 / np.arcsin. The tolerance is the polynomial atan's error (< 3e-9, see
    # jaxfx.effects.ssao.gtao) times the few angles of a slice.
    with jax.enable_x64(True):
        cam, gb = planes_gbuffer(view, [FLOOR, WALL], dtype=np.float64)
        ref = reference.gtao(np.asarray(gb.depth), np.asarray(gb.normal), float(cam.tan_half_fov), slices=2, steps=2)
        v = np.asarray(run("gtao", gb, cam))
    assert ref.min() < 0.5  # the crease is occluded
    np.testing.assert_allclose(v, ref, atol=2e-8)


# ---------------------------------------------------------------------------------------
# half precision, extreme scales, bad values inside the frame


def _as(tree, dtype):
    """Every floating array of ``tree`` in ``dtype`` (masks and ids unchanged)."""
    return jax.tree_util.tree_map(lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, tree)


@pytest.mark.parametrize("dtype", [jnp.float16, jnp.bfloat16], ids=["float16", "bfloat16"])
@pytest.mark.parametrize("estimator", S.ESTIMATORS)
def test_half_precision_computes_in_float32(estimator, dtype):
    # The policy (docs/design.md#conventions): half precision in, float32 inside, the input
    # dtype out. Frames: the crease, and a camera-facing plane at depth 1e4 (where half
    # precision arithmetic overflowed: squared depths in radius units exceed 65504).
    crease, far = planes_gbuffer(VIEWS[0], [FLOOR, WALL]), planes_gbuffer((0.0, 0.0, 1e4), [FLOOR])
    cams = stack([crease[0], far[0]])
    half = stack([_as(crease[1], dtype), _as(far[1], dtype)])
    v = np.asarray(run(estimator, half, cams, batched=True).astype(jnp.float32))
    assert run(estimator, half, cams, batched=True).dtype == dtype
    # the float32 program on the same (exactly upcast) inputs, rounded to the half dtype; one
    # half-precision ulp of slack for float32 rounding of a differently fused program
    ref = np.asarray(run(estimator, _as(half, jnp.float32), cams, batched=True).astype(dtype).astype(jnp.float32))
    np.testing.assert_allclose(v, ref, atol=float(jnp.finfo(dtype).eps))
    assert v[0].min() < 0.9  # the crease is occluded
    # the far plane: crytek's grey flat (exactly 0.75, see test_crytek_grey_flats), else unoccluded
    np.testing.assert_allclose(v[1], 0.75 if estimator == "crytek" else 1.0, atol=float(jnp.finfo(dtype).eps))


@pytest.mark.parametrize("estimator", S.ESTIMATORS)
def test_float32_input_with_x64_enabled_stays_float32(estimator):
    # numpy float64 constants (slice turns, polynomial coefficients) are not weakly typed: under
    # x64 they widened float32 frames, and gtao's loop carry raised a TypeError. Reference: the
    # same estimator without x64 (the same float32 arithmetic).
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    f = jax.jit(lambda g, c: S.ssao(g, c, estimator=estimator, **OPTS[estimator]))
    ref = np.asarray(f(gb, cam))
    with jax.enable_x64(True):  # the same jitted function retraces with x64 on
        got = f(gb, cam)
    assert got.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(got), ref, atol=1e-5)


def test_half_precision_half_resolution():
    # gtao with half_resolution (the downsample and joint upsample too) in float16; bfloat16
    # takes the same casts (test_half_precision_computes_in_float32)
    dtype = jnp.float16
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    half = np.asarray(run("gtao", _as(gb, dtype), cam, half_resolution=True).astype(jnp.float32))
    assert run("gtao", _as(gb, dtype), cam, half_resolution=True).dtype == dtype
    # within the documented half-resolution difference of the full-resolution float32 frame
    assert np.abs(half - np.asarray(run("gtao", gb, cam))).mean() < 0.03


@pytest.mark.parametrize("estimator", S.ESTIMATORS)
def test_extreme_depth_over_radius(estimator):
    # float32, the radius fixed at its default 0.5 and the scene scaled: a tilted unoccluded
    # plane stays unoccluded (crytek: its grey flat, 0.75 once the radius is subpixel: every
    # sample lands on the pixel itself and the 8 cube corners split 4/4), never NaN; the crease
    # scaled together with the radius is unchanged (scale invariance)
    cam, gb = planes_gbuffer(VIEWS[1], [FLOOR])
    for k in (1e10, 1e25, 1e-30):
        v = np.asarray(run(estimator, GBuffer(gb.depth * k, gb.normal), cam))
        assert np.all(np.isfinite(v)), k
        if estimator in ("sao", "hbao"):  # the specialised program (hbao's squares overflowed there)
            c = np.asarray(run_constant(estimator, GBuffer(gb.depth * k, gb.normal), cam))
            np.testing.assert_allclose(c, 1.0, atol=2e-5, err_msg=str(k))
        if estimator == "crytek":
            assert abs(v.mean() - 0.75) < 0.01 and np.all(np.abs(v - 0.75) < 0.05), k
        else:
            np.testing.assert_allclose(v, 1.0, atol=2e-5, err_msg=str(k))
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    base = eqx.tree_at(lambda q: q.radius, S.default_params(estimator), np.float32(1.5))  # the compiled signature
    ref = np.asarray(run(estimator, gb, cam, base))
    for k in (1e20, 1e-30):
        p = eqx.tree_at(lambda q: q.radius, base, np.float32(base.radius * k))
        # float32 rounding of depth * k and radius * k (one ulp each) moves elevations by ~1e-7
        np.testing.assert_allclose(np.asarray(run(estimator, GBuffer(gb.depth * k, gb.normal), cam, p)), ref, atol=1e-5)


def test_normals_from_depth_in_radius_units():
    # depth alone: the normals are reconstructed from depth / radius, so scaling the scene and
    # the radius together changes nothing even where world-unit normals would underflow or
    # overflow (float32 cross products of neighbour offsets: ~depth^2)
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    base = eqx.tree_at(lambda q: q.radius, S.default_params("sao"), np.float32(1.5))
    ref = np.asarray(run("sao", gb.depth, cam, base))
    assert ref.min() < 0.9
    for k in (1e20, 1e-20):
        p = eqx.tree_at(lambda q: q.radius, base, np.float32(base.radius * k))
        np.testing.assert_allclose(np.asarray(run("sao", gb.depth * k, cam, p)), ref, atol=1e-5, err_msg=str(k))


@pytest.mark.parametrize("estimator", S.ESTIMATORS)
def test_non_finite_normal_is_sanitised(estimator):
    # a NaN or inf normal counts as facing the camera (0, 0, 1), as at sky pixels
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    facing = gb.normal.at[12, 20].set(jnp.asarray([0.0, 0.0, 1.0]))
    ref = np.asarray(run(estimator, GBuffer(gb.depth, facing), cam))
    for bad in (jnp.nan, jnp.inf):
        v = np.asarray(run(estimator, GBuffer(gb.depth, gb.normal.at[12, 20, 1].set(bad)), cam))
        np.testing.assert_array_equal(v, ref)
    # a zero normal counts the same; scaled normals (x1e30, x1e-30) give the unit normals' AO
    np.testing.assert_array_equal(
        np.asarray(run(estimator, GBuffer(gb.depth, gb.normal.at[12, 20].set(0.0)), cam)), ref
    )
    unit = np.asarray(run(estimator, gb, cam))
    for scale in (1e30, 1e-30):
        v = np.asarray(run(estimator, GBuffer(gb.depth, gb.normal * jnp.float32(scale)), cam))
        np.testing.assert_allclose(v, unit, atol=1e-5)


def test_non_finite_params_are_errors():
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR])
    with pytest.raises(ValueError, match="CrytekParams: radius must be finite, got inf"):
        S.CrytekParams(radius=math.inf)
    with pytest.raises(ValueError, match="LinearFalloff: end must be finite, got nan"):
        S.LinearFalloff(end=math.nan)
    with pytest.raises(ValueError, match="SAOParams: bias must be finite"):
        S.SAOParams(bias=-math.inf)
    # values that are finite but make the estimator divide by zero
    with pytest.raises(ValueError, match="SAOParams: epsilon must be > 0"):
        S.SAOParams(epsilon=0.0)
    with pytest.raises(ValueError, match=r"HBAOParams: angle_bias must be in \[0, pi/2\)"):
        S.HBAOParams(angle_bias=math.pi / 2)
    with pytest.raises(ValueError, match="softness must be a finite number >= 0, got inf"):
        S.sao(gb, cam, softness=np.float32(np.inf))
    # counts that would build huge tables or unrolled programs before anything runs
    with pytest.raises(ValueError, match=r"hemisphere: samples must be an integer in \[1, 4096\], got 10{15}"):
        S.hemisphere(gb, cam, samples=10**15)
    with pytest.raises(ValueError, match=r"gtao: slices must be an integer in \[1, 64\]"):
        S.gtao(gb, cam, slices=65)
    # built around the constructor's check, concrete: caught at trace time
    p = eqx.tree_at(lambda q: q.falloff.exponent, S.default_params("sao"), np.float32(np.inf))
    with pytest.raises(ValueError, match=r"sao: params.falloff.exponent must be finite, got inf"):
        S.sao(gb, cam, p)
    # traced (a fit): eqx.error_if when the program runs (docs/ssao.md#conventions)
    for estimator, where in (("crytek", lambda q: q.radius), ("sao", lambda q: q.falloff.power)):
        p = eqx.tree_at(where, S.default_params(estimator), jnp.float32(jnp.inf))
        with pytest.raises(jax.errors.JaxRuntimeError, match="every params field and softness must be finite"):
            jax.block_until_ready(run(estimator, gb, cam, p))
    for bad in (1.0, None):  # a falloff that is not a falloff Module: named at construction
        with pytest.raises(TypeError, match="GTAOParams: falloff must be a falloff Module"):
            S.GTAOParams(falloff=bad)
    # traced fields out of their ranges: hbao's strength / (1 - sin(angle_bias)) was NaN at pi/2
    for estimator, where, bad, message in (
        ("hbao", lambda q: q.angle_bias, 0.5 * np.pi, r"HBAOParams: angle_bias must be in \[0, pi/2\)"),
        ("sao", lambda q: q.epsilon, 0.0, "SAOParams: epsilon must be > 0"),
        ("sao", lambda q: q.falloff.power, -1.0, "PolynomialFalloff: power and exponent must be > 0"),
    ):
        p = eqx.tree_at(where, S.default_params(estimator), jnp.float32(bad))
        with pytest.raises(jax.errors.JaxRuntimeError, match=message):
            jax.block_until_ready(run(estimator, gb, cam, p))


# ---------------------------------------------------------------------------------------
# inputs, noise, resolution


def test_input_forms_agree():
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    from_depth = run("sao", gb.depth, cam)
    with_normals = run("sao", GBuffer(gb.depth, normals_from_depth(cam, gb.depth)), cam)
    np.testing.assert_allclose(np.asarray(from_depth), np.asarray(with_normals), atol=1e-6)
    packed = pack_normal_depth(gb.normal, gb.depth)
    np.testing.assert_allclose(np.asarray(run("sao", packed, cam)), np.asarray(run("sao", gb, cam)), atol=1e-4)


def test_noise_is_deterministic_and_kinds_differ():
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    key = jax.random.key(3)
    a = np.asarray(run("crytek", gb, cam, noise="random", key=key))
    b = np.asarray(run("crytek", gb, cam, noise="random", key=key))
    np.testing.assert_array_equal(a, b)
    c = np.asarray(run("crytek", gb, cam, noise="random", key=jax.random.key(4)))
    tile = np.asarray(run("crytek", gb, cam))
    hilbert = np.asarray(run("crytek", gb, cam, noise="hilbert"))
    assert np.any(a != c) and np.any(tile != hilbert)
    for x in (a, c, hilbert):  # same estimator, different noise: same mean within noise
        assert abs(x.mean() - tile.mean()) < 0.02


def test_half_resolution():
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    full = np.asarray(run("hemisphere", gb, cam))
    half = np.asarray(run("hemisphere", gb, cam, half_resolution=True))
    assert half.shape == (H, W) and half.dtype == np.float32
    assert np.abs(half - full).mean() < 0.03
    with pytest.raises(ValueError, match="even"):
        S.ssao(
            GBuffer(gb.depth[:29], gb.normal[:29]),
            look_at(VIEWS[0], (0, 0, 0), width=W, height=29),
            estimator="hemisphere",
            half_resolution=True,
        )


def _gather_index_types(hlo: str) -> list[set[str]]:
    """For every gather in the fused computations of compiled ``hlo``: the element types of
    the ops its index is computed from inside that fusion (walking back to its parameters)."""
    out = []
    for comp in re.split(r"\n(?=%|ENTRY)", hlo):
        defs = {}
        for line in comp.splitlines():
            m = re.match(r"\s*(?:ROOT )?(%[\w.-]+) = (\w+)\[[^]]*\]\S* (\w[\w-]*)\((.*)", line)
            if m:
                defs[m.group(1)] = (m.group(2), m.group(3), re.findall(r"%[\w.-]+", m.group(4).split("),")[0]))
        for _, op, args in defs.values():
            if op != "gather":
                continue
            types, todo, seen = set(), [args[1]], set()
            while todo:
                a = todo.pop()
                if a in seen or a not in defs:
                    continue
                seen.add(a)
                t, op_a, args_a = defs[a]
                if op_a != "parameter":
                    types.add(t)
                    todo += args_a
            out.append(types)
    return out


def test_compiled_fetch_index_is_computed_apart_from_its_gather():
    # the samples' pixel indices come from a buffer of their own (_core.fetch_many and
    # fetch_projected_many): inside the gather's fusion they are only integer bookkeeping, no
    # float projection (which LLVM would scalarise with the gather on CPUs without vector
    # gathers); both fetch helpers. The samples of a chunk of 8 (hemisphere, in the body of
    # its loop over 2 chunks) or of a march step (gtao: 2 slices x 2 sides) share one gather
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    pixels = gb.depth.size
    for est, opts, per_gather in (("hemisphere", {"samples": 16}, 8), ("gtao", OPTS["gtao"], 4)):
        fn = jax.jit(lambda g, c, est=est, opts=opts: S.ssao(g, c, estimator=est, **opts))
        hlo = fn.lower(gb, cam).compile().as_text()
        found = _gather_index_types(hlo)
        assert len(found) == 1, (est, found)
        assert all(types <= {"s32", "u32", "pred"} for types in found), (est, found)
        assert re.findall(r"= f32\[(\d+),1\]\S* gather\(", hlo) == [str(per_gather * pixels)], est


# ---------------------------------------------------------------------------------------
# gradients and the smooth form

SMALL = {
    "crytek": {"samples": 3},
    "hemisphere": {"samples": 3},
    "sao": {"samples": 3},
    "hbao": {"directions": 2, "steps": 2},
    "gtao": {"slices": 1, "steps": 2},
}


def _small_frame():
    """A 12x10 float64 frame of the crease with a patch of sky (call under x64)."""
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL], dtype=np.float64, width=12, height=10)
    sky = np.zeros((10, 12), bool)
    sky[2:4, 5:8] = True
    return cam, GBuffer(jnp.where(sky, jnp.inf, gb.depth), gb.normal)


@pytest.mark.parametrize("estimator", S.ESTIMATORS)
def test_gradients_float64_smooth_and_hard(estimator):
    """Softness is traced, so one program (and one reverse-mode program) is both the smooth
    form and, at softness 0, the hard one."""
    with jax.enable_x64(True):
        cam, gb = _small_frame()
        # C1 falloff so finite differences are meaningful everywhere
        params = eqx.tree_at(
            lambda q: (q.falloff, q.radius), S.default_params(estimator), (S.SmoothstepFalloff(0.3, 1.2), 1.5)
        )

        @jax.jit
        def f(start, end, softness):
            p = eqx.tree_at(lambda q: (q.falloff.start, q.falloff.end), params, (start, end))
            return S.ssao(gb, cam, p, softness=softness, **SMALL[estimator])

        x0 = (jnp.float64(0.3), jnp.float64(1.2))
        # smooth form: reverse mode against float64 finite differences
        check_grads(lambda s, e: f(s, e, 0.05), x0, order=1, modes=("rev",), atol=1e-5, rtol=1e-4)
        # hard form (softness 0): falloff gradients finite and non-zero (there is occlusion)
        out, pull = jax.vjp(lambda s, e: f(s, e, 0.0), *x0)
        grads = pull(jnp.ones_like(out))
        assert all(np.isfinite(float(g)) for g in grads) and any(float(g) != 0.0 for g in grads), grads
        assert np.abs(np.asarray(f(*x0, 0.05)) - np.asarray(out)).max() > 1e-4
        if estimator in ("hemisphere", "gtao"):  # a depth-test and a horizon estimator
            # softness 0 as an array selects the hard values (to the rounding of another
            # program): compare with the hard program (softness the Python number 0)
            hard = S.ssao(gb, cam, params, **SMALL[estimator])
            np.testing.assert_allclose(np.asarray(out), np.asarray(hard), atol=1e-9)


def test_depth_and_radius_gradients_finite_across_sky():
    # Through the fetches (the gather's transpose), the sky handling shared by every
    # estimator, and crytek's division by fetched depths. Radius and depth move pixel-snapped
    # samples, so finite differences would jump: finiteness only (crytek's radius gradient is
    # zero almost everywhere: its range check is a depth ratio).
    with jax.enable_x64(True):
        cam, gb = _small_frame()
        g = jax.grad(
            lambda r, d: jnp.sum(S.crytek(GBuffer(d, gb.normal), cam, S.CrytekParams(radius=r), **SMALL["crytek"])),
            argnums=(0, 1),
        )(jnp.float64(1.5), gb.depth)
        assert np.isfinite(float(g[0])) and np.all(np.isfinite(np.asarray(g[1])))
        assert np.any(np.asarray(g[1]) != 0.0)


# ---------------------------------------------------------------------------------------
# falloff families against their formulas


def test_falloff_families():
    # each family against its documented formula, evaluated in float64 numpy
    t = jnp.linspace(0.0, 2.0, 41)
    tn = np.asarray(t, np.float64)
    np.testing.assert_allclose(
        S.PolynomialFalloff(power=2.0, exponent=3.0)(t), np.maximum(0, 1 - tn**2) ** 3, atol=1e-6
    )
    np.testing.assert_allclose(S.LinearFalloff()(t), np.clip((1 - tn) / 0.615, 0, 1), atol=1e-6)
    s = np.clip((3 - tn) / 2, 0, 1)
    np.testing.assert_allclose(S.SmoothstepFalloff()(t), s * s * (3 - 2 * s), atol=1e-6)
    # the LearnOpenGL range check smoothstep(0, 1, R/|dz|) at |dz| = R and 2R
    np.testing.assert_allclose(S.SmoothstepFalloff()(jnp.asarray([1.0, 2.0])), [1.0, 0.5], atol=1e-6)
    # end <= start: a hard cut at end
    np.testing.assert_array_equal(S.LinearFalloff(start=1.0, end=1.0)(jnp.asarray([0.99, 1.01])), [1.0, 0.0])


@pytest.mark.parametrize("power, exponent", [(2.0, 3.0), (2.0, 1.0), (1.5, 2.0), (3.0, 0.5)])
def test_polynomial_falloff_constant_and_traced_exponents_agree(power, exponent):
    # constant small-integer exponents compile to multiplications, traced ones to exp/log
    t = jnp.linspace(0.0, 1.5, 301)
    ref = np.maximum(0, 1 - np.asarray(t, np.float64) ** power) ** exponent
    f = S.PolynomialFalloff(power=power, exponent=exponent)
    constant = jax.jit(lambda tt: f(tt))(t)
    traced = jax.jit(lambda ff, tt: ff(tt))(f, t)
    for out in (constant, traced):
        assert out.dtype == jnp.float32
        np.testing.assert_allclose(np.asarray(out), ref, atol=2e-6)
    # the traced form keeps its gradients in both fields
    g = jax.grad(lambda ff: jnp.sum(ff(t)))(f)
    assert np.isfinite(float(g.power)) and float(g.power) != 0.0 and np.isfinite(float(g.exponent))


# ---------------------------------------------------------------------------------------
# bad input


def test_bad_input_raises_clear_errors():
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR])
    with pytest.raises(ValueError, match=r"gtao: inputs must be .*got shape \(2, 30, 40, 1\)"):
        S.ssao(jnp.zeros((2, H, W, 1)), cam)
    with pytest.raises(ValueError, match=r"depth must have shape"):
        S.ssao(jnp.ones((H, W + 1)), cam)
    with pytest.raises(ValueError, match=r"normal must have shape"):
        S.hemisphere(_bad_normal_gbuffer(), cam)
    with pytest.raises(ValueError, match=r"gbuffer.depth must have shape"):
        S.gtao(GBuffer(jnp.ones((H, W - 2)), jnp.ones((H, W - 2, 3))), cam)
    with pytest.raises(ValueError, match="radius must be > 0"):
        S.GTAOParams(radius=0.0)
    with pytest.raises(jax.errors.JaxRuntimeError, match="radius must be > 0"):  # traced: eqx.error_if
        jax.block_until_ready(jax.jit(lambda r: S.crytek(gb, cam, S.CrytekParams(radius=r)))(-1.0))
    with pytest.raises(ValueError, match="samples must be an integer >= 1"):
        S.hemisphere(gb, cam, samples=0)
    with pytest.raises(TypeError, match="slices must be an integer"):
        S.gtao(gb, cam, slices=2.5)
    with pytest.raises(ValueError, match="estimator must be one of"):
        S.ssao(gb, cam, estimator="ssgi")
    with pytest.raises(TypeError, match="params must be a HBAOParams"):
        S.hbao(gb, cam, S.GTAOParams())
    with pytest.raises(ValueError, match="noise must be one of"):
        S.sao(gb, cam, noise="blue")
    with pytest.raises(ValueError, match="needs a PRNG key"):
        S.sao(gb, cam, noise="random")
    with pytest.raises(ValueError, match="only used with noise='random'"):
        S.sao(gb, cam, key=jax.random.key(0))
    with pytest.raises(ValueError, match="softness must be a finite number >= 0"):
        S.sao(gb, cam, softness=-1.0)
    with pytest.raises(TypeError, match="unexpected keyword"):
        S.ssao(gb, cam, estimator="hbao", slices=3)


def _bad_normal_gbuffer():
    """A GBuffer whose normal plane has the wrong trailing size (built around the checks)."""
    gb = GBuffer(jnp.ones((H, W)), jnp.ones((H, W, 3)))
    return eqx.tree_at(lambda g: g.normal, gb, jnp.ones((H, W, 2)))


def test_params_dispatch_and_defaults():
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR])
    # the estimator follows the params class (its own options are the ones accepted) ...
    with pytest.raises(TypeError, match="hemisphere.. got an unexpected keyword argument 'slices'"):
        S.ssao(gb, cam, S.HemisphereParams(), slices=2)
    # ... and is gtao without either
    with pytest.raises(TypeError, match="gtao.. got an unexpected keyword argument 'samples'"):
        S.ssao(gb, cam, samples=2)
    with pytest.raises(TypeError, match="params must be one of"):
        S.ssao(gb, cam, params=object())
    assert isinstance(S.default_params("gtao"), S.GTAOParams)
    # XeGTAO 1.30's XE_GTAO_DEFAULT_* values (radius multiplier, falloff range 0.615,
    # sample distribution power, final power, thin-occluder compensation)
    p = S.GTAOParams()
    assert math.isclose(float(p.radius_multiplier), 1.457, rel_tol=1e-6)
    assert math.isclose(float(p.falloff.start), 1 - 0.615, rel_tol=1e-6)
    assert float(p.sample_distribution_power) == 2.0 and float(p.final_power) == pytest.approx(2.2)
    assert float(p.thin_occluder_compensation) == 0.0


@pytest.mark.parametrize("estimator", ["sao", "hbao"])
def test_constant_params_specialise_without_changing_the_result(estimator):
    # closed-over params are constants while tracing: integer falloff exponents become
    # multiplications; passed as arguments they are traced (exp/log). Same visibility.
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    p = S.default_params(estimator)
    assert isinstance(p.falloff.power, np.ndarray) and p.falloff.power.dtype == np.float32
    traced = run(estimator, gb, cam, p)
    constant_fn = lambda g: S.ssao(g, cam, p, estimator=estimator, **OPTS[estimator])  # noqa: E731
    constant = run_constant(estimator, gb, cam)
    # the specialisation happened: no exp/log left in the constant program, some in the traced
    traced_jaxpr = str(jax.make_jaxpr(lambda g, q: S.ssao(g, cam, q, estimator=estimator, **OPTS[estimator]))(gb, p))
    constant_jaxpr = str(jax.make_jaxpr(constant_fn)(gb))
    assert " exp " in traced_jaxpr and " log " in traced_jaxpr
    assert " exp " not in constant_jaxpr and " log " not in constant_jaxpr
    assert np.asarray(traced).min() < 0.9  # there is occlusion
    np.testing.assert_allclose(np.asarray(constant), np.asarray(traced), atol=2e-6)


def test_fitted_params_are_the_shipped_files_scaled_by_the_reach():
    # reference: the shipped JSON read with the json module, radius times the reach
    import json
    from importlib import resources

    for name in ("hemisphere", "sao"):
        raw = json.loads((resources.files("jaxfx") / "data" / "fitted" / f"{name}.json").read_text())
        p = S.fitted_params(name, reach=3.0)
        assert type(p) is type(S.default_params(name))
        np.testing.assert_allclose(float(p.radius), 3.0 * raw["ssao"]["radius"], rtol=1e-6)
        np.testing.assert_allclose(float(S.fitted_params(name).radius), raw["ssao"]["radius"], rtol=1e-6)
    with pytest.raises(ValueError, match="estimator"):
        S.fitted_params("nope")


@pytest.mark.parametrize("estimator", ["hemisphere", "hbao"])
def test_hard_estimators_agree_in_forward_and_reverse_mode(estimator):
    # the hard path's shared depth gathers have a custom batching rule under a custom JVP
    # (_core._stacked_gather): forward and reverse mode must both run and agree,
    # <w, J v> = <J^T w, v>, and the batched derivative must equal the single frame's (the
    # rule itself is checked against plain indexing below)
    cam, gb = planes_gbuffer(VIEWS[0], [FLOOR, WALL])
    rng = np.random.default_rng(3)
    v = jnp.asarray(rng.normal(size=gb.depth.shape).astype(np.float32))
    w = jnp.asarray(rng.normal(size=gb.depth.shape).astype(np.float32))

    def f(depth):
        return S.ssao(GBuffer(depth, gb.normal), cam, estimator=estimator, **OPTS[estimator])

    _, jv = jax.jvp(f, (gb.depth,), (v,))
    (jtw,) = jax.vjp(f, gb.depth)[1](w)
    lhs, rhs = float(jnp.sum(w * jv)), float(jnp.sum(jtw * v))
    assert np.isfinite(lhs) and abs(lhs - rhs) <= 1e-3 * max(1.0, abs(lhs))
    batched = jax.vmap(lambda d, t: jax.jvp(f, (d,), (t,))[1])(jnp.stack([gb.depth] * 2), jnp.stack([v, v]))
    np.testing.assert_allclose(np.asarray(batched), np.stack([np.asarray(jv)] * 2), atol=1e-5)


def test_stacked_gather_equals_plain_indexing_under_every_transform():
    from jaxfx.effects.ssao import _core

    rng = np.random.default_rng(4)
    z = jnp.asarray(rng.normal(size=50).astype(np.float32))
    t = jnp.asarray(rng.normal(size=50).astype(np.float32))
    idx = jnp.asarray(rng.integers(0, 50, size=(3, 4, 5)), jnp.int32)
    plain = lambda zz, ii: zz[ii]  # noqa: E731
    np.testing.assert_array_equal(_core._stacked_gather(z, idx), plain(z, idx))
    out, tan = jax.jvp(lambda zz: _core._stacked_gather(zz, idx), (z,), (t,))
    np.testing.assert_array_equal(tan, t[idx])
    g = jnp.asarray(rng.normal(size=idx.shape).astype(np.float32))
    (back,) = jax.vjp(lambda zz: _core._stacked_gather(zz, idx), z)[1](g)
    np.testing.assert_allclose(back, jax.vjp(lambda zz: plain(zz, idx), z)[1](g)[0], rtol=1e-6)
    zb, ib = jnp.stack([z, -z]), jnp.stack([idx, idx[::-1]])
    for axes in ((0, 0), (0, None), (None, 0)):
        args = (zb if axes[0] == 0 else z, ib if axes[1] == 0 else idx)
        got = jax.vmap(_core._stacked_gather, in_axes=axes)(*args)
        np.testing.assert_array_equal(got, jax.vmap(plain, in_axes=axes)(*args))


def _scan_lengths(jaxpr):
    """The lengths of every ``scan`` in a jaxpr, nested ones included."""
    out = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "scan":
            out.append(eqn.params["length"])
        for p in eqn.params.values():
            for sub in p if isinstance(p, (list, tuple)) else [p]:
                inner = getattr(sub, "jaxpr", None)
                if inner is not None:
                    out += _scan_lengths(getattr(inner, "jaxpr", inner))
    return out


def test_one_at_a_time_maps_the_batch_and_keeps_values_and_derivatives():
    from jaxfx.effects.ssao import _core

    rng = np.random.default_rng(5)
    xs = jnp.asarray(rng.normal(size=(3, 7)).astype(np.float32))
    scales = jnp.asarray([0.5, 1.0, 2.0], jnp.float32)

    def f(x, s):  # closes over a traced float (the scale): hoisted and batched with the args
        return _core.one_at_a_time(lambda y: jnp.sin(s * y) * y, x)

    def plain(x, s):
        return jnp.sin(s * x) * x

    for axes in ((0, None), (None, 0), (0, 0)):
        args = (xs if axes[0] == 0 else xs[0], scales if axes[1] == 0 else scales[1])
        np.testing.assert_allclose(jax.vmap(f, in_axes=axes)(*args), jax.vmap(plain, in_axes=axes)(*args), rtol=1e-6)
        # the batch runs as a lax.map over its 3 items, not as one batched program
        assert 3 in _scan_lengths(jax.make_jaxpr(jax.vmap(f, in_axes=axes))(*args).jaxpr)
    # derivatives are the plain function's, in both modes and under vmap of grad
    g = jax.grad(lambda x, s: jnp.sum(f(x, s)), argnums=(0, 1))(xs[0], scales[1])
    want = jax.grad(lambda x, s: jnp.sum(plain(x, s)), argnums=(0, 1))(xs[0], scales[1])
    for a, b in zip(g, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6)
    gv = jax.vmap(jax.grad(lambda x, s: jnp.sum(f(x, s)), argnums=1))(xs, scales)
    gv_want = jax.vmap(jax.grad(lambda x, s: jnp.sum(plain(x, s)), argnums=1))(xs, scales)
    np.testing.assert_allclose(gv, gv_want, rtol=1e-6)
    _, t = jax.jvp(lambda s: jax.vmap(f, in_axes=(0, None))(xs, s), (scales[1],), (jnp.float32(1.0),))
    _, t_want = jax.jvp(lambda s: jax.vmap(plain, in_axes=(0, None))(xs, s), (scales[1],), (jnp.float32(1.0),))
    np.testing.assert_allclose(t, t_want, rtol=1e-6)


def test_multi_tile_frames_under_vmap_equal_single_frames(monkeypatch):
    # tiles of 300 pixels: the 40 x 30 test frames have four, so vmap takes the frames one at
    # a time (_core.one_at_a_time, shared by every estimator's tiles); a single frame's
    # derivatives then go through its custom_jvp, vmap of grad through the batched tiles
    from jaxfx.effects.ssao import _core

    monkeypatch.setattr(_core, "TILE_PIXELS", 300)
    frames = [planes_gbuffer(v, [FLOOR, WALL]) for v in VIEWS[:2]]
    cams, gbs = stack([c for c, _ in frames]), stack([g for _, g in frames])

    def one(g, c, r):
        return S.ssao(g, c, S.HemisphereParams(radius=r), estimator="hemisphere", softness=0.05, samples=4)

    single = np.stack([np.asarray(jax.jit(one)(g, c, 0.4)) for c, g in frames])
    batch = jax.jit(jax.vmap(one, in_axes=(0, 0, None)))(gbs, cams, 0.4)
    np.testing.assert_allclose(np.asarray(batch), single, atol=1e-5)
    assert single.min() < 0.9  # the crease is occluded

    def slope(g, c):  # d visibility / d radius per pixel (forward mode)
        return jax.jvp(lambda r: one(g, c, r), (jnp.float32(0.4),), (jnp.float32(1.0),))[1]

    t_single = np.stack([np.asarray(jax.jit(slope)(g, c)) for c, g in frames])
    t_batch = jax.jit(jax.vmap(slope))(gbs, cams)
    assert np.all(np.isfinite(t_single)) and np.abs(t_single).max() > 0.1
    np.testing.assert_allclose(np.asarray(t_batch), t_single, atol=1e-4)
    # reverse mode through the single frame's custom_jvp: the sum of the per-pixel slopes (the
    # two programs round differently: 2e-5 of the absolute sum with one tile, no wrapper)
    c0, g0 = frames[0]
    grad = float(jax.jit(jax.grad(lambda r: jnp.sum(one(g0, c0, r))))(jnp.float32(0.4)))
    assert abs(grad - t_single[0].sum()) <= 1e-4 * np.abs(t_single[0]).sum()
