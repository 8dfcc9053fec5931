"""ARIMA(p, d, q) one-step prediction, numpy reference of ``crates/tailcore/src/arima.rs`` (docs/model.md "ARIMA").

Unlike the other reference modules this one follows the Rust algorithm step by step, down to the
order of the sums, because an iterative fit is only reproducible if every step is the same:
conditional sum of squares (CSS) on the d-times differenced series z,

    z_t = c + sum_i phi_i z_{t-i} + e_t + sum_j theta_j e_{t-j},   e_t = 0 for t < p,

minimized by Levenberg-Marquardt with the exact Jacobian of the residual recursion, the same
constants, the same initial point and the same stopping rule. Parameters are ordered
``[c, phi_1..phi_p, theta_1..theta_q]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._convert import order3
from .channel import array_nd, check_finite, invalid

Array = NDArray[np.float64]

__all__ = ["arima_fit", "arima_forecast"]

#: Levenberg-Marquardt iterations (outer loop).
MAX_ITER = 20
#: Iteration cap of a warm-started fit (it only has to track the optimum of the shifted window).
MAX_ITER_WARM = 4
#: Damping increases (x10) tried per iteration before giving up.
MAX_TRIES = 8
#: Stop when an accepted step improves the sum of squares by at most REL_TOL * sse.
REL_TOL = 1e-8
#: Initial damping; divided by 10 (floor LAMBDA_MIN) on an accepted step, multiplied by 10 on a rejected one.
LAMBDA_START = 1e-3
LAMBDA_MIN = 1e-12


def _order(order: Sequence[int]) -> tuple[int, int, int]:
    """(p, d, q) of non-negative ints (not bools, not floats such as 1.7), as the kernels check it."""
    return order3(order, "order")


def _validate(y: Array, p: int, d: int, q: int) -> None:
    check_finite("y", y)
    min_points = p + d + q + 2
    if y.size < min_points:
        raise invalid("y", f"at least p+d+q+2 = {min_points} points for order {(p, d, q)}", f"{y.size} points")


def _difference(y: Array, d: int) -> Array:
    """The d-th difference of y (length n - d)."""
    z = np.array(y, dtype=np.float64)
    for _ in range(d):
        z = z[1:] - z[:-1]
    return z


def _residuals(z: Array, p: int, q: int, params: Array, jacobian: bool = True) -> tuple[float, Array, Array]:
    """CSS residuals e_t (t >= p; 0 before), their sum of squares, and the Jacobian de/dparams
    (left at zero when ``jacobian`` is False).

    ``e_t = z_t - c - sum_i phi_i z_{t-1-i} - sum_j theta_j e_{t-1-j}``; differentiating the
    recursion gives ``de_t/dk = -[1 | z_{t-k} | e_{t-1-j}] - sum_j theta_j de_{t-1-j}/dk``.
    """
    n = z.size
    c, phi, theta = params[0], params[1 : 1 + p], params[1 + p :]
    e = np.zeros(n)
    jac = np.zeros((n, 1 + p + q))
    sse = 0.0
    for t in range(p, n):
        et = z[t] - c
        for i in range(p):
            et -= phi[i] * z[t - 1 - i]
        for j in range(q):
            if t >= p + 1 + j:
                et -= theta[j] * e[t - 1 - j]
        e[t] = et
        sse += et * et
        if not jacobian:
            continue
        # Direct dependence of e_t on (c, phi, theta) ...
        row = np.zeros(1 + p + q)
        row[0] = -1.0
        for i in range(p):
            row[1 + i] = -z[t - 1 - i]
        for j in range(q):
            if t >= p + 1 + j:
                row[1 + p + j] = -e[t - 1 - j]
        # ... and through the earlier residuals.
        for j in range(q):
            if t >= p + 1 + j:
                row -= theta[j] * jac[t - 1 - j]
        jac[t] = row
    return float(sse), e, jac


def _sum_in_order(terms: Array) -> Array:
    """Sum over the first axis strictly left to right, like the Rust loops (``np.sum`` is pairwise)."""
    return np.add.accumulate(terms, axis=0)[-1]


def _cholesky_solve(a: Array, b: Array) -> Array | None:
    """Solves the small SPD system ``a x = b`` by Cholesky-Banachiewicz, or None if ``a`` is not SPD.

    Written out (rather than ``np.linalg``) so that its rounding is that of ``cholesky_solve`` in
    arima.rs: the accept/reject and stopping decisions of Levenberg-Marquardt compare sums of
    squares, and a last-bit difference there can change the iterate by far more than round-off.
    """
    n = b.size
    L = np.zeros((n, n))
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0 and np.isfinite(s)):
            return None
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    x = np.zeros(n)
    for i in range(n):  # L y = b
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in reversed(range(n)):  # L^T x = y
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return x


def admissible(params: Array, p: int, q: int) -> bool:
    """Stationary AR part and invertible MA part: all roots of the companion matrices of phi and
    of -theta inside the unit circle (the region the fit is kept in, as in arima.rs)."""
    params = np.asarray(params, dtype=np.float64)
    if not np.all(np.isfinite(params)):
        return False

    def stable(coef: Array, sign: float) -> bool:
        if coef.size == 0:
            return True
        if coef.size == 1:
            return bool(abs(coef[0]) < 1.0)
        comp = np.zeros((coef.size, coef.size))
        comp[0] = sign * coef
        comp[1:, :-1] = np.eye(coef.size - 1)
        return bool(np.max(np.abs(np.linalg.eigvals(comp))) < 1.0)

    return stable(params[1 : 1 + p], 1.0) and stable(params[1 + p : 1 + p + q], -1.0)


def _fit(z: Array, p: int, q: int, init: Array | None) -> Array:
    """Levenberg-Marquardt on the CSS objective, as ``arima_fit_ws`` in arima.rs."""
    n_params = 1 + p + q
    warm = init is not None and init.size == n_params and admissible(init, p, q)
    if warm:
        params = np.array(init, dtype=np.float64)
    else:
        # c = mean(z) (summed left to right, as in Rust), phi = theta = 0.
        total = 0.0
        for v in z:
            total += v
        params = np.zeros(n_params)
        params[0] = total / z.size
    sse, e, jac = _residuals(z, p, q, params)
    lam = LAMBDA_START
    for _ in range(MAX_ITER_WARM if warm else MAX_ITER):
        if not np.isfinite(sse):
            break
        # Normal equations of the Gauss-Newton step: J^T J delta = -J^T e (rows t >= p).
        J, r = jac[p:], e[p:]
        jtj = _sum_in_order(J[:, :, None] * J[:, None, :])
        grad = -_sum_in_order(J * r[:, None])
        accepted = None
        for _ in range(MAX_TRIES):
            # Marquardt's damping of the diagonal: (J^T J + lambda (diag(J^T J) + 1e-12)) delta = -J^T e.
            normal = jtj + lam * np.diag(np.diag(jtj) + 1e-12)
            delta = _cholesky_solve(normal, grad)
            if delta is not None:
                trial = params + delta
                s_new = _residuals(z, p, q, trial, jacobian=False)[0] if admissible(trial, p, q) else np.inf
                if np.isfinite(s_new) and s_new < sse:
                    accepted = (trial, s_new)
                    lam = max(lam / 10.0, LAMBDA_MIN)
                    break
            lam *= 10.0
        if accepted is None:
            break
        params, s_new = accepted
        improvement = sse - s_new
        sse, e, jac = _residuals(z, p, q, params)
        if improvement <= REL_TOL * max(sse, 1e-300):
            break
    return params


def _forecast(y: Array, z: Array, p: int, d: int, q: int, params: Array) -> float:
    """One step ahead: ``z_hat = c + sum_i phi_i z_{n-i} + sum_j theta_j e_{n-j}`` (e_t = 0 for t < p),
    undifferenced by ``y_hat = z_hat - sum_{k=1..d} (-1)^k C(d, k) y_{n-k}``.
    """
    _, e, _ = _residuals(z, p, q, params, jacobian=False)
    n = z.size
    zf = params[0]
    for i in range(p):
        if n > i:
            zf += params[1 + i] * z[n - 1 - i]
    for j in range(q):
        if n > j and n - 1 - j >= p:
            zf += params[1 + p + j] * e[n - 1 - j]
    yf = zf
    binom = 1.0
    for k in range(1, d + 1):
        binom = binom * (d + 1 - k) / k
        sign = 1.0 if k % 2 == 1 else -1.0
        yf += sign * binom * y[y.size - k]
    return float(yf)


def arima_fit(y: ArrayLike, order: Sequence[int] = (1, 0, 1), init: ArrayLike | None = None) -> Array:
    """CSS fit of ARIMA(p, d, q) by Levenberg-Marquardt; returns ``[c, phi_1..p, theta_1..q]``.

    Starts from ``init`` (a warm start; ignored, as in Rust, when it has a non-finite entry) or from
    ``c = mean(z)``, ``phi = theta = 0``. Needs at least p+d+q+2 points.
    """
    p, d, q = _order(order)
    ya = array_nd(y, "y", 1)
    ini = None if init is None else array_nd(init, "init", 1)
    _validate(ya, p, d, q)
    if ini is not None and ini.size != 1 + p + q:
        raise invalid("init", f"{1 + p + q} parameters", ini.size)
    return _fit(_difference(ya, d), p, q, ini)


def arima_forecast(y: ArrayLike, order: Sequence[int] = (1, 0, 1), params: ArrayLike | None = None) -> float:
    """One-step-ahead ARIMA forecast of ``y``, fitting first (from the default start) when ``params`` is None."""
    p, d, q = _order(order)
    ya = array_nd(y, "y", 1)
    prm = None if params is None else array_nd(params, "params", 1)
    _validate(ya, p, d, q)
    z = _difference(ya, d)
    if prm is None:
        prm = _fit(z, p, q, None)
    else:
        if prm.size != 1 + p + q:
            raise invalid("params", f"{1 + p + q} parameters", prm.size)
        check_finite("params", prm)
    return _forecast(ya, z, p, d, q, prm)
