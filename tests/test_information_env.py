"""Training on the information the simulator gives (issue 18): the environments' receptions,
AoI and predictor (``tailwncs.rl.information``), their contracts, and a policy scoring in
``simulate`` what it scores in training."""

from __future__ import annotations

import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import tailwncs  # noqa: E402
import tailwncs.rl as rl  # noqa: E402
from tailwncs import Scenario  # noqa: E402
from tailwncs.errors import InvalidInputError  # noqa: E402
from tailwncs.policy import actions, mlp_policy  # noqa: E402
from tailwncs.scenario import SystemConfig  # noqa: E402
from tailwncs.sim import Method  # noqa: E402

MC = SystemConfig(plant="mountain_car")
X0 = [-1.5, 0.0]


def _env(**kw: object) -> rl.TailControlEnv:
    args = {"system": MC, "horizon": 60, "num_systems": (1, 30), "init_state": X0}
    return rl.TailControlEnv(**{**args, **kw})


@pytest.mark.parametrize("predictor", ["none", "kalman", "gpr", "gpr_residual"])
@pytest.mark.parametrize("observation", ["state", "state+age", "state+age+cov"])
def test_env_passes_the_checkers(predictor: str, observation: str) -> None:
    from gymnasium.utils.env_checker import check_env

    env = _env(predictor=predictor, observation=observation)
    check_env(env, skip_render_check=True)
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check

    sb3_check(_env(predictor=predictor, observation=observation), warn=False)
    assert sb3 is not None


def test_round_robin_ages_and_the_model_rollout() -> None:
    """Fixed power never loses a packet in the paper's channel: the AoI is round robin's, and between
    receptions the Kalman observation is the model rolled forward from x_tilde with the actions."""
    env = _env(num_systems=5, observation="state+age+cov")
    obs, _ = env.reset(seed=4)
    A, B = env.plant.A, env.plant.B
    idx, ages, x_hat, fresh_trace = env.info.index, [], None, None
    for k in range(40):
        beta = math.exp(obs[2])
        ages.append(round(beta))
        if env.info.fresh is not None:
            x_hat, fresh_trace = env.info.fresh[0], np.trace(env.info.fresh[1])
            assert obs[3] == pytest.approx(math.log1p(fresh_trace), rel=1e-6)
        elif x_hat is not None:
            np.testing.assert_allclose(obs[:2], x_hat, rtol=1e-6, atol=1e-6)
        u = np.array([0.3 * math.sin(k)], dtype=np.float32)
        if x_hat is not None:
            x_hat = A @ (x_hat if env.info.fresh is None else env.info.fresh[0]) + B @ u.astype(np.float64)
        obs, *_ = env.step(u)
    expected = [1 if k % 5 == idx else None for k in range(40)]
    for k, (a, e) in enumerate(zip(ages, expected, strict=True)):
        if e == 1:
            assert a == 1
        elif k > idx:
            assert a == (k - idx) % 5 + 1
        else:
            assert a == k + 2  # before the first reception the AoI counts from 1 at x0


def test_vec_env_matches_single_envs() -> None:
    pytest.importorskip("stable_baselines3")
    n, seed, horizon = 3, 5, 25
    kw = {"system": MC, "horizon": horizon, "num_systems": (2, 9), "init_state": X0, "observation": "state+age+cov"}
    vec = rl.TailControlVecEnv(n_envs=n, seed=seed, **kw)
    singles = [rl.TailControlEnv(**kw) for _ in range(n)]
    first = []
    for i, e in enumerate(singles):
        e.np_random = np.random.default_rng([seed, i])
        first.append(e.reset()[0])
    obs = vec.reset()
    np.testing.assert_array_equal(obs, np.stack(first))
    act_rng = np.random.default_rng(0)
    for _ in range(2 * horizon + 3):
        a = act_rng.uniform(-3, 3, size=(n, 1)).astype(np.float32)
        obs, rew, dones, infos = vec.step(a)
        for i, e in enumerate(singles):
            o, r, _, trunc, _ = e.step(a[i])
            assert r == pytest.approx(float(rew[i]), rel=1e-6, abs=1e-6)
            assert bool(dones[i]) == trunc
            if trunc:
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o)
                o, _ = e.reset()
            np.testing.assert_array_equal(obs[i], o)


def _aware_policy() -> dict:
    """A stabilising age-aware law: a linear feedback whose gain shrinks with the age and the
    covariance, u = -(1 - 0.1 ln beta - 0.05 ln(1 + tr Sigma)) K x (one tanh layer, small inputs)."""
    rng = np.random.default_rng(0)
    w = np.hstack([0.3 * rng.standard_normal((6, 2)), 0.2 * rng.standard_normal((6, 2))])
    v = np.array([[-0.4, -0.6, 0.2, -0.3, 0.5, -0.2]])
    return mlp_policy([(w, np.zeros(6)), (v, [0.0])], "tanh", observation="state+age+cov")


