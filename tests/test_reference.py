"""The numpy reference (tailwncs.reference) against closed forms, scipy and independent formulas.

Tolerances are statements about the numerics: a backward-stable dense solve has a forward error of
a small multiple of ``eps * cond``, so comparisons are made relative to the norm of the quantity
and scaled by the relevant condition number; fixed constants (64 eps, ...) leave a margin of an
order of magnitude over what was observed, never more.
"""

from __future__ import annotations

import importlib.util
import inspect
import math

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.stats
from hypothesis import assume, given
from hypothesis import strategies as st

import tailwncs.kernels as kernels
import tailwncs.reference as ref
from tailwncs.errors import NoStabilizingSolutionError, NotSchurStableError, SingularMatrixError
from tailwncs.reference import arima as ref_arima
from tailwncs.reference.policy import offline_gain, policy_action

EPS = float(np.finfo(np.float64).eps)
seeds = st.integers(0, 2**32 - 1)


def mountain_car(alpha: float = 0.0025, b: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    return np.array([[1 + alpha * b, 1.0], [alpha * b, 1.0]]), np.array([[1.0], [1.0]])


def max_err(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)), initial=0.0))


def pbh_distance(A: np.ndarray, B: np.ndarray) -> float:
    """Smallest sigma_min([A - lambda I, B]) over the eigenvalues with |lambda| >= 0.99 (PBH test)."""
    d = A.shape[0]
    dists = [
        np.linalg.svd(np.hstack([A - lam * np.eye(d), B]), compute_uv=False)[-1]
        for lam in np.linalg.eigvals(A)
        if abs(lam) >= 0.99
    ]
    return float(min(dists, default=np.inf))


@st.composite
def stabilizable(draw):
    """Random (A, B) with spectral radius in [0.3, 1.5], 0.05 away from uncontrollable (PBH)."""
    rng = np.random.default_rng(draw(seeds))
    d = draw(st.integers(1, 4))
    n = draw(st.integers(1, d))
    A = rng.normal(size=(d, d))
    A *= draw(st.floats(0.3, 1.5)) / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-3)
    B = rng.normal(size=(d, n))
    assume(pbh_distance(A, B) >= 0.05)
    return A, B


def closed_loop_sep(A, B, P, R) -> float:
    """||L^-1|| for L(X) = X - Ac^T X Ac, the sensitivity of the DARE at its stabilizing solution."""
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    Ac = A - B @ K
    d = A.shape[0]
    return float(np.linalg.norm(np.linalg.inv(np.eye(d * d) - np.kron(Ac.T, Ac.T)), 2))


# ----------------------------------------------------------------------------------------------
# Public surface
# ----------------------------------------------------------------------------------------------


def test_same_names_and_signatures_as_kernels():
    assert sorted(ref.__all__) == sorted(kernels.__all__)
    for name in kernels.__all__:
        ks = inspect.signature(getattr(kernels, name))
        rs = inspect.signature(getattr(ref, name))
        assert [(p.name, p.default, p.kind) for p in ks.parameters.values()] == [
            (p.name, p.default, p.kind) for p in rs.parameters.values()
        ], name


def test_simulate_is_imported_lazily():
    with pytest.raises(AttributeError):
        _ = ref.no_such_function
    if importlib.util.find_spec("tailwncs.reference.sim") is None:
        with pytest.raises(ImportError):
            _ = ref.simulate
    else:
        assert callable(ref.simulate)


# ----------------------------------------------------------------------------------------------
# DARE, LQR, Lyapunov
# ----------------------------------------------------------------------------------------------


@given(stabilizable(), st.booleans())
def test_dare_matches_scipy(ab, random_r):
    A, B = ab
    d, n = B.shape
    Q = np.eye(d)
    R = np.eye(n)
    if random_r:
        M = np.random.default_rng(d + 10 * n).normal(size=(n, n))
        R = M @ M.T + 0.5 * np.eye(n)
    P = ref.dare(A, B, Q, R)
    Ps = sla.solve_discrete_are(A, B, Q, R)
    scale = np.linalg.norm(A) ** 2 * np.linalg.norm(Ps) + np.linalg.norm(Q)
    # Forward error of a backward-stable DARE solver: eps times the condition (1/sep) times the
    # scale, with a constant covering both solvers' O(d^3) rounding (scipy's QZ is not exact either).
    assert max_err(P, Ps) <= 1024 * EPS * closed_loop_sep(A, B, Ps, R) * scale


