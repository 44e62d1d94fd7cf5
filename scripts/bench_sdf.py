"""Benchmark section: SDF decals (jaxfx.effects.sdf).

Rows:

* ``edt 1024^2 <mask>``: the exact EDT (``distance_transform``) against
  ``scipy.ndimage.distance_transform_edt`` and OpenCV ``distanceTransform(DIST_L2,
  DIST_MASK_PRECISE)`` (the reference; all three exact). Masks: the built-in glyph 'A'
  at 1024^2 (its inside: short distances; its outside: long ones) and a random mask
  with 10% background. Target: faster than scipy, within 3x of OpenCV.
* ``edt scaling <mask>``: the same at 256^2 .. 4096^2 (quick: up to 1024^2) for the
  glyph outside: the work is O(H W), so ms per Mpixel should stay flat.
* ``signed+encode 1024^2 -> 64^2``: ``encode`` (two EDTs in one lock-step pass, texel-centre
  sampling, 8-bit) against scipy's two EDTs plus the same sampling in numpy.
* ``decal 1080p``: one 64^2 SDF decal (AA from the quad derivatives, outline) on a
  tilted plane filling a 1920x1080 G-buffer uv, against ``cv2.remap`` (bilinear) of the
  texture at the same decal uv plus the alpha test in numpy (the GPU-equivalent fetch).

Alone: ``LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4 python scripts/bench_sdf.py [--quick]``
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchlib import Case  # noqa: E402

from jaxfx.effects import sdf  # noqa: E402

try:
    import cv2
except ImportError:  # peers that are not installed are skipped
    cv2 = None
try:
    import scipy.ndimage as ndi
except ImportError:
    ndi = None


@functools.cache
def glyph_mask(n: int) -> np.ndarray:
    return np.asarray(sdf.rasterize(sdf.glyph("A"), (n, n)))


def masks(n: int) -> dict[str, np.ndarray]:
    a = glyph_mask(n)
    return {
        "glyph inside": a,
        "glyph outside": ~a,
        "random 10% bg": np.random.default_rng(0).random((n, n)) >= 0.1,
    }


def edt_cases(group: str, m: np.ndarray) -> list[Case]:
    n = m.size / 1e6
    edt = jax.jit(sdf.distance_transform)
    x = jnp.asarray(m)
    rows = [Case(group, "jaxfx distance_transform", lambda: edt(x), work=n, unit="Mpix")]
    if ndi is not None:
        rows.append(
            Case(group, "scipy distance_transform_edt", lambda: ndi.distance_transform_edt(m), work=n, unit="Mpix")
        )
    if cv2 is not None:
        u8 = m.astype(np.uint8)
        rows.append(
            Case(
                group,
                "cv2 DIST_MASK_PRECISE",
                lambda: cv2.distanceTransform(u8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE),
                reference=True,
                work=n,
                unit="Mpix",
            )
        )
    return rows


def encode_cases(quick: bool) -> list[Case]:
    hi, lo, spread = (512, 32, 4.0) if quick else (1024, 64, 4.0)
    m = glyph_mask(hi)
    group = f"signed+encode {hi}^2 -> {lo}^2"
    enc = jax.jit(lambda x: sdf.encode(x, (lo, lo), spread=spread))
    x = jnp.asarray(m)
    rows = [Case(group, "jaxfx encode", lambda: enc(x), work=m.size / 1e6, unit="Mpix")]
    if ndi is not None:
        r = hi // lo

        def scipy_encode():
            s = lo / hi
            sd = np.where(m, ndi.distance_transform_edt(m) - 0.5, 0.5 - ndi.distance_transform_edt(~m)) * s
            c = sd.reshape(lo, r, hi // r, r)[:, r // 2 - 1 : r // 2 + 1, :, r // 2 - 1 : r // 2 + 1].mean(axis=(1, 3))
            return np.round(np.clip(0.5 + c / (2 * spread), 0, 1) * 255) / 255

        rows.append(Case(group, "scipy 2x EDT + numpy", scipy_encode, reference=True, work=m.size / 1e6, unit="Mpix"))
    return rows


def plane_uv(w: int, h: int) -> np.ndarray:
    """Surface uv of a receding plane (perspective: u, v rational in the pixel)."""
    x = (np.arange(w) + 0.5) / w * 2 - 1
    y = (np.arange(h) + 0.5) / h * 2 - 1
    xx, yy = np.meshgrid(x, y)
    depth = 1.6 + yy  # nearer at the bottom of the screen
    u = 0.5 + 0.6 * xx / depth
    v = 0.3 + 0.9 / depth
    return np.stack([u, v], -1).astype(np.float32)


def decal_cases(quick: bool) -> list[Case]:
    w, h = (960, 540) if quick else (1920, 1080)
    group = f"decal {w}x{h}"
    tex = sdf.encode(jnp.asarray(glyph_mask(1024)), (64, 64), spread=4.0)
    suv = jnp.asarray(plane_uv(w, h))
    place = sdf.decal_transform((0.5, 0.75), (0.5, 0.35))
    style = sdf.SDFStyle(outline_outer=0.75, outline_color=(0.1, 0.1, 0.1, 1.0), color=(1.0, 0.9, 0.2, 1.0))
    f = jax.jit(lambda t, u: sdf.decal(t, u, place, params=style, spread=4.0))
    plain = jax.jit(lambda t, u: sdf.decal(t, u, place, spread=4.0))
    rows = [
        Case(group, "jaxfx decal (AA, outline)", lambda: f(tex, suv), work=w * h / 1e6, unit="Mpix"),
        Case(group, "jaxfx decal (AA)", lambda: plain(tex, suv), work=w * h / 1e6, unit="Mpix"),
    ]
    if cv2 is not None:
        a = np.asarray(place)
        duv = np.asarray(suv) @ a[:, :2].T + a[:, 2]
        mx = (duv[..., 0] * 64 - 0.5).astype(np.float32)
        my = (duv[..., 1] * 64 - 0.5).astype(np.float32)
        t8 = np.asarray(tex, np.float32)

        def remap():
            v = cv2.remap(t8, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            return (v >= 0.5).astype(np.float32)

        rows.append(Case(group, "cv2.remap bilinear + test", remap, reference=True, work=w * h / 1e6, unit="Mpix"))
    return rows


def cases(quick: bool) -> list[Case]:
    n = 512 if quick else 1024
    rows = []
    for name, m in masks(n).items():
        rows += edt_cases(f"edt {n}^2 {name}", m)
    for size in (256, 512, 1024) if quick else (256, 512, 1024, 2048, 4096):
        if size == n:
            continue
        m = ~glyph_mask(size)
        rows += edt_cases(f"edt scaling {size}^2 glyph outside", m)
    rows += encode_cases(quick)
    rows += decal_cases(quick)
    return rows


if __name__ == "__main__":
    # this section alone, timed and printed by the shared driver
    from bench import main

    raise SystemExit(main(["--only", "sdf", *sys.argv[1:]]))
