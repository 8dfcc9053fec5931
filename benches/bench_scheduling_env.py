"""Learned scheduling (issue 20): env-steps per second of the scheduling environment at 64
environments of M = 21 mountain cars (the V1+A controllers: the Kalman predictor and the
age-aware policy; the paper's channel), without a learner, side by side in one run:

* ``SchedulingVecEnv``: the 64 WNCS stepped in one call into the Rust core;
* ``ReferenceSchedulingEnv`` (``tailwncs.reference.scheduling_env``): the same environment in pure
  Python over the numpy reference simulator, one gymnasium env per WNCS (the speed reference; it
  is serial, so its rate does not depend on how many it steps: two of them, one episode each, as
  64 would take 40 minutes);

the actions are round robin's picks (a plant starved by random picks may diverge and end its
episode early). Episodes are 200 slots (the warm-up run inside reset) and both
sides count whole episodes only.

    python benches/bench_scheduling_env.py           # ~2.5 min on 2 cores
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
    env.reset()
    steps, finished, k = 0, 0, 0
    t = time.perf_counter()
    while finished < episodes:  # no plant diverges under round robin: the episodes end together
        _, _, dones, _ = env.step(np.full(n_envs, k % M))
        steps += n_envs
        k += 1
        finished += int(dones.all())
    return steps / (time.perf_counter() - t)


def _reference_rate(n_envs: int, episodes: int) -> float:
    envs = [ReferenceSchedulingEnv(num_systems=M, horizon=HORIZON, env_index=i, n_envs=n_envs) for i in range(n_envs)]
    steps = 0
    t = time.perf_counter()
    for env in envs:
        for _ in range(episodes):
            env.reset()
            done, k = False, 0
            while not done:
                _, _, term, trunc, _ = env.step(k % M)
                steps += 1
                k += 1
                done = term or trunc
    return steps / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one reference environment, fewer vector-env episodes")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    n_ref = 1 if args.quick else 2
    r_vec = _vec_rate(64, 2 if args.quick else 10)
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
