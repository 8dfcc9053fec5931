"""A scheduler written in Python, run through the Rust-stepped ``SchedulingVecEnv``.

The rule is max-age, ported from ``tailcore/src/scheduler/max_age.rs`` to the batched
observations: every environment ranks its eligible systems by age of information, oldest first
(ties to the lowest index), and the uplink serves the first that find a channel. The script checks
that the port makes the built-in scheduler's decisions (the same systems on the same channels in
every slot) and gives its costs, then tries a variant: max-age weighted by the predicted cost.

Run: ``python examples/python_scheduler.py``
"""

from __future__ import annotations

import numpy as np

from tailwncs import Method, Scenario, simulate
from tailwncs.rl.scheduling import FEATURES, SchedulingVecEnv, observed_age, rollout


def max_age(obs: np.ndarray) -> np.ndarray:
    """Per environment the full ranking of its eligible systems, oldest first (ties to the lowest
    index); ineligible and padding rows go last as 'nobody' (= M_max)."""
    age = observed_age(obs)
    ok = (obs[..., 1] > 0.5) & (obs[..., FEATURES] > 0.5)
    nobody = obs.shape[1]
    # Stable sort on -age keeps the lowest index first among equal ages.
    order = np.argsort(np.where(ok, -age, np.inf), axis=1, kind="stable")
    return np.where(np.take_along_axis(ok, order, axis=1), order, nobody)


def costly_age(obs: np.ndarray) -> np.ndarray:
    """A variant to try: age times (1 + predicted cost), the same ranking otherwise."""
    score = observed_age(obs) * (1.0 + np.expm1(obs[..., 4]))
    ok = (obs[..., 1] > 0.5) & (obs[..., FEATURES] > 0.5)
    order = np.argsort(np.where(ok, -score, np.inf), axis=1, kind="stable")
    return np.where(np.take_along_axis(ok, order, axis=1), order, obs.shape[1])


def main(num_systems: int = 6, channels: int = 2, runs: int = 4, horizon: int = 300, seed: int = 7) -> None:
    scenario = Scenario.paper(num_systems, channels=channels)
    builtin = simulate(
        scenario, Method("max_age", "kalman", "aware"), runs=runs, horizon=horizon, seed=seed, trajectories=True
    )
    env = SchedulingVecEnv(n_envs=runs, seed=seed, scenario=scenario, horizon=horizon)
    ported = rollout(env, max_age, episodes=1)
    for r in range(runs):
        sched = builtin.trajectories[r]["scheduled"].reshape(horizon, -1)
        assert np.array_equal(ported["scheduled"][r], sched), f"run {r}: the port decided differently"
    assert np.array_equal(ported["stability_cost"], builtin.stability_cost)
    assert np.array_equal(ported["control_cost"], builtin.control_cost)
    print(f"max-age in Python = built-in max-age on {runs} runs x {horizon} slots (M = {num_systems}, C = {channels})")
    print(f"  stability + control cost: {np.mean(ported['total']):.4g}")
    variant = rollout(SchedulingVecEnv(n_envs=runs, seed=seed, scenario=scenario, horizon=horizon), costly_age)
    print(f"  age x (1 + predicted cost):  {np.mean(variant['total']):.4g}")


if __name__ == "__main__":
    main()
