"""The Rust core's kernels, typed and documented (``tailwncs.reference`` has the same names in numpy).

Every array argument accepts any float-convertible array-like, in any memory order. ``mmse``,
``gpr_predict`` and ``upsilon_gamma`` also take a leading batch axis and run the whole batch in one
call with the GIL released; unbatched matrix arguments are shared across the batch.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _tailcore
from ._convert import boolean_array, check_psd, component, f64, integer, order3, pair, scalar
from .errors import InvalidInputError

Array = NDArray[np.float64]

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


def _batch(x: Array, ndim: int, size: int, name: str) -> Array:
    """Broadcast a shared (unbatched) argument over the batch as a view, or check its batch size."""
    if x.ndim == ndim:
        return np.broadcast_to(x, (size, *x.shape))
    if x.ndim == ndim + 1 and x.shape[0] == size:
        return x
    raise InvalidInputError(
        f"invalid `{name}`: expected {ndim} dimensions (shared) or {ndim + 1} with batch size {size}, "
        f"got shape {x.shape}"
    )


def mmse(F: ArrayLike, S: ArrayLike, p: ArrayLike, n0: float) -> tuple[Array, Array]:
    """Linear MMSE receiver, eq. (4)-(5): ``G = sqrt(p) S F^T (p F S F^T + n0 I)^-1`` and
    ``V = S - G sqrt(p) F S``. ``F`` is (r, D) or batched (B, r, D); ``S`` (D, D) or (B, D, D);
    ``p`` a scalar or (B,). Returns ``(G, V)`` of shapes (D, r), (D, D) (batched: leading B).
    """
    Fa = f64(F, "F")
    if Fa.ndim == 2:
        return _tailcore.mmse(Fa, f64(S, "S"), scalar(p, "p"), scalar(n0, "n0"))
    if Fa.ndim != 3:
        raise InvalidInputError(f"invalid `F`: expected shape (r, D) or (B, r, D), got {Fa.shape}")
    b = Fa.shape[0]
    Sa = _batch(f64(S, "S"), 2, b, "S")
    pa = _batch(f64(p, "p"), 0, b, "p")
    return _tailcore.mmse_batch(Fa, Sa, pa, scalar(n0, "n0"))


def periodic_kernel(t1: ArrayLike, t2: ArrayLike, h: float, l: float, s: float) -> Array:  # noqa: E741
    """Periodic kernel matrix, eq. (16): ``R[i, j] = h^2 exp(-2/l^2 sin^2(pi (t1_i - t2_j)/s))``."""
    a = np.atleast_1d(f64(t1, "t1"))
    b = np.atleast_1d(f64(t2, "t2"))
    return _tailcore.periodic_kernel(a, b, scalar(h, "h"), scalar(l, "l"), scalar(s, "s"))


def gpr_predict(
    t_obs: ArrayLike,
    y_obs: ArrayLike,
    t_query: ArrayLike,
    h: float,
    l: float,  # noqa: E741
    s: float,
    noise: float,
) -> tuple[Array, float | Array]:
    """GP posterior at ``t_query``, eq. (17)-(18): ``(mean[D], var)`` with the latent variance
    ``R(k,k) - r^T (R + noise I)^-1 r``. ``t_obs`` (n,), ``y_obs`` (n, D); batched: (B, n),
    (B, n, D), ``t_query`` (B,) returning mean (B, D) and var (B,).
    """
    t = f64(t_obs, "t_obs")
    y = f64(y_obs, "y_obs")
    if t.ndim not in (1, 2):
        raise InvalidInputError(f"invalid `t_obs`: expected shape (n,) or (B, n), got {t.shape}")
    hyp = (scalar(h, "h"), scalar(l, "l"), scalar(s, "s"), scalar(noise, "noise"))
    if t.ndim == 1:
        if y.ndim == 1:
            y = y[:, None]
        mean, var = _tailcore.gpr_predict(t, y, scalar(t_query, "t_query"), *hyp)
        return mean, float(var)
    tq = _batch(f64(t_query, "t_query"), 0, t.shape[0], "t_query")
    return _tailcore.gpr_predict_batch(t, y, tq, *hyp)


def gpr_log_marginal_likelihood(
    t_obs: ArrayLike,
    y: ArrayLike,
    h: float,
    l: float,
    s: float,
    noise: float,  # noqa: E741
) -> float:
    """Log marginal likelihood of one dimension's observations ``y`` (n,) under the periodic kernel."""
    return gpr_log_marginal_likelihood_grad(t_obs, y, h, l, s, noise)[0]


