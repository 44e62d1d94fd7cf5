"""The frame pipeline (jaxfx.pipeline): equal to the effects called by hand, gradients that
reach the SSAO and denoiser params, only the requested passes in the program, bad input named.

One small ray-traced frame (the built-in ``corner`` scene at 24 x 24) is shared by every test;
each configuration is compiled once (module-scoped fixtures).
"""

import dataclasses
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.ndimage

from jaxfx import pipeline as pl
from jaxfx.camera import with_resolution
from jaxfx.effects import bilateral, ssao
from jaxfx.gbuffer import GBuffer
from jaxfx.scene import gbuffer, load_scene

H = W = 24
RADIUS = 0.6  # world units; the corner scene is about 2 units across
ALL = ("color", "ao", "ao_raw", "albedo")
CRYTEK = (("samples", 8),)

render = jax.jit(pl.render_frame, static_argnums=1)


@pytest.fixture(scope="module")
def frame():
    scene = load_scene("corner")
    scene = dataclasses.replace(scene, camera=with_resolution(scene.camera, W, H))
    return pl.frame_from_gbuffer(gbuffer(scene), scene.camera)


@pytest.fixture(scope="module")
def bilateral_run(frame):
    config = pl.PipelineConfig(estimator="crytek", ssao_options=CRYTEK, outputs=ALL)
    params = pl.default_params(config, radius=RADIUS)
    return config, params, render(frame, config, params)


def _composite_numpy(albedo, ao, normal, mask, params):
    """albedo (ambient AO + direct max(0, n.l)), sky colour off the mask (the module docstring's formula)."""
    light = np.asarray(params.light_dir, np.float64)
    light = light / np.linalg.norm(light)
    lam = np.clip(np.asarray(normal, np.float64) @ light, 0.0, 1.0)
    shade = float(params.ambient) * np.asarray(ao, np.float64) + float(params.direct) * lam
    lit = np.asarray(albedo, np.float64) * shade[..., None]
    return np.where(np.asarray(mask)[..., None], lit, np.asarray(params.sky, np.float64))


def test_equals_effects_called_by_hand(frame, bilateral_run):
    config, params, out = bilateral_run
    assert set(out) == set(ALL)
    gb = GBuffer(frame.depth, frame.normal, frame.mask)
    raw = jax.jit(lambda g, p: ssao.ssao(g, frame.camera, p, estimator="crytek", samples=8))(gb, params.ssao)
    ao = jax.jit(lambda a, p: bilateral.cross_bilateral(a, frame.depth, frame.normal, p, radius=4))(
        raw, params.bilateral
    )
    np.testing.assert_allclose(out["ao_raw"], raw, atol=1e-6)
    np.testing.assert_allclose(out["ao"], ao, atol=1e-6)
    assert float(jnp.min(out["ao_raw"])) < 0.9  # the corner occludes: the test sees real AO
    albedo = np.asarray(frame.albedo)
    np.testing.assert_allclose(out["albedo"], albedo, atol=1e-6)
    ref = _composite_numpy(albedo, ao, frame.normal, frame.mask, params)
    np.testing.assert_allclose(out["color"], ref, atol=2e-6)
    assert out["color"].shape == (H, W, 3) and out["ao"].dtype == frame.depth.dtype


