"""``tailwncs reproduce``: the paper's Section V end to end.

Fig. 1 (RL convergence of both objectives), Fig. 2a-c (total, control and stability cost per
system against M for V1..V4 and Full), ``summary.csv`` and ``report.md`` comparing with what the
paper reports. Uses the policies shipped in the package unless ``retrain``.
"""

from __future__ import annotations

import csv
import math
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..policy import GATE_LOAD, shipped_policy_path
from ..scenario import Scenario
from ..sim import METRICS, simulate
from .executors import session
from .leaderboard import Board
from .settings import FACTORS, SETTING_TITLE, check_experiment_args, scenario_for
from .sweep import rows_by_method_m, summarize, sweep

SUMMARY_COLUMNS = [
    "method",
    "num_systems",
    "runs",
    *METRICS,
    *(f"{m}_ci95" for m in METRICS),
    "diverged_runs",
    "fairness",
    "ca_differs",
]

GRID_M = (3, 6, 9, 12, 15, 18, 21)
QUICK_AUTHORS_M = (6, 21)
VARIANTS = ("V1", "V2", "V3", "V4", "Full")
# Beyond the paper: action-aware prediction (Full+), the model predictor with round robin (V1+K)
# and, in the paper setting whose plant and channel it was trained on, the age-aware policy (V1+A).
BEYOND = ("Full+", "V1+K", "V1+A", "CoDesign")
PAPER_ONLY = ("V1+A", "CoDesign")
# The residual GP of Full+ keeps the paper's GPR (periodic kernel, fixed ML hyperparameters, the
# last receptions) in both settings: the authors' per-slot series refit models states, not residuals.
RESIDUAL_GPR = ("gpr_kernel", "gpr_hyper", "gpr_h", "gpr_l", "gpr_s", "gpr_noise", "gpr_data", "gpr_window", "gpr_lag")
PREDICTORS_FIG = ("none", "arima", "gpr", "gpr_residual", "kalman", "ekf")
PAPER = {
    "reduction_vs_V1": {6: 0.15, 21: 0.22},
    "control_ratio_M6": {"V1": 4.3, "V2": 2.8},
    "convergence_epochs": 70,
}


def _load_returns(path: Path) -> np.ndarray:
    with path.open() as fh:
        return np.array([float(r["mean_discounted_return"]) for r in csv.DictReader(fh)])


def convergence_epoch(returns: np.ndarray, tol: float = 0.2, window: int = 5) -> int:
    """First epoch after which the ``window``-epoch moving average of the mean discounted return
    stays within ``tol`` (relative) of its final value."""
    if len(returns) < window:
        return len(returns)
    ma = np.convolve(returns, np.ones(window) / window, mode="valid")
    final = ma[-1]
    inside = np.abs(ma - final) <= tol * max(abs(final), 1e-12)
    for i in range(len(ma)):
        if inside[i:].all():
            return i + window
    return len(returns)


#: The RL policies the experiments run: the linearized plant's (appendix), the mountain car's
#: (paper setting) and the age-aware one (V1+A), with the scenario field that names each.
RL_POLICIES = {
    "tail": ("linearized", "tail_policy"),
    "classic": ("linearized", "classic_policy"),
    "tail_mc": ("paper", "tail_policy"),
    "classic_mc": ("paper", "classic_policy"),
    "tail_age": ("paper", "aware_policy"),
}


