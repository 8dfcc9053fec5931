"""Writes the package's data file of the authors' scripts' numbers from run.py's JSON lines.

    python tools/authors_scripts/collect.py RESULTS.jsonl [more.jsonl ...] \
        --out python/tailwncs/data/authors_scripts.csv

One row per interpreter process (its runs, horizon, seed, costs, wall time and the command that
reproduces it); failed processes (non-zero exit or no costs) are left out and listed on stdout.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
from pathlib import Path

#: The variant each script implements (docs/model.md, "The two settings").
SCRIPT_METHOD = {
    "RR.py": "V1",
    "RRARIMATail.py": "V2",
    "RRARIMALQR.py": "V3",
    "LQR.py": "V4",
    "Proposed.py": "Full",
}
COLUMNS = [
    "method",
    "script",
    "num_systems",
    "horizon",
    "runs",
    "seed",
    "agent",
    "state_cost",
    "control_cost",
    "var_state_cost",
    "avg_power",
    "seconds",
    "versions",
    "command",
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    rows, failed = [], []
    for path in args.results:
        for line in path.read_text().splitlines():
            if not line.strip():
                continue
            d = json.loads(line)
            if d.get("returncode", 0) != 0 or d.get("state_cost") is None:
                failed.append(d.get("command", line[:80]))
                continue
            cmd = d["command"]
            # The command as a user reruns it from the repository root, without this machine's paths:
            # placeholders for the scripts' folder, the agents' folder and the authors' interpreter.
            argv = shlex.split(cmd)
            for flag in ("--src", "--agent", "--out", "--work-root", "--python"):
                if flag in argv:
                    i = argv.index(flag)
                    value = argv[i + 1]
                    if flag == "--agent":
                        argv[i + 1] = "AGENTS/" + Path(value).name
                    elif flag == "--src":
                        argv[i + 1] = "SCRIPTS"
                    elif flag == "--out":
                        argv[i + 1] = "results.jsonl"
                    elif flag == "--python":
                        argv[i + 1] = "PYTHON"
                    else:
                        del argv[i : i + 2]
            rows.append(
                {
                    "method": SCRIPT_METHOD[d["script"]],
                    "script": d["script"],
                    "num_systems": d["num_systems"],
                    "horizon": d["horizon"],
                    "runs": d["runs_in_process"],
                    "seed": d["seed"],
                    "agent": Path(d["agent"]).stem,
                    "state_cost": d["state_cost"],
                    "control_cost": d["control_cost"],
                    "var_state_cost": d["var_state_cost"],
                    "avg_power": d["avg_power"],
                    "seconds": d["seconds"],
                    "versions": " ".join(f"{k}={v}" for k, v in sorted(d.get("python_versions", {}).items())),
                    "command": shlex.join(argv),
                }
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    print(f"{len(rows)} rows -> {args.out}")
    for c in failed:
        print("left out (failed):", c)


if __name__ == "__main__":
    main()