@given(stabilizable())
def test_dare_residual_and_stabilizing(ab):
    A, B = ab
    d, n = B.shape
    Q, R = np.eye(d), np.eye(n)
    P = ref.dare(A, B, Q, R)
    gain = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    residual = A.T @ P @ A - A.T @ P @ B @ gain + Q - P
    assert max_err(residual, 0) <= 64 * EPS * (np.linalg.norm(A) ** 2 * np.linalg.norm(P) + np.linalg.norm(Q))
    assert np.max(np.abs(np.linalg.eigvals(A - B @ gain))) < 1
    np.testing.assert_array_equal(P, P.T)
    assert np.min(np.linalg.eigvalsh(P)) > 0  # Q = I > 0 makes P positive definite


def test_dare_mountain_car_and_lqr_gain():
    A, B = mountain_car()
    Q, R = np.eye(2), np.eye(1)
    P = ref.dare(A, B, Q, R)
    Ps = sla.solve_discrete_are(A, B, Q, R)
    assert max_err(P, Ps) <= 1e-12 * np.linalg.norm(Ps)
    K = ref.lqr_gain(A, B, Q, R)
    Ks = np.linalg.solve(R + B.T @ Ps @ B, B.T @ Ps @ A)
    assert K.shape == (1, 2)
    assert max_err(K, Ks) <= 1e-12 * np.linalg.norm(Ks)
    assert ref.lqr_gain(A, B, Q, 1.0).shape == (1, 2)  # scalar R is a 1 x 1 matrix


# (A, B, Q) with an unstable mode that Q does not see: (A, Q) is not detectable, yet a stabilizing
# solution exists (and is not the one the Riccati recursion from P = Q would converge to).
UNDETECTABLE = [
    ([[2.0]], [[1.0]], [[0.0]]),  # P = 0 solves the DARE but does not stabilize; P = 3 (K = 1.5) does
    ([[1.5, 0.0], [0.0, 0.5]], [[1.0], [1.0]], [[0.0, 0.0], [0.0, 1.0]]),
    ([[1.2, 1.0], [0.0, 0.7]], [[0.0], [1.0]], [[0.0, 0.0], [0.0, 1.0]]),
]


@pytest.mark.parametrize("A, B, Q", UNDETECTABLE)
def test_dare_without_detectability_finds_the_stabilizing_solution(A, B, Q):
    A, B, Q = np.array(A), np.array(B), np.array(Q)
    P = ref.dare(A, B, Q, [[1.0]])
    Ps = sla.solve_discrete_are(A, B, Q, np.eye(1))
    assert max_err(P, Ps) <= 1e-12 * np.linalg.norm(Ps)
    gain = np.linalg.solve(1.0 + B.T @ P @ B, B.T @ P @ A)
    assert np.max(np.abs(np.linalg.eigvals(A - B @ gain))) < 1
    if A.shape == (1, 1):
        assert max_err(P, [[3.0]]) <= 1e-12 * 3


@pytest.mark.parametrize(
    "A, B, Q",
    [
        ([[2.0, 0.0], [0.0, 0.5]], [[0.0], [1.0]], np.eye(2)),  # unstable mode 2 not reachable
        ([[1.0]], [[0.0]], [[1.0]]),  # marginal mode, no input
        ([[1.0]], [[1.0]], [[0.0]]),  # the only solution P = 0 leaves the mode at 1: not stabilizing
    ],
)
def test_dare_without_stabilizing_solution(A, B, Q):
    with pytest.raises(NoStabilizingSolutionError):
        ref.dare(A, B, Q, [[1.0]])