def _policies(out: Path, retrain: bool, quick: bool, seed: int) -> dict[str, Path]:
    """CSV logs of the RL policies; retrained into ``out/policies`` if asked, each by the command
    recorded in its shipped metadata with ``--seed`` and ``--out`` replaced (and a fifth of the
    epochs when ``quick``)."""
    import json
    import shlex

    logs = {}
    for name in RL_POLICIES:
        if not retrain:
            logs[name] = shipped_policy_path(name).with_name(f"{name}_returns.csv")
            continue
        from ..train_command import parse_train_command, train

        recorded = json.loads(shipped_policy_path(name).read_text())["meta"]["command"]
        argv = shlex.split(recorded)[1:]
        args = parse_train_command(recorded)
        args.seed, args.out, args.name = seed, str(out / "policies"), name
        if quick:
            args.epochs = max(1, args.epochs // 5)
        args.epochs_given = True
        cmd = shlex.join(["tailwncs", *argv]) + f"  # rerun with --seed {seed} --epochs {args.epochs}"
        train(args, command=cmd)
        logs[name] = out / "policies" / f"{name}_returns.csv"
    return logs


def reproduce(
    out: Path,
    quick: bool = False,
    retrain: bool = False,
    seed: int = 0,
    runs: int | None = None,
    horizon: int = 1000,
    executor: str = "local",
    address: str | None = None,
) -> Path:
    """Run the experiments in both settings (paper as written on the nonlinear mountain car; the
    authors' scripts) and the linearized-plant appendix, the one-factor ablation, and write
    figures, ``summary.csv`` and ``report.md`` into ``out``."""
    check_experiment_args(runs, horizon, seed, executor)
    import matplotlib

    matplotlib.use("Agg")
    from .ablate import ablate

    t0 = time.time()
    out.mkdir(parents=True, exist_ok=True)
    ablation_runs = runs
    runs = runs or (10 if quick else 100)
    # The authors' GPR is refit by maximum likelihood every slot for every system (about 0.3 ms
    # per plant-slot), so the quick run samples their setting at M = 6 and 21 with fewer runs.
    authors_runs = min(runs, 4) if quick else runs
    logs = _policies(out, retrain, quick, seed)
    overrides: dict[str, dict[str, Any]] = {"paper": {}, "linearized": {}}
    if retrain:
        for name, (setting, field) in RL_POLICIES.items():
            overrides[setting][field] = str(out / "policies" / f"{name}.json")
    plan = {
        "paper": (GRID_M, runs, overrides["paper"]),
        "authors": (QUICK_AUTHORS_M if quick else GRID_M, authors_runs, {}),
        "linearized": (GRID_M, runs, overrides["linearized"]),
    }
    rows: dict[str, dict[tuple[str, int], dict[str, Any]]] = {}
    # Every sweep on one executor session (one Ray instance for all of them).
    with session(executor, address):
        for name, (ms, r, ov) in plan.items():
            rows[name] = setting_sweeps(out / name, name, ms, r, horizon, seed, ov, executor, address)
        _write_summaries(out, rows)
        figs_pred = _prediction_figure(out, runs, horizon, seed, overrides["paper"])
        v_rows, v_fig = v_sweep(
            out / "v_sweep", runs=4 if quick else 20, horizon=horizon, seed=seed, executor=executor, address=address
        )
        figs_pred.update(v_fig)
        table = ablate(
            out / "ablation",
            quick=quick,
            seed=seed,
            runs=ablation_runs,
            horizon=horizon,
            executor=executor,
            address=address,
        )
        from .leaderboard import run_board

        board = run_board(
            out / "leaderboard", out, min(runs, 4 if quick else 20), horizon, seed, quick, executor, address
        )
        from .leaderboard import choice_seed
        from .robustness import plot_robustness, robustness

        robust = robustness(
            out / "robustness", None, quick, seed, choice_seed(seed), min(runs, 4 if quick else 20), None,
            horizon, executor, address,
        )  # fmt: skip
        plot_robustness(robust, out / "fig_robustness.png")
    figs = _figures(out, {}, logs, "")
    figs.update(figs_pred)
    figs.update(_fig_codesign(out, rows["paper"]))
    for name, setting_rows in rows.items():
        figs.update(_figures(out, setting_rows, {}, name))
    from .authors_scripts import compare, write_csv

    authors_rows = compare(runs=min(runs, 4) if quick else 20, seed=seed, cache=out / "authors_scripts.json")
    write_csv(out / "authors_scripts.csv", authors_rows)
    data = ReportData(
        rows_by=rows,
        logs=logs,
        policies={obj: (out / "policies" / f"{obj}.json") if retrain else shipped_policy_path(obj) for obj in logs},
        figs=figs,
        runs={name: plan[name][1] for name in plan},
        horizon=horizon,
        quick=quick,
        retrain=retrain,
        secs=time.time() - t0,
        ablation=table,
        v_rows=v_rows,
        prediction=_read_prediction(out),
        board=board,
        authors_rows=authors_rows,
        robust=robust,
    )
    return _report(out, data)


def _fig_codesign(out: Path, rows: dict) -> dict[str, str]:
    """Total cost against M for V1, Full, Full+ and CoDesign in the paper setting."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8))
    for v, marker in zip(("V1", "Full", "Full+", "CoDesign"), "osD*", strict=True):
        ms, mean, ci = _series(rows, v, "total_cost")
        keep = np.isfinite(mean)
        if keep.any():
            ax.errorbar(np.array(ms)[keep], mean[keep], yerr=ci[keep], marker=marker, capsize=3, label=v)
    ax.set_xlabel("number of control systems M")
    ax.set_ylabel("total cost per system (mean, 95% CI)")
    ax.set_yscale("log")
    ax.set_xticks(GRID_M)
    ax.set_title("CoDesign against the paper's variants\n" + SETTING_TITLE["paper"], fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(out / "fig_codesign_total_cost.png", dpi=150)
    plt.close(fig)
    return {"fig_codesign": "fig_codesign_total_cost.png"}


V_GRID = (1.0, 10.0, 100.0, 1e3, 1e4, 1e5)


def setting_sweeps(
    out: Path,
    name: str,
    ms: Sequence[int],
    runs: int,
    horizon: int,
    seed: int,
    overrides: dict[str, Any],
    executor: str = "local",
    address: str | None = None,
) -> dict[tuple[str, int], dict[str, Any]]:
    """The variants (and, outside the linearized appendix, the presets beyond the paper) of one
    setting at every M of ``ms``: a sweep over M on the resumable store ``out/store`` (a cell
    already stored with the same inputs is kept; another horizon, seed or setting supersedes it).
    Full+ keeps the paper's GPR for its residuals, so it is a sweep of its own (``store-residual``).
    Returns the rows by (method, M)."""
    beyond = [v for v in BEYOND if v != "Full+" and (name == "paper" or v not in PAPER_ONLY)]
    groups: list[tuple[list[str], dict[str, Any]]] = [(list(VARIANTS) + (beyond if name != "linearized" else []), {})]
    if name != "linearized":
        groups.append((["Full+"], {k: Scenario.model_fields[k].default for k in RESIDUAL_GPR}))
    rows: dict[tuple[str, int], dict[str, Any]] = {}
    for k, (methods, extra) in enumerate(groups):
        spec = _setting_spec(name, methods, ms, runs, horizon, seed, {**overrides, **extra})
        table = sweep(spec, out / ("store" if k == 0 else "store-residual"), executor, address)
        rows.update(rows_by_method_m(table))
    return rows


def v_sweep(
    out: Path, runs: int, horizon: int, seed: int, executor: str = "local", address: str | None = None
) -> tuple[list[dict[str, Any]], dict[str, str]]:
    """The drift-plus-penalty trade-off: Full on the paper setting for V in a log grid and M in
    {6, 21}, through the sweep machinery (resumable); returns the summary rows and the figure."""
    import matplotlib.pyplot as plt

    spec = {
        "base": "paper",
        "methods": ["Full"],
        "runs": runs,
        "horizon": horizon,
        "seed": seed,
        "chunk_runs": runs,
        "axes": {"num_systems": [6, 21], "v": list(V_GRID)},
    }
    rows = summarize(sweep(spec, out, executor, address))
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for ax, m in zip(axes, (6, 21), strict=True):
        rs = sorted((r for r in rows if r["num_systems"] == m), key=lambda r: r["v"])
        v = np.array([r["v"] for r in rs])
        # The total last, dashed and hollow: where the communication cost is negligible it lies on
        # the stability cost and would hide under it.
        for key, marker, style in (
            ("stability_cost", "s", {}),
            ("comm_cost", "^", {}),
            ("total_cost", "o", {"ls": "--", "mfc": "none", "ms": 9}),
        ):
            y = np.array([r[key] for r in rs])
            ci = np.nan_to_num(np.array([r[key + "_ci95"] for r in rs]))
            ax.errorbar(v, y, yerr=ci, marker=marker, capsize=2, label=key.replace("_", " "), **style)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("Lyapunov trade-off V")
        ax.set_ylabel("time-averaged cost per system (95% CI)")
        tw = ax.twinx()
        tw.plot(v, [r["ca_differs"] for r in rs], "k--", lw=1, label="slots CA != max-age")
        tw.set_ylabel("fraction of slots CA != max-age")
        tw.set_ylim(0, 1)
        ax.set_title(f"Full, {SETTING_TITLE['paper']}, M = {m}", fontsize=9)
        # The middle of the log axis is empty between the cost curves (top) and the comm cost.
        ax.legend(fontsize=7, loc="center left")
        tw.legend(fontsize=7, loc="center right")
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(out.parent / "fig_v_sweep.png", dpi=150)
    plt.close(fig)
    return rows, {"fig_v_sweep": "fig_v_sweep.png"}


def _v_section(rows: list[dict[str, Any]], horizon: int) -> list[str]:
    lines = ["## The control-aware scheduler: the V trade-off, checked", ""]
    lines += [
        "| M | V | total | stability | comm | AoI | fairness (std of per-system total) | slots CA != max-age |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: (r["num_systems"], r["v"])):
        lines.append(
            f"| {r['num_systems']} | {r['v']:g} | {_fmt(r['total_cost'])} ({_fmt(r['total_cost_ci95'])}) | "
            f"{_fmt(r['stability_cost'])} | {_fmt(r['comm_cost'])} | {_fmt(r['aoi'])} | {_fmt(r['fairness'])} | "
            f"{_fmt(r['ca_differs'])} |"
        )
    low = [r for r in rows if r["v"] <= 2 * horizon]
    same = all(
        r["total_cost"] == next(x for x in low if x["num_systems"] == r["num_systems"])["total_cost"] for r in low
    )
    diff = max((r["ca_differs"] for r in low), default=math.nan)
    diff_hi = max((r["ca_differs"] for r in rows if r["v"] > 2 * horizon), default=math.nan)
    lines += [
        "",
        f"Verdict: with the queues started at (Q_B, Q_P, Q_C) = (B_max = K = {horizon}, 1, 1), every V <= 2 Q_B(0) = "
        f"{2 * horizon} gives {'identical' if same else 'different'} results, and the control-aware choice differs "
        f"from max-age in at most {_fmt(diff)} of the slots. The reason is in the auxiliary variable of the AoI queue: "
        "gamma_B = clip((V psi_beta - Q_B)/Q_B, 1, B_max) equals its lower bound 1 whenever Q_B >= V psi_beta / 2, "
        "and then Q_B <- Q_B - 1 + beta(k) >= Q_B never decreases: from Q_B(0) = K the queue grows by about (M-1)/2 "
        "per slot whatever V is, the weight's -Q_B beta(k-1) term (thousands) dominates Q_P p_hat (<= 1) and Q_C, and "
        "the argmin is the largest AoI. Under the paper's parameters the formulation reduces to max-age scheduling. "
        f"For V > 2K gamma_B leaves its bound, yet CA still differs from max-age in at most {_fmt(diff_hi)} of the "
        "slots: with every system's Q_B of the same size, ordering by Q_B beta(k-1) is ordering by AoI, and "
        "G_l in [0, 1] and Q_P p_hat <= 1 only break ties. This reading of "
        "eq. 20-22 is line for line the authors' published `Proposed.py`; Girgis et al. (TCOM 2021, Sec. IV) could "
        "not be checked here (only its abstract was reachable).",
        "",
        "![V sweep](fig_v_sweep.png)",
    ]
    return lines


def _prediction_figure(out: Path, runs: int, horizon: int, seed: int, overrides: dict[str, Any]) -> dict[str, str]:
    """RMSE of each predictor's x_hat against the true state by the age of the information, on the
    nonlinear mountain car (paper setting), round robin over M = 30 systems (ages 1..30), in two
    views (``prediction_error.csv``, column ``view``):

    - ``own loop``: each predictor in its own closed loop (the tail policy acting on its
      predictions; ``none`` acts only on receptions), so the error also measures how far that loop
      lets the states wander;
    - ``equal data``: every predictor watches V1's loop (round robin, the tail policy acting on
      receptions only) as a shadow (``simulate(..., shadow_predictors=...)``), learning from its
      receptions and applied actions: the same trajectories for all, so the error measures the
      predictor alone.
    """
    import matplotlib.pyplot as plt

    m = 30
    scenario = scenario_for("paper", m, **overrides)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.9), sharey=True)
    rows = []
    watched = simulate(
        scenario,
        {"scheduler": "round_robin", "predictor": "none", "policy": "tail"},
        runs,
        horizon,
        seed,
        shadow_predictors=PREDICTORS_FIG,
    )
    for view, ax in zip(("own loop", "equal data"), axes, strict=True):
        for pred in PREDICTORS_FIG:
            if view == "own loop":
                res = simulate(
                    scenario, {"scheduler": "round_robin", "predictor": pred, "policy": "tail"}, runs, horizon, seed
                )
                rmse, ci = res.prediction_rmse()
            else:
                rmse, ci = watched.shadow_rmse(pred)
            ages = np.arange(1, rmse.size + 1)
            keep = np.isfinite(rmse)
            ax.errorbar(ages[keep], rmse[keep], yerr=np.nan_to_num(ci[keep]), capsize=2, marker=".", label=pred)
            rows += [
                {"view": view, "predictor": pred, "aoi": int(a), "rmse": float(r), "rmse_ci95": float(c)}
                for a, r, c in zip(ages, rmse, ci, strict=True)
            ]
        ax.set_yscale("log")
        ax.set_xlabel("age of information beta(k-1) (slots)")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("prediction RMSE ||x_hat - x|| (95% CI)")
    axes[0].set_title("own loop: each predictor's controller acts on it", fontsize=9)
    axes[1].set_title("equal data: every predictor watches V1's loop (receptions, actions)", fontsize=9)
    axes[1].legend(fontsize=8)
    fig.suptitle(f"Prediction error by age: {SETTING_TITLE['paper']}, round robin, M = {m}", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "fig_prediction_error.png", dpi=150)
    plt.close(fig)
    with (out / "prediction_error.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["view", "predictor", "aoi", "rmse", "rmse_ci95"])
        w.writeheader()
        w.writerows(rows)
    return {"fig_prediction_error": "fig_prediction_error.png"}


def _setting_spec(
    name: str, methods: list[str], ms: tuple[int, ...], runs: int, horizon: int, seed: int, fields: dict[str, Any]
) -> dict[str, Any]:
    """The sweep of one setting over M; the linearized plant is the paper setting with the plant of eq. (31)."""
    return {
        "base": "authors" if name == "authors" else "paper",
        "methods": methods,
        "runs": runs,
        "horizon": horizon,
        "seed": seed,
        "chunk_runs": runs,
        "scenario": dict(fields),
        "system": {"plant": "linear"} if name == "linearized" else {},
        "axes": {"num_systems": list(ms)},
    }


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)  # atomic: an interrupted run never leaves a half-written summary


def _write_summaries(out: Path, rows: dict[str, dict[tuple[str, int], dict[str, Any]]]) -> None:
    """``summary.csv`` of every setting's cells (``setting`` first) and one per setting."""
    order = (*VARIANTS, *BEYOND)
    every = []
    for name, setting_rows in rows.items():
        keys = sorted(setting_rows, key=lambda k: (k[1], order.index(k[0]) if k[0] in order else 9))
        ordered = [setting_rows[k] for k in keys]
        _write_csv(out / name / "summary.csv", ordered, SUMMARY_COLUMNS)
        every += [{"setting": name, **r} for r in ordered]
    _write_csv(out / "summary.csv", every, ["setting", *SUMMARY_COLUMNS])


