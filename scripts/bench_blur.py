"""Benchmark section: jaxfx.effects.blur and .bilateral against cv2, scipy and dm_pix.

Groups (1080p float32 unless --quick): the 9-tap sigma 2.7 Gaussian (grey and RGB, HWC
input), sigma 8 (65 taps, and the reduced-resolution path), batches of 16 frames (per call
= 16 frames; cv2 loops over them), and the depth-guided separable bilateral of radius 4
against ``cv2.bilateralFilter(d=9)`` (which is guided by intensity, not depth: the same tap
count, a different weight). Borders: jaxfx ``mirror`` = OpenCV's default BORDER_REFLECT_101.

Alone: ``LD_PRELOAD=$(ls /usr/lib/*/libtcmalloc_minimal.so.4) python scripts/bench_blur.py [--quick]``.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from benchlib import Case

from jaxfx.effects import bilateral, blur


def _peers():
    mods = {}
    for name in ("cv2", "scipy.ndimage", "dm_pix"):
        try:
            mods[name] = __import__(name, fromlist=["_"])
        except ImportError:  # a peer that is not installed: its rows are skipped
            mods[name] = None
    return mods["cv2"], mods["scipy.ndimage"], mods["dm_pix"]


def _blur_cases(h: int, w: int, quick: bool, rng) -> list[Case]:
    cv2, ndi, pix = _peers()
    out: list[Case] = []
    mpix = h * w / 1e6
    for chans in (1, 3):
        shape = (h, w) if chans == 1 else (h, w, chans)
        tag = "grey" if chans == 1 else "RGB"
        x_np = rng.random(shape, dtype=np.float32)
        x = jnp.asarray(x_np)
        for sigma, radius in ((2.7, 4), (8.0, None)):
            r = blur.default_radius(sigma) if radius is None else radius
            group = f"gaussian sigma {sigma:g} ({2 * r + 1} taps) {h}p {tag}"
            g = jax.jit(functools.partial(blur.gaussian, sigma=sigma, radius=radius, border="mirror"))
            out.append(Case(group, "jaxfx.gaussian", lambda g=g, x=x: g(x), work=mpix, unit="Mpix"))
            if radius is not None:
                k = blur.gaussian_kernel(sigma, radius=r)
                lin = jax.jit(lambda a, k=k: blur.separable_linear(a, k, border="mirror"))
                out.append(Case(group, "jaxfx.separable_linear", lambda f=lin, x=x: f(x), work=mpix, unit="Mpix"))
            else:
                red = jax.jit(functools.partial(blur.gaussian_downsampled, sigma=sigma, border="mirror"))
                out.append(
                    Case(
                        group,
                        "jaxfx.gaussian_downsampled",
                        lambda f=red, x=x: f(x),
                        work=mpix,
                        unit="Mpix",
                        note="approximate (factor 2)",
                    )
                )
            if cv2 is not None:
                out.append(
                    Case(
                        group,
                        "cv2.GaussianBlur",
                        lambda x=x_np, r=r, s=sigma: cv2.GaussianBlur(x, (2 * r + 1, 2 * r + 1), s),
                        reference=True,
                        work=mpix,
                        unit="Mpix",
                    )
                )
            if ndi is not None and not (quick and sigma > 3):
                axes = (0, 1)
                out.append(
                    Case(
                        group,
                        "scipy gaussian_filter",
                        lambda x=x_np, r=r, s=sigma, a=axes: ndi.gaussian_filter(
                            x, s, truncate=r / s, mode="mirror", axes=a
                        ),
                        work=mpix,
                        unit="Mpix",
                    )
                )
            if pix is not None and sigma < 3:
                img = x if chans == 3 else x[..., None]
                dp = jax.jit(lambda a, s=sigma, r=r: pix.gaussian_blur(a, s, 2 * r + 1))
                out.append(
                    Case(
                        group,
                        "dm_pix.gaussian_blur",
                        lambda f=dp, a=img: f(a),
                        work=mpix,
                        unit="Mpix",
                        note="zero padding",
                    )
                )
        # a batch of frames, per call = 16 frames
        n = 4 if quick else 16
        xb_np = rng.random((n,) + shape, dtype=np.float32)
        xb = jnp.asarray(xb_np)
        group = f"gaussian sigma 2.7 (9 taps) {h}p {tag} batch {n}"
        gb = jax.jit(jax.vmap(functools.partial(blur.gaussian, sigma=2.7, radius=4, border="mirror")))
        out.append(Case(group, f"jaxfx.gaussian vmap {n}", lambda f=gb, a=xb: f(a), work=n * mpix, unit="Mpix"))
        if cv2 is not None:
            out.append(
                Case(
                    group,
                    f"cv2.GaussianBlur x{n}",
                    lambda a=xb_np: [cv2.GaussianBlur(f, (9, 9), 2.7) for f in a],
                    reference=True,
                    work=n * mpix,
                    unit="Mpix",
                )
            )
    return out


def _bilateral_cases(h: int, w: int, quick: bool, rng) -> list[Case]:
    cv2, _, _ = _peers()
    out: list[Case] = []
    mpix = h * w / 1e6
    ao_np = rng.random((h, w), dtype=np.float32)
    yy, xx = np.mgrid[:h, :w]
    depth_np = (2.0 + 0.001 * xx + 0.3 * (yy > h // 2)).astype(np.float32)
    depth_np[: h // 8] = np.inf  # a band of sky
    nrm = rng.normal(size=(h, w, 3)).astype(np.float32)
    nrm[..., 2] = np.abs(nrm[..., 2]) + 2
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    ao, depth, normals = jnp.asarray(ao_np), jnp.asarray(depth_np), jnp.asarray(nrm)
    group = f"bilateral radius 4 {h}p grey"
    f = jax.jit(functools.partial(bilateral.cross_bilateral, radius=4))
    out.append(Case(group, "jaxfx.cross_bilateral depth", lambda: f(ao, depth), work=mpix, unit="Mpix"))
    fn = jax.jit(functools.partial(bilateral.cross_bilateral, radius=4))
    out.append(Case(group, "jaxfx.cross_bilateral +normals", lambda: fn(ao, depth, normals), work=mpix, unit="Mpix"))
    fs = jax.jit(functools.partial(bilateral.cross_bilateral, radius=4, slope_compensation=True))
    out.append(Case(group, "jaxfx.cross_bilateral +slope", lambda: fs(ao, depth), work=mpix, unit="Mpix"))
    if not quick:
        f2 = jax.jit(functools.partial(bilateral.cross_bilateral, radius=4, separable=False))
        out.append(
            Case(group, "jaxfx.cross_bilateral 2D", lambda: f2(ao, depth), work=mpix, unit="Mpix", note="81 taps")
        )
    if cv2 is not None:
        out.append(
            Case(
                group,
                "cv2.bilateralFilter d=9",
                lambda: cv2.bilateralFilter(ao_np, 9, 0.1, 2.5),
                reference=True,
                work=mpix,
                unit="Mpix",
            )
        )
    # joint upsampling of a half-resolution AO, against cv2's plain bilinear resize
    group = f"upsample 2x to {h}p grey"
    lo, lo_d = ao[::2, ::2], depth[::2, ::2]
    up = jax.jit(bilateral.joint_upsample)
    out.append(Case(group, "jaxfx.joint_upsample", lambda: up(lo, lo_d, depth), work=mpix, unit="Mpix"))
    out.append(
        Case(group, "jaxfx.joint_upsample +normals", lambda: up(lo, lo_d, depth, normals), work=mpix, unit="Mpix")
    )
    if cv2 is not None:
        lo_np = np.asarray(lo)
        out.append(
            Case(
                group,
                "cv2.resize linear",
                lambda: cv2.resize(lo_np, (w, h), interpolation=cv2.INTER_LINEAR),
                reference=True,
                work=mpix,
                unit="Mpix",
                note="not depth-aware",
            )
        )
    # a batch of AO frames
    n = 4 if quick else 16
    aob = jnp.asarray(rng.random((n, h, w), dtype=np.float32))
    db = jnp.broadcast_to(depth, (n, h, w))
    group = f"bilateral radius 4 {h}p grey batch {n}"
    fb = jax.jit(jax.vmap(functools.partial(bilateral.cross_bilateral, radius=4)))
    out.append(Case(group, f"jaxfx.cross_bilateral vmap {n}", lambda: fb(aob, db), work=n * mpix, unit="Mpix"))
    if cv2 is not None:
        aob_np = np.asarray(aob)
        out.append(
            Case(
                group,
                f"cv2.bilateralFilter x{n}",
                lambda: [cv2.bilateralFilter(a, 9, 0.1, 2.5) for a in aob_np],
                reference=True,
                work=n * mpix,
                unit="Mpix",
            )
        )
    return out


def _least_bytes(case: Case, h: int, w: int) -> float:
    """The least memory traffic of one call (inputs read once, output written once, float32):
    the numerator of the row's memory-bandwidth bound (docs/performance.md#bounds)."""
    px = 4.0 * h * w
    g, name = case.group, case.name
    n = int(g.rsplit("batch ", 1)[1]) if "batch " in g else 1
    chans = 3 if "RGB" in g else 1
    if g.startswith("gaussian"):
        return 2 * chans * px * n  # image in, image out
    extra = 3 * px if "normals" in name else 0.0  # view-space normals, 3 floats per pixel
    if g.startswith("upsample"):
        if name.startswith("cv2"):
            return 0.25 * px + px  # low-resolution values in, values out
        return 2 * 0.25 * px + 2 * px + extra  # low values and depth, high depth in; values out
    if name.startswith("cv2"):
        return 2 * px * n  # intensity-guided: values in, values out
    return (3 * px + extra) * n  # values and depth in, values out


def cases(quick: bool) -> list[Case]:
    h, w = (540, 960) if quick else (1080, 1920)
    rng = np.random.default_rng(0)
    out = _blur_cases(h, w, quick, rng) + _bilateral_cases(h, w, quick, rng)
    for case in out:
        case.bytes = _least_bytes(case, h, w)
    return out


if __name__ == "__main__":
    # this section alone, timed and printed by the shared driver
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench import main

    raise SystemExit(main(["--only", "blur", *sys.argv[1:]]))
