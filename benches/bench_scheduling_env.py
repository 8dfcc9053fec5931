"""Learned scheduling (issue 20): env-steps per second of the scheduling environment at 64
environments of M = 21 mountain cars (the V1+A controllers: the Kalman predictor and the
age-aware policy; the paper's channel), without a learner, side by side in one run:

* ``SchedulingVecEnv``: the 64 WNCS stepped in one call into the Rust core;
* ``ReferenceSchedulingEnv`` (``tailwncs.reference.scheduling_env``): the same environment in pure
  Python over the numpy reference simulator, one gymnasium env per WNCS (the speed reference);

the actions are the same random picks for both. Episodes are 200 slots and both sides count
whole episodes only (every environment steps exactly ``episodes x 200`` times, resets included).

    python benches/bench_scheduling_env.py           # ~2 min on 2 cores
    python benches/bench_scheduling_env.py --quick
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from _common import environment, table
from tailwncs.reference.scheduling_env import ReferenceSchedulingEnv
from tailwncs.rl.scheduling import SchedulingVecEnv

M, HORIZON = 21, 200


def _vec_rate(n_envs: int, episodes: int) -> float:
    env = SchedulingVecEnv(n_envs=n_envs, seed=0, num_systems=M, horizon=HORIZON)
    rng = np.random.default_rng(0)
    env.reset()
    t = time.perf_counter()
    for _ in range(episodes * HORIZON):
        env.step(rng.integers(0, M + 1, size=n_envs))
    return n_envs * episodes * HORIZON / (time.perf_counter() - t)


def _reference_rate(n_envs: int, episodes: int) -> float:
    envs = [ReferenceSchedulingEnv(num_systems=M, horizon=HORIZON, env_index=i, n_envs=n_envs) for i in range(n_envs)]
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    for env in envs:
        env.reset()
    for _ in range(episodes):
        for _ in range(HORIZON):
            acts = rng.integers(0, M + 1, size=n_envs)
            for env, a in zip(envs, acts, strict=True):
                env.step(int(a))
        if episodes > 1:
            for env in envs:
                env.reset()
    return n_envs * episodes * HORIZON / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="8 reference environments instead of 64")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    n_ref = 8 if args.quick else 64
    r_vec = _vec_rate(64, 4 if args.quick else 10)
    r_ref = _reference_rate(n_ref, 1)
    rows = [
        ["SchedulingVecEnv (Rust core)", "64", f"{r_vec:,.0f}", f"{r_vec / r_ref:,.0f}"],
        ["ReferenceSchedulingEnv (pure Python)", str(n_ref), f"{r_ref:,.1f}", "1"],
    ]
    print(table(["environment", "envs", "env-steps/s", "ratio"], rows, "lrrr"))
    if args.json:
        args.json.write_text(
            json.dumps({"environment": environment(), "vec_steps_per_s": r_vec, "reference_steps_per_s": r_ref})
        )


if __name__ == "__main__":
    main()
