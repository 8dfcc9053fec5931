"""Every Rust kernel (tailwncs.kernels) against the numpy reference (tailwncs.reference).

Inputs are random but well posed (SPD covariances, Schur-stable closed loops, stabilizable pairs
away from uncontrollability, distinct observation times, simulated ARMA series). Tolerances are
statements about the numerics:

- identical formulas evaluated in the same order (units, SNR, power, scheduler, g_l, ARIMA, which
  the reference reproduces step by step) must agree to the last bit or to a few ulps;
- different but backward-stable algorithms (MMSE information form vs eq. 4-5, SDA vs Newton for
  the DARE, Smith doubling vs Kronecker for Lyapunov, normal equations vs lstsq) agree to a small
  multiple of ``eps * condition number * norm``, with the condition number of the problem at hand.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import assume, given
from hypothesis import strategies as st

import tailwncs.kernels as K
import tailwncs.reference as R
from tailwncs.errors import (
    InvalidInputError,
    NoStabilizingSolutionError,
    NotPositiveDefiniteError,
    NotSchurStableError,
    SingularMatrixError,
    TailwncsError,
    UnknownComponentError,
)

EPS = float(np.finfo(np.float64).eps)
seeds = st.integers(0, 2**32 - 1)
rngs = seeds.map(np.random.default_rng)


def max_err(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)), initial=0.0))


def strided(a: np.ndarray) -> np.ndarray:
    """The same values as a non-contiguous view (every other element of a twice larger array)."""
    a = np.asarray(a, dtype=np.float64)
    big = np.full(tuple(2 * s for s in a.shape), np.nan)
    view = big[tuple(slice(None, None, 2) for _ in a.shape)]
    view[...] = a
    assert not view.flags.c_contiguous or a.size <= 1
    return view


def layouts(a) -> list[np.ndarray]:
    """C order, Fortran order and a strided view of ``a``."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    return [a, np.asfortranarray(a), strided(a)]


def spd(rng, d: int, shift: float = 0.1) -> np.ndarray:
    M = rng.normal(size=(d, d))
    S = M @ M.T + shift * np.eye(d)
    return 0.5 * (S + S.T)


# ----------------------------------------------------------------------------------------------
# Strategies
# ----------------------------------------------------------------------------------------------


@st.composite
def mmse_case(draw):
    rng = draw(rngs)
    d = draw(st.integers(1, 4))
    r = draw(st.sampled_from([d, 2 * d, draw(st.integers(1, 6))]))
    F = rng.normal(size=(r, d)) * draw(st.floats(0.1, 3.0))
    S = spd(rng, d, draw(st.floats(0.05, 1.0)))
    return F, S, 10 ** draw(st.floats(-2, 3)), 10 ** draw(st.floats(-1, 1))


def mmse_kappa(F, S, p, n0) -> float:
    """Bounds the forward error of both the eq. 4-5 form and the information form."""
    inner = p * F @ S @ F.T + n0 * np.eye(F.shape[0])
    info = np.linalg.inv(S) + p / n0 * F.T @ F
    return max(np.linalg.cond(inner), np.linalg.cond(info)) * np.linalg.cond(S)


def assert_mmse_close(got, want, F, S, p, n0):
    kappa = mmse_kappa(F, S, p, n0)
    assert max_err(got[0], want[0]) <= 64 * EPS * kappa * np.linalg.norm(want[0])
    assert max_err(got[1], want[1]) <= 64 * EPS * kappa * np.linalg.norm(S)


@st.composite
def gpr_case(draw, max_n: int = 14):
    rng = draw(rngs)
    n = draw(st.integers(1, max_n))
    t = np.sort(rng.choice(100, size=n, replace=False)).astype(float) + draw(st.floats(0, 1))
    hyp = (draw(st.floats(0.3, 3)), draw(st.floats(0.3, 3)), draw(st.floats(2, 40)), 10 ** draw(st.floats(-3, 0)))
    y = rng.normal(size=(n, draw(st.integers(1, 3)))) * draw(st.floats(0.1, 5))
    tq = float(t[-1] + draw(st.integers(1, 5))) if draw(st.booleans()) else float(draw(st.floats(-10, 110)))
    return t, y, tq, hyp


def gpr_tolerances(t, y, tq, hyp) -> tuple[float, float]:
    """(mean, var) tolerances: eps cond(K) times the scale of r^T K^-1 Y and of h^2."""
    h, l, s, noise = hyp
    Kmat = R.periodic_kernel(t, t, h, l, s) + noise * np.eye(t.size)
    r = R.periodic_kernel([tq], t, h, l, s)[0]
    cond = np.linalg.cond(Kmat)
    alpha = np.linalg.solve(Kmat, y)
    return 64 * EPS * cond * (np.linalg.norm(r) * np.linalg.norm(alpha) + h * h), 64 * EPS * cond * h * h


def pbh_distance(A, B) -> float:
    d = A.shape[0]
    dists = [
        np.linalg.svd(np.hstack([A - lam * np.eye(d), B]), compute_uv=False)[-1]
        for lam in np.linalg.eigvals(A)
        if abs(lam) >= 0.99
    ]
    return float(min(dists, default=np.inf))


@st.composite
def dare_case(draw):
    """Stabilizable (A, B) (0.05 away from uncontrollable, PBH), Q = I, R = I or random SPD."""
    rng = draw(rngs)
    d = draw(st.integers(1, 4))
    n = draw(st.integers(1, d))
    A = rng.normal(size=(d, d))
    A *= draw(st.floats(0.3, 1.5)) / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-3)
    B = rng.normal(size=(d, n))
    assume(pbh_distance(A, B) >= 0.05)
    Rm = spd(rng, n, 0.5) if draw(st.booleans()) else np.eye(n)
    return A, B, np.eye(d), Rm


def dare_tolerance(A, B, Q, Rm, P) -> float:
    """eps ||L^-1|| (||A||^2 ||P|| + ||Q||), L(X) = X - Ac^T X Ac the closed-loop Lyapunov operator."""
    gain = np.linalg.solve(Rm + B.T @ P @ B, B.T @ P @ A)
    Ac = A - B @ gain
    d = A.shape[0]
    sep = np.linalg.norm(np.linalg.inv(np.eye(d * d) - np.kron(Ac.T, Ac.T)), 2)
    return 64 * EPS * sep * (np.linalg.norm(A) ** 2 * np.linalg.norm(P) + np.linalg.norm(Q))


@st.composite
def dlyap_case(draw):
    """Ac scaled to a spectral radius in [0, 0.95], Qz = I or random SPD."""
    rng = draw(rngs)
    d = draw(st.integers(1, 5))
    Ac = rng.normal(size=(d, d))
    rho = np.max(np.abs(np.linalg.eigvals(Ac)))
    if rho > 0:
        Ac *= draw(st.floats(0.0, 0.95)) / rho
    Qz = spd(rng, d) if draw(st.booleans()) else np.eye(d)
    return Ac, Qz


