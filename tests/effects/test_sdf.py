"""jaxfx.effects.sdf against independent references: closed-form distances of discs and straight edges,
a numpy point-to-segment distance with a crossing-number inside test, numpy float64
square roots, jax.scipy.ndimage.map_coordinates (GL bilinear), exact box-filter coverage
of a straight edge, and supersampled coverage of the vector art."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.ndimage as ndi
from jax.scipy.ndimage import map_coordinates
from jax.test_util import check_grads

from jaxfx import metrics
from jaxfx import texture as T
from jaxfx.effects import sdf

# jitted once per shape (eager sampling compiles op by op)
sample = jax.jit(T.sample, static_argnames=("filter", "wrap"))


# ------------------------------------------------------------------ bad input


def test_bad_input_names_the_argument():
    m = jnp.zeros((16, 16), bool)
    with pytest.raises(TypeError, match="distance_transform: mask must be a bool"):
        sdf.distance_transform(jnp.zeros((8, 8), jnp.float32))
    with pytest.raises(ValueError, match="distance_transform: mask must be \\(H, W\\)"):
        sdf.distance_transform(jnp.zeros((2, 8, 8), bool))
    with pytest.raises(ValueError, match="sampling"):
        sdf.distance_transform(m, sampling=(1.0, -1.0))
    with pytest.raises(ValueError, match="encode: out_shape must not be larger"):
        sdf.encode(m, (32, 8), spread=2.0)
    with pytest.raises(ValueError, match="encode: spread must be finite and > 0"):
        sdf.encode(m, (8, 8), spread=0.0)
    for bits in (0, 17):
        with pytest.raises(ValueError, match="encode: bits must be in 1..16"):
            sdf.encode(m, (8, 8), spread=2.0, bits=bits)
    with pytest.raises(TypeError, match="bits must be an int"):
        sdf.encode(m, (8, 8), spread=2.0, bits=8.0)
    with pytest.raises(TypeError, match="encode: mask must be a bool"):
        sdf.encode(jnp.zeros((16, 16)), (8, 8), spread=2.0)
    with pytest.raises(ValueError, match="encode_coverage: coverage must be \\(H, W\\)"):
        sdf.encode_coverage(jnp.zeros((16, 16, 1)), (8, 8), spread=2.0)
    with pytest.raises(ValueError, match="render: combine must be given"):
        sdf.render(jnp.zeros((4, 4, 2)), jnp.zeros((3, 2)), spread=2.0)
    with pytest.raises(ValueError, match="encode_shapes: circles need a square"):
        sdf.encode_shapes(sdf.glyph("disc"), (16, 8), spread=2.0)
    with pytest.raises(ValueError, match="glyph: name must be one of"):
        sdf.glyph("Q")
    with pytest.raises(ValueError, match=r"render: pixels_per_texel must be a scalar or broadcast to uv's pixels"):
        sdf.render(jnp.zeros((8, 8)), jnp.zeros((4, 4, 2)), spread=2.0, pixels_per_texel=jnp.ones(3))
    with pytest.raises(TypeError, match="shape_distance: points"):
        sdf.shape_distance(sdf.glyph("disc"), "ab")
    place = sdf.decal_transform((0.5, 0.5), (0.5, 0.5))
    for hw in ((1, 8), (8, 1)):  # no 2 x 2 quads for the derivatives: a decal error, not render's
        with pytest.raises(ValueError, match="decal: surface_uv must be at least 2 x 2 pixels"):
            sdf.decal(jnp.zeros((8, 8)), jnp.zeros(hw + (2,)), place, spread=2.0)


def test_bad_values_and_types_are_named_errors():
    # issue 16: each of these was accepted (a wrong answer) or a numpy / JAX error naming nothing
    m = np.ones((6, 7), bool)
    tex = jnp.full((4, 4), 0.5)
    cases = [
        (ValueError, "decode: spread must be finite and > 0", lambda: sdf.decode(tex, spread=0)),
        (
            ValueError,
            "render: spread must be finite and > 0",
            lambda: sdf.render(tex, jnp.zeros((2, 2)), spread=np.inf),
        ),
        (TypeError, "rasterize: shape must be an integer", lambda: sdf.rasterize(sdf.glyph("disc"), (4.5, 4))),
        (TypeError, "encode: out_shape must be an integer", lambda: sdf.encode(m, (4.5, 4), spread=1.0)),
        (ValueError, "SDFStyle: color must be straight RGBA in \\[0, 1\\]", lambda: sdf.SDFStyle(color=(2, 0, 0, 1))),
        (ValueError, "SDFStyle: outline_outer must be finite", lambda: sdf.SDFStyle(outline_outer=np.inf)),
        (TypeError, "SDFStyle: softness must be a real number", lambda: sdf.SDFStyle(softness="a")),
        (ValueError, "over: top .* leading shape", lambda: sdf.over(jnp.ones((4, 4, 4)), jnp.ones((3, 3, 3)))),
        (TypeError, "distance_transform: sampling must be a number", lambda: sdf.distance_transform(m, sampling="a")),
        (TypeError, "signed_distance: sampling must be a number", lambda: sdf.signed_distance(m, sampling=True)),
        (
            ValueError,
            "distance_transform: temperature must be a finite scalar > 0",
            lambda: sdf.distance_transform(m, temperature=0),
        ),
        (ValueError, "glyph: name must be one of", lambda: sdf.glyph(["A"])),
        (
            ValueError,
            "render: combine='median' needs",
            lambda: sdf.render(tex, jnp.zeros((2, 2)), spread=1.0, combine="median"),
        ),
        (ValueError, "render: wrap must be one of", lambda: sdf.render(tex, jnp.zeros((2, 2)), spread=1.0, wrap="x")),
        (
            TypeError,
            "render: params must be an SDFStyle",
            lambda: sdf.render(tex, jnp.zeros((2, 2)), params={}, spread=1.0),
        ),
        (ValueError, "Circle: radius must be finite and > 0", lambda: sdf.Circle((0.5, 0.5), 0.0)),
        (ValueError, "decal_transform: size must be finite and > 0", lambda: sdf.decal_transform((0, 0), (0, 1))),
        (
            ValueError,
            "render: layers must be a tuple",
            lambda: sdf.render(tex, jnp.zeros((2, 2)), spread=1.0, layers="glow"),
        ),
        (
            ValueError,
            "decal: layers must be a tuple",
            lambda: sdf.decal(tex, jnp.zeros((2, 2, 2)), jnp.zeros((2, 3)), spread=1.0, layers=("halo",)),
        ),
        (TypeError, "style_layers: params must be an SDFStyle", lambda: sdf.style_layers({})),
        (
            ValueError,
            "decal: tile must be an even number",
            lambda: sdf.decal(tex, jnp.zeros((4, 4, 2)), jnp.zeros((2, 3)), spread=1.0, tile=5),
        ),
        (
            ValueError,
            "decal: onto must be \\(H, W, 3\\) or \\(H, W, 4\\)",
            lambda: sdf.decal(tex, jnp.zeros((4, 4, 2)), jnp.zeros((2, 3)), spread=1.0, onto=jnp.zeros((4, 5, 3))),
        ),
        (
            TypeError,
            "decal: mask must be a bool",
            lambda: sdf.decal(tex, jnp.zeros((2, 2, 2)), jnp.zeros((2, 3)), jnp.ones((2, 2)), spread=1.0),
        ),
    ]
    for exc, msg, call in cases:
        with pytest.raises(exc, match=msg):
            call()


def test_polygon_repeated_vertices_are_skipped_and_degenerate_rings_rejected():
    # issue 16: a repeated consecutive vertex (a zero-length edge) made the distance 0 or NaN
    # everywhere. Reference: the numpy distance of the ring without the repeats.
    clean = [(0.2, 0.2), (0.8, 0.2), (0.8, 0.8), (0.2, 0.8)]
    dup = sdf.Polygon([[(0.2, 0.2), (0.8, 0.2), (0.8, 0.2), (0.8, 0.8), (0.2, 0.8), (0.2, 0.2)]])
    n = 8
    c = (np.arange(n) + 0.5) / n
    p = np.stack(np.meshgrid(c, c), axis=-1)
    np.testing.assert_allclose(
        np.asarray(sdf.shape_distance(dup, p.astype(np.float32))), np_polygon_sd([clean], p), atol=1e-6
    )
    for channels in (1, 3):
        tex = sdf.encode_shapes(dup, (n, n), spread=2.0, bits=None, channels=channels)
        ref = sdf.encode_shapes(sdf.Polygon([clean]), (n, n), spread=2.0, bits=None, channels=channels)
        np.testing.assert_allclose(np.asarray(tex), np.asarray(ref), atol=1e-6)
    g = jax.grad(
        lambda e: jnp.sum(sdf.encode_shapes(eqx.tree_at(lambda q: q.edges, dup, e), (n, n), spread=2.0, bits=None))
    )(dup.edges)
    assert np.all(np.isfinite(np.asarray(g)))
    for ring, why in (
        ([(0.5, 0.5)] * 4, "distinct"),
        ([(0.5, 0.5)], "distinct"),
        ([(0, 0), (1, 1), (2, 2)], "zero area"),
    ):
        with pytest.raises(ValueError, match=f"Polygon: ring 0 .*{why}"):
            sdf.Polygon([ring])
    with pytest.raises(ValueError, match="Polygon: ring 0 has non-finite"):
        sdf.Polygon([[(0, 0), (1, 0), (np.nan, 1)]])


def test_edt_any_finite_spacing_and_tiny_temperatures_are_finite():
    # issue 16: sampling >= 1e19 overflowed the float32 squares (inf; scipy is finite), and
    # temperatures <= 1e-19 gave inf with a NaN gradient. References: scipy's
    # distance_transform_edt(m, sampling) rounded to float32; the soft form's t -> 0 limit
    # is the exact distance.
    m = np.ones((6, 7), bool)
    m[2, 3] = m[5, 0] = False
    for sampling in ((1e19, 3e18),):
        out = np.asarray(sdf.distance_transform(m, sampling=sampling))
        np.testing.assert_allclose(out, ndi.distance_transform_edt(m, sampling=sampling).astype(np.float32), rtol=2e-7)
    f = jax.jit(jax.value_and_grad(lambda t: jnp.sum(sdf.distance_transform(m, temperature=t))))
    exact = ndi.distance_transform_edt(m).sum()
    for t in (1e-20, 1e-30):
        v, g = f(jnp.float32(t))
        np.testing.assert_allclose(float(v), exact, rtol=1e-6)
        assert np.isfinite(float(g))
    np.testing.assert_allclose(float(jnp.sum(sdf.distance_transform(m, temperature=1e-45))), exact, rtol=1e-6)


def test_array_likes_are_accepted(glyph_tex):
    # issue 16: Python lists gave "Cannot determine dtype of [[...]]"; they equal the arrays
    # (inputs as in the tests below: shared programs)
    uv = plane(64, 4.0)[0]
    np.testing.assert_array_equal(
        np.asarray(sdf.render(np.asarray(glyph_tex).tolist(), np.asarray(uv).tolist(), spread=3.0)),
        np.asarray(sdf.render(glyph_tex, uv, spread=3.0)),
    )
    np.testing.assert_array_equal(np.asarray(sdf.distance_transform([[True, False, True]])), [[1.0, 0.0, 1.0]])
    cov = sdf.rasterize(sdf.glyph("disc"), (128, 128), supersample=4)
    np.testing.assert_array_equal(
        np.asarray(sdf.encode_coverage(np.asarray(cov).tolist(), (16, 16), spread=3.0, bits=None)),
        np.asarray(sdf.encode_coverage(cov, (16, 16), spread=3.0, bits=None)),
    )
    np.testing.assert_allclose(np.asarray(sdf.over([0.0, 0.0, 0.0, 0.5], [1.0, 1.0, 1.0])), [0.5, 0.5, 0.5])
    np.testing.assert_allclose(np.asarray(sdf.decode([0.5, 1.0], spread=2.0)), [0.0, 2.0])


N_EXTREME = 8
# jitted once, shared by both spreads (the spread is traced)
_coverage_vg = jax.jit(
    jax.value_and_grad(lambda c, s: jnp.sum(sdf.encode_coverage(c, (N_EXTREME, N_EXTREME), spread=s, bits=None) ** 2))
)
_shapes_vg = jax.jit(
    jax.value_and_grad(
        lambda q, s: jnp.sum(sdf.encode_shapes(q, (N_EXTREME, N_EXTREME), spread=s, bits=None, channels=3) ** 2)
    )
)
_EXTREME_STYLE = sdf.SDFStyle(outline_outer=0.5, softness=0.5)
_render_vg = jax.jit(
    jax.value_and_grad(
        lambda t, u, s: jnp.sum(sdf.render(t, u, params=_EXTREME_STYLE, spread=s, pixels_per_texel=3.0) ** 2),
        argnums=(0, 1),
    )
)


@pytest.mark.parametrize("spread", [1.0, 64.0])
def test_extreme_spreads_and_shapes_give_finite_values_and_gradients(spread):
    # stability cases (docs/stability.md): spreads 1 and 64 texels, empty and full masks and
    # coverage, one-texel shapes; every output and gradient finite, textures in [0, 1]
    n = N_EXTREME
    one = np.zeros((n, n), bool)
    one[3, 4] = True

    def finite(*xs):
        return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(xs))

    for m in (np.zeros((n, n), bool), np.ones((n, n), bool), one):
        tex = np.asarray(sdf.encode(m, (n, n), spread=spread, bits=None))
        assert finite(tex) and tex.min() >= 0 and tex.max() <= 1
        assert finite(_coverage_vg(jnp.asarray(m, jnp.float32), spread))
    circle = sdf.Circle((1.5 / n, 1.5 / n), 0.5 / n)
    square = sdf.Polygon([[(4 / n, 3 / n), (5 / n, 3 / n), (5 / n, 4 / n), (4 / n, 4 / n)]])
    assert finite(_shapes_vg((circle, square), spread))
    uv = plane(6, 3.0)[0]  # (AA from derivatives on saturated fields: test_render_gradients_finite_and_correct)
    for t in (jnp.zeros((n, n)), jnp.ones((n, n)), jnp.asarray(sdf.encode(one, (n, n), spread=spread, bits=None))):
        assert finite(_render_vg(t, uv, spread))


def test_shape_distances_of_far_and_tiny_points_are_finite():
    # the lengths are scaled before squaring (_numerics.safe_norm): 1e20 squared had overflowed
    # float32 to -inf with a zero gradient
    far = jnp.asarray([[1e20, 0.5], [0.5, -3e30]], jnp.float32)
    for shape in (sdf.glyph("disc"), sdf.glyph("E")):
        d = np.asarray(sdf.shape_distance(shape, far))
        np.testing.assert_allclose(d, [-1e20, -3e30], rtol=1e-5)
        g = np.asarray(jax.grad(lambda p, s=shape: jnp.sum(sdf.shape_distance(s, p)))(far))
        np.testing.assert_allclose(np.abs(g).max(axis=-1), 1.0, rtol=1e-4)  # a unit gradient
    c = sdf.Circle((0.0, 0.0), 1e-25)  # a disc of radius 1e-25 seen from 3e-25: its square underflowed
    np.testing.assert_allclose(np.asarray(sdf.shape_distance(c, jnp.asarray([[3e-25, 0.0]]))), -2e-25, rtol=1e-5)


# ------------------------------------------------------------------ encoding


def np_polygon_sd(rings, p):
    """Independent numpy reference: min point-to-segment distance, even-odd sign."""
    d = np.full(p.shape[:-1], np.inf)
    inside = np.zeros(p.shape[:-1], bool)
    for ring in rings:
        ring = np.asarray(ring, float)
        for a, b in zip(ring, np.roll(ring, -1, axis=0), strict=False):
            e = b - a
            t = np.clip(((p - a) @ e) / (e @ e), 0, 1)
            d = np.minimum(d, np.linalg.norm(p - a - t[..., None] * e, axis=-1))
            if a[1] != b[1]:
                xc = a[0] + (p[..., 1] - a[1]) * e[0] / e[1]
                inside ^= ((a[1] > p[..., 1]) != (b[1] > p[..., 1])) & (p[..., 0] < xc)
    return np.where(inside, d, -d)


RINGS_A = [
    [
        (0.42, 0.12),
        (0.58, 0.12),
        (0.86, 0.88),
        (0.70, 0.88),
        (0.6263, 0.68),
        (0.3737, 0.68),
        (0.30, 0.88),
        (0.14, 0.88),
    ],
    [(0.5, 0.3372), (0.5747, 0.54), (0.4253, 0.54)],
]


def test_encode_shapes_is_exact_signed_distance():
    n, spread = 24, 3.0
    tex = np.asarray(sdf.encode_shapes(sdf.Polygon(RINGS_A), (n, n), spread=spread, bits=None))
    c = (np.arange(n) + 0.5) / n
    p = np.stack(np.meshgrid(c, c), axis=-1)
    ref = np.clip(0.5 + np_polygon_sd(RINGS_A, p) * n / (2 * spread), 0, 1)
    np.testing.assert_allclose(tex, ref, atol=2e-6)
    # the built-in 'A' is this polygon; shape_distance agrees too
    np.testing.assert_allclose(
        np.asarray(sdf.shape_distance(sdf.glyph("A"), jnp.asarray(p, jnp.float32))),
        np_polygon_sd(RINGS_A, p),
        atol=1e-6,
    )
    q = np.asarray(sdf.encode_shapes(sdf.glyph("A"), (n, n), spread=spread))
    np.testing.assert_allclose(q * 255, np.round(q * 255), atol=1e-4)  # 8-bit levels
    np.testing.assert_allclose(q, ref, atol=0.5 / 255 + 1e-6)


def test_encode_mask_and_coverage_of_disc_match_analytic():
    # 256^2 disc -> 32^2 texture (R = 8): decoded distance against r - |p - c| in texels.
    # The mask's edge is known to half a hi-res pixel; sub-pixel seeds from anti-aliased
    # coverage halve the mean error (Gustavson & Strand 2011).
    hi, lo, spread = 128, 16, 3.0
    px = lo / hi  # one hi-res pixel in texels
    disc = sdf.Circle((0.47, 0.52), 0.31)
    c = (np.arange(lo) + 0.5) / lo
    p = np.stack(np.meshgrid(c, c), axis=-1)
    exact = (0.31 - np.hypot(p[..., 0] - 0.47, p[..., 1] - 0.52)) * lo
    band = np.abs(exact) < spread - 0.5
    mask_tex = sdf.encode(sdf.rasterize(disc, (hi, hi)), (lo, lo), spread=spread, bits=None)
    cov_tex = sdf.encode_coverage(sdf.rasterize(disc, (hi, hi), supersample=4), (lo, lo), spread=spread, bits=None)
    e_mask = np.abs(np.asarray(sdf.decode(mask_tex, spread=spread)) - exact)[band]
    e_cov = np.abs(np.asarray(sdf.decode(cov_tex, spread=spread)) - exact)[band]
    assert e_mask.max() < 0.6 * px and e_mask.mean() < 0.35 * px
    assert e_cov.max() < 0.6 * px and e_cov.mean() < 0.6 * e_mask.mean()
    assert np.all(np.asarray(mask_tex)[exact > spread + 0.1] == 1.0)
    assert np.all(np.asarray(mask_tex)[exact < -spread - 0.1] == 0.0)


def test_coverage_seeds_keep_a_straight_edge_exact_on_both_sides():
    # a vertical edge at x = e through a partial column: decoded distance e - (x + 0.5) on both
    # sides (the full column beside a partial one had been a seed too: 0.3-0.5 texels off)
    x = np.arange(16)
    for e in (8.1, 8.3, 8.49, 8.7, 8.9):
        cov = np.tile(np.clip(e - x, 0, 1), (8, 1)).astype(np.float32)
        d = np.asarray(sdf.decode(sdf.encode_coverage(cov, (8, 16), spread=4.0, bits=None), spread=4.0))[4]
        exact = e - (x + 0.5)
        near = np.abs(exact) < 3
        np.testing.assert_allclose(d[near], exact[near], atol=1e-5)


def test_unequal_reductions_measure_in_output_texels():
    # (64, 64) -> (64, 16) and (16, 64): a texel is 4 source pixels along one axis and 1 along
    # the other. Straight edges across the reduced axis decode to their exact texel distance in
    # all three encoders (the coverage encoder's geometric-mean scale had read them 2x off,
    # and encode's half-pixel term 0.125 texels off)
    e, spread = 30.3, 4.0
    x = np.arange(64)
    j = np.arange(16)
    exact = e / 4 - (j + 0.5)
    near = np.abs(exact) < spread - 0.5
    cov = np.tile(np.clip(e - x, 0, 1), (64, 1)).astype(np.float32)
    mask = np.tile(x < 30, (64, 1))
    for transpose in (False, True):
        c, m = (cov.T, mask.T) if transpose else (cov, mask)
        out = (16, 64) if transpose else (64, 16)

        def line(tex, transpose=transpose):
            d = np.asarray(sdf.decode(tex, spread=spread))
            return d[:, 20] if transpose else d[20]

        d_cov = line(sdf.encode_coverage(c, out, spread=spread, bits=None))
        np.testing.assert_allclose(d_cov[near], exact[near], atol=1e-5)
        d_mask = line(sdf.encode(m, out, spread=spread, bits=None))
        np.testing.assert_allclose(d_mask[near], (30 / 4 - (j + 0.5))[near], atol=1e-5)
    # a slanted polygon: encode_shapes is exact in texel space (numpy point-to-segment
    # distances of the polygon stretched onto the texel grid); coverage of 256^2 within the
    # square texture's error (its corners), where the old scale had been 1.9 texels off
    ring = [(0.1, 0.1), (0.55, 0.1), (0.75, 0.9), (0.1, 0.9)]
    poly = sdf.Polygon([ring])
    hi = sdf.rasterize(poly, (256, 256), supersample=4)
    for h, w in ((64, 16), (16, 64)):
        q = np.stack(np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5), axis=-1)
        exact = np_polygon_sd([np.asarray(ring) * [w, h]], q)
        band = np.abs(exact) < spread - 0.5
        d = np.asarray(sdf.decode(sdf.encode_shapes(poly, (h, w), spread=spread, bits=None), spread=spread))
        np.testing.assert_allclose(d[band], exact[band], atol=2e-5)
        tex = sdf.encode_coverage(hi, (h, w), spread=spread, bits=None)
        err = np.abs(np.asarray(sdf.decode(tex, spread=spread)) - exact)[band]
        assert err.max() < 0.25 and err.mean() < 0.05
    # differentiable in the vertices on a non-square texture too
    g = jax.grad(lambda p: jnp.sum(sdf.encode_shapes(p, (16, 8), spread=spread, bits=None)))(poly)
    assert np.all(np.isfinite(np.asarray(g.edges))) and np.any(np.asarray(g.edges) != 0)


def test_msdf_keeps_corners_that_one_channel_rounds():
    # a square of 8 x 8 texels magnified 16x: corner deviation in texels
    n, hi = 16, 128
    sq = sdf.Polygon([[(0.25, 0.25), (0.75, 0.25), (0.75, 0.75), (0.25, 0.75)]])
    ref = np.asarray(sdf.rasterize(sq, (hi, hi)))
    uv = T.uv_grid(hi, hi)
    one = np.asarray(sample(sdf.encode_shapes(sq, (n, n), spread=3.0, bits=None), uv)) >= 0.5
    three = np.asarray(sdf.median3(sample(sdf.encode_shapes(sq, (n, n), spread=3.0, bits=None, channels=3), uv))) >= 0.5
    one_err = float(metrics.edge_displacement(jnp.asarray(one), jnp.asarray(ref), scale=n / hi).max)
    three_err = float(metrics.edge_displacement(jnp.asarray(three), jnp.asarray(ref), scale=n / hi).max)
    assert one_err > 0.15  # single channel rounds the 90-degree corner (~0.3 texel)
    assert three_err <= n / hi + 1e-6  # MSDF: exact to the hi-res pixel
    # the median of the MSDF has the exact distance's sign at every texel centre
    c = (np.arange(n) + 0.5) / n
    p = jnp.asarray(np.stack(np.meshgrid(c, c), -1), jnp.float32)
    med = np.asarray(sdf.median3(sdf.encode_shapes(sq, (n, n), spread=3.0, bits=None, channels=3)))
    assert np.all((med > 0.5) == (np.asarray(sdf.shape_distance(sq, p)) > 0))


def test_rasterize_and_glyphs():
    for name in sdf.GLYPHS:
        g = sdf.glyph(name)
        m = np.asarray(sdf.rasterize(g, (48, 48)))
        c = (np.arange(48) + 0.5) / 48
        p = np.stack(np.meshgrid(c, c), axis=-1)
        if isinstance(g, sdf.Circle):
            ref = np.hypot(p[..., 0] - 0.5, p[..., 1] - 0.5) < 0.36
        else:
            ref = np_polygon_sd([np.asarray(g.edges[:, 0])], p) > 0 if name != "A" else np_polygon_sd(RINGS_A, p) > 0
        np.testing.assert_array_equal(m, ref)
        assert 0.03 < m.mean() < 0.6
        assert not m[:4].any() and not m[-4:].any()  # margin for the spread
    cov = np.asarray(sdf.rasterize(sdf.glyph("disc"), (16, 16), supersample=8))
    assert cov.dtype == np.float32 and np.isclose(cov.mean(), np.pi * 0.36**2, atol=0.01)


# ------------------------------------------------------------------ rendering


@pytest.fixture(scope="module")
def glyph_tex():
    return sdf.encode_shapes(sdf.glyph("E"), (16, 16), spread=3.0, bits=None)


def plane(n, scale, dtype=jnp.float32):
    """uv of an n x n screen whose pixels are 1/scale texels of a 16^2 texture, and the
    exact derivatives (jax.jvp of the mapping)."""
    xy = jnp.stack(jnp.meshgrid(jnp.arange(n, dtype=dtype) + 0.5, jnp.arange(n, dtype=dtype) + 0.5), axis=-1)

    def f(xy):
        return xy / jnp.asarray(16 * scale, dtype)

    dx, dy = T.uv_derivatives(f, xy)
    return f(xy), dx, dy


def test_render_alpha_test_equals_map_coordinates(glyph_tex):
    uv, _, _ = plane(64, 4.0)
    rgba = np.asarray(sdf.render(glyph_tex, uv, spread=3.0))
    # reference: GL LINEAR = map_coordinates(order=1, mode="nearest") at x = u w - 0.5
    x, y = uv[..., 0] * 16 - 0.5, uv[..., 1] * 16 - 0.5
    v = map_coordinates(glyph_tex, [y, x], order=1, mode="nearest")
    np.testing.assert_array_equal(rgba[..., 3], np.asarray(v >= 0.5, np.float32))
    np.testing.assert_array_equal(rgba[..., :3], rgba[..., 3:] * np.ones(3, np.float32))  # white, premultiplied


def test_aa_is_exact_box_coverage_of_a_straight_edge():
    # a linear field (vertical edge at u = 0.4) is reproduced exactly by bilinear filtering;
    # a 1-pixel ramp over the pixel distance is then the exact box-filter coverage
    n, spread, edge = 16, 4.0, 0.4
    u = (np.arange(n) + 0.5) / n
    tex = jnp.asarray(np.tile(np.clip(0.5 + (edge - u) * n / (2 * spread), 0, 1), (n, 1)), jnp.float32)
    for scale in (4.0, 9.5):
        px = int(n * scale)
        uv, dx, dy = plane(px, scale)
        a = np.asarray(sdf.render(tex, uv, dx, dy, spread=spread)[..., 3])
        xe = edge * px  # edge position in pixels
        cover = np.clip(xe - np.arange(px), 0, 1)  # area of pixel [j, j+1] left of the edge
        inner = slice(int(2 * scale), px - int(2 * scale))  # away from clamped borders
        np.testing.assert_allclose(a[inner, inner], np.tile(cover, (px, 1))[inner, inner], atol=2e-5)
        b = np.asarray(sdf.render(tex, uv, spread=spread, pixels_per_texel=scale)[..., 3])
        np.testing.assert_allclose(a, b, atol=2e-5)


def test_effects_colours_and_premultiplication(glyph_tex):
    st = sdf.SDFStyle(
        color=(0.2, 0.4, 0.6, 1.0),
        outline_outer=1.0,
        outline_color=(1.0, 0.0, 0.0, 1.0),
        glow_width=1.5,
        glow_color=(0.0, 1.0, 0.0, 0.5),
    )
    n, spread = 16, 3.0
    c = (np.arange(n) + 0.5) / n
    p = np.stack(np.meshgrid(c, c), axis=-1)
    d = np.asarray(sdf.shape_distance(sdf.glyph("E"), jnp.asarray(p, jnp.float32))) * n  # texels, at texel centres
    out = np.asarray(sdf.render(glyph_tex, jnp.asarray(p, jnp.float32), params=st, spread=spread, pixels_per_texel=8.0))
    fill, band = d > 0.2, (d < -0.2) & (d > -0.8)
    np.testing.assert_allclose(out[fill], np.array([[0.2, 0.4, 0.6, 1.0]]).repeat(fill.sum(), 0), atol=1e-5)
    np.testing.assert_allclose(out[band], np.array([[1.0, 0.0, 0.0, 1.0]]).repeat(band.sum(), 0), atol=1e-5)
    glow = (d < -1.2) & (d > -2.3)
    a = out[glow, 3]
    assert np.all((a > 0) & (a < 0.5)) and np.allclose(out[glow, 1], a)  # green, premultiplied
    far = d < -2.6
    np.testing.assert_array_equal(out[far], 0.0)
    assert np.all(out[..., :3] <= out[..., 3:] + 1e-6)


def test_drop_shadow_is_the_glyph_at_an_offset(glyph_tex):
    off = (2.0 / 16, 1.0 / 16)
    st = sdf.SDFStyle(color=(1, 1, 1, 0), shadow_offset=off, shadow_color=(0, 0, 0, 0.5), shadow_softness=0.0)
    uv, _, _ = plane(64, 4.0)
    out = np.asarray(sdf.render(glyph_tex, uv, params=st, spread=3.0))
    glyph = np.asarray(sdf.render(glyph_tex, uv - jnp.asarray([[off]], jnp.float32), spread=3.0))[..., 3]
    np.testing.assert_allclose(out[..., 3], 0.5 * glyph, atol=1e-6)


def test_layers_compose_as_porter_duff_over(glyph_tex):
    """Fill with outline, glow and drop shadow in one render equal the three drawn alone
    (the other layers' alpha 0) and stacked by premultiplied "over" in numpy, top to bottom,
    where they overlap with partial alphas (the compose sums coverage planes times RGBA rows,
    docs/performance.md#culled-tiles)."""
    uv, dx, dy = plane(32, 2.0)
    full = sdf.SDFStyle(
        color=(0.2, 0.4, 0.6, 0.9),
        outline_outer=0.5,
        outline_color=(1.0, 0.0, 0.0, 0.8),
        glow_width=1.0,
        glow_color=(0.0, 1.0, 0.0, 0.7),
        shadow_offset=(1.0 / 16, 0.5 / 16),
        shadow_color=(0.1, 0.0, 0.3, 0.6),
        shadow_softness=0.5,
    )
    clear = (0.0, 0.0, 0.0, 0.0)
    alone = {
        "top": eqx.tree_at(lambda s: (s.glow_color, s.shadow_color), full, (clear, clear)),
        "glow": eqx.tree_at(lambda s: (s.color, s.outline_color, s.shadow_color), full, (clear, clear, clear)),
        "shadow": eqx.tree_at(lambda s: (s.color, s.outline_color, s.glow_color), full, (clear, clear, clear)),
    }
    top, glow, shadow = (np.asarray(sdf.render(glyph_tex, uv, dx, dy, alone[k], spread=3.0)) for k in alone)

    def over(a, b):
        return a + (1 - a[..., 3:]) * b

    got = np.asarray(sdf.render(glyph_tex, uv, dx, dy, full, spread=3.0))
    np.testing.assert_allclose(got, over(over(top, glow), shadow), atol=2e-6)
    # the layers overlap with partial alphas, so the order shows
    both = (top[..., 3] > 0.05) & (glow[..., 3] > 0.05) & (shadow[..., 3] > 0.05)
    assert both.sum() > 20 and np.abs(over(over(shadow, glow), top) - got)[both].max() > 0.05


def test_effect_wider_than_spread_is_reported(glyph_tex):
    uv, dx, dy = plane(16, 1.0)
    wide = sdf.SDFStyle(glow_width=3.5, glow_color=(1, 1, 1, 1))
    assert float(sdf.effect_reach(wide)) == 3.5
    with pytest.raises(ValueError, match="beyond the encoded spread"):
        sdf.render(glyph_tex, uv, params=wide, spread=3.0)
    sdf.render(glyph_tex, uv, params=wide, spread=3.0, check_spread=False)
    # pixel units: 2 px of outline at 0.5 px per texel reach 4 texels
    px = sdf.SDFStyle(outline_outer=2.0)
    with pytest.raises(ValueError, match="beyond the encoded spread"):
        sdf.render(glyph_tex, uv, params=px, spread=3.0, units="pixels", pixels_per_texel=0.5)
    sdf.render(glyph_tex, uv, params=px, spread=3.0, units="pixels", pixels_per_texel=2.0)
    # traced widths: a runtime error under jit
    f = jax.jit(
        lambda s: sdf.render(glyph_tex, uv, params=sdf.SDFStyle(glow_width=s, glow_color=(1, 1, 1, 1)), spread=3.0)
    )
    jax.block_until_ready(f(jnp.float32(2.0)))
    with pytest.raises(Exception, match="beyond the encoded spread"):
        jax.block_until_ready(f(jnp.float32(3.5)))


def test_layers_left_out_or_kept_whatever_is_traced(glyph_tex):
    """``layers`` decides which optional layers are computed: the same image as the style
    without them (their alpha 0, an independent way to draw nothing), a traced style computes
    both by default, and a named layer is drawn from a traced style as from a concrete one."""
    uv, dx, dy = plane(24, 2.0)
    both = sdf.SDFStyle(glow_width=1.0, glow_color=(1, 1, 0, 1), shadow_color=(0, 0, 0, 0.5))
    no_shadow = eqx.tree_at(lambda s: s.shadow_color, both, (0.0, 0.0, 0.0, 0.0))
    assert sdf.style_layers(both) == ("glow", "shadow") and sdf.style_layers(no_shadow) == ("glow",)
    assert sdf.style_layers(sdf.SDFStyle()) == ()  # the default glow and shadow have alpha 0
    assert sdf.style_layers(sdf.SDFStyle(glow_color=(1, 1, 1, 1))) == ()  # a glow of width 0
    ref = np.asarray(sdf.render(glyph_tex, uv, dx, dy, no_shadow, spread=3.0))
    got = np.asarray(sdf.render(glyph_tex, uv, dx, dy, both, spread=3.0, layers=("glow",)))
    np.testing.assert_array_equal(got, ref)
    # the reach counts the layers drawn: a shadow softness of 4 reaches 2 texels only when drawn
    soft = eqx.tree_at(lambda s: s.shadow_softness, both, 4.0)
    assert float(sdf.effect_reach(soft)) == 2.0 and float(sdf.effect_reach(soft, ("glow",))) == 1.0
    seen = []

    def traced(style, layers):
        seen.append(sdf.style_layers(style))
        return sdf.render(glyph_tex, uv, dx, dy, style, spread=3.0, layers=layers)

    f = jax.jit(traced, static_argnums=1)
    np.testing.assert_allclose(np.asarray(f(no_shadow, ("glow",))), ref, atol=1e-6)
    full = np.asarray(sdf.render(glyph_tex, uv, dx, dy, both, spread=3.0))
    np.testing.assert_allclose(np.asarray(f(both, None)), full, atol=1e-6)
    assert seen == [("glow", "shadow")] * 2  # traced: both layers count as drawn
    assert np.abs(full - ref).max() > 0.1  # the shadow shows


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_render_jit_vmap_dtype(glyph_tex, dtype):
    with jax.enable_x64(dtype == "float64"):
        tex = jnp.asarray(glyph_tex, dtype)
        uv, dx, dy = plane(24, 2.0, dtype)
        st = sdf.SDFStyle(outline_outer=0.5, glow_width=1.0, glow_color=(1, 1, 0, 1), shadow_color=(0, 0, 0, 0.5))
        f = jax.jit(lambda t, u, a, b: sdf.render(t, u, a, b, st, spread=3.0))
        out = f(tex, uv, dx, dy)
        assert out.dtype == np.dtype(dtype) and out.shape == (24, 24, 4)
        batch = jax.vmap(f, in_axes=(None, 0, 0, 0))(
            tex, jnp.stack([uv, uv + 0.01]), jnp.stack([dx, dx]), jnp.stack([dy, dy])
        )
        np.testing.assert_allclose(np.asarray(batch[0]), np.asarray(out), atol=1e-6)
        np.testing.assert_allclose(np.asarray(batch[1]), np.asarray(f(tex, uv + 0.01, dx, dy)), atol=1e-6)


def test_render_gradients_finite_and_correct(glyph_tex):
    with jax.enable_x64(True):
        tex = jnp.asarray(glyph_tex, jnp.float64)
        uv, dx, dy = plane(10, 1.5, jnp.float64)
        uv = uv + 0.013  # off the texel grid (bilinear kinks)
        # (the drop shadow is the same fetch at an offset: left out to keep the compile small)
        st = sdf.SDFStyle(softness=0.7, outline_outer=0.4, glow_width=1.0, glow_color=(1, 1, 0, 1))

        @jax.jit
        def f(t, u):  # AA with effects, plus the plain alpha test (zero gradient)
            return jnp.sum(sdf.render(t, u, dx, dy, st, spread=3.0) ** 2) + jnp.sum(sdf.render(t, u, spread=3.0))

        check_grads(f, (tex, uv), order=1, modes=("rev",), eps=1e-7)
        g = jax.grad(f, argnums=(0, 1))(tex, uv)
        assert all(np.all(np.isfinite(np.asarray(x))) for x in g)
        assert np.abs(np.asarray(g[1])).sum() > 0


# ------------------------------------------------------------------ decals


@pytest.mark.parametrize("magnification", [4, 16, 64])
def test_decal_on_plane_against_vector_art(magnification):
    # a 16^2 SDF decal placed on a plane (surface uv affine in the pixel), magnified 4-64x:
    # the alpha test equals the exact inside test of the art (but for pixels within
    # ~0.35 texel of the edge) and AA alpha matches supersampled coverage
    art = sdf.glyph("disc")
    lo, px = 16, 64
    tex = sdf.encode_shapes(art, (lo, lo), spread=3.0)
    placement = sdf.decal_transform((0.3, 0.6), (0.2, 0.1), rotation=0.3)
    span = px / (lo * magnification)  # decal-uv extent of the screen
    # surface uv chosen so that the screen shows decal uv [0.5 - span/2, 0.5 + span/2]^2 around (0.2, 0.5)
    lin = placement[:, :2]
    origin = jnp.asarray([[[0.5 - span / 2 - 0.3 * (magnification > 4), 0.5 - span / 2]]], jnp.float32)
    c = jnp.arange(px, dtype=jnp.float32) + 0.5
    xy = jnp.stack(jnp.meshgrid(c, c), -1)
    decal_uv = origin + xy * (span / px)
    surface_uv = (decal_uv - placement[None, None, :, 2]) @ jnp.linalg.inv(lin).T
    rgba = sdf.decal(tex, surface_uv, placement, spread=3.0)
    hard = sdf.decal(tex, surface_uv, placement, params=sdf.SDFStyle(aa_width=0.0), spread=3.0)
    d = np.asarray(sdf.shape_distance(art, decal_uv)) * lo  # texels
    inside = d > 0
    sure = np.abs(d) > 0.35
    np.testing.assert_array_equal((np.asarray(hard[..., 3]) > 0.5)[sure], inside[sure])
    # AA alpha against 8 x 8 supersampled exact coverage of each pixel
    o = (jnp.arange(8, dtype=jnp.float32) + 0.5) / 8 - 0.5
    sub = jnp.stack(jnp.meshgrid(o, o), -1).reshape(1, 1, -1, 2) * (span / px)
    cov = np.mean(np.asarray(sdf.shape_distance(art, decal_uv[:, :, None, :] + sub)) > 0, axis=-1)
    err = np.abs(np.asarray(rgba[..., 3]) - cov)
    assert np.sqrt(np.mean(err**2)) < 0.03
    # exact derivatives (a plane: uv affine in the pixel) give the same as GPU quads
    ex = jnp.broadcast_to(jnp.linalg.inv(lin)[:, 0] * (span / px), surface_uv.shape)
    ey = jnp.broadcast_to(jnp.linalg.inv(lin)[:, 1] * (span / px), surface_uv.shape)
    np.testing.assert_allclose(
        np.asarray(sdf.decal(tex, surface_uv, placement, None, ex, ey, spread=3.0)), np.asarray(rgba), atol=1e-4
    )


def test_decal_outside_and_mask_are_transparent():
    tex = sdf.encode_shapes(sdf.glyph("diamond"), (16, 16), spread=3.0)
    surface_uv = T.uv_grid(32, 32)
    place = sdf.decal_transform((0.25, 0.25), (0.5, 0.5))
    mask = jnp.ones((32, 32), bool).at[:, :8].set(False)
    out = np.asarray(sdf.decal(tex, surface_uv, place, mask, spread=3.0))
    assert out[:, :8].max() == 0 and out[16:, :].max() == 0 and out[:, 16:].max() == 0
    assert out[4:12, 8:14, 3].max() == 1.0
    frame = np.asarray(sdf.over(jnp.asarray(out), jnp.full((32, 32, 3), 0.5)))
    np.testing.assert_allclose(frame[20:, 20:], 0.5)
    f = jax.jit(jax.vmap(lambda u: sdf.decal(tex, u, place, spread=3.0)))
    np.testing.assert_allclose(
        np.asarray(f(jnp.stack([surface_uv] * 2))[1]),
        np.asarray(sdf.decal(tex, surface_uv, place, spread=3.0)),
        atol=1e-6,
    )


@pytest.mark.parametrize("size", [(40, 56), (41, 57)])
def test_decal_in_tiles_equals_one_pass(size):
    """Culled tiles give the one-pass decal: the same premultiplied RGBA, the same image
    composited with ``onto`` as ``over`` of it, the same gradients, under jit and vmap, for
    even and odd frames, a shadow reaching out of the decal's rectangle, a mask and a traced
    style; a style wider than its spread (check_spread=False: its far field is not 0) is
    not culled."""
    h, w = size
    rng = np.random.default_rng(3)
    tex = sdf.encode_shapes(sdf.glyph("E"), (16, 16), spread=3.0)
    i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    suv = jnp.asarray(np.stack([j / w * (0.6 + i / h), i / h + 0.1 * j / w], -1), jnp.float32)
    place = sdf.decal_transform((0.3, 0.6), (0.3, 0.25), rotation=0.4)
    mask = jnp.asarray(rng.uniform(size=(h, w)) > 0.1)
    style = sdf.SDFStyle(outline_outer=0.5, shadow_offset=(0.2, 0.15), shadow_color=(0, 0, 0, 0.6))
    onto = jnp.asarray(rng.uniform(size=(h, w, 3)), jnp.float32)

    def f(place, suv, tile, onto=None, style=style, **kw):
        return sdf.decal(tex, suv, place, mask, params=style, spread=3.0, tile=tile, onto=onto, **kw)

    ref = np.asarray(f(place, suv, None))
    assert 0.02 < (ref[..., 3] > 0).mean() < 0.3  # a decal in a corner of the frame
    t = 4  # tiles of 4 x 4: the drawn ones fill more than one group of 8 tiles
    drawn = (ref[..., 3] > 0)[: h // t * t, : w // t * t].reshape(h // t, t, w // t, t).any(axis=(1, 3)).sum()
    assert drawn > 8
    tiled = jax.jit(f, static_argnums=2)
    np.testing.assert_array_equal(np.asarray(tiled(place, suv, t)), ref)
    got = np.asarray(tiled(place, suv, t, onto))
    np.testing.assert_allclose(got, np.asarray(sdf.over(jnp.asarray(ref), onto)), atol=1e-6)
    away = place.at[:, 2].add(5.0)  # off the frame: no tile drawn, onto left as it was
    np.testing.assert_array_equal(np.asarray(tiled(away, suv, t)), 0.0)
    np.testing.assert_array_equal(np.asarray(tiled(away, suv, t, onto)), np.asarray(onto))
    batch = jax.vmap(lambda u: f(place, u, t))(jnp.stack([suv, suv + 0.05]))
    np.testing.assert_allclose(np.asarray(batch[1]), np.asarray(f(place, suv + 0.05, None)), atol=1e-6)
    traced = jax.jit(lambda a: f(place, suv, t, style=eqx.tree_at(lambda s: s.outline_outer, style, a)))
    np.testing.assert_array_equal(np.asarray(traced(jnp.float32(0.5))), ref)
    assert "scan" in str(traced.trace(jnp.float32(0.5)).jaxpr)  # a traced style is culled too

    def loss(place, tile):
        return jnp.sum(f(place, suv, tile, onto) * jnp.asarray([[[0.3, 0.5, 0.2]]]))

    g1, g0 = jax.grad(loss)(place, t), jax.grad(loss)(place, None)
    assert np.all(np.isfinite(np.asarray(g1))) and np.abs(np.asarray(g0)).max() > 0
    np.testing.assert_allclose(np.asarray(g1), np.asarray(g0), rtol=1e-4, atol=1e-4)
    # gradients of a batch (the tiles' predicate is one for the batch under vmap)
    shifted = jnp.stack([place, place.at[0, 2].add(0.4)])  # the second decal elsewhere
    gb = jax.grad(lambda p: jnp.sum(jax.vmap(lambda q: loss(q, t))(p)))(shifted)
    np.testing.assert_allclose(np.asarray(gb[0]), np.asarray(g0), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(np.asarray(gb[1]), np.asarray(jax.grad(loss)(shifted[1], None)), rtol=1e-4, atol=1e-4)
    wide = sdf.SDFStyle(glow_width=6.0, glow_color=(1, 1, 1, 1))  # reaches 6 > 3 texels
    far = np.asarray(f(place, suv, None, style=wide, check_spread=False))
    assert far[np.asarray(mask)][:, 3].min() > 0  # it glows everywhere
    np.testing.assert_array_equal(np.asarray(f(place, suv, t, style=wide, check_spread=False)), far)
    glow = jax.jit(lambda g: f(place, suv, t, style=eqx.tree_at(lambda s: s.glow_width, wide, g), check_spread=False))
    np.testing.assert_allclose(np.asarray(glow(jnp.float32(6.0))), far, atol=1e-6)  # traced: every tile


def test_decal_is_zero_where_every_tap_reads_the_border_even_at_a_horizon():
    """A plane receding to its horizon: near the top rows a pixel's footprint spans thousands
    of texels. The anti-aliasing ramp's floor had been 1e-3 of the footprint there, wider
    than the spread, so the saturated far-field distance -spread gave alpha ~0.5 in one pass
    where the culled tiles left 0 (and a batch depended on what its other items saw: the
    tiles' flags are the batch's union). The floor is at most 1e-3 texels now: the decal is 0
    wherever every tap reads the border, in one pass as in the tiles."""
    h, w = 48, 64
    y = np.arange(h)[:, None] + 0.5
    x = (np.arange(w)[None, :] + 0.5) / w - 0.5
    depth = np.exp(-y / 4.0)
    suv = np.stack(np.broadcast_arrays(0.5 + 0.2 * x / depth, 0.2 + 0.05 / depth), -1).astype(np.float32)
    m = np.zeros((64, 64), bool)
    m[16:50, 20:44] = True
    tex = sdf.encode(jnp.asarray(m), (32, 32), spread=4.0)
    place = sdf.decal_transform((0.5, 0.5), (0.6, 0.6))
    one = np.asarray(sdf.decal(tex, jnp.asarray(suv), place, spread=4.0, tile=None))
    duv = suv @ np.asarray(place)[:, :2].T + np.asarray(place)[:, 2]
    far = ((duv < -2 / 32) | (duv > 1 + 2 / 32)).any(-1)
    footprint = np.abs(np.diff(duv[:, :, 1], axis=0)).max() * 32  # texels per pixel down a column
    assert far.sum() > 1000 and footprint > 1e4 and (one[..., 3] > 0.5).sum() > 20  # the decal is drawn
    np.testing.assert_array_equal(one[far], 0.0)
    tiled = np.asarray(sdf.decal(tex, jnp.asarray(suv), place, spread=4.0, tile=16))
    np.testing.assert_array_equal(tiled, one)
    other = suv[::-1].copy()  # a batch item whose horizon is where the first item's decal is
    batch = jax.vmap(lambda u: sdf.decal(tex, u, place, spread=4.0, tile=16))(jnp.asarray(np.stack([suv, other])))
    np.testing.assert_array_equal(np.asarray(batch[0]), one)


@pytest.mark.parametrize("dtype", ["float16", "bfloat16"])
def test_half_precision_computes_in_float32_and_keeps_the_dtype(dtype, glyph_tex):
    # the policy (docs/design.md#conventions): every function accepts half precision, computes
    # in float32 and returns the input dtype. Reference: the float32 result from the same
    # (half-rounded) inputs, rounded to the dtype. Inputs as in the tests above (shared programs).
    dt = jnp.dtype(dtype)

    def h(x, d):  # an input in half precision, then in the dtype under test
        return jnp.asarray(x).astype(dt).astype(d)

    disc, sq = sdf.glyph("disc"), sdf.Polygon([[(0.25, 0.25), (0.75, 0.25), (0.75, 0.75), (0.25, 0.75)]])
    mask = sdf.rasterize(disc, (128, 128))
    cov = sdf.rasterize(disc, (128, 128), supersample=4)
    c = (np.arange(16) + 0.5) / 16
    p = np.stack(np.meshgrid(c, c), axis=-1).astype(np.float32)
    uv = plane(64, 4.0)[0]
    diamond = sdf.encode_shapes(sdf.glyph("diamond"), (16, 16), spread=3.0)
    place = sdf.decal_transform((0.25, 0.25), (0.5, 0.5))
    calls = {
        "rasterize": lambda d: sdf.rasterize(disc, (16, 16), supersample=8, dtype=d),
        "encode": lambda d: sdf.encode(mask, (16, 16), spread=3.0, bits=None, dtype=d),
        "encode_coverage": lambda d: sdf.encode_coverage(h(cov, d), (16, 16), spread=3.0, bits=None),
        "encode_shapes": lambda d: sdf.encode_shapes(sdf.glyph("E"), (16, 16), spread=3.0, bits=None, dtype=d),
        "encode_shapes msdf": lambda d: sdf.encode_shapes(sq, (16, 16), spread=3.0, bits=None, channels=3, dtype=d),
        "decode": lambda d: sdf.decode(h(glyph_tex, d), spread=3.0),
        "shape_distance": lambda d: sdf.shape_distance(sdf.glyph("E"), h(p, d)),
        "msdf_distance": lambda d: sdf.msdf_distance(sq, h(p, d)),
        "median3": lambda d: sdf.median3(h(np.repeat(p[..., :1], 3, axis=-1), d)),
        "render": lambda d: sdf.render(h(glyph_tex, d), h(uv, d), spread=3.0),
        "decal_transform": lambda d: sdf.decal_transform((0.25, 0.25), (0.5, 0.5), rotation=0.3, dtype=d),
        "decal": lambda d: sdf.decal(h(diamond, d), h(T.uv_grid(32, 32), d), h(place, d), spread=3.0),
        "over": lambda d: sdf.over(jnp.full((3, 4), 0.5, d), jnp.ones((3, 3), d)),
    }
    for name, call in calls.items():
        half, ref = call(dt), call(jnp.float32)
        assert half.dtype == dt, name
        np.testing.assert_array_equal(
            np.asarray(half, np.float32), np.asarray(ref.astype(dt), np.float32), err_msg=name
        )


def test_pipeline_decal_pass_equals_the_decal_composited_over_the_albedo():
    """The pipeline's decal pass against sdf.decal on the whole frame composited with sdf.over,
    for a small decal (under a fifth of the pixels) with an outline, a glow and a drop shadow,
    on a surface magnified on one side and minified ~8x on the other, on one primitive of two."""
    from jaxfx import pipeline as pl
    from jaxfx.camera import look_at

    h, w = 24, 40
    i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    uv = np.stack([j / w * (0.2 + j / 5.0), i / h * (0.2 + j / 5.0)], -1).astype(np.float32)
    prim = np.where(i < 20, 0, 1).astype(np.int32)
    mask = np.zeros((48, 64), bool)
    mask[12:36, 16:48] = True
    tex = sdf.encode(mask, (12, 16), spread=6.0)
    style = sdf.SDFStyle(color=(0.9, 0.1, 0.1, 1.0), outline_outer=1.0, glow_width=1.5,
                         glow_color=(1.0, 0.8, 0.2, 1.0), shadow_offset=(0.05, 0.05), shadow_softness=1.0,
                         shadow_color=(0.0, 0.0, 0.0, 0.8))  # fmt: skip
    transform = sdf.decal_transform((0.5, 0.4), (0.5, 0.3), rotation=0.3)
    layer = pl.DecalLayer(prim=0, texture=tex, transform=transform, style=style, spread=6.0)
    frame = pl.Frame(np.full((h, w), 2.0, np.float32), albedo=np.full((h, w, 3), 0.8, np.float32), uv=uv,
                     prim_id=prim, camera=look_at((0, -3, 1), (0, 0, 0), width=w, height=h))  # fmt: skip
    config = pl.PipelineConfig(estimator=None, texture=False, decals=True, outputs=("albedo",))
    got = jax.jit(lambda f: pl.render_frame(f, config, materials=pl.Materials(decals=(layer,))))(frame)["albedo"]
    rgba = jax.jit(lambda uv: sdf.decal(tex, uv, transform, jnp.asarray(prim == 0), params=style, spread=6.0))(uv)
    ref = sdf.over(rgba, jnp.full((h, w, 3), 0.8, jnp.float32))
    visible = np.asarray(rgba[..., 3]) > 1e-3
    assert 0 < visible.mean() < 0.2  # a small decal
    np.testing.assert_allclose(np.asarray(got), np.asarray(ref), atol=1e-6)


def test_glow_of_width_zero_is_no_glow_when_traced():
    # style_layers leaves a concrete width-0 glow out; traced, the glow's smoothstep of span 0
    # had been a step at the edge, drawn under the fill's ramp (0.16 in a decal, 0.44 in render)
    tex = sdf.encode_shapes(sdf.glyph("disc"), (16, 16), spread=4.0, bits=None)
    uv, a = T.uv_grid(32, 32), sdf.decal_transform((0.5, 0.5), (0.8, 0.8))

    def f(g):
        return sdf.decal(tex, uv, a, params=sdf.SDFStyle(glow_width=g, glow_color=(1, 0, 0, 1)), spread=4.0)

    np.testing.assert_allclose(jax.jit(f)(0.0), f(0.0), atol=1e-6)
    np.testing.assert_allclose(jax.jit(f)(0.0), sdf.decal(tex, uv, a, spread=4.0), atol=1e-6)


def test_decal_transform_of_tiny_sizes():
    # 1e-38 passed the float64 check and flushed to 0 in float32 (a NaN map); below sqrt(tiny)
    # the derivative of 1 / size overflowed (NaN Jacobian at 1e-19)
    with pytest.raises(ValueError, match=r"decal_transform: size must be >= 1.08e-19 in float32"):
        sdf.decal_transform((0.5, 0.5), (1e-38, 1e-38))
    jac = jax.jacobian(lambda s: sdf.decal_transform((0.5, 0.5), s))(jnp.asarray([2e-19, 2e-19]))
    assert np.all(np.isfinite(np.asarray(jac)))
    jac = jax.jacobian(lambda s: sdf.decal_transform((0.5, 0.5), s))(jnp.asarray([1e-30, 1e-30]))
    assert np.all(np.isfinite(np.asarray(jac)))  # traced: clipped at sqrt(tiny)
