"""``tailwncs train --config`` for a fleet of several classes (one policy per class, on the
information round robin over the fleet gives it, and the fleet written back with each class's
policy), ``--class`` retraining one class alone from its recorded command, and ``train --check``
scoring a policy against the LQR gain on the fleet (issue 32, item 3)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import tailwncs
from tailwncs import Scenario, SystemConfig
from tailwncs.sim import Method

pytest.importorskip("torch")

#: Two classes of pendulum (small noise: the defaults' 0.02 per slot is the mountain car's scale).
FLEET = Scenario.paper(
    4,
    systems=[SystemConfig(plant="pendulum", noise_var=1e-5, damping=d, dt=0.02) for d in (0.1, 0.1, 0.5, 0.5)],
)
TINY = ["--epochs", "1", "--episodes-per-epoch", "16", "--horizon", "10", "--seed", "3"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tailwncs.cli import main

    out = tmp_path_factory.mktemp("fleet")
    FLEET.to_toml(out / "fleet.toml")
    argv = ["train", "--config", str(out / "fleet.toml"), "--observation", "state+age+cov", *TINY, "--out", str(out)]
    assert main(argv) == 0
    return out


def test_one_policy_per_class_with_its_command_plant_and_curve(trained: Path) -> None:
    for c, damping in ((0, 0.1), (1, 0.5)):
        spec = json.loads((trained / f"tail_c{c}.json").read_text())
        meta = spec["meta"]
        assert meta["plant"] == "pendulum" and meta["system"]["damping"] == damping
        # Round robin over the fleet's M through its channel, unless told otherwise.
        assert "M in [4, 4]" in meta["age_process"] and "the fleet's channel" in meta["age_process"]
        assert meta["command"].endswith(f"--num-systems 4 --class {c}")
        assert meta["init_range"] == 0.2  # the pendulum starts near its upright
        assert meta["gamma"] == 0.9  # the paper's discount unless told
        assert len(meta["returns"]) == 1 and meta["returns"][0] == meta["final_mean_discounted_return"]
    # Each class trained on its own plant: different weights.
    w0, w1 = (json.loads((trained / f"tail_c{c}.json").read_text())["layers"][0]["weight"] for c in (0, 1))
    assert not np.array_equal(w0, w1)


def test_the_written_fleet_runs_each_class_policy(trained: Path) -> None:
    back = Scenario.from_toml(trained / "tail_fleet.toml")
    roles = [s.policies for s in back.systems]
    assert [Path(r["aware"]).name for r in roles] == ["tail_c0.json", "tail_c0.json", "tail_c1.json", "tail_c1.json"]
    assert back.model_copy(update={"systems": [s.model_copy(update={"policies": None}) for s in back.systems]}) == FLEET
    res = tailwncs.simulate(back, Method("round_robin", "kalman", "aware"), runs=2, horizon=100, seed=1)
    assert not res.diverged.any()
    assert res.components["policy_runs"] == ", ".join(r["aware"] for r in roles[::2])


def test_a_class_retrained_from_its_recorded_command_is_the_same_policy(trained: Path, tmp_path: Path) -> None:
    """The recorded command (``--out DIR``, the config as PATH/fleet.toml) rerun alone."""
    from tailwncs.cli import main

    command = json.loads((trained / "tail_c1.json").read_text())["meta"]["command"]
    argv = command.split()[1:]
    argv[argv.index("--out") + 1] = str(tmp_path)
    argv[argv.index("--config") + 1] = str(trained / "fleet.toml")
    assert main(argv) == 0
    again = json.loads((tmp_path / "tail_c1.json").read_text())
    first = json.loads((trained / "tail_c1.json").read_text())
    assert again["layers"] == first["layers"]
    assert not (tmp_path / "tail_fleet.toml").exists()  # one class alone is not the fleet


def test_check_scores_the_policy_against_lqr(trained: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tailwncs.cli import main

    fleet = str(trained / "fleet.toml")
    policy = str(trained / "tail_c0.json")
    argv = ["train", "--check", policy, "--config", fleet, "--runs", "2", "--slots", "60", "--seed", "1"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[2:]}
    assert set(rows) == {policy, "lqr"}  # no shipped policy was trained on a pendulum
    assert rows["lqr"][3] == "1.000"
    method = Method("round_robin", "kalman", "lqr")
    lqr = tailwncs.simulate(Scenario.from_toml(fleet), method, runs=2, horizon=60, seed=1)
    assert float(rows["lqr"][1]) == pytest.approx(lqr.summary()["total_cost"], rel=1e-4)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--class", "2"], "`--class`: expected 0 to 1"),
        (["--class", "-1"], "`--class`"),
        (["--init-range", "0"], "`--init-range`"),
        (["--init-range", "nan"], "`--init-range`"),
        (["--gamma", "1"], "`gamma`"),
    ],
)
def test_bad_fleet_options_are_refused_by_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], match: str
) -> None:
    from tailwncs.cli import main

    FLEET.to_toml(tmp_path / "fleet.toml")
    assert main(["train", "--config", str(tmp_path / "fleet.toml"), *argv, *TINY, "--out", str(tmp_path)]) == 2
    assert re.search(match, capsys.readouterr().err)
    assert not list(tmp_path.glob("*.json"))  # refused before any training


@pytest.mark.parametrize(
    ("argv", "match"), [(["--class", "0"], "`--class`.*no --config"), (["--check", "tail"], "`--check`.*--config")]
)
def test_fleet_options_without_a_fleet_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], match: str
) -> None:
    from tailwncs.cli import main

    assert main(["train", *argv, *TINY, "--out", str(tmp_path)]) == 2
    assert re.search(match, capsys.readouterr().err)
