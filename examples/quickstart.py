"""Quick start: a built-in scene's G-buffer, SSAO, the bilateral denoiser, ground truth, and
a batch of frames through jax.vmap.

    python examples/quickstart.py
"""

import jax
import jax.numpy as jnp

from jaxfx import metrics, texture, xla
from jaxfx.effects import bilateral, blur, ssao
from jaxfx.scene import ambient_occlusion, gbuffer, load_scene

scene = load_scene("sphere_on_plane")  # a built-in name or a JSON file (docs/design.md#scene-format)
gb = gbuffer(scene)  # GBuffer: depth (+inf = sky), view-space normals, uv, prim_id, ...
params = ssao.GTAOParams(radius=0.5, final_power=1.0)  # final power 1: the ground-truth quantity
fast = xla.COMPUTE_OPTIONS  # 512-bit vectors: faster SSAO on CPU (jaxfx.xla)
raw = jax.jit(lambda g, p: ssao.ssao(g, scene.camera, p), compiler_options=fast)(gb, params)  # (H, W)
ao = bilateral.cross_bilateral(raw, gb.depth, gb.normal, radius=4)  # depth/normal-aware X then Y
reach = 0.5 * 1.457  # gtao's effective radius (radius x radius_multiplier)
truth, stderr = ambient_occlusion(scene, jax.random.key(0), gb, samples=64, max_distance=reach)
print(
    f"gtao RMSE against ray-traced AO: raw {float(metrics.rmse(raw, truth, mask=gb.mask)):.3f}, "
    f"denoised {float(metrics.rmse(ao, truth, mask=gb.mask)):.3f}, "
    f"ground-truth stderr {float(jnp.mean(jnp.where(gb.mask, stderr, 0.0))):.3f}"
)

soft = blur.gaussian(jnp.ones((64, 64, 3)), 2.7)  # scipy's "reflect" border by default
checker = (jnp.indices((8, 8)).sum(0) % 2).astype(jnp.float32)
up = texture.sample(checker, texture.uv_grid(32, 32), filter="catmull_rom", wrap="repeat")

# a batch of frames is a GBuffer with a leading axis on every array
batch = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), gb)
frames = jax.jit(jax.vmap(lambda g: ssao.ssao(g, scene.camera, params)), compiler_options=fast)(batch)
print("batch of AO frames:", frames.shape, frames.dtype)
