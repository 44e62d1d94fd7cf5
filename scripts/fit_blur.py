"""Fit the AO denoisers on low-sample SSAO and ship them beside the estimator's fit.

The estimator runs with the shipped SSAO fit (``fitted:<estimator>``) at few samples (default
hemisphere, 4), and at the same tap count (radius r, 2r + 1 taps) are compared, on the fit
scenes and the held-out scenes (never fitted):

- none (the raw low-sample SSAO);
- the fixed Gaussian: the pipeline's ``"gaussian"`` denoiser at its default sigma r / 2;
- the default bilateral (``BilateralParams()``);
- the fitted kernel: a symmetric separable kernel, its half weights fitted
  (:func:`jaxfx.fit.fit_denoiser`, started from the fixed Gaussian);
- the fitted bilateral: ``sigma_space``, ``depth_sigma`` and ``normal_power`` fitted (started at
  the fixed Gaussian's sigma, then :func:`jaxfx.fit.fit_denoiser`'s scan of edge-stopping starts).

Every image is rendered by :func:`jaxfx.pipeline.render_frame`. Writes ``OUT/README.md`` (the
table), ``OUT/<estimator>_<denoiser>.json`` and, with ``--write``,
``jaxfx/data/fitted/<estimator>_kernel.json`` / ``_bilateral.json`` (loaded as
``fitted:hemisphere_kernel``) and the table into ``jaxfx/data/fitted/README.md`` between its
denoiser markers.

Usage (the shipped files)::

    PYTHONPATH=$PWD python scripts/fit_blur.py --write

Options: ``--size N`` (default 128), ``--gt-samples`` (256), ``--estimator`` (hemisphere),
``--samples`` (4), ``--radius`` (4), ``--scenes``, ``--holdout``, ``--max-steps`` (40).
Timings taken on a loaded machine are ratios only.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from jaxfx.effects import paramfile  # noqa: E402
from jaxfx.effects.bilateral import BilateralParams  # noqa: E402
from jaxfx.fit import RenderSpec, evaluate, fit_denoiser, gaussian_half_kernel, prepare_scenes  # noqa: E402
from jaxfx.fit.command import FIT_SCENES, HOLDOUT_SCENES  # noqa: E402
from jaxfx.report import load_note  # noqa: E402

FITTED = ROOT / "jaxfx" / "data" / "fitted"
BEGIN, END = "<!-- denoisers: scripts/fit_blur.py -->", "<!-- /denoisers -->"


def _rms(v):
    v = list(v)
    return math.sqrt(sum(x * x for x in v) / len(v)) if v else float("nan")


def _tap_row(radius, g_fit, k_fit, g_held, k_held, b_held, kernel) -> str:
    """A row of the tap-count table: Gaussian -> fitted kernel, and the default bilateral."""
    return (
        f"| {2 * radius + 1} | {g_fit:.5f} -> {k_fit:.5f} | {g_held:.5f} -> {k_held:.5f} | "
        f"{100 * (1 - k_held / g_held):+.1f}% | {b_held:.5f} | {100 * (1 - k_held / b_held):+.1f}% | "
        f"{[round(float(x), 3) for x in np.asarray(kernel)]} |"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--gt-samples", type=int, default=256)
    ap.add_argument("--estimator", default="hemisphere")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--radius", type=int, default=4)
    ap.add_argument("--scenes", nargs="+", default=list(FIT_SCENES))
    ap.add_argument("--holdout", nargs="+", default=list(HOLDOUT_SCENES))
    ap.add_argument("--max-steps", type=int, default=40)
    ap.add_argument("--out", default=str(ROOT / "out" / "fit_blur"))
    ap.add_argument("--cache", default=str(ROOT / "out" / "fit" / "cache"))
    ap.add_argument("--write", action="store_true", help="ship the fits in jaxfx/data/fitted/")
    ap.add_argument(
        "--other-radii",
        nargs="*",
        type=int,
        default=[2, 6],
        help="also fit the kernel at these radii against the fixed Gaussian of sigma r / 2 (not shipped)",
    )
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cmd = "PYTHONPATH=$PWD python scripts/fit_blur.py " + " ".join(argv if argv is not None else sys.argv[1:])
    t0, load0 = time.perf_counter(), os.getloadavg()
    kw = {"size": (a.size, a.size), "gt_samples": a.gt_samples, "cache": a.cache}
    fit_sc, held = prepare_scenes(a.scenes, **kw), prepare_scenes(a.holdout, **kw)
    print(f"scenes ready in {time.perf_counter() - t0:.1f} s", flush=True)
    e, r = a.estimator, a.radius
    p = paramfile.fitted_params(e)["ssao"]
    opts = {"samples": a.samples} if e in ("crytek", "hemisphere", "sao") else None
    o = tuple(sorted(opts.items())) if opts else None
    if o is None:
        from jaxfx.fit import DEFAULT_OPTIONS

        o = DEFAULT_OPTIONS[e]
    sigma = 0.5 * r  # the pipeline's default Gaussian (pipeline.default_params)
    rows: dict[str, tuple[float, float]] = {}

    def score(name, spec, params):
        f, h = evaluate(spec, params, fit_sc), evaluate(spec, params, held)
        rows[name] = (_rms(f.values()), _rms(h.values()))
        print(f"{name}: fit scenes {rows[name][0]:.5f}, held out {rows[name][1]:.5f}", flush=True)

    score("none", RenderSpec(e, o), {"ssao": p})
    if opts:  # the same estimator with 16x the samples and no denoiser: what is left without the noise
        many = tuple(sorted({**opts, "samples": 16 * a.samples}.items()))
        score(f"none, {16 * a.samples} samples (little noise left)", RenderSpec(e, many), {"ssao": p})
    score(f"fixed Gaussian (sigma {sigma:g})", RenderSpec(e, o, "gaussian", r), {"ssao": p, "ao_sigma": sigma})
    score("default bilateral", RenderSpec(e, o, "bilateral", r), {"ssao": p, "bilateral": BilateralParams()})
    # the bilateral family's edge of reach: no depth stopping, the normal test's exponent -> 0+
    # (any positive exponent still drops the neighbours that face away: the family never
    # becomes the plain Gaussian, which blends across creases such as an object on the floor)
    score(
        "bilateral, depth stop off (depth_sigma 1e3), normal_power 1e-6",
        RenderSpec(e, o, "bilateral", r),
        {"ssao": p, "bilateral": BilateralParams(sigma, 1e3, 1e-6)},
    )
    fits = {}
    # both fitted denoisers start from the fixed Gaussian they are compared with: the kernel is
    # its half weights, the bilateral its sigma (the start scan then tries weaker edge stopping)
    starts = (("kernel", gaussian_half_kernel(r, sigma)), ("bilateral", BilateralParams(sigma_space=sigma)))
    for d, start in starts:
        t1 = time.perf_counter()
        res = fit_denoiser(
            fit_sc,
            estimator=e,
            ssao_params=p,
            denoiser=d,
            radius=r,
            options=opts,
            holdout=held,
            start=start,
            max_steps=a.max_steps,
            progress=lambda s: print(s, flush=True),
        )
        fits[d] = res
        rows[f"fitted {d}"] = (res.loss_after, res.holdout_rmse("after"))
        print(f"fitted {d}: {res.result}, {res.steps} steps, {time.perf_counter() - t1:.1f} s", flush=True)
        notes = {"command": cmd.strip(), "samples": a.samples, "radius": r}
        res.save(out / f"{e}_{d}.json", notes=notes)
        if a.write:
            res.save(FITTED / f"{e}_{d}.json", notes=notes)
    sweep = []
    for rr in a.other_radii:
        sg = 0.5 * rr
        gf = evaluate(RenderSpec(e, o, "gaussian", rr), {"ssao": p, "ao_sigma": sg}, fit_sc)
        gh = evaluate(RenderSpec(e, o, "gaussian", rr), {"ssao": p, "ao_sigma": sg}, held)
        res = fit_denoiser(
            fit_sc,
            estimator=e,
            ssao_params=p,
            denoiser="kernel",
            radius=rr,
            options=opts,
            holdout=held,
            start=gaussian_half_kernel(rr, sg),
            max_steps=a.max_steps,
        )
        bh = _rms(
            evaluate(RenderSpec(e, o, "bilateral", rr), {"ssao": p, "bilateral": BilateralParams()}, held).values()
        )
        sweep.append(
            _tap_row(
                rr,
                _rms(gf.values()),
                res.loss_after,
                _rms(gh.values()),
                res.holdout_rmse("after"),
                bh,
                res.params["ao_kernel"],
            )
        )
        print(sweep[-1], flush=True)
    g = rows[f"fixed Gaussian (sigma {sigma:g})"][1]
    b = rows["default bilateral"][1]
    k = np.asarray(fits["kernel"].params["ao_kernel"], np.float64)
    bp = fits["bilateral"].params["bilateral"]
    md = [
        BEGIN,
        f"## Denoisers ({e}, {a.samples if opts else 'default'} samples, shipped SSAO fit, {2 * r + 1} taps)",
        "",
        f"Made by `{cmd.strip()}` ({a.size}x{a.size}, ground truth {a.gt_samples} rays/pixel; fitted on "
        f"{', '.join(a.scenes)}; held out {', '.join(a.holdout)}); every image rendered by "
        "`jaxfx.pipeline.render_frame`. Shipped as `fitted:" + e + "_kernel` and `fitted:" + e + "_bilateral`.",
        "",
        "| denoiser | fit-scene RMSE | held-out RMSE | held-out vs fixed Gaussian | vs default bilateral |",
        "|---|---|---|---|---|",
        *[
            f"| {name} | {fv:.5f} | {hv:.5f} | {100 * (1 - hv / g):+.1f}% | {100 * (1 - hv / b):+.1f}% |"
            for name, (fv, hv) in rows.items()
        ],
        "",
        f"Fitted half-kernel (centre first, centre 1): {[round(float(x), 4) for x in k]}; the fixed Gaussian's: "
        f"{[round(float(x), 4) for x in gaussian_half_kernel(r, sigma)]}. Fitted bilateral: "
        + ", ".join(f"{n} {float(getattr(bp, n)):.4g}" for n in ("sigma_space", "depth_sigma", "normal_power"))
        + f". Solver: kernel {fits['kernel'].result} ({fits['kernel'].steps} steps), bilateral "
        f"{fits['bilateral'].result} ({fits['bilateral'].steps} steps). Total wall time "
        f"{time.perf_counter() - t0:.0f} s; "
        + load_note({"start": load0, "end": os.getloadavg()}, len(os.sched_getaffinity(0)))
        + ".",
    ]
    if sweep:
        gs = rows[f"fixed Gaussian (sigma {sigma:g})"]
        row = _tap_row(r, gs[0], rows["fitted kernel"][0], gs[1], rows["fitted kernel"][1], b, k)
        md += [
            "",
            "The kernel at other tap counts, each against the pipeline's fixed Gaussian of sigma r / 2 and the "
            "default bilateral at the same taps (fit-scene and held-out RMSE, Gaussian -> fitted kernel; "
            "change: the fitted kernel's held-out RMSE against theirs, + = lower):",
            "",
            "| taps | fit scenes | held out | vs Gaussian | default bilateral, held out | vs default bilateral | "
            "fitted half-kernel |",
            "|---|---|---|---|---|---|---|",
            *sorted([row, *sweep], key=lambda t: int(t.split("|")[1])),
        ]
    md += [
        END,
    ]
    text = "\n".join(md) + "\n"
    (out / "README.md").write_text(text)
    if a.write:
        readme = FITTED / "README.md"
        old = readme.read_text()
        if BEGIN in old and END in old:
            new = old[: old.index(BEGIN)] + text.rstrip("\n") + old[old.index(END) + len(END) :]
        else:
            new = old.rstrip("\n") + "\n\n" + text
        readme.write_text(new)
    print("\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
