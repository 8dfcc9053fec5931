"""Gaussian-process prediction, numpy reference of ``crates/tailcore/src/gpr.rs`` (docs/model.md "GPR").

Periodic kernel (eq. 16) and the RBF kernel of the authors' scripts, posterior mean and latent
variance (eq. 17-18, 23-24), the log marginal likelihood with its analytic gradient, used to choose
the hyperparameters, and the bounded maximum-likelihood refit (``gpr_fit_ml``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._convert import pair, scalar
from ..errors import NotPositiveDefiniteError
from ._linalg import mm, solve
from .channel import array_nd, check_finite, check_nonnegative, check_positive, f64, invalid, is_positive_definite

Array = NDArray[np.float64]

__all__ = [
    "gpr_fit_ml",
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
    mean = mm(r, solve(K, Y))
    # R(k, k) = h^2. Clamped at zero: round-off can make it slightly negative at an observation time.
    var = max(h * h - float(mm(r, solve(K, r))), 0.0)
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


# ----------------------------------------------------------------------------------------------
# Kernels by name and the bounded maximum-likelihood refit (the authors' per-slot GPR).
# ----------------------------------------------------------------------------------------------

KERNELS = ("periodic", "rbf")


def kernel_matrix(kernel: str, t1: Array, t2: Array, h: float, l: float, s: float) -> Array:  # noqa: E741
    """``periodic``: eq. (16) (in the expanded form of ``_kernel``); ``rbf``:
    ``h^2 exp(-(t1_i - t2_j)^2 / (2 l^2))``, scikit-learn's ``ConstantKernel(h^2) * RBF(l)``."""
    if kernel == "periodic":
        return _kernel(t1, t2, h, l, s)
    if kernel == "rbf":
        tau = t1[:, None] - t2[None, :]
        return h * h * np.exp(-0.5 * tau * tau / (l * l))
    from ..errors import UnknownComponentError

    raise UnknownComponentError(f"invalid `gpr_kernel`: expected one of 'periodic', 'rbf', got {kernel!r}")


def posterior(
    kernel: str,
    t: Array,
    Y: Array,
    tq: float,
    h: float,
    l: float,  # noqa: E741
    s: float,
    noise: float,
) -> tuple[Array, float] | None:
    """Posterior mean (D,) and latent variance at ``tq`` under ``kernel``; ``None`` if
    ``K + noise I`` is not positive definite (the simulator then falls back to the last reception)."""
    K = kernel_matrix(kernel, t, t, h, l, s) + noise * np.eye(t.size)
    if not is_positive_definite(K):
        return None
    r = kernel_matrix(kernel, np.array([tq]), t, h, l, s)[0]
    mean = mm(r, solve(K, Y))
    var = max(h * h - float(mm(r, solve(K, r))), 0.0)
    return mean, var


#: Projected BFGS of the refit: iteration cap, projected-gradient and relative-decrease tolerances
#: (scipy L-BFGS-B's pgtol and factr defaults), as in gpr.rs.
REFIT_MAX_ITER = 100
REFIT_PGTOL = 1e-5
REFIT_FTOL = 1e7 * np.finfo(float).eps
REFIT_MAX_N = 32


def neg_lml_log(
    kernel: str,
    t: Array,
    y: Array,
    h: float,
    l: float,  # noqa: E741
    s: float,
    noise: float,
) -> tuple[float, Array] | None:
    """``-log p(y)`` and its gradient with respect to theta = (log h^2, log l); ``None`` if K is not
    positive definite. ``dK/dlog h^2 = c R``, ``dK/dlog l = c R * tau^2 / l^2`` (RBF) or
    ``c R * 4 sin^2(pi tau / s) / l^2`` (periodic), with c = h^2 and R the unit-amplitude kernel."""
    n = t.size
    c = h * h
    tau = t[:, None] - t[None, :]
    if kernel == "rbf":
        R = np.exp(-0.5 * tau * tau / (l * l))
        dl = tau * tau / (l * l)
    else:
        sn = np.sin(math.pi * tau / s)
        R = np.exp(-2.0 * sn * sn / (l * l))
        dl = 4.0 * sn * sn / (l * l)
    K = c * R + noise * np.eye(n)
    try:
        L = np.linalg.cholesky(K)
    except np.linalg.LinAlgError:
        return None
    alpha = np.linalg.solve(K, y)
    f = 0.5 * float(y @ alpha) + float(np.sum(np.log(np.diag(L)))) + 0.5 * n * math.log(2.0 * math.pi)
    W = np.outer(alpha, alpha) - np.linalg.inv(K)
    g = np.array([-0.5 * np.sum(W * c * R), -0.5 * np.sum(W * c * R * dl)])
    if not (math.isfinite(f) and np.all(np.isfinite(g))):
        return None
    return f, g


