"""Regenerate the README's "Performance and accuracy" section from the committed raw results.

Usage: ``python scripts/update_readme.py [--check]`` rewrites the text between the markers
``<!-- perf-accuracy:start -->`` and ``<!-- perf-accuracy:end -->`` of ``README.md`` (the rest of
the file is kept) from:

- ``docs/bench/report/report.json`` (``jaxfx report``): the Pareto plot beside it, the run's
  scenes, sizes, timing method, machine and load, the Pareto-optimal configurations and the
  ground truth's own cost;
- ``docs/bench/bench.json`` (``scripts/bench.py --json``): the machine, the copy bandwidth and
  load, and each jaxfx row against its group's reference peer with its memory bound;
- ``docs/bench/stability.json`` (``scripts/stability.py``): cases passed per group and the
  failing ones;
- ``jaxfx/data/fitted/*.json`` (``scripts/fit_ssao.py --write``): the fit and held-out RMSE
  before and after each estimator's shipped fit.

Nothing is measured here and nothing is typed by hand: every number comes from those files.
``--check`` writes nothing and exits 1 when the README's section differs from what would be
written (``tests/test_report.py`` checks the same).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
REPORT = ROOT / "docs" / "bench" / "report" / "report.json"
BENCH = ROOT / "docs" / "bench" / "bench.json"
STABILITY = ROOT / "docs" / "bench" / "stability.json"
FITTED = ROOT / "jaxfx" / "data" / "fitted"
START, END = "<!-- perf-accuracy:start -->", "<!-- perf-accuracy:end -->"
FIT_TARGETS = {"crytek": None, "hemisphere": 25.0, "sao": 25.0, "hbao": 25.0, "gtao": 40.0}
"""Held-out RMSE cut targets in % (the targets set for the shipped fits; crytek: improved at all)."""


def _rel(p: Path) -> str:
    return p.resolve().relative_to(ROOT).as_posix()


def machine_line(m: dict[str, Any]) -> str:
    """One line for a machine record (jaxfx.report.machine's and scripts/benchlib.py's)."""
    flags = ",".join(m.get("vector_flags") or []) or "none"
    return (
        f"{m.get('cpu_model', '?')}, {m.get('cores', '?')} logical cores ({m.get('cores_usable', '?')} usable), "
        f"AVX-512 {'yes' if m.get('avx512') else 'no'} (flags: {flags}); jax {m.get('jax', '?')} / jaxlib "
        f"{m.get('jaxlib', '?')}; allocator {m.get('allocator', '?')}; XLA_FLAGS={m.get('xla_flags') or '(none)'}"
    )


def _load(load: Any) -> str:
    """A load record: ``{"start": [1, 5, 15 min], "end": [...]}`` or a list of three."""
    if not load:
        return "load not recorded"
    if isinstance(load, dict):
        return f"load average {load['start'][0]:.1f} at the start, {load['end'][0]:.1f} at the end"
    return f"load average {load[0]:.1f}"


def _load_meaning(load: Any, machine: dict[str, Any]) -> str:
    """What a run's load says about its times (the rule of ``jaxfx.report.load_note``): within one
    of the cores it used, the run had the machine to itself; above, the times are ratios."""
    if not isinstance(load, dict):
        return ""
    cores = int(machine.get("cores_usable") or machine.get("cores") or 1)
    if max(load["start"][0], load["end"][0]) <= cores + 1:
        return ": the run's own threads on otherwise idle cores"
    return ": a shared machine, so times are ratios between configurations"


def _label(s: dict[str, Any]) -> str:
    res = "half res" if s["half_resolution"] else "full res"
    return f"{s['estimator']} {s['samples']} spp, {res}, {s['denoise']}, {s['params']} params"


def report_part(doc: dict[str, Any], png: str) -> list[str]:
    m = doc["meta"]
    ts = m["time_shape"]
    kind = "`jaxfx report --quick`" if m["quick"] else "`jaxfx report`"
    sizes = sorted({f"{r['width']}x{r['height']}" for r in doc["rows"]})
    err_size = f"{', '.join(sizes)}" if sizes else m["error_size"]
    lines = [
        f"![AO error against time per frame: every configuration of the sweep, the Pareto front drawn]({png})",
        "",
        f"*{kind} ([docs/bench/report/report.md](docs/bench/report/report.md); raw: report.csv, report.json): "
        f"masked RMSE against ray-traced AO bounded at each scene's reach, mean over "
        f"{', '.join(m['scenes'])} (errors at {err_size}), against time per frame at {ts[1]}x{ts[0]} "
        f"(batch {m['batch_size']}, median of {m['rounds']} interleaved rounds after compilation). "
        f"{len(doc['summary'])} configurations, finished {m['date']}, on {machine_line(m['machine'])}; "
        f"{_load(m.get('load_average'))}{_load_meaning(m.get('load_average'), m['machine'])}.*",
        "",
    ]
    lines[-2] = lines[-2].rstrip("*") + (
        " Fitted params were fitted on some of these scenes; held-out figures are in the fits table below.*"
        if any(s["params"] == "fitted" for s in doc["summary"])
        else "*"
    )
    front = sorted((s for s in doc["summary"] if s["pareto"]), key=lambda s: s["ms"])
    lines += [
        f"Pareto-optimal configurations (no other is both faster and more accurate), {len(front)} of "
        f"{len(doc['summary'])}:",
        "",
        "| configuration | RMSE | MAE | bias | ms per frame |",
        "|---|---|---|---|---|",
    ]
    for s in front:
        lines.append(f"| {_label(s)} | {s['rmse']:.4f} | {s['mae']:.4f} | {s['bias']:+.4f} | {s['ms']:.2f} |")
    curve = doc.get("truth_curve") or []
    if curve:
        c0 = curve[0]
        lines += [
            "",
            f"What the ground truth costs ({c0['scene']} at {c0['shape'][1]}x{c0['shape'][0]}, RMSE against a "
            f"{c0['reference_spp']}-ray reference): "
            + "; ".join(f"{c['spp']} rays/px {c['rmse_vs_reference']:.4f} in {c['trace_ms']:.0f} ms" for c in curve)
            + ".",
        ]
    return lines


def bench_part(doc: dict[str, Any]) -> list[str]:
    lines = [
        f"Benchmarks ([docs/bench/README.md](docs/bench/README.md), raw: [docs/bench/bench.json]"
        f"(docs/bench/bench.json); `scripts/bench.py`): {machine_line(doc['machine'])}; run {doc['date']}, "
        f"{'--quick' if doc['quick'] else 'full sizes'}, {doc['repeats']} interleaved rounds; "
        + (
            "; ".join(f"{', '.join(r['sections'])}: {_load(r.get('load_average'))}" for r in doc["runs"])
            if doc.get("runs")
            else _load(doc.get("load_average"))
        )
        + f". Copy bandwidth {doc['bandwidth_gbs']:.1f} GB/s (median over the runs). Ratio < 1: faster than the "
        "peer; % of bound: the least bytes moved at the copy rate, over the measured time.",
        "",
        "| case | jaxfx | ms | peer | peer ms | ratio | % of bound |",
        "|---|---|---|---|---|---|---|",
    ]
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in doc["rows"]:
        groups.setdefault(r["group"], []).append(r)
    for g, rows in groups.items():
        ref = next((r for r in rows if r.get("ratio") is not None and abs(r["ratio"] - 1.0) < 1e-12), None)
        mine = [r for r in rows if r["name"].startswith("jaxfx") and r is not ref]
        if ref is None and not mine:
            continue
        for r in mine or rows[:1]:
            bound = "" if r.get("bound_pct") is None else f"{r['bound_pct']:.0f}"
            ratio = "" if r.get("ratio") is None or ref is None else f"{r['ratio']:.2f}x"
            peer, peer_ms = ("-", "") if ref is None else (ref["name"], f"{ref['median_ms']:.2f}")
            lines.append(f"| {g} | {r['name']} | {r['median_ms']:.2f} | {peer} | {peer_ms} | {ratio} | {bound} |")
    return lines


def stability_part(doc: dict[str, Any]) -> list[str]:
    res = doc["results"]
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in res:
        groups.setdefault(r["group"], []).append(r)
    passed = sum(r["passed"] for r in res)
    lines = [
        f"Stability on stiff and extreme inputs ([docs/stability.md](docs/stability.md), raw: "
        f"[docs/bench/stability.json](docs/bench/stability.json); `scripts/stability.py`, frames "
        f"{doc['size']}x{doc['size']}): {passed} of {len(res)} cases pass (finite outputs and gradients, worst "
        "deviation within tolerance, or a clear failure where one is the expected answer).",
        "",
        "| group | pass | failing cases |",
        "|---|---|---|",
    ]
    for g, rows in groups.items():
        bad = [r["name"] for r in rows if not r["passed"]]
        lines.append(f"| {g} | {sum(r['passed'] for r in rows)} of {len(rows)} | {', '.join(bad) or '-'} |")
    return lines


def fits_part(files: list[Path]) -> list[str]:
    lines = [
        "Shipped fits ([jaxfx/data/fitted/](jaxfx/data/fitted/README.md); masked RMSE against ray-traced AO "
        "bounded at the reach, before = published defaults at the same reach, after = the shipped params):",
        "",
        "| estimator | fit scenes before -> after | held-out before -> after | held-out cut | target | steps |",
        "|---|---|---|---|---|---|",
    ]
    denoisers = []
    for f in files:
        d = json.loads(f.read_text())
        fit = d.get("fit") or {}
        e = d["estimator"]
        if f.stem != e:  # a denoiser fit (fitted:<estimator>_<denoiser>): its own table below
            denoisers.append((f.stem.removeprefix(e + "_"), e, fit))
            continue
        hb, ha = fit.get("holdout_before"), fit.get("holdout_after")
        cut = None if not hb or ha is None else 100.0 * (1.0 - ha / hb)
        t = FIT_TARGETS.get(e)
        if cut is None:
            verdict = "-"
        elif t is None:
            verdict = f"improved: {'met' if cut > 0 else 'not met'}"
        else:
            verdict = f">= {t:.0f}%: {'met' if cut >= t else 'not met'}"
        before, after = fit.get("loss_before"), fit.get("loss_after")
        fit_cell = "-" if before is None or after is None else f"{before:.4f} -> {after:.4f}"
        lines.append(
            f"| {e} | {fit_cell} | "
            + ("- | - | " if cut is None else f"{hb:.4f} -> {ha:.4f} | {cut:.1f}% | ")
            + f"{verdict} | {fit.get('steps', '-')} |"
        )
    if denoisers:
        lines += [
            "",
            "Shipped denoiser fits (the denoiser's weights fitted on the estimator's low-sample output; before ="
            " the denoiser's start: the fixed Gaussian's weights for the kernel, its sigma with the default edge"
            " stopping for the bilateral; the table against every"
            " baseline at the same tap count is in the fitted README):",
            "",
            "| denoiser | estimator, samples | taps | fit scenes before -> after | held-out before -> after | steps |",
            "|---|---|---|---|---|---|",
        ]
        for name, e, fit in denoisers:
            hb, ha, before, after = (
                fit.get(k) for k in ("holdout_before", "holdout_after", "loss_before", "loss_after")
            )
            taps = "-" if fit.get("radius") is None else 2 * int(fit["radius"]) + 1
            lines.append(
                f"| {name} | {e}, {fit.get('samples', '-')} | {taps} | "
                + ("-" if before is None or after is None else f"{before:.4f} -> {after:.4f}")
                + " | "
                + ("-" if hb is None or ha is None else f"{hb:.4f} -> {ha:.4f}")
                + f" | {fit.get('steps', '-')} |"
            )
    return lines


def render(root: Path = ROOT) -> str:
    """The section's generated body (between the markers), from the committed raw results."""
    rel = {
        "report": root / REPORT.relative_to(ROOT),
        "bench": root / BENCH.relative_to(ROOT),
        "stability": root / STABILITY.relative_to(ROOT),
    }
    fitted = sorted(
        (root / FITTED.relative_to(ROOT)).glob("*.json"),
        key=lambda p: list(FIT_TARGETS).index(p.stem) if p.stem in FIT_TARGETS else len(FIT_TARGETS),
    )
    sources = [p for p in rel.values() if p.exists()]
    lines = [
        "<!-- generated by scripts/update_readme.py from "
        + ", ".join(p.relative_to(root).as_posix() for p in sources)
        + (", jaxfx/data/fitted/*.json" if fitted else "")
        + "; do not edit -->",
        "",
    ]
    if rel["report"].exists():
        png = (rel["report"].parent / "pareto.png").relative_to(root).as_posix()
        lines += report_part(json.loads(rel["report"].read_text()), png) + [""]
    if fitted:
        lines += fits_part(fitted) + [""]
    if rel["stability"].exists():
        lines += stability_part(json.loads(rel["stability"].read_text())) + [""]
    if rel["bench"].exists():
        lines += bench_part(json.loads(rel["bench"].read_text())) + [""]
    lines += [
        "Per-effect reports: [docs/ssao.md](docs/ssao.md) (every estimator against ray-traced ground truth), "
        "[docs/sdf.md](docs/sdf.md) (magnification quality); why the code is shaped as it is and what was "
        "measured: [docs/performance.md](docs/performance.md). Regenerate this section with "
        "`python scripts/update_readme.py` after rerunning the commands in "
        "[docs/bench/README.md](docs/bench/README.md).",
    ]
    return "\n".join(lines)


def current(readme: Path = README) -> str | None:
    """The README's section body as committed (None without the markers)."""
    text = readme.read_text()
    if START not in text or END not in text:
        return None
    return text.split(START, 1)[1].split(END, 1)[0].strip("\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if the section is out of date")
    args = ap.parse_args(argv)
    body = render()
    if args.check:
        ok = current() == body
        print("README section up to date" if ok else "README section out of date: run python scripts/update_readme.py")
        return 0 if ok else 1
    text = README.read_text()
    if START not in text or END not in text:
        print(f"{_rel(README)} has no {START} / {END} markers", file=sys.stderr)
        return 2
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    README.write_text(f"{head}{START}\n{body}\n{END}{tail}")
    print(f"wrote {_rel(README)} (between {START} and {END})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
