"""Choose the GPR hyperparameters (h, l, s, sigma_kappa^2) by maximizing the log marginal
likelihood (Rust kernel and its analytic gradient) on pilot trajectories (docs/model.md "GPR", decision 5).

Pilot: the paper's scenario on the linearized plant of eq. (31) (M = 6; the shipped defaults
were fitted on it) under round robin with the Kalman predictor and the shipped
tail policy; the data are windows of ``window`` consecutive receptions of each system, exactly
what the GPR predictor sees. The objective is the summed LML over windows and state dimensions,
maximized by Adam in log-parameter space.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import tomli_w

from .. import kernels
from ..policy import shipped_policy_path
from ..scenario import Scenario
from ..sim import Method, simulate


def pilot_windows(
    runs: int = 4, horizon: int = 400, window: int = 10, seed: int = 0
) -> list[tuple[np.ndarray, np.ndarray]]:
    policy = "tail" if shipped_policy_path("tail").exists() else "lqr"
    scenario = Scenario.paper(6, plant="linear")
    res = simulate(scenario, Method("round_robin", "kalman", policy), runs, horizon, seed, trajectories=True)
    out = []
    for tr in res.trajectories.values():
        sched, ok, xu = tr["scheduled"], tr["success"], tr["x_used"]
        for m in range(xu.shape[1]):
            t = np.flatnonzero((sched == m) & ok)
            for start in range(0, len(t) - window, window):
                ts = t[start : start + window]
                out.append((ts.astype(float), xu[ts, m, :]))
    return out


def fit_gpr_defaults(out: str | Path | None = None, seed: int = 0, iters: int = 150) -> dict[str, float]:
    data = pilot_windows(seed=seed)
    theta = np.log(np.array([1.0, 1.0, 50.0, 0.01]))
    m1 = np.zeros(4)
    m2 = np.zeros(4)
    lr = 0.05
    best = (-np.inf, theta.copy())
    for it in range(1, iters + 1):
        h, l, s, noise = np.exp(theta)
        total, grad = 0.0, np.zeros(4)
        for t, y in data:
            for d in range(y.shape[1]):
                v, g = kernels.gpr_log_marginal_likelihood_grad(t, y[:, d], h, l, s, noise)
                total += v
                grad += g
        grad *= np.exp(theta)  # chain rule into log space
        if total > best[0]:
            best = (total, theta.copy())
        m1 = 0.9 * m1 + 0.1 * grad
        m2 = 0.999 * m2 + 0.001 * grad**2
        theta = theta + lr * (m1 / (1 - 0.9**it)) / (np.sqrt(m2 / (1 - 0.999**it)) + 1e-8)
    h, l, s, noise = (float(v) for v in np.exp(best[1]))
    record = {
        "h": h,
        "l": l,
        "s": s,
        "noise": noise,
        "log_marginal_likelihood": float(best[0]),
        "windows": len(data),
        "command": f"tailwncs fit-gpr --seed {seed}",
    }
    text = tomli_w.dumps(record)
    if out:
        Path(out).write_text(text)
    print(text)
    return record
