"""Benchmark section: jaxfx.texture against cv2.remap / cv2.resize and map_coordinates, and
the pipeline's texture and decal passes.

``before (8f58cef)`` rows run the same call with jaxfx as of commit 8f58cef (before the texture
rewrite of 2026-12-23; :func:`benchlib.baseline` exports that tree with ``git archive`` and imports it as the
package ``jaxfx_8f58cef``), interleaved with today's rows, so "N x faster than before" is
measured in one run. They are skipped outside a git checkout.

``pipeline frame <W>x<H>``: the ``textured`` scene's frame with the passes added one at a time
(composite only, + texture, + decals, + gtao, + bilateral denoise = the full frame, colour out;
successive differences are each pass's share), now and before, and the full frame at batch 16
(quick: 4) through ``render_batch`` called from Python (its host loop).
``pipeline texture/decal passes <W>x<H>``: the ``textured`` scene's albedo through the texture
pass (3 layers: linear/repeat, bspline/repeat, nearest/clamp, 256^2 pyramids) and through its
2 SDF decals, at 960x540 (quick: 480x270), now and before.

Every row declares the least bytes one call moves, so ``scripts/bench.py`` prints its
memory-bandwidth bound beside it (random-uv sampling is gather-bound: the bound is the floor
it would reach if every texel fetch hit cache).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from benchlib import PASS_STEPS, Case, frame_jit, full_and_pruned, textured_frame
from benchlib import baseline as _baseline
from jax.scipy.ndimage import map_coordinates

from jaxfx import texture

BASELINE = "8f58cef"


def baseline():
    """jaxfx as of :data:`BASELINE` (:func:`benchlib.baseline`), or None outside a git checkout."""
    return _baseline(BASELINE)


def pipeline_pass_cases(quick: bool) -> list[Case]:
    """The texture and decal passes of the pipeline, now and before (:data:`BASELINE`)."""
    import jaxfx

    w, h = (480, 270) if quick else (960, 540)
    out: list[Case] = []
    pkgs = [("", jaxfx)]
    old = baseline()
    if old is not None:
        pkgs.append((f" before ({BASELINE})", old))
    for label, pkg in pkgs:
        pl, scene, frame, materials = textured_frame(pkg, w, h)
        full, _ = full_and_pruned(pl, scene)
        for step, change in PASS_STEPS:
            cfg = full.replace(**change)
            f = frame_jit(lambda fr, c=cfg, m=materials, pl=pl: pl.render_frame(fr, c, None, m)["color"])
            out.append(
                Case(f"pipeline frame {w}x{h}", f"{step}{label}", lambda f=f, fr=frame: f(fr), work=1, unit="frames")
            )
        if not label:
            n = 4 if quick else 16
            batch = pl.stack_frames([frame] * n)
            fb = lambda fr, c=full, m=materials, pl=pl: pl.render_batch(fr, c, None, m)["color"]  # noqa: E731
            out.append(
                Case(
                    f"pipeline frame {w}x{h}",
                    f"full, batch {n} (per call = {n} frames)",
                    lambda f=fb, b=batch: f(b),
                    work=n,
                    unit="frames",
                )  # fmt: skip
            )
        albedo_only = pl.config_from_scene(scene, outputs=("albedo",), estimator=None)
        for tag, change in (("texture", dict(decals=False)), ("decals", dict(texture=False))):
            cfg = albedo_only.replace(**change)
            f = frame_jit(lambda fr, c=cfg, m=materials, pl=pl: pl.render_frame(fr, c, None, m)["albedo"])
            out.append(
                Case(
                    f"pipeline {tag} pass {w}x{h}", f"jaxfx{label}", lambda f=f, fr=frame: f(fr), work=1, unit="frames"
                )
            )
    return out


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
        old = baseline()
        if old is not None:
            fo = jax.jit(lambda t, c, o=old: o.texture.sample(t, c, filter="linear", wrap="clamp"))
            out.append(
                Case(
                    group,
                    f"jaxfx.sample before ({BASELINE})",
                    lambda f=fo, t=tex: f(t, uv),
                    work=h * w / 1e6,
                    unit="Mpix",
                )
            )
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
        old = baseline()
        if old is not None:  # one axis after the other (grey: both axes' phases interleaved at once since)
            ro = jax.jit(lambda t, o=old: o.texture.resize(t, (h, w), filter="linear"))
            out.append(
                Case(
                    group2,
                    f"jaxfx.resize before ({BASELINE})",
                    lambda t=small, r=ro: r(t),
                    work=h * w / 1e6,
                    unit="Mpix",
                )
            )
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
    return out + pipeline_pass_cases(quick)
