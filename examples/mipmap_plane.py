"""Texture filtering on a receding ground plane: nearest, bilinear, GL_LINEAR_MIPMAP_NEAREST
and trilinear, with the level of detail taken exactly from jax.jvp of the pixel -> uv mapping.

    python examples/mipmap_plane.py [--out docs/images/mipmap_plane.png]

Nearest and bilinear alias into moire far away; mipmapping removes it, and trilinear also
removes the seams where LINEAR_MIPMAP_NEAREST pops from one level to the next.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import camera as C
from jaxfx import io, texture


def checker(n: int = 256, squares: int = 16) -> jax.Array:
    """An RGB checkerboard texture (n, n, 3) with ``squares`` squares per side."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    on = ((i * squares // n) + (j * squares // n)) % 2
    colours = np.array([[0.92, 0.9, 0.85], [0.15, 0.2, 0.35]], np.float32)
    return jnp.asarray(colours[on])


def plane_uv(cam: C.Camera, tiles: float):
    """The map from screen pixel coordinates (x, y) to uv on the floor z = 0 (world units /
    tiles), built from the camera convention of docs/design.md#scene-format for continuous pixel positions."""

    def uv_fn(xy):
        x_ndc = 2.0 * xy[..., 0] / cam.width - 1.0
        y_ndc = 1.0 - 2.0 * xy[..., 1] / cam.height
        t = cam.tan_half_fov
        d = (
            cam.forward[None, None]
            + (x_ndc * t * cam.aspect)[..., None] * cam.right[None, None]
            + (y_ndc * t)[..., None] * cam.up[None, None]
        )
        dz = jnp.where(d[..., 2] < -1e-3, d[..., 2], -1e-3)  # rays at/above the horizon: clipped
        s = -cam.eye[2] / dz
        hit = cam.eye[None, None] + s[..., None] * d
        return hit[..., :2] / tiles

    return uv_fn


def render(width: int = 480, height: int = 270) -> np.ndarray:
    """The four filters side by side, (2 height, 2 width, 3) in [0, 1]."""
    cam = C.look_at((0.0, -1.0, 0.8), (0.0, 8.0, 0.0), fov_y_deg=50.0, width=width, height=height)
    tex = checker(128, 8)
    pyr = texture.mip_pyramid(tex)
    uv_fn = plane_uv(cam, tiles=1.0)
    xy = C.uv_to_pixel(cam, texture.uv_grid(height, width))
    uv = uv_fn(xy)
    dx, dy = texture.uv_derivatives(uv_fn, xy)
    lod = texture.lod_from_derivatives(dx, dy, tex.shape)
    dn = C.ray_directions(cam)  # unit rays; the un-normalised ray of plane_uv is dn / (dn . f)
    sky = (dn[..., 2] / jnp.sum(dn * cam.forward[None, None], axis=-1) > -1e-3)[..., None]
    panels = [
        texture.sample(tex, uv, filter="nearest", wrap="repeat"),
        texture.sample(tex, uv, filter="linear", wrap="repeat"),
        texture.sample_mip(pyr, uv, lod, filter="linear_mipmap_nearest", wrap="repeat"),
        texture.sample_mip(pyr, uv, lod, filter="trilinear", wrap="repeat"),
    ]
    panels = [jnp.where(sky, jnp.asarray([0.55, 0.7, 0.9], jnp.float32)[None, None], p) for p in panels]
    top = jnp.concatenate(panels[:2], axis=1)
    bottom = jnp.concatenate(panels[2:], axis=1)
    return np.asarray(jnp.concatenate([top, bottom], axis=0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/images/mipmap_plane.png")
    ap.add_argument("--width", type=int, default=480, help="panel width in pixels (height 9/16 of it)")
    args = ap.parse_args()
    print("wrote", io.write_png(args.out, render(args.width, max(2, args.width * 9 // 16))))
    print("panels: nearest | bilinear / linear_mipmap_nearest | trilinear")


if __name__ == "__main__":
    main()
