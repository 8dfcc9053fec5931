"""Behaviour of the simulator (docs/model.md, "The model"), checked on the recorded trajectories of both cores:
the Rust ``tailwncs.simulate`` and the numpy ``tailwncs.reference.simulate``."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

import tailwncs
import tailwncs.reference as reference
from tailwncs import Scenario
from tailwncs.reference.channel import channel_from_normals, transmit_power
from tailwncs.reference.sim import make_injected
from tailwncs.sim import Method

K, RUNS = 40, 2
TAME = {"A": [[1.02, 0.1], [0.0, 0.95]], "B": [[0.0], [0.5]], "x0": [-1.5, 0.5]}
BASE = Scenario.paper(3, system=TAME, power="inversion", gamma0_db=33.0)

Simulate = Callable[..., tailwncs.Result]


@pytest.fixture(params=["rust", "reference"])
def simulate(request: pytest.FixtureRequest) -> Simulate:
    return tailwncs.simulate if request.param == "rust" else reference.simulate


def _run(simulate: Simulate, scenario: Scenario, method: Method, seed: int = 3, **kw: object) -> tailwncs.Result:
    inj = make_injected(scenario, RUNS, K, seed)
    return simulate(scenario, method, runs=RUNS, horizon=K, seed=seed, trajectories=True, injected=inj, **kw)


def _eligibility(scenario: Scenario, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(eligible, p_hat) per (run, slot, system), recomputed from the injected channel draws."""
    inj = make_injected(scenario, RUNS, K, seed)
    omega = np.eye(scenario.state_dim)
    elig = np.zeros((RUNS, K, scenario.num_systems), dtype=bool)
    p_hat = np.zeros((RUNS, K, scenario.num_systems))
    p_max = 10 ** (scenario.p_max_dbm / 10)
    for idx in np.ndindex(*elig.shape):
        _, h2 = channel_from_normals(scenario.channel, inj["channel"][idx], omega)
        p, ok = transmit_power(
            scenario.power, h2, 10 ** (scenario.gamma0_db / 10), scenario.n0, scenario.bandwidth, p_max,
            10 ** (scenario.p_dbm / 10),
        )  # fmt: skip
        elig[idx], p_hat[idx] = ok, p / p_max
    return elig, p_hat


def test_round_robin_and_aoi(simulate: Simulate) -> None:
    res = _run(simulate, BASE, Method("round_robin", "kalman", "lqr"))
    elig, p_hat = _eligibility(BASE, 3)
    for r, tr in res.trajectories.items():
        np.testing.assert_array_equal(tr["scheduled"], np.arange(K) % 3)
        ok = elig[r, np.arange(K), tr["scheduled"]]
        np.testing.assert_array_equal(tr["success"], ok)  # success iff the scheduled system is eligible
        beta = np.ones(3)
        for k in range(K):
            c = tr["scheduled"][k]
            beta = beta + 1.0
            if tr["success"][k]:
                beta[c] = 1.0
            np.testing.assert_array_equal(tr["aoi"][k], beta)
            # Power is spent (and counted) by the scheduled system, eligible or not.
            expected = np.zeros(3)
            expected[c] = p_hat[r, k, c]
            np.testing.assert_allclose(tr["power"][k], expected, rtol=1e-12)
    assert np.all(res.transmissions == K)
    assert np.all(res.successes < K)


def test_costs_are_time_averages_of_the_trajectory(simulate: Simulate) -> None:
    scenario = BASE.replace(psi_beta=0.7, psi_p=1.3)
    res = _run(simulate, scenario, Method("control_aware", "gpr", "lqr"))
    eta = np.array([0.1, 0.1])
    for r, tr in res.trajectories.items():
        x, u = tr["x"], tr["u"]
        tail = np.any(np.abs(x) > eta, axis=2)
        stab = (np.einsum("kmi,kmi->km", x, x) * tail).mean(axis=0)  # Q = I
        ctrl = np.einsum("kmi,kmi->km", u, u).mean(axis=0)  # Y = 1
        aoi, power = tr["aoi"].mean(axis=0), tr["power"].mean(axis=0)
        np.testing.assert_allclose(res.stability_cost[r], stab, rtol=1e-12)
        np.testing.assert_allclose(res.control_cost[r], ctrl, rtol=1e-12)
        np.testing.assert_allclose(res.aoi[r], aoi, rtol=1e-12)
        np.testing.assert_allclose(res.power[r], power, rtol=1e-12)
        np.testing.assert_allclose(res.comm_cost[r], 0.7 * np.log1p(aoi) + 1.3 * np.log1p(power), rtol=1e-12)
    np.testing.assert_allclose(
        res.total_cost, (res.comm_cost + res.stability_cost + res.control_cost).mean(axis=1), rtol=1e-12
    )


