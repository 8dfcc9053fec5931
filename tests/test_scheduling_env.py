"""The scheduling environment stepped in the Rust core (issue 20): the gymnasium and SB3 contracts,
and exactly the simulator's runs when fed the decisions of a scheduler (built-in, learned, or
written in Python), bit for bit."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tailwncs
from tailwncs import Method, Scenario, simulate
from tailwncs.errors import InvalidInputError
from tailwncs.rl.scheduler_policy import scorer_decisions
from tailwncs.rl.scheduling import ROW, SchedulingEnv, observed_age, rollout

pytest.importorskip("stable_baselines3")
from tailwncs.rl.scheduling import SchedulingVecEnv  # noqa: E402

K = 60


def _net(seed: int, hidden: int = 8, nobody: float = -0.5) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "kind": "scorer",
        "activation": "tanh",
        "layers": [
            {"weight": rng.normal(size=(hidden, 6)).tolist(), "bias": rng.normal(size=hidden).tolist()},
            {"weight": rng.normal(size=(1, hidden)).tolist(), "bias": [0.0]},
        ],
        "nobody": nobody,
    }


def _full_max_age(obs: np.ndarray) -> np.ndarray:
    """max_age.rs on the batched observations: eligible systems oldest first, then 'nobody'."""
    age = observed_age(obs)
    ok = (obs[..., 1] > 0.5) & (obs[..., 6] > 0.5)
    order = np.argsort(np.where(ok, -age, np.inf), axis=1, kind="stable")
    return np.where(np.take_along_axis(ok, order, axis=1), order, obs.shape[1])


def test_gymnasium_and_sb3_checkers() -> None:
    """Registered with gymnasium: ``gym.make`` builds the env ``tailwncs.rl`` exports, with the
    keyword arguments of its constructor, and the checkers pass on it."""
    import gymnasium as gym
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from tailwncs import rl

    assert rl.SchedulingEnv is SchedulingEnv and rl.SchedulingVecEnv is SchedulingVecEnv
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the observation Box is unbounded
        made = gym.make(rl.SCHEDULING_ENV_ID, num_systems=4, horizon=30)
        assert isinstance(made.unwrapped, SchedulingEnv) and made.unwrapped.num_systems == 4
        check_env(made.unwrapped, skip_render_check=True)
        # Through gymnasium's wrappers, the episode of run 0 of seed 3 as the env itself steps it.
        direct = SchedulingEnv(num_systems=4, horizon=30)
        obs_m, _ = made.reset(seed=3)
        obs_d, _ = direct.reset(seed=3)
        for k in range(30):
            np.testing.assert_array_equal(obs_m, obs_d)
            obs_m, r_m, _, trunc_m, _ = made.step(k % 5)
            obs_d, r_d, _, trunc_d, _ = direct.step(k % 5)
            assert r_m == r_d and trunc_m == trunc_d == (k == 29)
        check_env(
            SchedulingEnv(Scenario.paper(5, channels=2, plant="linear", aware_policy="tail_age"), horizon=30),
            skip_render_check=True,
        )
        sb3_check_env(SchedulingEnv(num_systems=4, horizon=30))


def test_vec_env_contract() -> None:
    env = SchedulingVecEnv(n_envs=3, seed=1, num_systems=(3, 5), horizon=12)
    assert env.num_envs == 3 and env.systems == [3, 5, 3] and env.max_systems == 5
    obs = env.reset()
    assert obs.shape == (3, 5, ROW) and obs.dtype == np.float32
    assert np.all(obs[[0, 2], 3:] == 0.0) and np.all(obs[:, :3, 6] == 1.0)
    for k in range(12):
        obs, rew, dones, infos = env.step(np.full(3, 5))  # nobody transmits
        assert rew.shape == (3,) and rew.dtype == np.float32 and np.all(rew <= 0.0)
        assert np.all(infos[1]["scheduled"] == -1) and infos[0]["stability_cost"].shape == (3,)
        assert infos[1]["control_cost"].shape == (5,) and infos[2]["success"].shape == (1,)
        for i, info in enumerate(infos):  # each environment's own systems' costs, reward = -mean
            # float32 reward: within half its ulp, 2^-24 < 1e-7, of the float64 mean.
            assert np.isclose(-rew[i], np.mean(info["stability_cost"] + info["control_cost"]), rtol=1e-7, atol=0)
        assert np.all(dones == (k == 11))
    assert all(i["TimeLimit.truncated"] and i["terminal_observation"].shape == (5, ROW) for i in infos)
    assert len(env.episode_returns) == 3 and env.episode_lengths == [12, 12, 12]
    with pytest.raises(InvalidInputError, match="actions"):
        env.step(np.full(3, 6))
    with pytest.raises(InvalidInputError, match="actions"):
        env.step(np.full(3, 0.5))


def test_ppo_runs_on_the_vec_env() -> None:
    from stable_baselines3 import PPO

    from tailwncs.rl.scheduler_policy import ScorerPolicy

    env = SchedulingVecEnv(n_envs=2, seed=0, num_systems=(3, 4), horizon=20)
    model = PPO(ScorerPolicy, env, n_steps=20, batch_size=20, n_epochs=1, seed=0, device="cpu")
    model.learn(80)
    assert len(env.episode_returns) >= 4


@pytest.mark.parametrize("scheduler", ["voi", "round_robin", "whittle", "control_aware"])
def test_decisions_injected_reproduce_simulate(scheduler: str) -> None:
    sc = Scenario.paper(4, plant="linear", aware_policy="tail_age")
    res = simulate(sc, Method(scheduler, "kalman", "aware"), runs=3, horizon=K, seed=3, trajectories=True)
    env = SchedulingVecEnv(n_envs=3, seed=3, scenario=sc, horizon=K)
    k = [0]

    def replay(obs: np.ndarray) -> np.ndarray:
        a = np.array([res.trajectories[r]["scheduled"][k[0]] for r in range(3)])
        k[0] += 1
        return np.where(a < 0, env.max_systems, a)

    out = rollout(env, replay)
    for r in range(3):
        assert np.array_equal(out["scheduled"][r, :, 0], res.trajectories[r]["scheduled"])
    assert np.array_equal(out["stability_cost"], res.stability_cost)
    assert np.array_equal(out["control_cost"], res.control_cost)


def test_python_max_age_on_two_channels_is_the_builtin() -> None:
    sc = Scenario.paper(5, channels=2, plant="linear", aware_policy="tail_age")
    res = simulate(sc, Method("max_age", "kalman", "aware"), runs=2, horizon=K, seed=11, trajectories=True)
    out = rollout(SchedulingVecEnv(n_envs=2, seed=11, scenario=sc, horizon=K), _full_max_age)
    for r in range(2):
        assert np.array_equal(out["scheduled"][r], res.trajectories[r]["scheduled"])
    assert np.array_equal(out["stability_cost"], res.stability_cost)
    assert np.array_equal(out["control_cost"], res.control_cost)


def test_learned_scheduler_in_simulate_is_its_greedy_policy_in_the_env() -> None:
    net = _net(4)
    sc = Scenario.paper(5, plant="linear", aware_policy="tail_age")
    res = simulate(sc, Method({"kind": "learned", "net": net}, "kalman", "aware"), runs=2, horizon=K, seed=5,
                   trajectories=True)  # fmt: skip
    env = SchedulingVecEnv(n_envs=2, seed=5, scenario=sc, horizon=K)
    out = rollout(env, lambda obs: scorer_decisions(net, obs))
    for r in range(2):
        assert np.array_equal(out["scheduled"][r, :, 0], res.trajectories[r]["scheduled"])
    assert np.array_equal(out["stability_cost"], res.stability_cost)
    # The net transmits in some slots and leaves others idle.
    sent = res.trajectories[0]["scheduled"] >= 0
    assert 0 < sent.sum() < K


def test_learned_scheduler_against_the_reference() -> None:
    from tailwncs.reference.sim import make_injected

    sc = Scenario.paper(4, channels=2, plant="linear", aware_policy="tail_age")
    meth = Method({"kind": "learned", "net": _net(9, nobody=-2.0)}, "kalman", "aware")
    inj = make_injected(sc, 2, K, 2)
    core = simulate(sc, meth, runs=2, horizon=K, seed=2, injected=inj, trajectories=True)
    ref = tailwncs.reference.simulate(sc, meth, runs=2, horizon=K, seed=2, injected=inj, trajectories=True)
    for r in range(2):
        assert np.array_equal(core.trajectories[r]["scheduled"], ref.trajectories[r]["scheduled"])
    # The same decisions on the same draws: the costs agree to the round-off of the MMSE solves
    # and the look-ahead sums (a few ulps per slot, amplified by at most the loop's gain over K).
    np.testing.assert_allclose(core.stability_cost, ref.stability_cost, rtol=1e-9)
    np.testing.assert_allclose(core.control_cost, ref.control_cost, rtol=1e-9)


def test_learned_scheduler_errors() -> None:
    with pytest.raises(InvalidInputError, match="scheduler"):
        Method({"kind": "learned"}, "kalman", "aware")
    with pytest.raises(InvalidInputError, match="scheduler.path"):
        Method({"kind": "learned", "path": "/nonexistent/scorer.json"}, "kalman", "aware")
    bad = _net(1)
    bad["layers"][1]["weight"] = [[1.0, 2.0]]
    with pytest.raises(InvalidInputError, match="scorer.layers"):
        simulate(
            Scenario.paper(3, plant="linear", aware_policy="tail_age"),
            Method({"kind": "learned", "net": bad}, "kalman", "aware"),
            runs=1,
            horizon=5,
        )


def test_single_env_follows_the_vec_env() -> None:
    single = SchedulingEnv(num_systems=4, horizon=K, seed=8)
    vec = SchedulingVecEnv(n_envs=1, seed=8, num_systems=4, horizon=K)
    o1, _ = single.reset()
    o2 = vec.reset()
    assert np.array_equal(o1, o2[0])
    for k in range(2 * K):
        a = int(k % 5)
        s = single.step(a)
        v = vec.step(np.array([a]))
        assert s[1] == v[1][0]
        if s[2] or s[3]:
            assert np.array_equal(s[0], v[3][0]["terminal_observation"])
            o1, _ = single.reset()
            assert np.array_equal(o1, v[0][0])
        else:
            assert np.array_equal(s[0], v[0][0])


def test_class_descriptors_feed_a_nine_input_scorer() -> None:
    """A heterogeneous fleet: the environments' columns 7-9 are each system's class descriptors
    (the reference's ``class_features``), and a scorer that takes them schedules in ``simulate``
    as its greedy policy on the environment and as the reference simulator on the same draws."""
    from tailwncs.reference.scheduler import class_features
    from tailwncs.reference.scheduling_env import ReferenceSchedulingEnv
    from tailwncs.reference.sim import _Sim, make_injected

    sc = Scenario.from_toml(Path(__file__).parents[1] / "examples" / "fleet3.toml")
    sc = sc.replace(systems=[s.model_copy(update={"path_loss_db": 3.0 * i}) for i, s in enumerate(sc.systems)])
    meth = Method("voi", "kalman", "aware")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = _Sim(tailwncs.sim.build_config(sc, meth, runs=1, horizon=K, seed=0))
    want = np.array([class_features(sim.A[m], sim.Q[m], sim.W[m], sim.gains[m]) for m in range(3)])
    assert len({tuple(r) for r in want.round(6)}) == 3  # three classes the scorer can tell apart
    env = SchedulingVecEnv(n_envs=2, seed=6, scenario=sc, horizon=K)
    env.reset()
    # nalgebra's Schur and LAPACK's eigenvalues of a 2 x 2 agree to a few ulp of rho; 100 ln rho
    # scales that to ~1e-13, and asinh has slope <= 1.
    np.testing.assert_allclose(env.features[0, :, 7:], want, rtol=0, atol=1e-12)
    ref_obs, _ = ReferenceSchedulingEnv(sc, horizon=K, seed=6).reset()
    np.testing.assert_allclose(ref_obs[:, 7:], want.astype(np.float32), rtol=2.0**-23, atol=0)

    rng = np.random.default_rng(11)
    net = _net(11)
    net["layers"][0]["weight"] = rng.normal(size=(8, 9)).tolist()
    res = simulate(sc, Method({"kind": "learned", "net": net}, "kalman", "aware"), runs=2, horizon=K, seed=6,
                   trajectories=True)  # fmt: skip
    out = rollout(SchedulingVecEnv(n_envs=2, seed=6, scenario=sc, horizon=K), lambda obs: scorer_decisions(net, obs))
    for r in range(2):
        assert np.array_equal(out["scheduled"][r, :, 0], res.trajectories[r]["scheduled"])
    blind = dict(net, layers=[dict(net["layers"][0]), net["layers"][1]])
    mask = np.r_[np.ones(6), np.zeros(3)]  # the same net with the class descriptors weighed 0
    blind["layers"][0]["weight"] = (np.asarray(net["layers"][0]["weight"]) * mask).tolist()
    blind_res = simulate(sc, Method({"kind": "learned", "net": blind}, "kalman", "aware"), runs=2, horizon=K, seed=6,
                         trajectories=True)  # fmt: skip
    assert any(not np.array_equal(blind_res.trajectories[r]["scheduled"], res.trajectories[r]["scheduled"])
               for r in range(2))  # fmt: skip
    inj = make_injected(sc, 2, K, 2)
    core = simulate(sc, Method({"kind": "learned", "net": net}, "kalman", "aware"), runs=2, horizon=K, seed=2,
                    injected=inj, trajectories=True)  # fmt: skip
    ref = tailwncs.reference.simulate(sc, Method({"kind": "learned", "net": net}, "kalman", "aware"), runs=2,
                                      horizon=K, seed=2, injected=inj, trajectories=True)  # fmt: skip
    for r in range(2):
        assert np.array_equal(core.trajectories[r]["scheduled"], ref.trajectories[r]["scheduled"])
