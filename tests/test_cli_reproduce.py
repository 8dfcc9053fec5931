"""`tailwncs reproduce` end to end (quick, 2 runs x 60 slots): its outputs, its resumption, and
`tailwncs leaderboard` on its stores. Its own file, so that pytest-xdist runs it beside the rest of
the command-line tests."""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from tailwncs.cli import main
from tailwncs.experiments.leaderboard import LEADERBOARD_PREDICTORS
from tailwncs.sim import METRICS, SCHEDULERS

if sys.version_info >= (3, 11):
    pass
else:  # pragma: no cover
    pass

SETTING_DIRS = ("paper", "authors", "linearized")
FIGURES = ["fig1_rl_convergence.png", "ablation/fig_ablation.png", "fig_prediction_error.png"] + [
    f"{name}{suffix}.png"
    for name in ("fig2a_total_cost", "fig2b_control_cost", "fig2c_stability_cost")
    for suffix in ("", "_authors", "_linearized")
]
SUMMARY_COLUMNS = ["method", "num_systems", "runs", *METRICS, *(f"{m}_ci95" for m in METRICS)]
# A short horizon keeps the test fast; the layout and the resumption do not depend on it.
REPRODUCE = ["reproduce", "--quick", "--runs", "2", "--horizon", "60"]


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduce")
    assert main([*REPRODUCE, "--out", str(out)]) == 0
    return out