def _series(
    rows: dict[tuple[str, int], dict[str, Any]], v: str, metric: str
) -> tuple[list[int], np.ndarray, np.ndarray]:
    ms = [m for m in GRID_M if (v, m) in rows]
    mean = np.array([float(rows[(v, m)][metric]) for m in ms])
    ci = np.array([float(rows[(v, m)][f"{metric}_ci95"]) for m in ms])
    return ms, mean, ci


def _figures(out: Path, rows: dict, logs: dict[str, Path], setting: str) -> dict[str, str]:
    import matplotlib.pyplot as plt

    figs = {}
    if logs:
        figs.update(_fig1(out, logs))
    if not rows:
        return figs
    suffix = "" if setting == "paper" else f"_{setting}"
    for key, metric, title in (
        ("fig2a", "total_cost", "Fig. 2a: objective (11a) per system"),
        ("fig2b", "control_cost", "Fig. 2b: cost related to controlling"),
        ("fig2c", "stability_cost", "Fig. 2c: cost related to stability"),
    ):
        fig, ax = plt.subplots(figsize=(6, 3.8))
        for v, marker in zip(VARIANTS, "osD^v", strict=True):
            ms, mean, ci = _series(rows, v, metric)
            keep = np.isfinite(mean)
            if keep.any():
                ax.errorbar(np.array(ms)[keep], mean[keep], yerr=ci[keep], marker=marker, capsize=3, label=v)
        ax.set_xlabel("number of control systems M")
        ax.set_ylabel(metric.replace("_", " ") + " (mean, 95% CI)")
        ax.set_yscale("log")
        ax.set_xticks(GRID_M)
        ax.set_title(f"{title}\n{SETTING_TITLE[setting]}", fontsize=10)
        ax.legend(ncol=3, fontsize=8)
        ax.grid(alpha=0.3, which="both")
        fig.tight_layout()
        name = f"{key}_{metric}{suffix}.png"
        fig.savefig(out / name, dpi=150)
        plt.close(fig)
        figs[key + suffix] = name
    return figs