def test_classic_cost_with_eta_zero(simulate: Simulate) -> None:
    scenario = Scenario.paper(3, system={**TAME, "eta": [0.0, 0.0], "Q": [[2.0, 0.5], [0.5, 1.0]]}, plant="linear")
    res = _run(simulate, scenario, Method("round_robin", "none", "lqr"))
    Q = np.array([[2.0, 0.5], [0.5, 1.0]])
    for r, tr in res.trajectories.items():
        np.testing.assert_allclose(res.stability_cost[r], np.einsum("kmi,ij,kmj->km", tr["x"], Q, tr["x"]).mean(0))


def test_predictor_none_applies_zero_without_a_fresh_state(simulate: Simulate) -> None:
    res = _run(simulate, BASE, Method("random", "none", "lqr"))
    for tr in res.trajectories.values():
        last = np.tile(np.array(TAME["x0"]), (3, 1))
        for k in range(K):
            for m in range(3):
                fresh = tr["success"][k] and tr["scheduled"][k] == m
                if fresh:
                    last[m] = tr["x_used"][k, m]
                    assert np.any(tr["u"][k, m] != 0.0)
                else:
                    np.testing.assert_array_equal(tr["u"][k, m], 0.0)
                    np.testing.assert_array_equal(tr["x_used"][k, m], last[m])


def test_actions_are_clipped_and_zero_policy_is_zero(simulate: Simulate) -> None:
    scenario = Scenario.paper(3, u_min=-0.5, u_max=0.3, plant="linear")
    res = _run(simulate, scenario, Method("round_robin", "kalman", "lqr"))
    for tr in res.trajectories.values():
        assert tr["u"].min() >= -0.5 and tr["u"].max() <= 0.3
        assert np.any(tr["u"] == -0.5) and np.any(tr["u"] == 0.3)
    res = _run(simulate, BASE, Method("control_aware", "gpr", "zero"))
    assert np.all(res.control_cost == 0.0)
    for tr in res.trajectories.values():
        np.testing.assert_array_equal(tr["u"], 0.0)


def test_noise_free_linear_plant_follows_eq_1(simulate: Simulate) -> None:
    scenario = BASE.replace(systems=[{**TAME, "noise_var": 0.0}] * 3)
    res = _run(simulate, scenario, Method("round_robin", "kalman", "lqr"))
    A, B = np.array(TAME["A"]), np.array(TAME["B"])
    for tr in res.trajectories.values():
        x, u = tr["x"], tr["u"]
        np.testing.assert_allclose(x[1:], x[:-1] @ A.T + u[:-1] @ B.T, rtol=1e-12, atol=1e-14)


