"""Simulate a preset method and plot one system's trajectory.

Runs ``Full`` (control-aware scheduler, GPR prediction, the tail policy trained on the plant) on
the paper's setting, the nonlinear mountain car, prints the summary (mean and 95% CI of every cost, the AoI and the
power over the runs) and plots, for one system of run 0, its state components and its action
against the slot, with the state the controller used (the MMSE estimate after a reception, else
the prediction) dashed and the slots in which its state was received marked.

    python examples/simulate_and_plot.py --runs 20 --horizon 500 --system 0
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


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--method", default="Full", help="V1, V2, V3, V4, Full, Full+ or V1+K (default Full)")
    p.add_argument("--systems", type=int, default=6, help="number of systems M (default 6)")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--horizon", type=int, default=500, help="slots per run")
    p.add_argument("--system", type=int, default=0, help="the system whose trajectory is plotted")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="output directory (default: a new temporary directory)")
    args = p.parse_args(argv)
    # Never into the working directory (often a checkout of the repository): a new temporary
    # directory unless the user names one.
    out_dir = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="tailwncs-simulate_and_plot-"))

    scenario = tailwncs.Scenario.paper(args.systems)  # the nonlinear mountain car
    res = tailwncs.simulate(
        scenario, args.method, runs=args.runs, horizon=args.horizon, seed=args.seed, trajectories=[0]
    )
    summary = res.summary()
    for key, value in summary.items():
        print(f"{key:>20}: {value:.6g}" if isinstance(value, float) else f"{key:>20}: {value}")

    tr = res.trajectories[0]  # arrays over slots: x (K, M, D), u (K, M, N), x_used, aoi, scheduled, success
    m = args.system
    k = np.arange(tr["x"].shape[0])
    received = k[(tr["scheduled"] == m) & tr["success"]]
    labels = ["position deviation delta", "velocity v"]
    d, n = tr["x"].shape[2], tr["u"].shape[2]
    fig, axes = plt.subplots(d + n, 1, figsize=(8, 2.2 * (d + n)), sharex=True)
    for i in range(d):
        ax = axes[i]
        ax.plot(k, tr["x"][:, m, i], lw=1, label="true state")
        ax.plot(k, tr["x_used"][:, m, i], "--", lw=0.8, label="state used by the controller")
        ax.plot(received, tr["x"][received, m, i], "k.", ms=3, label="received")
        ax.set_ylabel(labels[i] if d == 2 else f"x[{i}]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    for j in range(n):
        ax = axes[d + j]
        ax.step(k, tr["u"][:, m, j], where="post", lw=1, color="tab:green")
        ax.set_ylabel(f"action u[{j}]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("slot k")
    fig.suptitle(f"{res.method}, paper setting (mountain car), M = {args.systems}: system {m} of run 0", fontsize=10)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    png = out_dir / "trajectory.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    print(f"wrote {png}")
    return {"summary": summary, "figure": png}


if __name__ == "__main__":
    main()
