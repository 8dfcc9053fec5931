"""A scheduler written in Python, run through the Rust-stepped ``SchedulingVecEnv``.

The rule is max-age, ported from ``tailcore/src/scheduler/max_age.rs`` to the batched
observations: every environment ranks its eligible systems by age of information, oldest first
(ties to the lowest index), and the uplink serves the first that find a channel. The script checks
that the port makes the built-in scheduler's decisions (the same systems on the same channels in
every slot) and gives its costs, then tries a variant: max-age weighted by the predicted cost.

Run: ``python examples/python_scheduler.py --systems 6 --channels 2`` (no torch needed).
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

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


def main(argv: list[str] | None = None) -> dict[str, float]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--systems", type=int, default=6, help="M (default 6)")
    p.add_argument("--channels", type=int, default=2, help="sub-channels C (default 2)")
    p.add_argument("--runs", type=int, default=4)
    p.add_argument("--horizon", type=int, default=300, help="slots per run")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--out", type=Path, help="output directory (default: a new temporary directory)")
    args = p.parse_args(argv)
    # Never into the working directory (often a checkout of the repository): a new temporary
    # directory unless the user names one.
    out_dir = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="tailwncs-python_scheduler-"))
    scenario = Scenario.paper(args.systems, channels=args.channels)
    runs, horizon = args.runs, args.horizon
    builtin = simulate(
        scenario, Method("max_age", "kalman", "aware"), runs=runs, horizon=horizon, seed=args.seed, trajectories=True
    )
    env = SchedulingVecEnv(n_envs=runs, seed=args.seed, scenario=scenario, horizon=horizon)
    ported = rollout(env, max_age)
    for r in range(runs):
        sched = builtin.trajectories[r]["scheduled"].reshape(horizon, -1)
        if not np.array_equal(ported["scheduled"][r], sched):
            raise SystemExit(f"run {r}: the Python port decided differently from the built-in max-age")
    assert np.array_equal(ported["stability_cost"], builtin.stability_cost)
    assert np.array_equal(ported["control_cost"], builtin.control_cost)
    variant = rollout(SchedulingVecEnv(n_envs=runs, seed=args.seed, scenario=scenario, horizon=horizon), costly_age)
    out = {
        "max_age": float(np.mean(ported["total"])),
        "builtin_max_age": float(np.mean(builtin.stability_cost + builtin.control_cost)),
        "costly_age": float(np.mean(variant["total"])),
    }
    print(
        f"max-age in Python = built-in max-age: {runs} runs x {horizon} slots, M = {args.systems}, C = {args.channels}"
    )
    print(
        f"  stability + control cost per system: max-age {out['max_age']:.4g}, age x (1 + cost) {out['costly_age']:.4g}"
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "python_scheduler.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["rule", "stability_plus_control"])
        w.writerows(out.items())
    print(f"wrote {path}")
    return out


if __name__ == "__main__":
    main()
