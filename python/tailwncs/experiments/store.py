"""Result store: one Parquet file per (method, M) cell plus a summary CSV rewritten after every
cell, so an interrupted sweep keeps everything finished so far and resumes where it stopped."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from ..sim import METRICS, Result

SUMMARY_COLUMNS = ["method", "num_systems", "runs", *METRICS, *(f"{m}_ci95" for m in METRICS), "diverged_runs"]


class ResultStore:
    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        (self.root / "results").mkdir(parents=True, exist_ok=True)
        self.summary_path = self.root / "summary.csv"
        self.rows: dict[tuple[str, int], dict[str, Any]] = {}
        if self.summary_path.exists():
            with self.summary_path.open() as fh:
                for row in csv.DictReader(fh):
                    key = (row["method"], int(row["num_systems"]))
                    self.rows[key] = {k: _num(v) for k, v in row.items()}

    def cell_path(self, method: str, m: int) -> Path:
        return self.root / "results" / f"{method}_M{m}.parquet"

    def has(self, method: str, m: int, runs: int) -> bool:
        row = self.rows.get((method, m))
        return row is not None and int(row["runs"]) == runs and self.cell_path(method, m).exists()

    def add(self, result: Result) -> dict[str, Any]:
        result.to_parquet(str(self.cell_path(result.method, result.num_systems)))
        row = result.summary()
        self.rows[(result.method, result.num_systems)] = row
        self._write()
        return row

    def _write(self) -> None:
        tmp = self.summary_path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=SUMMARY_COLUMNS, extrasaction="ignore")
            w.writeheader()
            for key in sorted(self.rows, key=lambda k: (k[0], k[1])):
                w.writerow(self.rows[key])
        tmp.replace(self.summary_path)  # atomic: a crash never leaves a half-written summary


def _num(v: str) -> Any:
    try:
        f = float(v)
    except ValueError:
        return v
    return int(f) if f.is_integer() and "." not in v and "e" not in v.lower() and not math.isnan(f) else f
