"""The robustness grid (issue 30, items 4 and 5): designs chosen on training fleets and the
choice seed, reported on held-out fleets and the report seed; resumable stores; the command."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from tailwncs.cli import main
from tailwncs.errors import InvalidInputError
from tailwncs.experiments.robustness import (
    HELD_OUT_DRAW_SEED,
    TRAIN_DRAW_SEED,
    gate_choice,
    gated_rows,
    least_worst,
    per_point_choice,
    ratios,
    robustness,
    summarize,
)
from tailwncs.family import Family

DESIGNS = (
    "round_robin+none+tail",
    "round_robin+kalman+aware",
    "max_age+ekf+aware",
    "whittle+ekf+aware",
    "learned+ekf+aware",
)


def _row(fleet: str, m: int, design: str, cost: float, diverged: int = 0) -> dict[str, object]:
    s, p, q = design.split("+")
    return {"fleet": fleet, "num_systems": m, "channels": 1, "scheduler": s, "predictor": p, "policy": q,
            "total_cost": cost, "diverged_runs": diverged}  # fmt: skip


def test_least_worst_ratio_divergence_and_summary() -> None:
    a, b, c = "max_age+ekf+aware", "whittle+ekf+aware", "round_robin+none+tail"
    rows = [
        _row("f1", 6, a, 1.0), _row("f1", 6, b, 1.2), _row("f1", 6, c, 3.0),
        _row("f2", 9, a, 2.6), _row("f2", 9, b, 2.0), _row("f2", 9, c, 5.0, diverged=1),
        _row("f3", 9, a, math.nan, 2), _row("f3", 9, b, math.nan, 2), _row("f3", 9, c, math.nan, 2),
    ]  # fmt: skip
    r = ratios(rows)
    assert r[tuple(a.split("+"))][("f2", 9, 1)] == pytest.approx(1.3)
    assert math.isinf(r[tuple(c.split("+"))][("f2", 9, 1)])  # diverged in a run: +inf
    assert math.isnan(r[tuple(a.split("+"))][("f3", 9, 1)])  # nothing held there: left out
    # a: worst 1.3; b: worst 1.2; c: diverged where others held.
    assert least_worst(rows) == (tuple(b.split("+")), pytest.approx(1.2))
    assert least_worst(rows, lambda k: k[0] != "whittle")[0] == tuple(a.split("+"))
    picks = per_point_choice(rows)
    assert picks == {("f1", 6, 1): tuple(a.split("+")), ("f2", 9, 1): tuple(b.split("+"))}
    out = {s["design"]: s for s in summarize(rows, {"a": tuple(a.split("+")), "c": tuple(c.split("+")), "pp": picks})}
    assert out["a"]["worst"] == pytest.approx(1.3) and out["a"]["worst_at"] == ("f2", 9, 1)
    assert out["a"]["within"] == 1 and out["a"]["points"] == 2 and out["a"]["diverged_runs"] == 2
    assert math.isinf(out["c"]["worst"]) and out["c"]["diverged_where_held"] == 1
    assert out["pp"]["worst"] == 1.0 and out["pp"]["components"] == "per point"


def test_gate_load_is_chosen_by_the_worst_ratio() -> None:
    """Light loads favour the age-blind policy, heavy ones the age-aware one: the gate at the
    least L that puts M = 3 on ``tail`` and M = 20 on ``aware`` (3 <= L < 20, ties to the lower L)
    is the least worst; L = 0 (always aware) keeps M = 3's 1.3x."""
    rows = [
        _row("f", 3, "max_age+ekf+tail", 1.0), _row("f", 3, "max_age+ekf+aware", 1.3),
        _row("f", 20, "max_age+ekf+tail", 2.0), _row("f", 20, "max_age+ekf+aware", 1.0),
    ]  # fmt: skip
    gates = gate_choice(rows, loads=(0, 2, 3, 5, 20))
    assert [g["gate_load"] for g in gates] == [3, 5, 0, 2, 20]
    assert gates[0]["worst"] == 1.0 and gates[0]["design"] == "max_age+ekf+gated"
    assert gates[2]["worst"] == pytest.approx(1.3) and gates[-1]["worst"] == 2.0
    assert [r["policy"] for r in gated_rows(rows, 5)] == ["gated", "gated"]
    assert [r["total_cost"] for r in gated_rows(rows, 5)] == [1.0, 1.0]


