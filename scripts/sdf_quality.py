"""Magnification quality of SDF alpha testing against alpha-tested coverage (docs/references.md#signed-distance-fields).

For every built-in glyph (jaxfx.effects.sdf.GLYPHS) the exact high-resolution mask
(default 1024^2, inside test at pixel centres) is reduced to a small texture (default
64^2, 8-bit) by each method, magnified back to 1024^2 with the bilinear sampler and
alpha-tested at 0.5, and compared with the mask:

  nearest coverage   box-filtered coverage texture, nearest filter, alpha test
  coverage           box-filtered coverage texture, bilinear, alpha test (the baseline)
  SDF mask           encode(): exact EDT of the mask, texel-centre sampling
  SDF mask float     the same without 8-bit quantisation
  SDF coverage       encode_coverage(): EDT seeded by an anti-aliased 4x4-supersampled image
  SDF vector         encode_shapes(): exact signed distance of the vector art
  MSDF vector        encode_shapes(channels=3): median of three channels

Metrics: IoU, mis-filled area fraction, edge displacement mean/p99/max and corner
deviation (max displacement within 1.5 texels of a polygon vertex), all in texels of
the small texture, and the RMS of anti-aliased alpha (a 1-pixel ramp at 16x) against a
4x4-supersampled coverage reference ("AA RMS"; for the coverage rows: the bilinear
coverage itself used as alpha).

Writes quality.md, quality.csv and compare_16x.png (nearest, bilinear coverage,
alpha-tested coverage and SDF with and without AA, outline, glow, shadow, MSDF at 16x)
into the output folder. Usage:

    python scripts/sdf_quality.py [out_dir] [--hi 1024] [--lo 64] [--spread 4]
"""

from __future__ import annotations

import argparse
import csv
import functools
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxfx import metrics
from jaxfx import texture as tx
from jaxfx.effects import sdf

METHODS = ("nearest coverage", "coverage", "SDF mask", "SDF mask float", "SDF coverage", "SDF vector", "MSDF vector")
SDF_ROWS = ("SDF mask", "SDF mask float", "SDF coverage", "SDF vector", "MSDF vector")


def _box(mask: jax.Array, lo: int) -> jax.Array:
    hi = mask.shape[0]
    r = hi // lo
    return jnp.mean(mask.astype(jnp.float32).reshape(lo, r, lo, r), axis=(1, 3))


def _q8(t: jax.Array) -> jax.Array:
    return jnp.round(t * 255) / 255


@functools.partial(jax.jit, static_argnames=("hi", "filt", "median"))
def _magnify(t: jax.Array, *, hi: int, filt: str, median: bool) -> jax.Array:
    v = tx.sample(t, tx.uv_grid(hi, hi), filter=filt, wrap="clamp")
    return sdf.median3(v) if median else v


@functools.partial(jax.jit, static_argnames=("hi", "median", "spread"))
def _aa_alpha(t: jax.Array, *, hi: int, median: bool, spread: float) -> jax.Array:
    """Alpha of a 1-pixel anti-aliasing ramp at magnification hi / lo."""
    lo = t.shape[0]
    return sdf.render(
        t, tx.uv_grid(hi, hi), spread=spread, pixels_per_texel=hi / lo, combine="median" if median else None
    )[..., 3]


@functools.partial(jax.jit, static_argnames=("scale",))
def _edge_metrics(pred: jax.Array, ref: jax.Array, corner_zone: jax.Array, *, scale: float):
    a, b = metrics.edge_displacement_map(pred, ref, scale=scale, max_distance=96)
    st = metrics.edge_displacement(pred, ref, scale=scale, max_distance=96)
    za = jnp.where(corner_zone, a, jnp.nan)
    zb = jnp.where(corner_zone, b, jnp.nan)
    corner = jnp.nanmax(jnp.concatenate([za.ravel(), zb.ravel(), jnp.zeros(1, jnp.float32)]))
    return metrics.iou(pred, ref), metrics.misfilled_fraction(pred, ref), st.mean, st.p99, st.max, corner


def _corner_zone(shape, hi: int, lo: int) -> jax.Array:
    """Hi-res pixels within 1.5 texels of a polygon vertex."""
    v = sdf.corners(shape)
    zone = np.zeros((hi, hi), bool)
    if len(v) == 0:
        return jnp.asarray(zone)
    c = (np.arange(hi) + 0.5) / hi
    xx, yy = np.meshgrid(c, c)
    radius = 1.5 / lo
    for x, y in v:
        zone |= (xx - x) ** 2 + (yy - y) ** 2 <= radius**2
    return jnp.asarray(zone)