@pytest.mark.parametrize("denoise", ["gaussian", "kernel", "bilateral_2d"])
def test_other_denoisers_equal_their_effects(frame, bilateral_run, denoise):
    # raw SSAO of the shared run feeds a denoise-only program (estimator output through ao_raw)
    _, _, ref_out = bilateral_run
    raw = np.asarray(ref_out["ao_raw"], np.float64)
    mask = np.asarray(frame.mask)
    config = pl.PipelineConfig(
        estimator="crytek", ssao_options=CRYTEK, denoise=denoise, denoise_radius=3, outputs=("ao",)
    )
    params = pl.default_params(config, radius=RADIUS)
    params = dataclasses.replace(params, ao_kernel=jnp.asarray([1.0, 0.6, 0.3, 0.1]), ao_sigma=jnp.asarray(1.3))
    got = np.asarray(render(frame, config, params)["ao"])
    if denoise == "gaussian":
        # scipy: correlate with the sampled Gaussian of sigma 1.3 truncated at 3 taps, mirror border
        ref = scipy.ndimage.gaussian_filter(raw, 1.3, truncate=3 / 1.3, mode="reflect")
    elif denoise == "kernel":
        k = np.asarray([0.1, 0.3, 0.6, 1.0, 0.6, 0.3, 0.1])  # the half weights mirrored
        k /= k.sum()
        ref = scipy.ndimage.correlate1d(scipy.ndimage.correlate1d(raw, k, axis=1), k, axis=0)
    else:
        ref = np.asarray(
            bilateral.cross_bilateral(
                jnp.asarray(raw, jnp.float32), frame.depth, frame.normal, params.bilateral, radius=3, separable=False
            )
        )
    if denoise != "bilateral_2d":
        ref = np.where(mask, ref, 1.0)
    np.testing.assert_allclose(got, ref, atol=2e-5)


def test_traced_softness(frame, bilateral_run):
    # config.smooth_ssao: the SSAO pass is ssao(..., softness=params.ssao_softness) called by hand,
    # one program for every softness; the default config never reads the field (hard, bit for bit)
    config, params, out = bilateral_run
    assert float(params.ssao_softness) == 0.0
    other = dataclasses.replace(params, ssao_softness=jnp.asarray(0.3, jnp.float32))
    np.testing.assert_array_equal(render(frame, config, other)["ao_raw"], out["ao_raw"])
    smooth = pl.PipelineConfig(estimator="crytek", ssao_options=CRYTEK, outputs=("ao_raw",), smooth_ssao=True)

    def total(t):
        img = pl.render_frame(frame, smooth, dataclasses.replace(params, ssao_softness=t))["ao_raw"]
        return jnp.sum(img), img

    run = jax.jit(jax.value_and_grad(total, has_aux=True))

    gb = GBuffer(frame.depth, frame.normal, frame.mask)
    by_hand = jax.jit(lambda t: ssao.ssao(gb, frame.camera, params.ssao, estimator="crytek", samples=8, softness=t))
    hard = np.asarray(out["ao_raw"])
    for t in (0.05, 0.0):
        (_, got), g = run(jnp.asarray(t, jnp.float32))
        np.testing.assert_allclose(got, by_hand(jnp.asarray(t, jnp.float32)), atol=1e-6)
        assert np.isfinite(float(g))
        if t == 0.0:
            np.testing.assert_allclose(got, hard, atol=1e-6)  # softness 0: the hard values
        else:
            assert float(np.max(np.abs(got - hard))) > 1e-3 and float(g) != 0.0  # smooth comparisons
    with pytest.raises(ValueError, match="smooth_ssao takes the softness from params.ssao_softness"):
        pl.PipelineConfig(ssao_options=(("softness", 0.1),), smooth_ssao=True)
    with pytest.raises(ValueError, match="smooth_ssao must be a bool"):
        pl.PipelineConfig(smooth_ssao=1)
    with pytest.raises(ValueError, match="render_frame: config.smooth_ssao needs params.ssao_softness"):
        pl.render_frame(frame, smooth, dataclasses.replace(params, ssao_softness=None))


def test_gradients_reach_ssao_and_denoiser_params(frame, bilateral_run):
    config, params, _ = bilateral_run
    target = jnp.full((H, W), 0.7)

    @jax.jit
    def loss(p):
        out = pl.render_frame(frame, config, p)
        return jnp.mean((out["ao"] - target) ** 2) + jnp.mean(out["color"])

    g = jax.grad(loss)(params)
    leaves = jax.tree_util.tree_leaves(g)
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in leaves)
    assert float(jnp.abs(g.ssao.radius)) > 0
    assert float(jnp.abs(g.bilateral.depth_sigma)) + float(jnp.abs(g.bilateral.sigma_space)) > 0
    assert float(jnp.abs(g.ambient)) > 0 and float(jnp.abs(g.direct)) > 0