def dlyap_tolerance(Ac, Z) -> float:
    d = Ac.shape[0]
    return 64 * EPS * np.linalg.cond(np.eye(d * d) - np.kron(Ac.T, Ac.T)) * np.linalg.norm(Z)


@st.composite
def fit_gain_case(draw):
    rng = draw(rngs)
    d = draw(st.integers(1, 4))
    n_act = draw(st.integers(1, 2))
    rows = draw(st.integers(d + 2, 3 * d + 20))
    X = rng.normal(size=(rows, d)) * draw(st.floats(0.1, 5))
    Phi = rng.normal(size=(n_act, d))
    U = -X @ Phi.T + draw(st.floats(0, 1)) * rng.normal(size=(rows, n_act))
    # Columns in very different units (a diverging state): X is badly scaled, not singular.
    if draw(st.booleans()):
        X = X * 10.0 ** rng.uniform(-8, 8, d)
    return X, U


@st.composite
def ug_case(draw, d=None, n=None):
    rng = draw(rngs)
    d = d or draw(st.integers(1, 4))
    n = n or draw(st.integers(1, 2))
    A = rng.normal(size=(d, d))
    B = rng.normal(size=(d, n))
    Phi = rng.normal(size=(n, d))
    Z, Psi, V = spd(rng, d), np.diag(rng.uniform(0, 1, d)), spd(rng, d, 0.01) * 0.1
    W = 0.02 * np.eye(d)
    x = rng.normal(size=d) * draw(st.floats(0.1, 3))
    return A, B, Phi, Z, x, Psi, V, W, draw(st.floats(0, 1, exclude_min=True))  # zeta in (0, 1]


def ug_tolerance(A, B, Phi, Z, x, Psi, V, W, zeta) -> tuple[float, float]:
    """Round-off of the traces and of the quadratic form: eps times the sum of the term magnitudes."""
    nrm = np.linalg.norm
    # The round-off of B Phi is bounded by ||B|| ||Phi|| (not ||B Phi||, which may cancel).
    bphi = nrm(B) * nrm(Phi)
    M = bphi**2 * nrm(Z)
    E = nrm(A) + bphi + zeta * math.sqrt(A.shape[0])
    d = A.shape[0]
    ups = M * (nrm(Psi) + nrm(V))
    gam = E**2 * nrm(Z) * nrm(x) ** 2 + M * nrm(Psi) + (nrm(A) ** 2 + zeta) * nrm(Z) * nrm(Psi) + nrm(Z) * nrm(W)
    return 16 * d * EPS * ups, 16 * d * EPS * gam


ORDERS = [(1, 0, 1), (2, 1, 1), (0, 1, 1), (1, 1, 0), (2, 0, 2), (1, 0, 0), (0, 0, 1), (0, 2, 1), (3, 0, 0)]


@st.composite
def arima_case(draw):
    """A simulated ARIMA(p, d, q) series of length 20-80 (stationary AR, invertible MA parts)."""
    rng = draw(rngs)
    order = draw(st.sampled_from(ORDERS))
    p, d, q = order
    n = draw(st.integers(max(20, p + d + q + 2), 80))
    phi = rng.uniform(-0.5, 0.5, p) / max(p, 1)
    theta = rng.uniform(-0.7, 0.7, q)
    c = rng.normal() * 0.3
    e = rng.normal(size=n + 50) * draw(st.floats(0.1, 2))
    z = np.zeros(n + 50)
    for t in range(n + 50):
        z[t] = c + e[t]
        z[t] += sum(phi[i] * z[t - 1 - i] for i in range(p) if t > i)
        z[t] += sum(theta[j] * e[t - 1 - j] for j in range(q) if t > j)
    y = z[50:]
    for _ in range(d):
        y = np.cumsum(y)
    return y * draw(st.floats(0.1, 10)) + draw(st.floats(-5, 5)), order


def arima_close(a, b, y) -> bool:
    """Same algorithm, same operation order: agreement to round-off (1e-9 relative, generously)."""
    return max_err(a, b) <= 1e-9 * max(1.0, float(np.max(np.abs(b))), float(np.max(np.abs(y))))


# ----------------------------------------------------------------------------------------------
# Kernel vs reference
# ----------------------------------------------------------------------------------------------


@given(mmse_case())
def test_mmse(case):
    F, S, p, n0 = case
    got = K.mmse(F, S, p, n0)
    want = R.mmse(F, S, p, n0)
    assert got[0].shape == want[0].shape == (F.shape[1], F.shape[0])
    assert got[1].shape == want[1].shape == S.shape
    assert_mmse_close(got, want, F, S, p, n0)


@given(st.integers(1, 4), st.sampled_from([1, 2]), rngs, st.booleans(), st.booleans())
def test_mmse_batched_equals_unbatched(d, rows_per_d, rng, shared_s, shared_p):
    b = 7
    r = rows_per_d * d
    F = rng.normal(size=(b, r, d))
    S = spd(rng, d) if shared_s else np.array([spd(rng, d) for _ in range(b)])
    p = 660.0 if shared_p else 10 ** rng.uniform(-1, 3, b)
    G, V = K.mmse(F, S, p, 1.0)
    Gr, Vr = R.mmse(F, S, p, 1.0)
    assert G.shape == Gr.shape == (b, d, r) and V.shape == Vr.shape == (b, d, d)
    for i in range(b):
        Si = S if shared_s else S[i]
        pi = p if shared_p else p[i]
        one = K.mmse(F[i], Si, pi, 1.0)
        assert_mmse_close((G[i], V[i]), one, F[i], Si, pi, 1.0)
        assert_mmse_close((G[i], V[i]), (Gr[i], Vr[i]), F[i], Si, pi, 1.0)


@given(st.floats(0.3, 3), st.floats(0.3, 3), st.floats(2, 40), rngs)
def test_periodic_kernel(h, l, s, rng):
    t1 = rng.uniform(-50, 150, int(rng.integers(1, 8)))
    t2 = rng.uniform(-50, 150, int(rng.integers(1, 8)))
    got = K.periodic_kernel(t1, t2, h, l, s)
    want = R.periodic_kernel(t1, t2, h, l, s)
    # sin of an argument up to u_max is accurate to eps u_max in absolute terms (range reduction).
    u_max = math.pi * np.max(np.abs(t1[:, None] - t2[None, :])) / s
    assert got.shape == want.shape == (t1.size, t2.size)
    assert max_err(got, want) <= 16 * EPS * h * h * (1 + u_max / l**2)
    assert K.periodic_kernel(1.0, 2.0, h, l, s).shape == (1, 1)


@given(gpr_case())
def test_gpr_predict(case):
    t, y, tq, hyp = case
    mean, var = K.gpr_predict(t, y, tq, *hyp)
    mean_r, var_r = R.gpr_predict(t, y, tq, *hyp)
    tol_mean, tol_var = gpr_tolerances(t, y, tq, hyp)
    assert mean.shape == mean_r.shape == (y.shape[1],)
    assert isinstance(var, float) and isinstance(var_r, float)
    assert max_err(mean, mean_r) <= tol_mean
    assert abs(var - var_r) <= tol_var
    assert var >= 0
    # y of shape (n,) is one dimension.
    m1, v1 = K.gpr_predict(t, y[:, 0], tq, *hyp)
    assert m1.shape == (1,) and m1[0] == mean[0] and v1 == var


