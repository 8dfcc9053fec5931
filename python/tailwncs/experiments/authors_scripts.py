"""The authors' published scripts against ``Scenario.authors``, number by number (issue 21).

The scripts themselves (repository rasikavijithasena/TailBasedControl) were run on this project's
machine by ``tools/authors_scripts/run.py`` (their code unchanged but for the horizon; numpy's
global RNG seeded; ``wandb`` and ``matlab`` stubbed; the policies are MushroomRL eNAC agents with
the weights of ``authors_tail`` and ``authors_classic``). Their numbers and the command of every
process are the package data file ``data/authors_scripts.csv``.

:func:`compare` runs each (variant, M, horizon) of that file here three ways, at the scripts'
horizon: the clean authors' setting ``Scenario.authors(M)``, the scripts' bugs switched on
(``Scenario.authors(M, as_published=variant)``, docs/model.md decision 26), and each bug of that
variant alone, so that a remaining gap can be traced to the bug that moves it. The comparable
quantity is the scripts' ``cal_cost``: state (stability) + control cost averaged over the pooled
(run, slot, system) stage costs; they compute no communication cost.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..scenario import PUBLISHED_FIELDS, PUBLISHED_SCRIPT, PUBLISHED_SCRIPT_FIELDS, Scenario
from ..sim import simulate

__all__ = ["COLUMNS", "bug_switches", "compare", "ratio_lines", "report_lines", "scripts_table", "write_csv"]

#: The variants in the scripts' order (RR.py, the ARIMA scripts, LQR.py, Proposed.py).
VARIANTS = ("V1", "V2", "V3", "V4", "Full")
#: ``as_published / scripts`` inside this band is "within 2x".
BAND = (0.5, 2.0)
COLUMNS = [
    "method",
    "num_systems",
    "horizon",
    "script_runs",
    "script_cost",
    "script_min",
    "script_max",
    "runs",
    "clean",
    "clean_ci95",
    "as_published",
    "as_published_ci95",
    "shared_bugs",
    "ratio",
    "within",
    "largest_bug",
    "largest_bug_cost",
]


def _data_path() -> Path:
    return Path(str(resources.files("tailwncs") / "data" / "authors_scripts.csv"))


def scripts_table(path: str | Path | None = None) -> list[dict[str, Any]]:
    """The data file aggregated per (method, M, horizon): the runs-weighted mean of state +
    control cost over its processes, the processes' smallest and largest value, the runs, and
    the commands; in the order of :data:`VARIANTS`, then M."""
    p = Path(path) if path is not None else _data_path()
    groups: dict[tuple[str, int, int], list[dict[str, str]]] = defaultdict(list)
    with p.open() as fh:
        for r in csv.DictReader(fh):
            groups[(r["method"], int(r["num_systems"]), int(r["horizon"]))].append(r)
    out = []
    for (meth, m, k), rows in groups.items():
        costs = np.array([float(r["state_cost"]) + float(r["control_cost"]) for r in rows])
        runs = np.array([int(r["runs"]) for r in rows])
        out.append(
            {
                "method": meth,
                "num_systems": m,
                "horizon": k,
                "script_runs": int(runs.sum()),
                "script_cost": float((costs * runs).sum() / runs.sum()),
                "script_min": float(costs.min()),
                "script_max": float(costs.max()),
                "processes": len(rows),
                "commands": [r["command"] for r in rows],
                "script": rows[0]["script"],
            }
        )
    out.sort(key=lambda r: (VARIANTS.index(r["method"]), r["num_systems"], r["horizon"]))
    return out


def bug_switches(variant: str) -> dict[str, dict[str, Any]]:
    """The bugs of ``variant``'s script, each as the overrides that switch it on alone from
    ``Scenario.authors(M)`` (scenario fields; ``system`` for per-system ones)."""
    script = PUBLISHED_SCRIPT[variant]
    out: dict[str, dict[str, Any]] = {}
    if variant in ("V2", "V3"):
        out["ARIMA data"] = {"arima_data": PUBLISHED_FIELDS["arima_data"]}
    out["receiver"] = {"receiver": PUBLISHED_FIELDS["receiver"]}
    if variant in ("V4", "Full"):
        out["last system's bound"] = {"last_system_bound": True}
    fields, system = PUBLISHED_SCRIPT_FIELDS[script]
    if "warmup_slots" in fields:
        out["no warm-up"] = dict(fields)
    if "b" in system:
        out["sin(4 x)"] = {"system": dict(system)}
    return out


def _cost(sc: Scenario, method: str, runs: int, horizon: int, seed: int) -> tuple[float, float]:
    """Mean and 95% CI over the non-diverged runs of stability + control cost per system."""
    res = simulate(sc, method, runs=runs, horizon=horizon, seed=seed)
    ok = ~res.diverged
    v = (res.stability_cost + res.control_cost).mean(axis=1)[ok]
    if v.size == 0:
        return math.inf, math.nan
    ci = float(1.96 * v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
    return float(v.mean()), ci


def compare(
    runs: int, seed: int, path: str | Path | None = None, cache: str | Path | None = None
) -> list[dict[str, Any]]:
    """Each row of :func:`scripts_table` beside this package: clean, as published, and each bug
    alone (``bugs``: name -> cost), at the scripts' M and horizon.

    With ``cache`` (a JSON file), rows computed before for the same runs, seed and table are read
    back instead of simulated again (a resumed ``reproduce``), and new ones are written there."""
    table = scripts_table(path)
    cols = ("method", "num_systems", "horizon", "script_runs", "script_cost", "script_min", "script_max")
    key = json.loads(
        json.dumps({"runs": runs, "seed": seed, "rows": [[r[c] for c in cols] for r in table]}, default=_plain)
    )
    if cache is not None:
        cache = Path(cache)
        try:
            stored = json.loads(cache.read_text())
        except (OSError, ValueError):
            stored = None
        if isinstance(stored, dict) and stored.get("key") == key:
            return stored["rows"]
    out = _compare(table, runs, seed)
    if cache is not None:
        tmp = cache.with_name(cache.name + ".tmp")
        tmp.write_text(json.dumps({"key": key, "rows": out}, default=_plain))
        tmp.replace(cache)  # atomic: an interrupted run leaves the old cache or none
    return out


def _plain(x: Any) -> Any:
    """numpy scalars as Python numbers for JSON."""
    return x.item() if isinstance(x, np.generic) else str(x)


def _compare(table: list[dict[str, Any]], runs: int, seed: int) -> list[dict[str, Any]]:
    out = []
    for row in table:
        v, m, k = row["method"], row["num_systems"], row["horizon"]
        clean, clean_ci = _cost(Scenario.authors(m), v, runs, k, seed)
        pub, pub_ci = _cost(Scenario.authors(m, as_published=v), v, runs, k, seed)
        shared = _cost(Scenario.authors(m, as_published=True), v, runs, k, seed)[0]
        bugs = {name: _cost(Scenario.authors(m, **sw), v, runs, k, seed)[0] for name, sw in bug_switches(v).items()}
        theirs = row["script_cost"]
        ratio = pub / theirs
        lo, hi = min(BAND[0] * theirs, row["script_min"]), max(BAND[1] * theirs, row["script_max"])
        # The bug that alone moves the clean setting furthest towards (or past) the scripts.
        largest = max(bugs, key=lambda b: abs(math.log(bugs[b] / clean))) if bugs else ""
        out.append(
            {
                **{c: row[c] for c in ("method", "num_systems", "horizon", "script_runs", "script_cost")},
                "script_min": row["script_min"],
                "script_max": row["script_max"],
                "runs": runs,
                "clean": clean,
                "clean_ci95": clean_ci,
                "as_published": pub,
                "as_published_ci95": pub_ci,
                "shared_bugs": shared,
                "ratio": ratio,
                "within": bool(lo <= pub <= hi),
                "largest_bug": largest,
                "largest_bug_cost": bugs.get(largest, math.nan),
                "bugs": bugs,
                "commands": row["commands"],
            }
        )
    return out


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def _f(x: float) -> str:
    if not math.isfinite(x):
        return str(x)
    return f"{x:.3g}"


def report_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The report's section: the table, then for each row outside the band the difference that
    remains, named and measured."""
    if not rows:
        return ["(no data file of the scripts' numbers)"]
    lines = [
        "The published scripts were run on this machine (`tools/authors_scripts/run.py`: their code unchanged "
        "but for the horizon, numpy's global RNG seeded, `wandb` and `matlab` stubbed, MushroomRL eNAC agents "
        "holding the weights of `authors_tail` and `authors_classic`). Their numbers and the command of every "
        "process are the package file `data/authors_scripts.csv`. The comparable quantity is the scripts' "
        "`cal_cost`: stability + control cost per system and slot (they compute no communication cost). "
        "Here each row runs at the scripts' M and horizon: clean (`Scenario.authors(M)`), with the bugs every "
        "script shares (`as_published=True`: the ARIMA data, the receiver, the last system's bound), and with all "
        "of its script's bugs (`as_published=variant`, which adds sin(4 x) for V4/Full and no warm-up for "
        "V1-V3; docs/model.md decision 26). The scripts' range is over their processes.",
        "",
        "| method | M | slots | their scripts (runs; range) | Scenario.authors (95% CI) | shared bugs "
        "| as published (95% CI) | as published / scripts | within 2x |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rng = f"{_f(r['script_min'])}-{_f(r['script_max'])}" if r["script_min"] != r["script_max"] else "one process"
        lines.append(
            f"| {r['method']} | {r['num_systems']} | {r['horizon']} "
            f"| {_f(r['script_cost'])} ({r['script_runs']}; {rng}) "
            f"| {_f(r['clean'])} ({_f(r['clean_ci95'])}) | {_f(r['shared_bugs'])} "
            f"| {_f(r['as_published'])} ({_f(r['as_published_ci95'])}) "
            f"| {_f(r['ratio'])} | {'yes' if r['within'] else '**no**'} |"
        )
    lines.append("")
    for r in rows:
        bugs = ", ".join(f"{b} alone {_f(c)}" for b, c in r["bugs"].items())
        lines.append(
            f"- {r['method']}, M = {r['num_systems']}, {r['horizon']} slots: clean {_f(r['clean'])}; {bugs}; "
            f"all together {_f(r['as_published'])} against the scripts' {_f(r['script_cost'])}."
            + (
                ""
                if r["within"]
                else f" Outside 2x: the bug that moves this setting most alone is the {r['largest_bug']} "
                f"({_f(r['clean'])} -> {_f(r['largest_bug_cost'])}); the rest of the gap "
                f"({_f(r['ratio'])}x) is in what decision 26 does not make an option."
            )
        )
    return lines


def ratio_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Full / V1 (the paper's headline ratio) where the data file has both at one M and horizon:
    the scripts', the clean setting's and the as-published setting's."""
    by = {(r["method"], r["num_systems"], r["horizon"]): r for r in rows}
    out = []
    for (v, m, k), full in sorted(by.items()):
        v1 = by.get(("V1", m, k))
        if v != "Full" or v1 is None:
            continue
        out.append(
            f"| {m} | {k} | {_f(full['script_cost'] / v1['script_cost'])} | {_f(full['clean'] / v1['clean'])} "
            f"| {_f(full['as_published'] / v1['as_published'])} |"
        )
    if not out:
        return []
    return [
        "Full / V1 (below 1: Full costs less, the paper's headline):",
        "",
        "| M | slots | their scripts | Scenario.authors | as published |",
        "|---|---|---|---|---|",
        *out,
    ]