def textures(shape, ref: jax.Array, cov_hi: jax.Array, lo: int, spread: float) -> dict[str, tuple[jax.Array, bool]]:
    """Each method's small texture and whether it is a median-of-three MSDF."""
    cov = _q8(_box(ref, lo))
    return {
        "nearest coverage": (cov, False),
        "coverage": (cov, False),
        "SDF mask": (sdf.encode(ref, (lo, lo), spread=spread), False),
        "SDF mask float": (sdf.encode(ref, (lo, lo), spread=spread, bits=None), False),
        "SDF coverage": (sdf.encode_coverage(cov_hi, (lo, lo), spread=spread), False),
        "SDF vector": (sdf.encode_shapes(shape, (lo, lo), spread=spread), False),
        "MSDF vector": (sdf.encode_shapes(shape, (lo, lo), spread=spread, channels=3), True),
    }


def evaluate(hi: int, lo: int, spread: float, log=print) -> list[dict]:
    rows = []
    scale = lo / hi
    for name in sdf.GLYPHS:
        t0 = time.perf_counter()
        shape = sdf.glyph(name)
        ref = sdf.rasterize(shape, (hi, hi))
        cov_hi = sdf.rasterize(shape, (hi, hi), supersample=4)
        zone = _corner_zone(shape, hi, lo)
        for method, (tex, median) in textures(shape, ref, cov_hi, lo, spread).items():
            filt = "nearest" if method == "nearest coverage" else "linear"
            pred = _magnify(tex, hi=hi, filt=filt, median=median) >= 0.5
            iou, mis, mean, p99, mx, corner = (float(v) for v in _edge_metrics(pred, ref, zone, scale=scale))
            if method in SDF_ROWS:
                alpha = _aa_alpha(tex, hi=hi, median=median, spread=spread)
            else:
                alpha = _magnify(tex, hi=hi, filt=filt, median=False)
            aa = float(metrics.rmse(alpha, cov_hi))
            rows.append(
                dict(
                    shape=name,
                    method=method,
                    iou=iou,
                    misfilled=mis,
                    edge_mean=mean,
                    edge_p99=p99,
                    edge_max=mx,
                    corner=corner,
                    aa_rms=aa,
                )
            )
        log(f"{name}: {time.perf_counter() - t0:.1f} s")
    return rows


def _fmt(r: dict) -> list[str]:
    return [
        r["shape"],
        r["method"],
        f"{r['iou']:.4f}",
        f"{r['misfilled']:.2e}",
        f"{r['edge_mean']:.3f}",
        f"{r['edge_p99']:.3f}",
        f"{r['edge_max']:.3f}",
        f"{r['corner']:.3f}",
        f"{r['aa_rms']:.4f}",
    ]


HEADER = ["shape", "method", "IoU", "mis-filled", "edge mean", "edge p99", "edge max", "corner max", "AA RMS"]


def verdict(rows: list[dict]) -> list[str]:
    """Shapes where an 8-bit SDF row fails to beat alpha-tested coverage (IoU and mis-filled)."""
    fails = []
    for name in sdf.GLYPHS:
        base = next(r for r in rows if r["shape"] == name and r["method"] == "coverage")
        for m in ("SDF mask", "SDF coverage", "SDF vector", "MSDF vector"):
            r = next(r for r in rows if r["shape"] == name and r["method"] == m)
            if not (r["iou"] > base["iou"] and r["misfilled"] < base["misfilled"]):
                fails.append(f"{name}: {m}")
    return fails


