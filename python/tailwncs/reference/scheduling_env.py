"""The learned scheduler's training environment in pure Python (issue 20; docs/model.md,
decision 25): one WNCS of M systems whose uplink scheduler is the agent.

It drives the reference simulator (:mod:`tailwncs.reference.sim`) with an external scheduler, so
an episode is exactly one simulator run fed the agent's decisions: it is the correctness and speed
reference of the Rust ``SchedulingVecEnv``.

- Episode j of env ``env_index`` (of ``n_envs``) is the simulator's run of index
  ``env_index + j * n_envs``, drawn from ``np.random.default_rng([seed, run_index])`` as
  :func:`tailwncs.reference.sim.simulate_config` draws it; the warm-up slots run inside ``reset``.
- Step = one slot. Observation (M_max, 10) float32: per system the features f0..f5 of
  :func:`tailwncs.reference.scheduler.scheduler_features`, a valid flag 1 and the system's class
  descriptors (:func:`tailwncs.reference.scheduler.class_features`), padding rows zero.
- Action: C = 1, ``Discrete(M_max + 1)``: a < M is the system that transmits (an ineligible pick is
  passed over: nobody transmits), a >= M nobody. C > 1, ``MultiDiscrete([M_max + 1] * C)``: a
  ranking; entries >= M and repeats are skipped, the rest get channels by the simulator's
  assignment with a non-blind rule (a pick with no free channel it can use is passed over). ``step``
  also takes a longer ranking (up to any length) on C > 1: a length-C one cannot fall back on
  later systems when a pick is passed over, as the simulator's full ranking does.
- Reward: ``-(1/M) sum_m (stab_m + ctrl_m)``, the slot's stage costs (eq. 7) that the simulator
  accumulates. Truncated after slot ``horizon - 1``; a plant that diverges terminates the episode
  and the slot's reward is further lowered by ``(horizon - k - 1)`` times the slot's mean cost,
  computed as ``-(horizon - k) * mean`` (in the slot of a divergence the simulator stops at the
  diverged system: later systems cost 0).
- At the end of an episode (truncated or terminated) there is no next slot: the observation
  returned is all zeros. A run that diverges in its warm-up slots has no decision: ``reset``
  raises :class:`tailwncs.errors.TailwncsError`.
- info: ``stability_cost``, ``control_cost`` (M,) of the slot, ``scheduled`` (C,) int (the system
  on each channel, -1 none), ``success`` (C,) bool.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .._convert import integer
from ..errors import InvalidInputError, TailwncsError
from ..scenario import Scenario
from ..sim import Method, build_config
from .scheduler import CLASS_FEATURES, NUM_FEATURES
from .sim import _draw_run, _restart_draws, _Sim

__all__ = ["ReferenceSchedulingEnv"]

#: Columns of an observation row: the features, the valid flag and the class descriptors.
ROW = NUM_FEATURES + 1 + CLASS_FEATURES


class ReferenceSchedulingEnv(gym.Env):
    """Gymnasium env of the learned uplink scheduler over the reference simulator (module docstring).

    ``scenario`` (default ``Scenario.paper(num_systems)``; ``num_systems`` is then ignored) gives
    the M systems and C = ``scenario.channels``; ``max_systems`` = M_max >= M (default M) pads the
    observation and the action; ``predictor`` and ``policy`` are the controllers' (a
    :class:`tailwncs.Method`'s fields); ``horizon`` the slots of an episode (warm-up included).
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        scenario: Scenario | None = None,
        num_systems: int = 6,
        max_systems: int | None = None,
        predictor: str = "kalman",
        policy: str = "aware",
        horizon: int = 200,
        seed: int = 0,
        env_index: int = 0,
        n_envs: int = 1,
    ) -> None:
        super().__init__()
        if scenario is None:
            scenario = Scenario.paper(num_systems)
        n_envs = integer(n_envs, "n_envs", minimum=1)
        env_index = integer(env_index, "env_index", minimum=0)
        if env_index >= n_envs:
            raise InvalidInputError(f"invalid `env_index`: expected an index < n_envs = {n_envs}, got {env_index}")
        cfg = build_config(scenario, Method("voi", predictor, policy), runs=1, horizon=horizon, seed=seed)
        cfg["scheduler"] = {**cfg["scheduler"], "kind": "external"}
        self._sim = _Sim(cfg)
        self.num_systems = self._sim.m
        self.max_systems = self.num_systems if max_systems is None else integer(max_systems, "max_systems")
        if self.max_systems < self.num_systems:
            raise InvalidInputError(
                f"invalid `max_systems`: expected at least the scenario's {self.num_systems} systems, "
                f"got {self.max_systems}"
            )
        self.channels = self._sim.c
        self.horizon = self._sim.horizon
        if self.horizon <= self._sim.warmup:
            raise InvalidInputError(
                f"invalid `horizon`: expected more slots than the {self._sim.warmup} warm-up slots, got {self.horizon}"
            )
        self.base_seed, self.env_index, self.n_envs = int(seed), env_index, n_envs
        self.episode = 0  # the next episode's index j
        self.run_index = -1  # the current episode's run index
        self._nr = _restart_draws("per-slot" if self._sim.gpr_refit else "fixed", self._sim.gpr_restarts, self._sim.d)
        self._gen: Generator[dict[str, Any], list[int], dict[str, Any]] | None = None
        self._k = -1  # the slot the next step decides
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.max_systems, ROW), np.float32)
        self.action_space: spaces.Space[Any]
        if self.channels == 1:
            self.action_space = spaces.Discrete(self.max_systems + 1)
        else:
            self.action_space = spaces.MultiDiscrete([self.max_systems + 1] * self.channels)

    # -- helpers -----------------------------------------------------------------------------

    def _obs(self, view: dict[str, Any] | None) -> np.ndarray:
        obs = np.zeros((self.max_systems, ROW), dtype=np.float32)
        if view is not None:
            obs[: self.num_systems, :NUM_FEATURES] = view["features"]
            obs[: self.num_systems, NUM_FEATURES] = 1.0
            obs[: self.num_systems, NUM_FEATURES + 1 :] = self._sim.class_rows
        return obs

    def _ranking(self, action: Any) -> list[int]:
        """The action as the ranked systems: entries >= M (nobody) and repeats skipped. On C > 1 a
        ranking longer than C is accepted too (the assignment goes down it past the systems it
        passes over, as the simulator's full ranking of a non-blind rule)."""
        a = np.asarray(action)
        if a.dtype.kind not in "iu":
            raise InvalidInputError(f"invalid `action`: expected integers, got dtype {a.dtype}")
        flat = [int(v) for v in a.ravel()]
        if self.channels == 1:
            ok, want = a.size == 1, "1 integer"
        else:
            ok, want = a.ndim == 1 and a.size >= self.channels, f"a ranking of at least {self.channels} integers"
        if not ok or any(not 0 <= v <= self.max_systems for v in flat):
            raise InvalidInputError(f"invalid `action`: expected {want} in [0, {self.max_systems}], got {a.tolist()}")
        out: list[int] = []
        for v in flat:
            if v < self.num_systems and v not in out:
                out.append(v)
        return out

    # -- gymnasium API -------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Starts the next episode (a ``seed`` replaces the env's and restarts at episode 0) and
        runs it to its first decision (the warm-up slots included)."""
        super().reset(seed=seed)
        if seed is not None:
            self.base_seed = integer(seed, "seed", minimum=0)
            self.episode = 0
        if self._gen is not None:
            self._gen.close()
        sim = self._sim
        self.run_index = self.env_index + self.episode * self.n_envs
        self.episode += 1
        rng = np.random.default_rng([self.base_seed, self.run_index])
        draws = _draw_run(rng, sim.horizon, sim.m, sim.d, sim.nh, sim.rows, sim.n, self._nr, sim.c)
        self._gen = sim._run(self.run_index, draws, False, None, external=True)
        try:
            view = next(self._gen)
        except StopIteration:
            self._gen = None
            raise TailwncsError(
                f"run {self.run_index} (seed {self.base_seed}) diverged in its warm-up slots: "
                "there is no decision to take"
            ) from None
        self._k = int(view["k"])
        return self._obs(view), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._gen is None:
            raise InvalidInputError("invalid call: `step` before `reset` or after the episode ended")
        ranked = self._ranking(action)
        sim, k, M = self._sim, self._k, self.num_systems
        view: dict[str, Any] | None
        try:
            view = self._gen.send(ranked)
        except StopIteration:
            view, self._gen = None, None
        assert sim.last_slot_costs is not None and sim.last_slot is not None
        stab, ctrl = sim.last_slot_costs
        total = 0.0
        for m in range(M):
            total += stab[m] + ctrl[m]
        mean = total / M
        diverged = sim.last_slot["diverged"] is not None
        # On a divergence the slot's mean cost counts for it and every slot left (sched_env.rs).
        reward = -mean * (self.horizon - k) if diverged else -mean
        terminated = diverged
        truncated = not diverged and k + 1 == self.horizon
        assert (view is None) == (terminated or truncated)
        if view is not None:
            self._k = int(view["k"])
        info = {
            "stability_cost": stab.copy(),
            "control_cost": ctrl.copy(),
            "scheduled": np.asarray(sim.last_slot["scheduled"], dtype=np.int64).copy(),
            "success": np.asarray(sim.last_slot["success"], dtype=bool).copy(),
        }
        return self._obs(view), float(reward), terminated, truncated, info

    def close(self) -> None:
        if self._gen is not None:
            self._gen.close()
            self._gen = None