@st.composite
def schur_stable(draw):
    rng = np.random.default_rng(draw(seeds))
    d = draw(st.integers(1, 5))
    Ac = rng.normal(size=(d, d))
    rho = np.max(np.abs(np.linalg.eigvals(Ac)))
    if rho > 0:
        Ac *= draw(st.floats(0.0, 0.95)) / rho
    M = rng.normal(size=(d, d))
    return Ac, M @ M.T + 0.1 * np.eye(d)


def lyapunov_cond(Ac) -> float:
    d = Ac.shape[0]
    return float(np.linalg.cond(np.eye(d * d) - np.kron(Ac.T, Ac.T)))


@given(schur_stable())
def test_dlyap_matches_scipy_and_residual(case):
    Ac, Qz = case
    Z = ref.dlyap(Ac, Qz)
    # scipy: solve_discrete_lyapunov(a, q) solves a X a^H - X + q = 0, so a = Ac^T.
    Zs = sla.solve_discrete_lyapunov(Ac.T, Qz)
    assert max_err(Z, Zs) <= 64 * EPS * lyapunov_cond(Ac) * np.linalg.norm(Zs)
    residual = Ac.T @ Z @ Ac - Z + Qz
    assert max_err(residual, 0) <= 64 * EPS * (np.linalg.norm(Ac) ** 2 + 1) * np.linalg.norm(Z)


@pytest.mark.parametrize(
    "Ac",
    [np.eye(2), [[1.01, 0.0], [0.0, 0.2]], [[0.0, -1.0], [1.0, 0.0]], [[0.5, 3.0], [-0.6, 0.5]]],
)
def test_dlyap_rejects_non_schur(Ac):
    with pytest.raises(NotSchurStableError, match="`Ac`"):
        ref.dlyap(Ac, np.eye(2))


def test_fit_gain_recovers_linear_policy_and_matches_normal_equations():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(20, 3))
    Phi = rng.normal(size=(2, 3))
    np.testing.assert_allclose(ref.fit_gain(X, -X @ Phi.T), Phi, rtol=0, atol=64 * EPS * np.linalg.cond(X) * 3)
    U = -X @ Phi.T + 0.1 * rng.normal(size=(20, 2))
    normal = -np.linalg.solve(X.T @ X, X.T @ U).T
    assert max_err(ref.fit_gain(X, U), normal) <= 64 * EPS * np.linalg.cond(X) ** 2 * np.linalg.norm(normal)
    assert ref.fit_gain(X, U[:, 0]).shape == (1, 3)  # U of shape (n,) is one action dimension
    # Invariant to the units of the states: columns scaled by 1e-9 and 1e12 are badly scaled, not singular.
    D = np.diag([1e-9, 1.0, 1e12])
    scaled = ref.fit_gain(X @ D, U) @ D
    assert max_err(scaled, ref.fit_gain(X, U)) <= 64 * EPS * np.linalg.cond(X) ** 2 * np.linalg.norm(normal)
    with pytest.raises(SingularMatrixError):
        ref.fit_gain(np.column_stack([X[:, 0], 2 * X[:, 0]]), U)


def test_upsilon_gamma_scalar_closed_form():
    a, b, phi, z, x, psi, v, w, zeta = 1.2, 0.7, 0.9, 2.0, -0.4, 0.3, 0.05, 0.02, 0.1
    ups, gam = ref.upsilon_gamma(a, b, phi, z, [x], psi, v, w, zeta)
    bphi = b * phi
    assert ups == pytest.approx(bphi**2 * z * (psi - v), rel=1e-14)
    expected = (a - bphi - zeta) ** 2 * z * x**2 + bphi**2 * z * psi + (a * a * z - zeta * z) * psi + z * w
    assert gam == pytest.approx(expected, rel=1e-14)