def _fig1(out: Path, logs: dict[str, Path]) -> dict[str, str]:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for obj, path in logs.items():
        if path.exists():
            with path.open() as fh:
                rows = list(csv.DictReader(fh))
            r = np.array([float(x["mean_discounted_return"]) for x in rows])
            half = np.array([1.96 * float(x["std_discounted_return"]) / np.sqrt(float(x["episodes"])) for x in rows])
            ep = np.arange(1, len(r) + 1)
            # Returns are negative costs spanning five decades: plot the cost -return on a log axis.
            cost = -r
            (line,) = ax.plot(ep, cost, label=f"{obj} objective")
            lo = np.maximum(cost - half, cost * 0.5)
            ax.fill_between(ep, lo, cost + half, color=line.get_color(), alpha=0.25, linewidth=0)
    ax.set_xlabel("epoch (200 episodes; band: 95% CI of the epoch mean)")
    ax.set_ylabel("mean discounted cost (-return)")
    ax.set_yscale("log")
    ax.set_title("Fig. 1: RL convergence (PPO)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "fig1_rl_convergence.png", dpi=150)
    plt.close(fig)
    return {"fig1": "fig1_rl_convergence.png"}


def _fmt(x: float) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.4g}"


def headline(rows: dict[tuple[str, int], dict[str, Any]]) -> str:
    """One sentence: does the paper's headline (Full lowest; -15% / -22% vs V1) hold in these rows?"""

    def tot(v: str, m: int) -> float:
        r = rows.get((v, m))
        return float(r["total_cost"]) if r is not None else math.nan

    ms = sorted({m for _, m in rows})
    lowest = {m: min(VARIANTS, key=lambda v, m=m: tot(v, m) if math.isfinite(tot(v, m)) else math.inf) for m in ms}
    full_lowest = [m for m in ms if lowest[m] == "Full"]
    red = {m: 1 - tot("Full", m) / tot("V1", m) for m in (6, 21) if m in ms}
    holds = len(full_lowest) == len(ms) and all(x > 0 for x in red.values())
    parts = ", ".join(f"{_pct(x)} at M = {m} (paper {PAPER['reduction_vs_V1'][m]:.0%})" for m, x in red.items())
    where = "every M" if len(full_lowest) == len(ms) else (f"M = {full_lowest}" if full_lowest else "no M")
    best = ", ".join(f"{m}: {v}" for m, v in lowest.items())
    return (
        f"The headline {'holds' if holds else 'does not hold'}: Full's total-cost reduction vs V1 is {parts}; "
        f"Full has the lowest total cost at {where} (lowest by M: {best})."
    )