def _read(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_chosen_on_training_fleets_reported_on_held_out_ones_and_resumed(tmp_path: Path) -> None:
    fam = Family(classes=(2, 2), num_systems=(3, 4), channels=(1, 1), path_loss_db=(0.0, 10.0))
    # The shipped scorer under another name: a further learned scheduler with the same decisions.
    import shutil

    from tailwncs.policy import shipped_policy_path

    mine = shutil.copyfile(shipped_policy_path("scheduler"), tmp_path / "mine.json")
    kw = {"quick": True, "runs": 2, "choice_runs": 2, "horizon": 60, "progress": False, "fleets": 2}
    kw.update(designs=DESIGNS, scorers=[mine])
    res = robustness(tmp_path, fam, **kw)
    n_designs = len(DESIGNS) + 3 * 2  # the scorer with every predictor of DESIGNS and both policies
    train = {str((tmp_path / "fleets" / f"fleet_d{TRAIN_DRAW_SEED}_{i}.toml").resolve()) for i in range(2)}
    held = {str((tmp_path / "fleets" / f"fleet_d{HELD_OUT_DRAW_SEED}_{i}.toml").resolve()) for i in range(2)}
    choice, report = _read(tmp_path / "robustness_choice.csv"), _read(tmp_path / "robustness.csv")
    assert {r["seed"] for r in choice} == {"1"} and {r["seed"] for r in report} == {"2"}
    assert {r["fleet"] for r in choice} == train | held | {"mountain_car"}
    assert {r["fleet"] for r in report} == held | {"mountain_car"}  # training fleets are never reported
    # Beside the simulated rows, each design's gated rows: at each point its tail or aware row, as
    # the load decides (the paper's M = 6 > 5 C: aware; the drawn M of 3 and 4: tail).
    gated = [r for r in report if r["policy"] == "gated"]
    assert (
        len(report) - len(gated) == 3 * n_designs
        and len(choice) - sum(r["policy"] == "gated" for r in choice) == 5 * n_designs
    )
    rows = {(r["fleet"], r["num_systems"], r["scheduler"], r["predictor"], r["policy"]): r for r in report}
    for r in gated:
        role = "tail" if int(r["num_systems"]) <= 5 else "aware"
        assert rows[(r["fleet"], r["num_systems"], r["scheduler"], r["predictor"], role)] == {**r, "policy": role}
    assert {r["policy"] for r in gated if r["fleet"] == "mountain_car"} == {"gated"} and any(
        r["fleet"] == "mountain_car" and r["scheduler"] == "round_robin" and r["predictor"] == "kalman" for r in gated
    )
    assert [g["gate_load"] for g in res.gates] and _read(tmp_path / "robustness_gate.csv")[0]["gate_load"]
    same = {(r["fleet"], r["num_systems"]): r["total_cost"] for r in report if r["scheduler"] == "mine"
            and r["predictor"] == "ekf" and r["policy"] == "aware"}  # fmt: skip
    assert same == {(r["fleet"], r["num_systems"]): r["total_cost"] for r in report if r["scheduler"] == "learned"}
    # The robust choice reads the training fleets and the paper's points on the choice seed, only.
    training = [r for r in res.choice if r["fleet"] in train | {"mountain_car"}]
    assert res.picks["robust choice"] == least_worst(training)[0]
    assert res.picks["best hand rule"][0] not in ("learned", "mine")
    assert res.picks["learned (its best)"][0] == "learned" and res.picks["mine (its best)"][0] == "mine"
    # The per-fleet design at a held-out point is that point's cheapest on the choice seed.
    for p, key in res.picks["per-fleet design"].items():
        here = [r for r in res.choice if (r["fleet"], r["num_systems"], r["channels"]) == p and r["diverged_runs"] == 0]
        cheapest = min(here, key=lambda r: r["total_cost"])
        assert key == (cheapest["scheduler"], cheapest["predictor"], cheapest["policy"])
    assert set(res.picks["per-fleet design"]) >= {(f, m, 1) for f in held for m in (3, 4)} & {
        (r["fleet"], r["num_systems"], 1) for r in res.report
    }
    summary = {r["design"]: r for r in res.held_out}
    assert summary["per-fleet design"]["points"] == 2
    assert {r["set"] for r in _read(tmp_path / "robustness_summary.csv")} == {"held-out", "paper"}
    # Resumed: nothing is simulated again.
    parts = {p: p.stat().st_mtime_ns for p in tmp_path.glob("store*/part-*.parquet")}
    assert len(parts) == 8 * n_designs
    again = robustness(tmp_path, fam, **kw)
    assert {p: p.stat().st_mtime_ns for p in tmp_path.glob("store*/part-*.parquet")} == parts
    assert again.report == res.report


def test_robustness_command_writes_its_report(tmp_path: Path) -> None:
    fam = tmp_path / "family.toml"
    fam.write_text("[family]\nclasses = [2, 2]\nnum_systems = [3, 3]\nchannels = [1, 1]\n")
    out = tmp_path / "out"
    args = ["robustness", "--family", str(fam), "--quick", "--runs", "2", "--horizon", "20", "--out", str(out)]
    assert main(args) == 0
    text = (out / "robustness.md").read_text()
    assert "## Robustness: fleets no choice saw" in text and "**Held-out fleets** (2 points)" in text
    assert "| robust choice |" in text and "| per-fleet design | per point |" in text
    assert (out / "fig_robustness.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_report_seed_must_not_be_the_choice_seed(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="`seed`"):
        robustness(tmp_path, seed=1, choice_seed=1)
    assert main(["robustness", "--family", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) != 0