def test_upsilon_gamma_properties():
    rng = np.random.default_rng(4)
    A, B = mountain_car()
    Phi = rng.normal(size=(1, 2))
    M = rng.normal(size=(2, 2))
    Z, Psi = M @ M.T + np.eye(2), np.diag([0.3, 0.2])
    x = rng.normal(size=2)
    ups, gam = ref.upsilon_gamma(A, B, Phi, Z, x, Psi, Psi, 0.02 * np.eye(2), 0.1)
    assert ups == pytest.approx(0, abs=1e-15)  # V = Psi: transmitting gains nothing
    # Gamma is quadratic in x with Hessian 2 E^T Z E, E = A - B Phi - zeta I.
    E = A - B @ Phi - 0.1 * np.eye(2)
    g0 = ref.upsilon_gamma(A, B, Phi, Z, np.zeros(2), Psi, Psi, 0.02 * np.eye(2), 0.1)[1]
    assert gam - g0 == pytest.approx(x @ E.T @ Z @ E @ x, rel=1e-12)


@pytest.mark.parametrize(
    "ups, gam, expected",
    [(2.0, 1.0, 0.5), (2.0, 5.0, 1.0), (2.0, -1.0, 0.0), (0.0, 1.0, 1.0), (-1.0, -1.0, 0.0), (0.0, 0.0, 0.0)],
)
def test_g_l_cases(ups, gam, expected):
    assert ref.g_l(ups, gam) == expected


# ----------------------------------------------------------------------------------------------
# MMSE
# ----------------------------------------------------------------------------------------------


@st.composite
def mmse_case(draw):
    rng = np.random.default_rng(draw(seeds))
    d = draw(st.integers(1, 4))
    r = draw(st.sampled_from([d, 2 * d, draw(st.integers(1, 6))]))
    F = rng.normal(size=(r, d)) * draw(st.floats(0.1, 3.0))
    M = rng.normal(size=(d, d))
    S = M @ M.T + draw(st.floats(0.05, 1.0)) * np.eye(d)
    return F, 0.5 * (S + S.T), 10 ** draw(st.floats(-2, 3)), 10 ** draw(st.floats(-1, 1))


def mmse_kappa(F, S, p, n0) -> float:
    """Condition number bounding the forward error of both the eq. 4-5 form and the information form."""
    inner = p * F @ S @ F.T + n0 * np.eye(F.shape[0])
    info = np.linalg.inv(S) + p / n0 * F.T @ F
    return max(np.linalg.cond(inner), np.linalg.cond(info)) * np.linalg.cond(S)


@given(mmse_case())
def test_mmse_eq45_equals_information_form(case):
    F, S, p, n0 = case
    G, V = ref.mmse(F, S, p, n0)
    V_info = np.linalg.inv(np.linalg.inv(S) + p / n0 * F.T @ F)
    G_info = math.sqrt(p) / n0 * V_info @ F.T
    kappa = mmse_kappa(F, S, p, n0)
    assert G.shape == (F.shape[1], F.shape[0]) and V.shape == S.shape
    assert max_err(G, G_info) <= 64 * EPS * kappa * np.linalg.norm(G_info)
    assert max_err(V, V_info) <= 64 * EPS * kappa * np.linalg.norm(S)
    # V is a covariance no larger than the prior S.
    assert max_err(V, V.T) <= 64 * EPS * kappa * np.linalg.norm(S)
    assert np.min(np.linalg.eigvalsh(S - 0.5 * (V + V.T))) >= -64 * EPS * kappa * np.linalg.norm(S)


def test_mmse_scalar_closed_form():
    # D = r = 1: G = sqrt(p) s f / (p f^2 s + n0), V = s n0 / (p f^2 s + n0).
    f, s, p, n0 = 0.8, 1.5, 4.0, 0.5
    G, V = ref.mmse([[f]], [[s]], p, n0)
    assert G[0, 0] == pytest.approx(math.sqrt(p) * s * f / (p * f * f * s + n0), rel=1e-15)
    assert V[0, 0] == pytest.approx(s * n0 / (p * f * f * s + n0), rel=1e-14)


# ----------------------------------------------------------------------------------------------
# GPR
# ----------------------------------------------------------------------------------------------


