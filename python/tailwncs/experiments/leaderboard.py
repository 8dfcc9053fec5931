"""The scheduler leaderboard of ``tailwncs reproduce`` (issue 19): every scheduler x predictor
{none, kalman, ekf, gpr_residual} x policy {tail, aware} at M in {6, 21} and C in {1, 2}, on the paper's
mountain car and on a heterogeneous fleet of three loop classes (``data/scenarios/fleet3.toml``,
also ``examples/fleet3.toml``), with 95% confidence intervals and the share of slots in which the
scheduler's choice differs from max-age's; CoDesign's one-factor ablation (each component put
back to V1's), so that the report says how much of the gain the scheduler carries; and the
learned scheduler against every hand-written rule at each M.

Both grids are sweeps (:mod:`.sweep`) on the resumable Parquet store: the leaderboard's cells are
(fleet, M, C) and its methods the designs ``"scheduler+predictor+policy"``, one chunk per point,
in ``DIR/store``; the learned-by-M grid in ``DIR/store-learned``. An interrupted run resumes from
the store, either runs on the local or the Ray executor, and pandas, pyarrow and DuckDB read each
store as one dataset of per-run rows. ``leaderboard.csv`` and ``learned_by_m.csv`` (one row per
point, raw costs) are written from the stores. CoDesign's ablation simulates nothing: its five
designs are leaderboard points at C = 1.
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..policy import concrete_role
from ..sim import METHODS, SCHEDULERS, Method
from .plot import legend_below, plot_relative
from .sweep import sweep

FLEETS = ("mountain_car", "fleet3")
LEADERBOARD_M = (6, 21)
LEADERBOARD_C = (1, 2)
#: The predictors of the grid: holding the last reception and the model predictors (the linearized
#: rollout, the plant's own map, decision 28, and the residual GP; ARIMA and the state GP lose to
#: holding on equal data, docs/model.md decision 27, and cost most).
LEADERBOARD_PREDICTORS = ("none", "kalman", "ekf", "gpr_residual")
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


def design(scheduler: str, predictor: str, policy: str) -> str:
    """The sweep's name of a design that is no preset (:func:`tailwncs.sim.resolve_method` reads it)."""
    return f"{scheduler}+{predictor}+{policy}"


def leaderboard_spec(
    runs: int,
    horizon: int,
    seed: int,
    fleets: Sequence[str] = FLEETS,
    ms: Sequence[int] = LEADERBOARD_M,
    cs: Sequence[int] = LEADERBOARD_C,
    schedulers: Sequence[str] = SCHEDULERS,
    predictors: Sequence[str] = LEADERBOARD_PREDICTORS,
    policies: Sequence[str] = LEADERBOARD_POLICIES,
) -> dict[str, Any]:
    """The leaderboard as a sweep: cells (fleet, M, C), every scheduler x predictor x policy as a
    method, one chunk of ``runs`` per point (as one ``simulate`` call of ``runs`` runs computes it)."""
    return {
        "base": "paper",
        "methods": [design(*d) for d in itertools.product(schedulers, predictors, policies)],
        "runs": runs,
        "horizon": horizon,
        "seed": seed,
        "chunk_runs": runs,
        "axes": {"fleet": list(fleets), "num_systems": list(ms), "channels": list(cs)},
    }


