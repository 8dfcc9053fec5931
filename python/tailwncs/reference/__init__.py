"""Pure-numpy reference of every kernel in :mod:`tailwncs.kernels`: same names, signatures, return
types and batching, written for clarity, one item at a time (a batch is a Python loop).

It is the readable statement of the maths, and the Rust core is tested against it. Where the
Rust core uses a faster or more stable algorithm the reference uses a different, textbook one on
purpose (MMSE in the literal form of eq. 4-5, DARE by value iteration and Newton, Lyapunov by
Kronecker vectorization, gain fit by ``lstsq``); the ARIMA fit is the exception and follows the
Rust algorithm step by step, since an iterative fit is reproducible only that way.

``simulate`` (the reference of the whole-horizon simulator, in ``reference/sim.py``) is imported
lazily on first use. ``tailwncs.reference.policy`` holds the reference evaluation of the policies,
``tailwncs.reference.information`` the training environments' information stage.
"""

from __future__ import annotations

from typing import Any

from .arima import arima_fit, arima_forecast
from .channel import channel_from_normals, db_to_linear, dbm_to_mw, mmse, mw_to_dbm, snr, transmit_power
from .gpr import gpr_fit_ml, gpr_log_marginal_likelihood, gpr_log_marginal_likelihood_grad, gpr_predict, periodic_kernel
from .lyapunov import dare, dlyap, fit_gain, g_l, lqr_gain, upsilon_gamma
from .policy import offline_gain as offline_gain  # re-exported, not a kernel (see below)
from .policy import policy_action as policy_action
from .scheduler import control_aware_step, round_robin, voi_value

__all__ = [
    "arima_fit",
    "arima_forecast",
    "channel_from_normals",
    "control_aware_step",
    "dare",
    "db_to_linear",
    "dbm_to_mw",
    "dlyap",
    "fit_gain",
    "g_l",
    "gpr_fit_ml",
    "gpr_log_marginal_likelihood",
    "gpr_log_marginal_likelihood_grad",
    "gpr_predict",
    "lqr_gain",
    "mmse",
    "mw_to_dbm",
    "periodic_kernel",
    "round_robin",
    "snr",
    "transmit_power",
    "upsilon_gamma",
    "voi_value",
]


def __getattr__(name: str) -> Any:
    """Lazy import of ``simulate`` from ``reference/sim.py``."""
    if name == "simulate":
        from .sim import simulate

        return simulate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