@st.composite
def gpr_case(draw):
    rng = np.random.default_rng(draw(seeds))
    n = draw(st.integers(1, 14))
    t = np.sort(rng.choice(100, size=n, replace=False)).astype(float) + draw(st.floats(0, 1))
    hyp = (draw(st.floats(0.3, 3)), draw(st.floats(0.3, 3)), draw(st.floats(2, 40)), 10 ** draw(st.floats(-3, 0)))
    y = rng.normal(size=(n, draw(st.integers(1, 3)))) * draw(st.floats(0.1, 5))
    tq = float(t[-1] + draw(st.integers(1, 5)))
    return t, y, tq, hyp


def test_periodic_kernel_closed_form():
    h, l, s = 1.3, 0.8, 17.0
    R = ref.periodic_kernel([0.0, 3.0], [0.0, 17.0, 8.5], h, l, s)
    assert R.shape == (2, 3)
    assert R[0, 0] == R[0, 1] == h * h  # zero lag and a full period
    assert R[0, 2] == pytest.approx(h * h * math.exp(-2 / l**2), rel=1e-15)  # half a period: sin^2 = 1
    assert R[1, 0] == pytest.approx(h * h * math.exp(-2 / l**2 * math.sin(math.pi * 3 / s) ** 2), rel=1e-15)


@given(gpr_case())
def test_gpr_predict_equals_joint_gaussian_conditioning(case):
    """Conditioning the joint Gaussian of (y, g(k)) through the inverse of its covariance C:
    var = 1 / (C^-1)_qq and mean = -(C^-1)_q,obs y / (C^-1)_qq."""
    t, y, tq, (h, l, s, noise) = case
    mean, var = ref.gpr_predict(t, y, tq, h, l, s, noise)
    ts = np.append(t, tq)
    C = ref.periodic_kernel(ts, ts, h, l, s) + noise * np.diag(np.append(np.ones(t.size), 0.0))
    Ci = np.linalg.inv(C)
    K = C[:-1, :-1]
    cond = np.linalg.cond(C)
    assert mean.shape == (y.shape[1],) and isinstance(var, float)
    expected_var = 1.0 / Ci[-1, -1]
    assert abs(var - max(expected_var, 0.0)) <= 64 * EPS * cond * h * h
    expected_mean = -(Ci[-1, :-1] @ y) / Ci[-1, -1]
    alpha = np.linalg.solve(K, y)
    assert max_err(mean, expected_mean) <= 64 * EPS * cond * h * h * np.linalg.norm(alpha)


def test_gpr_interpolates_without_noise():
    t = np.array([0.0, 2.0, 5.0, 7.0])
    y = np.array([[0.3, -1.0], [0.1, 0.4], [-0.2, 0.0], [0.5, 0.2]])
    mean, var = ref.gpr_predict(t, y, 5.0, 1.0, 1.0, 13.0, 0.0)
    np.testing.assert_allclose(mean, y[2], rtol=0, atol=1e-10)
    assert 0.0 <= var <= 1e-10
    # Far from the data (in phase) the posterior reverts to the prior.
    _, var_far = ref.gpr_predict([0.0], [[1.0]], 6.5, 1.0, 0.3, 13.0, 0.1)
    assert var_far == pytest.approx(1.0 - math.exp(-2 / 0.09) ** 2 / 1.1, rel=1e-12)


@given(gpr_case())
def test_lml_matches_dense_cholesky_and_scipy_logpdf(case):
    t, y, _, (h, l, s, noise) = case
    yv = y[:, 0]
    n = t.size
    K = ref.periodic_kernel(t, t, h, l, s) + noise * np.eye(n)
    lml = ref.gpr_log_marginal_likelihood(t, yv, h, l, s, noise)
    c, lower = sla.cho_factor(K, lower=True)
    quad = float(yv @ sla.cho_solve((c, lower), yv))
    logdet = 2 * float(np.sum(np.log(np.diag(c))))
    expected = -0.5 * quad - 0.5 * logdet - 0.5 * n * math.log(2 * math.pi)
    assert abs(lml - expected) <= 64 * EPS * np.linalg.cond(K) * (abs(quad) + abs(logdet) + n)
    # scipy.stats goes through an eigendecomposition and is less accurate (errors of 4e-13 on
    # |lml| ~ 9 were seen, where 50-digit arithmetic agrees with the reference to 1e-15).
    logpdf = scipy.stats.multivariate_normal(mean=np.zeros(n), cov=K).logpdf(yv)
    assert abs(lml - logpdf) <= 1e-10 * np.linalg.cond(K) * (abs(quad) + abs(logdet) + n)