def board_rows(table: Any, methods: Sequence[str], horizon: int, seed: int) -> list[dict[str, Any]]:
    """One :data:`COLUMNS` row per (cell, method) of a store's per-run rows, in the sweep's order
    (cells, then ``methods``). Total cost, its CI, the diverged runs and ``differs_from_max_age``
    are computed as one ``simulate`` call's result gave them, bit for bit; ``aoi`` (the mean over
    systems and non-diverged runs) and ``power`` (summed over the systems) from the store's
    per-run system means, equal to round-off."""
    data = table.to_pydict()
    groups: dict[tuple[int, str], list[int]] = {}
    for i, (cell, meth) in enumerate(zip(data["cell"], data["method"], strict=True)):
        groups.setdefault((cell, meth), []).append(i)
    order = {m: k for k, m in enumerate(methods)}
    rows = []
    for (_, meth), idx in sorted(groups.items(), key=lambda kv: (kv[0][0], order.get(kv[0][1], len(order)))):
        idx.sort(key=lambda i: data["run"][i])
        col = {k: np.array([data[k][i] for i in idx]) for k in ("total_cost", "aoi", "power", "ca_differs")}
        ok = np.array([data["diverged_slot"][i] for i in idx]) < 0
        first = idx[0]
        m = int(data["num_systems"][first])
        n = int(ok.sum())
        tot = col["total_cost"][ok]
        sched, pred, pol = meth.split("+", 2)
        # The store keeps each run's share of differing slots; its integer count is exact again
        # after rint, so the mean over every run is the one the single call's counts gave.
        counts = np.rint(col["ca_differs"] * horizon)
        rows.append(
            {
                "fleet": data["fleet"][first] if "fleet" in data else "mountain_car",
                "num_systems": m,
                "channels": int(data["channels"][first]) if "channels" in data else 1,
                "scheduler": sched,
                "predictor": pred,
                "policy": pol,
                "runs": len(idx),
                "horizon": horizon,
                "seed": seed,
                "diverged_runs": len(idx) - n,
                "total_cost": float(tot.mean()) if n else math.nan,
                "total_cost_ci95": float(1.96 * tot.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
                "aoi": float(col["aoi"][ok].mean()) if n else math.nan,
                "power": float((col["power"][ok] * m).mean()) if n else math.nan,
                "differs_from_max_age": float(np.mean(counts) / horizon),
            }
        )
    return rows


def _write_csv(path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str] = COLUMNS) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)  # atomic: a reader never sees half a table


def _run(
    spec: dict[str, Any], store: Path, csv_path: Path, executor: str, address: str | None, progress: bool
) -> list[dict[str, Any]]:
    """The sweep ``spec`` on ``store`` (resumed), summarized to one row per point, also to ``csv_path``."""
    table = sweep(spec, store, executor, address, progress=progress)
    rows = board_rows(table, spec["methods"], spec["horizon"], spec["seed"])
    _write_csv(csv_path, rows)
    return rows