def write_tables(rows: list[dict], out: str, hi: int, lo: int, spread: float) -> None:
    with open(os.path.join(out, "quality.csv.tmp"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "shape",
                "method",
                "iou",
                "misfilled",
                "edge_mean_texels",
                "edge_p99_texels",
                "edge_max_texels",
                "corner_max_texels",
                "aa_rms",
            ]
        )
        for r in rows:
            w.writerow(
                [
                    r["shape"],
                    r["method"],
                    r["iou"],
                    r["misfilled"],
                    r["edge_mean"],
                    r["edge_p99"],
                    r["edge_max"],
                    r["corner"],
                    r["aa_rms"],
                ]
            )
    os.replace(os.path.join(out, "quality.csv.tmp"), os.path.join(out, "quality.csv"))
    lines = [
        f"# SDF magnification quality: {hi}^2 art -> {lo}^2 texture -> {hi}^2 (x{hi // lo}), "
        f"spread {spread:g} texels, 8-bit unless 'float'",
        "",
    ]
    lines.append("Mean over the shapes " + ", ".join(sdf.GLYPHS) + ":")
    lines.append("")
    lines.append("| method | IoU | mis-filled | edge mean | edge p99 | edge max | corner max | AA RMS |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for m in METHODS:
        sel = [r for r in rows if r["method"] == m]
        avg = {
            k: float(np.mean([r[k] for r in sel]))
            for k in ("iou", "misfilled", "edge_mean", "edge_p99", "edge_max", "corner", "aa_rms")
        }
        lines.append("| " + " | ".join(_fmt(dict(avg, shape="", method=m))[1:]) + " |")
    lines += ["", "Per shape (edge and corner columns in texels of the small texture):", ""]
    lines.append("| " + " | ".join(HEADER) + " |")
    lines.append("|" + "---|" * len(HEADER))
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r)) + " |")
    fails = verdict(rows)
    lines += [
        "",
        "SDF (8-bit mask, coverage, vector, MSDF) beats alpha-tested coverage "
        "(higher IoU and lower mis-filled area) on every shape: " + ("yes" if not fails else "NO: " + "; ".join(fails)),
    ]
    with open(os.path.join(out, "quality.md.tmp"), "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(os.path.join(out, "quality.md.tmp"), os.path.join(out, "quality.md"))


def comparison_png(out: str, lo: int, spread: float, name: str = "A", zoom: int = 16, window: int = 24) -> str:
    """Panels at ``zoom``x of a ``window``-texel crop around the apex of a glyph."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shape = sdf.glyph(name)
    hi = lo * 16
    ref = sdf.rasterize(shape, (hi, hi))
    cov = _q8(_box(ref, lo))
    tex = sdf.encode(ref, (lo, lo), spread=spread)
    msdf = sdf.encode_shapes(shape, (lo, lo), spread=spread, channels=3)
    px = window * zoom
    x0, y0 = 0.5 - 0.5 * window / lo, 0.12 - 2.0 / lo
    c = (jnp.arange(px, dtype=jnp.float32) + 0.5) / (px * lo / window)
    uv = jnp.stack(jnp.meshgrid(x0 + c, y0 + c), axis=-1)
    grey = jnp.full((px, px, 3), 0.45, jnp.float32)

    def show(rgba):
        return np.clip(np.asarray(sdf.over(rgba, grey)), 0, 1)

    def alpha_img(a):
        a = jnp.asarray(a, jnp.float32)
        return show(jnp.stack([a, a, a, a], axis=-1))

    kw = dict(spread=spread, pixels_per_texel=float(zoom))
    panels = [
        ("nearest coverage", alpha_img(tx.sample(cov, uv, filter="nearest") >= 0.5)),
        ("bilinear coverage (alpha)", alpha_img(tx.sample(cov, uv, filter="linear"))),
        ("alpha-tested coverage", alpha_img(tx.sample(cov, uv, filter="linear") >= 0.5)),
        ("SDF, alpha test", show(sdf.render(tex, uv, spread=spread))),
        ("SDF, 1-pixel AA", show(sdf.render(tex, uv, **kw))),
        (
            "SDF outline",
            show(sdf.render(tex, uv, params=sdf.SDFStyle(outline_outer=1.0, outline_color=(0.9, 0.1, 0.1, 1.0)), **kw)),
        ),
        (
            "SDF glow",
            show(sdf.render(tex, uv, params=sdf.SDFStyle(glow_width=2.5, glow_color=(1.0, 0.85, 0.1, 1.0)), **kw)),
        ),
        (
            "SDF drop shadow",
            show(
                sdf.render(
                    tex,
                    uv,
                    params=sdf.SDFStyle(shadow_color=(0, 0, 0, 0.7), shadow_offset=(0.02, 0.02), shadow_softness=2.0),
                    **kw,
                )
            ),
        ),
        ("MSDF, 1-pixel AA", show(sdf.render(msdf, uv, **kw))),
    ]
    fig, axes = plt.subplots(3, 3, figsize=(12, 12.6))
    for ax, (title, img) in zip(axes.ravel(), panels, strict=False):
        ax.imshow(img, interpolation="nearest")
        ax.set_title(title, fontsize=11)
        ax.set_axis_off()
    fig.suptitle(f"'{name}': {lo}^2 texture magnified {zoom}x ({window}x{window} texel crop)", fontsize=13)
    fig.tight_layout()
    path = os.path.join(out, "compare_16x.png")
    fig.savefig(path + ".tmp.png", dpi=80)
    plt.close(fig)
    os.replace(path + ".tmp.png", path)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", nargs="?", default="out/sdf_quality", help="output folder (default out/sdf_quality/)")
    ap.add_argument("--hi", type=int, default=1024, help="art resolution (default 1024)")
    ap.add_argument("--lo", type=int, default=64, help="texture resolution (default 64)")
    ap.add_argument("--spread", type=float, default=4.0, help="SDF spread in texels (default 4)")
    args = ap.parse_args(argv)
    if args.hi % args.lo:
        ap.error("--hi must be a multiple of --lo")
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    rows = evaluate(args.hi, args.lo, args.spread)
    write_tables(rows, args.out, args.hi, args.lo, args.spread)
    png = comparison_png(args.out, args.lo, args.spread)
    fails = verdict(rows)
    with open(os.path.join(args.out, "quality.md")) as f:
        print(f.read())
    print(f"wrote {args.out}/quality.md, quality.csv, {os.path.basename(png)} in {time.perf_counter() - t0:.0f} s")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