@given(st.integers(1, 12), st.integers(1, 3), rngs, st.booleans())
def test_gpr_predict_batched_equals_unbatched(n, dims, rng, shared_query):
    b = 7
    hyp = (1.3, 0.8, 17.0, 0.05)
    t = np.sort(np.array([rng.choice(60, size=n, replace=False) for _ in range(b)]).astype(float), axis=1)
    y = rng.normal(size=(b, n, dims))
    tq = 61.0 if shared_query else t[:, -1] + rng.integers(1, 4, b)
    mean, var = K.gpr_predict(t, y, tq, *hyp)
    mean_r, var_r = R.gpr_predict(t, y, tq, *hyp)
    assert mean.shape == mean_r.shape == (b, dims) and var.shape == var_r.shape == (b,)
    for i in range(b):
        tqi = tq if shared_query else tq[i]
        tol_mean, tol_var = gpr_tolerances(t[i], y[i], tqi, hyp)
        one_mean, one_var = K.gpr_predict(t[i], y[i], tqi, *hyp)
        assert max_err(mean[i], one_mean) <= tol_mean and abs(var[i] - one_var) <= tol_var
        assert max_err(mean[i], mean_r[i]) <= tol_mean and abs(var[i] - var_r[i]) <= tol_var


@given(gpr_case())
def test_gpr_log_marginal_likelihood_and_grad(case):
    t, y, _, hyp = case
    yv = y[:, 0]
    lml, grad = K.gpr_log_marginal_likelihood_grad(t, yv, *hyp)
    lml_r, grad_r = R.gpr_log_marginal_likelihood_grad(t, yv, *hyp)
    h, l, s, noise = hyp
    Kmat = R.periodic_kernel(t, t, h, l, s) + noise * np.eye(t.size)
    cond = np.linalg.cond(Kmat)
    Kinv = np.linalg.inv(Kmat)
    alpha = Kinv @ yv
    quad, logdet = float(yv @ alpha), np.linalg.slogdet(Kmat)[1]
    assert abs(lml - lml_r) <= 64 * EPS * cond * (abs(quad) + abs(logdet) + t.size)
    assert K.gpr_log_marginal_likelihood(t, yv, *hyp) == lml
    # grad_k = 1/2 sum_ij W_ij dK_ij with W = alpha alpha^T - K^-1: round-off eps cond ||W|| ||dK||.
    tau = np.abs(t[:, None] - t[None, :])
    Rm = Kmat - noise * np.eye(t.size)
    dk_norms = [
        np.linalg.norm(2 * Rm / h),
        np.linalg.norm(Rm) * 4 / l**3,
        np.linalg.norm(Rm * tau) * 2 * math.pi / (l**2 * s**2),
        math.sqrt(t.size),
    ]
    w_norm = alpha @ alpha + np.linalg.norm(Kinv)
    assert grad.shape == grad_r.shape == (4,)
    for k in range(4):
        assert abs(grad[k] - grad_r[k]) <= 64 * EPS * cond * w_norm * dk_norms[k] * t.size, k


@given(dare_case())
def test_dare_and_lqr_gain(case):
    A, B, Q, Rm = case
    P = K.dare(A, B, Q, Rm)
    P_r = R.dare(A, B, Q, Rm)
    assert P.shape == P_r.shape == A.shape
    assert max_err(P, P_r) <= dare_tolerance(A, B, Q, Rm, P_r)
    gain = K.lqr_gain(A, B, Q, Rm)
    gain_r = R.lqr_gain(A, B, Q, Rm)
    assert gain.shape == gain_r.shape == (B.shape[1], A.shape[0])
    # K = (R + B^T P B)^-1 B^T P A inherits P's error, amplified by cond(R + B^T P B).
    cond_s = np.linalg.cond(Rm + B.T @ P_r @ B)
    scale = np.linalg.norm(B) * np.linalg.norm(A) / np.linalg.norm(Rm + B.T @ P_r @ B, -2)
    assert max_err(gain, gain_r) <= cond_s * scale * (dare_tolerance(A, B, Q, Rm, P_r) + 64 * EPS * np.linalg.norm(P_r))
    assert np.max(np.abs(np.linalg.eigvals(A - B @ gain))) < 1


@given(dlyap_case())
def test_dlyap(case):
    Ac, Qz = case
    Z = K.dlyap(Ac, Qz)
    Z_r = R.dlyap(Ac, Qz)
    assert Z.shape == Z_r.shape == Ac.shape
    assert max_err(Z, Z_r) <= dlyap_tolerance(Ac, Z_r)


@given(fit_gain_case())
def test_fit_gain(case):
    X, U = case
    Phi = K.fit_gain(X, U)
    Phi_r = R.fit_gain(X, U)
    assert Phi.shape == Phi_r.shape == (U.shape[1], X.shape[1])
    # Both are invariant to the scaling of X's columns, so compare in equilibrated units, Xs = X / col
    # and Phi_s = Phi col: the normal equations (Rust) have a forward error of
    # eps cond(Xs)^2 (||Phi_s|| + ||res|| / sigma_min(Xs)).
    col = np.linalg.norm(X, axis=0)
    sv = np.linalg.svd(X / col, compute_uv=False)
    residual = np.linalg.norm(U + X @ Phi_r.T)
    bound = 64 * EPS * (sv[0] / sv[-1]) ** 2 * (np.linalg.norm(Phi_r * col) + residual / sv[-1])
    assert max_err(Phi * col, Phi_r * col) <= bound
    assert K.fit_gain(X, U[:, 0]).shape == (1, X.shape[1])


@given(ug_case())
def test_upsilon_gamma(case):
    got = K.upsilon_gamma(*case)
    want = R.upsilon_gamma(*case)
    assert all(isinstance(v, float) for v in got + want)
    tol_u, tol_g = ug_tolerance(*case)
    assert abs(got[0] - want[0]) <= tol_u
    assert abs(got[1] - want[1]) <= tol_g


