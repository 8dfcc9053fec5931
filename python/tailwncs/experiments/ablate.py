"""``tailwncs ablate``: which differences between the paper as written and the authors' scripts
decide the paper's headline (Full below V1).

From each setting (``paper``, ``authors``; see :mod:`.settings`) every factor is switched alone
to the other setting's value; Full and V1 are simulated at M = 6 and M = 21. ``ablation.csv``
has one row per (direction, factor, M) with both methods' total, stability and control costs
(95% CI) and the Full/V1 total-cost ratio; ``fig_ablation.png`` plots the ratios on a log axis
with lines at 1 and at the paper's 0.85 (M = 6) and 0.78 (M = 21); ``report.md`` names the
factors that decide the ranking. Results are stored per cell and reused, so an interrupted run
resumes where it stopped.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from .executors import session
from .settings import FACTORS, SETTING_TITLE, check_experiment_args, switch_overrides
from .sweep import rows_by_method_m, sweep

ABLATION_M = (6, 21)
METHODS = ("Full", "V1")
PAPER_RATIO = {6: 0.85, 21: 0.78}
DIRECTIONS = {"paper": "authors", "authors": "paper"}
CSV_COLUMNS = [
    "base",
    "factor",
    "num_systems",
    "runs",
    *(f"{m}_{k}{ci}" for m in METHODS for k in ("total", "stability", "control") for ci in ("", "_ci95")),
    "ratio",
    "ratio_ci95",
    "log_ratio_change",
    "flips_ranking",
]


def _cells(bases: tuple[str, ...]) -> list[tuple[str, str]]:
    """(base setting, switched factor or "" for the base itself)."""
    return [(b, "") for b in bases] + [(b, f) for b in bases for f in FACTORS]


def ratio_ci(full: dict[str, Any], v1: dict[str, Any]) -> tuple[float, float]:
    """Full/V1 total-cost ratio and its 95% CI half-width (delta method on independent means)."""
    a, b = float(full["total_cost"]), float(v1["total_cost"])
    ca, cb = float(full["total_cost_ci95"]), float(v1["total_cost_ci95"])
    r = a / b
    return r, abs(r) * math.sqrt((ca / a) ** 2 + (cb / b) ** 2)


def ablate(
    out: Path,
    quick: bool = False,
    runs: int | None = None,
    seed: int = 0,
    horizon: int = 1000,
    executor: str = "local",
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Run the one-factor ablation into ``out`` (on the ``local`` or ``ray`` executor); returns the
    rows of ``ablation.csv``."""
    check_experiment_args(runs, horizon, seed, executor)
    import matplotlib

    matplotlib.use("Agg")
    t0 = time.time()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = runs or (4 if quick else 20)
    rows: dict[tuple[str, str, int, str], dict[str, Any]] = {}
    # Each (setting, switched factor) is a sweep over M of Full and V1 on the sweep machinery, all on
    # one executor session (one Ray instance for the 32 sweeps).
    with session(executor, address):
        for base, factor in _cells(("paper", "authors")):
            fields, system = switch_overrides(base, (factor,) if factor else ())
            spec = {
                "base": base,
                "methods": list(METHODS),
                "runs": runs,
                "horizon": horizon,
                "seed": seed,
                "chunk_runs": runs,
                "scenario": fields,
                "system": system,
                "axes": {"num_systems": list(ABLATION_M)},
            }
            name = base if not factor else f"{base}-{factor}"
            table = sweep(spec, out / "cells" / name, executor, address)
            for (meth, m), row in rows_by_method_m(table).items():
                rows[(base, factor, m, meth)] = row
    table = _table(rows, runs)
    _write_csv(out / "ablation.csv", table)
    fig = _figure(out, table)
    _report(out, table, fig, runs, horizon, quick, time.time() - t0)
    return table


def _table(rows: dict, runs: int) -> list[dict[str, Any]]:
    table = []
    for base in DIRECTIONS:
        for m in ABLATION_M:
            r0, _ = ratio_ci(rows[(base, "", m, "Full")], rows[(base, "", m, "V1")])
            for factor in ("", *FACTORS):
                full, v1 = rows[(base, factor, m, "Full")], rows[(base, factor, m, "V1")]
                r, rci = ratio_ci(full, v1)
                row: dict[str, Any] = {"base": base, "factor": factor or "(none)", "num_systems": m, "runs": runs}
                for name, res in (("Full", full), ("V1", v1)):
                    for k, col in (
                        ("total", "total_cost"),
                        ("stability", "stability_cost"),
                        ("control", "control_cost"),
                    ):
                        row[f"{name}_{k}"] = float(res[col])
                        row[f"{name}_{k}_ci95"] = float(res[f"{col}_ci95"])
                row["ratio"], row["ratio_ci95"] = r, rci
                row["log_ratio_change"] = math.log(r) - math.log(r0) if r > 0 and r0 > 0 else math.nan
                # A reversal counts only when the switched ratio's CI excludes 1.
                row["flips_ranking"] = bool(factor) and (r < 1) != (r0 < 1) and abs(r - 1) > rci
                table.append(row)
    return table