def leaderboard(
    out: Path,
    runs: int,
    horizon: int,
    seed: int,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    **grid: Sequence[Any],
) -> list[dict[str, Any]]:
    """Every scheduler x predictor x policy at every (fleet, M, C) on the store ``out/store`` (a
    point already stored with the same runs, horizon and seed is not simulated again: an
    interrupted leaderboard resumes); the rows also to ``out/leaderboard.csv``. ``grid`` narrows
    the grid (the keywords of :func:`leaderboard_spec`)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = leaderboard_spec(runs, horizon, seed, **grid)
    return _run(spec, out / "store", out / "leaderboard.csv", executor, address, progress)


#: CoDesign's components and V1's, for the one-factor ablation.
ABLATION = {
    "CoDesign": METHODS["CoDesign"],
    "scheduler -> round_robin": Method("round_robin", METHODS["CoDesign"].predictor, METHODS["CoDesign"].policy),
    "predictor -> none": Method(METHODS["CoDesign"].scheduler, "none", METHODS["CoDesign"].policy),
    "policy -> tail": Method(METHODS["CoDesign"].scheduler, METHODS["CoDesign"].predictor, "tail"),
    "V1": METHODS["V1"],
}


def codesign_ablation(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """CoDesign with each of its components put back to V1's, at every (fleet, M) of the
    leaderboard's ``rows`` at C = 1: each variant is a leaderboard design, so its row is read, not
    simulated again (the same scenario, runs, horizon and seed give the same numbers)."""
    by = {
        (r["fleet"], r["num_systems"], r["scheduler"], r["predictor"], r["policy"]): r
        for r in rows
        if r["channels"] == 1
    }
    out = []
    for fleet, m in sorted({(k[0], k[1]) for k in by}, key=lambda k: (_fleet_order(k[0]), k[1])):
        for name, meth in ABLATION.items():
            # The gated role's row at a point is the row of the role it plays there (its configuration).
            row = by.get((fleet, m, meth.scheduler, meth.predictor, concrete_role(meth.policy, m, 1)))
            if row is not None:
                out.append({**row, "variant": name})
    return out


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
        f"Every scheduler x predictor {{{', '.join(LEADERBOARD_PREDICTORS)}}} x policy {{tail, aware}}, "
        f"{runs} runs each (`leaderboard.csv` has every row). Total cost per system with its 95% CI; `differs` is the "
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
            is_cd = mark == (cd.scheduler, cd.predictor, concrete_role(cd.policy, m, c))
            if i < top or is_v1 or is_cd:
                label = " (V1)" if is_v1 else " (CoDesign)" if is_cd else ""
                lines.append(
                    f"| {i + 1} | {r['scheduler']}{label} | {r['predictor']} | {r['policy']} | "
                    f"{_fmt(r['total_cost'])} | {_fmt(r['total_cost_ci95'])} | "
                    f"{100 * r['differs_from_max_age']:.0f}% | {r['diverged_runs']} |"
                )
        lines.append("")
    lines += [
        "![leaderboard](fig_leaderboard.png)",
        "",
        "The figure shows each scheduler with its best predictor and policy, its total cost divided by the "
        "best scheduler's at each point (the raw costs: `leaderboard.csv`).",
        "",
    ]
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
        "![CoDesign's ablation](fig_codesign_ablation.png)",
        "",
    ]
    return lines


def _scheduler_share(by: dict[str, float]) -> str:
    cd, v1, rr = by.get("CoDesign", math.nan), by.get("V1", math.nan), by.get("scheduler -> round_robin", math.nan)
    if not all(math.isfinite(x) and x > 0 for x in (cd, v1, rr)) or v1 <= cd:
        return "n/a (CoDesign does not beat V1)" if math.isfinite(cd) and math.isfinite(v1) and v1 <= cd else "n/a"
    return f"{100 * math.log(rr / cd) / math.log(v1 / cd):.0f}%"


# -- the lossy leaderboard: where the scheduler matters (issue 29, item 5) --------------------------

#: Its points and predictors: fleet ``lossy`` (fleet3's classes at path losses spread over 0-15 dB,
#: correlated fading; :data:`.settings.LOSSY_FLEET`) with the loss-aware rules (``loss_aware``,
#: docs/model.md decision 30), every scheduler x these predictors x {tail, aware}.
LOSSY_M = (6, 12, 21)
LOSSY_C = (1, 2)
LOSSY_PREDICTORS = ("none", "kalman", "ekf")
#: What ``--quick`` keeps of it: the point of the headline (M = 21, C = 1) with the predictor of
#: every design the full board chooses (ekf: at M = 21 the linearized rollout leaves the plant).
LOSSY_QUICK: dict[str, tuple[Any, ...]] = {"ms": (21,), "cs": (1,), "predictors": ("ekf",)}
#: The seed each point's design is chosen on; the report's seed is another one.
CHOICE_SEED = 1


def lossy_spec(runs: int, horizon: int, seed: int, **grid: Sequence[Any]) -> dict[str, Any]:
    """The lossy leaderboard as a sweep: the leaderboard's designs on fleet ``lossy`` with
    correlated fading and the loss-aware rules; ``grid`` (the keywords of
    :func:`leaderboard_spec`) narrows :data:`LOSSY_M`, :data:`LOSSY_C` and :data:`LOSSY_PREDICTORS`."""
    from .settings import LOSSY_FADING_RHO, LOSSY_FLEET

    grid = {"ms": LOSSY_M, "cs": LOSSY_C, "predictors": LOSSY_PREDICTORS, **grid}
    spec = leaderboard_spec(runs, horizon, seed, fleets=(LOSSY_FLEET,), **grid)  # type: ignore[arg-type]
    spec["scenario"] = {"fading_rho": LOSSY_FADING_RHO, "loss_aware": True}
    return spec


def choice_seed(seed: int) -> int:
    """The seed the lossy board chooses its designs on: :data:`CHOICE_SEED`, or the next one when
    the report's seed is that one."""
    return CHOICE_SEED if seed != CHOICE_SEED else CHOICE_SEED + 1


