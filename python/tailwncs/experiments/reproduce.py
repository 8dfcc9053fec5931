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
from pathlib import Path
from typing import Any

import numpy as np

from ..policy import shipped_policy_path
from ..progress import progress_bar
from ..scenario import Scenario
from ..sim import METHODS, Method, simulate
from .store import ResultStore

GRID_M = (3, 6, 9, 12, 15, 18, 21)
VARIANTS = ("V1", "V2", "V3", "V4", "Full")
# The DESIGN.md default (the linearized plant, eq. 31) and the nonlinear mountain car it comes from.
PLANTS = ("linear", "mountain_car")
PLANT_TITLE = {"linear": "linearized mountain car (eq. 31)", "mountain_car": "nonlinear mountain car"}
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


def _policies(out: Path, retrain: bool, quick: bool, seed: int) -> dict[str, Path]:
    """CSV logs of both objectives (retrained into ``out/policies`` if asked)."""
    logs = {}
    if retrain:
        from ..rl.train import train

        epochs = 20 if quick else 100
        for obj in ("tail", "classic"):
            cmd = f"tailwncs train --objective {obj} --algo ppo --policy mlp --epochs {epochs} --seed {seed}"
            r = train(objective=obj, epochs=epochs, seed=seed, out=out / "policies", command=cmd)
            logs[obj] = r.log_path
    else:
        for obj in ("tail", "classic"):
            logs[obj] = shipped_policy_path(obj).with_name(f"{obj}_returns.csv")
    return logs