@given(st.integers(1, 4), st.integers(1, 2), rngs, st.lists(st.booleans(), min_size=7, max_size=7))
def test_upsilon_gamma_batched_equals_unbatched(d, n, rng, batched_mask):
    b = 7
    A = rng.normal(size=(b, d, d))
    B = rng.normal(size=(b, d, n))
    Phi = rng.normal(size=(b, n, d))
    Z = np.array([spd(rng, d) for _ in range(b)])
    Psi = np.array([np.diag(rng.uniform(0, 1, d)) for _ in range(b)])
    V = 0.1 * np.array([spd(rng, d, 0.01) for _ in range(b)])
    W = np.broadcast_to(0.02 * np.eye(d), (b, d, d))
    x = rng.normal(size=(b, d))
    mats = [A, B, Phi, Z, Psi, V, W]
    # Each matrix is either batched or shared (its first item used for every system).
    args = [m if batched else m[0] for m, batched in zip(mats, batched_mask, strict=False)]
    ups, gam = K.upsilon_gamma(*args[:4], x, *args[4:], 0.1)
    ups_r, gam_r = R.upsilon_gamma(*args[:4], x, *args[4:], 0.1)
    assert ups.shape == gam.shape == ups_r.shape == gam_r.shape == (b,)
    for i in range(b):
        item = [m[i] if batched else m[0] for m, batched in zip(mats, batched_mask, strict=False)]
        one = item[:4] + [x[i]] + item[4:] + [0.1]
        u1, g1 = K.upsilon_gamma(*one)
        tol_u, tol_g = ug_tolerance(*one)
        assert abs(ups[i] - u1) <= tol_u and abs(gam[i] - g1) <= tol_g
        assert abs(ups[i] - ups_r[i]) <= tol_u and abs(gam[i] - gam_r[i]) <= tol_g


@given(
    st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from([0.0, -0.0, 1e-300, -1.0]),
    st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from([0.0, -0.0, 1.0, -1.0]),
)
def test_g_l(ups, gam):
    np.testing.assert_equal(K.g_l(ups, gam), R.g_l(ups, gam))


@given(arima_case())
def test_arima_fit_and_forecast(case):
    y, order = case
    params = K.arima_fit(y, order)
    params_r = R.arima_fit(y, order)
    assert params.shape == params_r.shape == (1 + order[0] + order[2],)
    assert arima_close(params, params_r, y)
    assert arima_close(K.arima_forecast(y, order), R.arima_forecast(y, order), y)
    # Given parameters (no fit), and a warm start from perturbed parameters.
    assert arima_close(K.arima_forecast(y, order, params_r), R.arima_forecast(y, order, params_r), y)
    init = params_r * 0.9
    assert arima_close(K.arima_fit(y, order, init), R.arima_fit(y, order, init), y)


def test_arima_ignores_a_non_finite_warm_start():
    y = np.sin(np.arange(30.0))
    for impl in (K, R):
        np.testing.assert_array_equal(impl.arima_fit(y, (1, 0, 1), [np.nan, 0, 0]), impl.arima_fit(y, (1, 0, 1)))


@given(st.floats(-60, 60))
def test_units(x):
    # pow and log10 from the same libm: identical up to an ulp or two.
    assert K.dbm_to_mw(x) == pytest.approx(R.dbm_to_mw(x), rel=4 * EPS)
    assert K.db_to_linear(x) == pytest.approx(R.db_to_linear(x), rel=4 * EPS)
    mw = abs(x) + 1e-3
    assert K.mw_to_dbm(mw) == pytest.approx(R.mw_to_dbm(mw), rel=4 * EPS, abs=4 * EPS)
    arr = np.array([x, x / 2])
    np.testing.assert_allclose(K.dbm_to_mw(arr), R.dbm_to_mw(arr), rtol=4 * EPS)
    assert isinstance(K.dbm_to_mw(x), float) and isinstance(R.dbm_to_mw(x), float)


@given(st.sampled_from(["complex", "real"]), st.integers(1, 4), rngs)
def test_channel_from_normals(kind, d, rng):
    z = rng.normal(size=(2 if kind == "complex" else 1) * d * d)
    omega = rng.normal(size=(d, d))
    F, h2 = K.channel_from_normals(kind, z, omega)
    F_r, h2_r = R.channel_from_normals(kind, z, omega)
    assert F.shape == F_r.shape == ((2 * d if kind == "complex" else d), d)
    # Sums of d products: absolute round-off eps d |Omega| |Z|.
    assert max_err(F, F_r) <= 4 * d * EPS * np.max(np.abs(omega)) * np.max(np.abs(z)) * d
    assert h2 == pytest.approx(h2_r, rel=4 * z.size * EPS)


@given(
    st.floats(0, 2000),
    st.floats(0, 10),
    st.floats(1, 1000),
    st.floats(0.1, 10),
    st.floats(0.1, 10),
    st.floats(1, 2000),
    st.floats(1, 2000),
)
def test_snr_and_transmit_power(p, h2, gamma0, n0, bw, p_max, p_fixed):
    # Same formula, same operation order: bitwise equal.
    assert K.snr(p, h2, n0, bw) == R.snr(p, h2, n0, bw)
    for policy in ("fixed", "inversion"):
        assert K.transmit_power(policy, h2, gamma0, n0, bw, p_max, p_fixed) == R.transmit_power(
            policy, h2, gamma0, n0, bw, p_max, p_fixed
        )
    assert K.snr(1.0, 0.0, 0.0, 1.0) is not None  # 0/0 is NaN, not an exception
    np.testing.assert_equal(K.snr(1.0, 0.0, 0.0, 1.0), R.snr(1.0, 0.0, 0.0, 1.0))


@given(st.integers(0, 10**6), st.integers(1, 50))
def test_round_robin(k, m):
    assert K.round_robin(k, m) == R.round_robin(k, m) == k % m


@st.composite
def scheduler_case(draw):
    rng = draw(rngs)
    m = draw(st.integers(1, 8))
    # Small integer grids make ties and empty queues likely.
    queues = np.column_stack(
        [rng.integers(0, 4, m) * draw(st.sampled_from([1.0, 250.0])), rng.integers(0, 3, m), rng.integers(0, 3, m)]
    ).astype(float)
    beta = rng.integers(1, 4, m).astype(float)
    p_hat = rng.integers(0, 3, m) / 2.0
    eligible = rng.random(m) < 0.7
    gl = rng.uniform(0, 1, m)
    prm = dict(
        v=draw(st.floats(1, 2000)),
        psi_beta=draw(st.floats(0, 2)),
        psi_p=draw(st.floats(0, 2)),
        b_max=draw(st.floats(1, 1000)),
    )
    return queues, beta, p_hat, eligible, gl, prm


@given(scheduler_case(), st.integers(1, 5))
def test_control_aware_step(case, slots):
    queues, beta, p_hat, eligible, gl, prm = case
    qk, bk = queues, beta
    qr, br = queues, beta
    for _ in range(slots):  # a few slots in a row, feeding the queues back
        ck, qk, bk = K.control_aware_step(qk, bk, p_hat, eligible, gl, **prm)
        cr, qr, br = R.control_aware_step(qr, br, p_hat, eligible, gl, **prm)
        assert isinstance(ck, int) and ck == cr
        np.testing.assert_array_equal(qk, qr)  # same formulas, same order: bitwise
        np.testing.assert_array_equal(bk, br)


# ----------------------------------------------------------------------------------------------
# Memory layout: Fortran order and strided views give identical results
# ----------------------------------------------------------------------------------------------


