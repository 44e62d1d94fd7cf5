"""Quick start: a built-in scene's G-buffer, SSAO, the bilateral denoiser, ground truth, the
same frame through the pipeline, and a batch of frames through jax.vmap.

    python examples/quickstart.py
    JAXFX_EXAMPLE_SIZE=32 python examples/quickstart.py   # smaller frames
"""

import dataclasses
import os

import jax
import jax.numpy as jnp

from jaxfx import metrics, pipeline, texture, xla
from jaxfx.camera import with_resolution
from jaxfx.effects import bilateral, blur, ssao
from jaxfx.scene import ambient_occlusion, gbuffer, load_scene

scene = load_scene("sphere_on_plane")  # a built-in name or a JSON file (docs/design.md#scene-format)
if "JAXFX_EXAMPLE_SIZE" in os.environ:
    size = int(os.environ["JAXFX_EXAMPLE_SIZE"])
    scene = dataclasses.replace(scene, camera=with_resolution(scene.camera, size, size))
gb = gbuffer(scene)  # GBuffer: depth (+inf = sky), view-space normals, uv, prim_id, ...
params = ssao.GTAOParams(radius=0.5, final_power=1.0)  # final power 1: the ground-truth quantity
fast = xla.COMPUTE_OPTIONS  # chosen for this CPU: 512-bit vectors where it has AVX-512 (jaxfx.xla)
raw = jax.jit(lambda g, p: ssao.ssao(g, scene.camera, p), compiler_options=fast)(gb, params)  # (H, W)
ao = bilateral.cross_bilateral(raw, gb.depth, gb.normal, radius=4)  # depth/normal-aware X then Y
reach = 0.5 * 1.457  # gtao's effective radius (radius x radius_multiplier)
truth, stderr = ambient_occlusion(jax.random.key(0), scene, gb, samples=64, max_distance=reach)
print(
    f"gtao RMSE against ray-traced AO: raw {float(metrics.rmse(raw, truth, mask=gb.mask)):.3f}, "
    f"denoised {float(metrics.rmse(ao, truth, mask=gb.mask)):.3f}, "
    f"ground-truth stderr {float(jnp.mean(jnp.where(gb.mask, stderr, 0.0))):.3f}"
)

# the same passes composed by jaxfx.pipeline: one pure, jit-able, differentiable frame
config = pipeline.PipelineConfig(estimator="gtao", outputs=("color", "ao"))
frame = pipeline.frame_from_gbuffer(gb, scene.camera)
render = jax.jit(pipeline.render_frame, static_argnums=1, compiler_options=fast)
out = render(frame, config, pipeline.default_params(config, radius=0.5))
print("pipeline:", {k: v.shape for k, v in out.items()})

soft = blur.gaussian(jnp.ones((64, 64, 3)), 2.7)  # scipy's "reflect" border by default
checker = (jnp.indices((8, 8)).sum(0) % 2).astype(jnp.float32)
up = texture.sample(checker, texture.uv_grid(32, 32), filter="catmull_rom", wrap="repeat")

# a batch of frames is a GBuffer with a leading axis on every array
batch = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), gb)
frames = jax.jit(jax.vmap(lambda g: ssao.ssao(g, scene.camera, params)), compiler_options=fast)(batch)
print("batch of AO frames:", frames.shape, frames.dtype)
