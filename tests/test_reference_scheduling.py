"""The learned scheduler's numpy reference (issue 20; docs/model.md, decision 25): the features and the
scorer network (``reference/scheduler.py``), the ``learned`` rule in the reference simulator, and
the pure-Python scheduling environment (``reference/scheduling_env.py``) fed decisions that
reproduce the reference simulator's runs exactly."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tailwncs.reference as ref
from tailwncs import Scenario
from tailwncs.errors import InvalidInputError
from tailwncs.reference.scheduler import rank, scheduler_features, scorer_scores, top_by
from tailwncs.reference.scheduling_env import ReferenceSchedulingEnv
from tailwncs.reference.sim import _draw_run, simulate_config
from tailwncs.sim import Method, build_config, result_from_raw

VOI = Method("voi", "kalman", "aware")
K = 40


def _scorer(seed: int, hidden: int = 8, activation: str = "tanh", nobody: float = 0.0) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "kind": "scorer",
        "features": 6,
        "activation": activation,
        "layers": [
            {"weight": rng.normal(size=(hidden, 6)).tolist(), "bias": rng.normal(size=hidden).tolist()},
            {"weight": rng.normal(size=(1, hidden)).tolist(), "bias": [0.1]},
        ],
        "nobody": nobody,
    }


def _episode(env: ReferenceSchedulingEnv, decide) -> list[tuple[np.ndarray, float, bool, bool, dict]]:
    """One episode; ``decide(obs, k)`` gives the action of slot k."""
    obs, info = env.reset()
    assert info == {}
    steps = []
    for k in range(env.horizon):
        out = env.step(decide(obs, k))
        steps.append(out)
        obs = out[0]
        if out[2] or out[3]:
            break
    return steps


def _check_costs(steps: list, result, r: int, m: int) -> None:
    """The env's stage costs summed in slot order over K equal the simulator's, exactly; the
    rewards are minus their system mean."""
    assert len(steps) == K and steps[-1][3] and not any(s[2] for s in steps)
    assert not any(s[3] for s in steps[:-1])
    for i in range(m):
        stab = ctrl = 0.0
        for s in steps:
            stab += s[4]["stability_cost"][i]
            ctrl += s[4]["control_cost"][i]
        assert stab / K == result.stability_cost[r, i]
        assert ctrl / K == result.control_cost[r, i]
    for s in steps:
        total = 0.0
        for i in range(m):
            total += s[4]["stability_cost"][i] + s[4]["control_cost"][i]
        assert s[1] == -total / m
    assert np.all(steps[-1][0] == 0.0)  # no next slot: the terminal observation is zeros


# -- the environment -----------------------------------------------------------------------------


def test_check_env() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium warns about the unbounded Box
        check_env(ReferenceSchedulingEnv(num_systems=3, max_systems=4, horizon=30), skip_render_check=True)
        check_env(
            ReferenceSchedulingEnv(
                Scenario.paper(3, channels=2, plant="linear", aware_policy="tail_age"), max_systems=5, horizon=30
            ),
            skip_render_check=True,
        )


def test_spaces_and_observation() -> None:
    env = ReferenceSchedulingEnv(num_systems=3, max_systems=5, horizon=30, seed=1)
    assert env.observation_space.shape == (5, 10) and env.observation_space.dtype == np.float32
    assert env.action_space.n == 6
    obs, _ = env.reset()
    assert obs.dtype == np.float32 and obs.shape == (5, 10)
    assert np.all(obs[:3, 6] == 1.0) and np.all(obs[3:] == 0.0)
    assert np.allclose(obs[:3, 0], math.log(2.0))  # AoI 1 before the first slot
    multi = ReferenceSchedulingEnv(
        Scenario.paper(3, channels=2, plant="linear", aware_policy="tail_age"), max_systems=4, horizon=30
    )
    assert list(multi.action_space.nvec) == [5, 5]
    with pytest.raises(InvalidInputError):
        ReferenceSchedulingEnv(num_systems=3, max_systems=2)
    with pytest.raises(InvalidInputError):
        ReferenceSchedulingEnv(num_systems=3, env_index=2, n_envs=2)
    with pytest.raises(InvalidInputError):
        env.step(7)
    with pytest.raises(InvalidInputError):
        multi.reset()
        multi.step([1])  # shorter than C


def test_injected_decisions_reproduce_the_simulator() -> None:
    """Env r of 2, episode j the run r + 2 j (env 0: runs 0 and 2, env 1: run 1), fed the voi
    scheduler's decisions of the reference simulation, gives its costs exactly and schedules as
    it did."""
    m = 4
    res = ref.simulate(
        Scenario.paper(m, plant="linear", aware_policy="tail_age"), VOI, runs=3, horizon=K, seed=3, trajectories=True
    )
    assert not res.diverged.any()
    for r in range(2):
        env = ReferenceSchedulingEnv(
            Scenario.paper(m, plant="linear", aware_policy="tail_age"), horizon=K, seed=3, env_index=r, n_envs=2
        )
        for run in range(r, 3, 2):
            sched = res.trajectories[run]["scheduled"]
            steps = _episode(env, lambda obs, k, s=sched: int(s[k]) if s[k] >= 0 else m)
            assert env.run_index == run
            _check_costs(steps, res, run, m)
            for k, s in enumerate(steps):
                assert s[4]["scheduled"].tolist() == [sched[k]]
                assert s[4]["success"].tolist() == [res.trajectories[run]["success"][k]]
    # A seed given to reset restarts the episode count.
    first, _ = env.reset(seed=3)
    again, _ = ReferenceSchedulingEnv(
        Scenario.paper(m, plant="linear", aware_policy="tail_age"), horizon=K, seed=3, env_index=1, n_envs=2
    ).reset()
    assert env.run_index == 1 and np.array_equal(first, again)


def _max_age(obs: np.ndarray, m: int, full: bool, c: int) -> list[int]:
    beta = np.rint(np.expm1(obs[:m, 0].astype(np.float64)))
    ranked = top_by(beta, obs[:m, 1] > 0.5, m, lambda a, b: a > b)
    return ranked if full else (ranked + [m] * c)[:c]


@pytest.mark.parametrize(
    ("overrides", "full"),
    [({}, False), ({}, True), ({"power": "inversion", "gamma0_db": 33.0}, True)],
    ids=["paper", "paper-full-ranking", "inversion-full-ranking"],
)
def test_max_age_from_the_observation_at_two_channels(overrides: dict, full: bool) -> None:
    """C = 2: the max-age ranking computed from the observation (AoI from f0, eligibility f1)
    reproduces the reference simulation of ``max_age``; with channel inversion a pick is often
    passed over, and the whole ranking is needed."""
    m, c = 5, 2
    sc = Scenario.paper(m, channels=c, **overrides, plant="linear", aware_policy="tail_age")
    res = ref.simulate(sc, Method("max_age", "kalman", "aware"), runs=1, horizon=K, seed=3, trajectories=True)
    assert not res.diverged.any()
    env = ReferenceSchedulingEnv(sc, horizon=K, seed=3)
    steps = _episode(env, lambda obs, k: np.array(_max_age(obs, m, full, c)))
    _check_costs(steps, res, 0, m)
    traj = res.trajectories[0]
    for k, s in enumerate(steps):
        assert s[4]["scheduled"].tolist() == traj["scheduled"][k].tolist()
        assert s[4]["success"].tolist() == traj["success"][k].tolist()


def _learned(scenario: Scenario, net: dict, runs: int):
    cfg = build_config(scenario, VOI, runs=runs, horizon=K, seed=3, trajectories=True)
    cfg["scheduler"] = {**cfg["scheduler"], "kind": "learned", "scorer": net}
    return result_from_raw(simulate_config(cfg), cfg)


@pytest.mark.parametrize("activation", ["tanh", "relu"])
def test_learned_scheduler_is_the_scorer_on_the_observation(activation: str) -> None:
    """The reference simulator's ``learned`` rule equals the env stepped with the scorer's greedy
    decision on the observed features: the best eligible system scoring above ``nobody``."""
    m = 4
    base = _scorer(5, activation=activation)
    probe = scorer_scores(base, np.zeros((1, 6)))[0]
    net = dict(base, nobody=float(probe))  # a threshold that the scores cross both ways
    res = _learned(Scenario.paper(m, plant="linear", aware_policy="tail_age"), net, runs=2)
    nobody_slots = 0
    for r in range(2):
        env = ReferenceSchedulingEnv(
            Scenario.paper(m, plant="linear", aware_policy="tail_age"), horizon=K, seed=3, env_index=r, n_envs=2
        )

        def decide(obs: np.ndarray, k: int) -> int:
            s = scorer_scores(net, obs[:m, :6].astype(np.float64))
            s = np.where(obs[:m, 1] > 0.5, s, -np.inf)
            best = int(np.argmax(s))
            return best if s[best] > net["nobody"] else m

        steps = _episode(env, decide)
        _check_costs(steps, res, r, m)
        sched = res.trajectories[r]["scheduled"]
        assert [s[4]["scheduled"][0] for s in steps] == sched.tolist()
        nobody_slots += int(np.sum(sched < 0))
    assert 0 < nobody_slots < 2 * K  # both branches of the threshold were taken


def test_learned_scheduler_at_two_channels() -> None:
    """C > 1: every eligible system above ``nobody`` is ranked (best first) before assignment."""
    m, c = 5, 2
    sc = Scenario.paper(m, channels=c, power="inversion", gamma0_db=33.0, plant="linear", aware_policy="tail_age")
    net = _scorer(7)
    res = _learned(sc, net, runs=1)
    env = ReferenceSchedulingEnv(sc, horizon=K, seed=3)

    def decide(obs: np.ndarray, k: int) -> np.ndarray:
        s = scorer_scores(net, obs[:m, :6].astype(np.float64))
        ranked = rank("learned", k, c, np.zeros(m), obs[:m, 2], obs[:m, 1] > 0.5, s, np.zeros(c), nobody=net["nobody"])
        return np.array(ranked + [m] * max(c - len(ranked), 0))

    steps = _episode(env, decide)
    _check_costs(steps, res, 0, m)
    traj = res.trajectories[0]
    assert [s[4]["scheduled"].tolist() for s in steps] == traj["scheduled"].tolist()


def test_divergence_terminates_with_the_penalty() -> None:
    """Nobody ever transmits and a plant leaves a tight bound: terminated, the slot's reward is
    -(horizon - k) times its mean cost, the observation zeros; then step refuses."""
    m = 2
    env = ReferenceSchedulingEnv(
        Scenario.paper(m, divergence_bound=2.0, plant="linear", aware_policy="tail_age"), horizon=K, seed=0
    )
    steps = _episode(env, lambda obs, k: m)
    k = len(steps) - 1
    assert 0 < k < K - 1
    obs, reward, terminated, truncated, info = steps[-1]
    assert terminated and not truncated and np.all(obs == 0.0)
    assert env._sim.last_slot["diverged"][0] == k
    mean = (info["stability_cost"] + info["control_cost"]).sum() / m
    assert reward == pytest.approx(-(K - k) * mean, rel=1e-14)
    assert all(s[4]["scheduled"].tolist() == [-1] for s in steps)
    with pytest.raises(InvalidInputError):
        env.step(0)


def test_learned_scheduler_needs_its_net() -> None:
    cfg = build_config(Scenario.paper(2, plant="linear", aware_policy="tail_age"), VOI, runs=1, horizon=5, seed=0)
    cfg["scheduler"] = {**cfg["scheduler"], "kind": "learned"}
    with pytest.raises(InvalidInputError, match="scheduler.scorer"):
        simulate_config(cfg)


# -- features, scorer and ranking ----------------------------------------------------------------


def test_features() -> None:
    Q = np.array([np.diag([2.0, 1.0]), np.eye(2), [[1.0, 0.5], [0.5, 1.0]]])
    x = np.array([[1.0, -2.0], [0.0, 0.0], [0.3, 0.4]])
    psi = np.array([np.zeros((2, 2)), np.diag([0.5, 0.25]), [[0.2, 0.1], [0.1, 0.3]]])
    f = scheduler_features([1.0, 3.0, 10.0], [True, False, True], [0.5, 1.0, 0.0], Q, x, psi, [0.0, -2.0, 5.0])
    assert f.shape == (3, 6)
    expect = np.array(
        [
            [math.log(2.0), 1.0, 0.5, 0.0, math.log(1.0 + 2.0 + 4.0), 0.0],
            [math.log(4.0), 0.0, 1.0, math.log(1.75), 0.0, math.asinh(-2.0)],
            [
                math.log(11.0),
                1.0,
                0.0,
                math.log(1.6),
                math.log(1.0 + 0.09 + 0.16 + 0.12),
                math.asinh(5.0),
            ],
        ]
    )
    np.testing.assert_allclose(f, expect, rtol=1e-14, atol=0)
    # A round-off negative trace or quadratic form counts as 0.
    f = scheduler_features([1.0], [True], [0.5], -np.eye(2)[None] * 1e-18, [[1.0, 1.0]], np.eye(2)[None], [0.0])
    assert f[0, 3] == 0.0 and f[0, 4] == 0.0
    with pytest.raises(InvalidInputError):
        scheduler_features([1.0], [True, False], [0.5], Q[:1], x[:1], psi[:1], [0.0])
    with pytest.raises(InvalidInputError):
        scheduler_features([1.0], [True], [0.5], Q[:1], x[:1, :1], psi[:1], [0.0])


def test_features_in_the_simulator_feed_the_observation() -> None:
    """The env's observation is the simulator's float64 features (its externally driven run's
    views) in float32."""
    env = ReferenceSchedulingEnv(num_systems=3, horizon=30, seed=2)
    sim = env._sim
    draws = _draw_run(np.random.default_rng([2, 0]), 30, 3, sim.d, sim.nh, sim.rows, sim.n, 0, 1)
    gen = sim._run(0, draws, False, external=True)
    views = [next(gen), gen.send([0]), gen.send([])]
    gen.close()
    obs = [env.reset()[0], env.step(0)[0], env.step(3)[0]]
    for k, (v, o) in enumerate(zip(views, obs, strict=True)):
        assert v["k"] == k and v["M"] == 3 and v["C"] == 1
        assert np.array_equal(o[:3, :6], v["features"].astype(np.float32))
        assert np.array_equal(v["features"][:, 1], v["elig_any"].astype(float))
        assert np.array_equal(v["features"][:, 2], v["p_hat"])
        assert v["features"][:, 0].tolist() == [math.log1p(b) for b in v["beta"]]
    assert views[1]["beta"][0] == 1.0 and views[2]["beta"][0] == 2.0  # received at slot 0
    gen = sim._run(0, draws, False, external=True)
    next(gen)
    with pytest.raises(InvalidInputError, match="ranking"):
        gen.send([3])  # not a system


def test_scorer_scores() -> None:
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(5, 6))
    net = _scorer(1, hidden=4)
    (w1, b1), (w2, b2) = ((np.array(lay["weight"]), np.array(lay["bias"])) for lay in net["layers"])
    np.testing.assert_allclose(scorer_scores(net, feats), (np.tanh(feats @ w1.T + b1) @ w2.T + b2)[:, 0], rtol=1e-13)
    relu = dict(net, activation="relu")
    np.testing.assert_allclose(
        scorer_scores(relu, feats), (np.maximum(feats @ w1.T + b1, 0.0) @ w2.T + b2)[:, 0], rtol=1e-13
    )
    # One linear layer: b + sum_j w_j f_j accumulated in order j = 0..5, bit for bit.
    w = rng.normal(size=6)
    linear = {
        "kind": "scorer",
        "features": 6,
        "activation": "tanh",
        "layers": [{"weight": [w.tolist()], "bias": [0.3]}],
    }
    for row, got in zip(feats, scorer_scores(linear, feats), strict=True):
        acc = 0.3
        for j in range(6):
            acc += w[j] * row[j]
        assert got == acc
    bad = [
        dict(net, kind="mlp"),
        dict(net, features=5),
        dict(net, activation="sigmoid"),
        dict(net, layers=[]),
        dict(net, layers=net["layers"][:1]),  # last layer of 4 outputs
        dict(net, layers=[{"weight": [[1.0] * 5], "bias": [0.0]}]),
    ]
    for b in bad:
        with pytest.raises(InvalidInputError):
            scorer_scores(b, feats)
    with pytest.raises(InvalidInputError):
        scorer_scores(net, feats[:, :5])


def test_rank_learned() -> None:
    z = np.zeros(5)
    el = np.array([True, True, False, True, True])
    score = np.array([1.0, 3.0, 9.0, math.nan, 3.0])
    # Ineligible (2) and NaN (3) are never ranked; ties go to the lowest index.
    assert rank("learned", 0, 1, z, z, el, score, z) == [1]
    assert rank("learned", 0, 2, z, z, el, score, z) == [1, 4, 0]
    # The nobody threshold is strict.
    assert rank("learned", 0, 2, z, z, el, score, z, nobody=1.0) == [1, 4]
    assert rank("learned", 0, 1, z, z, el, score, z, nobody=3.0) == []
    assert rank("learned", 0, 1, z, z, np.zeros(5, dtype=bool), score, z) == []
    inf = np.array([-math.inf, -1.0, 0.0, 0.0, 0.0])
    assert rank("learned", 0, 3, z, z, np.ones(5, dtype=bool), inf, z) == [2, 3, 4, 1]


# -- the core's environment against this one ----------------------------------------------------


@pytest.mark.parametrize("plant", ["mountain_car", "linear"])
def test_core_env_equals_the_reference_env_on_the_same_draws(plant: str) -> None:
    """The core's scheduling environment and this one, fed the same draws, give the same
    observations (every feature, asinh(VoI) included), rewards and uplink outcomes slot by slot.

    Unseeded alike they differ in f5 = asinh(VoI) from the first decision on (by up to 0.89 on
    ``Scenario.paper(3)``) while f0..f4 agree: the VoI prices this slot's channel (the MMSE
    covariance V of its fading), and the two draw it from different generators (the core's own
    stream, numpy's ``default_rng([seed, run])``); f0..f4 do not depend on this slot's fading under
    fixed power. Tolerances: the cores agree to ``TOL`` (1e-9) in float64, and an observation is
    float32, so one float32 rounding step (relative 2^-23) on top."""
    from tailwncs import _tailcore
    from tailwncs.reference.sim import make_injected
    from tailwncs.sim import core_input

    sc = Scenario.paper(3, plant=plant, aware_policy="tail_age")
    horizon, seed = 30, 4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tail_age on the linear plant is named on purpose
        cfg = build_config(sc, Method("voi", "kalman", "aware"), runs=1, horizon=horizon, seed=seed)
        env = ReferenceSchedulingEnv(sc, horizon=horizon, seed=seed)
    inj = make_injected(sc, 1, horizon, seed)  # run 0 of default_rng([seed, 0]): the env's episode 0
    core = _tailcore.SchedulingCore([core_input(cfg)[0]], 3, [inj])
    obs, _ = env.reset()
    got = core.reset()[0]
    tol = {"rtol": 2.0**-23 + 1e-9, "atol": 1e-9}
    np.testing.assert_allclose(got.astype(np.float32), obs, **tol)
    # On its own stream the core agrees in every feature but the one that prices this slot's fading.
    own = _tailcore.SchedulingCore([core_input(cfg)[0]], 3).reset()[0].astype(np.float32)
    np.testing.assert_allclose(np.delete(own, 5, axis=1), np.delete(obs, 5, axis=1), **tol)
    assert np.all(own[:, 5] != obs[:, 5])
    with pytest.raises(InvalidInputError, match="`injected`"):
        _tailcore.SchedulingCore([core_input(cfg)[0]], 3, [inj, inj])
    with pytest.raises(InvalidInputError, match="injected.plant"):
        _tailcore.SchedulingCore([core_input(cfg)[0]], 3, [{**inj, "plant": inj["plant"][:, :2]}])
    for k in range(horizon - sc.warmup_slots):
        action = (k * 2) % 4  # every system and "nobody" in turn
        obs, reward, terminated, truncated, info = env.step(action)
        out = core.step(np.array([[action]], dtype=np.int64))
        assert out["reward"][0] == pytest.approx(reward, rel=1e-9, abs=1e-9)
        assert out["scheduled"][0, :1].tolist() == info["scheduled"].tolist()
        assert out["success"][0, :1].tolist() == info["success"].tolist()
        assert bool(out["terminated"][0]) == terminated and bool(out["truncated"][0]) == truncated
        if terminated or truncated:
            break
        np.testing.assert_allclose(out["obs"][0].astype(np.float32), obs, err_msg=f"slot {k}", **tol)
    assert truncated