def test_noise_free_mountain_car(simulate: Simulate) -> None:
    alpha, b = 0.0025, 3.0
    scenario = Scenario.paper(3, system={"plant": "mountain_car", "noise_var": 0.0, "x0": [-0.5, 0.2]})
    res = _run(simulate, scenario, Method("round_robin", "kalman", "lqr"))
    for tr in res.trajectories.values():
        x, u = tr["x"], tr["u"]
        v_next = x[:-1, :, 1] + u[:-1, :, 0] + alpha * np.sin(b * x[:-1, :, 0])
        np.testing.assert_allclose(x[1:, :, 1], v_next, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(x[1:, :, 0], x[:-1, :, 0] + v_next, rtol=1e-12, atol=1e-14)


def test_mountain_car_jacobian_is_the_linearization() -> None:
    """docs/model.md "Plants": the mountain car's Jacobian at 0 is exactly eq. (31)'s A, B."""
    alpha, b = 0.0025, 3.0

    def step(x: np.ndarray, u: float) -> np.ndarray:
        v = x[1] + u + alpha * math.sin(b * x[0])
        return np.array([x[0] + v, v])

    h = 1e-6
    J = np.column_stack([(step(h * e, 0.0) - step(-h * e, 0.0)) / (2 * h) for e in np.eye(2)])
    Bj = (step(np.zeros(2), h) - step(np.zeros(2), -h)) / (2 * h)
    A, B = Scenario.paper(1, plant="linear").systems[0].matrices()[:2]
    np.testing.assert_allclose(J, A, atol=1e-9)
    np.testing.assert_allclose(Bj, B[:, 0], atol=1e-9)


def test_max_age_picks_the_oldest_eligible(simulate: Simulate) -> None:
    res = _run(simulate, BASE, Method("max_age", "gpr", "lqr"))
    elig, _ = _eligibility(BASE, 3)
    for r, tr in res.trajectories.items():
        beta_prev = np.ones(3)
        for k in range(K):
            c = tr["scheduled"][k]
            if not elig[r, k].any():
                assert c == -1
            else:
                candidates = np.where(elig[r, k])[0]
                assert c == candidates[np.argmax(beta_prev[candidates])]
                assert tr["success"][k]
            beta_prev = tr["aoi"][k]


def test_control_aware_only_schedules_eligible_systems(simulate: Simulate) -> None:
    res = _run(simulate, BASE, Method("control_aware", "kalman", "lqr"))
    elig, _ = _eligibility(BASE, 3)
    np.testing.assert_array_equal(res.successes, res.transmissions)
    for r, tr in res.trajectories.items():
        for k in np.where(tr["scheduled"] >= 0)[0]:
            assert elig[r, k, tr["scheduled"][k]]


def test_fixed_power_is_normalized(simulate: Simulate) -> None:
    scenario = BASE.replace(power="fixed", gamma0_db=31.0)
    res = _run(simulate, scenario, Method("round_robin", "none", "lqr"))
    p_hat = 10 ** (28.2 / 10) / 10 ** (30 / 10)
    for tr in res.trajectories.values():
        np.testing.assert_allclose(tr["power"].sum(axis=1), p_hat, rtol=1e-12)
    np.testing.assert_allclose(res.power, p_hat / 3, rtol=0.1)


def test_divergence_stops_the_run(simulate: Simulate) -> None:
    res = _run(simulate, Scenario.paper(3, divergence_bound=3.0, plant="linear"), Method("round_robin", "none", "zero"))
    assert np.all(res.diverged)
    for key in ("stability_cost", "control_cost", "comm_cost", "aoi", "power"):
        assert np.all(np.isnan(getattr(res, key)))
    assert np.all(res.diverged_system >= 0)
    for r, tr in res.trajectories.items():
        kd = res.diverged_slot[r]
        assert all(v.shape[0] == kd for v in tr.values())
        assert np.all(np.abs(tr["x"]) <= 3.0)
    summary = res.summary()
    assert summary["diverged_runs"] == RUNS and math.isnan(summary["total_cost"])


def test_seed_reproducibility(simulate: Simulate) -> None:
    method = Method("control_aware", "gpr", "lqr")
    a = simulate(BASE, method, runs=2, horizon=K, seed=4)
    b = simulate(BASE, method, runs=2, horizon=K, seed=4)
    c = simulate(BASE, method, runs=2, horizon=K, seed=5)
    np.testing.assert_array_equal(a.stability_cost, b.stability_cost)
    assert not np.array_equal(a.stability_cost, c.stability_cost)
    assert a.trajectories == {}
    assert not np.array_equal(a.stability_cost[0], a.stability_cost[1])  # runs differ


def test_trajectory_selection(simulate: Simulate) -> None:
    res = simulate(BASE, Method("round_robin", "none", "lqr"), runs=3, horizon=10, seed=0, trajectories=[0, 2])
    assert sorted(res.trajectories) == [0, 2]
    tr = res.trajectories[2]
    assert tr["x"].shape == (10, 3, 2) and tr["u"].shape == (10, 3, 1) and tr["x_used"].shape == (10, 3, 2)
    assert tr["aoi"].shape == (10, 3) and tr["power"].shape == (10, 3)
    assert tr["scheduled"].dtype == np.int64 and tr["success"].dtype == bool
    np.testing.assert_array_equal(tr["x"][0], np.tile(TAME["x0"], (3, 1)))
