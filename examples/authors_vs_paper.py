"""The paper as written against the authors' published scripts: Full / V1 in each setting.

``Scenario.paper(M)`` is the paper's text on the nonlinear mountain car of its Section V, with
the policies trained on it; ``Scenario.authors(M)`` is the setting of the authors' scripts
(``docs/model.md`` lists every difference). The paper's headline is Full 15% below V1 at M = 6
(Full/V1 = 0.85). This simulates both methods in both settings on the same seed and prints each
total cost and the Full/V1 ratio with its 95% CI (delta method); ``authors_vs_paper.csv`` holds
the numbers. ``tailwncs ablate`` finds which of the differences decide the ratio.

The authors' Full refits its GPR by maximum likelihood every slot, so it is the slow cell
(about 30 s at the defaults on two cores; the rest takes a second).

    python examples/authors_vs_paper.py --systems 6 --runs 20 --horizon 1000
"""

from __future__ import annotations

import argparse
import csv
import math
import tempfile
from pathlib import Path

import tailwncs


def ratio_ci(full: dict, v1: dict) -> tuple[float, float]:
    """Full/V1 total-cost ratio and its 95% CI half-width (delta method, independent means)."""
    a, b = full["total_cost"], v1["total_cost"]
    r = a / b
    return r, abs(r) * math.hypot(full["total_cost_ci95"] / a, v1["total_cost_ci95"] / b)


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--systems", type=int, default=6, help="number of systems M (default 6)")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--horizon", type=int, default=1000, help="slots per run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="output directory (default: a new temporary directory)")
    args = p.parse_args(argv)
    # Never into the working directory (often a checkout of the repository): a new temporary
    # directory unless the user names one.
    out_dir = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="tailwncs-authors_vs_paper-"))

    settings = {
        "paper": tailwncs.Scenario.paper(args.systems),
        "authors": tailwncs.Scenario.authors(args.systems),
    }
    rows = []
    for name, scenario in settings.items():
        s = {
            m: tailwncs.simulate(scenario, m, runs=args.runs, horizon=args.horizon, seed=args.seed).summary()
            for m in ("V1", "Full")
        }
        r, ci = ratio_ci(s["Full"], s["V1"])
        row = {"setting": name, "num_systems": args.systems, "runs": args.runs, "horizon": args.horizon}
        for m in ("V1", "Full"):
            row[f"{m}_total"] = s[m]["total_cost"]
            row[f"{m}_total_ci95"] = s[m]["total_cost_ci95"]
            row[f"{m}_diverged_runs"] = s[m]["diverged_runs"]
        row["full_over_v1"], row["full_over_v1_ci95"] = r, ci
        rows.append(row)
        print(
            f"{name:>8}: V1 {row['V1_total']:.4g} ± {row['V1_total_ci95']:.2g}, "
            f"Full {row['Full_total']:.4g} ± {row['Full_total_ci95']:.2g}, "
            f"Full/V1 = {r:.3g} ± {ci:.2g} ({'Full' if r < 1 else 'V1'} lower; paper: 0.85 at M = 6)"
        )

    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "authors_vs_paper.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {path}")
    return rows


if __name__ == "__main__":
    main()
