"""The authors' scripts against this package (issue 21): seconds per run of each row of the
package data file ``data/authors_scripts.csv``, the scripts' (measured by
``tools/authors_scripts/run.py`` on this project's machine, one process at a time while a second
chain ran on the other core) beside ``Scenario.authors(M, as_published=variant)`` at the same M
and horizon (one thread, measured here over ``--runs`` runs; whole horizons only).

The scripts' times were measured when they ran, not in this run: the ratio compares two
measurements of one machine, not one run.

    python benches/bench_authors_scripts.py            # ~1 min
    python benches/bench_authors_scripts.py --runs 5
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from importlib import resources
from pathlib import Path

from _common import environment, table
from tailwncs import Scenario, simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    path = Path(str(resources.files("tailwncs") / "data" / "authors_scripts.csv"))
    with path.open() as fh:
        procs = list(csv.DictReader(fh))
    groups: dict[tuple[str, int, int], list[dict[str, str]]] = {}
    for p in procs:
        groups.setdefault((p["method"], int(p["num_systems"]), int(p["horizon"])), []).append(p)
    rows, out = [], []
    for (v, m, k), ps in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][2], kv[0][0])):
        script = sum(float(p["seconds"]) for p in ps) / sum(int(p["runs"]) for p in ps)
        sc = Scenario.authors(m, as_published=v)
        simulate(sc, v, runs=1, horizon=k, seed=0, threads=1)  # warm the policy and config caches
        t = time.perf_counter()
        res = simulate(sc, v, runs=args.runs, horizon=k, seed=0, threads=1)
        ours = (time.perf_counter() - t) / args.runs
        assert not res.diverged.any(), "a timed run diverged: it would not time a whole horizon"
        rows.append([v, str(m), str(k), f"{script:.3g}", f"{ours * 1e3:.3g}", f"{script / ours:,.0f}"])
        out.append({"method": v, "num_systems": m, "horizon": k, "script_s": script, "tailwncs_s": ours})
    print(table(["method", "M", "slots", "script s/run", "tailwncs ms/run", "ratio"], rows, "lrrrrr"))
    if args.json:
        args.json.write_text(json.dumps({"environment": environment(), "rows": out}))


if __name__ == "__main__":
    main()