def _read_summary(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_reproduce_outputs(reproduced: Path) -> None:
    out = reproduced
    expected_m = {"paper": {3, 6, 9, 12, 15, 18, 21}, "linearized": {3, 6, 9, 12, 15, 18, 21}, "authors": {6, 21}}
    for sub in SETTING_DIRS:
        rows = _read_summary(out / sub / "summary.csv")
        assert set(SUMMARY_COLUMNS) <= set(rows[0])
        beyond = {"paper": {"Full+", "V1+K", "V1+A", "CoDesign"}, "authors": {"Full+", "V1+K"}}.get(sub, set())
        methods = {"V1", "V2", "V3", "V4", "Full"} | beyond
        assert len(rows) == len(methods) * len(expected_m[sub])  # variants (and beyond-the-paper presets) x M
        assert {r["method"] for r in rows} == methods
        assert {int(r["num_systems"]) for r in rows} == expected_m[sub]
        assert all(int(r["runs"]) == 2 for r in rows)
        for r in rows:
            for m in METRICS:
                float(r[m]), float(r[f"{m}_ci95"])  # numbers (possibly nan for a cell whose runs all diverged)
        parts = list((out / sub).glob("store*/part-*.parquet"))
        assert len(parts) == len(rows)  # one chunk of 2 runs per (method, M)
        assert all(pq.read_table(p).num_rows == 2 for p in parts)
    combined = _read_summary(out / "summary.csv")
    assert {r["setting"] for r in combined} == set(SETTING_DIRS)
    assert len(combined) == 9 * 7 + 7 * 2 + 5 * 7
    assert any(math.isfinite(float(r["total_cost"])) for r in combined)
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
    report = (out / "report.md").read_text()
    assert "15%" in report and "22%" in report
    assert report.count("The headline ") == 2  # one verdict per setting
    assert "What decides Full vs V1" in report
    for name in FIGURES:
        assert name in report
    abl = _read_summary(out / "ablation" / "ablation.csv")
    assert len(abl) == 2 * 2 * 16  # (paper, authors) x M in (6, 21) x (base + 15 factors)
    from tailwncs.experiments.authors_scripts import scripts_table

    comp = _read_summary(out / "authors_scripts.csv")
    assert [(r["method"], int(r["num_systems"]), int(r["horizon"])) for r in comp] == [
        (r["method"], r["num_systems"], r["horizon"]) for r in scripts_table()
    ]
    assert all(math.isfinite(float(r["as_published"])) for r in comp)
    assert "| as published / scripts |" in report and "| shared bugs |" in report
    have = {(r["method"], r["num_systems"], r["horizon"]) for r in scripts_table()}
    if any(("V1", m, k) in have for (v, m, k) in have if v == "Full"):
        assert "Full / V1 (below 1" in report
    pred = _read_summary(out / "prediction_error.csv")
    assert {r["view"] for r in pred} == {"own loop", "equal data"}
    board = _read_summary(out / "leaderboard" / "leaderboard.csv")
    # (mountain car, fleet) x M in (6, 21) x C in (1, 2) x every scheduler x the grid's predictors x 2 policies
    assert len(board) == 2 * 2 * 2 * len(SCHEDULERS) * len(LEADERBOARD_PREDICTORS) * 2
    assert {r["predictor"] for r in board} == set(LEADERBOARD_PREDICTORS) >= {"kalman", "ekf"}
    assert {r["scheduler"] for r in board} == set(SCHEDULERS)
    assert all(0.0 <= float(r["differs_from_max_age"]) <= 1.0 for r in board)
    # written from the resumable store: one part (a chunk of every run) per point
    assert len(list((out / "leaderboard" / "store").glob("part-*.parquet"))) == len(board)
    assert "## Scheduler leaderboard" in report and "fig_codesign_total_cost.png" in report
    assert "CoDesign's one-factor ablation" in report
    for fig in ("fig_leaderboard.png", "fig_codesign_ablation.png"):
        assert fig in report and (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    learned = _read_summary(out / "leaderboard" / "learned_by_m.csv")
    assert sorted({int(r["num_systems"]) for r in learned}) == [3, 6, 12, 21]  # --quick's M
    assert {r["scheduler"] for r in learned} == set(SCHEDULERS)
    assert len(list((out / "leaderboard" / "store-learned").glob("part-*.parquet"))) == len(learned)
    assert "## The learned scheduler at every M" in report and "fig_learned_by_m.png" in report
    assert (out / "fig_learned_by_m.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The lossy leaderboard at --quick's points, on the choice seed and the report's.
    from tailwncs.experiments.leaderboard import LOSSY_QUICK, choice_seed

    for name in ("lossy.csv", "lossy_choice.csv"):
        lossy = _read_summary(out / "leaderboard" / name)
        designs = len(SCHEDULERS) * len(LOSSY_QUICK["predictors"]) * 2
        assert len(lossy) == len(LOSSY_QUICK["ms"]) * len(LOSSY_QUICK["cs"]) * designs
        assert {r["fleet"] for r in lossy} == {"lossy"}
    (seed,) = {int(r["seed"]) for r in _read_summary(out / "leaderboard" / "lossy.csv")}
    assert {int(r["seed"]) for r in _read_summary(out / "leaderboard" / "lossy_choice.csv")} == {choice_seed(seed)}
    assert choice_seed(seed) != seed
    assert "## Where the scheduler matters: a lossy uplink" in report and "fig_lossy.png" in report
    assert (out / "fig_lossy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_reproduce_resumes(reproduced: Path) -> None:
    out = reproduced
    cells = sorted(out.glob("*/store*/part-*.parquet")) + sorted(out.glob("ablation/cells/*/part-*.parquet"))
    mtimes = {p: p.stat().st_mtime_ns for p in cells}
    # An interrupted sweep (one rerun checks both, a rerun of reproduce renders every figure again):
    # the missing cell is simulated, and no finished cell is simulated again.
    lost = next(p for p in cells if p.parent.name == "store" and p.parent.parent.name == "paper" and "-V1-" in p.name)
    lost.unlink()
    assert main([*REPRODUCE, "--out", str(out)]) == 0
    assert lost.exists()
    assert {p: p.stat().st_mtime_ns for p in cells if p != lost} == {p: t for p, t in mtimes.items() if p != lost}
    assert len(_read_summary(out / "paper" / "summary.csv")) == 63  # 9 methods x 7 M

    # a changed input is not reused: another horizon simulates new cells of the setting's stores,
    # the old ones set aside (kept in _superseded/, which Parquet readers of the store skip). The
    # paper setting's own sweeps, as reproduce runs them (the store's superseding is test_sweep's).
    from tailwncs.experiments.reproduce import GRID_M, setting_sweeps

    rows = setting_sweeps(out / "paper", "paper", GRID_M, 2, 61, 0, {})
    assert len(rows) == 63
    assert len(list((out / "paper").glob("store*/part-*.parquet"))) == 63
    assert len(list((out / "paper").glob("store*/_superseded/part-*.parquet"))) == 63


def test_leaderboard_command_resumes_reproduces_stores(reproduced: Path, tmp_path: Path) -> None:
    """`tailwncs leaderboard` with reproduce's runs, horizon and seed finds every point in the
    stores reproduce wrote and simulates none; its CSV and report sections are reproduce's."""
    import shutil

    out = tmp_path / "board"
    shutil.copytree(reproduced / "leaderboard", out)
    parts = sorted(out.glob("store*/part-*.parquet"))
    mtimes = {p: p.stat().st_mtime_ns for p in parts}
    assert main(["leaderboard", "--quick", "--runs", "2", "--horizon", "60", "--out", str(out)]) == 0
    assert {p: p.stat().st_mtime_ns for p in sorted(out.glob("store*/part-*.parquet"))} == mtimes
    for name in ("leaderboard.csv", "learned_by_m.csv"):
        assert (out / name).read_text() == (reproduced / "leaderboard" / name).read_text()
    report = (out / "report.md").read_text()
    assert report.startswith("## Scheduler leaderboard") and report in (reproduced / "report.md").read_text()
    for fig in ("fig_leaderboard.png", "fig_codesign_ablation.png", "fig_learned_by_m.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
