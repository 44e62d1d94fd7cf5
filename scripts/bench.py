"""jaxfx benchmarks against their peers (OpenCV, scipy, dm_pix, plain JAX), in one process.

Usage: ``python scripts/bench.py [--quick] [--only SECTION ...] [--csv FILE]``

Every ``scripts/bench_<section>.py`` contributes ``cases(quick)``; all rows are timed here and
printed as one table: median time per call after a warm-up (compile) call, the first call's
time apart, throughput, and the ratio to the group's reference peer (ratio < 1: faster than
the peer). The rows of one group are timed interleaved (``benchlib.time_interleaved``), so a
slow phase of the machine slows them all and their ratios hold. The machine is shared and noisy: compare ratios inside
one run, not absolute times across runs. Run with tcmalloc for realistic numbers
(docs/performance.md#allocator): ``LD_PRELOAD=$(ls /usr/lib/*/libtcmalloc_minimal.so.4) python scripts/bench.py``.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from benchlib import time_interleaved  # noqa: E402


def sections() -> list[str]:
    return sorted(p.stem[len("bench_") :] for p in HERE.glob("bench_*.py"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes and fewer cases")
    ap.add_argument("--only", nargs="*", default=None, help=f"sections to run, from {sections()}")
    ap.add_argument(
        "--repeats", type=int, default=7, help="rounds of interleaved timing per group (3 calls per row each)"
    )
    ap.add_argument("--csv", type=Path, default=None, help="also write the rows as CSV")
    args = ap.parse_args(argv)
    import jax

    alloc = "tcmalloc" if "tcmalloc" in os.environ.get("LD_PRELOAD", "") else "glibc malloc"
    print(f"# jax {jax.__version__}, backend {jax.default_backend()}, {os.cpu_count()} cpus, allocator: {alloc}")
    rows = []
    for name in args.only or sections():
        mod = importlib.import_module(f"bench_{name}")
        cases = mod.cases(args.quick)
        ref_time: dict[str, float] = {}
        timed = []
        groups: dict[str, list] = {}
        for case in cases:
            groups.setdefault(case.group, []).append(case)
        for group in groups.values():  # a group's rows interleaved: their ratios share phases
            for case, res in zip(group, time_interleaved([c.fn for c in group], rounds=args.repeats), strict=False):
                if isinstance(res, BaseException):
                    print(f"  ! {case.group} / {case.name}: {type(res).__name__}: {res}", file=sys.stderr)
                    continue
                first, med = res
                timed.append((case, first, med))
                if case.reference:
                    ref_time[case.group] = med
        for case, first, med in timed:
            ratio = med / ref_time[case.group] if case.group in ref_time else float("nan")
            thr = f"{case.work / med:.1f} {case.unit}/s" if case.work else ""
            rows.append(
                dict(
                    section=name,
                    group=case.group,
                    name=case.name,
                    median_ms=med * 1e3,
                    first_ms=first * 1e3,
                    throughput=thr,
                    ratio=ratio,
                    note=case.note,
                )
            )
    width = max((len(r["group"]) for r in rows), default=10)
    print(f"{'group':<{width}}  {'impl':<28} {'median ms':>10} {'first ms':>10} {'ratio':>7}  throughput")
    last = None
    for r in rows:
        g = r["group"] if r["group"] != last else ""
        last = r["group"]
        ratio = "" if r["ratio"] != r["ratio"] else f"{r['ratio']:.2f}x"
        print(
            f"{g:<{width}}  {r['name']:<28} {r['median_ms']:>10.2f} {r['first_ms']:>10.1f} {ratio:>7}  "
            f"{r['throughput']} {r['note']}"
        )
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            wr = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["section"])
            wr.writeheader()
            wr.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