def lossy_board(
    out: Path,
    runs: int,
    horizon: int,
    seed: int,
    quick: bool = False,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], int]:
    """The lossy leaderboard on the choice seed (``out/store-lossy-choice``, ``lossy_choice.csv``)
    and on the report's ``seed`` (``out/store-lossy``, ``lossy.csv``), both resumable; returns
    (choice rows, report rows, choice seed)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grid = LOSSY_QUICK if quick else {}
    cseed = choice_seed(seed)
    choice = _run(
        lossy_spec(runs, horizon, cseed, **grid), out / "store-lossy-choice", out / "lossy_choice.csv",
        executor, address, progress,
    )  # fmt: skip
    spec = lossy_spec(runs, horizon, seed, **grid)
    report = _run(spec, out / "store-lossy", out / "lossy.csv", executor, address, progress)
    return choice, report, cseed


def _key(r: dict[str, Any]) -> tuple[str, str, str]:
    return (r["scheduler"], r["predictor"], r["policy"])


def lossy_points(choice: list[dict[str, Any]], report: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (M, C): the design of least total cost on the choice seed, its cost on the report's
    seed, the same design's with round robin and with max-age instead of its scheduler, what the
    scheduler carries (1 - design / round robin's), and the lowest design on the report's seed."""
    out = []
    for m, c in sorted({(r["num_systems"], r["channels"]) for r in report}):
        here = [r for r in choice if (r["num_systems"], r["channels"]) == (m, c) and math.isfinite(r["total_cost"])]
        rep = {_key(r): r for r in report if (r["num_systems"], r["channels"]) == (m, c)}
        if not here:
            continue
        chosen = min(here, key=lambda r: r["total_cost"])
        sched, pred, pol = _key(chosen)
        got, rr, ma = rep.get((sched, pred, pol)), rep.get(("round_robin", pred, pol)), rep.get(("max_age", pred, pol))
        finite = [r for r in rep.values() if math.isfinite(r["total_cost"])]
        lowest = min(finite, key=lambda r: r["total_cost"]) if finite else None
        cost = got["total_cost"] if got else math.nan
        rr_cost = rr["total_cost"] if rr else math.nan
        out.append(
            {
                "num_systems": m,
                "channels": c,
                "design": design(sched, pred, pol),
                "cost": cost,
                "ci95": got["total_cost_ci95"] if got else math.nan,
                "diverged": got["diverged_runs"] if got else 0,
                "round_robin": rr_cost,
                "rr_diverged": rr["diverged_runs"] if rr else 0,
                "max_age": ma["total_cost"] if ma else math.nan,
                "carried": 1.0 - cost / rr_cost if math.isfinite(cost) and math.isfinite(rr_cost) else math.nan,
                "lowest": design(*_key(lowest)) if lowest else "n/a",
                "lowest_cost": lowest["total_cost"] if lowest else math.nan,
            }
        )
    return out


