"""Learned scheduling (issue 20): the uplink scheduler as the agent, every system's predictor and
controller held fixed, each step one slot of the simulator, stepped in the Rust core.

``SchedulingVecEnv`` is stable-baselines3's ``VecEnv`` over a batch of WNCS (their M may differ);
``SchedulingEnv`` is one of them as a gymnasium ``Env``. Both are exactly the simulator's runs fed
the agent's decisions: environment i's episode j is run ``i + j * n_envs`` of
``simulate(scenario, method, seed=seed, horizon=horizon)``, so given the decisions a built-in
scheduler made there they reproduce its results bit for bit (tested).

Observation (M_max, 10): per system what the base station knows before the slot, each system on
its best channel (``tailcore/src/scheduler/learned.rs``): ln(1 + AoI), eligibility, p_hat,
ln(1 + tr(Q Psi)), ln(1 + x_hat^T Q x_hat), asinh(value of information), then 1, then the
system's three class descriptors, asinh(100 ln rho(A)), asinh(1000 tr(Q W)) and log10 of its
channel gain (all 0 for padding rows, up to ``max_systems``). Action: on one channel
``Discrete(M_max + 1)``, the system that transmits (a pick that cannot reach gamma_0 is passed
over) or ``M_max`` = nobody; on C channels ``MultiDiscrete([M_max + 1] * C)``, a ranking (longer
rankings are accepted by ``step``: systems further down stand in for picks that find no
channel). Reward: minus the slot's stage cost (eq. 7) averaged over the systems; a plant leaving
the divergence bound ends the episode and its slot's mean cost counts for every slot left.

``rollout`` runs a scheduler written in Python (a callable on the batched observations) through
the vector env: trying a rule needs no Rust (``examples/python_scheduler.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from .. import _tailcore
from .._convert import integer
from ..errors import InvalidInputError
from ..scenario import Scenario
from ..sim import PREDICTORS, Method, build_config, core_input
from ._vec import VecEnvAttrs
from .scheduler_policy import FEATURES, ROW  # the observation row's layout: the scorer's

ScenarioArg = Scenario | Sequence[Scenario] | Callable[[int], Scenario] | None


def _scenarios(scenario: ScenarioArg, num_systems: int | Sequence[int], n_envs: int) -> list[Scenario]:
    """Each environment's scenario: ``scenario`` itself, a sequence of scenarios dealt to the
    environments in turn (a family's fleets), ``scenario(M)``, or ``Scenario.paper(M)`` with M =
    ``num_systems`` (a sequence is dealt to the environments in turn)."""
    if isinstance(scenario, Scenario):
        return [scenario] * n_envs
    if isinstance(scenario, (list, tuple)):
        if not scenario or not all(isinstance(s, Scenario) for s in scenario):
            raise InvalidInputError("invalid `scenario`: expected a non-empty sequence of Scenarios")
        return [scenario[i % len(scenario)] for i in range(n_envs)]
    ms = [num_systems] if isinstance(num_systems, (int, np.integer)) else list(num_systems)
    if not ms:
        raise InvalidInputError("invalid `num_systems`: expected an integer or a non-empty sequence, got []")
    ms = [integer(m, "num_systems", minimum=1) for m in ms]
    make = scenario if scenario is not None else Scenario.paper
    if not callable(make):
        raise InvalidInputError(
            f"invalid `scenario`: expected a Scenario, a callable M -> Scenario or None, got {type(scenario).__name__}"
        )
    cache: dict[int, Scenario] = {}
    out = []
    for i in range(n_envs):
        m = ms[i % len(ms)]
        if m not in cache:
            sc = make(m)
            if not isinstance(sc, Scenario):
                raise InvalidInputError(
                    f"invalid `scenario`: the callable returned {type(sc).__name__}, not a Scenario"
                )
            cache[m] = sc
        out.append(cache[m])
    return out


class _Batch:
    """The core's batch and what the Python side keeps of it."""

    def __init__(
        self,
        n_envs: int,
        seed: int,
        scenario: ScenarioArg,
        num_systems: int | Sequence[int],
        max_systems: int | None,
        predictor: str,
        policy: str | dict[str, Any],
        horizon: int,
        pool: Sequence[Scenario] | None = None,
    ) -> None:
        self.n_envs = integer(n_envs, "n_envs", minimum=1)
        self.horizon = integer(horizon, "horizon", minimum=1)
        if predictor not in PREDICTORS:
            raise InvalidInputError(f"invalid `predictor`: expected one of {', '.join(PREDICTORS)}, got {predictor!r}")
        self.method = Method("voi", predictor, policy)
        # A pool: every environment's episodes cycle through its scenarios (the core's pooled batch).
        self.pooled = pool is not None
        if pool is not None:
            if not pool or not all(isinstance(s, Scenario) for s in pool):
                raise InvalidInputError("invalid `pool`: expected a non-empty sequence of Scenarios")
            self.scenarios = list(pool)
        else:
            self.scenarios = _scenarios(scenario, num_systems, self.n_envs)
        largest = max(s.num_systems for s in self.scenarios)
        self.max_systems = largest if max_systems is None else integer(max_systems, "max_systems", minimum=1)
        if self.max_systems < largest:
            raise InvalidInputError(
                f"invalid `max_systems`: expected at least every environment's M ({largest}), got {self.max_systems}"
            )
        for s in self.scenarios:
            if self.horizon <= s.warmup_slots:
                raise InvalidInputError(
                    f"invalid `horizon`: expected more slots than the {s.warmup_slots} warm-up slots, got {horizon}"
                )
        self.build(integer(seed, "seed", minimum=0))

    def build(self, seed: int) -> None:
        self.seed = seed
        cache: dict[int, dict[str, Any]] = {}
        cfgs = []
        for s in self.scenarios:
            if id(s) not in cache:
                cache[id(s)] = core_input(build_config(s, self.method, runs=1, horizon=self.horizon, seed=seed))[0]
            cfgs.append(cache[id(s)])
        self.core = _tailcore.SchedulingCore(cfgs, self.max_systems, None, self.n_envs if self.pooled else None)
        self.systems = list(self.core.systems)
        self.channels = list(self.core.channels)
        self.max_channels = int(self.core.max_channels)

    def current(self) -> tuple[list[int], list[int]]:
        """Each environment's M and C in its current episode (a pool's change at every reset)."""
        if self.pooled:
            self.systems, self.channels = list(self.core.systems), list(self.core.channels)
        return self.systems, self.channels

    def spaces(self) -> tuple[gym.spaces.Box, gym.spaces.Space]:
        obs = gym.spaces.Box(-np.inf, np.inf, shape=(self.max_systems, ROW), dtype=np.float32)
        act: gym.spaces.Space
        if self.max_channels == 1:
            act = gym.spaces.Discrete(self.max_systems + 1)
        else:
            act = gym.spaces.MultiDiscrete([self.max_systems + 1] * self.max_channels)
        return obs, act

    def actions(self, actions: Any) -> np.ndarray:
        a = np.asarray(actions)
        if a.dtype.kind not in "iu":
            if a.dtype.kind == "f" and np.all(np.isfinite(a)) and np.all(a == np.round(a)):
                a = a.astype(np.int64)
            else:
                raise InvalidInputError(f"invalid `actions`: expected integers, got dtype {a.dtype}")
        a = a.astype(np.int64).reshape(self.n_envs, -1)
        if a.shape[1] == 0 or np.any(a < 0) or np.any(a > self.max_systems):
            raise InvalidInputError(
                f"invalid `actions`: expected per environment a system index in [0, {self.max_systems}] "
                f"({self.max_systems} = nobody) or a ranking of them, got {np.asarray(actions).tolist()!r:.200}"
            )
        return np.ascontiguousarray(a)

    def infos(self, out: dict[str, np.ndarray], current: tuple[list[int], list[int]]) -> list[dict[str, Any]]:
        """Each environment's step outputs, sized by its M and C in the stepped episode (``current``).

        Every entry is a view of this step's output arrays, which the core allocates afresh at
        each step (so no later step changes them): one copy per step of the costs, system-major
        per environment, instead of four copies per environment."""
        costs = out["costs"].transpose(2, 0, 1).copy()
        cols = zip(list(costs[0]), list(costs[1]), list(out["scheduled"]), list(out["success"]), strict=True)
        mx, cx = costs.shape[2], out["scheduled"].shape[1]
        return [
            {
                "stability_cost": stab if m == mx else stab[:m],
                "control_cost": ctrl if m == mx else ctrl[:m],
                "scheduled": sch if c == cx else sch[:c],
                "success": ok if c == cx else ok[:c],
            }
            for (stab, ctrl, sch, ok), m, c in zip(cols, *current, strict=True)
        ]


class SchedulingEnv(gym.Env):
    """One WNCS whose uplink scheduler is the agent (the module's docstring): a gymnasium ``Env``
    stepped in the Rust core. ``scenario`` (default ``Scenario.paper(num_systems)``) gives the
    systems and C; ``predictor`` and ``policy`` are every controller's (default the V1+A
    controller: the model predictor and the age-aware policy); ``horizon`` slots per episode
    (warm-up included); ``max_systems`` pads the observation. Episode j is the simulator's run j
    of ``seed``; ``reset(seed=s)`` restarts at run 0 of seed s."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        scenario: ScenarioArg = None,
        num_systems: int = 6,
        max_systems: int | None = None,
        predictor: str = "kalman",
        policy: str | dict[str, Any] = "aware",
        horizon: int = 200,
        seed: int = 0,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        self._b = _Batch(1, seed, scenario, num_systems, max_systems, predictor, policy, horizon)
        self.observation_space, self.action_space = self._b.spaces()
        self.render_mode = render_mode
        self.features = np.zeros((self._b.max_systems, ROW))
        self._started = False
        # The core begins the next episode as soon as one ends; the caller's reset takes it.
        self._pending: np.ndarray | None = None

    @property
    def num_systems(self) -> int:
        return self._b.systems[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self._b.build(integer(seed, "seed", minimum=0))
            self._pending = None
        if self._pending is not None:
            self.features, self._pending = self._pending, None
        else:
            self.features = self._b.core.reset()[0]
        self._started = True
        return self.features.astype(np.float32), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise InvalidInputError("invalid call: `step` before `reset`")
        current = self._b.current()
        out = self._b.core.step(self._b.actions(action))
        terminated, truncated = bool(out["terminated"][0]), bool(out["truncated"][0])
        info = self._b.infos(out, current)[0]
        obs = out["obs"][0]
        if terminated or truncated:
            obs = out["terminal_obs"][0]
            self._started = False
            self._pending = out["obs"][0]
        self.features = obs
        return obs.astype(np.float32), float(out["reward"][0]), terminated, truncated, info


try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _VecEnvBase
except ImportError:  # without the rl extra: the same contract, so Python rules need no torch

    class _VecEnvBase:  # type: ignore[no-redef]
        """SB3's ``VecEnv`` contract (``step`` = ``step_async`` + ``step_wait``), for installs
        without stable-baselines3."""

        def __init__(self, num_envs: int, observation_space: gym.spaces.Space, action_space: gym.spaces.Space) -> None:
            self.num_envs = num_envs
            self.observation_space = observation_space
            self.action_space = action_space

        def step(self, actions: np.ndarray) -> Any:
            self.step_async(actions)
            return self.step_wait()


class SchedulingVecEnv(VecEnvAttrs, _VecEnvBase):  # type: ignore[misc, valid-type]
    """E WNCS whose schedulers are the agent, stepped in one call into the Rust core (SB3's
    ``VecEnv``; the module's docstring). ``num_systems``: M of every environment, or a
    sequence dealt to them in turn (observations padded to ``max_systems``, default the
    largest); ``scenario``: a Scenario for all, a sequence of Scenarios dealt in turn, a callable
    M -> Scenario, or None for ``Scenario.paper(M)``; ``pool`` (instead of ``scenario``): P
    Scenarios that every environment's episodes cycle through, episode j of environment i on
    ``pool[(i + j E) mod P]`` (a family's fleets, a fleet and an M per episode; ``systems`` is
    then each environment's current M). Environment i's episode j is the simulator's run i + j E
    of ``seed``. Finished episodes' undiscounted returns are kept in ``episode_returns``;
    ``features`` holds the last observations in float64."""

    def __init__(
        self,
        n_envs: int = 8,
        seed: int = 0,
        scenario: ScenarioArg = None,
        num_systems: int | Sequence[int] = 6,
        max_systems: int | None = None,
        predictor: str = "kalman",
        policy: str | dict[str, Any] = "aware",
        horizon: int = 200,
        pool: Sequence[Scenario] | None = None,
    ) -> None:
        self._b = _Batch(n_envs, seed, scenario, num_systems, max_systems, predictor, policy, horizon, pool)
        obs_space, act_space = self._b.spaces()
        self.render_mode = None
        super().__init__(self._b.n_envs, obs_space, act_space)
        self.max_systems = self._b.max_systems
        self._actions = np.zeros((self.num_envs, 1), dtype=np.int64)
        self._ret = np.zeros(self.num_envs)
        self._len = np.zeros(self.num_envs, dtype=np.int64)
        self.features = np.zeros((self.num_envs, self.max_systems, ROW))
        self.episode_returns: list[float] = []
        self.episode_lengths: list[int] = []

    @property
    def systems(self) -> list[int]:
        """Each environment's M in its current episode."""
        return self._b.current()[0]

    def reset(self) -> np.ndarray:
        """Every environment begins its next episode."""
        self.features = self._b.core.reset()
        self._ret[:] = 0.0
        self._len[:] = 0
        return self.features.astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self._b.actions(actions)

    def step_wait(self):  # noqa: ANN201 - SB3's VecEnvStepReturn
        current = self._b.current()
        out = self._b.core.step(self._actions)
        rewards = out["reward"]
        self._ret += rewards
        self._len += 1
        dones = out["terminated"] | out["truncated"]
        infos = self._b.infos(out, current)
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = out["terminal_obs"][i].astype(np.float32)
            infos[i]["TimeLimit.truncated"] = bool(out["truncated"][i])
            infos[i]["episode"] = {"r": float(self._ret[i]), "l": int(self._len[i])}
            self.episode_returns.append(float(self._ret[i]))
            self.episode_lengths.append(int(self._len[i]))
            self._ret[i] = 0.0
            self._len[i] = 0
        self.features = out["obs"]
        return out["obs"].astype(np.float32), rewards.astype(np.float32), dones, infos

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Rebuilds every environment on ``seed``, from its first episode."""
        self._b.build(0 if seed is None else integer(seed, "seed", minimum=0))
        return [seed] * self.num_envs


def observed_age(obs: np.ndarray) -> np.ndarray:
    """The AoI of every row of an observation (0 on padding rows)."""
    return np.expm1(np.asarray(obs, dtype=np.float64)[..., 0]) * np.asarray(obs)[..., FEATURES]


def rollout(
    env: Any,
    rule: Callable[[np.ndarray], np.ndarray],
    episodes: int = 1,
) -> dict[str, np.ndarray]:
    """Runs a scheduler written in Python through a ``SchedulingVecEnv`` until every environment
    has finished ``episodes`` episodes (from the env's next reset). ``rule`` maps the batched
    observations (E, M_max, 10), in float64, to the actions (E,) or rankings (E, L).

    Returns per finished episode (environment-major: env 0's episodes, then env 1's, ...):
    ``stability_cost`` and ``control_cost`` (per system and slot, averaged as ``simulate`` does:
    the slots' costs summed in order, over the horizon; NaN-padded to M_max) and ``total``
    (their mean over the systems), and the per-slot ``scheduled`` systems (episodes, K, C)."""
    episodes = integer(episodes, "episodes", minimum=1)
    e, mx = env.num_envs, env.max_systems
    horizon = env._b.horizon
    cmax = env._b.max_channels
    done_count = np.zeros(e, dtype=np.int64)
    stab = np.zeros((e, mx))
    ctrl = np.zeros((e, mx))
    sched: list[list[np.ndarray]] = [[] for _ in range(e)]
    results: list[list[dict[str, Any]]] = [[] for _ in range(e)]
    env.reset()
    obs = env.features
    while np.any(done_count < episodes):
        actions = rule(obs)
        _, _, dones, infos = env.step(actions)
        for i in range(e):
            m = infos[i]["stability_cost"].size  # the stepped episode's M (a pool changes it at resets)
            stab[i, :m] += infos[i]["stability_cost"]
            ctrl[i, :m] += infos[i]["control_cost"]
            row = np.full(cmax, -1, dtype=np.int64)
            row[: infos[i]["scheduled"].size] = infos[i]["scheduled"]
            sched[i].append(row)
            if dones[i]:
                if done_count[i] < episodes:
                    s = np.full(mx, np.nan)
                    c = np.full(mx, np.nan)
                    if infos[i]["TimeLimit.truncated"]:
                        s[:m] = stab[i, :m] / horizon
                        c[:m] = ctrl[i, :m] / horizon
                    results[i].append({"stability_cost": s, "control_cost": c, "scheduled": np.array(sched[i])})
                done_count[i] += 1
                stab[i] = 0.0
                ctrl[i] = 0.0
                sched[i] = []
        obs = env.features
    flat = [r for per in results for r in per]
    s = np.array([r["stability_cost"] for r in flat])
    c = np.array([r["control_cost"] for r in flat])
    k = max(len(r["scheduled"]) for r in flat)
    sc = np.full((len(flat), k, cmax), -1, dtype=np.int64)
    for j, r in enumerate(flat):
        sc[j, : len(r["scheduled"])] = r["scheduled"]
    return {
        "stability_cost": s,
        "control_cost": c,
        "total": np.nanmean(s + c, axis=1),
        "scheduled": sc,
    }
