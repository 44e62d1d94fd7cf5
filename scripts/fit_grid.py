"""The gradient fit against the exhaustive grid (XeGTAO's way of tuning defaults), in one run.

Both score the same fields of one estimator (default hemisphere: radius, bias, falloff end and
start, power) on the same fit scenes with the same hard loss, rendered by
:func:`jaxfx.pipeline.render_frame`. The grid (:func:`jaxfx.fit.grid_search`, ``--points``
values per field, vmapped in chunks) is timed without its compile; each gradient configuration
(:func:`jaxfx.fit.fit_ssao`) runs once to compile, then again, timed (the programs reused).
Prints and writes ``OUT/README.md``: evaluations / steps, the best loss, run seconds, the ratio
to the grid's run time and whether the loss reaches the grid's best.

Usage::

    PYTHONPATH=$PWD python scripts/fit_grid.py --size 128 --points 6

Options: ``--estimator``, ``--size``, ``--points``, ``--gt-samples``, ``--scenes``, ``--max-steps``,
``--configs`` (names of :data:`CONFIGS`). Timings taken on a loaded machine are ratios only.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from jaxfx.fit import (  # noqa: E402
    DEFAULT_ANNEAL,
    DEFAULT_OPTIONS,
    STAGED_ANNEAL,
    RenderSpec,
    fit_ssao,
    grid_search,
    prepare_scenes,
    space,
)
from jaxfx.report import load_note  # noqa: E402

CONFIGS = {
    # name: (anneal, polish, label)
    "three": (STAGED_ANNEAL, False, "LM, 3 annealed stages (0.1, 0.03, 0.01)"),
    "three+polish": (STAGED_ANNEAL, True, "LM, 3 stages + hard 1-D polish"),
    "fast": (DEFAULT_ANNEAL, True, "LM, 1 stage (softness 0.03) + hard 1-D polish (fit_ssao's default)"),
    "fast2": ((0.05, 0.01), True, "LM, 2 stages (0.05, 0.01) + hard 1-D polish"),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", default="hemisphere")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--points", type=int, default=6)
    ap.add_argument("--gt-samples", type=int, default=256)
    # the optimisers are compared on the three built-in fit scenes (the grid's cost grows with
    # every scene; the shipped fits' procedural scenes are not needed to rank two optimisers)
    ap.add_argument("--scenes", nargs="+", default=["sphere_on_plane", "cornell_box", "stress"])
    ap.add_argument("--max-steps", type=int, default=20)
    ap.add_argument("--configs", nargs="+", default=["three", "fast"], choices=list(CONFIGS))
    ap.add_argument("--out", default=str(ROOT / "out" / "fit_grid"))
    ap.add_argument("--cache", default=str(ROOT / "out" / "fit" / "cache"))
    ap.add_argument("--write", action="store_true", help="put the table into jaxfx/data/fitted/README.md")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cmd = "PYTHONPATH=$PWD python scripts/fit_grid.py " + " ".join(argv if argv is not None else sys.argv[1:])
    t0, load0 = time.perf_counter(), os.getloadavg()
    scenes = prepare_scenes(a.scenes, size=(a.size, a.size), gt_samples=a.gt_samples, cache=a.cache)
    e = a.estimator
    start = space.default_reach_params(e)
    spc = space.ssao_space(e, start)
    spec = RenderSpec(e, DEFAULT_OPTIONS[e])
    grid = grid_search(scenes, spec=spec, space=spc, base={"ssao": start}, points=a.points)
    g_run = grid.wall_time - grid.compile_time
    print(f"grid {a.points}^{len(grid.axes)}: {grid.evaluations} sets, best {grid.loss:.5f}, {g_run:.1f} s", flush=True)
    rows = [
        f"| grid, {a.points} values per field ({a.points}^{len(grid.axes)}) | {grid.evaluations} | {grid.loss:.5f} | "
        f"{g_run:.1f} | 1 | - |"
    ]
    for name in a.configs:
        anneal, polish, label = CONFIGS[name]
        kw = {"anneal": anneal, "polish": polish, "max_steps": a.max_steps}
        fit_ssao(scenes, estimator=e, **kw)  # compiles (and runs once)
        r = fit_ssao(scenes, estimator=e, **kw)  # timed: the compiled programs reused
        ratio = r.wall_time / g_run
        ok = "yes" if r.loss_after <= grid.loss else "no"
        rows.append(f"| {label} | {r.steps} steps | {r.loss_after:.5f} | {r.wall_time:.1f} | {ratio:.3f} | {ok} |")
        print(rows[-1], flush=True)
    md = [
        f"# Gradient fit against the exhaustive grid ({e}, {a.size}x{a.size}, fit scenes {', '.join(a.scenes)})",
        "",
        f"Made by `{cmd.strip()}`. Run seconds exclude compiles (the grid's batch program built first, each "
        "fit run once before the timed run).",
        "",
        "| method | evaluations / steps | best fit-scene RMSE | run s | / grid | reaches the grid's best |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
        "Grid axes: " + "; ".join(f"`{k}` {[round(v, 4) for v in vs]}" for k, vs in grid.axes.items()),
        "",
        f"Total wall time {time.perf_counter() - t0:.0f} s; "
        + load_note({"start": load0, "end": os.getloadavg()}, len(os.sched_getaffinity(0)))
        + ".",
    ]
    text = "\n".join(md) + "\n"
    (out / f"README_{a.size}_{a.points}.md").write_text(text)
    if a.write:
        begin, end = "<!-- grid: scripts/fit_grid.py -->", "<!-- /grid -->"
        block = begin + "\n" + text.replace("# Gradient fit", "## Gradient fit", 1) + end
        readme = ROOT / "jaxfx" / "data" / "fitted" / "README.md"
        old = readme.read_text()
        if begin in old and end in old:
            new = old[: old.index(begin)] + block + old[old.index(end) + len(end) :]
        else:
            new = old.rstrip("\n") + "\n\n" + block + "\n"
        readme.write_text(new)
    print("\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