@dataclass
class ReportData:
    """What the report reads, each section only its part: the summary rows by (method, M) per
    setting, the RL training logs and the policies they trained, the figures, the runs per
    setting, the one-factor ablation's table, the V sweep's rows, the prediction error by age
    (``prediction_error.csv``'s rows), the leaderboard's rows, CoDesign's ablation, the
    learned-by-M rows and the comparison with the authors' scripts."""

    rows_by: dict[str, dict[tuple[str, int], dict[str, Any]]]
    logs: dict[str, Path]
    policies: dict[str, Path]
    figs: dict[str, str]
    runs: dict[str, int]
    horizon: int
    quick: bool
    retrain: bool
    secs: float
    ablation: list[dict[str, Any]]
    v_rows: list[dict[str, Any]] | None = None
    prediction: list[dict[str, str]] | None = None
    board: Board | None = None
    authors_rows: list[dict[str, Any]] | None = None
    robust: Any = None


def _intro_section(quick: bool, horizon: int, retrain: bool, secs: float, runs: dict[str, int]) -> list[str]:
    """The title and the run's parameters."""
    return [
        "# tailwncs reproduction of 'Resource Optimization for Tail-Based Control in WNCS'",
        "",
        f"{'Quick run' if quick else 'Full run'}, {horizon} slots per run, policies "
        f"{'retrained' if retrain else 'shipped with the package'}; {secs:.0f} s. Two settings side by side: "
        "the **paper as written** (its text and the project's design decisions, on the nonlinear mountain car "
        "of Section V) and the **authors' published scripts** (`Scenario.authors`; every difference is listed in "
        "`docs/model.md` and switched one at a time in the ablation below). The linearized plant of eq. (31) is "
        "in the appendix. Runs per cell: "
        + ", ".join(f"{SETTING_TITLE[k]} {v}" for k, v in runs.items())
        + ". All cells: `summary.csv`.",
        "",
    ]


def _headline_section(rows_by: dict[str, dict[tuple[str, int], dict[str, Any]]]) -> list[str]:
    """Does the headline hold, per setting; then every setting's summary table."""
    lines = ["## Does the headline hold?", ""]
    for name in ("paper", "authors"):
        lines.append(f"- **{SETTING_TITLE[name]}.** {headline(rows_by[name])}")
    lines.append("")
    for name in ("paper", "authors", "linearized"):
        lines += _summary_table(name, rows_by[name])
    return lines


def _figures_section(figs: dict[str, str]) -> list[str]:
    return ["## Figures", "", *(f"![{key}]({name})" for key, name in figs.items())]


def _paper_section(rows_by: dict[str, dict[tuple[str, int], dict[str, Any]]], logs: dict[str, Path]) -> list[str]:
    """Each quantity the paper reports against both settings' values, and the RL convergence epochs."""
    lines = ["", "## Against the paper", ""]
    settings = [s for s in ("paper", "authors") if rows_by[s]]
    lines.append("| quantity | paper | " + " | ".join(SETTING_TITLE[s] for s in settings) + " |")
    lines.append("|---|---|" + "---|" * len(settings))

    def val(name: str, v: str, m: int, k: str) -> float:
        r = rows_by[name].get((v, m))
        return float(r[k]) if r is not None else math.nan

    def row(label: str, paper: str, f) -> None:  # noqa: ANN001
        lines.append(f"| {label} | {paper} | " + " | ".join(f(s) for s in settings) + " |")

    for m, paper_red in PAPER["reduction_vs_V1"].items():
        row(
            f"Full's total-cost reduction vs V1 at M = {m}",
            f"{paper_red:.0%}",
            lambda p, m=m: _pct(1 - val(p, "Full", m, "total_cost") / val(p, "V1", m, "total_cost")),
        )
    for m in (6, 21):
        row(
            f"Full's total-cost reduction vs V4 (tail vs classic policy, both CA + GPR) at M = {m}",
            "Full lower (not quantified)",
            lambda p, m=m: _pct(1 - val(p, "Full", m, "total_cost") / val(p, "V4", m, "total_cost")),
        )
    for v, ratio in PAPER["control_ratio_M6"].items():
        row(
            f"Full's control cost / {v}'s at M = 6",
            str(ratio),
            lambda p, v=v: _fmt(val(p, "Full", 6, "control_cost") / val(p, v, 6, "control_cost")),
        )
    row(
        "stability / control cost (Full, M = 21)",
        "about 1e6",
        lambda p: _fmt(val(p, "Full", 21, "stability_cost") / val(p, "Full", 21, "control_cost")),
    )
    row(
        "slots where control-aware chose differently from max-age (Full, M = 21)",
        "n/a",
        lambda p: _fmt(val(p, "Full", 21, "ca_differs")),
    )
    for obj, path in logs.items():
        if path.exists():
            r = _load_returns(path)
            e20, e5 = convergence_epoch(r, 0.2), convergence_epoch(r, 0.05)
            lines.append(
                f"| convergence epoch, {obj} policy (PPO; moving average within 20% / 5% of its final value) | "
                f"about {PAPER['convergence_epochs']} | {e20} / {e5} of {len(r)} |"
            )
    return lines