def _scopes(text):
    """The jaxfx/<pass> scopes named in a lowered program's locations (``loc("jit(f)/jaxfx/ssao/mul")``;
    file locations such as ``loc("/.../jaxfx/texture/sampling.py":12:3)`` do not count: only a
    name location, which is followed by its child location)."""
    return {"jaxfx/" + m for m in re.findall(r'loc\("[^"]*?jaxfx/(\w+)/[^"]*"\(', text)}


def _lowered(frame, config, params=None, materials=None):
    params = pl.default_params(config) if params is None else params
    return _scopes(render.lower(frame, config, params, materials).as_text(debug_info=True))


@pytest.mark.parametrize(
    "config, present, absent",
    [
        (
            pl.PipelineConfig(estimator="crytek", ssao_options=CRYTEK, outputs=("ao_raw",)),
            ["jaxfx/ssao"],
            ["jaxfx/denoise", "jaxfx/composite", "jaxfx/post"],
        ),
        (
            pl.PipelineConfig(estimator=None, outputs=("color",), post_blur=True),
            ["jaxfx/composite", "jaxfx/post"],
            ["jaxfx/ssao", "jaxfx/denoise"],
        ),
        (
            pl.PipelineConfig(estimator="crytek", ssao_options=CRYTEK, denoise="none", outputs=("color",)),
            ["jaxfx/ssao", "jaxfx/composite"],
            ["jaxfx/denoise", "jaxfx/post"],
        ),
        (
            pl.PipelineConfig(estimator="crytek", ssao_options=CRYTEK, outputs=("albedo",)),
            [],
            ["jaxfx/ssao", "jaxfx/denoise", "jaxfx/composite"],
        ),
    ],
)
def test_only_requested_passes_are_in_the_program(frame, config, present, absent):
    text = _lowered(frame, config)
    for scope in present:
        assert scope in text, scope
    for scope in absent:
        assert scope not in text, scope


def test_bad_config_and_inputs_are_named():
    with pytest.raises(ValueError, match="PipelineConfig: estimator"):
        pl.PipelineConfig(estimator="ray")
    with pytest.raises(ValueError, match="PipelineConfig: denoise"):
        pl.PipelineConfig(denoise="median")
    with pytest.raises(ValueError, match="PipelineConfig: outputs"):
        pl.PipelineConfig(outputs=("colour",))
    with pytest.raises(ValueError, match="PipelineConfig: denoise_radius"):
        pl.PipelineConfig(denoise_radius=0)
    with pytest.raises(ValueError, match="ssao_options"):
        pl.PipelineConfig(ssao_options=(("samples", [1, 2]),))
    # a Mapping of options is sorted into hashable pairs
    c = pl.PipelineConfig(ssao_options={"steps": 2, "slices": 1})
    assert c.ssao_options == (("slices", 1), ("steps", 2)) and hash(c) == hash(c.replace())
    cam = with_resolution(load_scene("corner").camera, 6, 6)
    with pytest.raises(ValueError, match=r"Frame: depth must have shape \(H, W\) = \(6, 6\)"):
        pl.Frame(np.ones((6, 8), np.float32), camera=cam)
    with pytest.raises(TypeError, match="Frame: camera"):
        pl.Frame(np.ones((6, 6), np.float32), camera=None)
    f = pl.Frame(np.ones((6, 6), np.float32), camera=cam)
    assert f.mask.dtype == jnp.bool_ and f.normal.shape == (6, 6, 3)
    with pytest.raises(ValueError, match="texture pass.*frame.uv and frame.prim_id"):
        pl.render_frame(f, pl.PipelineConfig(texture=True, outputs=("albedo",)))
    with pytest.raises(ValueError, match="params.ssao must be a GTAOParams"):
        pl.render_frame(f, pl.PipelineConfig(), pl.default_params(pl.PipelineConfig(estimator="sao")))
    with pytest.raises(TypeError, match="render_frame: frame"):
        pl.render_frame({"depth": 1}, pl.PipelineConfig())
    # params the passes would turn into NaN or a silently wrong colour
    kc = pl.PipelineConfig(
        estimator="crytek", ssao_options=CRYTEK, denoise="kernel", denoise_radius=2, outputs=("color",)
    )
    kp = pl.default_params(kc)
    for k in ([0.0, 0.0, 0.0], [1.0, -0.25, -0.25]):  # kernels summing to 0: normalised, all NaN
        with pytest.raises(ValueError, match="ao_kernel's symmetric kernel must sum to > 0"):
            pl.render_frame(f, kc, eqx.tree_at(lambda q: q.ao_kernel, kp, jnp.asarray(k)))
    traced = jax.jit(lambda k: pl.render_frame(f, kc, eqx.tree_at(lambda q: q.ao_kernel, kp, k))["color"])
    with pytest.raises(jax.errors.JaxRuntimeError, match="ao_kernel's symmetric kernel must sum to > 0"):
        jax.block_until_ready(traced(jnp.zeros(3)))
    with pytest.raises(ValueError, match=r"params.light_dir must be \(3,\), got shape \(2,\)"):
        pl.render_frame(f, kc, eqx.tree_at(lambda q: q.light_dir, kp, jnp.asarray([0.0, 1.0])))