def lossy_lines(choice: list[dict[str, Any]], report: list[dict[str, Any]], cseed: int, runs: int) -> list[str]:
    """The report's section on the lossy leaderboard (:func:`lossy_points`)."""
    from .settings import LOSSY_FADING_RHO, LOSSY_PATH_LOSS_DB

    seed = report[0]["seed"] if report else "?"
    preds = sorted({r["predictor"] for r in report}, key=lambda p: LOSSY_PREDICTORS.index(p))
    lines = [
        "## Where the scheduler matters: a lossy uplink",
        "",
        f"fleet3's classes cycled to M systems, system m of M at {LOSSY_PATH_LOSS_DB:g} m/(M-1) dB of path loss "
        f"beyond the paper's channel, fading correlated from slot to slot (rho = {LOSSY_FADING_RHO:g}), the paper's "
        "fixed 28.2 dBm uplink: the far sensors reach gamma_0 in as few as 30% of their slots on one sub-channel. "
        "whittle, voi, dpp and opportunistic price each sensor's success probability (`loss_aware`, docs/model.md "
        "decisions 30-31). "
        f"Every scheduler x predictor {{{', '.join(preds)}}} x policy {{tail, aware}}, {runs} runs each. Each point's "
        f"design is the cheapest on seed {cseed} (`lossy_choice.csv`); its cost is reported on seed {seed} "
        "(`lossy.csv`), beside the same predictor and policy with round robin and with max-age. "
        "'carried' = 1 - design / round robin's: the share of the cost the scheduler removes.",
        "",
        "| M | C | design (chosen) | total cost | 95% CI | with round robin | carried | with max-age | lowest here |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for p in lossy_points(choice, report):
        div = f" ({p['diverged']} diverged)" if p["diverged"] else ""
        rr_div = f" ({p['rr_diverged']} diverged)" if p["rr_diverged"] else ""
        carried = f"{100 * p['carried']:.0f}%" if math.isfinite(p["carried"]) else "n/a"
        lines.append(
            f"| {p['num_systems']} | {p['channels']} | {p['design']} | {_fmt(p['cost'])}{div} | {_fmt(p['ci95'])} | "
            f"{_fmt(p['round_robin'])}{rr_div} | {carried} | {_fmt(p['max_age'])} | "
            f"{p['lowest']} {_fmt(p['lowest_cost'])} |"
        )
    lines += ["", "![lossy leaderboard](fig_lossy.png)", ""]
    return lines


# -- the learned scheduler against the hand-written rules at every M (issue 20) ---------------------

#: The rules the learned scheduler is compared with, each with the shipped scorer's controllers.
HAND_RULES = tuple(s for s in SCHEDULERS if s != "learned")
LEARNED_M = tuple(range(3, 22))


def learned_spec(runs: int, horizon: int, seed: int, ms: Sequence[int] = LEARNED_M) -> dict[str, Any]:
    """The learned-by-M grid as a sweep: cells M (C = 1, the paper's mountain car), the learned
    scheduler and every hand-written rule as methods, each with V1+A's controllers."""
    return {
        "base": "paper",
        "methods": [design(s, "kalman", "aware") for s in ("learned", *HAND_RULES)],
        "runs": runs,
        "horizon": horizon,
        "seed": seed,
        "chunk_runs": runs,
        "axes": {"num_systems": list(ms)},
    }


def learned_by_m(
    out: Path,
    runs: int,
    horizon: int,
    seed: int,
    ms: Sequence[int] = LEARNED_M,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """The shipped learned scheduler and every hand-written rule at each M (C = 1, the paper's
    mountain car), all with the controllers it was trained with (the model predictor and the
    age-aware policy, V1+A's), on the store ``out/store-learned`` (resumable); the rows also to
    ``out/learned_by_m.csv``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = learned_spec(runs, horizon, seed, ms)
    return _run(spec, out / "store-learned", out / "learned_by_m.csv", executor, address, progress)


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
        "The figure divides each rule's total cost by the best rule's at that M (the raw costs: `learned_by_m.csv`).",
        "",
        "![learned scheduler](fig_learned_by_m.png)",
        "",
        "Its training (the shipped `scheduler_returns.csv`; the command and timings in `scheduler.json`'s `meta`):",
        "",
        "![learning curve](fig_scheduler_learning_curve.png)",
        "",
    ]
    return lines


#: The M of the learned-by-M grid in a quick run.
LEARNED_QUICK_M = (3, 6, 12, 21)


#: What :func:`run_board` returns.
Board = tuple[
    list[dict[str, Any]],
    list[dict[str, Any]],
    int,
    list[dict[str, Any]],
    tuple[list[dict[str, Any]], list[dict[str, Any]], int],
]


def run_board(
    out: Path,
    figures: Path,
    runs: int,
    horizon: int,
    seed: int,
    quick: bool = False,
    executor: str = "local",
    address: str | None = None,
) -> Board:
    """The leaderboard, the learned-by-M grid and the lossy leaderboard on their stores in ``out``
    (one executor session for all), CoDesign's ablation from the leaderboard, and their figures
    (with the shipped scheduler's learning curve) into ``figures``; returns (leaderboard rows,
    ablation rows, runs, learned-by-M rows, :func:`lossy_board`'s), what :func:`leaderboard_section`,
    :func:`learned_lines` and :func:`lossy_lines` read."""
    from ..policy import shipped_policy_path
    from .executors import session

    with session(executor, address):
        rows = leaderboard(out, runs, horizon, seed, executor, address)
        ms = LEARNED_QUICK_M if quick else LEARNED_M
        learned = learned_by_m(out, runs, horizon, seed, ms, executor, address)
        lossy = lossy_board(out, runs, horizon, seed, quick, executor, address)
    ablation = codesign_ablation(rows)
    figures.mkdir(parents=True, exist_ok=True)
    plot_learned_by_m(learned, figures / "fig_learned_by_m.png")
    plot_leaderboard(rows, figures / "fig_leaderboard.png")
    plot_leaderboard(lossy[1], figures / "fig_lossy.png")
    plot_codesign_ablation(ablation, figures / "fig_codesign_ablation.png")
    curve = shipped_policy_path("scheduler").with_name("scheduler_returns.csv")
    plot_learning_curve(curve, figures / "fig_scheduler_learning_curve.png")
    return rows, ablation, runs, learned, lossy


def board_command(
    out: Path,
    quick: bool = False,
    runs: int | None = None,
    seed: int = 0,
    horizon: int = 1000,
    executor: str = "local",
    address: str | None = None,
) -> Path:
    """``tailwncs leaderboard``: :func:`run_board` into ``out`` (``runs`` 20 by default, 4 when
    ``quick``) and ``out/report.md``, the report's leaderboard, learned-scheduler and lossy
    sections."""
    from .settings import check_experiment_args

    check_experiment_args(runs, horizon, seed, executor)
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    runs = runs or (4 if quick else 20)
    rows, ablation, runs, learned, lossy = run_board(out, out, runs, horizon, seed, quick, executor, address)
    lines = leaderboard_section(rows, ablation, runs) + learned_lines(learned, runs) + lossy_lines(*lossy, runs)
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def plot_learned_by_m(rows: list[dict[str, Any]], path: Path) -> Path:
    """The learned scheduler's and every hand-written rule's total cost over the best rule's at
    each M (integer ticks); the raw costs are ``learned_by_m.csv``'s."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.8))
    series = {}
    for sched in ("learned", *HAND_RULES):
        sub = sorted((r for r in rows if r["scheduler"] == sched), key=lambda r: r["num_systems"])
        if sub:
            series[sched] = ([r["num_systems"] for r in sub], [r["total_cost"] for r in sub])
    plot_relative(ax, series, styles={"learned": {"lw": 2.5, "color": "k"}})
    ax.set_xlabel("systems M")
    ax.set_ylabel("total cost / the best rule's at that M")
    ax.set_title("Learned scheduler vs hand-written rules (V1+A controllers, C = 1)", fontsize=10)
    legend_below(fig, ax)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def _panels(keys: list[tuple[Any, ...]], width: float = 5.0) -> tuple[Any, list[Any]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(2, len(keys))
    nrows = math.ceil(len(keys) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(width * cols, 3.6 * nrows), squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[len(keys) :]:
        ax.set_visible(False)
    return fig, flat


def plot_leaderboard(rows: list[dict[str, Any]], path: Path) -> Path:
    """Per (fleet, C), each scheduler's best design (over predictor x policy) against M, its total
    cost over the best scheduler's at that M; the raw costs of every design are ``leaderboard.csv``'s."""
    import matplotlib.pyplot as plt

    keys = sorted({(r["fleet"], r["channels"]) for r in rows}, key=lambda k: (_fleet_order(k[0]), k[1]))
    fig, axes = _panels(keys)
    for ax, (fleet, c) in zip(axes, keys, strict=False):
        series = {}
        for sched in SCHEDULERS:
            best = {}
            for r in rows:
                if (r["fleet"], r["channels"], r["scheduler"]) == (fleet, c, sched) and math.isfinite(r["total_cost"]):
                    m = r["num_systems"]
                    best[m] = min(best.get(m, math.inf), r["total_cost"])
            if best:
                series[sched] = (sorted(best), [best[m] for m in sorted(best)])
        plot_relative(ax, series)
        ax.set_title(f"{fleet}, C = {c}", fontsize=9)
        ax.set_xlabel("systems M")
        ax.set_ylabel("best design's total cost / best's")
    fig.suptitle("Leaderboard: each scheduler with its best predictor and policy, relative to the best", fontsize=10)
    legend_below(fig, axes[0])
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def plot_codesign_ablation(ablation: list[dict[str, Any]], path: Path) -> Path:
    """Per fleet, CoDesign and each one-factor variant against M (C = 1), total cost over the best
    variant's at that M; the raw costs are ``leaderboard.csv``'s rows of these designs."""
    import matplotlib.pyplot as plt

    fleets = sorted({r["fleet"] for r in ablation}, key=_fleet_order)
    fig, axes = _panels([(f,) for f in fleets])
    for ax, fleet in zip(axes, fleets, strict=False):
        series = {}
        for name in ABLATION:
            sub = sorted(
                (r for r in ablation if (r["fleet"], r["variant"]) == (fleet, name)), key=lambda r: r["num_systems"]
            )
            if sub:
                series[name] = ([r["num_systems"] for r in sub], [r["total_cost"] for r in sub])
        plot_relative(ax, series, styles={"CoDesign": {"lw": 2.5, "color": "k"}})
        ax.set_title(f"{fleet}, C = 1", fontsize=9)
        ax.set_xlabel("systems M")
        ax.set_ylabel("total cost / the best variant's")
    fig.suptitle("CoDesign's one-factor ablation, relative to the best variant per point", fontsize=10)
    legend_below(fig, axes[0], ncol=3)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def _fleet_order(fleet: str) -> int:
    return FLEETS.index(fleet) if fleet in FLEETS else len(FLEETS)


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
