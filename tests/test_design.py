"""``tailwncs design FLEET.toml`` (issue 30, item 3): every candidate on a user's fleet, chosen on
seed 1 and reported on another seed, on resumable stores; the recommended design as a method file
that ``simulate`` accepts."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

import tailwncs
from tailwncs.cli import main
from tailwncs.errors import InvalidInputError
from tailwncs.experiments.design import QUICK, design_command, robust_choice
from tailwncs.sim import SCHEDULERS, resolve_method

FLEET = Path(__file__).resolve().parents[1] / "examples" / "fleet3.toml"


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_design_command_chooses_on_one_seed_reports_on_another_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "design"
    args = ["design", str(FLEET), "--quick", "--systems", "3", "--runs", "2", "--horizon", "40", "--out", str(out)]
    assert main(args) == 0
    report, choice = _rows(out / "design.csv"), _rows(out / "design_choice.csv")
    designs = len(SCHEDULERS) * len(QUICK["predictors"]) * 2
    assert len(report) == len(choice) == designs
    assert {r["seed"] for r in choice} == {"1"} and {r["seed"] for r in report} == {"2"}
    assert {r["fleet"] for r in report} == {str(FLEET)} and {r["num_systems"] for r in report} == {"3"}
    rec = json.loads((out / "recommended.json").read_text())
    method = resolve_method(str(out / "recommended.json"))
    assert (method.scheduler, method.predictor, method.policy) == (rec["scheduler"], rec["predictor"], rec["policy"])
    # The recommendation is the choice seed's (one point: its cheapest design), not the report's.
    cheapest = min((r for r in choice if math.isfinite(float(r["total_cost"]))), key=lambda r: float(r["total_cost"]))
    assert (cheapest["scheduler"], cheapest["predictor"], cheapest["policy"]) == (
        rec["scheduler"], rec["predictor"], rec["policy"],
    )  # fmt: skip
    text = (out / "design.md").read_text()
    assert f"**Recommended: `{rec['name']}`**" in text and "(recommended)" in text
    assert (out / "fig_design.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # A user's fleet file is the scenario: the method file runs on it through simulate.
    r = tailwncs.simulate(tailwncs.Scenario.from_toml(FLEET), str(out / "recommended.json"), runs=2, horizon=20)
    assert r.total_cost.shape == (2,)
    # Resumed: every point is in the stores, nothing is simulated again.
    parts = {p: p.stat().st_mtime_ns for p in out.glob("store*/part-*.parquet")}
    assert len(parts) == 2 * designs
    design_command(FLEET, out, [3], None, True, 2, 2, 40, progress=False)
    assert {p: p.stat().st_mtime_ns for p in out.glob("store*/part-*.parquet")} == parts


def test_robust_choice_is_the_least_worst_ratio() -> None:
    def row(m: int, sched: str, cost: float, diverged: int = 0) -> dict[str, object]:
        return {
            "num_systems": m, "channels": 1, "scheduler": sched, "predictor": "kalman", "policy": "aware",
            "total_cost": cost, "diverged_runs": diverged,
        }  # fmt: skip

    rows = [
        row(6, "voi", 10.0), row(6, "whittle", 11.0), row(6, "max_age", 30.0),
        row(21, "voi", 90.0, diverged=1), row(21, "whittle", 40.0), row(21, "max_age", 44.0),
    ]  # fmt: skip
    key, worst = robust_choice(rows)
    assert key == ("whittle", "kalman", "aware") and worst == pytest.approx(1.1)


def test_a_gated_design_is_recommended_where_the_load_changes_the_best_role() -> None:
    """At M = 3 the age-blind policy wins and at M = 21 the age-aware one: the gated design (its
    rows those of the role it plays, not simulated again) is the least worst, and design.md marks
    the row of the role it plays at each point."""
    from tailwncs.experiments.design import design_lines
    from tailwncs.experiments.robustness import gated_rows

    def row(m: int, policy: str, cost: float) -> dict[str, object]:
        return {
            "num_systems": m, "channels": 1, "scheduler": "max_age", "predictor": "ekf", "policy": policy,
            "total_cost": cost, "total_cost_ci95": 0.1, "diverged_runs": 0, "seed": 2, "runs": 2,
        }  # fmt: skip

    rows = [row(3, "tail", 1.0), row(3, "aware", 1.2), row(21, "tail", 9.0), row(21, "aware", 6.0)]
    both = rows + gated_rows(rows)
    assert robust_choice(both) == (("max_age", "ekf", "gated"), 1.0)
    assert robust_choice(rows)[0] == ("max_age", "ekf", "aware")  # 1.2x at M = 3 without the gate
    text = "\n".join(design_lines(FLEET, both, both, 1))
    assert "**Recommended: `max_age+ekf+gated`**" in text
    assert text.count("| max_age+ekf+tail (recommended: max_age+ekf+gated) |") == 1
    assert text.count("| max_age+ekf+aware (recommended: max_age+ekf+gated) |") == 1
    assert "| 1 | max_age+ekf+gated" not in text  # each simulated design is ranked once


def test_design_refuses_the_choice_seed_and_bad_sizes(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="seed"):
        design_command(FLEET, tmp_path, seed=1)
    with pytest.raises(InvalidInputError, match="systems"):
        design_command(FLEET, tmp_path, systems=[0], quick=True)
    with pytest.raises(SystemExit):
        main(["design", str(FLEET), "--systems", "six"])


def test_design_train_runs_each_class_own_policy_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "design"
    args = ["design", str(FLEET), "--quick", "--systems", "3", "--runs", "2", "--horizon", "40", "--out", str(out)]
    assert main([*args, "--train", "--train-epochs", "1"]) == 0
    fleet = out / "policies" / "class_fleet.toml"
    trained = tailwncs.Scenario.from_toml(fleet)
    # One policy per class of fleet3 (three classes), each recording the command that retrains it.
    paths = [s.policies["aware"] for s in trained.systems]
    assert len(set(paths)) == 3
    for i, p in enumerate(sorted(set(paths))):
        meta = json.loads(Path(p).read_text())["meta"]
        assert f"--class {i}" in meta["command"] and "--observation state+age+cov" in meta["command"]
    # Every scheduler x predictor also ran with the class policies, on both seeds.
    for name, seed in (("design_class.csv", "2"), ("design_choice_class.csv", "1")):
        rows = _rows(out / name)
        assert len(rows) == len(SCHEDULERS) * len(QUICK["predictors"]) and {r["seed"] for r in rows} == {seed}
    # The class fleet runs its own policies: another cost than the shipped age-aware one.
    meth = "round_robin+kalman+aware"
    own = tailwncs.simulate(trained, meth, runs=2, horizon=40, seed=2).total_cost
    shipped = tailwncs.simulate(tailwncs.Scenario.from_toml(FLEET), meth, runs=2, horizon=40, seed=2).total_cost
    assert not (own == shipped).all()
    rec = json.loads((out / "recommended.json").read_text())
    assert (out / "recommended_fleet.toml").exists() == rec["name"].endswith("+class")
    # Resumed: the policies are not trained again, no point is simulated again.
    stamps = {p: p.stat().st_mtime_ns for p in [fleet, *out.glob("store*/part-*.parquet")]}
    assert main([*args, "--train", "--train-epochs", "1"]) == 0
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    capsys.readouterr()
    assert main([*args, "--train", "--train-epochs", "0"]) != 0
    assert "`--train-epochs`" in capsys.readouterr().err


def test_design_runs_lqr_where_no_shipped_policy_was_trained_on_the_plant(tmp_path: Path) -> None:
    """A cart-pole fleet has no shipped tail or age-aware policy: design runs each system's LQR gain
    in their place (on the mountain-car fleet the roles stay), and its recommendation runs; the
    class policies of ``--train`` on it get the cart-pole's episode length and discount."""
    from tailwncs.experiments.design import candidate_policies, train_argv

    cartpole = FLEET.parent / "cartpole_fleet.toml"
    assert candidate_policies(tailwncs.Scenario.from_toml(FLEET)) == ("tail", "aware")
    assert candidate_policies(tailwncs.Scenario.from_toml(cartpole)) == ("lqr",)
    out = tmp_path / "design"
    assert main(["design", str(cartpole), "--quick", "--runs", "2", "--horizon", "200", "--out", str(out)]) == 0
    report = _rows(out / "design.csv")
    assert len(report) == len(SCHEDULERS) * len(QUICK["predictors"]) and {r["policy"] for r in report} == {"lqr"}
    assert json.loads((out / "recommended.json").read_text())["policy"] == "lqr"
    argv = train_argv(cartpole, tmp_path, [4], 40)
    assert argv[argv.index("--horizon") + 1] == "200" and argv[argv.index("--gamma") + 1] == "0.99"
    assert "--gamma" not in train_argv(FLEET, tmp_path, [4], 40)