def test_default_params_are_constants_while_tracing():
    # built inside a jit, the defaults stay numpy constants, so integer exponents specialise
    # (the SSAO falloffs, the bilateral's normal power); jnp.asarray would stage tracers
    kinds = []

    def trace():
        p = pl.default_params(pl.PipelineConfig(estimator="sao"))
        kinds.extend((type(x).__name__, str(x.dtype)) for x in jax.tree_util.tree_leaves(p))
        return 0

    jax.jit(trace)()
    assert kinds and set(kinds) == {("ndarray", "float32")}


# ---------------------------------------------------------------------------- batches


def test_batch_equals_a_loop_chunked_and_over_params():
    stacked, _ = small_batch()
    config = pl.PipelineConfig(estimator="crytek", ssao_options=(("samples", 4),), denoise_radius=2, outputs=("ao",))
    frames = [jax.tree_util.tree_map(lambda x, i=i: x[i], stacked) for i in range(6)]
    params = pl.default_params(config)
    loop = np.stack([np.asarray(render(f, config, params)["ao"]) for f in frames])
    for loop_kind in ("host", "device"):  # vmapped chunks of 4 (the last one padded) from Python / lax.map
        out = pl.render_batch(stacked, config, params, chunk_size=4, loop=loop_kind)
        assert out["ao"].shape == (6, 8, 8)
        np.testing.assert_allclose(out["ao"], loop, atol=1e-6)
    # params=None: the defaults are built inside the program, as constants (the bilateral's
    # integer normal power by multiplications), with the values of the explicit defaults
    out = pl.render_batch(stacked, config, None, chunk_size=4)
    np.testing.assert_allclose(out["ao"], loop, atol=1e-6)
    # inside a jit the host loop is the device loop in the same chunks (one traced frame
    # program in a scan, not one per chunk unrolled), and gives the same frames
    jitted = jax.jit(lambda fr: pl.render_batch(fr, config, params, chunk_size=4))
    np.testing.assert_allclose(jitted(stacked)["ao"], loop, atol=1e-6)
    assert " scan[" in str(jax.make_jaxpr(jitted)(stacked))
    # three parameter sets on one frame
    radii = jnp.asarray([0.3, 0.6, 0.9])
    sets = jax.tree_util.tree_map(lambda x: jnp.stack([jnp.asarray(x)] * 3), params)
    sets = dataclasses.replace(sets, ssao=dataclasses.replace(sets.ssao, radius=radii))
    out = pl.render_batch(frames[0], config, sets, batch_params=True, batch_frames=False)  # host loop, chunks of 1
    for i, r in enumerate(radii):
        p = dataclasses.replace(params, ssao=dataclasses.replace(params.ssao, radius=r))
        np.testing.assert_allclose(out["ao"][i], render(frames[0], config, p)["ao"], atol=1e-6)
    assert float(jnp.std(out["ao"][:, 4, 4])) > 0  # the radius matters at the centre pixel
    with pytest.raises(ValueError, match="stack_frames: frames\\[1\\] has size"):
        small = pl.Frame(np.ones((6, 6), np.float32), camera=with_resolution(frames[0].camera, 6, 6))
        pl.stack_frames([frames[0], small])
    with pytest.raises(ValueError, match="render_batch: frames.depth must be \\(N, H, W\\)"):
        pl.render_batch(frames[0], config, params)


