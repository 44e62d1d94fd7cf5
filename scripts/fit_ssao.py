"""Fit every SSAO estimator to ray-traced ground truth and ship the results in jaxfx/data/fitted/.

For each estimator it fits the params (radius in units of the reach D, falloff, bias, powers;
:func:`jaxfx.fit.fit_ssao`) on the fit scenes and scores the held-out scenes against the
published defaults at the same reach (gtao with final power 1). Then, side by side in the same
run: the exhaustive grid baseline (XeGTAO's way) over the same fields of one estimator against
the gradient fit (best loss, wall time), and the denoiser fits (a symmetric separable kernel and
the bilateral sharpness params on low-sample SSAO) against the fixed Gaussian and the default
bilateral at the same tap count.

Writes ``jaxfx/data/fitted/<estimator>.json`` (with ``--write``), ``jaxfx/data/fitted/README.md``
(the measured table and this command), and per estimator ``OUT/<estimator>/`` (report.md,
images, loss curve). Ground truth is cached in ``OUT/cache``.

Usage (the shipped files)::

    PYTHONPATH=$PWD python scripts/fit_ssao.py --write

Options: ``--size N`` (default 128), ``--gt-samples`` (256), ``--estimators``, ``--grid E``
(default hemisphere; ``none`` skips), ``--grid-points`` (4), ``--no-denoise``, ``--max-steps``.
Timings taken on a loaded machine are ratios only.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from jaxfx.effects import ssao  # noqa: E402
from jaxfx.effects.bilateral import BilateralParams  # noqa: E402
from jaxfx.fit import (  # noqa: E402
    STAGED_ANNEAL,
    RenderSpec,
    evaluate,
    fit_denoiser,
    fit_ssao,
    gaussian_half_kernel,
    grid_search,
    prepare_scenes,
    space,
)
from jaxfx.fit.command import FIT_SCENES, HOLDOUT_SCENES, loss_curve, write_images, write_report  # noqa: E402
from jaxfx.report import load_note  # noqa: E402

FITTED = ROOT / "jaxfx" / "data" / "fitted"
TARGET = {"crytek": 0.0, "hemisphere": 25.0, "sao": 25.0, "hbao": 25.0, "gtao": 40.0}


def _rms(v):
    return math.sqrt(sum(x * x for x in v) / len(v)) if v else float("nan")


def _merge_rows(text: str, old: str, estimators: list[str]) -> str:
    """``text``'s tables with the rows of the estimators not in ``estimators`` taken from ``old``
    (rows start ``| <estimator> |``), in :data:`jaxfx.effects.ssao.ESTIMATORS` order; the
    per-scene table (a column per estimator) is merged by column (:func:`_merge_columns`)."""
    old_lines, lines, out = old.splitlines(), text.splitlines(), []
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("|---"):
            out.append(line)
            header = lines[i - 1] if i else ""
            rows, j = {}, i + 1
            while j < len(lines) and lines[j].startswith("| "):
                rows[lines[j].split("|")[1].strip()] = lines[j]
                j += 1
            key = header.split("|")[:3]  # tables match by their first two column names
            k = next((n + 2 for n, h in enumerate(old_lines) if h.startswith("| ") and h.split("|")[:3] == key), -1)
            if key[1:2] == [" scene "]:  # the per-scene table: a column per estimator, merged by column
                out.pop()
                old_head = old_lines[k - 2 : k] if k >= 0 else []
                out[-1:] = _merge_columns(header, lines[i + 1 : j], old_head, old_lines, k)
                i = j
                continue
            while k >= 0 and k < len(old_lines) and old_lines[k].startswith("| "):
                name = old_lines[k].split("|")[1].strip()
                if name.split(" ")[0] not in estimators:
                    rows.setdefault(name, old_lines[k])
                k += 1
            order = {e: n for n, e in enumerate(ssao.ESTIMATORS)}
            out += sorted(rows.values(), key=lambda r: order.get(r.split("|")[1].strip().split(" ")[0], 99))
            i = j
            continue
        out.append(line)
        i += 1
    return "\n".join(out) + "\n"


def _merge_columns(header: str, rows: list[str], old_head: list[str], old_lines: list[str], k: int) -> list[str]:
    """The per-scene table (``header`` and ``rows`` of this run) with the other estimators'
    columns taken from the old table (its header ``old_head[0]``, rows from ``old_lines[k]``)."""
    cols = lambda line: [c.strip() for c in line.strip().strip("|").split("|")]  # noqa: E731
    cells: dict[str, dict[str, str]] = {}
    split: dict[str, str] = {}
    if old_head:
        names = cols(old_head[0])[2:]
        while 0 <= k < len(old_lines) and old_lines[k].startswith("| "):
            c = cols(old_lines[k])
            split[c[0]] = c[1]
            cells.setdefault(c[0], {}).update(zip(names, c[2:], strict=False))
            k += 1
    mine = cols(header)[2:]
    for line in rows:
        c = cols(line)
        split[c[0]] = c[1]
        cells.setdefault(c[0], {}).update(zip(mine, c[2:], strict=False))
    ests = [e for e in ssao.ESTIMATORS if any(e in v for v in cells.values())]
    order = [cols(r)[0] for r in rows] + [n for n in cells if n not in {cols(r)[0] for r in rows}]
    out = ["| scene | split | " + " | ".join(ests) + " |", "|---|---" + "|---" * len(ests) + "|"]
    out += [f"| {n} | {split[n]} | " + " | ".join(cells[n].get(e, "-") for e in ests) + " |" for n in order]
    return out


def per_scene_table(results: dict, scenes: list, held: set) -> list[str]:
    """Markdown rows: one per scene (its split beside it), one column per estimator of ``results``."""
    rows = ["| scene | split | " + " | ".join(results) + " |", "|---|---" + "|---" * len(results) + "|"]
    for s in scenes:
        cells = [f"{r.per_scene[s.name]['before']:.4f} -> {r.per_scene[s.name]['after']:.4f}" for r in results.values()]
        rows.append(f"| {s.name} | {'held out' if s.name in held else 'fit'} | " + " | ".join(cells) + " |")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--gt-samples", type=int, default=256)
    ap.add_argument("--estimators", nargs="+", default=list(ssao.ESTIMATORS))
    ap.add_argument("--scenes", nargs="+", default=list(FIT_SCENES))
    ap.add_argument("--holdout", nargs="+", default=list(HOLDOUT_SCENES))
    ap.add_argument("--max-steps", type=int, default=30)
    ap.add_argument("--grid", default="hemisphere")
    ap.add_argument("--grid-points", type=int, default=4)
    ap.add_argument("--no-denoise", action="store_true")
    ap.add_argument("--anneal", nargs="+", type=float, default=None, help="softness per stage (default 0.03)")
    ap.add_argument(
        "--polish",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="a hard 1-D polish of every field after the solve (default on)",
    )
    ap.add_argument("--denoise-samples", type=int, default=4)
    ap.add_argument(
        "--oracle",
        action="store_true",
        help="instead: fit each estimator on the held-out scenes themselves (what its params family can reach there)",
    )
    ap.add_argument("--out", default=str(ROOT / "out" / "fit"))
    ap.add_argument("--write", action="store_true", help="write jaxfx/data/fitted/ (the shipped params)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    cmd = "PYTHONPATH=$PWD python scripts/fit_ssao.py " + " ".join(argv if argv is not None else sys.argv[1:])
    t0, load0 = time.perf_counter(), os.getloadavg()
    kw = {"size": (a.size, a.size), "gt_samples": a.gt_samples, "cache": out / "cache"}
    fit_sc, held = prepare_scenes(a.scenes, **kw), prepare_scenes(a.holdout, **kw)
    print(f"scenes ready in {time.perf_counter() - t0:.1f} s: fit {a.scenes}, held out {a.holdout}", flush=True)
    for s in fit_sc + held:
        print(f"  {s.name}: reach {float(s.frame.reach):.4g}, {s.pixels} fitted pixels", flush=True)

    if a.oracle:
        rows = [
            "| estimator | held-out RMSE, defaults | fitted on the held-out scenes (oracle) | cut |",
            "|---|---|---|---|",
        ]
        for e in a.estimators:
            res = fit_ssao(
                held,
                estimator=e,
                max_steps=a.max_steps,
                progress=lambda s: print(s, flush=True),
                polish=a.polish,
                **({} if a.anneal is None else {"anneal": tuple(a.anneal)}),
            )
            cut = (1 - res.loss_after / res.loss_before) * 100
            rows.append(f"| {e} | {res.loss_before:.4f} | {res.loss_after:.4f} | {cut:.1f}% |")
            print(rows[-1], flush=True)
        text = "\n".join(["# Oracle fits (held-out scenes fitted directly)", "", f"`{cmd.strip()}`", "", *rows]) + "\n"
        (out / "ORACLE.md").write_text(text)
        print(text)
        return 0

    md = [
        "# Fitted SSAO params (reach units)",
        "",
        f"Made by `{cmd.strip()}` at {a.size}x{a.size}, ground truth {a.gt_samples} rays/pixel bounded at each "
        "scene's reach D (its `ao.max_distance`, else 0.15 x its median depth). Fit scenes: "
        f"{', '.join(a.scenes)}; held out (never fitted): {', '.join(a.holdout)}. Baseline: the published defaults "
        "with the (effective) radius equal to D, gtao with final power 1. Load with "
        "`jaxfx.effects.paramfile.fitted_params(name)` and apply with `to_world(params, D)`.",
        "",
        "| estimator | fit RMSE before -> after | held-out RMSE before -> after | held-out cut | target | met | "
        "steps | result | wall s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    results = {}
    for e in a.estimators:
        print(f"\n== {e}", flush=True)
        res = fit_ssao(
            fit_sc,
            estimator=e,
            holdout=held,
            max_steps=a.max_steps,
            progress=lambda s: print(s, flush=True),
            polish=a.polish,
            **({} if a.anneal is None else {"anneal": tuple(a.anneal)}),
        )
        results[e] = res
        hb, ha = res.holdout_rmse("before"), res.holdout_rmse("after")
        cut = (1 - ha / hb) * 100 if hb > 0 else float("nan")
        met = cut >= TARGET[e] if e != "crytek" else ha < hb
        md.append(
            f"| {e} | {res.loss_before:.4f} -> {res.loss_after:.4f} | {hb:.4f} -> {ha:.4f} | {cut:.1f}% | "
            f"{'improved' if e == 'crytek' else f'>= {TARGET[e]:.0f}%'} | {'yes' if met else 'no'} | {res.steps} | "
            f"{res.result} | {res.wall_time:.0f} |"
        )
        d = out / e
        d.mkdir(parents=True, exist_ok=True)
        res.save(d / "params.json", notes={"command": cmd.strip()})
        if a.write:
            res.save(FITTED / f"{e}.json", notes={"command": cmd.strip()})
        write_images(res, fit_sc + held, d)
        loss_curve(res, d / "loss_curve.png")
        write_report(res, d / "report.md", command=cmd.strip())
        print(f"{e}: held-out {hb:.4f} -> {ha:.4f} ({cut:.1f}%), {res.result}", flush=True)

    held_names = {s.name for s in held}
    md += ["", "Per scene (RMSE before -> after):", "", *per_scene_table(results, fit_sc + held, held_names)]

    if a.grid != "none" and a.grid in results:
        e = a.grid
        print(f"\n== grid baseline ({e}) against the gradient fit", flush=True)
        start = space.default_reach_params(e)
        spc = space.ssao_space(e, start)
        spec = RenderSpec(e, results[e].spec.options)
        grid = grid_search(fit_sc, spec=spec, space=spc, base={"ssao": start}, points=a.grid_points)
        # compiled programs reused: run time only; the three-stage anneal, then the default
        # (one stage at softness 0.03 and the hard 1-D polish)
        warm = fit_ssao(fit_sc, estimator=e, max_steps=a.max_steps, anneal=STAGED_ANNEAL, polish=False)
        pol = fit_ssao(fit_sc, estimator=e, max_steps=a.max_steps)
        ratio = pol.wall_time / max(grid.wall_time - grid.compile_time, 1e-9)
        md += [
            "",
            f"## Gradient fit against the exhaustive grid ({e}, same fields, same fit scenes)",
            "",
            "| method | evaluations / steps | best fit-scene RMSE | wall s (run) | wall s (with compiles) |",
            "|---|---|---|---|---|",
            f"| grid {a.grid_points}^{len(grid.axes)} | {grid.evaluations} | {grid.loss:.5f} | "
            f"{grid.wall_time - grid.compile_time:.2f} | {grid.wall_time:.2f} |",
            f"| Levenberg-Marquardt, 3 annealed stages | {warm.steps} | {warm.loss_after:.5f} | "
            f"{warm.wall_time:.2f} | - |",
            f"| Levenberg-Marquardt, 1 stage + hard 1-D polish (default) | {pol.steps} + {16 * len(pol.fields)} | "
            f"{pol.loss_after:.5f} | {pol.wall_time:.2f} | - |",
            "",
            f"Default fit / grid run time: {ratio:.3f} (target <= 0.1); loss "
            f"{'<=' if pol.loss_after <= grid.loss else '>'} the grid's best (three stages: "
            f"{warm.wall_time / max(grid.wall_time - grid.compile_time, 1e-9):.3f}, loss "
            f"{'<=' if warm.loss_after <= grid.loss else '>'} the grid's best). Grid axes: "
            + "; ".join(f"`{k}` {[round(v, 4) for v in vs]}" for k, vs in grid.axes.items()),
        ]
        print("\n".join(md[-8:]), flush=True)

    if not a.no_denoise:
        e = "hemisphere" if "hemisphere" in results else next(iter(results))
        p = results[e].params["ssao"]
        opts = {"samples": a.denoise_samples} if e in ("crytek", "hemisphere", "sao") else None
        r = 4
        print(f"\n== denoisers on {e} with {opts} (radius {r}: {2 * r + 1} taps)", flush=True)
        o = tuple(sorted(opts.items())) if opts else results[e].spec.options
        base = {
            "none": evaluate(RenderSpec(e, o), {"ssao": p}, held),
            "gaussian": evaluate(RenderSpec(e, o, "gaussian", r), {"ssao": p, "ao_sigma": (r + 1) / 2}, held),
            "bilateral (defaults)": evaluate(
                RenderSpec(e, o, "bilateral", r), {"ssao": p, "bilateral": BilateralParams()}, held
            ),
        }
        fk, fb = (
            fit_denoiser(
                fit_sc,
                estimator=e,
                ssao_params=p,
                denoiser=d,
                radius=r,
                options=opts,
                holdout=held,
                progress=lambda s: print(s, flush=True),
            )
            for d in ("kernel", "bilateral")
        )
        rows = {k: _rms(list(v.values())) for k, v in base.items()}
        rows["fitted kernel"] = fk.holdout_rmse("after")
        rows["fitted bilateral"] = fb.holdout_rmse("after")
        md += [
            "",
            f"## Denoisers ({e}, {opts}, {2 * r + 1} taps, fitted SSAO params; held-out RMSE)",
            "",
            "| denoiser | held-out RMSE |",
            "|---|---|",
            *[f"| {k} | {v:.5f} |" for k, v in rows.items()],
            "",
            "Fitted half-kernel (centre first, unnormalised): "
            f"{[round(float(x), 4) for x in abs(fk.params['ao_kernel'])]}; "
            f"Gaussian sigma {(r + 1) / 2} half-kernel: {[round(float(x), 4) for x in gaussian_half_kernel(r)]}. "
            "Fitted bilateral: "
            + ", ".join(
                f"{k} {float(getattr(fb.params['bilateral'], k)):.4g}"
                for k in ("sigma_space", "depth_sigma", "normal_power")
            ),
        ]
        print("\n".join(md[-9:]), flush=True)
        if a.write:
            fk.save(out / "denoise_kernel.json")
            fb.save(out / "denoise_bilateral.json")

    md += [
        "",
        f"Total wall time {time.perf_counter() - t0:.0f} s; "
        + load_note({"start": load0, "end": os.getloadavg()}, len(os.sched_getaffinity(0)))
        + ".",
    ]
    text = "\n".join(md) + "\n"
    (out / "README.md").write_text(text)
    if a.write:
        readme = FITTED / "README.md"
        old = readme.read_text() if readme.exists() else ""
        # a run over some estimators keeps the other estimators' rows (each row names its command)
        if set(a.estimators) != set(ssao.ESTIMATORS) and old:
            text = _merge_rows(text, old, a.estimators)
        # keep the marked sections: what other scripts write (scripts/fit_grid.py,
        # scripts/fit_blur.py) and measurements assembled by hand from runs of a script (their
        # marker says so); a section goes stale unless its script or its author remakes it
        kept = re.findall(r"<!-- (\w+): scripts/[^>]*-->.*?<!-- /\1 -->", old, flags=re.S)
        for name in kept:
            block = re.search(rf"<!-- {name}: scripts/[^>]*-->.*?<!-- /{name} -->", old, flags=re.S).group(0)
            text = text.rstrip("\n") + "\n\n" + block + "\n"
        readme.write_text(text)
    print("\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
