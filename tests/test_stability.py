"""The stability cases of scripts/stability.py at small sizes: finite outputs, finite gradients
and the deviation from each case's expected value (closed forms, unit-scale results, the
documented border value; see docs/stability.md).

Cases failing today for a known cause are ``xfail(strict=True)`` with that cause, so the mark
flips when the fix lands. The SSAO cases run gtao alone (one compiled program, shared by every
case of the same frame size) to stay inside the suite's time budget, and the bilateral's
underflow and 1e6 depth-step cases are left to tests/effects/test_bilateral.py
(``test_underflow_falls_back_to_the_centre``, ``test_huge_depth_differences_keep_the_edge``);
the script runs every case with all five estimators. The ill-conditioned fits run four of the
script's nine cases (the fit layer's own tests, tests/test_fit.py, cover the rest).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))

import stability  # noqa: E402

SIZE = 8
stability.SSAO_ESTIMATORS = ("gtao",)  # the others' extremes: tests/effects/test_ssao.py

KNOWN: dict[str, str] = {}  # case name -> the known cause, for cases that fail today (none)

SUITE = (
    "depth x0.0001, radius x0.0001",
    "depth x1e+06, radius x1e+06",
    "near/far 1e7 (1e-3..1e4)",
    "sky beside geometry",
    "1x1 frame",
    "sigma -> 0",
    "sigma 1e6, radius 7",
    "sigma 1e6, default radius",
    "depth span 1e19:1",
    "values and sigmas near float max",
    "zero-length normals",
    "denormal normals",
    "non-unit normals",
    "uv far outside [0, 1]",
    "NaN / inf uv",
    "LOD of tiny derivatives",
    "spread 1",
    "spread 64",
    "huge uv derivatives",
    "1-texel shape",
    "empty mask",
    "full mask",
    "fit: scene x1e4",
    "fit: NaN pixels in the truth",
    "fit: truth all 1",
    "fit: one field with influence",
)
FIT_SIZE = 32
"""The fit cases' frame: 32x32 as in tests/test_fit.py (the same fit structure - hemisphere,
4 samples, one float32 frame - so the compiled programs are shared when both files run)."""

CASES = {c.name: c for c in stability.cases()}


def _param(name):
    marks = [pytest.mark.xfail(strict=True, reason=KNOWN[name])] if name in KNOWN else []
    return pytest.param(name, marks=marks, id=name)


def test_suite_names_exist():
    assert set(SUITE) <= set(CASES), set(SUITE) - set(CASES)


@pytest.mark.parametrize("name", [_param(n) for n in SUITE])
def test_case(name):
    case = CASES[name]
    if name == "sigma 1e6, default radius":
        # a fixed default radius finishes in seconds (imports and compile included); the unbounded
        # one ran for minutes: 60 s tells them apart even on a loaded 2-core machine, where 8 s
        # (this guard's earlier value) timed out under a load average of ~10
        out = stability.blur_sigma_huge_default(SIZE, limit_s=60.0)
        r = stability.Result(
            case.group,
            name,
            "",
            stability.all_finite(out.outputs),
            None,
            out.deviation,
            out.tol,
            out.expected,
            out.note,
            0.0,
        )
    else:
        r = stability.evaluate(case, FIT_SIZE if case.group == "fit" else SIZE)
    assert not r.error, r.error
    assert r.finite_outputs, f"{name}: non-finite outputs"
    assert r.finite_grads is not False, f"{name}: non-finite gradients"
    if r.tol is not None and r.deviation is not None:
        assert r.deviation <= r.tol, f"{name}: deviation {r.deviation:.3g} > {r.tol:.3g} ({r.expected}); {r.note}"
    assert r.passed
