"""Which RL policies each setting runs (issue 18): the mountain car's in the paper setting, the
linearized plant's in the appendix and as the `linearized_policy` factor."""

from __future__ import annotations

import json

import pytest

from tailwncs.experiments.settings import FACTORS, scenario_for, switch_overrides
from tailwncs.policy import shipped_policy_path
from tailwncs.sim import METHODS, scenario_policy


def test_paper_setting_runs_the_mountain_car_policies() -> None:
    sc = scenario_for("paper", 6)
    assert tuple(scenario_policy(sc, role) for role in ("tail", "classic", "aware")) == (
        "tail_mc",
        "classic_mc",
        "tail_age",
    )
    linearized = scenario_for("linearized", 6)
    assert (scenario_policy(linearized, "tail"), scenario_policy(linearized, "classic")) == ("tail", "classic")
    assert scenario_policy(scenario_for("authors", 6), "tail") == "authors_tail"


@pytest.mark.parametrize("base", ["paper", "authors"])
def test_linearized_policy_factor(base: str) -> None:
    sc = scenario_for(base, 6, ("linearized_policy",))
    assert (sc.tail_policy, sc.classic_policy) == ("tail", "classic")
    fields, system = switch_overrides(base, ("linearized_policy",))
    assert fields == {"tail_policy": "tail", "classic_policy": "classic"} and system == {}
    assert "linearized" in FACTORS["linearized_policy"].label


@pytest.mark.parametrize("name", ["tail", "classic", "tail_stale21", "tail_mc", "classic_mc", "tail_rr", "tail_age"])
def test_shipped_policies_record_what_they_were_trained_on(name: str) -> None:
    meta = json.loads(shipped_policy_path(name).read_text())["meta"]
    for key in ("plant", "observation", "predictor", "age_process", "command"):
        assert meta.get(key), (name, key)
    if name in ("tail_mc", "classic_mc", "tail_rr", "tail_age"):
        assert meta["plant"] == "mountain_car"


def test_v1a_is_round_robin_kalman_and_the_age_aware_policy() -> None:
    m = METHODS["V1+A"]
    assert (m.scheduler, m.predictor, m.policy) == ("round_robin", "kalman", "aware")
    spec = json.loads(shipped_policy_path("tail_age").read_text())
    assert spec["observation"] in ("state+age", "state+age+cov")
