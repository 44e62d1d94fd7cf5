"""Every example runs as is (at a small size set through its environment variables).

They run at XLA's default optimisation level, as users run them (the rest of the suite compiles
at level 0: tests/conftest.py), so the main paths - the pipeline forward, its gradients, a
batch - are also checked as optimised code. The examples run one after another in one fresh
subprocess, each as ``__main__`` with its own ``sys.argv`` (``runpy``), so they share one import
of jax and the programs they have in common (against one process each, two back-to-back pairs:
80 -> 55 s, 86 -> 79 s); each example's output and error are kept apart.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"JAXFX_EXAMPLE_SIZE": "16", "JAXFX_EXAMPLE_FRAMES": "3", "JAXFX_EXAMPLE_STEPS": "2"}
EXAMPLES = [
    ("pipeline_gradients.py", "final loss"),
    ("orbit_batch.py", "frames/s"),
    ("quickstart.py", "pipeline:"),
    ("mipmap_plane.py --width 32 --out {tmp}/plane.png", "wrote"),
]

_DRIVER = """
import contextlib, io, json, runpy, sys, traceback
results = {}
for line in json.loads(sys.argv[1]):
    path, *args = line
    out = io.StringIO()
    sys.argv = [path, *args]
    try:
        with contextlib.redirect_stdout(out):
            runpy.run_path(path, run_name="__main__")
        error = None
    except BaseException:  # SystemExit included: an example that exits is a failure
        error = traceback.format_exc()
    results[path] = {"stdout": out.getvalue(), "error": error}
print(json.dumps(results))
"""


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("examples")
    lines = [name.format(tmp=tmp).split() for name, _ in EXAMPLES]
    lines = [[str(ROOT / "examples" / words[0]), *words[1:]] for words in lines]
    env = {**os.environ, **SMALL, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    flags = [f for f in env.get("XLA_FLAGS", "").split() if f != "--xla_backend_optimization_level=0"]  # conftest's
    env["XLA_FLAGS"] = " ".join(flags)
    proc = subprocess.run(
        [sys.executable, "-c", _DRIVER, json.dumps(lines)], env=env, capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.parametrize("name, expect", EXAMPLES)
def test_example_runs(name, expect, ran):
    result = ran[str(ROOT / "examples" / name.split()[0])]
    assert result["error"] is None, result["error"][-2000:]
    assert expect in result["stdout"]


@pytest.mark.slow
def test_pipeline_gradient_steps_lower_the_loss(ran):
    # the example's docstring: "a few plain gradient steps lower it" (its start had been on a
    # flat part of the loss, where 5 steps moved the radius by 1e-4 and the loss not at all)
    out = ran[str(ROOT / "examples" / "pipeline_gradients.py")]["stdout"]
    first = float(out.split("step 0: loss ")[1].split()[0])
    final = float(out.split("final loss ")[1].split()[0])
    assert final < 0.9 * first, out
