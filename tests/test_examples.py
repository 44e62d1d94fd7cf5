"""Every example runs as is (at a small size set through its environment variables)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"JAXFX_EXAMPLE_SIZE": "16", "JAXFX_EXAMPLE_FRAMES": "3", "JAXFX_EXAMPLE_STEPS": "2"}


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, expect",
    [
        ("pipeline_gradients.py", "final loss"),
        ("orbit_batch.py", "frames/s"),
        ("quickstart.py", "pipeline:"),
        ("mipmap_plane.py --width 32 --out {tmp}/plane.png", "wrote"),
    ],
)
def test_example_runs(name, expect, tmp_path):
    env = {**os.environ, **SMALL, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / name.split()[0]), *name.format(tmp=tmp_path).split()[1:]],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert expect in proc.stdout
