"""Gymnasium environments of Algorithm 1, step 1: one plant, reward -J (eq. 7, 27).

``TailControlEnv`` is a single plant (any system of the simulator: linear, mountain car, cart-pole, pendulum);
``TailControlVecEnv`` steps N plants (with ``num_systems``, and their information stage,
``information.py``) in one call into the Rust core and implements stable-baselines3's ``VecEnv``
contract. Both draw the same random numbers in the same order from
per-environment generators, so N single envs seeded alike reproduce the vector env exactly.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .. import _tailcore
from ..errors import InvalidInputError
from ..scenario import Scenario, SystemConfig
from ._vec import VecEnvAttrs
from .information import Information, OneInformation, check_num_systems

OBJECTIVES = ("tail", "classic")


class _Plant:
    """The arrays of one system and the objective's tail thresholds."""

    def __init__(self, system: SystemConfig | None, objective: str, u_min: float, u_max: float) -> None:
        if objective not in OBJECTIVES:
            raise InvalidInputError(f"invalid `objective`: expected one of {', '.join(OBJECTIVES)}, got {objective!r}")
        self.system = system or SystemConfig()
        # The plant with its parameters, as the simulator's core reads it.
        self.wire = self.system.plant_wire()
        A, B, W, Q, Y, eta, _ = self.system.matrices()
        self.A, self.B, self.W, self.Q, self.Y = A, B, W, Q, Y
        self.eta = eta if objective == "tail" else np.zeros_like(eta)
        # The classic cost charges every nonzero state whatever the system's tail indicator.
        self.tail = self.system.tail if objective == "tail" else "any"
        try:
            self.L = np.linalg.cholesky(W)
        except np.linalg.LinAlgError:
            lam, vec = np.linalg.eigh(W)
            self.L = vec @ np.diag(np.sqrt(np.clip(lam, 0.0, None)))
        self.d, self.n = B.shape
        self.u_min, self.u_max = float(u_min), float(u_max)

    def step(self, x: np.ndarray, u: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _tailcore.env_step(
            self.wire,
            self.A,
            self.B,
            self.L,
            self.Q,
            self.Y,
            self.eta,
            np.ascontiguousarray(x, dtype=np.float64),
            np.ascontiguousarray(u, dtype=np.float64),
            np.ascontiguousarray(z, dtype=np.float64),
            self.u_min,
            self.u_max,
            self.tail,
        )


def _information(
    plant: _Plant,
    num_systems: int | tuple[int, int] | None,
    predictor: str,
    observation: str,
    scenario: Scenario | None,
    n_envs: int,
) -> Information | None:
    """The simulator's information process of `n_envs` environments (``information.py``), or
    None: the exact state."""
    if num_systems is None:
        if observation != "state":
            raise InvalidInputError(
                f"invalid `observation`: {observation!r} needs receptions (give `num_systems`), got none"
            )
        return None
    sc = scenario if scenario is not None else Scenario.paper(1, system=plant.system)
    return Information(plant, sc, predictor, observation, check_num_systems(num_systems), n_envs)


def _init_state(init_state: Any, d: int) -> np.ndarray | None:
    if init_state is None:
        return None
    x0 = np.asarray(init_state, dtype=np.float64).ravel()
    if x0.shape != (d,) or not np.all(np.isfinite(x0)):
        raise InvalidInputError(f"invalid `init_state`: expected {d} finite values, got {init_state!r}")
    return x0


class TailControlEnv(gym.Env):
    """One plant; observation x, action u in [-10, 10]^N, reward -(x^T Q x f + u^T Y u) with the
    tail indicator f (``objective="tail"``) or f = 1 (``"classic"``, eta = 0); 50-step episodes
    from x_0 uniform in [-init_range, init_range]^D (or from ``init_state``). ``discount`` is
    reported in ``info`` for the discounted return (the learner uses its own gamma).

    With ``num_systems`` (M, or a range drawn per episode) the controller sees what the simulator
    gives it (``information.py``): receptions by round robin over M systems through the
    ``scenario``'s channel (default ``Scenario.paper``), the ``predictor`` (``none``, ``kalman``,
    ``gpr``, ``gpr_residual``) in between, and the policy input of ``observation``."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        system: SystemConfig | None = None,
        objective: str = "tail",
        horizon: int = 50,
        discount: float = 0.9,
        init_range: float = 3.0,
        u_min: float = -10.0,
        u_max: float = 10.0,
        render_mode: str | None = None,
        num_systems: int | tuple[int, int] | None = None,
        predictor: str = "kalman",
        observation: str = "state",
        init_state: Any = None,
        scenario: Scenario | None = None,
    ) -> None:
        super().__init__()
        if horizon < 1:
            raise InvalidInputError(f"invalid `horizon`: expected >= 1, got {horizon}")
        self.plant = _Plant(system, objective, u_min, u_max)
        self.horizon, self.discount, self.init_range = int(horizon), float(discount), float(init_range)
        batch = _information(self.plant, num_systems, predictor, observation, scenario, 1)
        self.info = OneInformation(batch) if batch is not None else None
        self.init_state = _init_state(init_state, self.plant.d)
        d, n = self.plant.d, self.plant.n
        obs_dim = self.info.obs_dim if self.info else d
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(np.float32(u_min), np.float32(u_max), shape=(n,), dtype=np.float32)
        self.render_mode = render_mode
        self._x = np.zeros(d)
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if self.init_state is not None:
            self._x = self.init_state.copy()
        else:
            self._x = self.np_random.uniform(-self.init_range, self.init_range, size=self.plant.d)
        self._t = 0
        obs = self.info.reset(self._x, self.np_random) if self.info else self._x
        return obs.astype(np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        u = np.asarray(action, dtype=np.float64).reshape(1, self.plant.n)
        if self.info:
            # The plant and the next slot's information in one core call (no fresh state and no
            # predictor: the controller applies 0).
            self._x, stab, ctrl, obs = self.info.step(self._x, u, self.np_random)
        else:
            z = self.np_random.standard_normal(self.plant.d)
            xn, stabs, ctrls = self.plant.step(self._x[None, :], u, z[None, :])
            self._x, stab, ctrl = xn[0], float(stabs[0]), float(ctrls[0])
            obs = self._x
        self._t += 1
        reward = -(stab + ctrl)
        truncated = self._t >= self.horizon
        info: dict[str, Any] = {"stability_cost": stab, "control_cost": ctrl}
        if self.info:
            info["aoi"] = self.info.beta
        return obs.astype(np.float32), reward, False, truncated, info


def make_vec_env(n_envs: int = 8, seed: int = 0, **kwargs: Any) -> TailControlVecEnv:
    return TailControlVecEnv(n_envs=n_envs, seed=seed, **kwargs)


try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _VecEnvBase
except ImportError:  # the rl extra is not installed: the vector env needs SB3's base class
    _VecEnvBase = None


if _VecEnvBase is not None:

    class TailControlVecEnv(VecEnvAttrs, _VecEnvBase):  # type: ignore[misc, valid-type]
        """N plants stepped in one call into the Rust core (SB3 ``VecEnv``). Environment i draws
        from ``np.random.default_rng([seed, i])`` exactly what a ``TailControlEnv`` reset with
        that generator draws, so both give the same trajectories. Keeps the raw discounted
        return of each finished episode in ``episode_returns`` (for the convergence log)."""

        def __init__(
            self,
            n_envs: int = 8,
            seed: int = 0,
            system: SystemConfig | None = None,
            objective: str = "tail",
            horizon: int = 50,
            discount: float = 0.9,
            init_range: float = 3.0,
            u_min: float = -10.0,
            u_max: float = 10.0,
            aoi_period: int = 1,
            stale_observation: str = "model",
            num_systems: int | tuple[int, int] | None = None,
            predictor: str = "kalman",
            observation: str = "state",
            init_state: Any = None,
            scenario: Scenario | None = None,
        ) -> None:
            if n_envs < 1:
                raise InvalidInputError(f"invalid `n_envs`: expected >= 1, got {n_envs}")
            if not isinstance(aoi_period, int) or isinstance(aoi_period, bool) or aoi_period < 1:
                raise InvalidInputError(f"invalid `aoi_period`: expected an integer >= 1, got {aoi_period!r}")
            if stale_observation not in ("last", "model"):
                raise InvalidInputError(
                    f"invalid `stale_observation`: expected 'last' or 'model', got {stale_observation!r}"
                )
            # Training under stale information: the state is received every `aoi_period` steps
            # (round robin over that many systems, at a random phase per episode); in between the
            # observation is the last reception (`last`) or its model rollout with the applied
            # actions (`model`, the V1+K predictor). The reward is always on the true state.
            self.aoi_period, self.stale_observation = int(aoi_period), stale_observation
            self.plant = _Plant(system, objective, u_min, u_max)
            if num_systems is not None and aoi_period != 1:
                raise InvalidInputError(
                    f"invalid `aoi_period`: expected 1 with `num_systems` (which sets the receptions), got {aoi_period}"
                )
            # With `num_systems`, environment i sees what the simulator gives system `index` of
            # M (information.py), as a TailControlEnv with the same arguments does.
            self.info = _information(self.plant, num_systems, predictor, observation, scenario, n_envs)
            self.init_state = _init_state(init_state, self.plant.d)
            d, n = self.plant.d, self.plant.n
            obs_dim = self.info.obs_dim if self.info is not None else d
            self._obs = np.zeros((n_envs, obs_dim))
            obs_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
            act_space = gym.spaces.Box(np.float32(u_min), np.float32(u_max), shape=(n,), dtype=np.float32)
            super().__init__(n_envs, obs_space, act_space)
            self.horizon, self.discount, self.init_range = int(horizon), float(discount), float(init_range)
            self._seed = int(seed)
            self.rngs = [np.random.default_rng([self._seed, i]) for i in range(n_envs)]
            self._x = np.zeros((n_envs, d))
            self._t = np.zeros(n_envs, dtype=int)
            self._ret = np.zeros(n_envs)
            self._disc_ret = np.zeros(n_envs)
            self._actions = np.zeros((n_envs, n))
            self._seen = np.zeros((n_envs, d))
            self._phase = np.zeros(n_envs, dtype=int)
            self.episode_returns: list[float] = []
            self.episode_discounted_returns: list[float] = []

        def _reset_some(self, envs: np.ndarray) -> None:
            """New episodes of environments `envs` (their information in one core call)."""
            for i in envs:
                if self.init_state is not None:
                    self._x[i] = self.init_state
                else:
                    self._x[i] = self.rngs[i].uniform(-self.init_range, self.init_range, size=self.plant.d)
                if self.aoi_period > 1:  # drawn only then, so the default stream is unchanged
                    self._phase[i] = int(self.rngs[i].integers(self.aoi_period))
                self._seen[i] = self._x[i]
            if self.info is None:
                self._obs[envs] = self._seen[envs]
            else:
                self._obs[envs] = self.info.reset(envs, self._x[envs], [self.rngs[i] for i in envs])
            self._t[envs] = 0
            self._ret[envs] = 0.0
            self._disc_ret[envs] = 0.0

        def reset(self) -> np.ndarray:
            self._reset_some(np.arange(self.num_envs))
            return self._obs.astype(np.float32)

        def _observe(self, u: np.ndarray) -> None:
            """What each controller has after the step: the fresh state on a reception, else its
            stale estimate."""
            if self.aoi_period == 1:
                self._seen = self._x.copy()
                return
            fresh = (self._t + self._phase) % self.aoi_period == 0
            if self.stale_observation == "model":
                uc = np.clip(u, self.plant.u_min, self.plant.u_max)
                stale = self._seen @ self.plant.A.T + uc @ self.plant.B.T
            else:
                stale = self._seen
            self._seen = np.where(fresh[:, None], self._x, stale)

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, self.plant.n)

        def step_wait(self):  # noqa: ANN201 - SB3's VecEnvStepReturn
            if self.info is not None:
                # The plants and the next slot's information in one core call (no fresh state
                # and no predictor: the controller applies 0, V1).
                xn, stab, ctrl, self._obs[:] = self.info.step(self._x, self._actions, self.rngs)
            else:
                z = np.stack([r.standard_normal(self.plant.d) for r in self.rngs])
                xn, stab, ctrl = self.plant.step(self._x, self._actions, z)
            rewards = -(stab + ctrl)
            self._disc_ret += self.discount**self._t * rewards
            self._ret += rewards
            self._t += 1
            self._x = xn
            if self.info is None:
                self._observe(self._actions)
                self._obs = self._seen.copy()
            dones = self._t >= self.horizon
            obs = self._obs.astype(np.float32)
            infos: list[dict[str, Any]] = [
                {"stability_cost": float(stab[i]), "control_cost": float(ctrl[i])} for i in range(self.num_envs)
            ]
            done = np.flatnonzero(dones)
            for i in done:
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = True
                infos[i]["episode"] = {"r": float(self._ret[i]), "l": int(self._t[i])}
                self.episode_returns.append(float(self._ret[i]))
                self.episode_discounted_returns.append(float(self._disc_ret[i]))
            if done.size:
                self._reset_some(done)
                obs[done] = self._obs[done].astype(np.float32)
            return obs, rewards.astype(np.float32), dones, infos

        def seed(self, seed: int | None = None) -> list[int | None]:
            self._seed = 0 if seed is None else int(seed)
            self.rngs = [np.random.default_rng([self._seed, i]) for i in range(self.num_envs)]
            return [seed] * self.num_envs


else:  # pragma: no cover

    class TailControlVecEnv:  # type: ignore[no-redef]
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            raise ImportError("TailControlVecEnv needs stable-baselines3: pip install 'tailwncs[rl]'")
