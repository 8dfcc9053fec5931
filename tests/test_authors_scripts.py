"""The authors' scripts' data file and its comparison with ``Scenario.authors`` (issue 21)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

import tailwncs
from tailwncs import Scenario
from tailwncs.experiments.authors_scripts import (
    COLUMNS,
    bug_switches,
    compare,
    ratio_lines,
    report_lines,
    scripts_table,
    write_csv,
)
from tailwncs.scenario import PUBLISHED_FIELDS, PUBLISHED_SCRIPT

FIELDS = ["method", "script", "num_systems", "horizon", "runs", "seed", "agent", "state_cost", "control_cost"]


def _proc(method: str, script: str, runs: int, seed: int, state: float, control: float) -> dict:
    """One process of the data file at M = 2, 30 slots."""
    return {"method": method, "script": script, "num_systems": 2, "horizon": 30, "runs": runs, "seed": seed,
            "agent": "tail", "state_cost": state, "control_cost": control}  # fmt: skip


def _write(path: Path, rows: list[dict]) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[*FIELDS, "command"])
        w.writeheader()
        for r in rows:
            w.writerow({"command": "python tools/authors_scripts/run.py ...", **r})
    return path


def test_the_shipped_data_file() -> None:
    """Every process of the shipped file: a known script, its variant, positive costs, and the
    command that reruns it with the runner."""
    rows = scripts_table()
    assert rows, "the package ships the scripts' numbers"
    for r in rows:
        assert PUBLISHED_SCRIPT[r["method"]] == r["script"]
        assert r["script_cost"] > 0 and r["script_min"] <= r["script_cost"] <= r["script_max"]
        assert r["script_runs"] >= 1 and r["horizon"] >= 1
        assert all(c.startswith("python tools/authors_scripts/run.py ") for c in r["commands"])
        assert all("/work/" not in c for c in r["commands"])  # no machine paths
    assert {r["method"] for r in rows} >= {"V1", "V2"}


def test_scripts_table_aggregates_by_runs(tmp_path: Path) -> None:
    p = _write(
        tmp_path / "s.csv",
        [
            _proc("V1", "RR.py", 3, 1, 1.0, 0.5),
            _proc("V1", "RR.py", 1, 9, 3.0, 0.5),
            _proc("Full", "Proposed.py", 1, 2, 2.0, 0.0),
        ],  # fmt: skip
    )
    rows = scripts_table(p)
    assert [(r["method"], r["script_runs"]) for r in rows] == [("V1", 4), ("Full", 1)]
    assert rows[0]["script_cost"] == pytest.approx((3 * 1.5 + 3.5) / 4)
    assert (rows[0]["script_min"], rows[0]["script_max"]) == (1.5, 3.5)


def test_bug_switches() -> None:
    assert set(bug_switches("V1")) == {"receiver", "no warm-up"}
    assert set(bug_switches("V2")) == {"ARIMA data", "receiver", "no warm-up"}
    assert set(bug_switches("Full")) == {"receiver", "last system's bound", "sin(4 x)"}
    # A variant's bugs together, with the shared ones its components never use (the ARIMA data
    # outside V2/V3, the bound outside V4/Full), are Scenario.authors(M, as_published=variant).
    for v in PUBLISHED_SCRIPT:
        fields: dict = dict(PUBLISHED_FIELDS)
        for sw in bug_switches(v).values():
            fields.update(sw)
        assert Scenario.authors(4, **fields).model_dump() == Scenario.authors(4, as_published=v).model_dump()


def test_compare_runs_each_setting(tmp_path: Path) -> None:
    p = _write(
        tmp_path / "s.csv",
        [
            _proc("V1", "RR.py", 2, 1, 1.0, 0.0),
            _proc("Full", "Proposed.py", 1, 2, 100.0, 0.0),
        ],  # fmt: skip
    )
    rows = compare(runs=2, seed=3, path=p)
    assert len(rows) == 2
    for r in rows:
        sc = Scenario.authors(2, as_published=r["method"])
        res = tailwncs.simulate(sc, r["method"], runs=2, horizon=30, seed=3)
        assert r["as_published"] == pytest.approx(float((res.stability_cost + res.control_cost).mean()), rel=1e-12)
        assert set(r["bugs"]) == set(bug_switches(r["method"]))
        assert r["ratio"] == pytest.approx(r["as_published"] / r["script_cost"])
    assert rows[1]["within"] is False  # 100 is far above the package's Full
    text = "\n".join(report_lines(rows) + ratio_lines(rows))
    assert "| V1 | 2 | 30 |" in text and "Outside 2x" in text and "| 2 | 30 |" in text
    assert all(math.isfinite(r["shared_bugs"]) for r in rows)
    write_csv(tmp_path / "out.csv", rows)
    with (tmp_path / "out.csv").open() as fh:
        back = list(csv.DictReader(fh))
    assert list(back[0]) == COLUMNS and math.isfinite(float(back[0]["clean"]))
    assert np.isclose(float(back[1]["ratio"]), rows[1]["ratio"])
