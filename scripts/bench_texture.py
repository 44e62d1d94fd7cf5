"""Benchmark section: jaxfx.texture against cv2.remap / cv2.resize and map_coordinates.

Every row declares the least bytes one call moves, so ``scripts/bench.py`` prints its
memory-bandwidth bound beside it (random-uv sampling is gather-bound: the bound is the floor
it would reach if every texel fetch hit cache).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from benchlib import Case
from jax.scipy.ndimage import map_coordinates

from jaxfx import texture


def cases(quick: bool) -> list[Case]:
    h, w = (540, 960) if quick else (1080, 1920)
    rng = np.random.default_rng(0)
    out: list[Case] = []
    try:
        import cv2
    except ImportError:  # peer not installed: its rows are skipped
        cv2 = None
    uv_np = rng.random((h, w, 2), dtype=np.float32)
    uv = jnp.asarray(uv_np)
    map_x = uv_np[..., 0] * w - 0.5
    map_y = uv_np[..., 1] * h - 0.5
    for chans in (1, 3):
        shape = (h, w) if chans == 1 else (h, w, chans)
        tex_np = rng.random(shape, dtype=np.float32)
        tex = jnp.asarray(tex_np)
        group = f"sample linear random uv {h}p {'grey' if chans == 1 else 'RGB'}"
        f = jax.jit(lambda t, c: texture.sample(t, c, filter="linear", wrap="clamp"))
        out.append(Case(group, "jaxfx.sample", lambda f=f, t=tex: f(t, uv), work=h * w / 1e6, unit="Mpix"))
        if cv2 is not None:
            out.append(
                Case(
                    group,
                    "cv2.remap",
                    lambda t=tex_np: cv2.remap(t, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
                    reference=True,
                    work=h * w / 1e6,
                    unit="Mpix",
                )
            )
        if chans == 1:
            mc = jax.jit(
                lambda t, c: map_coordinates(t, [c[..., 1] * h - 0.5, c[..., 0] * w - 0.5], order=1, mode="nearest")
            )
            out.append(Case(group, "jax map_coordinates", lambda t=tex, m=mc: m(t, uv), work=h * w / 1e6, unit="Mpix"))
        # regular 2x upsampling grid
        small_np = rng.random((h // 2, w // 2) + shape[2:], dtype=np.float32)
        small = jnp.asarray(small_np)
        group2 = f"resize 2x up to {h}p {'grey' if chans == 1 else 'RGB'}"
        r = jax.jit(lambda t: texture.resize(t, (h, w), filter="linear"))
        out.append(Case(group2, "jaxfx.resize", lambda t=small, r=r: r(t), work=h * w / 1e6, unit="Mpix"))
        if cv2 is not None:
            out.append(
                Case(
                    group2,
                    "cv2.resize",
                    lambda t=small_np: cv2.resize(t, (w, h), interpolation=cv2.INTER_LINEAR),
                    reference=True,
                    work=h * w / 1e6,
                    unit="Mpix",
                )
            )
        ir = jax.jit(lambda t, s=shape: jax.image.resize(t, (h, w) + s[2:], "linear", antialias=False))
        out.append(Case(group2, "jax.image.resize", lambda t=small, ir=ir: ir(t), work=h * w / 1e6, unit="Mpix"))
        # the least traffic of one call (docs/performance.md#bounds): sampling reads the uv
        # (2 floats/px), the texture once and writes the output; resizing reads the small image
        # and writes the large one
        for case in out:
            if case.bytes is None and case.group == group:
                case.bytes = 4.0 * h * w * (2 + 2 * chans)
            elif case.bytes is None and case.group == group2:
                case.bytes = 4.0 * h * w * chans * 1.25
    return out
