"""Training throughput (issue 18): env-steps per second of the training environments on the
information the simulator gives (round robin over M in [1, 21], the paper's channel, the Kalman
predictor, the age-aware input), side by side in one run:

* ``TailControlVecEnv``: N environments per call (plants stepped in one call into the Rust core);
* ``DummyVecEnv`` over N ``TailControlEnv`` (gymnasium, one plant per call): what a user wrapping
  the single environment gets;

and a short PPO training run (the shipped ``tail_age`` settings) with where its time goes.
``--before REV`` also times the vector environment of revision REV's Python package (its tree
from git, on this build's extension) against this tree's, alternating in fresh processes, best of
3 rounds: the before/after of a change to the environments' Python side.

    python benches/bench_train.py            # ~1 min on 2 cores
    python benches/bench_train.py --quick
    python benches/bench_train.py --before d59ea91 --quick
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

import tailwncs
from _common import environment, table
from tailwncs.rl.env import TailControlEnv, TailControlVecEnv
from tailwncs.scenario import SystemConfig

MC = SystemConfig(plant="mountain_car")
#: The shipped tail_age's environment (its meta's command): 50-step episodes from x0 uniform in
#: [-3, 3]^2, round robin over M in [1, 21], the Kalman predictor, the age-aware input.
KW = {
    "system": MC,
    "horizon": 50,
    "num_systems": (1, 21),
    "predictor": "kalman",
    "observation": "state+age+cov",
}


def _rate(env, n_envs: int, steps: int) -> float:
    env.reset()
    act = np.zeros((n_envs, 1), dtype=np.float32)
    t = time.perf_counter()
    for _ in range(steps):
        env.step(act)
    return n_envs * steps / (time.perf_counter() - t)


ENVS = (1, 8, 64)


def _vec_rates(steps: int) -> dict[str, float]:
    rates = {}
    for n in ENVS:
        s = max(steps // n, 20) if n > 8 else steps
        rates[str(n)] = _rate(TailControlVecEnv(n_envs=n, seed=0, **KW), n, s)
    return rates


def _before_and_now(rev: str, steps: int, rounds: int = 3) -> dict[str, dict[str, float]]:
    """The vector env's env-steps/s at `rev`'s Python package and at this tree's, each in a fresh
    process on this build's extension, alternating, best of `rounds`."""
    root = Path(__file__).resolve().parents[1]
    ext = next(p for p in Path(tailwncs.__file__).parent.glob("_tailcore.*") if p.suffix in (".so", ".pyd"))
    best: dict[str, dict[str, float]] = {"before": {}, "now": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tree = subprocess.run(["git", "-C", str(root), "archive", rev, "python"], check=True, capture_output=True)
        tarfile.open(fileobj=io.BytesIO(tree.stdout)).extractall(tmp, filter="data")
        shutil.copy(ext, Path(tmp) / "python" / "tailwncs")
        for _ in range(rounds):
            for label, path in (("before", Path(tmp) / "python"), ("now", root / "python")):
                env = {**os.environ, "PYTHONPATH": str(path)}
                cmd = [sys.executable, __file__, "--vec-rates", str(steps)]
                out = json.loads(subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout)
                assert out["package"].startswith(str(path)), out["package"]  # the tree meant
                for n, r in out["rates"].items():
                    best[label][n] = max(best[label].get(n, 0.0), r)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--before", metavar="REV", help="also time REV's Python package's vector env")
    ap.add_argument("--vec-rates", type=int, metavar="STEPS", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.vec_rates:  # a child of --before: this process's package, as JSON
        print(json.dumps({"package": tailwncs.__file__, "rates": _vec_rates(args.vec_rates)}))
        return
    from stable_baselines3.common.vec_env import DummyVecEnv

    steps = 300 if args.quick else 3000
    rows, out = [], {"environment": environment(), "env_steps_per_s": {}}
    if args.before:
        both = _before_and_now(args.before, steps)
        out["before_and_now"] = {"before": args.before, **both}
        rows_b = [
            [n, f"{both['before'][n]:,.0f}", f"{both['now'][n]:,.0f}", f"{both['now'][n] / both['before'][n]:.2f}"]
            for n in both["now"]
        ]
        heads = ["envs", f"TailControlVecEnv at {args.before} steps/s", "now steps/s", "ratio"]
        print(table(heads, rows_b, "rrrr") + "\n")
    for n in ENVS:
        vec = TailControlVecEnv(n_envs=n, seed=0, **KW)
        dummy = DummyVecEnv([lambda: TailControlEnv(**KW) for _ in range(n)])
        dummy.seed(0)
        s = max(steps // n, 20) if n > 8 else steps
        r_vec, r_dummy = _rate(vec, n, s), _rate(dummy, n, s)
        out["env_steps_per_s"][n] = {"TailControlVecEnv": r_vec, "DummyVecEnv(TailControlEnv)": r_dummy}
        rows.append([str(n), f"{r_vec:,.0f}", f"{r_dummy:,.0f}", f"{r_vec / r_dummy:.2f}"])
    print(table(["envs", "TailControlVecEnv steps/s", "DummyVecEnv steps/s", "ratio"], rows, "rrrr"))

    # PPO as `tailwncs train` runs it for tail_age (8 envs, 160 episodes = 8000-step rollouts,
    # 5 epochs of minibatches of 500), a few epochs, timed whole and with the env stepping alone.
    import tempfile

    from tailwncs.rl.train import train

    epochs = 2 if args.quick else 6
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        train(epochs=epochs, episodes_per_epoch=160, out=tmp, progress=False, **KW, name="bench")
        wall = time.perf_counter() - t
    total = epochs * 160 * 50
    env_only = total / _rate(TailControlVecEnv(n_envs=8, seed=0, **KW), 8, total // 8)
    out["ppo"] = {"steps": total, "wall_s": wall, "env_s": env_only}
    print(
        f"\nPPO ({epochs} epochs x 8000 steps): {wall:.1f} s, {total / wall:,.0f} env-steps/s; "
        f"stepping the env alone takes {env_only:.1f} s ({100 * env_only / wall:.0f}%), "
        f"the rest is the actor/critic forward passes and the PPO update"
    )
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
