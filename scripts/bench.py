"""jaxfx benchmarks against their peers (OpenCV, scipy, dm_pix, plain JAX), in one process.

Usage: ``python scripts/bench.py [--quick] [--only SECTION ...] [--csv FILE] [--json FILE] [--md FILE]``;
``python scripts/bench.py --merge A.json B.json ... --json OUT`` merges runs (one per section).

Every ``scripts/bench_<section>.py`` contributes ``cases(quick)`` (and ``pipeline``, built in
here, the whole frame of :mod:`jaxfx.pipeline` where the checkout has it); all rows are timed
here and printed as one table: median time per call after a warm-up (compile) call, the first
call's time apart, throughput, and the ratio to the group's reference peer (ratio < 1: faster
than the peer). The rows of one group are timed interleaved (``benchlib.time_interleaved``),
so a slow phase of the machine slows them all and their ratios hold.

Every run starts by printing the machine (CPU model, cores, AVX-512 yes/no, jax/jaxlib,
allocator, XLA flags) and measuring the copy bandwidth; rows that declare the bytes they must
move get their memory-bandwidth bound (bytes / bandwidth) and how close they are to it
(``bound %`` = bound / median: 100 % = at the bound). ``--json`` writes rows, machine and
bandwidth (the raw results the docs tables are made from: ``scripts/bench.py --render-docs
FILE.json`` rewrites ``docs/bench/README.md`` between its markers from such a file);
``--md`` writes the table as Markdown.

The machine is shared and noisy: compare ratios inside one run, not absolute times across
runs. Run with tcmalloc for realistic numbers (docs/performance.md#allocator):
``LD_PRELOAD=$(ls /usr/lib/*/libtcmalloc_minimal.so.4) python scripts/bench.py``.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import importlib
import json
import os
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

from benchlib import copy_bandwidth, machine_info, machine_line, pass_shares, time_interleaved  # noqa: E402

DOC = ROOT / "docs" / "bench" / "README.md"
START, END = "<!-- bench-table:start -->", "<!-- bench-table:end -->"


def sections() -> list[str]:
    found = sorted(p.stem[len("bench_") :] for p in HERE.glob("bench_*.py"))
    return found + ["pipeline"]


def section_cases(name: str, quick: bool) -> list:
    if name == "pipeline":
        from benchlib import pipeline_cases

        return pipeline_cases(quick)
    return importlib.import_module(f"bench_{name}").cases(quick)


def run(names: list[str], *, quick: bool, repeats: int, bandwidth: float) -> list[dict]:
    """Time every case of the sections ``names``; one dict per row."""
    rows = []
    for name in names:
        try:
            cases = section_cases(name, quick)
        except Exception as exc:  # a section that cannot be built (e.g. no pipeline layer) must not hide the rest
            print(f"  ! section {name} skipped: {type(exc).__name__}: {exc}", file=sys.stderr)
            continue
        ref_time: dict[str, float] = {}
        timed = []
        groups: dict[str, list] = {}
        for case in cases:
            groups.setdefault(case.group, []).append(case)
        for group in groups.values():  # a group's rows interleaved: their ratios share phases
            for case, res in zip(group, time_interleaved([c.fn for c in group], rounds=repeats), strict=False):
                if isinstance(res, BaseException):
                    print(f"  ! {case.group} / {case.name}: {type(res).__name__}: {res}", file=sys.stderr)
                    continue
                first, med = res
                timed.append((case, first, med))
                if case.reference:
                    ref_time[case.group] = med
        for case, first, med in timed:
            ratio = med / ref_time[case.group] if case.group in ref_time else None
            bound_ms = case.bytes / bandwidth * 1e3 if case.bytes else None
            rows.append(
                dict(
                    section=name,
                    group=case.group,
                    name=case.name,
                    median_ms=med * 1e3,
                    first_ms=first * 1e3,
                    throughput=f"{case.work / med:.1f} {case.unit}/s" if case.work else "",
                    ratio=ratio,
                    bytes=case.bytes,
                    bound_ms=bound_ms,
                    bound_pct=100.0 * bound_ms / (med * 1e3) if bound_ms else None,
                    note=case.note,
                )
            )
    return rows


def _fmt(v, spec: str) -> str:
    return "" if v is None else format(v, spec)


def print_table(rows: list[dict]) -> None:
    width = max((len(r["group"]) for r in rows), default=10)
    print(
        f"{'group':<{width}}  {'impl':<30} {'median ms':>10} {'first ms':>10} {'ratio':>7} "
        f"{'bound ms':>9} {'bound %':>8}  throughput"
    )
    last = None
    for r in rows:
        g = r["group"] if r["group"] != last else ""
        last = r["group"]
        ratio = _fmt(r["ratio"], ".2f") + ("x" if r["ratio"] is not None else "")
        print(
            f"{g:<{width}}  {r['name']:<30} {r['median_ms']:>10.2f} {r['first_ms']:>10.1f} {ratio:>7} "
            f"{_fmt(r['bound_ms'], '.2f'):>9} {_fmt(r['bound_pct'], '.0f'):>8}  {r['throughput']} {r['note']}"
        )


def markdown(result: dict) -> str:
    """The Markdown table (machine and bandwidth first) of a ``--json`` result."""
    m = result["machine"]
    lines = [
        f"Machine: {machine_line(m)}.",
        "",
        (
            "Copy bandwidth (median of the runs' own; each row's bound uses its run's): "
            if result.get("runs")
            else "Copy bandwidth measured in the same run: "
        )
        + f"{result['bandwidth_gbs']:.1f} GB/s "
        f"({result.get('bandwidth_method', 'median of 7 numpy copies of 64 MiB, read + write')}). "
        f"Run {result['date']}, "
        f"{'--quick' if result['quick'] else 'full sizes'}, {result['repeats']} interleaved rounds, "
        f"sections: {', '.join(result.get('sections') or sorted({r['section'] for r in result['rows']}))}"
        + (f"; {_load_text(result['load_average'])}" if result.get("load_average") else "")
        + ".",
        "",
        *(
            [
                "Runs (one per section): "
                + "; ".join(
                    f"{', '.join(r['sections'])}: {r['date']}, copy bandwidth {r['bandwidth_gbs']:.1f} GB/s, "
                    f"{_load_text(r.get('load_average'))}"
                    for r in result["runs"]
                )
                + ".",
                "",
            ]
            if result.get("runs")
            else []
        ),
        "| group | impl | median ms | first ms | ratio to peer | bound ms | % of bound | throughput | note |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    last = None
    for r in result["rows"]:
        g = r["group"] if r["group"] != last else ""
        last = r["group"]
        ratio = "" if r["ratio"] is None else f"{r['ratio']:.2f}x"
        lines.append(
            f"| {g} | {r['name']} | {r['median_ms']:.2f} | {r['first_ms']:.0f} | {ratio} | "
            f"{_fmt(r['bound_ms'], '.2f')} | {_fmt(r['bound_pct'], '.0f')} | {r['throughput']} | {r['note']} |"
        )
    lines += [
        "",
        "ratio < 1: faster than the group's reference peer. bound ms: the least bytes the call must move "
        "divided by the copy bandwidth; % of bound = bound / median (100 % = memory-bound at the copy rate; "
        "above 100 %: the data stayed in cache, which the DRAM copy rate does not bound).",
    ]
    return "\n".join(lines)


def _runs_of(doc: dict) -> list[tuple[dict, list[dict]]]:
    """``(run, rows)`` per run of a ``--json`` result: one for a single run, one per merged run
    for an earlier merge (its rows told apart by section)."""
    if "runs" in doc:
        return [(run, [r for r in doc["rows"] if r["section"] in run["sections"]]) for run in doc["runs"]]
    run = {
        "sections": doc.get("sections") or sorted({r["section"] for r in doc["rows"]}),
        "date": doc["date"],
        "bandwidth_gbs": doc["bandwidth_gbs"],
        "load_average": doc.get("load_average"),
        "repeats": doc["repeats"],
        "quick": doc["quick"],
    }
    return [(run, doc["rows"])]


def merge_results(paths: list[Path]) -> dict:
    """One result from several ``--json`` results (e.g. one run per section, so a long run that
    stops keeps its finished sections): the rows in order, the first run's machine, and per run
    its sections, date, copy bandwidth and load (each row's bound used its own run's bandwidth).
    An input may itself be a merge; a section measured again by a later input replaces the
    earlier rows of that section (so one section can be rerun into a committed merge)."""
    docs = [json.loads(Path(p).read_text()) for p in paths]
    if not docs:
        raise ValueError("merge_results: no results given")
    runs: list[tuple[dict, list[dict]]] = []
    for d in docs:
        for run, rows in _runs_of(d):
            new = set(run["sections"])
            runs = [
                (
                    {**r, "sections": [s for s in r["sections"] if s not in new]},
                    [x for x in xs if x["section"] not in new],
                )
                for r, xs in runs
            ]
            runs = [(r, xs) for r, xs in runs if r["sections"]]
            runs.append((run, rows))
    metas = [r for r, _ in runs]
    dates = sorted(r["date"] for r in metas)  # "YYYY-MM-DD HH:MM UTC": text order is time order
    return dict(
        date=f"{dates[0]} .. {dates[-1]}" if len(dates) > 1 else dates[0],
        quick=any(r["quick"] for r in metas),
        repeats=min(r["repeats"] for r in metas),
        machine=docs[0]["machine"],
        bandwidth_gbs=sorted(r["bandwidth_gbs"] for r in metas)[len(metas) // 2],
        bandwidth_method=docs[0].get("bandwidth_method", "fastest of 7 numpy copies of 64 MiB, read + write"),
        sections=[s for r in metas for s in r["sections"]],
        runs=metas,
        rows=[x for _, xs in runs for x in xs],
    )


def _load_text(load: dict | None) -> str:
    if not load:
        return "load not recorded"
    return f"load average {load['start'][0]:.1f} at the start, {load['end'][0]:.1f} at the end"


SCENE_PLOT = ROOT / "docs" / "bench" / "scene_scaling.png"
_SCENE_GROUP = re.compile(r"scene occlusion (\d+) tris (\d+) rays")


def scene_series(result: dict) -> dict[str, list[tuple[int, float]]]:
    """Occlusion rays per second (Mray/s, wall) against triangles, per row name, from the
    ``scene occlusion <T> tris <N> rays`` groups of a ``--json`` result."""
    out: dict[str, list[tuple[int, float]]] = {}
    for r in result["rows"]:
        m = _SCENE_GROUP.fullmatch(r.get("group", ""))
        if m and r.get("median_ms"):
            tris, rays = int(m.group(1)), int(m.group(2))
            out.setdefault(r["name"], []).append((tris, rays / (r["median_ms"] * 1e3)))
    return {k: sorted(v) for k, v in out.items()}


def scene_plot(result: dict, png: Path = SCENE_PLOT) -> Path | None:
    """Draw :func:`scene_series` (log-log: rays per second against triangles) into ``png``;
    None where the result has no scene rows or matplotlib (the plot extra) is missing."""
    series = scene_series(result)
    if not series:
        return None
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for name, pts in series.items():
        t, r = zip(*pts, strict=True)
        ax.plot(t, r, "o-", label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    plain = matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}")
    ax.yaxis.set_major_formatter(plain)
    ax.yaxis.set_minor_formatter(lambda v, _: f"{v:g}" if f"{v:.0e}"[0] in "25" else "")
    ax.set_xlabel("triangles")
    ax.set_ylabel("occlusion rays / s (millions, wall, 2 cores)")
    run = next((x for x in result.get("runs", [result]) if "scene" in x.get("sections", [])), result)
    ax.set_title(f"65,536 AO-like rays off a bumpy sphere mesh ({run.get('date', '')})", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)
    return png


def render_docs(json_path: Path, doc: Path = DOC) -> Path:
    """Rewrite the table between the markers of ``doc`` from a ``--json`` result file (and the
    ray tracing curve, :func:`scene_plot`, beside it)."""
    result = json.loads(Path(json_path).read_text())
    text = doc.read_text() if doc.exists() else f"# Benchmarks\n\n{START}\n{END}\n"
    if START not in text or END not in text:
        text = text.rstrip("\n") + f"\n\n{START}\n{END}\n"
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    src = json_path.resolve().relative_to(ROOT) if json_path.resolve().is_relative_to(ROOT) else json_path
    note = f"<!-- generated by scripts/bench.py --render-docs {src}; do not edit -->"
    body = f"{START}\n{note}\n{markdown(result)}\n{END}"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(head + body + tail)
    if doc == DOC:
        scene_plot(result)
    return doc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes and fewer cases")
    ap.add_argument("--only", nargs="*", default=None, help=f"sections to run, from {sections()}")
    ap.add_argument(
        "--repeats", type=int, default=7, help="rounds of interleaved timing per group (3 calls per row each)"
    )
    ap.add_argument("--csv", type=Path, default=None, help="also write the rows as CSV")
    ap.add_argument("--json", type=Path, default=None, help="write rows + machine + bandwidth as JSON")
    ap.add_argument("--md", type=Path, default=None, help="write the table as Markdown")
    ap.add_argument(
        "--merge",
        nargs="+",
        type=Path,
        default=None,
        metavar="JSON",
        help="only merge --json results of runs (e.g. one per section) into --json OUT",
    )
    ap.add_argument(
        "--render-docs", type=Path, default=None, metavar="JSON", help=f"only rewrite {DOC.relative_to(ROOT)} from JSON"
    )
    args = ap.parse_args(argv)
    if args.render_docs:
        print(f"wrote {render_docs(args.render_docs)}")
        return 0
    if args.merge:
        if not args.json:
            ap.error("--merge needs --json OUT")
        merged = merge_results(args.merge)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(merged, indent=1) + "\n")
        print(f"wrote {args.json} ({len(merged['rows'])} rows from {len(args.merge)} runs)")
        return 0
    load_start = list(os.getloadavg())
    machine = machine_info()
    print(f"# {machine_line(machine)}")
    bandwidth = copy_bandwidth()
    print(f"# copy bandwidth {bandwidth / 1e9:.1f} GB/s (fastest numpy copy of 64 MiB, read + write)")
    rows = run(args.only or sections(), quick=args.quick, repeats=args.repeats, bandwidth=bandwidth)
    pass_shares(rows)
    print_table(rows)
    result = dict(
        date=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        quick=args.quick,
        repeats=args.repeats,
        machine=machine,
        bandwidth_gbs=bandwidth / 1e9,
        bandwidth_method="fastest of 7 numpy copies of 64 MiB, read + write",
        sections=args.only or sections(),
        load_average={"start": load_start, "end": list(os.getloadavg())},
        rows=rows,
    )
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            wr = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["section"])
            wr.writeheader()
            wr.writerows(rows)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    if args.md:
        args.md.parent.mkdir(parents=True, exist_ok=True)
        args.md.write_text(markdown(result) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