@given(gpr_case())
def test_lml_gradient_matches_finite_differences(case):
    t, y, _, hyp = case
    hyp = np.array(hyp)
    yv = y[:, 0]
    lml, grad = ref.gpr_log_marginal_likelihood_grad(t, yv, *hyp)
    h, l, s, noise = hyp
    n = t.size
    # Steps of 1e-3 of each parameter's natural scale (s^2 / (pi tau_max) for s: the phase of
    # sin(pi tau / s) moves by 1e-3), and small enough to move K by at most 1e-3 noise entrywise
    # (K's eigenvalues are >= noise), from the bounds |dK/dh| <= 2h, |dK/dl| <= 4 h^2 / l^3,
    # |dK/ds| <= h^2 (2/l^2) pi tau_max / s^2 and dK/dnoise = I.
    tau = max(float(t[-1] - t[0]), 1.0)
    natural = [h, l, min(s, s * s / (math.pi * tau)), noise]
    bounds = [2 * h, 4 * h * h / l**3, h * h * (2 / l**2) * math.pi * tau / s**2, 1.0]
    cond = np.linalg.cond(ref.periodic_kernel(t, t, h, l, s) + noise * np.eye(n))
    for k in range(4):
        step = 1e-3 * min(natural[k], noise / bounds[k])

        def f(delta, k=k, step=step):
            shifted = hyp.copy()
            shifted[k] += delta * step
            return ref.gpr_log_marginal_likelihood(t, yv, *shifted)

        # Fourth-order central differences: the truncation error is (1e-3 n)^4-small relative to the
        # variation of the LML over a step; round-off is eps cond (|lml| + n) / step.
        fd = (-f(2) + 8 * f(1) - 8 * f(-1) + f(-2)) / (12 * step)
        assert abs(fd - grad[k]) <= 1e-8 * (1 + abs(grad[k])) + 100 * EPS * cond * (abs(lml) + n) / step, k


# ----------------------------------------------------------------------------------------------
# ARIMA
# ----------------------------------------------------------------------------------------------


def simulate_arma(n, c, phi, theta, sigma, seed):
    rng = np.random.default_rng(seed)
    e = sigma * rng.normal(size=n + 200)
    y = np.zeros(n + 200)
    for t in range(1, n + 200):
        y[t] = c + phi * y[t - 1] + e[t] + theta * e[t - 1]
    return y[200:]


def test_arima_recovers_arma11_parameters():
    c, phi, theta = 0.2, 0.6, 0.3
    y = simulate_arma(4000, c, phi, theta, 0.5, seed=3)
    params = ref.arima_fit(y, (1, 0, 1))
    # Asymptotic standard errors at n = 4000 are about 0.017 (phi) and 0.02 (theta): 3 se.
    assert abs(params[1] - phi) < 0.05
    assert abs(params[2] - theta) < 0.07
    assert abs(params[0] / (1 - params[1]) - c / (1 - phi)) < 0.1  # the process mean c / (1 - phi)


def test_arima_ar_fit_is_least_squares():
    # For q = 0 the CSS objective is linear least squares in (c, phi): compare with lstsq.
    y = simulate_arma(300, 0.1, 0.5, 0.0, 1.0, seed=5)
    for p in (1, 2, 3):
        design = np.column_stack([np.ones(y.size - p)] + [y[p - 1 - i : y.size - 1 - i] for i in range(p)])
        expected, *_ = np.linalg.lstsq(design, y[p:], rcond=None)
        np.testing.assert_allclose(ref.arima_fit(y, (p, 0, 0)), expected, rtol=0, atol=1e-9)


