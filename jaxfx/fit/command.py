"""``jaxfx fit``: fit an estimator on built-in (or given) scenes and write params, a report and
images (docs/design.md#fitting). Registered in the CLI by ``add_fit_parser`` / ``cmd_fit``."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxfx._checks import usage_error
from jaxfx.fit.core import FitScene, prepare_scenes, render
from jaxfx.fit.fitting import fit_ssao
from jaxfx.fit.result import FitResult
from jaxfx.io import atomic_write, output_folder_problem, write_png

__all__ = ["FIT_SCENES", "HOLDOUT_SCENES", "add_fit_parser", "cmd_fit", "write_images", "write_report", "loss_curve"]

# the fit set: open (sphere_on_plane), enclosed (cornell_box) and cluttered (stress) built-in
# geometry, and 24 procedural scenes of floors, walls, boxes, slabs and spheres (the variety
# that makes fitted params transfer; docs/design.md#fitting); the built-ins corner (a crease)
# and textured (boxes on a plane) are never fitted
FIT_SCENES = ("sphere_on_plane", "cornell_box", "stress", "random:0-23")
HOLDOUT_SCENES = ("corner", "textured")


def add_fit_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``fit`` sub-command to an ``argparse`` sub-parsers object.

    Args:
      subparsers: the result of ``ArgumentParser.add_subparsers()``.

    Returns:
      The ``fit`` parser (its ``func`` default is :func:`cmd_fit`).
    """
    p = subparsers.add_parser(
        "fit",
        help="fit an SSAO estimator's params to ray-traced ground truth",
        description=(
            "Fit ESTIMATOR's params (radius as a fraction of the reach D, falloff, bias, powers) to ray-traced "
            "AO bounded at D with Levenberg-Marquardt (optimistix), on fit scenes, scoring held-out scenes. "
            "Writes DIR/params.json (load with --params in demo / jaxfx.effects.paramfile.load_params), "
            "DIR/report.md, per-scene ground-truth / before / after / error PNGs and loss_curve.png."
        ),
    )
    p.add_argument("--estimator", required=True, help="crytek, hemisphere, sao, hbao or gtao")
    p.add_argument("--scenes", nargs="+", default=list(FIT_SCENES), help=f"fit scenes (default {' '.join(FIT_SCENES)})")
    p.add_argument(
        "--holdout",
        nargs="*",
        default=list(HOLDOUT_SCENES),
        help=f"held-out scenes (default {' '.join(HOLDOUT_SCENES)})",
    )
    p.add_argument(
        "--reach",
        type=float,
        default=None,
        help="D, world units (default each scene's ao.max_distance, else 0.15 x its median depth)",
    )
    p.add_argument("--gt-samples", type=int, default=256, help="ground-truth rays per pixel (default 256)")
    p.add_argument("--size", default="128x128", help="WxH to render every scene at (default 128x128)")
    p.add_argument("--max-steps", type=int, default=30, help="solver steps per anneal stage (default 30)")
    p.add_argument("--solver", default="levenberg_marquardt", help="levenberg_marquardt, dogleg or gauss_newton")
    p.add_argument(
        "--anneal",
        nargs="+",
        type=float,
        default=None,
        help="softness per solver stage, smooth to hard (default 0.03: one stage)",
    )
    p.add_argument(
        "--polish",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="after the solve, a hard 1-D search of every fitted field (default on)",
    )
    p.add_argument(
        "--options",
        nargs="+",
        default=None,
        metavar="KEY=N",
        help="the estimator's count options, e.g. samples=8 (default the fit's DEFAULT_OPTIONS: hemisphere 16 samples)",
    )
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=cmd_fit)
    return p


def _options(estimator: str, items: Sequence[str] | None) -> dict[str, int] | None:
    """``KEY=N`` items as the estimator's keyword options; keys must be its int keywords."""
    if items is None:
        return None
    import inspect

    from jaxfx.effects import ssao

    sig = inspect.signature(getattr(ssao, estimator)).parameters
    known = sorted(k for k, p in sig.items() if type(p.default) is int)
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        if key not in known or not value.isdigit() or int(value) < 1:
            raise ValueError(f"jaxfx fit: --options must be KEY=N with KEY one of {known} and N >= 1, got {item!r}")
        out[key] = int(value)
    return out


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"jaxfx fit: --size must be WxH (e.g. 128x128), got {text!r}") from None
    if w < 8 or h < 8:
        raise ValueError(f"jaxfx fit: --size must be at least 8x8, got {text!r}")
    return w, h