def _write_csv(path: Path, table: list[dict[str, Any]]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        w.writeheader()
        w.writerows(table)
    tmp.replace(path)


def _figure(out: Path, table: list[dict[str, Any]]) -> str:
    import matplotlib.pyplot as plt

    labels = ["(none)", *FACTORS]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    for ax, base in zip(axes, DIRECTIONS, strict=True):
        y = np.arange(len(labels))
        for j, (m, marker) in enumerate(zip(ABLATION_M, "os", strict=True)):
            rs = {r["factor"]: r for r in table if r["base"] == base and r["num_systems"] == m}
            ratio = np.array([rs[f]["ratio"] for f in labels])
            ci = np.array([rs[f]["ratio_ci95"] for f in labels])
            lo = np.clip(ratio - ci, ratio * 0.05, None)
            ax.errorbar(
                ratio,
                y + (j - 0.5) * 0.3,
                xerr=[ratio - lo, ci],
                fmt=marker,
                capsize=2,
                label=f"M = {m}",
            )
        ax.axvline(1.0, color="k", lw=1)
        for m, pr in PAPER_RATIO.items():
            ax.axvline(pr, color="tab:red", ls="--", lw=0.8)
            ax.text(pr, -0.6, f"paper M={m}", rotation=90, fontsize=7, color="tab:red", va="bottom", ha="right")
        ax.set_xscale("log")
        ax.set_yticks(y)
        ax.set_yticklabels(["base setting" if f == "(none)" else f for f in labels], fontsize=8)
        other = DIRECTIONS[base]
        ax.set_title(f"from the {base} setting, one factor switched to the {other}'", fontsize=9)
        ax.set_xlabel("Full / V1 total cost (95% CI)")
        ax.grid(alpha=0.3, which="both", axis="x")
        ax.legend(fontsize=8)
    axes[0].invert_yaxis()  # shared y: once for both
    fig.tight_layout()
    name = "fig_ablation.png"
    fig.savefig(out / name, dpi=150)
    plt.close(fig)
    return name


def deciding_factors(table: list[dict[str, Any]], base: str, m: int) -> list[dict[str, Any]]:
    """Factors of ``base`` at ``m`` ordered by how far switching them alone moves log(Full/V1)."""
    rows = [r for r in table if r["base"] == base and r["num_systems"] == m and r["factor"] != "(none)"]
    return sorted(rows, key=lambda r: -abs(r["log_ratio_change"]) if math.isfinite(r["log_ratio_change"]) else 0)


def report_section(table: list[dict[str, Any]], fig: str | None = None) -> list[str]:
    """The ablation section of a ``report.md``: the table and the factors that decide the ranking."""
    lines = ["## What decides Full vs V1: one-factor ablation", ""]
    lines += [
        "From each setting, one factor at a time is switched to the other setting's value; Full and V1 are "
        "rerun with everything else unchanged. Ratio = Full's total cost / V1's (below 1: Full wins, as the "
        "paper reports: 0.85 at M = 6, 0.78 at M = 21). Change = log(ratio) - log(base ratio).",
        "",
    ]
    for base, other in DIRECTIONS.items():
        lines += [
            f"### From the {SETTING_TITLE[base]}, each factor switched to the {SETTING_TITLE[other]}",
            "",
            "| factor | M | Full total (CI) | V1 total (CI) | Full/V1 (CI) | change of log ratio | ranking flips |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in table:
            if r["base"] != base:
                continue
            label = "base setting" if r["factor"] == "(none)" else f"{r['factor']}: {FACTORS[r['factor']].label}"
            lines.append(
                f"| {label} | {r['num_systems']} | {_f(r['Full_total'])} ({_f(r['Full_total_ci95'])}) | "
                f"{_f(r['V1_total'])} ({_f(r['V1_total_ci95'])}) | {_f(r['ratio'])} ({_f(r['ratio_ci95'])}) | "
                f"{_f(r['log_ratio_change'])} | {'yes' if r['flips_ranking'] else ''} |"
            )
        lines.append("")
        for m in ABLATION_M:
            base_r = next(r for r in table if r["base"] == base and r["num_systems"] == m and r["factor"] == "(none)")
            ranked = deciding_factors(table, base, m)
            flips = [r["factor"] for r in ranked if r["flips_ranking"]]
            top = ", ".join(f"{r['factor']} ({_f(r['log_ratio_change'])})" for r in ranked[:3])
            verdict = "Full wins" if base_r["ratio"] < 1 else "V1 wins"
            how = "; ".join(
                f"{r['factor']}: Full {_f(base_r['Full_total'])} -> {_f(r['Full_total'])}, "
                f"V1 {_f(base_r['V1_total'])} -> {_f(r['V1_total'])}"
                for r in ranked
                if r["flips_ranking"]
            )
            lines.append(
                f"- M = {m}, {base} setting: Full/V1 = {_f(base_r['ratio'])} ({verdict}). Largest moves of "
                f"log(Full/V1) when switched alone: {top}. "
                + (
                    f"Switching {', '.join(flips)} alone reverses the ranking beyond its 95% CI ({how})."
                    if flips
                    else "No single factor reverses the ranking beyond its 95% CI."
                )
            )
        lines.append("")
    if fig:
        lines += [f"![ablation]({fig})", ""]
    return lines


def _report(
    out: Path, table: list[dict[str, Any]], fig: str, runs: int, horizon: int, quick: bool, secs: float
) -> None:
    lines = ["# tailwncs one-factor ablation: paper as written vs the authors' scripts", ""]
    lines += [
        f"{'Quick run' if quick else 'Run'}: {runs} runs x {horizon} slots per cell, M in {list(ABLATION_M)}, "
        f"{secs:.0f} s. Cells in `cells/`, the table in `ablation.csv`.",
        "",
    ]
    lines += report_section(table, fig)
    (out / "report.md").write_text("\n".join(lines) + "\n")


def _f(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(float(x)) else f"{float(x):.3g}"