def _gain_section(policies: dict[str, Path]) -> list[str]:
    return ["", _gain_comparison(policies), ""]


def _ablation_section(ablation: list[dict[str, Any]]) -> list[str]:
    """The one-factor ablation's table and figure, and the factor that decides each ranking."""
    from .ablate import deciding_factors, report_section

    lines = report_section(ablation, "ablation/fig_ablation.png")
    lines += ["## Why: what the ablation measured", ""]
    for base in ("paper", "authors"):
        for m in (6, 21):
            ranked = deciding_factors(ablation, base, m)
            if not ranked:
                continue
            top = ranked[0]
            lines.append(
                f"- From the {SETTING_TITLE[base]} at M = {m}, the factor that moves Full/V1 most when switched "
                f"alone is **{top['factor']}** ({FACTORS[top['factor']].label}): Full/V1 goes from "
                f"{_fmt(_base_ratio(ablation, base, m))} to {_fmt(top['ratio'])}"
                + (" and the ranking reverses." if top["flips_ranking"] else ".")
            )
    return lines


def _authors_section(authors_rows: list[dict[str, Any]]) -> list[str]:
    from .authors_scripts import ratio_lines, report_lines

    return [
        "",
        "## The authors' setting against the authors' scripts",
        "",
        *report_lines(authors_rows),
        "",
        *ratio_lines(authors_rows),
    ]


