"""A heterogeneous fleet from a TOML file: V1 against Full+ system by system.

``examples/fleet.toml`` lists the plants as ``[[systems]]`` entries (linearized and nonlinear
mountain cars with different gravity and initial states, and a double integrator); the other
scenario fields keep the paper's defaults. Both methods are simulated on the same seed; the
table gives each system's time-averaged total cost (communication + stability + control, mean
and 95% CI over the runs that did not diverge), its stability cost and its mean age of
information, and ``per_system.csv`` holds the same numbers.

V1 is the paper's baseline (round robin, no prediction, tail policy); Full+ is beyond the paper
(control-aware scheduler, a GP on the residuals of the model rollout with the applied actions).

    python examples/heterogeneous_fleet.py --config examples/fleet.toml --runs 20 --horizon 1000
"""

from __future__ import annotations

import argparse
import csv
import math
import tempfile
from pathlib import Path

import numpy as np

import tailwncs

METHODS = ("V1", "Full+")


def per_system(res: tailwncs.Result) -> dict[str, np.ndarray]:
    """Per-system mean and 95% CI over the non-diverged runs of the total and stability cost and the AoI."""
    ok = ~res.diverged
    out = {}
    total = res.comm_cost + res.stability_cost + res.control_cost
    for name, v in (("total_cost", total), ("stability_cost", res.stability_cost), ("aoi", res.aoi)):
        v = v[ok]
        out[name] = v.mean(axis=0)
        out[name + "_ci95"] = (
            1.96 * v.std(axis=0, ddof=1) / math.sqrt(len(v)) if len(v) > 1 else np.full(v.shape[1], np.nan)
        )
    return out


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", type=Path, default=Path(__file__).with_name("fleet.toml"), help="scenario TOML file")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--horizon", type=int, default=1000, help="slots per run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="output directory (default: a new temporary directory)")
    args = p.parse_args(argv)
    # Never into the working directory (often a checkout of the repository): a new temporary
    # directory unless the user names one.
    out_dir = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="tailwncs-heterogeneous_fleet-"))

    scenario = tailwncs.Scenario.from_toml(args.config)
    stats = {}
    for method in METHODS:
        res = tailwncs.simulate(scenario, method, runs=args.runs, horizon=args.horizon, seed=args.seed)
        if res.diverged.any():
            print(f"{method}: {int(res.diverged.sum())} of {res.runs} runs diverged (excluded)")
        stats[method] = per_system(res)

    rows = []
    print(f"{scenario.num_systems} systems from {args.config}, {args.runs} runs x {args.horizon} slots")
    print(f"{'system':>6} {'plant':>12} {'alpha':>7} | " + " | ".join(f"{m + ' total (CI)':>22}" for m in METHODS))
    for i, sys_cfg in enumerate(scenario.systems):
        row = {"system": i, "plant": sys_cfg.plant, "alpha": sys_cfg.alpha, "custom_AB": sys_cfg.A is not None}
        cells = []
        for method in METHODS:
            s = stats[method]
            for key in ("total_cost", "total_cost_ci95", "stability_cost", "aoi"):
                row[f"{method}_{key}"] = float(s[key][i])
            cells.append(f"{s['total_cost'][i]:>11.4g} ({s['total_cost_ci95'][i]:.2g})")
        row["ratio"] = row["Full+_total_cost"] / row["V1_total_cost"]
        plant = sys_cfg.plant + ("*" if row["custom_AB"] else "")
        alpha = "-" if row["custom_AB"] else f"{sys_cfg.alpha:.4g}"
        print(f"{i:>6} {plant:>12} {alpha:>7} | " + " | ".join(f"{c:>22}" for c in cells))
        rows.append(row)
    print("(* own A, B)  Full+/V1 by system: " + ", ".join(f"{r['ratio']:.3g}" for r in rows))

    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "per_system.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {path}")
    return rows


if __name__ == "__main__":
    main()
