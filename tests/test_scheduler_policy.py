"""The learned scheduler's policy (issue 20): ScorerPolicy's SB3 contract, masking, permutation
equivariance and padding invariance, the plain-weight export against model.predict, and a short
train_scheduler run on a toy scheduling env that measurably improves the return."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from tailwncs.errors import InvalidInputError
from tailwncs.rl.scheduler_policy import ROW, scorer_decisions, scorer_scores

gym = pytest.importorskip("gymnasium")

M_MAX = 6


def _obs(rng: np.random.Generator, b: int, m_max: int = M_MAX, p_elig: float = 0.7) -> np.ndarray:
    """Random observations (B, M_max, ROW): a random number of valid rows (random features and
    class descriptors), the rest zero padding."""
    o = np.zeros((b, m_max, ROW), dtype=np.float32)
    for i in range(b):
        m = int(rng.integers(1, m_max + 1))
        o[i, :m, :6] = rng.normal(size=(m, 6))
        o[i, :m, 7:] = rng.normal(size=(m, ROW - 7))
        o[i, :m, 1] = rng.random(m) < p_elig
        o[i, :m, 6] = 1.0
    return o


class ToyScheduling(gym.Env):
    """M systems padded to M_max rows with random features; picking eligible system a earns
    f0_a - 0.5, anything else earns 0. The best action: the eligible row of largest f0 if it beats
    0.5, else nobody; a uniform policy loses about 0.3 per step."""

    def __init__(self, m: int, m_max: int = M_MAX, horizon: int = 16) -> None:
        self.m, self.m_max, self.horizon = m, m_max, horizon
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(m_max, ROW), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(m_max + 1)

    def _draw(self) -> np.ndarray:
        o = np.zeros((self.m_max, ROW), dtype=np.float32)
        o[: self.m, :6] = self.np_random.normal(size=(self.m, 6))
        o[: self.m, 1] = self.np_random.random(self.m) < 0.7
        o[: self.m, 6] = 1.0
        return o

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        self.o = self._draw()
        return self.o, {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = int(action)
        r = float(self.o[a, 0]) - 0.5 if a < self.m and self.o[a, 1] else 0.0
        self.t += 1
        self.o = self._draw()
        return self.o, r, False, self.t >= self.horizon, {}


def _toy_vec_env(n_envs: int = 8, ms: tuple[int, ...] = (2, 4, 6)):  # noqa: ANN202 - a DummyVecEnv
    from stable_baselines3.common.vec_env import DummyVecEnv

    def make(m: int):  # noqa: ANN202
        return lambda: ToyScheduling(m)

    return DummyVecEnv([make(ms[i % len(ms)]) for i in range(n_envs)])


def _model(m_max: int = M_MAX, seed: int = 0, **policy_kwargs):  # noqa: ANN202 - a PPO
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tailwncs.rl.scheduler_policy import ScorerPolicy

    env = DummyVecEnv([lambda: ToyScheduling(m_max, m_max)])
    return PPO(ScorerPolicy, env, n_steps=16, batch_size=16, seed=seed, policy_kwargs=policy_kwargs)


def _probs(policy, obs: np.ndarray) -> np.ndarray:  # noqa: ANN001
    import torch

    with torch.no_grad():
        return policy.get_distribution(torch.as_tensor(obs)).distribution.probs.numpy()


def _values(policy, obs: np.ndarray) -> np.ndarray:  # noqa: ANN001
    import torch

    with torch.no_grad():
        return policy.predict_values(torch.as_tensor(obs)).numpy()


def test_policy_shapes_and_sb3_contract() -> None:
    pytest.importorskip("stable_baselines3")
    import torch

    model = _model()
    pol = model.policy
    obs = torch.as_tensor(_obs(np.random.default_rng(0), 5))
    actions, values, log_prob = pol(obs)
    assert actions.shape == (5,) and values.shape == (5, 1) and log_prob.shape == (5,)
    v, lp, ent = pol.evaluate_actions(obs, actions.float().reshape(-1, 1).long().flatten())
    assert v.shape == (5, 1) and lp.shape == (5,) and ent.shape == (5,)
    assert torch.allclose(lp, log_prob)
    assert pol.action_logits(obs).shape == (5, M_MAX + 1)
    assert pol.predict_values(obs).shape == (5, 1)
    a, _ = model.predict(obs.numpy()[0], deterministic=True)  # unbatched
    assert np.ndim(a) == 0 and 0 <= int(a) <= M_MAX
    assert float(pol.nobody.detach()) == 0.0
    # Only the scorer, nobody and the critic carry parameters.
    names = {n.split(".")[0] for n, _ in pol.named_parameters()}
    assert names == {"scorer", "nobody", "value_embed", "value_head"}


def test_policy_rejects_wrong_spaces() -> None:
    pytest.importorskip("stable_baselines3")
    from tailwncs.rl.scheduler_policy import ScorerPolicy

    box = gym.spaces.Box(-np.inf, np.inf, shape=(4, ROW), dtype=np.float32)
    with pytest.raises(InvalidInputError):
        ScorerPolicy(box, gym.spaces.Discrete(4), lambda _: 3e-4)
    with pytest.raises(InvalidInputError):
        ScorerPolicy(gym.spaces.Box(-1, 1, shape=(4, 6)), gym.spaces.Discrete(5), lambda _: 3e-4)
    with pytest.raises(InvalidInputError):
        ScorerPolicy(box, gym.spaces.Discrete(5), lambda _: 3e-4, activation="sigmoid")


def test_masked_rows_are_never_chosen() -> None:
    pytest.importorskip("stable_baselines3")
    rng = np.random.default_rng(1)
    model = _model()
    obs = _obs(rng, 64, p_elig=0.5)
    masked = (obs[..., 6] == 0) | (obs[..., 1] == 0)
    obs[..., 0] = np.where(masked, 50.0, obs[..., 0])  # large features on masked rows change nothing
    obs[:3, :, 1] = 0.0  # nobody eligible: only "nobody" is left
    masked[:3] = True
    p = _probs(model.policy, obs)
    assert np.all(p[:, :M_MAX][masked] < 1e-30)
    assert np.allclose(p.sum(axis=1), 1.0, atol=1e-6)
    assert np.allclose(p[:3, M_MAX], 1.0)
    for det in (True, False):
        for _ in range(20 if not det else 1):
            a, _ = model.predict(obs, deterministic=det)
            picked = a < M_MAX
            assert not np.any(masked[np.flatnonzero(picked), a[picked]])
    spec_a = scorer_decisions(_export(model), obs)
    assert not np.any(masked[np.flatnonzero(spec_a < M_MAX), spec_a[spec_a < M_MAX]])


def test_permutation_equivariance() -> None:
    pytest.importorskip("stable_baselines3")
    rng = np.random.default_rng(2)
    model = _model(hidden=(16, 8))
    obs = _obs(rng, 16)
    perm = rng.permutation(M_MAX)
    obs_p = obs[:, perm]
    p, pp = _probs(model.policy, obs), _probs(model.policy, obs_p)
    np.testing.assert_allclose(pp[:, :M_MAX], p[:, perm], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(pp[:, M_MAX], p[:, M_MAX], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(_values(model.policy, obs_p), _values(model.policy, obs), rtol=1e-5, atol=1e-6)


def test_fewer_valid_rows_equal_a_smaller_m_max() -> None:
    """The same weights on M = 3 systems padded to M_max = 6 rows and on M_max = 3: the systems'
    and nobody's probabilities and the value agree (padding is invisible)."""
    pytest.importorskip("stable_baselines3")
    rng = np.random.default_rng(3)
    big, small = _model(M_MAX), _model(3)
    small.policy.load_state_dict(big.policy.state_dict())
    obs_small = _obs(rng, 10, m_max=3)
    obs_small[:, :, 6] = 1.0
    obs_small[:, :, 0] = rng.normal(size=(10, 3))
    obs_big = np.zeros((10, M_MAX, ROW), dtype=np.float32)
    obs_big[:, [0, 2, 5]] = obs_small  # padding rows anywhere
    pb, ps = _probs(big.policy, obs_big), _probs(small.policy, obs_small)
    np.testing.assert_allclose(pb[:, [0, 2, 5, M_MAX]], ps, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(_values(big.policy, obs_big), _values(small.policy, obs_small), rtol=1e-5, atol=1e-6)


def _export(model):  # noqa: ANN001, ANN202
    from tailwncs.rl.scheduler_policy import export_scorer

    return export_scorer(model)


@pytest.mark.parametrize(
    ("activation", "hidden", "features"),
    [("tanh", (32, 32), 6), ("relu", (16,), 6), ("tanh", (), 6), ("tanh", (8,), 9)],
)
def test_export_round_trip_equals_predict(activation: str, hidden: tuple[int, ...], features: int) -> None:
    pytest.importorskip("stable_baselines3")
    import torch

    from tailwncs.rl.scheduler_policy import scorer_inputs

    rng = np.random.default_rng(4)
    model = _model(seed=7, activation=activation, hidden=hidden, features=features)
    with torch.no_grad():  # a nonzero nobody, so both outcomes occur
        model.policy.nobody.fill_(0.005)
    spec = json.loads(json.dumps(_export(model)))  # survives JSON
    assert spec["kind"] == "scorer" and spec["features"] == features and spec["activation"] == activation
    assert [len(layer["bias"]) for layer in spec["layers"]] == [*hidden, 1]
    assert spec["layers"][0]["weight"] and len(spec["layers"][0]["weight"][0]) == features
    assert spec["nobody"] == pytest.approx(0.005)
    obs = _obs(rng, 2000)
    inputs = scorer_inputs(obs.astype(np.float64), features)
    with torch.no_grad():
        s_torch = model.policy.scores(torch.as_tensor(obs)).double().numpy()
    np.testing.assert_allclose(scorer_scores(spec, inputs), s_torch, rtol=1e-5, atol=1e-6)
    got = scorer_decisions(spec, obs)
    want, _ = model.predict(obs, deterministic=True)
    # The float64 logits' margin between the top two: compare where float32 cannot flip the order.
    ok = (obs[..., 6] != 0) & (obs[..., 1] != 0)
    logits = np.concatenate([np.where(ok, scorer_scores(spec, inputs), -np.inf), np.full((len(obs), 1), 0.005)], 1)
    top2 = np.sort(logits, axis=1)[:, -2:]
    clear = (top2[:, 1] - top2[:, 0]) > 1e-4
    assert clear.mean() > 0.9
    np.testing.assert_array_equal(got[clear], want[clear])
    assert np.any(got == M_MAX) and np.any(got < M_MAX)


def test_scorer_decisions_semantics() -> None:
    """score = f0; chosen iff eligible, valid and score > nobody (strict), best first, ties to the
    lowest index, NaN never."""
    spec = {
        "kind": "scorer",
        "features": 6,
        "activation": "tanh",
        "layers": [{"weight": [[1.0, 0, 0, 0, 0, 0]], "bias": [0.0]}],
        "nobody": 0.5,
    }
    obs = np.zeros((6, 4, ROW))
    obs[..., 1] = obs[..., 6] = 1.0
    obs[0, :, 0] = [0.1, 0.9, 0.9, 0.3]  # tie -> lowest index
    obs[1, :, 0] = [0.5, 0.5, 0.2, 0.1]  # equal to nobody -> nobody (strict)
    obs[2, :, 0] = [2.0, 0.7, 0.1, 0.1]
    obs[2, 0, 1] = 0.0  # best is ineligible -> next
    obs[3, :, 0] = [np.nan, 0.6, 0.1, 0.1]  # NaN never chosen
    obs[4, :, 0] = [3.0, 0.1, 0.1, 0.1]
    obs[4, 0] = 0.0
    obs[4, 0, 0] = 3.0  # a padding row (valid == 0) -> never chosen
    obs[5, :, 0] = [0.0, 0.0, 0.0, 0.6]
    np.testing.assert_array_equal(scorer_decisions(spec, obs), [1, 4, 1, 1, 4, 3])
    with pytest.raises(InvalidInputError):
        scorer_decisions(spec, obs[0])
    with pytest.raises(InvalidInputError):
        scorer_decisions({**spec, "kind": "mlp"}, obs)
    with pytest.raises(InvalidInputError):
        scorer_decisions({**spec, "layers": [{"weight": [[1.0] * 5], "bias": [0.0]}]}, obs)


def test_save_load_round_trip(tmp_path) -> None:  # noqa: ANN001
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from tailwncs.rl.scheduler_policy import ScorerPolicy

    model = _model(hidden=(8, 4), activation="relu")
    model.learn(64)
    obs = _obs(np.random.default_rng(5), 50)
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip")
    assert loaded.policy.hidden == [8, 4] and loaded.policy.activation == "relu"
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    model.policy.save(str(tmp_path / "p.pt"))
    pol = ScorerPolicy.load(str(tmp_path / "p.pt"))
    np.testing.assert_array_equal(pol.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert _export(loaded) == _export(model)


def test_train_scheduler_on_toy_env_learns_and_writes_files(tmp_path) -> None:  # noqa: ANN001
    pytest.importorskip("stable_baselines3")
    from tailwncs.rl.train_scheduler import plot_learning_curve, train_scheduler

    res = train_scheduler(
        env=_toy_vec_env(8),
        total_steps=8 * 64 * 24,
        n_steps=64,
        batch_size=128,
        learning_rate=3e-3,
        seed=0,
        out=tmp_path,
        name="toy",
        hidden=(16,),
        progress=False,
        command="tailwncs train-scheduler --toy",
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["toy.json", "toy_ppo.zip", "toy_returns.csv"]
    assert res.weights_path == tmp_path / "toy.json" and res.log_path == tmp_path / "toy_returns.csv"
    with res.log_path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["step", "mean_return", "wall_s"] and len(rows) == len(res.returns) >= 20
    assert [int(r["step"]) for r in rows] == sorted(int(r["step"]) for r in rows)
    r = res.returns
    # A uniform policy earns about -0.3 per step (16-step episodes); the greedy one about +0.5.
    assert r[:3].mean() < 0 < r[-3:].mean(), r
    weights = json.loads(res.weights_path.read_text())
    meta = weights["meta"]
    assert meta == res.meta
    t = meta["timing"]
    assert {"env_step_s", "policy_forward_s", "collection_other_s", "ppo_update_s", "total_wall_s"} <= set(t)
    assert t["env_step_s"] > 0 and t["policy_forward_s"] > 0 and t["ppo_update_s"] > 0
    assert t["env_step_s"] + t["policy_forward_s"] + t["ppo_update_s"] <= t["total_wall_s"]
    assert meta["hyperparameters"]["n_steps"] == 64 and meta["seed"] == 0
    assert {"tailwncs", "stable_baselines3", "torch"} <= set(meta["versions"])
    assert meta["command"] == "tailwncs train-scheduler --toy"
    assert weights["kind"] == "scorer"
    assert {k: v for k, v in weights.items() if k != "meta"} == res.spec
    # The exported scorer acts like the trained policy: it beats "always nobody" on fresh draws.
    obs = _obs(np.random.default_rng(6), 4000)
    a = scorer_decisions(res.spec, obs)
    picked = np.flatnonzero(a < M_MAX)
    assert picked.size and (obs[picked, a[picked], 0] - 0.5).mean() > 0
    png = plot_learning_curve(res.log_path, tmp_path / "toy_curve.png")
    assert png.is_file() and png.stat().st_size > 1000


def test_train_scheduler_validates() -> None:
    pytest.importorskip("stable_baselines3")
    from tailwncs.rl.train_scheduler import train_scheduler

    with pytest.raises(InvalidInputError):
        train_scheduler(num_systems=(3, 0), env=_toy_vec_env(2))
    with pytest.raises(InvalidInputError):
        train_scheduler(total_steps=0, env=_toy_vec_env(2))


def test_train_scheduler_on_scheduling_vec_env(tmp_path) -> None:  # noqa: ANN001
    """A smoke run on the real SchedulingVecEnv (skipped until tailwncs.rl.scheduling exists)."""
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("tailwncs.rl.scheduling")
    from tailwncs.rl.train_scheduler import train_scheduler

    res = train_scheduler(
        num_systems=(3, 6),
        n_envs=2,
        horizon=10,
        total_steps=2 * 16 * 2,
        n_steps=16,
        out=tmp_path,
        progress=False,
        hidden=(8,),
        class_features=True,
    )
    assert res.weights_path.is_file() and res.spec["kind"] == "scorer"
    meta = json.loads(res.weights_path.read_text())["meta"]
    assert meta["env"] == "SchedulingVecEnv" and meta["max_systems"] == 6
    # A scorer of the features and the class descriptors, which the simulator runs.
    assert res.spec["features"] == 9 and len(res.spec["layers"][0]["weight"][0]) == 9
    assert "class descriptors" in meta["observation"]
    from tailwncs import Method, Scenario, simulate

    r = simulate(Scenario.paper(3), Method({"kind": "learned", "path": str(res.weights_path)}, "kalman", "aware"),
                 runs=1, horizon=20)  # fmt: skip
    assert r.summary()["diverged_runs"] == 0


def test_train_scheduler_on_a_family_runs_one_drawn_fleet_per_environment(tmp_path) -> None:  # noqa: ANN001
    """``train-scheduler --family``: a fleet per episode from a pool of the family's draws (episode j
    of environment i on fleet (i + j E) mod P, its classes and M on one sub-channel), and the
    scorer's meta records the family it saw."""
    pytest.importorskip("stable_baselines3")
    from tailwncs.family import Family
    from tailwncs.rl.scheduling import SchedulingVecEnv
    from tailwncs.rl.train_scheduler import train_scheduler

    fam = Family(classes=(2, 3), num_systems=(3, 8))
    draws = fam.draw(1, 5)
    env = SchedulingVecEnv(n_envs=2, pool=[d.scenario() for d in draws], num_systems=8, horizon=8)
    env.reset()
    seen = [env.systems]
    # Nobody transmits: no plant leaves the bound in 8 slots, so every episode ends at its horizon.
    for _ in range(3):
        dones = np.zeros(2, dtype=bool)
        while not dones.any():  # the horizon less the warm-up slots
            _, _, dones, infos = env.step(np.full(2, env.max_systems))
        assert dones.all() and [i["stability_cost"].size for i in infos] == seen[-1]
        seen.append(env.systems)
    assert seen == [[draws[(i + 2 * j) % 5].num_systems for i in range(2)] for j in range(4)]
    # The pool's episode is the simulator's run of that fleet: its first observation is that of a
    # batch of the one fleet started at the same run index.
    from tailwncs import _tailcore
    from tailwncs.sim import Method, build_config, core_input

    def cfg(s):  # noqa: ANN001, ANN202
        return core_input(build_config(s, Method("voi", "kalman", "aware"), runs=1, horizon=8, seed=0))[0]

    pooled = _tailcore.SchedulingCore([cfg(d.scenario()) for d in draws], 8, None, 2)
    first = pooled.reset()
    for i in range(2):
        # Environment i of a one-environment batch runs run index j; environment i here runs i.
        alone_obs = _tailcore.SchedulingCore([cfg(draws[i].scenario())] * (i + 1), 8).reset()[i]
        assert np.array_equal(first[i], alone_obs)
    res = train_scheduler(
        family=fam, draw_seed=1, n_envs=3, horizon=10, total_steps=3 * 16, n_steps=16, out=tmp_path,
        progress=False, hidden=(8,),
    )  # fmt: skip
    meta = json.loads(res.weights_path.read_text())["meta"]
    # 48 steps of 10-slot episodes over 3 environments: 5 episodes, and a round of environments.
    assert meta["pool"] == 8 and "fleets 0-7 of draw seed 1, one per episode" in meta["family"]
    assert meta["num_systems"] == sorted({d.num_systems for d in fam.draw(1, 8)})
    assert meta["max_systems"] == max(meta["num_systems"]) and meta["family_ranges"] == fam.ranges()
    assert meta["plant"] == "mountain_car"


def test_train_scheduler_fleet_per_environment_and_bad_fleet_per(tmp_path) -> None:  # noqa: ANN001
    """``--fleet-per environment`` (how the shipped ``scheduler_family`` was trained): environment i
    keeps fleet i of the draw for the run; another value is refused by name."""
    pytest.importorskip("stable_baselines3")
    from tailwncs.errors import InvalidInputError
    from tailwncs.family import Family
    from tailwncs.rl.train_scheduler import train_scheduler

    fam = Family(classes=(2, 3), num_systems=(3, 5))
    kw = {"family": fam, "n_envs": 2, "horizon": 10, "total_steps": 32, "n_steps": 16, "progress": False}
    res = train_scheduler(out=tmp_path, hidden=(8,), fleet_per="environment", **kw)
    meta = json.loads(res.weights_path.read_text())["meta"]
    assert meta["num_systems"] == [d.num_systems for d in fam.draw(1, 2)] and meta["pool"] is None
    assert "fleets 0-1 of draw seed 1, one per environment" in meta["family"]
    with pytest.raises(InvalidInputError, match="`fleet_per`"):
        train_scheduler(out=tmp_path, fleet_per="slot", **kw)