def reproduce(out: Path, quick: bool = False, retrain: bool = False, seed: int = 0, runs: int | None = None) -> Path:
    """Run the experiments and write figures, ``summary.csv`` and ``report.md`` into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    t0 = time.time()
    out.mkdir(parents=True, exist_ok=True)
    runs = runs or (10 if quick else 100)
    horizon = 1000
    logs = _policies(out, retrain, quick, seed)
    pol = {obj: (out / "policies" / f"{obj}.json") if retrain else shipped_policy_path(obj) for obj in logs}
    stores = {plant: ResultStore(out if plant == "linear" else out / plant) for plant in PLANTS}
    cells = [(plant, v, m) for plant in PLANTS for m in GRID_M for v in VARIANTS]
    with progress_bar(f"reproduce: {len(cells)} cells x {runs} runs x {horizon} slots", total=len(cells)) as bar:
        for plant, v, m in cells:
            store = stores[plant]
            if not store.has(v, m, runs):
                meth = METHODS[v]
                method = Method(meth.scheduler, meth.predictor, str(pol[meth.policy]), name=v)
                scenario = Scenario.paper(num_systems=m, system={"plant": plant})
                store.add(simulate(scenario, method, runs=runs, horizon=horizon, seed=seed))
            bar(1)
    figs = {}
    for plant, store in stores.items():
        figs.update(_figures(out, store.rows, logs if plant == "linear" else {}, plant))
    rows = {p: st.rows for p, st in stores.items()}
    report = _report(out, rows, logs, figs, runs, horizon, quick, retrain, time.time() - t0, pol)
    return report


def _series(
    rows: dict[tuple[str, int], dict[str, Any]], v: str, metric: str
) -> tuple[list[int], np.ndarray, np.ndarray]:
    ms = [m for m in GRID_M if (v, m) in rows]
    mean = np.array([float(rows[(v, m)][metric]) for m in ms])
    ci = np.array([float(rows[(v, m)][f"{metric}_ci95"]) for m in ms])
    return ms, mean, ci


def _figures(out: Path, rows: dict, logs: dict[str, Path], plant: str) -> dict[str, str]:
    import matplotlib.pyplot as plt

    figs = {}
    if logs:
        figs.update(_fig1(out, logs))
    suffix = "" if plant == "linear" else f"_{plant}"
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
        ax.set_title(f"{title}\n{PLANT_TITLE[plant]}", fontsize=10)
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


def _report(
    out: Path,
    rows_by_plant: dict,
    logs: dict,
    figs: dict,
    runs: int,
    horizon: int,
    quick: bool,
    retrain: bool,
    secs: float,
    pol: dict[str, Path],
) -> Path:
    lines = ["# tailwncs reproduction of 'Resource Optimization for Tail-Based Control in WNCS'", ""]
    lines += [
        f"{'Quick run' if quick else 'Full run'}: {runs} runs x {horizon} slots per cell, M in {list(GRID_M)}, "
        f"policies {'retrained' if retrain else 'shipped with the package'}; {secs:.0f} s. Every cell is run on the "
        "DESIGN.md default plant (the linearized mountain car of eq. 31) and on the nonlinear mountain car it "
        "comes from (`summary.csv` and `mountain_car/summary.csv`).",
        "",
    ]
    for plant, rows in rows_by_plant.items():
        lines += [
            f"## Summary: {PLANT_TITLE[plant]} (per-system means over non-diverged runs; 95% CI in parentheses)",
            "",
            "| method | M | total | comm | stability | control | AoI | power | diverged runs |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for m in GRID_M:
            for v in VARIANTS:
                r = rows.get((v, m))
                if r is None:
                    continue

                def cell(k: str, r: dict = r) -> str:
                    return f"{_fmt(float(r[k]))} ({_fmt(float(r[k + '_ci95']))})"

                lines.append(
                    f"| {v} | {m} | {cell('total_cost')} | {cell('comm_cost')} | {cell('stability_cost')} | "
                    f"{cell('control_cost')} | {cell('aoi')} | {cell('power')} | {r.get('diverged_runs', 0)} |"
                )
        lines.append("")
    lines += ["## Figures", ""]
    for key, name in figs.items():
        lines.append(f"![{key}]({name})")
    lines += ["", "## Against the paper", ""]
    lines += [f"| quantity | paper | {PLANT_TITLE[p]} |" for p in [PLANTS[0]]]
    lines[-1] = "| quantity | paper | " + " | ".join(PLANT_TITLE[p] for p in rows_by_plant) + " |"
    lines.append("|---|---|" + "---|" * len(rows_by_plant))

    def val(plant: str, v: str, m: int, k: str) -> float:
        r = rows_by_plant[plant].get((v, m))
        return float(r[k]) if r is not None else math.nan

    def row(label: str, paper: str, f) -> None:  # noqa: ANN001
        lines.append(f"| {label} | {paper} | " + " | ".join(f(p) for p in rows_by_plant) + " |")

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

    def best(p: str) -> str:
        out = []
        for m in GRID_M:
            vals = {v: val(p, v, m, "total_cost") for v in VARIANTS}
            vals = {v: x for v, x in vals.items() if math.isfinite(x)}
            out.append(f"{m}: {min(vals, key=vals.get) if vals else 'all diverged'}")
        return ", ".join(out)

    row("lowest total cost, by M", "Full at every M", best)
    for obj, path in logs.items():
        if path.exists():
            r = _load_returns(path)
            e20, e5 = convergence_epoch(r, 0.2), convergence_epoch(r, 0.05)
            lines.append(
                f"| convergence epoch, {obj} policy (moving average within 20% / 5% of its final value) | "
                f"about {PAPER['convergence_epochs']} | {e20} / {e5} of {len(r)} (both plants) |"
            )
    lines += ["", _gain_comparison(pol), "", "## Where and why this implementation differs", ""]
    diverged = {p: sum(int(r.get("diverged_runs", 0)) for r in rows.values()) for p, rows in rows_by_plant.items()}
    total = {p: sum(int(r["runs"]) for r in rows.values()) for p, rows in rows_by_plant.items()}
    lines += [
        f"- Divergence. On the linearized plant {diverged.get('linear', 0)} of {total.get('linear', 0)} runs diverged "
        f"(a state beyond the divergence bound, 1e6); on the nonlinear mountain car "
        f"{diverged.get('mountain_car', 0)} of {total.get('mountain_car', 0)}. "
        "The linear plant's unstable mode (eigenvalue 1 + sqrt(alpha b) = 1.087) "
        "grows without bound once the bounded action |u| <= 10 can no longer catch up, which happens whenever the "
        "controller acts on stale or badly predicted states for a few slots; the nonlinear plant's destabilizing "
        "force alpha sin(b delta) is bounded, so its states wander far (stability costs of 1e5-1e9) but stay "
        "finite. The paper's stability costs, about 1e6 times its control costs, are of the nonlinear plant's "
        "magnitude; diverged runs are excluded from the means and counted in the tables.",
        "- Predictors. GPR with a periodic kernel and ARIMA extrapolate the received samples without the plant "
        "model or the applied actions; acting on those predictions with a feedback policy overshoots on this fast "
        "unstable plant. Variant V1 applies no action without a fresh state and is the most robust here. The "
        "Kalman predictor (model-based, not in the paper) avoids this: see `tailwncs simulate --predictor kalman`.",
        "- The paper leaves the plant noise, the virtual-queue details, the GPR hyperparameters and the RL "
        "algorithm partly open; DESIGN.md settles them (PPO from stable-baselines3 instead of MushroomRL, "
        "(B Phi) in Gamma's second trace, the discrete Lyapunov equation, GPR hyperparameters by maximum "
        "marginal likelihood). Absolute cost levels depend on those choices.",
        "- The control-aware scheduler with V = 1000 and Q_B started at K weighs AoI heavily; with these settings "
        "it schedules in close to max-age order, so its gains over round robin come from channel awareness and "
        "from the predictor it is paired with.",
    ]
    if quick:
        lines.append("- This is a --quick run: confidence intervals are wide; run without --quick for 100 runs.")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    for p in logs.values():
        if p.exists() and p.parent != out:
            shutil.copy(p, out / p.name)
    return path


def _pct(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    if x < -1.0:  # Full costs more than twice V1's: a ratio reads better than a huge negative percentage
        return f"{x:.1%} (Full costs {1 - x:.3g}x V1's)"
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
