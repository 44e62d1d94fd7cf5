"""The report's record and its files: ``report.csv``, ``report.json``, ``report.md``, ``pareto.png``.

:class:`Report` holds what :func:`jaxfx.report.run_report` measured; :func:`write_report`
writes it (the PNG is skipped, with a note in ``report.md``, when matplotlib is missing;
docs/design.md#reports).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
from pathlib import Path
from typing import Any

from jaxfx.report.machine import load_note, machine_line

__all__ = ["Report", "write_report"]


@dataclasses.dataclass
class Report:
    """What :func:`run_report` measured.

    Attributes:
      rows: one dict per configuration and scene (``label``, ``estimator``, ``samples``,
        ``half_resolution``, ``denoise``, ``params``, ``scene``, ``rmse``, ``mae``, ``bias``,
        ``ms``, ``compile_s``).
      summary: one dict per configuration: the errors averaged over scenes, ``ms`` and
        ``pareto`` (on the front of mean RMSE against ms).
      truth_curve: the ground truth's own cost: per rays-per-pixel count ``spp``, ``stderr``
        (mean standard error), ``rmse_vs_reference`` and ``trace_ms``.
      meta: sizes, batch size, timing method, machine.
    """

    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    truth_curve: list[dict[str, Any]]
    meta: dict[str, Any]


CSV_FIELDS = (
    "label", "estimator", "samples", "half_resolution", "denoise", "params", "scene", "width", "height",
    "rmse", "mae", "bias", "ms", "compile_s", "pareto", "truth_spp", "truth_stderr", "reach",
)  # fmt: skip


def _load_text(load: dict[str, Any] | None, machine: dict[str, Any]) -> str:
    note = load_note(load, int(machine.get("cores_usable") or machine.get("cores") or 1))
    return f" {note[0].upper()}{note[1:]}." if note else ""


def _markdown(report: Report, *, png_note: str = "") -> str:
    """``report.md``: the machine, the timing method, the per-configuration summary (Pareto
    points in bold, marked ``*``), the per-scene table and the ground truth's curve."""
    m = report.meta
    lines = [
        "# jaxfx report: AO error against time per frame",
        "",
        f"Machine: {machine_line(m['machine'])}." + _load_text(m.get("load_average"), m["machine"]),
        "",
        f"Scenes: {', '.join(m['scenes'])} (errors at {m['error_size']}; masked to hit pixels, against "
        f"ray-traced ground truth). Timing: {m['time_note']}. Run {m['date']}{', --quick' if m['quick'] else ''}.",
        "",
        *([f"{m['truth_note'][0].upper()}{m['truth_note'][1:]}.", ""] if m.get("truth_note") else []),
        f"{m['fitted_note'][0].upper()}{m['fitted_note'][1:]}.",
        "",
        *([f"{m['denoiser_note'][0].upper()}{m['denoiser_note'][1:]}.", ""] if m.get("denoiser_note") else []),
    ]
    if png_note:
        lines += [png_note, ""]
    lines += [
        "## Configurations (mean over scenes; `*` = Pareto-optimal in RMSE against ms)",
        "",
        "| | estimator | spp | resolution | denoise | params | RMSE | MAE | bias | ms/frame | compile s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in sorted(report.summary, key=lambda s: s["ms"]):
        b = "**" if s["pareto"] else ""
        lines.append(
            f"| {'*' if s['pareto'] else ''} | {b}{s['estimator']}{b} | {s['samples']} | "
            f"{'half' if s['half_resolution'] else 'full'} | {s['denoise']} | {s['params']} | {b}{s['rmse']:.4f}{b} | "
            f"{s['mae']:.4f} | {s['bias']:+.4f} | {s['ms']:.2f} | {s['compile_s']:.1f} |"
        )
    lines += [
        "",
        "## Per scene",
        "",
        "| scene | configuration | RMSE | MAE | bias | truth stderr | reach D |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in report.rows:
        d = r.get("reach")
        lines.append(
            f"| {r['scene']} | {r['label']} | {r['rmse']:.4f} | {r['mae']:.4f} | {r['bias']:+.4f} | "
            f"{r['truth_stderr']:.4f} | {'-' if d is None else f'{d:.4g}'} |"
        )
    lines += [
        "",
        "## The ground truth's own cost",
        "",
        "Ray-traced AO against rays per pixel: its mean standard error, its RMSE against a "
        f"{report.truth_curve[0]['reference_spp'] if report.truth_curve else '-'}-ray reference, "
        "and the trace time of one frame.",
        "",
        "| scene | rays/px | mean stderr | RMSE vs reference | trace ms | frame |",
        "|---|---|---|---|---|---|",
    ]
    for c in report.truth_curve:
        lines.append(
            f"| {c['scene']} | {c['spp']} | {c['stderr']:.4f} | {c['rmse_vs_reference']:.4f} | {c['trace_ms']:.1f} | "
            f"{c['shape'][1]}x{c['shape'][0]} |"
        )
    return "\n".join(lines) + "\n"


def _pareto_png(report: Report) -> bytes | None:
    """The Pareto plot as PNG bytes, or None when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.5), gridspec_kw={"width_ratios": [2, 1]})
    ests = sorted({s["estimator"] for s in report.summary})
    colours = plt.get_cmap("tab10")
    for i, e in enumerate(ests):
        for kind, marker in (("default", "o"), ("fitted", "*")):
            pts = [s for s in report.summary if s["estimator"] == e and s["params"] == kind]
            if pts:
                ax.scatter(
                    [s["ms"] for s in pts],
                    [s["rmse"] for s in pts],
                    color=colours(i),
                    marker=marker,
                    s=30 if marker == "o" else 90,
                    label=f"{e} ({kind})",
                    alpha=0.8,
                )
    front = sorted((s for s in report.summary if s["pareto"]), key=lambda s: s["ms"])
    if front:
        ax.step([s["ms"] for s in front], [s["rmse"] for s in front], where="post", color="k", lw=1, label="front")
    ax.set_xscale("log")
    ax.set_xlabel(f"ms per frame ({report.meta['time_shape'][1]}x{report.meta['time_shape'][0]}, batch 1)")
    ax.set_ylabel("masked RMSE vs ray-traced AO (mean over scenes)")
    ax.set_title("SSAO configurations: error against time")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    if report.truth_curve:
        c = report.truth_curve
        ax2.plot([x["trace_ms"] for x in c], [x["rmse_vs_reference"] for x in c], "o-", label="RMSE vs reference")
        ax2.plot([x["trace_ms"] for x in c], [x["stderr"] for x in c], "s--", label="mean stderr")
        for x in c:
            ax2.annotate(f"{x['spp']}", (x["trace_ms"], x["rmse_vs_reference"]), fontsize=7)
        ax2.set_xscale("log")
        ax2.set_yscale("log")
        ax2.set_xlabel(f"trace ms ({c[0]['shape'][1]}x{c[0]['shape'][0]}), labels: rays/px")
        ax2.set_title("ground truth's own cost")
        ax2.legend(fontsize=7)
        ax2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def write_report(report: Report, out: str | os.PathLike) -> dict[str, Path | None]:
    """Write ``report.csv``, ``report.json``, ``report.md`` and ``pareto.png`` into ``out``.

    Args:
      report: from :func:`run_report`.
      out: folder (created).

    Returns:
      dict: file name -> path written (``pareto.png`` -> None when matplotlib is missing;
      ``report.md`` then says the PNG was skipped).
    """
    from jaxfx.io import atomic_write

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path | None] = {}
    buf = io.StringIO()
    wr = csv.DictWriter(buf, fieldnames=list(CSV_FIELDS), extrasaction="ignore")
    wr.writeheader()
    wr.writerows(report.rows)
    atomic_write(out / "report.csv", lambda f: f.write(buf.getvalue().encode()))
    written["report.csv"] = out / "report.csv"
    doc = {"meta": report.meta, "summary": report.summary, "rows": report.rows, "truth_curve": report.truth_curve}
    atomic_write(out / "report.json", lambda f: f.write((json.dumps(doc, indent=1) + "\n").encode()))
    written["report.json"] = out / "report.json"
    png = _pareto_png(report)
    if png is None:
        note = "pareto.png skipped: matplotlib is not installed (pip install matplotlib)."
        written["pareto.png"] = None
    else:
        atomic_write(out / "pareto.png", lambda f: f.write(png))
        written["pareto.png"] = out / "pareto.png"
        note = "![error against time](pareto.png)"
    md = _markdown(report, png_note=note)
    atomic_write(out / "report.md", lambda f: f.write(md.encode()))
    written["report.md"] = out / "report.md"
    return written


# ---------------------------------------------------------------------------- CLI