def assert_same_for_layouts(fn, *arrays, **kwargs):
    """fn(*arrays) under C order, Fortran order and strided views; results must be bitwise equal."""
    variants = list(zip(*(layouts(a) for a in arrays), strict=True))
    results = [fn(*v, **kwargs) for v in variants]
    for res in results[1:]:
        for a, b in zip(
            res if isinstance(res, tuple) else (res,),
            results[0] if isinstance(results[0], tuple) else (results[0],),
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("impl", [K, R], ids=["kernels", "reference"])
def test_layouts(impl):
    rng = np.random.default_rng(0)
    F, S = rng.normal(size=(4, 2)), spd(rng, 2)
    assert_same_for_layouts(lambda f, s: impl.mmse(f, s, 660.0, 1.0), F, S)
    assert_same_for_layouts(lambda f, s: impl.mmse(f, s, 660.0, 1.0), rng.normal(size=(7, 4, 2)), S)
    assert_same_for_layouts(
        lambda f, s, p: impl.mmse(f, s, p, 1.0),
        rng.normal(size=(7, 4, 2)),
        np.array([spd(rng, 2) for _ in range(7)]),
        np.full(7, 100.0),
    )
    t = np.array([0.0, 2.0, 3.0, 7.0, 11.0])
    hyp = (1.3, 0.8, 17.0, 0.05)
    assert_same_for_layouts(lambda tt, yy: impl.gpr_predict(tt, yy, 12.0, *hyp), t, rng.normal(size=(5, 2)))
    tb = np.sort(rng.uniform(0, 50, (7, 5)), axis=1)
    assert_same_for_layouts(
        lambda tt, yy, tq: impl.gpr_predict(tt, yy, tq, *hyp), tb, rng.normal(size=(7, 5, 2)), tb[:, -1] + 1
    )
    assert_same_for_layouts(lambda a, b: impl.periodic_kernel(a, b, 1.3, 0.8, 17.0), t, t + 0.5)
    assert_same_for_layouts(lambda tt, yy: impl.gpr_log_marginal_likelihood_grad(tt, yy, *hyp), t, rng.normal(size=5))
    A = np.array([[1.0075, 1.0], [0.0075, 1.0]])
    B = np.array([[1.0], [1.0]])
    assert_same_for_layouts(impl.dare, A, B, np.eye(2), np.eye(1))
    assert_same_for_layouts(impl.lqr_gain, A, B, np.eye(2), np.eye(1))
    Ac = np.array([[0.5, 0.4], [-0.3, 0.8]])
    assert_same_for_layouts(impl.dlyap, Ac, spd(rng, 2))
    assert_same_for_layouts(impl.fit_gain, rng.normal(size=(20, 2)), rng.normal(size=(20, 1)))
    ug = [A, B, rng.normal(size=(1, 2)), spd(rng, 2), rng.normal(size=2), np.diag([0.2, 0.1]), 0.01 * np.eye(2)]
    assert_same_for_layouts(lambda *m: impl.upsilon_gamma(*m, 0.02 * np.eye(2), 0.1), *ug)
    batch = [np.broadcast_to(m, (7, *m.shape)).copy() for m in ug]
    batch[4] = rng.normal(size=(7, 2))
    assert_same_for_layouts(lambda *m: impl.upsilon_gamma(*m, 0.02 * np.eye(2), 0.1), *batch)
    y = np.cumsum(rng.normal(size=40))
    assert_same_for_layouts(lambda yy: impl.arima_fit(yy, (1, 1, 1)), y)
    assert_same_for_layouts(lambda yy: impl.arima_forecast(yy, (2, 0, 1)), y)
    assert_same_for_layouts(lambda z, om: impl.channel_from_normals("complex", z, om), rng.normal(size=8), spd(rng, 2))
    queues = np.array([[5.0, 1.0, 1.0], [3.0, 0.5, 2.0], [1.0, 0.0, 0.0]])
    assert_same_for_layouts(
        lambda q, b, p, g: impl.control_aware_step(q, b, p, [True, True, False], g),
        queues,
        [1.0, 2.0, 3.0],
        [0.5, 0.5, 0.5],
        [0.1, 0.2, 0.3],
    )


# ----------------------------------------------------------------------------------------------
# Errors: same class in both implementations, a ValueError, and the message names the parameter
# ----------------------------------------------------------------------------------------------

_rng = np.random.default_rng(1)
F42, S2 = _rng.normal(size=(4, 2)), np.eye(2)
F_B = _rng.normal(size=(7, 4, 2))
T5, Y52 = np.array([0.0, 2.0, 3.0, 7.0, 11.0]), _rng.normal(size=(5, 2))
T_B, Y_B = np.tile(T5, (7, 1)), _rng.normal(size=(7, 5, 2))
HYP = (1.3, 0.8, 17.0, 0.05)
A2 = np.array([[1.0075, 1.0], [0.0075, 1.0]])
B21 = np.array([[1.0], [1.0]])
I1, I2 = np.eye(1), np.eye(2)
UG = dict(A=A2, B=B21, Phi=np.array([[0.4, 0.9]]), Z=I2, x_hat=np.array([0.3, -0.7]), Psi=I2, V=0.1 * I2, W=I2)
Y40 = np.cumsum(_rng.normal(size=40))
QUEUES = np.array([[5.0, 1.0, 1.0], [3.0, 1.0, 1.0]])
CA = dict(queues=QUEUES, beta=[1.0, 2.0], p_hat=[0.5, 0.5], eligible=[True, True], gl=[0.1, 0.2])


def _nan(a, idx=(0, 0)):
    a = np.array(a, dtype=float)
    a[idx] = np.nan
    return a


def _inf(a, idx=(0, 0)):
    a = np.array(a, dtype=float)
    a[idx] = np.inf
    return a


def _ug(**over):
    args = {**UG, **over}
    return lambda m: m.upsilon_gamma(
        args["A"], args["B"], args["Phi"], args["Z"], args["x_hat"], args["Psi"], args["V"], args["W"], 0.1
    )


def _ca(**over):
    args = {**CA, **over}
    return lambda m: m.control_aware_step(**args)


# (id, call, exception class, regex the message must contain)
ERROR_CASES = [
    # mmse
    ("mmse-F-1d", lambda m: m.mmse(np.ones(3), S2, 1.0, 1.0), InvalidInputError, r"`F`"),
    ("mmse-F-4d", lambda m: m.mmse(np.ones((1, 1, 4, 2)), S2, 1.0, 1.0), InvalidInputError, r"`F`"),
    ("mmse-S-shape", lambda m: m.mmse(F42, np.eye(3), 1.0, 1.0), InvalidInputError, r"`S`"),
    ("mmse-S-nonsquare", lambda m: m.mmse(F42, np.ones((2, 3)), 1.0, 1.0), InvalidInputError, r"`S`"),
    ("mmse-S-3d-unbatched", lambda m: m.mmse(F42, np.ones((7, 2, 2)), 1.0, 1.0), InvalidInputError, r"`S`"),
    ("mmse-F-nan", lambda m: m.mmse(_nan(F42), S2, 1.0, 1.0), InvalidInputError, r"`F`"),
    ("mmse-S-inf", lambda m: m.mmse(F42, _inf(S2), 1.0, 1.0), InvalidInputError, r"`S`"),
    ("mmse-p-zero", lambda m: m.mmse(F42, S2, 0.0, 1.0), InvalidInputError, r"`p`"),
    ("mmse-p-negative", lambda m: m.mmse(F42, S2, -1.0, 1.0), InvalidInputError, r"`p`"),
    ("mmse-p-nan", lambda m: m.mmse(F42, S2, np.nan, 1.0), InvalidInputError, r"`p`"),
    ("mmse-n0-zero", lambda m: m.mmse(F42, S2, 1.0, 0.0), InvalidInputError, r"`n0`"),
    ("mmse-n0-negative", lambda m: m.mmse(F42, S2, 1.0, -2.0), InvalidInputError, r"`n0`"),
    ("mmse-S-asymmetric", lambda m: m.mmse(F42, [[1.0, 0.5], [0.0, 1.0]], 1.0, 1.0), InvalidInputError, r"`S`"),
    ("mmse-S-not-pd", lambda m: m.mmse(F42, np.diag([1.0, -1.0]), 1.0, 1.0), NotPositiveDefiniteError, r"`S`"),
    ("mmse-batch-S-size", lambda m: m.mmse(F_B, np.ones((3, 2, 2)), 1.0, 1.0), InvalidInputError, r"`S`"),
    ("mmse-batch-p-size", lambda m: m.mmse(F_B, S2, np.ones(3), 1.0), InvalidInputError, r"`p`"),
    (
        "mmse-batch-p-item",
        lambda m: m.mmse(F_B, S2, [1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0], 1.0),
        InvalidInputError,
        r"`p\[3\]`",
    ),
    (
        "mmse-batch-S-item-not-pd",
        lambda m: m.mmse(F_B, np.stack([I2, I2, np.diag([1.0, -1.0]), I2, I2, I2, I2]), 1.0, 1.0),
        NotPositiveDefiniteError,
        r"`S\[2\]`",
    ),
    # periodic_kernel
    ("kernel-h", lambda m: m.periodic_kernel(T5, T5, 0.0, 1.0, 1.0), InvalidInputError, r"`h`"),
    ("kernel-l", lambda m: m.periodic_kernel(T5, T5, 1.0, -1.0, 1.0), InvalidInputError, r"`l`"),
    ("kernel-s", lambda m: m.periodic_kernel(T5, T5, 1.0, 1.0, np.inf), InvalidInputError, r"`s`"),
    ("kernel-t1-nan", lambda m: m.periodic_kernel(_nan(T5, 0), T5, 1.0, 1.0, 1.0), InvalidInputError, r"`t1`"),
    ("kernel-t2-2d", lambda m: m.periodic_kernel(T5, np.ones((2, 2)), 1.0, 1.0, 1.0), InvalidInputError, r"`t2`"),
    # gpr_predict
    ("gpr-empty", lambda m: m.gpr_predict(np.zeros(0), np.zeros((0, 2)), 1.0, *HYP), InvalidInputError, r"`t_obs`"),
    ("gpr-rows", lambda m: m.gpr_predict(T5, Y52[:4], 12.0, *HYP), InvalidInputError, r"`y_obs`"),
    ("gpr-y-3d", lambda m: m.gpr_predict(T5, np.ones((5, 2, 1)), 12.0, *HYP), InvalidInputError, r"`y_obs`"),
    ("gpr-h", lambda m: m.gpr_predict(T5, Y52, 12.0, -1.3, 0.8, 17.0, 0.05), InvalidInputError, r"`h`"),
    ("gpr-l", lambda m: m.gpr_predict(T5, Y52, 12.0, 1.3, 0.0, 17.0, 0.05), InvalidInputError, r"`l`"),
    ("gpr-s", lambda m: m.gpr_predict(T5, Y52, 12.0, 1.3, 0.8, -17.0, 0.05), InvalidInputError, r"`s`"),
    ("gpr-noise", lambda m: m.gpr_predict(T5, Y52, 12.0, 1.3, 0.8, 17.0, -0.05), InvalidInputError, r"`noise`"),
    ("gpr-y-nan", lambda m: m.gpr_predict(T5, _nan(Y52), 12.0, *HYP), InvalidInputError, r"`y_obs`"),
    ("gpr-t-inf", lambda m: m.gpr_predict(_inf(T5, 1), Y52, 12.0, *HYP), InvalidInputError, r"`t_obs`"),
    ("gpr-tq-inf", lambda m: m.gpr_predict(T5, Y52, np.inf, *HYP), InvalidInputError, r"`t_query`"),
    ("gpr-tq-vector", lambda m: m.gpr_predict(T5, Y52, [1.0, 2.0], *HYP), InvalidInputError, r"`t_query`"),
    (
        "gpr-duplicate-times",
        lambda m: m.gpr_predict([1.0, 1.0], [[0.5], [0.7]], 2.0, 1.0, 1.0, 5.0, 0.0),
        NotPositiveDefiniteError,
        r"`K\(t_obs, t_obs\) \+ noise I`",
    ),
    ("gpr-t-0d", lambda m: m.gpr_predict(0.0, [[1.0]], 1.0, *HYP), InvalidInputError, r"`t_obs`"),
    ("gpr-batch-y-2d", lambda m: m.gpr_predict(T_B, Y_B[:, :, 0], 12.0, *HYP), InvalidInputError, r"`y_obs`"),
    ("gpr-batch-y-shape", lambda m: m.gpr_predict(T_B, Y_B[:3], 12.0, *HYP), InvalidInputError, r"`y_obs`"),
    ("gpr-batch-tq-size", lambda m: m.gpr_predict(T_B, Y_B, np.ones(3), *HYP), InvalidInputError, r"`t_query`"),
    ("gpr-batch-noise", lambda m: m.gpr_predict(T_B, Y_B, 12.0, 1.3, 0.8, 17.0, -1.0), InvalidInputError, r"`noise`"),
    ("gpr-batch-y-nan", lambda m: m.gpr_predict(T_B, _nan(Y_B, (2, 1, 0)), 12.0, *HYP), InvalidInputError, r"`y_obs`"),
    (
        "gpr-batch-item-not-pd",
        lambda m: m.gpr_predict(np.array([[0.0, 1.0], [1.0, 1.0]]), np.ones((2, 2, 1)), 2.0, 1.0, 1.0, 5.0, 0.0),
        NotPositiveDefiniteError,
        r"\[1\]",
    ),
    # gpr_log_marginal_likelihood(_grad)
    ("lml-length", lambda m: m.gpr_log_marginal_likelihood(T5, np.ones(4), *HYP), InvalidInputError, r"`y`"),
    ("lml-y-nan", lambda m: m.gpr_log_marginal_likelihood(T5, _nan(np.ones(5), 2), *HYP), InvalidInputError, r"`y`"),
    ("lml-y-2d", lambda m: m.gpr_log_marginal_likelihood(T5, Y52, *HYP), InvalidInputError, r"`y`"),
    (
        "lml-empty",
        lambda m: m.gpr_log_marginal_likelihood(np.zeros(0), np.zeros(0), *HYP),
        InvalidInputError,
        "`t_obs`",
    ),
    (
        "lml-l",
        lambda m: m.gpr_log_marginal_likelihood_grad(T5, np.ones(5), 1.0, -0.1, 5.0, 0.1),
        InvalidInputError,
        r"`l`",
    ),
    (
        "lml-noise",
        lambda m: m.gpr_log_marginal_likelihood_grad(T5, np.ones(5), 1.0, 1.0, 5.0, np.nan),
        InvalidInputError,
        r"`noise`",
    ),
    (
        "lml-not-pd",
        lambda m: m.gpr_log_marginal_likelihood([1.0, 1.0], [0.5, 0.7], 1.0, 1.0, 5.0, 0.0),
        NotPositiveDefiniteError,
        r"`K\(t_obs, t_obs\) \+ noise I`",
    ),
    # dare / lqr_gain
    ("dare-A-nonsquare", lambda m: m.dare(np.ones((2, 3)), B21, I2, I1), InvalidInputError, r"`A`"),
    ("dare-A-1d", lambda m: m.dare(np.ones(2), B21, I2, I1), InvalidInputError, r"`A`"),
    ("dare-A-nan", lambda m: m.dare(_nan(A2), B21, I2, I1), InvalidInputError, r"`A`"),
    ("dare-B-rows", lambda m: m.dare(A2, np.ones((3, 1)), I2, I1), InvalidInputError, r"`B`"),
    ("dare-B-inf", lambda m: m.dare(A2, _inf(B21), I2, I1), InvalidInputError, r"`B`"),
    ("dare-Q-shape", lambda m: m.dare(A2, B21, np.eye(3), I1), InvalidInputError, r"`Q`"),
    ("dare-R-shape", lambda m: m.dare(A2, B21, I2, I2), InvalidInputError, r"`R`"),
    ("dare-Q-asymmetric", lambda m: m.dare(A2, B21, [[1.0, 0.5], [0.0, 1.0]], I1), InvalidInputError, r"`Q`"),
    ("dare-Q-not-psd", lambda m: m.dare(A2, B21, np.diag([1.0, -1.0]), I1), InvalidInputError, r"`Q`"),
    ("dare-R-not-pd", lambda m: m.dare(A2, B21, I2, [[-1.0]]), NotPositiveDefiniteError, r"`R`"),
    ("dare-R-zero", lambda m: m.dare(A2, B21, I2, 0.0), NotPositiveDefiniteError, r"`R`"),
    (
        "dare-unstabilizable",
        lambda m: m.dare(np.diag([2.0, 0.5]), [[0.0], [1.0]], I2, I1),
        NoStabilizingSolutionError,
        r"stabilizing solution",
    ),
    (
        "dare-no-stabilizing-marginal",
        lambda m: m.dare([[1.0]], [[1.0]], [[0.0]], I1),
        NoStabilizingSolutionError,
        r"stabilizing solution",
    ),
    (
        "lqr-unstabilizable",
        lambda m: m.lqr_gain(np.diag([2.0, 0.5]), [[0.0], [1.0]], I2, I1),
        NoStabilizingSolutionError,
        r"stabilizing solution",
    ),
    ("lqr-R-shape", lambda m: m.lqr_gain(A2, B21, I2, I2), InvalidInputError, r"`R`"),
    # dlyap
    ("dlyap-Ac-nonsquare", lambda m: m.dlyap(np.ones((2, 3)), I2), InvalidInputError, r"`Ac`"),
    ("dlyap-Ac-empty", lambda m: m.dlyap(np.ones((0, 0)), np.ones((0, 0))), InvalidInputError, r"`Ac`"),
    ("dlyap-Qz-shape", lambda m: m.dlyap(0.5 * I2, np.eye(3)), InvalidInputError, r"`Qz`"),
    ("dlyap-Ac-nan", lambda m: m.dlyap(_nan(0.5 * I2), I2), InvalidInputError, r"`Ac`"),
    ("dlyap-Qz-inf", lambda m: m.dlyap(0.5 * I2, _inf(I2)), InvalidInputError, r"`Qz`"),
    ("dlyap-unstable", lambda m: m.dlyap(np.diag([1.01, 0.2]), I2), NotSchurStableError, r"`Ac`"),
    ("dlyap-marginal", lambda m: m.dlyap(I2, I2), NotSchurStableError, r"`Ac`"),
    ("dlyap-rotation", lambda m: m.dlyap([[0.0, -1.0], [1.0, 0.0]], I2), NotSchurStableError, r"`Ac`"),
    # fit_gain
    ("fit-rows", lambda m: m.fit_gain(np.ones((5, 2)), np.ones((4, 1))), InvalidInputError, r"`U`"),
    ("fit-too-few", lambda m: m.fit_gain(np.ones((1, 2)), np.ones((1, 1))), InvalidInputError, r"`X`"),
    ("fit-X-nan", lambda m: m.fit_gain(_nan(np.eye(3)[:, :2]), np.ones(3)), InvalidInputError, r"`X`"),
    ("fit-U-inf", lambda m: m.fit_gain(np.eye(3)[:, :2], _inf(np.ones(3), 1)), InvalidInputError, r"`U`"),
    ("fit-X-1d", lambda m: m.fit_gain(np.ones(3), np.ones(3)), InvalidInputError, r"`X`"),
    (
        "fit-singular",
        lambda m: m.fit_gain(np.column_stack([np.arange(5.0), 2 * np.arange(5.0)]), np.ones(5)),
        SingularMatrixError,
        r"`X\^T X`",
    ),
    # upsilon_gamma
    ("ug-A-nonsquare", _ug(A=np.ones((2, 3))), InvalidInputError, r"`(A|B)`"),
    ("ug-Phi-shape", _ug(Phi=np.ones((2, 2))), InvalidInputError, r"`Phi`"),
    ("ug-Z-shape", _ug(Z=np.eye(3)), InvalidInputError, r"`Z`"),
    ("ug-W-1d", _ug(W=np.ones(2)), InvalidInputError, r"`W`"),
    ("ug-x-length", _ug(x_hat=np.ones(3)), InvalidInputError, r"`x_hat`"),
    ("ug-Psi-nan", _ug(Psi=_nan(I2)), InvalidInputError, r"`Psi`"),
    ("ug-x-inf", _ug(x_hat=_inf(np.ones(2), 0)), InvalidInputError, r"`x_hat`"),
    ("ug-x-0d", _ug(x_hat=1.0), InvalidInputError, r"`x_hat`"),
    ("ug-x-3d", _ug(x_hat=np.ones((7, 2, 1))), InvalidInputError, r"`x_hat`"),
    ("ug-batch-A-size", _ug(x_hat=np.ones((7, 2)), A=np.ones((3, 2, 2))), InvalidInputError, r"`A`"),
    ("ug-batch-V-nan", _ug(x_hat=np.ones((7, 2)), V=_nan(np.ones((7, 2, 2)), (3, 0, 1))), InvalidInputError, "`V`"),
    # arima
    ("arima-short", lambda m: m.arima_fit(np.ones(3), (1, 0, 1)), InvalidInputError, r"`y`"),
    ("arima-y-nan", lambda m: m.arima_fit(_nan(Y40, 5), (1, 0, 1)), InvalidInputError, r"`y`"),
    ("arima-y-2d", lambda m: m.arima_fit(Y40.reshape(20, 2), (1, 0, 1)), InvalidInputError, r"`y`"),
    ("arima-order-negative", lambda m: m.arima_fit(Y40, (1, -1, 1)), InvalidInputError, r"`order`"),
    ("arima-order-length", lambda m: m.arima_fit(Y40, (1, 1)), InvalidInputError, r"`order`"),
    ("arima-order-type", lambda m: m.arima_fit(Y40, "abc"), InvalidInputError, r"`order`"),
    ("arima-init-length", lambda m: m.arima_fit(Y40, (1, 0, 1), [0.0, 0.1]), InvalidInputError, r"`init`"),
    ("forecast-short", lambda m: m.arima_forecast(np.ones(4), (1, 1, 1)), InvalidInputError, r"`y`"),
    ("forecast-params-length", lambda m: m.arima_forecast(Y40, (1, 0, 1), [0.0]), InvalidInputError, r"`params`"),
    (
        "forecast-params-nan",
        lambda m: m.arima_forecast(Y40, (1, 0, 1), [0.0, np.nan, 0.0]),
        InvalidInputError,
        r"`params`",
    ),
    # channel, power, round robin
    ("channel-kind", lambda m: m.channel_from_normals("rician", np.ones(8), I2), InvalidInputError, r"`channel`"),
    ("channel-z-count", lambda m: m.channel_from_normals("complex", np.ones(4), I2), InvalidInputError, r"`z`"),
    ("channel-z-count-real", lambda m: m.channel_from_normals("real", np.ones(8), I2), InvalidInputError, r"`z`"),
    (
        "channel-omega-shape",
        lambda m: m.channel_from_normals("real", np.ones(4), np.ones((2, 3))),
        InvalidInputError,
        "`omega`",
    ),
    ("power-kind", lambda m: m.transmit_power("waterfilling", 1.0, 100.0), InvalidInputError, r"`power`"),
    ("rr-zero-systems", lambda m: m.round_robin(3, 0), InvalidInputError, r"`num_systems`"),
    # control_aware_step
    ("ca-queues-cols", _ca(queues=np.ones((2, 2))), InvalidInputError, r"`queues`"),
    ("ca-queues-1d", _ca(queues=np.ones(6)), InvalidInputError, r"`queues`"),
    ("ca-beta-length", _ca(beta=[1.0]), InvalidInputError, r"`beta`"),
    ("ca-p-hat-nan", _ca(p_hat=[np.nan, 0.5]), InvalidInputError, r"`p_hat`"),
    ("ca-gl-inf", _ca(gl=[0.1, np.inf]), InvalidInputError, r"`gl`"),
    ("ca-eligible-length", _ca(eligible=[True]), InvalidInputError, r"`eligible`"),
    ("ca-v-zero", _ca(v=0.0), InvalidInputError, r"`v`"),
    ("ca-psi-beta-negative", _ca(psi_beta=-1.0), InvalidInputError, r"`psi_beta`"),
    ("ca-psi-p-nan", _ca(psi_p=np.nan), InvalidInputError, r"`psi_p`"),
    ("ca-b-max-zero", _ca(b_max=0.0), InvalidInputError, r"`b_max`"),
    ("ca-b-max-below-one", _ca(b_max=0.5), InvalidInputError, r"`b_max`"),
    ("ca-queues-nan", _ca(queues=_nan(QUEUES)), InvalidInputError, r"`queues`"),
]

# Cases where the Rust kernels (or their Python wrappers) do not meet the contract; each is a
# finding reported to the lead, kept as a strict xfail so that the fix is noticed.
KERNEL_XFAIL: dict[str, str] = {}


def _cases():
    for case_id, call, exc, pattern in ERROR_CASES:
        for impl_name, impl in (("kernels", K), ("reference", R)):
            marks = []
            if impl_name == "kernels" and case_id in KERNEL_XFAIL:
                marks = [pytest.mark.xfail(strict=True, reason=KERNEL_XFAIL[case_id])]
            yield pytest.param(impl, call, exc, pattern, id=f"{impl_name}-{case_id}", marks=marks)


@pytest.mark.parametrize("impl, call, exc, pattern", list(_cases()))
def test_errors(impl, call, exc, pattern):
    with pytest.raises(exc, match=pattern) as info:
        call(impl)
    assert isinstance(info.value, ValueError)
    assert isinstance(info.value, TailwncsError)


@pytest.mark.parametrize(
    "impl",
    [
        pytest.param(K, id="kernels"),
        pytest.param(R, id="reference"),
    ],
)
def test_unknown_names_are_unknown_component_errors(impl):
    with pytest.raises(UnknownComponentError, match="`channel`"):
        impl.channel_from_normals("rician", np.ones(8), I2)
    with pytest.raises(UnknownComponentError, match="`power`"):
        impl.transmit_power("waterfilling", 1.0, 100.0)


@pytest.mark.parametrize(
    "A, B, Q",
    [
        ([[2.0]], [[1.0]], [[0.0]]),
        ([[1.5, 0.0], [0.0, 0.5]], [[1.0], [1.0]], [[0.0, 0.0], [0.0, 1.0]]),
        ([[1.2, 1.0], [0.0, 0.7]], [[0.0], [1.0]], [[0.0, 0.0], [0.0, 1.0]]),
    ],
)
@pytest.mark.parametrize(
    "impl",
    [
        pytest.param(K, id="kernels"),
        pytest.param(R, id="reference"),
    ],
)
def test_dare_with_undetectable_unstable_mode(impl, A, B, Q):
    P = impl.dare(A, B, Q, 1.0)
    Ps = sla.solve_discrete_are(np.array(A), np.array(B), np.array(Q), np.eye(1))
    assert max_err(P, Ps) <= 1e-12 * np.linalg.norm(Ps)


def _collinear_cases():
    for ratio in (0.1, 0.3, 1 / 3, 0.7, 1.1, 3.0, 1e-6, 1e6):
        yield pytest.param(K, ratio, id=f"kernels-{ratio:.3g}")
        yield pytest.param(R, ratio, id=f"reference-{ratio:.3g}")


@pytest.mark.parametrize("impl, ratio", list(_collinear_cases()))
def test_fit_gain_rejects_exactly_collinear_states(impl, ratio):
    t = np.linspace(-1.0, 1.0, 20)
    with pytest.raises(SingularMatrixError, match=r"`X\^T X`"):
        impl.fit_gain(np.column_stack([t, ratio * t]), -0.5 * t)