def gpr_log_marginal_likelihood_grad(
    t_obs: ArrayLike,
    y: ArrayLike,
    h: float,
    l: float,
    s: float,
    noise: float,  # noqa: E741
) -> tuple[float, Array]:
    """Log marginal likelihood and its gradient with respect to (h, l, s, noise)."""
    return _tailcore.gpr_log_marginal_likelihood_grad(
        f64(t_obs, "t_obs"),
        f64(y, "y"),
        scalar(h, "h"),
        scalar(l, "l"),
        scalar(s, "s"),
        scalar(noise, "noise"),
    )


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
    """Bounded maximum-likelihood (h, l) of one dimension's observations ``y`` (n,), the noise and
    s fixed: a projected-BFGS maximization of the log marginal likelihood over (log h^2, log l) from
    (h, l) and from each row of ``starts`` (R, 2) (uniforms in [0, 1] mapped to the log box of
    ``amp_bounds`` x ``l_bounds``), keeping the best; scikit-learn's
    ``GaussianProcessRegressor(ConstantKernel * RBF, n_restarts_optimizer=R)``. Returns (h, l, lml)."""
    st = f64(starts, "starts")
    if st.ndim == 1 and st.size == 0:
        st = st.reshape(0, 2)
    return _tailcore.gpr_fit_ml(
        f64(t_obs, "t_obs"),
        f64(y, "y"),
        component(kernel, "kernel"),
        scalar(h, "h"),
        scalar(l, "l"),
        scalar(s, "s"),
        scalar(noise, "noise"),
        pair(amp_bounds, "amp_bounds"),
        pair(l_bounds, "l_bounds"),
        st,
    )


def dare(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike) -> Array:
    """Stabilizing solution P of ``P = A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q``."""
    return _tailcore.dare(f64(A, "A"), f64(B, "B"), f64(Q, "Q"), _mat(R, "R"))


def lqr_gain(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike) -> Array:
    """LQR gain ``K = (R + B^T P B)^-1 B^T P A`` (control ``u = -K x``), P from :func:`dare`."""
    return _tailcore.lqr_gain(f64(A, "A"), f64(B, "B"), f64(Q, "Q"), _mat(R, "R"))


def dlyap(Ac: ArrayLike, Qz: ArrayLike) -> Array:
    """Z solving the discrete Lyapunov equation ``Ac^T Z Ac - Z + Qz = 0`` (Ac Schur stable)."""
    return _tailcore.dlyap(f64(Ac, "Ac"), f64(Qz, "Qz"))


def fit_gain(X: ArrayLike, U: ArrayLike) -> Array:
    """Least-squares feedback gain, eq. (12): Phi (N, D) with ``U ~ -X Phi^T`` (X (n, D), U (n, N))."""
    Ua = f64(U, "U")
    if Ua.ndim == 1:
        Ua = Ua[:, None]
    return _tailcore.fit_gain(f64(X, "X"), Ua)


def upsilon_gamma(
    A: ArrayLike,
    B: ArrayLike,
    Phi: ArrayLike,
    Z: ArrayLike,
    x_hat: ArrayLike,
    Psi: ArrayLike,
    V: ArrayLike,
    W: ArrayLike,
    zeta: float,
) -> tuple[float, float] | tuple[Array, Array]:
    """Upsilon and Gamma of eq. (13) (``(B Phi)`` in Gamma's second trace, docs/model.md "Scheduling bound").

    Batched when ``x_hat`` is (batch, D): each matrix argument is then either shared (2-D) or
    batched (3-D). ``zeta`` must lie in (0, 1] and ``Z``, ``Psi``, ``V``, ``W`` (a Lyapunov solution
    and three covariances) must be symmetric positive semidefinite.
    """
    x = f64(x_hat, "x_hat")
    if x.ndim not in (1, 2):
        raise InvalidInputError(f"invalid `x_hat`: expected shape (D,) or (B, D), got {x.shape}")
    z = check_zeta(scalar(zeta, "zeta"))
    mats = [("A", A), ("B", B), ("Phi", Phi), ("Z", Z), ("Psi", Psi), ("V", V), ("W", W)]
    raw = [_mat(v, n) for n, v in mats]
    # Checked before broadcasting, so a shared matrix is checked once, not once per item.
    for (name, _), a in zip(mats, raw, strict=True):
        if name in PSD_ARGUMENTS:
            check_psd(name, a)
    if x.ndim == 1:
        args = raw
    else:
        args = [_batch(a, 2, x.shape[0], n) for (n, _), a in zip(mats, raw, strict=True)]
    if x.ndim == 1:
        ups, gam = _tailcore.upsilon_gamma(*args[:4], x, *args[4:], z)
        return float(ups), float(gam)
    return _tailcore.upsilon_gamma_batch(*args[:4], x, *args[4:], z)


