"""``tailwncs plot``: the figure of any sweep store, mean and 95% CI per group; and
:func:`plot_relative`, the axes of every figure that sets rules against each other (the learned
scheduler by M, the leaderboard, CoDesign's ablation): each rule's cost over the best rule's at
the same point.

Rows are read from the store (:func:`tailwncs.experiments.sweep.load`); runs that diverged (a
``diverged_slot`` >= 0) are left out, as in :func:`~tailwncs.experiments.sweep.summarize`. For
every value of ``hue`` (default: the method) and of ``x``, the mean of ``y`` over the runs and its
95% confidence interval ``1.96 s / sqrt(n)`` (docs/model.md, decision 10) are drawn as a line with a
shaded band; other axes of the sweep are pooled unless they are ``x`` or ``hue``, and the title
says which were pooled so that a figure never hides a dimension silently.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidInputError
from .sweep import ROW_METRICS, load

#: Columns of a store that are neither metrics nor axes.
_BOOKKEEPING = ("cell", "run", "scenario_hash")


def group_stats(table: Any, x: str, y: str, hue: str | None) -> dict[Any, list[tuple[Any, float, float, int]]]:
    """{hue value: [(x value, mean of y, 95% CI half-width, runs)] sorted by x} over non-diverged rows."""
    data = table.to_pydict()
    div = data.get("diverged_slot", [-1] * len(data[y]))
    groups: dict[Any, dict[Any, list[float]]] = {}
    for i in range(len(data[y])):
        if div[i] is not None and div[i] >= 0:
            continue
        h = data[hue][i] if hue else None
        groups.setdefault(h, {}).setdefault(data[x][i], []).append(float(data[y][i]))
    out: dict[Any, list[tuple[Any, float, float, int]]] = {}
    for h, by_x in groups.items():
        rows = []
        for xv, vals in by_x.items():
            v = np.array(vals)
            ci = 1.96 * float(v.std(ddof=1)) / math.sqrt(v.size) if v.size > 1 else math.nan
            rows.append((xv, float(v.mean()), ci, int(v.size)))
        out[h] = sorted(rows, key=lambda r: r[0])
    return out


def plot_store(
    store: str | Path,
    x: str,
    y: str,
    hue: str | None = "method",
    log: bool = False,
    out: str | Path | None = None,
) -> Path:
    """Draws ``y`` against ``x`` per ``hue`` from the sweep store ``store`` into ``out`` (default
    ``STORE-Y-vs-X.png`` beside the store); returns the path written."""
    store = Path(store)
    if not store.is_dir():
        raise InvalidInputError(f"invalid `store`: expected a sweep store directory, got {str(store)!r}")
    table = load(store)
    if table.num_rows == 0:
        raise InvalidInputError(f"invalid `store`: {str(store)!r} holds no part-*.parquet rows")
    cols = table.column_names
    axes = [c for c in cols if c not in (*ROW_METRICS, *_BOOKKEEPING, "method")]
    metrics = [c for c in cols if c in ROW_METRICS and c != "diverged_slot"]
    for name, value, allowed in (("x", x, [*axes, "method"]), ("y", y, metrics)):
        if value not in allowed:
            raise InvalidInputError(f"invalid `{name}`: expected one of {', '.join(allowed)}, got {value!r}")
    if hue is not None and hue not in [*axes, "method"]:
        raise InvalidInputError(f"invalid `hue`: expected one of {', '.join([*axes, 'method'])}, got {hue!r}")
    if hue == x:
        hue = None
    stats = group_stats(table, x, y, hue)
    pooled = [a for a in axes if a not in (x, hue) and len(set(table.column(a).to_pylist())) > 1]

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    numeric_x = all(isinstance(r[0], (int, float)) for rows in stats.values() for r in rows)
    labels = sorted({r[0] for rows in stats.values() for r in rows}, key=str) if not numeric_x else None
    for (h, rows), marker in zip(sorted(stats.items(), key=lambda kv: str(kv[0])), "os^Dv*<>ph", strict=False):
        xs = [r[0] for r in rows] if numeric_x else [labels.index(r[0]) for r in rows]
        mean = np.array([r[1] for r in rows])
        ci = np.nan_to_num(np.array([r[2] for r in rows]))
        label = None if hue is None else f"{hue} = {h}" if hue != "method" else str(h)
        (line,) = ax.plot(xs, mean, marker=marker, label=label)
        ax.fill_between(xs, mean - ci, mean + ci, color=line.get_color(), alpha=0.2, linewidth=0)
    if not numeric_x:
        ax.set_xticks(range(len(labels)), [str(v) for v in labels])
    elif all(isinstance(r[0], int) for rows in stats.values() for r in rows):
        integer_ticks(ax, [r[0] for rows in stats.values() for r in rows])
    ax.set_xlabel(x)
    ax.set_ylabel(f"{y} (mean, 95% CI)")
    if log:
        ax.set_yscale("log")
    title = f"{store.name}: {y} vs {x}"
    if pooled:
        title += f" (pooled over {', '.join(pooled)})"
    ax.set_title(title, fontsize=9)
    if hue is not None:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    # Beside the store, not in it: a readable dataset directory holds Parquet files only.
    path = Path(out) if out is not None else store.parent / f"{store.name}-{y}-vs-{x}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


#: How far above the best a relative axis reaches: a rule costing more is drawn on the top edge
#: (an open triangle, labelled with its ratio), so that one diverging rule
#: (``random``'s 1e7) does not flatten the differences between the others.
RELATIVE_CAP = 3.0


def integer_ticks(ax: Any, xs: Sequence[float]) -> None:
    """Ticks at the integers ``xs`` (a system count is never 2.5), at most about a dozen labels."""
    ticks = sorted({int(x) for x in xs})
    step = max(1, math.ceil(len(ticks) / 12))
    ax.set_xticks(ticks[::step] if step > 1 else ticks)


def plot_relative(
    ax: Any,
    series: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    styles: Mapping[str, dict[str, Any]] | None = None,
    cap: float = RELATIVE_CAP,
) -> None:
    """Draws each ``series`` (label: (x, cost)) as its cost over the lowest finite cost of any
    series at the same x (so the best is 1 at every point), on a log axis from 1 to at most
    ``cap``, with the x values as integer ticks. Non-finite costs (every run diverged) are left
    out; ratios above ``cap`` sit on the top edge, labelled with their value."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    best: dict[float, float] = {}
    for xs, ys in series.values():
        for x, y in zip(xs, ys, strict=True):
            if math.isfinite(y) and y > 0:
                best[x] = min(best.get(x, math.inf), y)
    ratios = {
        name: [(x, y / best[x]) for x, y in zip(xs, ys, strict=True) if math.isfinite(y) and y > 0]
        for name, (xs, ys) in series.items()
    }
    top_ratio = max((r for pts in ratios.values() for _, r in pts), default=1.0)
    top = min(cap, top_ratio) * 1.08 if top_ratio > 1.0 else 1.1
    markers = "os^Dv<>ph*"
    stacked: dict[float, int] = {}
    for k, (name, pts) in enumerate(ratios.items()):
        if not pts:
            continue
        x = np.array([p[0] for p in pts], dtype=float)
        r = np.array([p[1] for p in pts])
        over = r > cap
        # Colour and marker by the series' place, not by the lines drawn, so that panels agree even
        # where a rule has no finite cost.
        style = {"color": f"C{k % 10}", "marker": markers[k % len(markers)], "markersize": 4, "lw": 1.2}
        style.update((styles or {}).get(name, {}))
        (line,) = ax.plot(x, np.minimum(r, cap), label=name, **style)
        for xo, ro in zip(x[over], r[over], strict=True):
            ax.plot([xo], [cap], "^", color=line.get_color(), mfc="none", markersize=9)
            below = stacked.get(xo, 0)  # several rules off scale at one x: their labels one under another
            stacked[xo] = below + 1
            ax.annotate(f"{ro:.3g}x", (xo, cap), xytext=(0, -12 - 9 * below), textcoords="offset points",
                        ha="center", fontsize=7, color=line.get_color())  # fmt: skip
    ax.axhline(1.0, color="k", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_ylim(0.97, top)
    # Ticks no closer than an eighth of the axis (in log), so that their labels never overlap.
    gap = math.log(top / 0.97) / 8
    ticks = [1.0]
    for t in (1.02, 1.05, 1.1, 1.2, 1.5, 2, 3, 5, 10, 20, 50, 100):
        if t <= top and math.log(t / ticks[-1]) >= gap:
            ticks.append(t)
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}x"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    integer_ticks(ax, list(best))
    ax.grid(alpha=0.3, which="major")


def legend_below(fig: Any, ax: Any, ncol: int = 4) -> None:
    """One legend for the figure, below its panels, so that it never hides a line."""
    handles, labels = ax.get_legend_handles_labels()
    rows = math.ceil(len(labels) / ncol)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.035 * rows + 0.02, 1, 1))
