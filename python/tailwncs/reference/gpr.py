"""Gaussian-process prediction, numpy reference of ``crates/tailcore/src/gpr.rs`` (DESIGN.md "GPR").

Periodic kernel (eq. 16), posterior mean and latent variance (eq. 17-18, 23-24), and the log
marginal likelihood with its analytic gradient, used to choose the hyperparameters.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._convert import scalar
from ..errors import NotPositiveDefiniteError
from .channel import array_nd, check_finite, check_nonnegative, check_positive, f64, invalid, is_positive_definite

Array = NDArray[np.float64]

__all__ = [
    "gpr_log_marginal_likelihood",
    "gpr_log_marginal_likelihood_grad",
    "gpr_predict",
    "periodic_kernel",
]


def _check_hyper(h: float, l: float, s: float, noise: float) -> None:  # noqa: E741
    check_positive("h", h)
    check_positive("l", l)
    check_positive("s", s)
    check_nonnegative("noise", noise)


def _kernel(t1: Array, t2: Array, h: float, l: float, s: float) -> Array:  # noqa: E741
    """``R[i, j] = h^2 exp(-2/l^2 sin^2(pi (t1_i - t2_j) / s))``, eq. (16).

    The sine of the difference is expanded as ``sin a cos b - cos a sin b`` (a = pi t1_i / s,
    b = pi t2_j / s), the form gpr.rs's prediction factor evaluates, so both sides round alike.
    """
    a = math.pi * t1 / s
    b = math.pi * t2 / s
    sn = np.sin(a)[:, None] * np.cos(b)[None, :] - np.cos(a)[:, None] * np.sin(b)[None, :]
    inv_l2 = 2.0 / (l * l)
    return h * h * np.exp(-inv_l2 * sn * sn)


def _kernel_direct(t1: Array, t2: Array, h: float, l: float, s: float) -> Array:  # noqa: E741
    """Eq. (16) with the sine of the difference evaluated directly (gpr.rs ``periodic_kernel`` and
    the log marginal likelihood use this form)."""
    u = math.pi * (t1[:, None] - t2[None, :]) / s
    return h * h * np.exp(-2.0 * np.sin(u) ** 2 / (l * l))


def _noisy_kernel_matrix(
    t: Array,
    h: float,
    l: float,
    s: float,
    noise: float,
    at: str = "",
    kernel=None,  # noqa: E741, ANN001
) -> Array:
    """``K = R(t, t) + noise I``, checked to be positive definite."""
    K = (kernel or _kernel)(t, t, h, l, s) + noise * np.eye(t.size)
    if not is_positive_definite(K):
        raise NotPositiveDefiniteError(f"`K(t_obs, t_obs) + noise I{at}` is not positive definite")
    return K


def periodic_kernel(t1: ArrayLike, t2: ArrayLike, h: float, l: float, s: float) -> Array:  # noqa: E741
    """Periodic kernel matrix, eq. (16): ``R[i, j] = h^2 exp(-2/l^2 sin^2(pi (t1_i - t2_j)/s))``."""
    a = np.atleast_1d(f64(t1, "t1"))
    b = np.atleast_1d(f64(t2, "t2"))
    if a.ndim != 1:
        raise invalid("t1", "a 1-dimensional array", f"shape {a.shape}")
    if b.ndim != 1:
        raise invalid("t2", "a 1-dimensional array", f"shape {b.shape}")
    hv, lv, sv = scalar(h, "h"), scalar(l, "l"), scalar(s, "s")
    _check_hyper(hv, lv, sv, 0.0)
    check_finite("t1", a)
    check_finite("t2", b)
    return _kernel_direct(a, b, hv, lv, sv)


def _predict_one(
    t: Array,
    Y: Array,
    tq: float,
    h: float,
    l: float,  # noqa: E741
    s: float,
    noise: float,
    at: str = "",
) -> tuple[Array, float]:
    """Posterior of one window: ``mean = r^T K^-1 Y`` (eq. 24) and ``var = R(k,k) - r^T K^-1 r`` (eq. 23)."""
    K = _noisy_kernel_matrix(t, h, l, s, noise, at)
    r = _kernel(np.array([tq]), t, h, l, s)[0]
    mean = r @ np.linalg.solve(K, Y)
    # R(k, k) = h^2. Clamped at zero: round-off can make it slightly negative at an observation time.
    var = max(h * h - float(r @ np.linalg.solve(K, r)), 0.0)
    return mean, var


def gpr_predict(
    t_obs: ArrayLike,
    y_obs: ArrayLike,
    t_query: ArrayLike,
    h: float,
    l: float,  # noqa: E741
    s: float,
    noise: float,
) -> tuple[Array, float | Array]:
    """GP posterior at ``t_query``, eq. (17)-(18): ``(mean[D], var)``, var the latent variance
    ``R(k,k) - r^T (R + noise I)^-1 r`` (shared by the D dimensions: the kernel depends on times only).

    ``t_obs`` (n,), ``y_obs`` (n, D) or (n,); batched: ``t_obs`` (B, n), ``y_obs`` (B, n, D),
    ``t_query`` a scalar or (B,), returning mean (B, D) and var (B,). Each window is solved on its own.
    """
    t = f64(t_obs, "t_obs")
    y = f64(y_obs, "y_obs")
    hyp = (scalar(h, "h"), scalar(l, "l"), scalar(s, "s"), scalar(noise, "noise"))
    if t.ndim == 1:
        if y.ndim == 1:
            y = y[:, None]
        if y.ndim != 2:
            raise invalid("y_obs", "a 2-dimensional array", f"shape {y.shape}")
        if y.shape[0] != t.size:
            raise invalid("y_obs", f"{t.size} rows, one per entry of t_obs", f"shape {y.shape}")
        tq = scalar(t_query, "t_query")
        _check_hyper(*hyp)
        if y.shape[1] == 0:
            raise invalid("y_obs", "shape (n, D) with D >= 1", f"shape {y.shape}")
        if t.size == 0:
            raise invalid("t_obs", "at least one observation", 0)
        check_finite("t_obs", t)
        check_finite("y_obs", y)
        check_finite("t_query", tq)
        return _predict_one(t, y, tq, *hyp)
    if t.ndim != 2:
        raise invalid("t_obs", "shape (n,) or (B, n)", f"shape {t.shape}")
    b, n = t.shape
    if y.ndim != 3:
        raise invalid("y_obs", "a 3-dimensional array", f"shape {y.shape}")
    if y.shape[:2] != (b, n):
        raise invalid("y_obs", f"shape ({b}, {n}, D)", f"shape {y.shape}")
    tq = f64(t_query, "t_query")
    if tq.ndim == 0:
        tq = np.full(b, float(tq))
    if tq.shape != (b,):
        raise invalid("t_query", f"a scalar (shared) or shape ({b},)", f"shape {tq.shape}")
    _check_hyper(*hyp)
    if n == 0:
        raise invalid("t_obs", "at least one observation", 0)
    if y.shape[2] == 0:
        raise invalid("y_obs", "shape (B, n, D) with D >= 1", f"shape {y.shape}")
    check_finite("t_obs", t)
    check_finite("y_obs", y)
    check_finite("t_query", tq)
    means = np.empty((b, y.shape[2]))
    var = np.empty(b)
    for i in range(b):
        means[i], var[i] = _predict_one(t[i], y[i], float(tq[i]), *hyp, at=f"[{i}]")
    return means, var


def gpr_log_marginal_likelihood_grad(
    t_obs: ArrayLike,
    y: ArrayLike,
    h: float,
    l: float,  # noqa: E741
    s: float,
    noise: float,
) -> tuple[float, Array]:
    """Log marginal likelihood of one dimension's observations ``y`` (n,) and its gradient.

    ``log p(y) = -1/2 y^T K^-1 y - 1/2 log|K| - n/2 log(2 pi)`` with ``K = R(t, t) + noise I``, and
    ``d log p / d theta = 1/2 tr((alpha alpha^T - K^-1) dK/dtheta)``, ``alpha = K^-1 y``, for
    theta = (h, l, s, noise):
    ``dK/dh = 2 R / h``, ``dK/dl = R 4 sin^2(u) / l^3``,
    ``dK/ds = R (2/l^2) sin(2u) pi tau / s^2`` (``tau = t_i - t_j``, ``u = pi tau / s``), ``dK/dnoise = I``.
    """
    t = array_nd(t_obs, "t_obs", 1)
    yv = array_nd(y, "y", 1)
    hv, lv, sv, nv = scalar(h, "h"), scalar(l, "l"), scalar(s, "s"), scalar(noise, "noise")
    _check_hyper(hv, lv, sv, nv)
    if t.size == 0:
        raise invalid("t_obs", "at least one observation", 0)
    if yv.size != t.size:
        raise invalid("y", f"{t.size} values, one per entry of t_obs", f"{yv.size} values")
    check_finite("t_obs", t)
    check_finite("y", yv)
    n = t.size
    K = _noisy_kernel_matrix(t, hv, lv, sv, nv, kernel=_kernel_direct)
    alpha = np.linalg.solve(K, yv)
    _, logdet = np.linalg.slogdet(K)
    lml = -0.5 * float(yv @ alpha) - 0.5 * logdet - 0.5 * n * math.log(2.0 * math.pi)

    R = _kernel_direct(t, t, hv, lv, sv)
    tau = t[:, None] - t[None, :]
    u = math.pi * tau / sv
    dK = [
        2.0 * R / hv,
        R * 4.0 * np.sin(u) ** 2 / lv**3,
        R * (2.0 / lv**2) * np.sin(2.0 * u) * math.pi * tau / sv**2,
        np.eye(n),
    ]
    W = np.outer(alpha, alpha) - np.linalg.inv(K)
    grad = np.array([0.5 * np.sum(W * dk) for dk in dK])
    return float(lml), grad


def gpr_log_marginal_likelihood(
    t_obs: ArrayLike,
    y: ArrayLike,
    h: float,
    l: float,  # noqa: E741
    s: float,
    noise: float,
) -> float:
    """Log marginal likelihood of one dimension's observations ``y`` (n,) under the periodic kernel."""
    return gpr_log_marginal_likelihood_grad(t_obs, y, h, l, s, noise)[0]
