"""Where a benchmark row's time goes: wall time per XLA thunk (fusion, sort, gather, ...).

Runs the rows of a ``scripts/bench.py`` section whose ``group name`` contains the given text,
each once to compile, then ``--calls`` more under :func:`jax.profiler.trace`, and prints for
each the thunks that took longest (summed over the calls, per call), with how often each ran.
This is how the BVH's argsort, its level-axis reduction and its packing fusions were found
(docs/performance.md#ray-tracing); match a thunk's name in the compiled HLO
(``jax.jit(f).lower(...).compile().as_text()``) to see what it computes.

    python scripts/profile_thunks.py scene "occlusion 101568" [--quick] [--top 25] [--calls 3] [--hlo]

``--hlo`` also dumps the compiled programs and prints each fusion's output elements and its
time per element: a loop fusion at several times its neighbours' nanoseconds per element is
one XLA:CPU could not vectorise or recomputes a producer in (how the slow loops of
docs/performance.md#the-whole-frame were found).
"""

from __future__ import annotations

import argparse
import collections
import glob
import math
import os
import re
import sys
import tempfile
from pathlib import Path

_DUMP = None
if "--hlo" in sys.argv:  # before JAX starts its backend, which reads XLA_FLAGS once
    _DUMP = tempfile.mkdtemp(prefix="jaxfx-hlo-")
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_dump_to={_DUMP}".strip()

import jax  # noqa: E402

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


def fusion_elements(hlo_text: str) -> dict[str, int]:
    """Output elements of every fusion (and other instruction with an array result) of a
    compiled HLO module's text, by instruction name."""
    out = {}
    for m in re.finditer(r"^\s+(?:ROOT )?%([\w.\-]+) = \w+\[([\d,]*)\]", hlo_text, re.M):
        out[m.group(1)] = math.prod(int(d) for d in m.group(2).split(",") if d)
    return out


def dumped_elements(names: list[str]) -> dict[str, int]:
    """:func:`fusion_elements` of the dumped module (``--hlo``) that defines most of ``names``."""
    best: dict[str, int] = {}
    for f in glob.glob(f"{_DUMP}/*after_optimizations.txt"):
        elems = fusion_elements(Path(f).read_text())
        if sum(n in elems for n in names) > sum(n in best for n in names):
            best = elems
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("section", choices=sections())
    ap.add_argument("match", help="text in the row's 'group name'")
    ap.add_argument("--quick", action="store_true", help="the section's quick sizes")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--calls", type=int, default=3)
    ap.add_argument("--hlo", action="store_true", help="also each fusion's elements and ns per element")
    args = ap.parse_args(argv)
    picked = [c for c in section_cases(args.section, args.quick) if args.match in f"{c.group} {c.name}"]
    if not picked:
        print(f"no row of section {args.section} matches {args.match!r}", file=sys.stderr)
        return 2
    for case in picked:
        print(f"# {case.group} | {case.name}")
        rows = thunk_times(case.fn, args.calls)[: args.top]
        elems = dumped_elements([r[0] for r in rows]) if _DUMP else {}
        for name, ms, runs in rows:
            n = elems.get(name)
            per = f"{n:10d} el {ms * 1e6 / (n * max(runs, 1)):7.2f} ns/el  " if n else ""
            print(f"{ms:10.2f} ms  x{runs:5d}  {per}{name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
