"""The scheduler leaderboard of ``tailwncs reproduce`` (issue 19): every scheduler x predictor
{none, kalman, gpr_residual} x policy {tail, aware} at M in {6, 21} and C in {1, 2}, on the paper's
mountain car and on a heterogeneous fleet of three loop classes (``data/scenarios/fleet3.toml``,
also ``examples/fleet3.toml``), with 95% confidence intervals and the share of slots in which the
scheduler's choice differs from max-age's; and CoDesign's one-factor ablation (each component
put back to V1's), so that the report says how much of the gain the scheduler carries.

Every point is one ``tailwncs.simulate`` call (the Rust core, runs in parallel); the rows are
written to ``leaderboard.csv`` as they finish, so an interrupted run keeps what it computed.
"""

from __future__ import annotations

import csv
import itertools
import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..progress import progress_bar
from ..scenario import Scenario
from ..sim import METHODS, SCHEDULERS, Method, simulate
from .settings import scenario_for

FLEETS = ("mountain_car", "fleet3")
LEADERBOARD_M = (6, 21)
LEADERBOARD_C = (1, 2)
#: The predictors of the grid: holding the last reception and the two model predictors (ARIMA and
#: the state GP lose to holding on equal data, docs/model.md decision 27, and cost most).
LEADERBOARD_PREDICTORS = ("none", "kalman", "gpr_residual")
LEADERBOARD_POLICIES = ("tail", "aware")
COLUMNS = [
    "fleet",
    "num_systems",
    "channels",
    "scheduler",
    "predictor",
    "policy",
    "runs",
    "horizon",
    "seed",
    "diverged_runs",
    "total_cost",
    "total_cost_ci95",
    "aoi",
    "power",
    "differs_from_max_age",
]


def fleet_classes() -> list[dict[str, Any]]:
    """The three loop classes of the heterogeneous fleet (calm, the paper's, steep)."""
    path = resources.files("tailwncs") / "data" / "scenarios" / "fleet3.toml"
    return [s.model_dump(exclude_none=True) for s in Scenario.from_toml(str(path)).systems]


def fleet_scenario(fleet: str, num_systems: int, **overrides: Any) -> Scenario:
    """The paper setting with M identical mountain cars (``mountain_car``), or the three classes
    of ``fleet3`` cycled to M systems (M a multiple of 3)."""
    base = scenario_for("paper", num_systems, **overrides)
    if fleet == "mountain_car":
        return base
    classes = fleet_classes()
    return base.replace(systems=[classes[i % len(classes)] for i in range(num_systems)])


