"""Schedulers that know the losses (issue 29, item 3; docs/model.md decisions 30-31): each
system's success probability in closed form, the Whittle index for a channel known before
scheduling, ``voi``/``dpp`` over the expected wait for the next reachable slot, and the
opportunistic rule (the index weighed by this slot's channel); the core against the numpy reference
fed the same draws, the closed forms, and the certain-reception limit bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tailwncs
from _equivalence import CA_COUNTERS, TOL, assert_same
from tailwncs import Scenario, reference
from tailwncs.reference import scheduler as rsched
from tailwncs.reference.channel import success_probability, upper_gamma_regularized
from tailwncs.reference.sim import make_injected
from tailwncs.sim import Method, build_config

TAME = {"plant": "linear", "A": [[1.02, 0.1], [0.0, 0.95]], "B": [[0.0], [0.5]], "x0": [-1.5, 0.5]}
STEEP = {**TAME, "A": [[1.12, 0.1], [0.0, 0.95]]}
#: A near, a middle and a far sensor on a fixed 28.2 dBm uplink, SNR threshold 24 dB, correlated
#: fading. The far loop is steep (rho(A)^2 = 1.25) and reaches gamma_0 in about 5.6% of its
#: slots on one channel: past its critical loss rate, so its Whittle index is infinite.
LOSSY = Scenario.paper(
    systems=[{**TAME, "path_loss_db": 0.0}, {**TAME, "path_loss_db": 9.0}, {**STEEP, "path_loss_db": 13.0}],
    gamma0_db=24.0,
    fading_rho=0.9,
    loss_aware=True,
)


def _success(scenario: Scenario) -> list[float]:
    cfg = build_config(scenario, Method("max_age", "none", "lqr"), runs=1, horizon=1, seed=0)
    return [success_probability(cfg["channel"], cfg["d"], s["gain"]) for s in cfg["systems"]]


def test_upper_gamma_closed_forms() -> None:
    for x in (1e-3, 0.4, 2.5, 11.0):
        assert upper_gamma_regularized(8, x) == pytest.approx(math.exp(-x) * (1 + x + x**2 / 2 + x**3 / 6), rel=1e-14)
        assert upper_gamma_regularized(1, x) == pytest.approx(math.erfc(math.sqrt(x)), rel=1.2e-7)
        q32 = math.erfc(math.sqrt(x)) + 2 * math.sqrt(x / math.pi) * math.exp(-x)
        assert upper_gamma_regularized(3, x) == pytest.approx(q32, rel=1.2e-7)


@pytest.mark.parametrize(
    ("channel", "power", "channels"),
    [("complex", "fixed", 1), ("complex", "inversion", 2), ("real", "fixed", 1)],
)
def test_success_probability_is_the_share_of_reachable_slots(channel: str, power: str, channels: int) -> None:
    """One sensor under max-age transmits in every slot it can reach gamma_0 and is received:
    over n = 8000 i.i.d. slots its share of receptions is p within 5 binomial standard errors."""
    sc = Scenario.paper(
        systems=[{**TAME, "path_loss_db": 10.0 if power == "fixed" else 6.0}],
        gamma0_db=24.0 if power == "fixed" else 30.0,
        channel=channel,
        power=power,
        channels=channels,
    )
    (p,) = _success(sc)
    assert 0.2 < p < 0.9
    r = tailwncs.simulate(sc, Method("max_age", "none", "lqr"), runs=4, horizon=2000, seed=5)
    share = r.successes.sum() / 8000
    assert abs(share - p) < 5 * math.sqrt(p * (1 - p) / 8000)


def test_loss_aware_whittle_closed_form_and_order() -> None:
    """f(h) = h (A = W = Q = 1): W_p(h) = h (h + 2/p - 1) / 2, Kadota et al.'s index over p; past
    the critical loss rate the index is infinite, and such loops go first, oldest first."""
    for p in (0.25, 0.8):
        idx = rsched.WhittleIndex([np.eye(1)], [np.eye(1)], [np.eye(1)], [p])
        for h in range(1, 15):
            assert idx.index[0] == pytest.approx(h * (h + 2 / p - 1) / 2, rel=1e-12)
            idx.update([h + 1.0])
    far = rsched.WhittleIndex([1.1 * np.eye(1)], [np.eye(1)], [np.eye(1)], [0.1])
    assert far.index[0] == math.inf  # 1.21 * 0.9 > 1
    beta = np.array([2.0, 9.0, 4.0, 7.0])
    score = np.array([math.inf, 50.0, math.inf, 80.0])
    ranked = rsched.rank("whittle", 0, 2, beta, np.zeros(4), np.ones(4, dtype=bool), score, np.zeros(2))
    assert ranked == [2, 0, 3, 1]


@pytest.mark.parametrize("channels", [1, 2])
@pytest.mark.parametrize("scheduler", ["whittle", "voi", "dpp", "opportunistic"])
def test_loss_aware_rules_match_the_reference(scheduler: str, channels: int) -> None:
    sc = LOSSY.replace(channels=channels)
    assert _success(sc)[2] < 1 - 1 / 1.12**2  # the far loop is past its critical loss rate
    inj = make_injected(sc, 2, 120, 3)
    kw = {"runs": 2, "horizon": 120, "seed": 3, "trajectories": True, "injected": inj}
    method = Method(scheduler, "kalman", "lqr")
    rust, ref = tailwncs.simulate(sc, method, **kw), reference.simulate(sc, method, **kw)
    assert_same(rust, ref, TOL, counters=CA_COUNTERS)
    blind = tailwncs.simulate(sc.replace(loss_aware=False), method, **kw)
    # The success probabilities change the decisions.
    sched = [(rust.trajectories[r]["scheduled"], blind.trajectories[r]["scheduled"]) for r in range(2)]
    assert any(not np.array_equal(a, b) for a, b in sched)


@pytest.mark.parametrize("scheduler", ["whittle", "voi", "dpp"])
def test_certain_reception_is_the_loss_blind_rule_bit_for_bit(scheduler: str) -> None:
    """60 dB nearer than the paper's sensor, p rounds to 1: the loss-aware rules are the rules of
    decisions 21-23, bit for bit."""
    near = Scenario.paper(systems=[{**TAME, "path_loss_db": -60.0}, {**STEEP, "path_loss_db": -60.0}] * 2)
    assert _success(near) == [1.0] * 4
    kw = {"runs": 2, "horizon": 200, "seed": 4}
    a = tailwncs.simulate(near, Method(scheduler, "kalman", "lqr"), **kw)
    b = tailwncs.simulate(near.replace(loss_aware=True), Method(scheduler, "kalman", "lqr"), **kw)
    np.testing.assert_array_equal(a.total_cost, b.total_cost)
    np.testing.assert_array_equal(a.aoi, b.aoi)


@pytest.mark.parametrize("scheduler", ["whittle", "voi", "dpp"])
def test_a_sensor_never_in_reach_is_defined(scheduler: str) -> None:
    """200 dB of path loss: p = 0, the index infinite and the value weighed by 1/0; that sensor is
    never eligible, so it is never served and the others are, without an error."""
    sc = Scenario.paper(systems=[{**TAME, "path_loss_db": 200.0}, TAME, TAME], loss_aware=True)
    assert _success(sc)[0] == 0.0
    r = tailwncs.simulate(sc, Method(scheduler, "kalman", "lqr"), runs=1, horizon=100, seed=1, trajectories=True)
    sched = r.trajectories[0]["scheduled"]
    assert not np.any(sched == 0) and np.any(sched == 1) and np.any(sched == 2)


def test_lossy_board_reports_on_another_seed_the_design_chosen_on_one() -> None:
    from tailwncs.experiments.leaderboard import choice_seed, lossy_points

    def row(seed: int, sched: str, pred: str, cost: float) -> dict[str, object]:
        return {
            "num_systems": 21, "channels": 1, "scheduler": sched, "predictor": pred, "policy": "aware",
            "total_cost": cost, "total_cost_ci95": 0.1, "diverged_runs": 0, "seed": seed,
        }  # fmt: skip

    choice = [row(1, "whittle", "kalman", 10.0), row(1, "voi", "kalman", 12.0), row(1, "round_robin", "kalman", 40.0)]
    report = [
        row(0, "whittle", "kalman", 11.0),
        row(0, "voi", "kalman", 9.0),
        row(0, "round_robin", "kalman", 44.0),
        row(0, "max_age", "kalman", 20.0),
        row(0, "max_age", "none", math.nan),
    ]
    (p,) = lossy_points(choice, report)
    assert (p["design"], p["cost"], p["round_robin"], p["max_age"]) == ("whittle+kalman+aware", 11.0, 44.0, 20.0)
    assert p["carried"] == pytest.approx(0.75)
    assert (p["lowest"], p["lowest_cost"]) == ("voi+kalman+aware", 9.0)
    assert choice_seed(0) == 1 and choice_seed(1) == 2


def test_opportunistic_weighs_the_index_by_the_slots_channel() -> None:
    """On identical loss-free loops the index is max-age; weighed by each slot's channel over its
    mean, the opportunistic rule departs from it (it waits for a fading peak) and still serves
    every loop. The core equals the reference there too."""
    same = Scenario.paper(systems=[TAME] * 4)
    kw = {"runs": 1, "horizon": 200, "seed": 2, "trajectories": True}
    opp = tailwncs.simulate(same, Method("opportunistic", "kalman", "lqr"), **kw)
    idx = tailwncs.simulate(same, Method("whittle", "kalman", "lqr"), **kw)
    assert np.all(idx.ca_differs == 0) and np.all(opp.ca_differs > 0)
    sched = opp.trajectories[0]["scheduled"]
    assert set(np.unique(sched)) == {0, 1, 2, 3}
    inj = make_injected(same, 1, 60, 2)
    short = {"runs": 1, "horizon": 60, "seed": 2, "trajectories": True, "injected": inj}
    method = Method("opportunistic", "none", "lqr")
    assert_same(tailwncs.simulate(same, method, **short), reference.simulate(same, method, **short), TOL, CA_COUNTERS)
