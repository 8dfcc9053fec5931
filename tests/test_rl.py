"""RL: the env contract, the vector env against single envs, export equivalence with SB3, and a
short training run that measurably improves the return."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import tailwncs.rl as rl  # noqa: E402
from tailwncs.errors import InvalidInputError  # noqa: E402
from tailwncs.policy import actions  # noqa: E402
from tailwncs.scenario import SystemConfig  # noqa: E402


@pytest.mark.parametrize("objective", ["tail", "classic"])
@pytest.mark.parametrize("plant", ["linear", "mountain_car"])
def test_env_passes_gymnasium_check_env(objective: str, plant: str) -> None:
    from gymnasium.utils.env_checker import check_env

    env = rl.TailControlEnv(SystemConfig(plant=plant), objective=objective)
    check_env(env, skip_render_check=True)


def test_env_is_registered_and_passes_sb3_check_env() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(rl.ENV_ID)
    check_env(env.unwrapped, warn=False)
    assert sb3 is not None


def test_env_reward_is_minus_stage_cost_and_horizon_truncates() -> None:
    env = rl.TailControlEnv(objective="tail", horizon=5)
    x, _ = env.reset(seed=3)
    A, B, _, Q, Y, eta, _ = SystemConfig().matrices()
    total_steps = 0
    for _ in range(5):
        u = np.array([0.7], dtype=np.float32)
        x_prev = env._x.copy()
        x, r, term, trunc, info = env.step(u)
        tail = np.any(np.abs(x_prev) > eta)
        expected = -(x_prev @ Q @ x_prev * tail + 0.7**2 * Y[0, 0])
        assert r == pytest.approx(expected, rel=1e-6)
        assert not term
        total_steps += 1
    assert trunc and total_steps == 5


def test_classic_objective_has_no_dead_band() -> None:
    env = rl.TailControlEnv(objective="classic", init_range=0.01)
    env.reset(seed=0)
    _, r, *_ = env.step(np.zeros(1, dtype=np.float32))
    assert r < 0  # a tiny state still costs under eta = 0
    env = rl.TailControlEnv(objective="tail", init_range=0.01)
    env.reset(seed=0)
    _, r, *_ = env.step(np.zeros(1, dtype=np.float32))
    assert r == 0.0  # inside the tail band and no action: zero cost


def test_vec_env_matches_single_envs() -> None:
    pytest.importorskip("stable_baselines3")
    n, seed, horizon = 4, 11, 7
    vec = rl.TailControlVecEnv(n_envs=n, seed=seed, horizon=horizon)
    singles = [rl.TailControlEnv(horizon=horizon) for _ in range(n)]
    for i, e in enumerate(singles):
        e.np_random = np.random.default_rng([seed, i])
        e._x = e.np_random.uniform(-e.init_range, e.init_range, size=e.plant.d)
        e._t = 0
    obs = vec.reset()
    np.testing.assert_allclose(obs, np.stack([e._x for e in singles]).astype(np.float32))
    act_rng = np.random.default_rng(0)
    for _step in range(2 * horizon + 3):
        a = act_rng.uniform(-12, 12, size=(n, 1)).astype(np.float32)
        obs, rew, dones, infos = vec.step(a)
        for i, e in enumerate(singles):
            o, r, _, trunc, _ = e.step(a[i])
            assert r == pytest.approx(float(rew[i]), rel=1e-6, abs=1e-6)
            assert bool(dones[i]) == trunc
            if trunc:
                np.testing.assert_allclose(infos[i]["terminal_observation"], o, rtol=1e-6)
                e._x = e.np_random.uniform(-e.init_range, e.init_range, size=e.plant.d)
                e._t = 0
                o = e._x.astype(np.float32)
            np.testing.assert_allclose(obs[i], o, rtol=1e-6, atol=1e-6)
    assert len(vec.episode_returns) == 2 * n


def test_bad_objective_is_rejected() -> None:
    with pytest.raises(InvalidInputError, match="objective"):
        rl.TailControlEnv(objective="median")


@pytest.mark.parametrize("policy", ["linear", "mlp"])
def test_exported_ppo_actor_matches_sb3_predict(policy: str) -> None:
    pytest.importorskip("torch")
    from stable_baselines3 import PPO

    from tailwncs.rl.export import export_sb3

    env = rl.TailControlVecEnv(n_envs=2, seed=0)
    pi = [] if policy == "linear" else [16, 16]
    model = PPO("MlpPolicy", env, n_steps=50, batch_size=50, seed=0, policy_kwargs={"net_arch": {"pi": pi, "vf": [8]}})
    model.learn(100)
    spec = export_sb3(model)
    states = np.random.default_rng(1).uniform(-4, 4, size=(200, 2))
    sb3, _ = model.predict(states.astype(np.float32), deterministic=True)
    np.testing.assert_allclose(actions(spec, states), sb3, rtol=1e-6, atol=1e-6)


def test_exported_sac_actor_matches_sb3_predict() -> None:
    pytest.importorskip("torch")
    from stable_baselines3 import SAC

    from tailwncs.rl.export import export_sb3

    env = rl.TailControlVecEnv(n_envs=1, seed=0)
    model = SAC("MlpPolicy", env, learning_starts=10, seed=0, policy_kwargs={"net_arch": [16, 16]})
    model.learn(60)
    spec = export_sb3(model)
    states = np.random.default_rng(2).uniform(-4, 4, size=(200, 2))
    sb3, _ = model.predict(states.astype(np.float32), deterministic=True)
    np.testing.assert_allclose(actions(spec, states), sb3, rtol=1e-6, atol=1e-6)


def test_short_training_improves_the_return(tmp_path) -> None:
    pytest.importorskip("torch")
    from tailwncs.rl.train import train

    r = train("tail", "ppo", "mlp", epochs=8, episodes_per_epoch=200, seed=0, out=tmp_path, progress=False, command="t")
    assert r.policy_path.exists() and r.log_path.exists()
    assert len(r.returns) == 8
    # The untrained Gaussian policy lets the unstable plant run away (discounted return ~ -1e5);
    # eight PPO epochs must bring the (negative) return at least five times closer to zero.
    assert r.returns[-1] > r.returns[0] / 5, r.returns


def test_training_leaves_no_folder_in_the_temp_directory(tmp_path, monkeypatch) -> None:
    pytest.importorskip("torch")
    import tempfile

    from tailwncs.rl.train import train

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    train(
        "tail",
        "ppo",
        "linear",
        epochs=1,
        episodes_per_epoch=8,
        seed=0,
        out=tmp_path / "out",
        progress=False,
        command="t",
    )
    # (torch may cache its own compiler folder there; SB3's logger folders are what we prevent)
    assert list(scratch.glob("SB3-*")) == []
