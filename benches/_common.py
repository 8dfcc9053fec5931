"""Helpers shared by the benchmark scripts: the Markdown table and the machine description."""

from __future__ import annotations

import os
import platform
import sys
import time
from typing import Any

import numpy as np

import tailwncs


def table(headers: list[str], rows: list[list[str]], align: str) -> str:
    """A Markdown table; ``align`` has one 'l' or 'r' per column."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(headers)]

    def line(cells: list[str]) -> str:
        parts = [c.ljust(w) if a == "l" else c.rjust(w) for c, w, a in zip(cells, widths, align, strict=True)]
        return "| " + " | ".join(parts) + " |"

    sep = (
        "|"
        + "|".join(("-" * (w + 1) + ":") if a == "r" else ("-" * (w + 2)) for w, a in zip(widths, align, strict=True))
        + "|"
    )
    return "\n".join([line(headers), sep, *(line(r) for r in rows)])


def environment() -> dict[str, Any]:
    """Versions, cores and load of the machine a benchmark ran on."""
    from tailwncs.policy import shipped_policy_path

    return {
        "tailwncs": tailwncs.__version__,
        "numpy": np.__version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "loadavg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "policies": {name: shipped_policy_path(name).exists() for name in ("tail", "classic")},
    }