@pytest.mark.parametrize("predictor", ["none", "kalman", "gpr", "gpr_residual"])
def test_a_policy_scores_in_simulate_what_it_scored_in_training(predictor: str) -> None:
    """The same plant, predictor and age process (M = 6, round robin, 200 slots from x0): the mean
    per-slot cost of the training environment and of `simulate` estimate the same expectation, so
    their difference is within 4 standard errors (a 6e-5 chance of a false failure for normal means;
    the seeds are fixed, so the test is deterministic)."""
    pytest.importorskip("stable_baselines3")
    M, horizon, episodes = 6, 200, 96
    pol = _aware_policy()
    env = rl.TailControlVecEnv(
        n_envs=8,
        seed=1,
        system=MC,
        horizon=horizon,
        num_systems=M,
        predictor=predictor,
        observation="state+age+cov",
        init_state=X0,
    )
    obs = env.reset()
    while len(env.episode_returns) < episodes:
        obs, *_ = env.step(actions(pol, obs.astype(np.float64)).astype(np.float32))
    train_cost = -np.array(env.episode_returns[:episodes]) / horizon
    sc = Scenario.paper(M, system=MC)
    res = tailwncs.simulate(sc, Method("round_robin", predictor, pol), runs=episodes // M * 2, horizon=horizon, seed=2)
    sim_cost = (np.asarray(res.stability_cost) + np.asarray(res.control_cost)).ravel()
    se = math.sqrt(train_cost.var(ddof=1) / train_cost.size + sim_cost.var(ddof=1) / sim_cost.size)
    assert abs(train_cost.mean() - sim_cost.mean()) <= 4 * se, (train_cost.mean(), sim_cost.mean(), se)
    # Not vacuous: the standard error resolves the cost of a different age process.
    other = tailwncs.simulate(
        Scenario.paper(2 * M, system=MC), Method("round_robin", predictor, pol), runs=16, horizon=horizon, seed=2
    )
    other_cost = (np.asarray(other.stability_cost) + np.asarray(other.control_cost)).mean()
    assert abs(other_cost - train_cost.mean()) > 4 * se


def test_bad_information_arguments() -> None:
    with pytest.raises(InvalidInputError, match="observation"):
        rl.TailControlEnv(system=MC, observation="state+age")
    with pytest.raises(InvalidInputError, match="num_systems"):
        _env(num_systems=(5, 2))
    with pytest.raises(InvalidInputError, match="predictor"):
        _env(predictor="arima")
    with pytest.raises(InvalidInputError, match="gpr_kernel"):
        _env(predictor="gpr", scenario=Scenario.paper(1, system=MC, gpr_hyper="per-slot"))
    with pytest.raises(InvalidInputError, match="init_state"):
        _env(init_state=[1.0])
    pytest.importorskip("stable_baselines3")
    with pytest.raises(InvalidInputError, match="aoi_period"):
        rl.TailControlVecEnv(n_envs=2, num_systems=4, aoi_period=3)


def test_train_cli_on_the_mountain_car_records_what_it_trained_on(tmp_path) -> None:
    """`tailwncs train --plant mountain_car --num-systems ... --observation state+age+cov` writes
    an age-aware policy whose metadata names plant, observation, predictor and age process, and
    which `simulate` runs natively."""
    pytest.importorskip("torch")
    import json

    from tailwncs.cli import main

    argv = [
        "train",
        "--plant",
        "mountain_car",
        "--num-systems",
        "2-8",
        "--predictor",
        "kalman",
        "--observation",
        "state+age+cov",
        "--epochs",
        "1",
        "--episodes-per-epoch",
        "16",
        "--name",
        "aware",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    spec = json.loads((tmp_path / "aware.json").read_text())
    meta = spec["meta"]
    assert spec["observation"] == "state+age+cov" and len(spec["layers"][0]["weight"][0]) == 4
    assert meta["plant"] == "mountain_car" and meta["observation"] == "state+age+cov"
    assert meta["predictor"] == "kalman" and "M in [2, 8]" in meta["age_process"]
    assert "--num-systems 2-8" in meta["command"] and meta["horizon"] == 50
    res = tailwncs.simulate(
        Scenario.paper(4, system=MC), Method("round_robin", "kalman", str(tmp_path / "aware.json")), runs=2, horizon=50
    )
    assert np.all(np.isfinite(res.total_cost))


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--num-systems", "5-2"], "--num-systems"),
        (["--num-systems", "x"], "--num-systems"),
        (["--observation", "state+age"], "observation"),
        (["--num-systems", "4", "--aoi-period", "3"], "aoi_period"),
    ],
)
def test_train_cli_rejects_bad_information_options(tmp_path, argv: list[str], match: str) -> None:
    pytest.importorskip("torch")
    from tailwncs.cli import build_parser
    from tailwncs.train_command import train

    args = build_parser().parse_args(["train", *argv, "--epochs", "1", "--out", str(tmp_path)])
    args.epochs_given = True
    with pytest.raises(InvalidInputError, match=match):
        train(args)
