"""Train a tail policy and simulate with it.

Trains the authors' linear-Gaussian policy on the tail cost with the numpy episodic Natural
Actor-Critic (:func:`tailwncs.rl.enac.train_gaussian`: no torch needed), writes it as a policy
JSON file, then simulates the authors' setting (:meth:`tailwncs.Scenario.authors`) under round
robin with the Kalman predictor, once with the policy just trained and once with the shipped
``authors_tail`` policy, and prints both summaries. ``enac_returns.png`` shows the training curve.

Any policy JSON file can stand where a method names a policy: ``{"scheduler": ..., "predictor":
..., "policy": "path/to/tail.json"}``. For PPO or SAC actors (linear or MLP), train with the
command line instead (needs the ``rl`` extra: ``pip install "tailwncs[rl]"``)::

    tailwncs train --objective tail --algo ppo --policy mlp --epochs 100 --out policies-ppo

and pass ``policies-ppo/tail.json`` the same way.

    python examples/train_and_simulate.py --epochs 30 --runs 20 --horizon 1000
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import tailwncs  # noqa: E402
from tailwncs.rl.enac import train_gaussian  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--epochs", type=int, default=30, help="eNAC epochs (the authors' notebook: 30)")
    p.add_argument("--episodes", type=int, default=200, help="episodes per fit and per evaluation (default 200)")
    p.add_argument("--systems", type=int, default=6)
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--horizon", type=int, default=1000, help="slots per simulated run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="output directory (default: a new temporary directory)")
    args = p.parse_args(argv)
    # Never into the working directory (often a checkout of the repository): a new temporary
    # directory unless the user names one.
    out_dir = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="tailwncs-train_and_simulate-"))

    out_dir.mkdir(parents=True, exist_ok=True)
    trained = train_gaussian(
        objective="tail",
        epochs=args.epochs,
        episodes_per_fit=args.episodes,
        eval_episodes=args.episodes,
        seed=args.seed,
        out=out_dir / "policies",
        progress=False,
    )
    print(
        f"trained {trained.policy_path}: mean discounted return {trained.returns[0]:.4g} -> {trained.returns[-1]:.4g}"
    )

    scenario = tailwncs.Scenario.authors(args.systems)
    summaries = {}
    for label, policy in (("trained", str(trained.policy_path)), ("shipped authors_tail", "authors_tail")):
        method = {"scheduler": "round_robin", "predictor": "kalman", "policy": policy}
        res = tailwncs.simulate(scenario, method, runs=args.runs, horizon=args.horizon, seed=args.seed)
        s = res.summary()
        summaries[label] = s
        print(
            f"{label:>21}: total {s['total_cost']:.4g} ± {s['total_cost_ci95']:.2g}, "
            f"stability {s['stability_cost']:.4g}, control {s['control_cost']:.3g}, "
            f"diverged runs {s['diverged_runs']}"
        )

    fig, ax = plt.subplots(figsize=(6, 3.5))
    epochs = np.arange(1, len(trained.returns) + 1)
    ax.plot(epochs, -trained.returns, marker="o")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("mean discounted cost (-return)")
    ax.set_title("eNAC on the tail cost (authors' RL mountain car)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    png = out_dir / "enac_returns.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    print(f"wrote {png}")
    return {"policy": trained.policy_path, "log": trained.log_path, "figure": png, "summaries": summaries}


if __name__ == "__main__":
    main()