def _row(fleet: str, m: int, c: int, meth: Method, res: Any, horizon: int, seed: int = 0) -> dict[str, Any]:
    ok = ~res.diverged
    tot = res.total_cost[ok]
    n = int(ok.sum())
    pol = meth.policy if isinstance(meth.policy, str) else "custom"
    return {
        "fleet": fleet,
        "num_systems": m,
        "channels": c,
        "scheduler": meth.scheduler,
        "predictor": meth.predictor,
        "policy": pol,
        "runs": res.runs,
        "horizon": horizon,
        "seed": seed,
        "diverged_runs": res.runs - n,
        "total_cost": float(tot.mean()) if n else math.nan,
        "total_cost_ci95": float(1.96 * tot.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
        "aoi": float(res.aoi[ok].mean()) if n else math.nan,
        "power": float(res.power[ok].sum(axis=1).mean()) if n else math.nan,
        "differs_from_max_age": float(np.mean(res.ca_differs) / horizon),
    }


_KEY = ("fleet", "num_systems", "channels", "scheduler", "predictor", "policy", "runs", "horizon", "seed")
_INTS = ("num_systems", "channels", "runs", "horizon", "seed", "diverged_runs")


def _read(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    if rows and set(rows[0]) != set(COLUMNS):
        return []
    return [{k: (int(v) if k in _INTS else v if k in _KEY else float(v)) for k, v in r.items()} for r in rows]


def leaderboard(out: Path, runs: int, horizon: int, seed: int) -> list[dict[str, Any]]:
    """Every scheduler x predictor x policy at every (fleet, M, C); rows appended to
    ``out/leaderboard.csv`` as they finish, and a point already there with the same runs, horizon
    and seed is not simulated again (an interrupted leaderboard resumes)."""
    out.mkdir(parents=True, exist_ok=True)
    points = list(
        itertools.product(
            FLEETS, LEADERBOARD_M, LEADERBOARD_C, SCHEDULERS, LEADERBOARD_PREDICTORS, LEADERBOARD_POLICIES
        )
    )
    path = out / "leaderboard.csv"
    done = {tuple(r[k] for k in _KEY): r for r in _read(path)}
    rows: list[dict[str, Any]] = []
    keep = [r for r in done.values() if (r["runs"], r["horizon"], r["seed"]) == (runs, horizon, seed)]
    with path.open("w", newline="") as fh, progress_bar("leaderboard", len(points)) as advance:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in keep:
            w.writerow(r)
        fh.flush()
        for fleet, m, c, sched, pred, pol in points:
            key = (fleet, m, c, sched, pred, pol, runs, horizon, seed)
            if key in done:
                rows.append(done[key])
                advance(1)
                continue
            meth = Method(sched, pred, pol)
            res = simulate(fleet_scenario(fleet, m, channels=c), meth, runs=runs, horizon=horizon, seed=seed)
            row = _row(fleet, m, c, meth, res, horizon, seed)
            rows.append(row)
            w.writerow(row)
            fh.flush()
            advance(1)
    return rows


#: CoDesign's components and V1's, for the one-factor ablation.
ABLATION = {
    "CoDesign": METHODS["CoDesign"],
    "scheduler -> round_robin": Method("round_robin", METHODS["CoDesign"].predictor, METHODS["CoDesign"].policy),
    "predictor -> none": Method(METHODS["CoDesign"].scheduler, "none", METHODS["CoDesign"].policy),
    "policy -> tail": Method(METHODS["CoDesign"].scheduler, METHODS["CoDesign"].predictor, "tail"),
    "V1": METHODS["V1"],
}


def codesign_ablation(runs: int, horizon: int, seed: int) -> list[dict[str, Any]]:
    """CoDesign with each of its components put back to V1's, at M in {6, 21}, C = 1, on both fleets."""
    points = list(itertools.product(FLEETS, LEADERBOARD_M, ABLATION))
    rows = []
    with progress_bar("CoDesign ablation", len(points)) as advance:
        for fleet, m, name in points:
            res = simulate(fleet_scenario(fleet, m), ABLATION[name], runs=runs, horizon=horizon, seed=seed)
            row = _row(fleet, m, 1, ABLATION[name], res, horizon, seed)
            row["variant"] = name
            rows.append(row)
            advance(1)
    return rows


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.3g}"


def leaderboard_section(
    rows: list[dict[str, Any]], ablation: list[dict[str, Any]], runs: int, top: int = 8
) -> list[str]:
    """The report's section: per (fleet, M, C) the best ``top`` designs, V1's and CoDesign's rows,
    then CoDesign's ablation and the share of its gain over V1 that the scheduler carries."""
    cd = METHODS["CoDesign"]
    lines = [
        "## Scheduler leaderboard",
        "",
        f"Every scheduler x predictor {{none, kalman, gpr_residual}} x policy {{tail, aware}}, {runs} runs each "
        "(`leaderboard.csv` has every row). Total cost per system with its 95% CI; `differs` is the "
        "share of slots in which the scheduler sent another set of systems than max-age would. "
        f"CoDesign = {cd.scheduler} + {cd.predictor} + {cd.policy} (chosen on seed 1, never reported).",
        "",
    ]
    keys = sorted({(r["fleet"], r["num_systems"], r["channels"]) for r in rows})
    for fleet, m, c in keys:
        sub = [r for r in rows if (r["fleet"], r["num_systems"], r["channels"]) == (fleet, m, c)]
        sub.sort(key=lambda r: (math.isnan(r["total_cost"]), r["total_cost"]))
        lines += [f"**{fleet}, M = {m}, C = {c}**", ""]
        lines += ["| rank | scheduler | predictor | policy | total cost | 95% CI | differs | diverged |"]
        lines += ["|---|---|---|---|---|---|---|---|"]
        for i, r in enumerate(sub):
            mark = (r["scheduler"], r["predictor"], r["policy"])
            is_v1 = mark == ("round_robin", "none", "tail")
            is_cd = mark == (cd.scheduler, cd.predictor, cd.policy)
            if i < top or is_v1 or is_cd:
                label = " (V1)" if is_v1 else " (CoDesign)" if is_cd else ""
                lines.append(
                    f"| {i + 1} | {r['scheduler']}{label} | {r['predictor']} | {r['policy']} | "
                    f"{_fmt(r['total_cost'])} | {_fmt(r['total_cost_ci95'])} | "
                    f"{100 * r['differs_from_max_age']:.0f}% | {r['diverged_runs']} |"
                )
        lines.append("")
    lines += ["### CoDesign's one-factor ablation (C = 1)", ""]
    lines += ["| fleet | M | " + " | ".join(ABLATION) + " | share of the gain carried by the scheduler |"]
    lines += ["|---|---|" + "---|" * len(ABLATION) + "---|"]
    for fleet in FLEETS:
        for m in LEADERBOARD_M:
            by = {r["variant"]: r["total_cost"] for r in ablation if (r["fleet"], r["num_systems"]) == (fleet, m)}
            share = _scheduler_share(by)
            lines.append(
                f"| {fleet} | {m} | " + " | ".join(_fmt(by.get(k, math.nan)) for k in ABLATION) + f" | {share} |"
            )
    lines += [
        "",
        "The share is ln(round-robin variant / CoDesign) over ln(V1 / CoDesign): the part of CoDesign's "
        "(log) gain over V1 lost by putting round robin back in place of its scheduler.",
        "",
    ]
    return lines


def _scheduler_share(by: dict[str, float]) -> str:
    cd, v1, rr = by.get("CoDesign", math.nan), by.get("V1", math.nan), by.get("scheduler -> round_robin", math.nan)
    if not all(math.isfinite(x) and x > 0 for x in (cd, v1, rr)) or v1 <= cd:
        return "n/a (CoDesign does not beat V1)" if math.isfinite(cd) and math.isfinite(v1) and v1 <= cd else "n/a"
    return f"{100 * math.log(rr / cd) / math.log(v1 / cd):.0f}%"


# -- the learned scheduler against the hand-written rules at every M (issue 20) ---------------------

#: The rules the learned scheduler is compared with, each with the shipped scorer's controllers.
HAND_RULES = tuple(s for s in SCHEDULERS if s != "learned")
LEARNED_M = tuple(range(3, 22))


def learned_by_m(
    out: Path, runs: int, horizon: int, seed: int, ms: tuple[int, ...] = LEARNED_M
) -> list[dict[str, Any]]:
    """The shipped learned scheduler and every hand-written rule at each M (C = 1, the paper's
    mountain car), all with the controllers it was trained with (the model predictor and the
    age-aware policy, V1+A's); rows to ``out/learned_by_m.csv`` (a point already there with the
    same runs, horizon and seed is kept)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "learned_by_m.csv"
    done = {tuple(r[k] for k in _KEY): r for r in _read(path)}
    points = list(itertools.product(ms, ("learned", *HAND_RULES)))
    rows: list[dict[str, Any]] = []
    with path.open("w", newline="") as fh, progress_bar("learned vs hand rules", len(points)) as advance:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for m, sched in points:
            meth = Method(sched, "kalman", "aware")
            key = ("mountain_car", m, 1, sched, "kalman", "aware", runs, horizon, seed)
            if key in done:
                row = done[key]
            else:
                res = simulate(fleet_scenario("mountain_car", m), meth, runs=runs, horizon=horizon, seed=seed)
                row = _row("mountain_car", m, 1, meth, res, horizon, seed)
            rows.append(row)
            w.writerow(row)
            fh.flush()
            advance(1)
    return rows


def learned_lines(rows: list[dict[str, Any]], runs: int) -> list[str]:
    """The report's table: per M the learned scheduler's total cost against round robin's,
    max-age's and the best hand-written rule's (with its name)."""
    lines = [
        "## The learned scheduler at every M",
        "",
        "The shipped scorer (`tailwncs train-scheduler`, trained on seed 1 at M in {3, 6, ..., 21}) "
        f"against every hand-written rule, all with the V1+A controllers, C = 1, {runs} runs each "
        "(`learned_by_m.csv`). Ratio < 1: the learned scheduler is cheaper.",
        "",
        "| M | learned | round robin | max-age | best hand rule | learned / best |",
        "|---|---|---|---|---|---|",
    ]
    for m in sorted({r["num_systems"] for r in rows}):
        by = {r["scheduler"]: r for r in rows if r["num_systems"] == m}
        hand = [by[s] for s in HAND_RULES if s in by and math.isfinite(by[s]["total_cost"])]
        best = min(hand, key=lambda r: r["total_cost"]) if hand else None
        ln = by.get("learned", {}).get("total_cost", math.nan)

        def cell(s: str, by: dict[str, dict[str, Any]] = by) -> str:
            r = by.get(s)
            return f"{_fmt(r['total_cost'])} ± {_fmt(r['total_cost_ci95'])}" if r else "n/a"

        ratio = _fmt(ln / best["total_cost"]) if best and math.isfinite(ln) else "n/a"
        best_cell = f"{best['scheduler']} {_fmt(best['total_cost'])}" if best else "n/a"
        lines.append(f"| {m} | {cell('learned')} | {cell('round_robin')} | {cell('max_age')} | {best_cell} | {ratio} |")
    lines += [
        "",
        "![learned scheduler](fig_learned_by_m.png)",
        "",
        "Its training (the shipped `scheduler_returns.csv`; the command and timings in `scheduler.json`'s `meta`):",
        "",
        "![learning curve](fig_scheduler_learning_curve.png)",
        "",
    ]
    return lines


def plot_learned_by_m(rows: list[dict[str, Any]], path: Path) -> Path:
    """Total cost against M, the learned scheduler and the hand-written rules (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for sched in ("learned", *HAND_RULES):
        sub = sorted((r for r in rows if r["scheduler"] == sched), key=lambda r: r["num_systems"])
        if not sub:
            continue
        m = np.array([r["num_systems"] for r in sub])
        y = np.array([r["total_cost"] for r in sub])
        ci = np.array([r["total_cost_ci95"] for r in sub])
        style = {"lw": 2.5, "color": "k"} if sched == "learned" else {"lw": 1.2}
        ax.errorbar(m, y, yerr=ci, label=sched, capsize=2, **style)
    ax.set_yscale("log")
    ax.set_xlabel("systems M")
    ax.set_ylabel("total cost per system")
    ax.set_title("Learned scheduler vs hand-written rules (V1+A controllers, C = 1)")
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def plot_learning_curve(returns_csv: str | Path, out_png: str | Path) -> Path:
    """The learning curve of ``{name}_returns.csv``: the mean episode cost (minus the return) per
    rollout against env steps, on a log scale (a starved plant's episodes cost 1e12, a served
    one's 1e2..1e4), with the median over the last ten rollouts marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    returns_csv = Path(returns_csv)
    with returns_csv.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    steps = np.array([float(r["step"]) for r in rows])
    mean = np.array([float(r["mean_return"]) for r in rows])
    cost = -mean
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ok = np.isfinite(cost) & (cost > 0)
    ax.plot(steps[ok], cost[ok], marker="o" if len(rows) < 30 else None, markersize=3, lw=1)
    if ok.any():
        tail = float(np.median(cost[ok][-10:]))
        ax.axhline(tail, color="k", ls=":", lw=1, label=f"median of the last 10 rollouts: {tail:.3g}")
        ax.legend(fontsize=8)
        ax.set_yscale("log")
    ax.set_xlabel("environment steps (slots, all envs)")
    ax.set_ylabel("mean episode cost (minus the return)")
    name = returns_csv.name.removesuffix("_returns.csv").removesuffix(".csv")
    ax.set_title(f"{name}: PPO learning curve of the learned scheduler", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(out_png)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