#: The arguments of :func:`upsilon_gamma` that must be symmetric positive semidefinite.
PSD_ARGUMENTS = ("Z", "Psi", "V", "W")


def check_zeta(z: float) -> float:
    """The Lyapunov decrease rate of eq. (13) lies in (0, 1]."""
    if not 0.0 < z <= 1.0:  # also refuses NaN
        raise InvalidInputError(f"invalid `zeta`: expected a value in (0, 1], got {z}")
    return z


def g_l(upsilon: float, gamma: float) -> float:
    """Scheduling lower bound ``G_l(Gamma/Upsilon) = min(max(c, 0), 1)``; 1 if Upsilon <= 0 < Gamma."""
    return float(_tailcore.g_l(scalar(upsilon, "upsilon"), scalar(gamma, "gamma")))


def arima_fit(y: ArrayLike, order: Sequence[int] = (1, 0, 1), init: ArrayLike | None = None) -> Array:
    """CSS fit of ARIMA(p, d, q) by Levenberg-Marquardt; returns ``[c, phi_1..p, theta_1..q]``."""
    p, d, q = _order(order)
    ini = None if init is None else f64(init, "init")
    return _tailcore.arima_fit(f64(y, "y"), p, d, q, ini)


def arima_forecast(y: ArrayLike, order: Sequence[int] = (1, 0, 1), params: ArrayLike | None = None) -> float:
    """One-step-ahead ARIMA forecast of ``y``, fitting first when ``params`` is None."""
    p, d, q = _order(order)
    prm = None if params is None else f64(params, "params")
    return float(_tailcore.arima_forecast(f64(y, "y"), p, d, q, prm))


def dbm_to_mw(dbm: ArrayLike) -> float | Array:
    """Power in dBm to mW: ``10^(dBm/10)``."""
    a = f64(dbm, "dbm")
    if a.ndim:
        with np.errstate(over="ignore"):
            return 10.0 ** (a / 10.0)
    return _tailcore.dbm_to_mw(float(a))


def mw_to_dbm(mw: ArrayLike) -> float | Array:
    """Power in mW to dBm."""
    a = f64(mw, "mw")
    if a.ndim:
        with np.errstate(divide="ignore", invalid="ignore"):
            return 10.0 * np.log10(a)
    return _tailcore.mw_to_dbm(float(a))


def db_to_linear(db: float) -> float:
    """A ratio in dB to linear (20 dB is 100)."""
    return float(_tailcore.db_to_linear(scalar(db, "db")))


def channel_from_normals(kind: str, z: ArrayLike, omega: ArrayLike) -> tuple[Array, float]:
    """Real-composite channel F and ``||H||_F^2`` from standard normals, eq. (2).

    ``complex``: z has 2 D^2 entries, H = (Z_re + i Z_im)/sqrt(2), F = [Omega Re H; Omega Im H]
    (2D x D). ``real``: z has D^2 entries, H = Z, F = Omega H (D x D). Matrices row-major.
    """
    return _tailcore.channel_from_normals(component(kind, "channel"), f64(z, "z").ravel(), f64(omega, "omega"))


def snr(p: float, h_fro2: float, n0: float = 1.0, bandwidth: float = 1.0) -> float:
    """Uplink SNR, eq. (3): ``p ||H||_F^2 / (N0 omega)`` (p in mW)."""
    return float(
        _tailcore.snr(scalar(p, "p"), scalar(h_fro2, "h_fro2"), scalar(n0, "n0"), scalar(bandwidth, "bandwidth"))
    )