def _beyond_section(
    rows_by: dict[str, dict[tuple[str, int], dict[str, Any]]], prediction: list[dict[str, str]] | None
) -> list[str]:
    """Full+, V1+K and V1+A against V1 and Full in both settings, and the prediction error by age."""
    lines = ["", "## Beyond the paper: action-aware prediction and age-aware control", ""]
    lines += [
        "Full+ = control-aware + residual GPR (the controller rolls its model forward with the actions it "
        "applied; a GP over the model's per-step residuals corrects the rollout) + tail policy; V1+K = round robin "
        "+ the open-loop model predictor + tail policy; V1+A = round robin + the same predictor + the age-aware "
        "policy `tail_age`, trained on the mountain car with what that controller sees (round robin over M in "
        "[1, 21] through the paper's channel, the Kalman rollout in between, 50-step episodes) and observing "
        "its state's age and covariance (paper setting only: the plant and channel it was trained on). "
        "Total cost (95% CI):",
        "",
        "| setting | M | V1 | Full | Full+ | V1+K | V1+A | Full+ / V1 | V1+A / V1 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    cols = ("V1", "Full", "Full+", "V1+K", "V1+A")
    for name in ("paper", "authors"):
        for m in sorted({mm for (_, mm) in rows_by[name]}):
            r = {v: rows_by[name].get((v, m)) for v in cols}
            if any(r[v] is None for v in ("V1", "Full", "Full+", "V1+K")):
                continue
            t = {v: float(x["total_cost"]) for v, x in r.items() if x is not None}
            c = {v: float(x["total_cost_ci95"]) for v, x in r.items() if x is not None}
            cell = {v: f"{_fmt(t[v])} ({_fmt(c[v])})" if v in t else "-" for v in cols}
            aware = _fmt(t["V1+A"] / t["V1"]) if "V1+A" in t else "-"
            lines.append(
                f"| {SETTING_TITLE[name]} | {m} | "
                + " | ".join(cell[v] for v in cols)
                + f" | {_fmt(t['Full+'] / t['V1'])} | {aware} |"
            )
    lines += [
        "",
        "![prediction error](fig_prediction_error.png)",
        "",
        "The prediction error by age (`prediction_error.csv`) shows why acting on predictions helps or hurts, "
        "in two views (round robin over 30 systems). Left, *own loop*: each predictor runs in its own closed "
        "loop (the tail policy acting on its predictions; `none` acts only on receptions), so the error also "
        "measures how far that loop lets the states wander. Right, *equal data*: every predictor watches V1's "
        "loop as a shadow (it predicts every slot and learns from V1's receptions and applied actions, and "
        "from its own predictions in between, but no controller acts on it), so all see the same trajectories "
        "and the error measures the predictor alone. " + _prediction_sentence(prediction),
        "",
        *_arima_lines(prediction),
    ]
    return lines


def _board_section(
    paper_rows: dict[tuple[str, int], dict[str, Any]],
    board: Board,
) -> list[str]:
    """CoDesign against V1, the scheduler leaderboard and the learned scheduler at every M."""
    from .leaderboard import leaderboard_section, learned_lines, lossy_lines

    lb_rows, lb_ablation, lb_runs, learned_rows, lossy = board
    return [
        "",
        *_codesign_lines(paper_rows),
        "",
        *leaderboard_section(lb_rows, lb_ablation, lb_runs),
        *learned_lines(learned_rows, lb_runs),
        *lossy_lines(*lossy, lb_runs),
    ]


def _appendix_section(lin: dict[tuple[str, int], dict[str, Any]], quick: bool) -> list[str]:
    """The linearized plant's divergences, and the quick run's caveat."""
    lines = ["", "## Appendix: the linearized plant (eq. 31)", ""]
    n_div = sum(int(r.get("diverged_runs", 0)) for r in lin.values())
    n_all = sum(int(r["runs"]) for r in lin.values())
    lines.append(
        f"On the linearized plant {n_div} of {n_all} runs diverged (a state beyond the divergence bound 1e6): its "
        "unstable mode (eigenvalue 1.087) grows without bound once the bounded action |u| <= 10 falls behind, "
        "while the nonlinear plant's destabilizing force alpha sin(b delta) is bounded. Diverged runs are "
        "counted, not averaged."
    )
    if quick:
        lines += ["", "This is a --quick run: confidence intervals are wide; run without --quick for 100 runs."]
    return lines


def report_text(d: ReportData) -> str:
    """The report: its sections in order, each from its own data."""
    lines = _intro_section(d.quick, d.horizon, d.retrain, d.secs, d.runs)
    lines += _headline_section(d.rows_by)
    lines += _figures_section(d.figs)
    lines += _paper_section(d.rows_by, d.logs)
    lines += _gain_section(d.policies)
    lines += _ablation_section(d.ablation)
    lines += _authors_section(d.authors_rows or [])
    if d.v_rows:
        lines += ["", *_v_section(d.v_rows, d.horizon)]
    lines += _beyond_section(d.rows_by, d.prediction)
    if d.board is not None:
        lines += _board_section(d.rows_by["paper"], d.board)
    if d.robust is not None:
        from .robustness import section_lines

        lines += ["", *section_lines(d.robust)]
    lines += _appendix_section(d.rows_by["linearized"], d.quick)
    return "\n".join(lines) + "\n"


def _read_prediction(out: Path) -> list[dict[str, str]] | None:
    path = out / "prediction_error.csv"
    if not path.exists():
        return None
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _report(out: Path, data: ReportData) -> Path:
    """Writes ``out/report.md`` and copies the training logs beside it."""
    path = out / "report.md"
    path.write_text(report_text(data))
    for p in data.logs.values():
        if p.exists() and p.parent != out:
            shutil.copy(p, out / p.name)
    return path


def _codesign_lines(rows: dict) -> list[str]:
    """CoDesign against V1 at every M of the paper setting, and against the paper's margins."""
    lines = [
        "## CoDesign: the design that holds across fleets (issues 19, 30)",
        "",
        "CoDesign = the opportunistic rule (`opportunistic`: the Whittle index times this slot's channel power "
        "gain) + the plant's own map as predictor (`ekf`) + the load-gated policy role (`gated`: the age-blind "
        "`tail` policy on a fleet of load M / C <= 5, the age-aware `tail_age` beyond), fixed once for "
        "every fleet, M and C: the design of least worst ratio to the per-point best over a family of training "
        "fleets and the paper's setting, chosen on seed 1 by the full robustness grid (`tailwncs robustness`; the "
        "robustness section below makes the same choice on this run's draw and says whether it agrees). "
        "Total cost per system (95% CI) in the paper setting:",
        "",
        "![CoDesign](fig_codesign_total_cost.png)",
        "",
        "| M | V1 | V1+A | CoDesign | CoDesign / V1 | CoDesign / V1+A |",
        "|---|---|---|---|---|---|",
    ]
    for m in sorted({mm for (_, mm) in rows}):
        r = {v: rows.get((v, m)) for v in ("V1", "V1+A", "CoDesign")}
        if any(x is None for x in r.values()):
            continue
        t = {v: float(x["total_cost"]) for v, x in r.items()}
        c = {v: float(x["total_cost_ci95"]) for v, x in r.items()}
        lines.append(
            f"| {m} | "
            + " | ".join(f"{_fmt(t[v])} ({_fmt(c[v])})" for v in r)
            + f" | {_fmt(t['CoDesign'] / t['V1'])} | {_fmt(t['CoDesign'] / t['V1+A'])} |"
        )
    red = {m: 1 - rows[("CoDesign", m)]["total_cost"] / rows[("V1", m)]["total_cost"] for m in (6, 21)
           if ("CoDesign", m) in rows and ("V1", m) in rows}  # fmt: skip
    if red:
        lines += [
            "",
            "The paper claims Full cuts V1's total cost by 15% at M = 6 and 22% at M = 21; CoDesign cuts it by "
            + " and ".join(f"{_pct(red[m])} at M = {m}" for m in sorted(red))
            + ". V1+A (round robin, `kalman`, `tail_age`) differs from CoDesign in the scheduler and the "
            f"predictor, and at M <= {GATE_LOAD:g} also in the policy (CoDesign's gated role runs `tail` there); the "
            "leaderboard's one-factor ablation puts back one component at a time.",
        ]
    # The paper setting has C = 1: the gated role runs tail at M <= GATE_LOAD.
    ms = sorted(m for (v, m) in rows if v == "CoDesign" and ("V1+A", m) in rows)

    def ratio_text(sel: list[int]) -> str:
        return ", ".join(f"{_fmt(rows[('CoDesign', m)]['total_cost'] / rows[('V1+A', m)]['total_cost'])} at M = {m}"
                         for m in sel)  # fmt: skip

    light, heavy = [m for m in ms if m <= GATE_LOAD], [m for m in ms if m > GATE_LOAD]
    if light and heavy:
        lines += [
            "",
            f"CoDesign / V1+A is {ratio_text(light)}, where CoDesign runs the age-blind `tail` and V1+A `tail_age`, "
            f"and {ratio_text(heavy)}, where both run `tail_age`.",
        ]
    return lines


def _arima_lines(prediction: list[dict[str, str]] | None) -> list[str]:
    """Why ARIMA predicts as it does on equal data (issue 21)."""
    if prediction is None:
        return []
    at = {(r["view"], r["predictor"], int(r["aoi"])): float(r["rmse"]) for r in prediction}
    ar, none = at.get(("equal data", "arima", 2), math.nan), at.get(("equal data", "none", 2), math.nan)
    ar10, none10 = at.get(("equal data", "arima", 10), math.nan), at.get(("equal data", "none", 10), math.nan)
    return [
        f"On equal data ARIMA's error at AoI 2 is {_fmt(ar)} against {_fmt(none)} for holding the last reception "
        f"(`none`), and {_fmt(ar10)} against {_fmt(none10)} at AoI 10. Three things drive it. First, the "
        "position integrates the velocity (a unit root): ARIMA(1,0,1) without differencing, on a 50-slot window "
        "of a series that does not revert to a mean, fits phi close to 1 and a constant that pulls the forecast "
        "towards the window's mean. Second, the forecasts are recursive: between receptions the series is "
        "extended with the predictor's own forecasts, so an error at AoI 2 is fed back into every later fit. "
        "Third, the window mixes up to M - 1 of its own forecasts per reception. `test_arima_cross_check.py` fits "
        "statsmodels' ARIMA(1,0,1) (exact likelihood) the same way to the same windows and compares its forecasts "
        "with this package's conditional-sum-of-squares fit.",
    ]


def _prediction_sentence(prediction: list[dict[str, str]] | None) -> str:
    if prediction is None:
        return "(not computed)."
    at = {(r.get("view", "own loop"), r["predictor"], int(r["aoi"])): float(r["rmse"]) for r in prediction}
    views = []
    for view in ("own loop", "equal data"):
        parts = []
        for p in PREDICTORS_FIG:
            a1, a10, a30 = (at.get((view, p, a), math.nan) for a in (2, 10, 30))
            parts.append(f"{p} {_fmt(a1)} / {_fmt(a10)} / {_fmt(a30)}")
        views.append(f"{view}: " + "; ".join(parts))
    return "RMSE at AoI 2 / 10 / 30 slots, " + ". ".join(views) + "."


def _base_ratio(table: list[dict[str, Any]], base: str, m: int) -> float:
    return next(r["ratio"] for r in table if r["base"] == base and r["num_systems"] == m and r["factor"] == "(none)")


def _summary_table(name: str, rows: dict) -> list[str]:
    lines = [
        f"## Summary: {SETTING_TITLE[name]} (per-system means over non-diverged runs; 95% CI in parentheses)",
        "",
        "| method | M | total | comm | stability | control | AoI | power | diverged runs |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m in GRID_M:
        for v in (*VARIANTS, *BEYOND):
            r = rows.get((v, m))
            if r is None:
                continue

            def cell(k: str, r: dict = r) -> str:
                return f"{_fmt(float(r[k]))} ({_fmt(float(r[k + '_ci95']))})"

            lines.append(
                f"| {v} | {m} | {cell('total_cost')} | {cell('comm_cost')} | {cell('stability_cost')} | "
                f"{cell('control_cost')} | {cell('aoi')} | {cell('power')} | {r.get('diverged_runs', 0)} |"
            )
    return [*lines, ""]


def _pct(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    if x < -1.0:  # Full costs more than twice V1's: a ratio reads better than a huge negative percentage
        return f"none (Full costs {1 - x:.3g}x V1's)"
    return f"{x:.1%}"


def _gain_comparison(pol: dict[str, Path]) -> str:
    """How close the RL classic (LQR-cost) policy's fitted linear gain is to the DARE gain."""
    from .. import kernels
    from ..policy import load_policy, offline_gain
    from ..scenario import SystemConfig

    A, B, _, Q, Y, _, _ = SystemConfig().matrices()
    k_dare = kernels.lqr_gain(A, B, Q, Y)
    parts = ["## RL classic policy against the DARE gain", ""]
    for obj in ("classic", "tail"):
        try:
            phi = offline_gain(load_policy(pol[obj]), 2)
        except Exception as exc:  # noqa: BLE001 - a missing policy file is reported, not fatal
            parts.append(f"- {obj}: not available ({exc})")
            continue
        rel = float(np.linalg.norm(phi - k_dare) / np.linalg.norm(k_dare))
        parts.append(
            f"- {obj} policy: least-squares linear fit Phi = {np.round(phi, 4).tolist()} on [-3, 3]^2; DARE gain "
            f"K = {np.round(k_dare, 4).tolist()}; relative difference ||Phi - K|| / ||K|| = {rel:.1%}."
        )
    try:
        from ..policy import actions

        g = np.linspace(-3, 3, 41)
        grid = np.array([[a, b] for a in g for b in g])
        ut, uc = actions(load_policy(pol["tail"]), grid), actions(load_policy(pol["classic"]), grid)
        inside = np.all(np.abs(grid) <= 0.1, axis=1)
        parts.append(
            f"- tail vs classic actions on [-3, 3]^2: max |u_tail - u_classic| = {np.abs(ut - uc).max():.3g} "
            f"(mean |u| {np.abs(uc).mean():.3g}); inside the tail band |x| <= 0.1: mean |u_tail| = "
            f"{np.abs(ut[inside]).mean():.3g}, mean |u_classic| = {np.abs(uc[inside]).mean():.3g}. With eta = 0.1 "
            "and initial states uniform in [-3, 3]^2 the tail indicator is 1 on almost every visited state, so the "
            "two policies nearly coincide outside the band; inside it the tail policy has learned to (almost) "
            "not act, as the tail cost intends."
        )
    except Exception as exc:  # noqa: BLE001
        parts.append(f"- tail vs classic comparison not available ({exc})")
    return "\n".join(parts)
