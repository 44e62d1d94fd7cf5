"""Where a benchmark row's time goes: wall time per XLA thunk (fusion, sort, gather, ...).

Runs the rows of a ``scripts/bench.py`` section whose ``group name`` contains the given text,
each once to compile, then ``--calls`` more under :func:`jax.profiler.trace`, and prints for
each the thunks that took longest (summed over the calls, per call), with how often each ran.
This is how the BVH's argsort, its level-axis reduction and its packing fusions were found
(docs/performance.md#ray-tracing); match a thunk's name in the compiled HLO
(``jax.jit(f).lower(...).compile().as_text()``) to see what it computes.

    python scripts/profile_thunks.py scene "occlusion 101568" [--quick] [--top 25] [--calls 3]
"""

from __future__ import annotations

import argparse
import collections
import glob
import sys
import tempfile
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench import section_cases, sections  # noqa: E402
from benchlib import block  # noqa: E402


def thunk_times(fn, calls: int = 3) -> list[tuple[str, float, int]]:
    """``(thunk name, ms per call, runs per call)`` of ``fn()`` (compiled and run once first),
    longest first, from a :func:`jax.profiler.trace` of ``calls`` calls read back with
    :class:`jax.profiler.ProfileData`. Names include the executor's own events
    (``ThunkExecutor::Execute``: the whole program or a control-flow body)."""
    block(fn())
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d):
            for _ in range(calls):
                block(fn())
        (path,) = glob.glob(f"{d}/**/*.xplane.pb", recursive=True)
        data = jax.profiler.ProfileData.from_file(path)
    total: collections.Counter[str] = collections.Counter()
    count: collections.Counter[str] = collections.Counter()
    for plane in data.planes:
        if not plane.name.startswith("/host:CPU"):
            continue
        for line in plane.lines:
            if line.name == "python":  # Python frames: the caller, not the program
                continue
            for ev in line.events:
                total[ev.name] += ev.duration_ns
                count[ev.name] += 1
    return [(name, ns / 1e6 / calls, count[name] // calls) for name, ns in total.most_common()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("section", choices=sections())
    ap.add_argument("match", help="text in the row's 'group name'")
    ap.add_argument("--quick", action="store_true", help="the section's quick sizes")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--calls", type=int, default=3)
    args = ap.parse_args(argv)
    picked = [c for c in section_cases(args.section, args.quick) if args.match in f"{c.group} {c.name}"]
    if not picked:
        print(f"no row of section {args.section} matches {args.match!r}", file=sys.stderr)
        return 2
    for case in picked:
        print(f"# {case.group} | {case.name}")
        for name, ms, runs in thunk_times(case.fn, args.calls)[: args.top]:
            print(f"{ms:10.2f} ms  x{runs:5d}  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