def transmit_power(
    policy: str,
    h_fro2: float,
    gamma0: float,
    n0: float = 1.0,
    bandwidth: float = 1.0,
    p_max: float = 1000.0,
    p_fixed: float = 660.693448,
) -> tuple[float, bool]:
    """Power (mW) a system transmits with under ``policy`` and whether it reaches ``gamma0``.

    ``fixed``: ``p_fixed``. ``inversion``: ``gamma0 N0 omega / ||H||^2`` if at most ``p_max``,
    else silent (0, False).
    """
    return _tailcore.transmit_power(
        component(policy, "power"),
        scalar(h_fro2, "h_fro2"),
        scalar(gamma0, "gamma0"),
        scalar(n0, "n0"),
        scalar(bandwidth, "bandwidth"),
        scalar(p_max, "p_max"),
        scalar(p_fixed, "p_fixed"),
    )


def round_robin(k: int, num_systems: int) -> int:
    """Round robin: system ``k mod M`` transmits in slot k."""
    return int(
        _tailcore.round_robin(integer(k, "k", maximum=I64_MAX), integer(num_systems, "num_systems", maximum=I64_MAX))
    )


def control_aware_step(
    queues: ArrayLike,
    beta: ArrayLike,
    p_hat: ArrayLike,
    eligible: ArrayLike,
    gl: ArrayLike,
    v: float = 1000.0,
    psi_beta: float = 1.0,
    psi_p: float = 1.0,
    b_max: float = 1000.0,
) -> tuple[int, Array, Array]:
    """One slot of the drift-plus-penalty scheduler, eq. (22), over M systems.

    ``queues`` (M, 3) holds (Q_B, Q_P, Q_C); ``beta`` the AoI before the slot; ``p_hat`` the
    normalized power each would use; ``eligible`` whether each can reach gamma_0; ``gl`` G_l(c_m).
    Returns ``(chosen or -1, new queues, new AoI)``.
    """
    el = boolean_array(eligible, "eligible")
    return _tailcore.control_aware_step(
        f64(queues, "queues"),
        f64(beta, "beta"),
        f64(p_hat, "p_hat"),
        el,
        f64(gl, "gl"),
        scalar(v, "v"),
        scalar(psi_beta, "psi_beta"),
        scalar(psi_p, "psi_p"),
        scalar(b_max, "b_max"),
    )


def voi_value(
    A: ArrayLike,
    B: ArrayLike,
    Phi: ArrayLike,
    Q: ArrayLike,
    Y: ArrayLike,
    W: ArrayLike,
    eta: ArrayLike,
    x_hat: ArrayLike,
    Psi: ArrayLike,
    V: ArrayLike,
    horizon: int = 20,
) -> float:
    """Value of information of one loop over ``horizon`` slots (docs/model.md, decision 21): the
    expected reduction of the stage cost of the next H slots if the controller receives its state
    now (MMSE error covariance ``V``) rather than acting on its prediction (``x_hat``, ``Psi``),
    for the linearized loop ``x' = A x + B u + w``, ``u = -Phi x_used``, ``w ~ N(0, W)``, the cost
    weights ``Q``, ``Y`` and tail thresholds ``eta`` (all zero: the quadratic cost, in closed form;
    otherwise the Gaussian tail approximation of the decision)."""
    mats = [("A", A), ("B", B), ("Phi", Phi), ("Q", Q), ("Y", Y), ("W", W), ("Psi", Psi), ("V", V)]
    raw = [_mat(v, n) for n, v in mats]
    e = f64(eta, "eta").reshape(-1)
    x = f64(x_hat, "x_hat").reshape(-1)
    h = integer(horizon, "voi_horizon", maximum=I64_MAX)
    return float(_tailcore.voi_value(*raw[:6], e, x, raw[6], raw[7], h))


def _mat(x: ArrayLike, name: str) -> Array:
    a = f64(x, name)
    return a.reshape(1, 1) if a.ndim == 0 else a


def _order(order: Sequence[int]) -> tuple[int, int, int]:
    return order3(order, "order")


#: Largest integer the core's signed 64-bit arguments hold.
I64_MAX = 2**63 - 1