SMALL_BATCH = """
import numpy as np
from jaxfx import pipeline as pl
from jaxfx.camera import look_at


def small_batch():
    # six 8 x 8 frames (a step in a tilted floor) under an orbiting camera, and a config that
    # compiles fast (shading only), for the sharded and multi-process runs
    frames = []
    for a in np.linspace(0.0, 1.0, 6):
        cam = look_at((3 * np.cos(a), 3 * np.sin(a), 2.0), (0, 0, 0), width=8, height=8)
        step = 0.4 * (np.abs(np.arange(8) - 3.5) < 1.5)[None, :]
        depth = 3.0 + 0.15 * np.arange(8)[:, None] + step
        frames.append(pl.Frame(depth.astype(np.float32), camera=cam))
    return pl.stack_frames(frames), pl.PipelineConfig(estimator=None, outputs=("color",))
"""

WORKER = (
    r"""
import sys
import jax

mode, out_path = sys.argv[1], sys.argv[2]
if mode == "distributed":
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    pid, port = int(sys.argv[3]), sys.argv[4]
    jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}", num_processes=2, process_id=pid)
from jax.experimental import multihost_utils
"""
    + SMALL_BATCH
    + r"""
frames, config = small_batch()
mesh = jax.sharding.Mesh(np.array(jax.devices()), ("batch",))
assert len(jax.devices()) == 2, jax.devices()
out = pl.render_batch(frames, config, mesh=mesh, chunk_size=2)["color"]
ao = multihost_utils.process_allgather(out, tiled=True) if mode == "distributed" else np.asarray(out)
if jax.process_index() == 0:
    np.savez(out_path, ao=ao, shards=len(out.addressable_shards), devices=len(jax.devices()))
"""
)


def small_batch():
    """The subprocesses' batch (SMALL_BATCH), built here for the single-process reference."""
    scope = {}
    exec(SMALL_BATCH, scope)
    return scope["small_batch"]()


@pytest.fixture(scope="module")
def small_reference():
    frames, config = small_batch()
    return np.asarray(pl.render_batch(frames, config)["color"])


def _run_worker(tmp_path, args, env_extra=None, wait=True):
    import os
    import subprocess
    import sys

    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    env = {**os.environ, **(env_extra or {})}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, str(script), *args]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc


