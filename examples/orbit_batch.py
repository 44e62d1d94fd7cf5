"""A camera orbit evaluated as one batch: ``jaxfx.pipeline.render_batch`` runs the frame
pipeline over the frames (one compiled program, chunk by chunk, so memory stays bounded);
frames per second printed for single-frame chunks and for vmapped chunks of 4.

    python examples/orbit_batch.py                   # 16 frames of 96 x 96
    JAXFX_EXAMPLE_SIZE=24 JAXFX_EXAMPLE_FRAMES=4 python examples/orbit_batch.py
"""

import dataclasses
import math
import os
import time

import jax
import numpy as np

from jaxfx import pipeline
from jaxfx.camera import look_at
from jaxfx.scene import gbuffer, load_scene

size = int(os.environ.get("JAXFX_EXAMPLE_SIZE", "96"))
n = int(os.environ.get("JAXFX_EXAMPLE_FRAMES", "16"))
scene = load_scene("sphere_on_plane")

# the G-buffers of the orbit (the tracer compiles once: every camera has the same size)
trace = jax.jit(gbuffer)
frames = []
for k in range(n):
    a = 2 * math.pi * k / n
    cam = look_at((3.0 * math.cos(a), 3.0 * math.sin(a), 1.6), (0.0, 0.0, 0.4), width=size, height=size)
    frames.append(pipeline.frame_from_gbuffer(trace(dataclasses.replace(scene, camera=cam)), cam))
orbit = pipeline.stack_frames(frames)  # every array (N, ...), the cameras too

config = pipeline.PipelineConfig(estimator="gtao", outputs=("color", "ao"))
params = pipeline.default_params(config, radius=0.5)
for chunk in (1, min(4, n)):  # the single-frame program per frame; vmapped chunks of 4
    out = jax.block_until_ready(pipeline.render_batch(orbit, config, params, chunk_size=chunk))  # compiles
    t0 = time.perf_counter()
    out = jax.block_until_ready(pipeline.render_batch(orbit, config, params, chunk_size=chunk))
    dt = time.perf_counter() - t0
    print(f"{n} frames of {size}x{size} in {dt:.3f} s: {n / dt:.1f} frames/s (chunks of {chunk})")
print("color", out["color"].shape, "mean AO per frame", np.round(np.asarray(out["ao"]).mean(axis=(1, 2)), 3))
