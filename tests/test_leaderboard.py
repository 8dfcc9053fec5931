"""The leaderboard and the learned-by-M grid on the sweep store: the rows one ``simulate`` call per
point gives, resumption from a partially written store, the Ray executor, the store read by
pandas and DuckDB, the relative figures, and the grid's input errors."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import tailwncs
from tailwncs import InvalidInputError, UnknownComponentError
from tailwncs.experiments import executors
from tailwncs.experiments.leaderboard import (
    ABLATION,
    COLUMNS,
    codesign_ablation,
    leaderboard,
    learned_by_m,
)
from tailwncs.experiments.settings import fleet_scenario
from tailwncs.experiments.sweep import SweepSpec
from tailwncs.policy import concrete_role
from tailwncs.sim import METHODS, Method

# Two fleets, two channel counts, CoDesign's and V1's components: every ablation variant is a point.
CD = METHODS["CoDesign"]
GRID: dict[str, Any] = dict(
    fleets=("mountain_car", "fleet3"),
    ms=(3,),
    cs=(1, 2),
    schedulers=("round_robin", CD.scheduler),
    predictors=("none", CD.predictor),
    policies=("tail", "aware"),
)
RUNS, HORIZON, SEED = 3, 40, 2
POINTS = 2 * 1 * 2 * 2 * 2 * 2


@pytest.fixture(scope="module")
def board(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[str, Any]]]:
    out = tmp_path_factory.mktemp("board")
    return out, leaderboard(out, RUNS, HORIZON, SEED, progress=False, **GRID)


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_rows_are_one_simulate_call_per_point(board: tuple[Path, list[dict[str, Any]]]) -> None:
    """Each row is what the former per-point ``simulate`` call gave: total cost, CI, diverged runs
    and the share of slots differing from max-age bit for bit; AoI and power (from the store's
    per-run system means) to round-off."""
    out, rows = board
    assert len(rows) == POINTS
    for r in rows[:: len(rows) // 6]:  # six points across the grid's order, both fleets
        meth = Method(r["scheduler"], r["predictor"], r["policy"])
        sc = fleet_scenario(r["fleet"], r["num_systems"], channels=r["channels"])
        res = tailwncs.simulate(sc, meth, runs=RUNS, horizon=HORIZON, seed=SEED)
        ok = ~res.diverged
        tot = res.total_cost[ok]
        assert r["runs"] == RUNS and r["diverged_runs"] == RUNS - int(ok.sum())
        assert r["total_cost"] == float(tot.mean())
        assert r["total_cost_ci95"] == float(1.96 * tot.std(ddof=1) / math.sqrt(tot.size))
        assert r["differs_from_max_age"] == float(np.mean(res.ca_differs) / HORIZON)
        assert r["aoi"] == pytest.approx(float(res.aoi[ok].mean()), rel=1e-14)
        assert r["power"] == pytest.approx(float(res.power[ok].sum(axis=1).mean()), rel=1e-14)
    assert {r["fleet"] for r in rows[:: len(rows) // 6]} == set(GRID["fleets"])
    written = _csv(out / "leaderboard.csv")
    assert list(written[0]) == COLUMNS and len(written) == POINTS
    assert [float(w["total_cost"]) for w in written] == [r["total_cost"] for r in rows]


def test_codesign_ablation_reads_the_leaderboard(board: tuple[Path, list[dict[str, Any]]]) -> None:
    _, rows = board
    abl = codesign_ablation(rows)
    assert [(r["fleet"], r["variant"]) for r in abl] == [(f, v) for f in GRID["fleets"] for v in ABLATION]
    cd = next(r for r in abl if r["fleet"] == "fleet3" and r["variant"] == "CoDesign")
    res = tailwncs.simulate(fleet_scenario("fleet3", 3), "CoDesign", runs=RUNS, horizon=HORIZON, seed=SEED)
    assert cd["channels"] == 1 and cd["total_cost"] == float(res.total_cost[~res.diverged].mean())


def test_store_is_one_dataset(board: tuple[Path, list[dict[str, Any]]]) -> None:
    import duckdb
    import pandas as pd

    out, _ = board
    frame = pd.read_parquet(out / "store")
    assert len(frame) == POINTS * RUNS
    assert set(frame["fleet"]) == set(GRID["fleets"]) and set(frame["channels"]) == set(GRID["cs"])
    con = duckdb.connect()
    n = con.execute(
        f"SELECT count(*) FROM read_parquet('{out / 'store'}/*.parquet') "
        f"WHERE method = '{CD.scheduler}+{CD.predictor}+{concrete_role(CD.policy, 3, 1)}'"
    ).fetchone()
    assert n == (2 * 2 * RUNS,)  # (fleet, C) x runs: CoDesign's role at M = 3 is a grid policy


def test_interrupted_leaderboard_resumes(
    board: tuple[Path, list[dict[str, Any]]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A partially written store (points lost, a part left half-written) is completed by a rerun
    that simulates only the missing points, and gives the uninterrupted run's rows."""
    import shutil

    done, rows = board
    out = tmp_path / "board"
    shutil.copytree(done, out)
    parts = sorted((out / "store").glob("part-*.parquet"))
    lost = parts[1::4]
    for p in lost:
        p.unlink()
    (out / "store" / f".{lost[0].stem}.tmp").write_bytes(b"PAR1 half")  # a write the kill cut short
    kept = {p: p.stat().st_mtime_ns for p in parts if p not in lost}
    ran: list[executors.Chunk] = []
    real = executors.run_chunk

    def counted(scenario: Any, chunk: executors.Chunk, horizon: int, seed: int) -> dict:
        ran.append(chunk)
        return real(scenario, chunk, horizon, seed)

    monkeypatch.setattr(executors, "run_chunk", counted)
    again = leaderboard(out, RUNS, HORIZON, SEED, progress=False, **GRID)
    assert len(ran) == len(lost)
    assert all(p.exists() for p in lost) and not list((out / "store").glob(".*.tmp"))
    assert {p: p.stat().st_mtime_ns for p in kept} == kept
    assert _csv(out / "leaderboard.csv") == _csv(done / "leaderboard.csv")
    assert [r["total_cost"] for r in again] == [r["total_cost"] for r in rows]