def write_images(result: FitResult, scenes: Sequence[FitScene], out: Path) -> list[str]:
    """Write the images of a fit.

    Args:
      result: the :class:`FitResult`. scenes: the scenes to draw (H, W each). out: a directory.

    Returns:
      The file names written: per scene ``<name>_gt.png``, ``_before.png``, ``_after.png`` and
      ``_error.png`` (``|after - truth|`` x 4, masked pixels black).

    Raises:
      OSError: the files cannot be written.
    """
    names = []
    fn = jax.jit(lambda fr, p: render(result.spec, fr, p))
    for s in scenes:
        valid = np.asarray(s.valid)
        gt = np.where(valid, np.asarray(s.frame.gt), np.nan)
        before = np.asarray(fn(s.frame, result.start))
        after = np.asarray(fn(s.frame, result.params))
        err = np.where(valid, np.abs(after - np.asarray(s.frame.gt)) * 4.0, 0.0)
        for tag, img in (("gt", np.nan_to_num(gt, nan=0.0)), ("before", before), ("after", after), ("error", err)):
            write_png(out / f"{s.stem}_{tag}.png", np.clip(img, 0.0, 1.0))
            names.append(f"{s.stem}_{tag}.png")
    return names


def loss_curve(result: FitResult, path: Path) -> bool:
    """Plot the per-step RMSE (accepted and trial) of a fit.

    Args:
      result: the :class:`FitResult`. path: the PNG to write.

    Returns:
      True when written, False when matplotlib is missing (nothing written).

    Raises:
      OSError: the file cannot be written.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    x = np.arange(1, len(result.history) + 1)
    ax.plot(x, [h["rmse"] for h in result.history], label="accepted (soft)")
    ax.plot(x, [h["rmse_eval"] for h in result.history], ".", ms=3, alpha=0.5, label="trial (soft)")
    ax.axhline(result.loss_before, color="grey", ls="--", lw=0.8, label="start (hard)")
    ax.axhline(result.loss_after, color="k", ls=":", lw=0.8, label="fitted (hard)")
    ax.set_xlabel("solver step (all anneal stages)")
    ax.set_ylabel("masked RMSE")
    ax.set_title(f"{result.estimator}: {result.result}")
    ax.legend(fontsize=7)
    fig.tight_layout()

    def write(f):
        fig.savefig(f, format="png")

    atomic_write(path, write, suffix=".png")
    plt.close(fig)
    return True


def _fmt_params(params: dict[str, Any]) -> list[str]:
    rows = []

    def walk(prefix: str, node: Any) -> None:
        if hasattr(node, "__dataclass_fields__"):
            for k in node.__dataclass_fields__:
                walk(f"{prefix}.{k}" if prefix else k, getattr(node, k))
        elif isinstance(node, dict):
            for k, v in node.items():
                walk(f"{prefix}.{k}" if prefix else k, v)
        else:
            a = np.asarray(node)
            rows.append(f"{prefix} = {float(a):.6g}" if a.ndim == 0 else f"{prefix} = {np.round(a, 5).tolist()}")

    walk("", params)
    return rows


def write_report(result: FitResult, path: Path, *, command: str = "", extra: Sequence[str] = ()) -> None:
    """Write the Markdown report of a fit.

    Args:
      result: the :class:`FitResult`. path: the file. command: the command line shown.
      extra: more Markdown lines appended.

    Returns:
      None.

    Raises:
      OSError: the file cannot be written.
    """
    lines = [
        f"# Fit of `{result.estimator}`",
        "",
        f"Command: `{command}`" if command else "",
        "",
        f"- result: **{result.result}** ({'success' if result.success else 'not a success'}): {result.message}",
        f"- masked RMSE on the fit scenes (hard estimator): {result.loss_before:.5f} -> {result.loss_after:.5f}",
        f"- held-out RMSE: {result.holdout_rmse('before'):.5f} -> {result.holdout_rmse('after'):.5f}",
        f"- steps: {result.steps}; wall time {result.wall_time:.1f} s (compiles included)",
        f"- options: {dict(result.spec.options)}; NaN ground-truth pixels masked: {result.nan_pixels}",
        f"- frozen for no influence: {', '.join(result.frozen) or 'none'}",
        "",
        "| stage | softness | steps | result | hard RMSE |",
        "|---|---|---|---|---|",
    ]
    for i, st in enumerate(result.stages):
        lines.append(f"| {i + 1} | {st['softness']:g} | {st['steps']} | {st['result']} | {st['rmse_hard']:.5f} |")
    for k, (b, a, _) in result.searched.items():
        lines.append(f"\n{'Coarse scan' if 'scan' in k else '1-D search'} of `{k}`: {b:.4g} -> {a:.4g}")
    lines += [
        "",
        "| scene | split | pixels | NaN | RMSE before | RMSE after | change |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, s in result.per_scene.items():
        ch = (s["after"] / s["before"] - 1.0) * 100 if s["before"] > 0 else float("nan")
        lines.append(
            f"| {name} | {s['split']} | {s['pixels']} | {s['nan_pixels']} | {s['before']:.5f} | {s['after']:.5f} | "
            f"{ch:+.1f}% |"
        )
    lines += [
        "",
        "Params (reach units), start:",
        "",
        "```",
        *_fmt_params(result.start),
        "```",
        "",
        "fitted:",
        "",
        "```",
        *_fmt_params(result.params),
        "```",
        "",
        *extra,
        "",
    ]
    text = "\n".join(lines)
    atomic_write(path, lambda f: f.write(text.encode()), suffix=".md")


def cmd_fit(args: argparse.Namespace) -> int:
    """Run ``jaxfx fit`` (progress to stdout, errors to stderr).

    Args:
      args: the parsed arguments of :func:`add_fit_parser`'s parser.

    Returns:
      The exit code: 0 on a successful fit, 1 when the fit failed or had nothing to fit, 2 on
      bad arguments (the message on stderr).

    Raises:
      OSError: the output directory cannot be written (checked first: a file in its place, or a
        folder without write access, is a bad argument).
    """
    from jaxfx.effects import ssao

    if args.estimator not in ssao.ESTIMATORS:
        bad = ValueError(f"--estimator must be one of {ssao.ESTIMATORS}, got {args.estimator!r}")
        return usage_error("jaxfx fit", bad)
    problem = output_folder_problem(args.out)
    if problem is not None:  # before the fit, not after it
        return usage_error("jaxfx fit", ValueError(f"--out {args.out} {problem}"))
    try:
        size = _size(args.size)
        if args.gt_samples < 1 or args.max_steps < 1:
            raise ValueError("jaxfx fit: --gt-samples and --max-steps must be >= 1")
        if args.anneal is not None and not all(v >= 0 and math.isfinite(v) for v in args.anneal):
            raise ValueError(f"jaxfx fit: --anneal must be softness values >= 0, got {args.anneal}")
        if args.reach is not None and not (args.reach > 0 and math.isfinite(args.reach)):
            raise ValueError(f"jaxfx fit: --reach must be > 0, got {args.reach}")
        options = _options(args.estimator, args.options)
        t0 = time.perf_counter()
        kw = {"size": size, "reach": args.reach, "gt_samples": args.gt_samples}
        fit_sc, held = prepare_scenes(args.scenes, **kw), prepare_scenes(args.holdout, **kw)
    except ValueError as e:
        return usage_error("jaxfx fit", e)
    print(
        f"jaxfx fit: {len(fit_sc)} fit + {len(held)} held-out scenes at {size[0]}x{size[1]}, ground truth "
        f"{args.gt_samples} rays in {time.perf_counter() - t0:.1f} s"
    )
    try:
        res = fit_ssao(
            fit_sc,
            estimator=args.estimator,
            holdout=held,
            options=options,
            max_steps=args.max_steps,
            solver=args.solver,
            progress=lambda line: print(line, flush=True),
            **({} if args.anneal is None else {"anneal": tuple(args.anneal)}),
            polish=args.polish,
        )
    except ValueError as e:  # the estimator's own checks of its options (e.g. samples > 4096)
        return usage_error("jaxfx fit", e)
    print(f"jaxfx fit: the fit took {res.wall_time:.1f} s (compiles included), {time.perf_counter() - t0:.1f} s in all")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res.save(out / "params.json", notes={"command": " ".join(["jaxfx", *sys.argv[1:]])})
    write_images(res, fit_sc + held, out)
    plotted = loss_curve(res, out / "loss_curve.png")
    if not plotted:
        print("jaxfx fit: matplotlib is not installed: loss_curve.png skipped")
    write_report(res, out / "report.md", command=" ".join(["jaxfx", *sys.argv[1:]]))
    print(f"jaxfx fit: {res.result}: {res.message}")
    print(f"jaxfx fit: wrote {out / 'params.json'}, report.md, images" + (", loss_curve.png" if plotted else ""))
    return 0 if res.success else 1
