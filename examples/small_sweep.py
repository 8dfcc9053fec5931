"""A small parameter sweep with a figure: total cost against the number of systems M.

The sweep is a dict with the keys of a sweep TOML file (see :mod:`tailwncs.experiments.sweep`):
the paper's setting on the nonlinear mountain car, V1 and Full, a grid over ``num_systems``.
:func:`tailwncs.sweep` runs it into a Parquet store (one file per chunk of runs; run the script
again with the same ``--out`` and the stored chunks are reused), :func:`tailwncs.experiments.sweep.summarize` gives the
mean and 95% CI of every metric per (cell, method), and ``sweep_total_cost.png`` plots the total
cost per system against M for each method.

    python examples/small_sweep.py --runs 10 --horizon 500 --systems 3 6 9 12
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
from tailwncs.experiments.sweep import summarize  # noqa: E402


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--systems", type=int, nargs="+", default=[3, 6, 9, 12], help="the values of M (default 3 6 9 12)")
    p.add_argument("--methods", nargs="+", default=["V1", "Full"])
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--horizon", type=int, default=500, help="slots per run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="output directory (default: a new temporary directory; give one to resume)")
    args = p.parse_args(argv)
    # Never into the working directory (often a checkout of the repository): a new temporary
    # directory unless the user names one.
    out_dir = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="tailwncs-small_sweep-"))

    spec = {
        "base": "paper",  # or "authors"; a "scenario" table overrides scenario fields
        "methods": args.methods,
        "runs": args.runs,
        "horizon": args.horizon,
        "seed": args.seed,
        "chunk_runs": max(1, args.runs // 2),
        "system": {"plant": "mountain_car"},
        "axes": {"num_systems": args.systems},  # any Scenario or SystemConfig field works as an axis
    }
    table = tailwncs.sweep(spec, out_dir / "sweep-store", progress=False)
    rows = summarize(table)
    print(f"{table.num_rows} rows in {out_dir / 'sweep-store'}")
    for r in sorted(rows, key=lambda r: (r["method"], r["num_systems"])):
        print(f"{r['method']:>5} M = {r['num_systems']:>3}: total {r['total_cost']:.4g} ± {r['total_cost_ci95']:.2g}")

    fig, ax = plt.subplots(figsize=(6, 3.8))
    for method, marker in zip(args.methods, "os^Dv*", strict=False):
        rs = sorted((r for r in rows if r["method"] == method), key=lambda r: r["num_systems"])
        m = np.array([r["num_systems"] for r in rs])
        y = np.array([r["total_cost"] for r in rs])
        ci = np.nan_to_num(np.array([r["total_cost_ci95"] for r in rs]))
        ax.errorbar(m, y, yerr=ci, marker=marker, capsize=3, label=method)
    ax.set_yscale("log")
    ax.set_xticks(args.systems)
    ax.set_xlabel("number of systems M")
    ax.set_ylabel("total cost per system (mean, 95% CI)")
    ax.set_title(f"paper setting, mountain car: {args.runs} runs x {args.horizon} slots", fontsize=10)
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    png = out_dir / "sweep_total_cost.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    print(f"wrote {png}")
    return rows


if __name__ == "__main__":
    main()