def _refit_local(
    kernel: str, t: Array, y: Array, s: float, noise: float, lo: Array, hi: Array, theta0: Array
) -> tuple[float, Array] | None:
    """One projected-BFGS maximization from ``theta0`` with Armijo backtracking inside the box
    (``refit_local`` in gpr.rs, step by step)."""

    def ev(th: Array) -> tuple[float, Array] | None:
        return neg_lml_log(kernel, t, y, math.exp(0.5 * th[0]), math.exp(th[1]), s, noise)

    th = np.clip(theta0, lo, hi)
    first = ev(th)
    if first is None:
        return None
    f, g = first
    H = np.eye(2)
    for _ in range(REFIT_MAX_ITER):
        active = ((th <= lo) & (g > 0)) | ((th >= hi) & (g < 0))
        pg = np.where(active, 0.0, g)
        if np.max(np.abs(pg)) < REFIT_PGTOL:
            break
        d = np.where(active, 0.0, -(H @ pg))
        if d @ pg >= 0:
            H = np.eye(2)
            d = -pg
        dn = np.max(np.abs(d))
        step = 5.0 / dn if dn > 5.0 else 1.0
        accepted = None
        for _ in range(40):
            cand = np.clip(th + step * d, lo, hi)
            dec = float(g @ (cand - th))
            res = ev(cand)
            if res is not None and res[0] <= f + 1e-4 * dec:
                accepted = (cand, *res)
                break
            step *= 0.5
        if accepted is None:
            break
        cand, fc, gc = accepted
        sv, yv = cand - th, gc - g
        sy = float(sv @ yv)
        rel = (f - fc) / max(abs(f), abs(fc), 1.0)
        f_old = f
        th, f, g = cand, fc, gc
        if sy > 1e-10:
            rho = 1.0 / sy
            hy = H @ yv
            H = H + rho * ((1.0 + rho * float(yv @ hy)) * np.outer(sv, sv) - np.outer(hy, sv) - np.outer(sv, hy))
        if abs(rel) <= REFIT_FTOL and f <= f_old:
            break
    return f, th


def gpr_fit_ml(
    t_obs: ArrayLike,
    y: ArrayLike,
    kernel: str,
    h: float,
    l: float,  # noqa: E741
    s: float,
    noise: float,
    amp_bounds: tuple[float, float],
    l_bounds: tuple[float, float],
    starts: ArrayLike,
) -> tuple[float, float, float]:
    """Bounded maximum-likelihood (h, l) of one dimension's observations, the noise (and the
    periodic kernel's s) fixed: a local maximization over theta = (log h^2, log l) from (h, l)
    clipped into the box and from each row of ``starts`` (uniforms in [0, 1]^2 mapped to the log
    box), keeping the best; scikit-learn's ``GaussianProcessRegressor(ConstantKernel * RBF,
    n_restarts_optimizer=len(starts))``. Returns ``(h, l, lml)``; ``(h, l, nan)`` if no start
    could be factored."""
    t = array_nd(t_obs, "t_obs", 1)
    yv = array_nd(y, "y", 1)
    hv, lv, sv, nv = scalar(h, "h"), scalar(l, "l"), scalar(s, "s"), scalar(noise, "noise")
    _check_hyper(hv, lv, sv, nv)
    if kernel not in KERNELS:
        kernel_matrix(kernel, t, t, hv, lv, sv)  # raises UnknownComponentError
    amp_bounds, l_bounds = pair(amp_bounds, "amp_bounds"), pair(l_bounds, "l_bounds")
    for name, (lo_b, hi_b) in (("gpr_amp_bounds", amp_bounds), ("gpr_l_bounds", l_bounds)):
        if not (math.isfinite(lo_b) and math.isfinite(hi_b) and 0 < lo_b <= hi_b):
            raise invalid(name, "finite bounds 0 < lo <= hi", f"({lo_b}, {hi_b})")
    if t.size == 0:
        raise invalid("t_obs", "at least one observation", 0)
    if yv.size != t.size:
        raise invalid("y", f"{t.size} rows, one per entry of t_obs", f"{yv.size} rows")
    if t.size > REFIT_MAX_N:
        raise invalid("t_obs", f"at most {REFIT_MAX_N} observations for the refit", t.size)
    check_finite("t_obs", t)
    check_finite("y", yv)
    st = f64(starts, "starts")
    if st.size == 0:
        st = st.reshape(0, 2)
    if st.ndim != 2 or st.shape[1] != 2:
        raise invalid("starts", "(R, 2)", f"shape {st.shape}")
    if np.any((st < 0) | (st > 1)) or not np.all(np.isfinite(st)):
        raise invalid("starts", "uniforms in [0, 1]", st.tolist())
    lo = np.log([amp_bounds[0], l_bounds[0]])
    hi = np.log([amp_bounds[1], l_bounds[1]])
    return _fit_ml(kernel, t, yv, hv, lv, sv, nv, lo, hi, [lo + u * (hi - lo) for u in st])


def _fit_ml(
    kernel: str,
    t: Array,
    y: Array,
    h: float,
    l: float,  # noqa: E741
    s: float,
    noise: float,
    lo: Array,
    hi: Array,
    starts: list[Array],
) -> tuple[float, float, float]:
    """``gpr_fit_ml_unchecked`` in gpr.rs: the best local optimum over the starts."""
    best = None
    for th0 in [np.array([math.log(h * h), math.log(l)]), *starts]:
        res = _refit_local(kernel, t, y, s, noise, lo, hi, np.asarray(th0, dtype=np.float64))
        # A later start wins only by more than the stopping tolerance (gpr.rs): ties between
        # starts that reach the same optimum are not decided by round-off.
        if res is not None and (best is None or res[0] < best[0] - REFIT_FTOL * max(abs(best[0]), 1.0)):
            best = res
    if best is None:
        return h, l, math.nan
    return math.exp(0.5 * best[1][0]), math.exp(best[1][1]), -best[0]