def test_arima_jacobian_matches_finite_differences():
    y = simulate_arma(60, 0.1, 0.5, -0.4, 1.0, seed=1)
    z = ref_arima._difference(y, 1)
    params = np.array([0.05, 0.3, -0.1, 0.2, 0.1])
    _, _, jac = ref_arima._residuals(z, 2, 2, params)
    for k in range(params.size):
        h = 1e-7
        up, down = params.copy(), params.copy()
        up[k] += h
        down[k] -= h
        fd = (ref_arima._residuals(z, 2, 2, up)[1] - ref_arima._residuals(z, 2, 2, down)[1]) / (2 * h)
        np.testing.assert_allclose(jac[2:, k], fd[2:], rtol=0, atol=1e-6)


def test_arima_forecasts():
    line = 2.0 + 0.5 * np.arange(20)
    assert ref.arima_forecast(line, (0, 1, 0)) == pytest.approx(12.0, abs=1e-12)
    quadratic = np.arange(15.0) ** 2
    assert ref.arima_forecast(quadratic, (0, 2, 0)) == pytest.approx(225.0, abs=1e-9)
    # ARMA(1,1) with given parameters: c + phi y_n + theta e_n, e from the CSS recursion.
    y = np.array([0.5, 1.0, 0.2, -0.3, 0.4])
    c, phi, theta = 0.1, 0.5, 0.3
    e = 0.0
    for t in range(1, y.size):
        e = y[t] - c - phi * y[t - 1] - theta * e
    assert ref.arima_forecast(y, (1, 0, 1), [c, phi, theta]) == pytest.approx(c + phi * y[-1] + theta * e, rel=1e-15)


# ----------------------------------------------------------------------------------------------
# Channel, power, scheduler
# ----------------------------------------------------------------------------------------------


def test_units():
    assert ref.dbm_to_mw(30.0) == pytest.approx(1000.0, rel=1e-15)
    assert ref.mw_to_dbm(ref.dbm_to_mw(28.2)) == pytest.approx(28.2, rel=1e-15)
    assert ref.db_to_linear(20.0) == pytest.approx(100.0, rel=1e-15)
    np.testing.assert_allclose(ref.dbm_to_mw(np.array([0.0, 10.0])), [1.0, 10.0], rtol=1e-15)
    assert ref.mw_to_dbm(0.0) == -math.inf
    assert isinstance(ref.dbm_to_mw(1.0), float)


def test_channel_from_normals_closed_form():
    rng = np.random.default_rng(2)
    z = rng.normal(size=8)
    omega = np.array([[1.0, 0.5], [0.0, 2.0]])
    F, h2 = ref.channel_from_normals("complex", z, omega)
    H = (z[:4].reshape(2, 2) + 1j * z[4:].reshape(2, 2)) / math.sqrt(2)
    np.testing.assert_allclose(F, np.vstack([(omega @ H).real, (omega @ H).imag]), rtol=1e-15, atol=1e-15)
    assert h2 == pytest.approx(np.sum(z**2) / 2, rel=1e-14)
    F, h2 = ref.channel_from_normals("real", z[:4], np.eye(2))
    np.testing.assert_array_equal(F, z[:4].reshape(2, 2))
    assert h2 == pytest.approx(np.sum(z[:4] ** 2), rel=1e-14)


def test_snr_and_power_policies():
    assert ref.snr(2.0, 3.0, 0.5, 4.0) == 3.0
    p, ok = ref.transmit_power("inversion", 0.5, 100.0)
    assert ok and ref.snr(p, 0.5) == pytest.approx(100.0, rel=1e-15)
    assert ref.transmit_power("inversion", 0.01, 100.0) == (0.0, False)  # would need 10 W > P_max
    assert ref.transmit_power("inversion", 0.0, 100.0) == (0.0, False)
    assert ref.transmit_power("fixed", 0.2, 100.0, p_fixed=660.0) == (660.0, True)
    assert ref.transmit_power("fixed", 0.1, 100.0, p_fixed=660.0) == (660.0, False)


def test_round_robin():
    assert [ref.round_robin(k, 3) for k in range(7)] == [0, 1, 2, 0, 1, 2, 0]


