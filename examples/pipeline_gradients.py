"""Gradient steps through the whole frame pipeline in your own JAX program.

The frame (a ray-traced G-buffer here, your own arrays just as well) goes through
``jaxfx.pipeline.render_frame``: SSAO -> bilateral denoise -> composite. The loss compares the
denoised AO with ray-traced ground truth; ``jax.grad`` of it reaches the SSAO and denoiser
parameters in ``PipelineParams``, and a few plain gradient steps lower it.

    python examples/pipeline_gradients.py            # 64 x 64
    JAXFX_EXAMPLE_SIZE=24 python examples/pipeline_gradients.py
"""

import dataclasses
import os

import jax
import jax.numpy as jnp

from jaxfx import pipeline
from jaxfx.camera import with_resolution
from jaxfx.scene import ambient_occlusion, gbuffer, load_scene

size = int(os.environ.get("JAXFX_EXAMPLE_SIZE", "64"))
steps = int(os.environ.get("JAXFX_EXAMPLE_STEPS", "5"))
scene = load_scene("sphere_on_plane")
scene = dataclasses.replace(scene, camera=with_resolution(scene.camera, size, size))
gb = gbuffer(scene)
frame = pipeline.frame_from_gbuffer(gb, scene.camera)

# hbao with a soft horizon test: smooth in its parameters, cheap to differentiate
config = pipeline.PipelineConfig(
    estimator="hbao", ssao_options=(("directions", 4), ("steps", 4), ("softness", 0.05)), outputs=("ao",)
)
reach = 1.0  # world units: ground truth counts occluders within this distance
# too small: the gradient pulls it up (below about 0.5 every pixel reads AO 1 here and the
# loss is flat in the radius, so a start there would not move)
params = pipeline.default_params(config, radius=1.0)
truth, _ = ambient_occlusion(jax.random.key(0), scene, gb, samples=64, max_distance=reach)
mask = gb.mask


@jax.jit
def loss_and_grad(p):
    def loss(p):
        ao = pipeline.render_frame(frame, config, p)["ao"]
        return jnp.sum(jnp.where(mask, (ao - truth) ** 2, 0.0)) / jnp.maximum(jnp.sum(mask), 1)

    return jax.value_and_grad(loss)(p)


lr = 20.0
for step in range(steps):
    value, g = loss_and_grad(params)
    print(
        f"step {step}: loss {float(value):.5f}  radius {float(params.ssao.radius):.4f} "
        f"(d/dr {float(g.ssao.radius):+.4f})  depth_sigma {float(params.bilateral.depth_sigma):.4f} "
        f"(d/ds {float(g.bilateral.depth_sigma):+.4f})"
    )
    # one step on the SSAO radius, strength and the denoiser's depth sigma (kept positive)
    params = dataclasses.replace(
        params,
        ssao=dataclasses.replace(
            params.ssao,
            radius=jnp.maximum(params.ssao.radius - lr * g.ssao.radius, 0.05),
            strength=jnp.maximum(params.ssao.strength - lr * g.ssao.strength, 0.1),
        ),
        bilateral=dataclasses.replace(
            params.bilateral,
            depth_sigma=jnp.maximum(params.bilateral.depth_sigma - 0.01 * g.bilateral.depth_sigma, 1e-3),
        ),
    )
print(f"final loss {float(loss_and_grad(params)[0]):.5f}")
