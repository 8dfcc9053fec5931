"""This package's ARIMA against statsmodels' on the same windows (issue 21).

On equal data (every predictor watching V1's loop, ``simulate(..., shadow_predictors=...)``) the
ARIMA predictor is worse than holding the last reception. To tell the model from the fitter, the
core's shadow ARIMA is replayed here in Python on V1's recorded trajectory (receptions on the
slots the trajectory records as received, the predictor's own forecasts in between, the last
``arima_window`` entries, warm starts), through ``tailwncs.kernels`` (the core's
conditional-sum-of-squares fit): the replay reproduces the core's errors to round-off, so its
windows are the core's. On each of those windows statsmodels' ARIMA(1,0,1) (exact Gaussian
likelihood by its state-space Kalman filter, a constant, the default start) forecasts one step.

CSS and exact likelihood are different estimators, equal only asymptotically; on 50 points their
estimates differ by O(n^-1/2), so their forecasts are compared statistically: their RMSE against
the true states must agree to within a factor of 2 (measured: 1.12 for statsmodels against 1.23,
holding the last reception 0.64), i.e. neither
fitter predicts these windows much better. That the statsmodels fit is also worse than holding
the last reception shows the cause is ARIMA(1,0,1) on these windows (a mountain car's position
integrates its velocity, and between receptions the window fills with the predictor's own
forecasts), not this package's fitter.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import tailwncs
from tailwncs import Scenario
from tailwncs.errors import TailwncsError
from tailwncs.kernels import arima_fit, arima_forecast
from tailwncs.sim import build_config

M, K, SEED = 2, 60, 5


def test_statsmodels_on_the_same_windows() -> None:
    sm = pytest.importorskip("statsmodels.tsa.arima.model")
    sc = Scenario.paper(M, system={"plant": "mountain_car"})
    method = {"scheduler": "round_robin", "predictor": "none", "policy": "tail_mc"}
    res = tailwncs.simulate(
        sc, method, runs=1, horizon=K, seed=SEED, trajectories=True, shadow_predictors=("arima", "none")
    )
    tr = res.trajectories[0]
    x0 = np.stack([s["x0"] for s in build_config(sc, method, 1, K, SEED)["systems"]])
    order, window = tuple(sc.arima_order), sc.arima_window
    ours, theirs, n = np.zeros(30), np.zeros(30), np.zeros(30, dtype=np.int64)
    for m in range(M):
        series: list[list[float]] = [[], []]
        params: list[np.ndarray | None] = [None, None]
        last_rx = np.array(x0[m], dtype=float)
        for k in range(K):
            b = int(min(max(1.0 if k == 0 else tr["aoi"][k - 1, m], 1.0), 30.0)) - 1
            if len(series[0]) >= sum(order) + 2:
                xh, xs = np.zeros(2), np.zeros(2)
                for d in range(2):
                    y = np.array(series[d][-window:])
                    try:
                        p = arima_fit(y, order, params[d])
                        f = arima_forecast(y, order, p)
                    except TailwncsError:
                        p, f = None, np.nan
                    # The core's fallback: hold the last value and start the next fit afresh.
                    params[d], xh[d] = (p, f) if np.isfinite(f) else (None, y[-1])
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        xs[d] = sm.ARIMA(y, order=order).fit().forecast()[0]
                n[b] += 1
                theirs[b] += float(np.sum((xs - tr["x"][k, m]) ** 2))
            else:
                xh = np.array([s[-1] for s in series]) if series[0] else last_rx.copy()
                n[b] += 1
                theirs[b] += float(np.sum((xh - tr["x"][k, m]) ** 2))
            ours[b] += float(np.sum((xh - tr["x"][k, m]) ** 2))
            fresh = bool(tr["scheduled"][k] == m and tr["success"][k])
            used = tr["x_used"][k, m] if fresh else xh
            for d in range(2):
                series[d].append(float(used[d]))
    # The replay is the core's shadow ARIMA (same windows, same fits).
    np.testing.assert_allclose(ours, res.shadow_err_sq[0, 0], rtol=1e-12, atol=0)
    np.testing.assert_array_equal(n, res.shadow_err_n[0, 0])
    rmse_ours, rmse_sm = np.sqrt(ours.sum() / n.sum()), np.sqrt(theirs.sum() / n.sum())
    assert 0.5 <= rmse_sm / rmse_ours <= 2.0, (rmse_ours, rmse_sm)
    hold = np.sqrt(res.shadow_err_sq[0, 1].sum() / res.shadow_err_n[0, 1].sum())
    assert rmse_sm > hold and rmse_ours > hold, (rmse_ours, rmse_sm, hold)