def test_control_aware_step_by_hand():
    queues = np.array([[100.0, 1.0, 1.0], [100.0, 1.0, 1.0], [50.0, 0.0, 2.0]])
    beta = np.array([2.0, 3.0, 1.0])
    p_hat = np.array([0.66, 0.5, 0.2])
    gl = np.array([0.3, 0.4, 1.0])
    chosen, q, b = ref.control_aware_step(queues, beta, p_hat, [True, True, True], gl, b_max=100.0)
    # Weights Q_P p_hat - Q_C - Q_B beta = -200.34, -300.5, -52: system 1.
    assert chosen == 1
    np.testing.assert_array_equal(b, [3.0, 1.0, 2.0])
    # gamma_B = clip((1000 - 100)/100, 1, 100) = 9 (and 19 for Q_B = 50); gamma_P = 1 (1 for the empty queue).
    np.testing.assert_allclose(
        q, [[100 - 9 + 3, 0.0, 1.3], [100 - 9 + 1, 0.5, 0.4], [50 - 19 + 2, 0.0, 3.0]], rtol=0, atol=1e-15
    )
    # Not eligible: the next best; ties to the lowest index; no negative weight: nobody.
    assert ref.control_aware_step(queues, beta, p_hat, [True, False, True], gl)[0] == 0
    assert ref.control_aware_step(queues[:2], [3.0, 3.0], [0.5, 0.5], [True, True], gl[:2])[0] == 0
    assert ref.control_aware_step([[0.0, 5.0, 0.0]], [1.0], [1.0], [True], [0.0])[0] == -1


# ----------------------------------------------------------------------------------------------
# Policies
# ----------------------------------------------------------------------------------------------


def test_policies():
    K = np.array([[0.5, 1.5]])
    linear = {"kind": "linear", "K": K}
    mlp = {"kind": "mlp", "layers": [(-K, np.zeros(1))], "activation": "tanh"}
    x = np.array([0.3, -2.0])
    np.testing.assert_allclose(policy_action(mlp, x, -10, 10), policy_action(linear, x, -10, 10), rtol=1e-15)
    np.testing.assert_allclose(offline_gain(mlp, 2, 1, -10, 10), K, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(offline_gain(linear, 2, 1, -10, 10), K)
    np.testing.assert_array_equal(policy_action(linear, [100.0, 0.0], -10, 10), [-10.0])
    np.testing.assert_array_equal(offline_gain({"kind": "zero"}, 2, 1, -10, 10), np.zeros((1, 2)))
    np.testing.assert_array_equal(policy_action({"kind": "zero", "K": K}, x, -10, 10), [0.0])


def test_mlp_forward():
    rng = np.random.default_rng(9)
    W1, b1, W2, b2 = rng.normal(size=(4, 2)), rng.normal(size=4), rng.normal(size=(1, 4)), rng.normal(size=1)
    x = np.array([0.4, -0.7])
    for act, f in [("tanh", np.tanh), ("relu", lambda v: np.maximum(v, 0)), ("identity", lambda v: v)]:
        spec = {"kind": "mlp", "layers": [(W1, b1), (W2, b2)], "activation": act}
        np.testing.assert_allclose(policy_action(spec, x, -10, 10), W2 @ f(W1 @ x + b1) + b2, rtol=1e-15)
    spec = {
        "kind": "mlp",
        "layers": [(W1, b1), (W2, b2)],
        "squash": True,
        "out_scale": [10.0],
        "out_offset": [0.5],
    }
    expected = np.clip(0.5 + 10 * np.tanh(W2 @ np.tanh(W1 @ x + b1) + b2), -3, 3)
    np.testing.assert_allclose(policy_action(spec, x, -3, 3), expected, rtol=1e-15)
    # A saturating policy's offline fit is the least-squares line through the clipped grid actions.
    grid = -3 + 0.6 * np.arange(11)
    sat = {"kind": "mlp", "layers": [(np.array([[-4.0]]), np.zeros(1))]}
    u = np.clip(4.0 * grid, -10, 10)
    assert offline_gain(sat, 1, 1, -10, 10)[0, 0] == pytest.approx(grid @ u / (grid @ grid), rel=1e-14)