def test_leaderboard_on_ray_matches_local(board: tuple[Path, list[dict[str, Any]]], tmp_path: Path) -> None:
    pytest.importorskip("ray")
    done, _ = board
    small = {**GRID, "fleets": ("fleet3",), "cs": (2,)}
    leaderboard(tmp_path, RUNS, HORIZON, SEED, executor="ray", progress=False, **small)
    local = [r for r in _csv(done / "leaderboard.csv") if r["fleet"] == "fleet3" and r["channels"] == "2"]
    assert _csv(tmp_path / "leaderboard.csv") == local


def test_learned_by_m_and_its_figure(tmp_path: Path) -> None:
    from tailwncs.experiments.leaderboard import plot_learned_by_m

    rows = learned_by_m(tmp_path, 2, 30, 0, ms=(3, 4), progress=False)
    assert [(r["num_systems"], r["scheduler"]) for r in rows][:2] == [(3, "learned"), (3, "round_robin")]
    assert {(r["predictor"], r["policy"], r["channels"]) for r in rows} == {("kalman", "aware", 1)}
    assert len(_csv(tmp_path / "learned_by_m.csv")) == len(rows) == 2 * len(tailwncs.names.SCHEDULERS)
    png = plot_learned_by_m(rows, tmp_path / "fig.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_grid_input_errors() -> None:
    with pytest.raises(InvalidInputError, match="`fleet`"):
        SweepSpec.from_dict({"methods": ["V1"], "runs": 2, "axes": {"fleet": ["fleet9"]}})
    with pytest.raises(UnknownComponentError, match="`policy`"):
        SweepSpec.from_dict({"methods": ["voi+kalman+nope"], "runs": 2})
    with pytest.raises(UnknownComponentError, match="scheduler\\+predictor\\+policy"):
        tailwncs.simulate(tailwncs.Scenario.paper(2), "voi+kalman", runs=1, horizon=5)
    # A plant name is a fleet of identical loops of that plant.
    spec = SweepSpec.from_dict({"methods": ["V1"], "runs": 2, "axes": {"fleet": ["linear"], "num_systems": [2]}})
    assert {s.plant for s in spec.cells()[0].systems} == {"linear"}


def test_rule_figures_are_relative_to_the_best(board: tuple[Path, list[dict[str, Any]]], tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tailwncs.experiments.leaderboard import plot_codesign_ablation, plot_leaderboard
    from tailwncs.experiments.plot import RELATIVE_CAP, plot_relative

    _, rows = board
    for png in (
        plot_leaderboard(rows, tmp_path / "lb.png"),
        plot_codesign_ablation(codesign_ablation(rows), tmp_path / "cd.png"),
    ):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fig, ax = plt.subplots()
    plot_relative(ax, {"a": ([3, 6], [2.0, 4.0]), "b": ([3, 6], [1.0, 1e7]), "c": ([3, 6], [math.nan, 8.0])})
    lines = {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}
    assert list(lines["a"].get_ydata()) == [2.0, 1.0]  # the best per point is 1: b at M = 3, a at M = 6
    assert list(lines["b"].get_ydata()) == [1.0, RELATIVE_CAP]  # 2.5e6 x the best, on the top edge
    assert list(lines["c"].get_xdata()) == [6.0] and list(lines["c"].get_ydata()) == [2.0]
    assert [t.get_text() for t in ax.texts] == ["2.5e+06x"]
    assert list(ax.get_xticks()) == [3, 6]  # integer ticks at the points
    plt.close(fig)