def test_sharded_batch_equals_unsharded(tmp_path, small_reference):
    out = tmp_path / "sharded.npz"
    proc = _run_worker(tmp_path, ["sharded", str(out)], {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"})
    log, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, log
    got = np.load(out)
    assert int(got["devices"]) == 2 and int(got["shards"]) == 2  # the result lives on both devices
    np.testing.assert_allclose(got["ao"], small_reference, atol=1e-6)


def test_two_processes_under_jax_distributed_equal_one(tmp_path, small_reference):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = str(s.getsockname()[1])
    out = tmp_path / "distributed.npz"
    procs = [_run_worker(tmp_path, ["distributed", str(out), str(i), port]) for i in range(2)]
    logs = [p.communicate(timeout=300)[0] for p in procs]
    if any("gloo" in log.lower() and "not" in log.lower() and p.returncode for p, log in zip(procs, logs, strict=True)):
        pytest.skip(f"gloo CPU collectives unavailable: {logs[0][-300:]}")
    for p, log in zip(procs, logs, strict=True):
        assert p.returncode == 0, log
    got = np.load(out)
    assert int(got["devices"]) == 2 and int(got["shards"]) == 1  # each process held one shard
    np.testing.assert_allclose(got["ao"], small_reference, atol=1e-6)


# ---------------------------------------------------------------------------- texture and decal passes


@pytest.fixture(scope="module")
def surface():
    """A 16 x 16 frame of two primitives (left half 0, right half 1) with uv growing faster
    down the rows (minified there) and hand-built materials: a random texture on primitive 0,
    a text decal on primitive 1."""
    from jaxfx import texture as tx
    from jaxfx.camera import look_at
    from jaxfx.effects import sdf
    from jaxfx.text import text_mask

    cam = look_at((0, -3, 1), (0, 0, 0), width=16, height=16)
    i, j = np.meshgrid(np.arange(16), np.arange(16), indexing="ij")
    uv = np.stack([j / 16.0 * (1 + i / 4.0), i / 16.0 + 0.02 * j], axis=-1).astype(np.float32)
    prim = (j >= 8).astype(np.int32)
    depth = np.full((16, 16), 2.0, np.float32)
    frame = pl.Frame(depth, albedo=np.full((16, 16, 3), 0.8, np.float32), uv=uv, prim_id=prim, camera=cam)
    img = np.random.default_rng(0).uniform(0.2, 1.0, (8, 8, 3)).astype(np.float32)
    layer = pl.TextureLayer(prim=0, pyramid=tx.mip_pyramid(jnp.asarray(img)), scale=jnp.asarray([1.0, 0.5]))
    tex = sdf.encode(text_mask("Hi", height=48, aspect=2.0), (16, 32), spread=4.0)
    style = sdf.SDFStyle(color=(0.9, 0.1, 0.1, 1.0), outline_outer=1.0, glow_color=(0, 0, 0, 0))
    transform = sdf.decal_transform((1.0, 0.4), (1.2, 0.6))
    decal = pl.DecalLayer(prim=1, texture=tex, transform=transform, style=style, spread=4.0)
    return frame, pl.Materials(textures=(layer,), decals=(decal,))


def test_texture_and_decal_passes_equal_direct_calls(surface):
    from jaxfx import texture as tx
    from jaxfx.effects import sdf

    frame, materials = surface
    config = pl.PipelineConfig(estimator=None, texture=True, decals=True, outputs=("albedo",))
    got = np.asarray(render(frame, config, pl.default_params(config), materials)["albedo"])
    layer, decal = materials.textures[0], materials.decals[0]
    uv = frame.uv * jnp.asarray([[[1.0, 0.5]]])
    ddx, ddy = tx.uv_derivatives_quad(uv)
    lod = tx.lod_from_derivatives(ddx, ddy, (8, 8))
    assert float(jnp.max(lod)) > 0.5 and float(jnp.min(lod)) < 0  # both minified and magnified pixels
    mip = tx.sample_mip(layer.pyramid, uv, lod, filter="trilinear", wrap="repeat")
    mag = tx.sample(layer.pyramid[0], uv, filter="linear", wrap="repeat")
    texel = np.where(np.asarray(lod)[..., None] > 0, mip, mag)
    albedo = np.where(np.asarray(frame.prim_id == 0)[..., None], 0.8 * texel, 0.8)
    rgba = sdf.decal(decal.texture, frame.uv, decal.transform, frame.prim_id == 1, params=decal.style, spread=4.0)
    ref = np.asarray(sdf.over(rgba, jnp.asarray(albedo, jnp.float32)))
    assert float(np.max(np.asarray(rgba)[..., 3])) > 0.5  # the decal is visible in this frame
    np.testing.assert_allclose(got, ref, atol=1e-5)


def test_passes_a_scene_does_not_need_are_left_out(surface):
    frame, materials = surface
    plain = pl.config_from_scene(load_scene("sphere_on_plane"), outputs=("color",), estimator=None)
    rich = pl.config_from_scene(load_scene("textured"), outputs=("color",), estimator=None)
    assert (plain.texture, plain.decals, rich.texture, rich.decals) == (False, False, True, True)
    text = _lowered(frame, rich, materials=materials)
    assert "jaxfx/texture" in text and "jaxfx/sdf" in text
    for config, absent in (
        (plain, ("jaxfx/texture", "jaxfx/sdf")),
        (rich.replace(decals=False), ("jaxfx/sdf",)),
        (rich.replace(texture=False), ("jaxfx/texture",)),
        (rich.replace(outputs=("ao",)), ("jaxfx/texture", "jaxfx/sdf", "jaxfx/composite")),
    ):
        text = _lowered(frame, config, materials=materials)
        for scope in absent:
            assert scope not in text, (config, scope)
    with pytest.raises(ValueError, match="sdf pass .config.decals. needs materials"):
        pl.render_frame(frame, rich.replace(texture=False))


def test_decal_layers_and_spread_are_decided_when_the_layer_is_built(surface):
    """A DecalLayer fixes its style's optional layers and checks its spread at construction, so
    materials passed traced (an argument of a jit, as render_batch passes them) compile the same
    program as materials closed over: no glow or shadow lookups of alpha 0, no run-time check."""
    from jaxfx.effects import sdf

    frame, materials = surface
    decal = materials.decals[0]
    assert decal.layers == () and decal.spread_checked  # an outline, no glow, no shadow
    config = pl.PipelineConfig(estimator=None, texture=False, decals=True, outputs=("albedo",))

    def jaxpr(mats, closed=False):
        if closed:
            return str(jax.make_jaxpr(lambda f: pl.render_frame(f, config, None, mats))(frame))
        return str(jax.make_jaxpr(lambda f, m: pl.render_frame(f, config, None, m))(frame, mats))

    traced = jaxpr(materials)
    assert traced.count("gather[") == jaxpr(materials, closed=True).count("gather[") > 0
    assert "callback" not in traced
    # both layers named: compiled in (more lookups), drawing nothing at alpha 0
    both = pl.Materials(
        decals=(pl.DecalLayer(decal.prim, decal.texture, decal.transform, decal.style, 4.0, ("shadow", "glow")),)
    )
    assert both.decals[0].layers == ("glow", "shadow")
    assert jaxpr(both).count("gather[") > traced.count("gather[")
    params = pl.default_params(config)
    np.testing.assert_allclose(
        np.asarray(render(frame, config, params, both)["albedo"]),
        np.asarray(render(frame, config, params, materials)["albedo"]),
        atol=1e-6,
    )
    assert jax.tree_util.tree_map(lambda x: x, materials).decals[0].layers == ()  # kept through unflattening
    with pytest.raises(
        ValueError, match="DecalLayer: the style's effects reach 5 texels from the edge, beyond the spread 4"
    ):
        pl.DecalLayer(decal.prim, decal.texture, decal.transform, sdf.SDFStyle(outline_outer=5.0), 4.0)
    with pytest.raises(ValueError, match="DecalLayer: layers must be a tuple of names"):
        pl.DecalLayer(decal.prim, decal.texture, decal.transform, decal.style, layers="glow")
    with pytest.raises(TypeError, match="DecalLayer: style must be an SDFStyle"):
        pl.DecalLayer(decal.prim, decal.texture, decal.transform, {})

    # a style traced when the layer is built: checked when rendered
    def wide(w):
        layer = pl.DecalLayer(decal.prim, decal.texture, decal.transform, sdf.SDFStyle(outline_outer=w), 4.0)
        assert not layer.spread_checked
        return pl.render_frame(frame, config, None, pl.Materials(decals=(layer,)))["albedo"]

    jax.block_until_ready(jax.jit(wide)(jnp.float32(1.0)))
    with pytest.raises(Exception, match="beyond the encoded spread"):
        jax.block_until_ready(jax.jit(wide)(jnp.float32(5.0)))


def test_text_mask_from_a_real_font():
    from jaxfx.text import text_mask

    m = text_mask("jaxfx", height=40)
    assert m.dtype == np.bool_ and 0.05 < m.mean() < 0.6 and m.shape[1] > 1.5 * m.shape[0]
    wide = text_mask("jaxfx", height=40, aspect=4.0)
    assert abs(wide.shape[1] / wide.shape[0] - 4.0) < 0.1 and wide.sum() == m.sum()  # same ink, more margin
    assert not np.array_equal(text_mask("AO", height=40), text_mask("OA", height=40))
    assert text_mask("Zürich ?!", height=24).any()  # any printable text
    with pytest.raises(ValueError, match="text_mask: text must hold printable"):
        text_mask("   ")
    with pytest.raises(ValueError, match="load_font: font .* cannot be read"):
        text_mask("x", font=__file__)
