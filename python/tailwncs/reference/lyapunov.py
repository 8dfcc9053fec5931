"""Control-theoretic kernels, numpy reference of ``crates/tailcore/src/lyapunov.rs``.

docs/model.md "Control" and "Scheduling bound": the DARE and the LQR gain, the discrete Lyapunov
equation, the fitted feedback gain (eq. 12), Upsilon/Gamma (eq. 13, 20-21) and G_l (eq. 15).

The algorithms deliberately differ from the Rust ones, so that agreement is evidence of
correctness rather than of a shared mistake: the DARE is solved by Riccati value iteration up to a
stabilizing gain followed by Newton-Kleinman (Hewer) refinement instead of structure-preserving
doubling; the Lyapunov equation by Kronecker vectorization instead of Smith doubling; the gain fit
by ``np.linalg.lstsq`` instead of the normal equations.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._convert import check_psd, scalar
from ..errors import (
    NoStabilizingSolutionError,
    NotPositiveDefiniteError,
    NotSchurStableError,
    SingularMatrixError,
)
from ._linalg import mm, norm, solve, trace
from .channel import array_nd, check_finite, check_symmetric, f64, invalid, is_positive_definite

Array = NDArray[np.float64]

__all__ = ["dare", "dlyap", "fit_gain", "g_l", "lqr_gain", "upsilon_gamma"]

#: Riccati value iterations allowed before a stabilizing gain must have appeared.
MAX_VALUE_ITER = 10_000
#: Newton (Hewer) iterations allowed; the iteration converges quadratically.
MAX_NEWTON = 100


def _square(name: str, m: Array) -> None:
    if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] == 0:
        raise invalid(name, "a non-empty square matrix", f"shape {m.shape}")
    check_finite(name, m)


def _matrix(x: ArrayLike, name: str) -> Array:
    """A 2-D float array; a scalar is read as a 1 x 1 matrix (as ``tailwncs.kernels`` does for R)."""
    a = f64(x, name)
    return a.reshape(1, 1) if a.ndim == 0 else a


def spectral_radius(m: Array) -> float:
    """Largest eigenvalue modulus."""
    return float(np.max(np.abs(np.linalg.eigvals(m))))


def _lyapunov_kron(Ac: Array, Qz: Array) -> Array:
    """Z with ``Ac^T Z Ac - Z + Qz = 0`` from ``(kron(Ac^T, Ac^T) - I) vec(Z) = -vec(Qz)``.

    ``vec(Ac^T Z Ac) = kron(Ac^T, Ac^T) vec(Z)`` holds for the row-major and the column-major vec
    alike, so numpy's ravel is fine.
    """
    d = Ac.shape[0]
    lhs = np.kron(Ac.T, Ac.T) - np.eye(d * d)
    return solve(lhs, -Qz.ravel()).reshape(d, d)


def dlyap(Ac: ArrayLike, Qz: ArrayLike) -> Array:
    """Z solving the DISCRETE Lyapunov equation ``Ac^T Z Ac - Z + Qz = 0`` (docs/model.md "Control";
    the paper prints the continuous form under eq. 9, a typo). Raises :class:`NotSchurStableError` unless the
    spectral radius of ``Ac`` is below one.
    """
    A = array_nd(Ac, "Ac", 2)
    Q = array_nd(Qz, "Qz", 2)
    _square("Ac", A)
    _square("Qz", Q)
    if A.shape != Q.shape:
        raise invalid("Qz", f"shape {A.shape} like Ac", f"shape {Q.shape}")
    if not spectral_radius(A) < 1.0:
        raise NotSchurStableError("`Ac` is not Schur stable: spectral radius >= 1")
    return _lyapunov_kron(A, Q)


def _riccati_gain(A: Array, B: Array, P: Array, R: Array) -> Array:
    """``K = (R + B^T P B)^-1 B^T P A``."""
    return solve(R + mm(mm(B.T, P), B), mm(mm(B.T, P), A))


def _riccati_step(A: Array, B: Array, Q: Array, R: Array, P: Array) -> Array:
    """One step of the Riccati recursion ``A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q``."""
    return mm(mm(A.T, P), A) - mm(mm(mm(A.T, P), B), _riccati_gain(A, B, P, R)) + Q


def _check_abqr(A: Array, B: Array, Q: Array, R: Array) -> None:
    _square("A", A)
    _square("Q", Q)
    _square("R", R)
    check_finite("B", B)
    d = A.shape[0]
    if B.shape[0] != d:
        raise invalid("B", f"{d} rows like A", f"{B.shape[0]} rows")
    if Q.shape[0] != d:
        raise invalid("Q", f"shape ({d}, {d}) like A", f"shape {Q.shape}")
    if R.shape[0] != B.shape[1]:
        n = B.shape[1]
        raise invalid("R", f"shape ({n}, {n}) for B with {n} columns", f"shape {R.shape}")
    check_symmetric("Q", Q)
    check_symmetric("R", R)
    if not is_positive_definite(R):
        raise NotPositiveDefiniteError("`R` is not positive definite")
    if np.min(np.linalg.eigvalsh(Q)) < -1e-12 * max(float(np.max(np.abs(Q))), 1e-300):
        raise invalid("Q", "a positive semidefinite matrix", "a matrix with a negative eigenvalue")


def dare(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike) -> Array:
    """Stabilizing solution P of ``P = A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q``.

    1. Riccati value iteration ``P_{j+1} = Ric(P_j)`` from ``P_0 = I`` until the gain
       ``K_j = (R + B^T P_j B)^-1 B^T P_j A`` makes ``A - B K_j`` Schur stable (it converges to the
       stabilizing solution for stabilizable (A, B) and no unobservable modes of (A, Q) on the unit
       circle, de Souza, Gevers & Goodwin 1986).
    2. Newton-Kleinman/Hewer: ``P_k`` solves ``Ac_k^T P Ac_k - P + Q + K_k^T R K_k = 0`` with
       ``Ac_k = A - B K_k``, then ``K_{k+1} = (R + B^T P_k B)^-1 B^T P_k A``; quadratic convergence.

    Raises :class:`NoStabilizingSolutionError` when no stabilizing gain appears, the iteration
    diverges or the final closed loop is not Schur stable.
    """
    Aa, Ba, Qa, Ra = array_nd(A, "A", 2), array_nd(B, "B", 2), array_nd(Q, "Q", 2), _matrix(R, "R")
    if Ra.ndim != 2:
        raise invalid("R", "a 2-dimensional array", f"shape {Ra.shape}")
    _check_abqr(Aa, Ba, Qa, Ra)

    def fail(reason: str) -> NoStabilizingSolutionError:
        return NoStabilizingSolutionError(f"the DARE has no stabilizing solution: {reason}")

    P = np.eye(Aa.shape[0])
    for _ in range(MAX_VALUE_ITER):
        K = _riccati_gain(Aa, Ba, P, Ra)
        if spectral_radius(Aa - mm(Ba, K)) < 1.0:
            break
        with np.errstate(over="ignore", invalid="ignore"):
            P = _riccati_step(Aa, Ba, Qa, Ra, P)
        if not np.all(np.isfinite(P)):
            raise fail("the Riccati iteration diverged ((A, B) not stabilizable?)")
    else:
        raise fail("no stabilizing gain was found")

    for _ in range(MAX_NEWTON):
        Ac = Aa - mm(Ba, K)
        if not spectral_radius(Ac) < 1.0:  # Hewer's iterates stay stabilizing unless none exists
            raise fail("the Newton iterate lost stability")
        P_next = _lyapunov_kron(Ac, Qa + mm(mm(K.T, Ra), K))
        P_next = 0.5 * (P_next + P_next.T)
        K = _riccati_gain(Aa, Ba, P_next, Ra)
        delta = norm(P_next - P)
        P = P_next
        if not np.all(np.isfinite(P)):
            break
        if delta <= 1e-13 * norm(P):
            break
    else:
        # Round-off can keep the last steps above 1e-13 for an ill-conditioned DARE; a Newton
        # iteration that has not reached sqrt(eps) after MAX_NEWTON steps has not converged.
        if not delta <= 1.5e-8 * norm(P):
            raise fail("the Newton iteration did not converge")
    if not (np.all(np.isfinite(P)) and spectral_radius(Aa - mm(Ba, K)) < 1.0):
        raise fail("the closed loop A - B K is not Schur stable")
    return P


def lqr_gain(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike) -> Array:
    """LQR gain ``K = (R + B^T P B)^-1 B^T P A`` (control ``u = -K x``), P from :func:`dare`."""
    P = dare(A, B, Q, R)
    Aa, Ba, Ra = f64(A, "A"), f64(B, "B"), _matrix(R, "R")
    return _riccati_gain(Aa, Ba, P, Ra)


def fit_gain(X: ArrayLike, U: ArrayLike) -> Array:
    """Least-squares feedback gain, eq. (12): Phi (N, D) minimizing ``sum_k ||u_k + Phi x_k||^2``,
    i.e. ``U ~ -X Phi^T`` for rows x_k of X (n, D) and u_k of U (n, N) or (n,).

    Solved from the normal equations on the column-equilibrated ``C = S X^T X S`` with
    ``S = diag(1/||x_col||)``, so the singularity test does not depend on the units of the state
    dimensions. Raises :class:`SingularMatrixError` when a squared pivot of C's Cholesky factor is
    below ``GAIN_PIVOT_TOL`` (the states are collinear to round-off), as lyapunov.rs does.
    """
    Xa = array_nd(X, "X", 2)
    Ua = f64(U, "U")
    if Ua.ndim == 1:
        Ua = Ua[:, None]
    if Ua.ndim != 2:
        raise invalid("U", "a 2-dimensional array", f"shape {Ua.shape}")
    check_finite("X", Xa)
    check_finite("U", Ua)
    n, d = Xa.shape
    if Ua.shape[0] != n:
        raise invalid("U", f"{n} rows like X", f"{Ua.shape[0]} rows")
    if n < d:
        raise invalid("X", f"at least {d} rows (one per state dimension)", f"{n} rows")
    phi = fit_gain_normal(mm(Xa.T, Xa), mm(Xa.T, Ua))
    if phi is None:
        raise SingularMatrixError("`X^T X` is singular")
    return phi


#: Smallest accepted squared Cholesky pivot of the equilibrated X^T X (lyapunov.rs GAIN_PIVOT_TOL).
GAIN_PIVOT_TOL = 1e-10


def fit_gain_normal(xtx: Array, xtu: Array) -> Array | None:
    """Phi from the normal equations ``(X^T X) Phi^T = -X^T U`` (None when singular), the form the
    simulator uses on its window sums."""
    diag = np.diag(xtx)
    if np.any(~np.isfinite(diag)) or np.any(diag <= 0.0):
        return None
    scale = 1.0 / np.sqrt(diag)
    c = xtx * np.outer(scale, scale)
    try:
        L = np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        return None
    if np.any(np.diag(L) ** 2 < GAIN_PIVOT_TOL):
        return None
    sol = solve(L.T, solve(L, xtu * scale[:, None]))
    phi_t = sol * scale[:, None]
    return -phi_t.T if np.all(np.isfinite(phi_t)) else None


def _upsilon_gamma_one(
    A: Array,
    B: Array,
    Phi: Array,
    Z: Array,
    x: Array,
    Psi: Array,
    V: Array,
    W: Array,
    zeta: float,
) -> tuple[float, float]:
    """docs/model.md "Scheduling bound" (eq. 20-21), literally."""
    BPhi = mm(B, Phi)
    M = mm(mm(BPhi.T, Z), BPhi)
    upsilon = trace(mm(M, Psi)) - trace(mm(M, V))
    E = A - BPhi - zeta * np.eye(A.shape[0])  # A_c - zeta I
    gamma = (
        mm(mm(mm(mm(x, E.T), Z), E), x)
        + trace(mm(M, Psi))
        + trace(mm(mm(mm(A.T, Z), A) - zeta * Z, Psi))
        + trace(mm(Z, W))
    )
    return float(upsilon), float(gamma)


_UG_NAMES = ("A", "B", "Phi", "Z", "Psi", "V", "W")
#: A Lyapunov solution and three covariances: symmetric positive semidefinite.
_UG_PSD = ("Z", "Psi", "V", "W")


def _check_ug_shapes(mats: dict[str, Array], x: Array, batched: bool) -> None:
    off = int(batched)
    d = mats["A"].shape[off]
    n = mats["B"].shape[off + 1]
    want = {"A": (d, d), "B": (d, n), "Phi": (n, d), "Z": (d, d), "Psi": (d, d), "V": (d, d), "W": (d, d)}
    for name in _UG_NAMES:
        if mats[name].shape[off:] != want[name]:
            r, c = want[name]
            raise invalid(name, f"shape ({r}, {c})", f"shape {mats[name].shape}")
    if x.shape[off:] != (d,):
        raise invalid("x_hat", f"shape ({d},)", f"shape {x.shape}")
    for name in _UG_NAMES:
        check_finite(name, mats[name])
    check_finite("x_hat", x)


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
    """Upsilon and Gamma of eq. (13), (20)-(21), with ``A_c = A - B Phi``:

    ``Upsilon = Tr[(B Phi)^T Z (B Phi) Psi] - Tr[(B Phi)^T Z (B Phi) V]``,
    ``Gamma = x^T (A_c - zeta I)^T Z (A_c - zeta I) x + Tr[(B Phi)^T Z (B Phi) Psi]
    + Tr[(A^T Z A - zeta Z) Psi] + Tr[Z W]`` (``(B Phi)`` in the second trace, docs/model.md
    "Scheduling bound").

    Batched when ``x_hat`` is (B, D): each matrix is then either shared (2-D) or batched (3-D), and
    the result is two (B,) arrays.
    """
    x = f64(x_hat, "x_hat")
    z = scalar(zeta, "zeta")
    if not 0.0 < z <= 1.0:  # also refuses NaN
        raise invalid("zeta", "a value in (0, 1]", z)
    raw = dict(zip(_UG_NAMES, (A, B, Phi, Z, Psi, V, W), strict=True))
    if x.ndim == 1:
        mats = {name: _matrix(value, name) for name, value in raw.items()}
        for name, m in mats.items():
            if m.ndim != 2:
                raise invalid(name, "a 2-dimensional array", f"shape {m.shape}")
        _check_ug_shapes(mats, x, batched=False)
        for name in _UG_PSD:
            check_psd(name, mats[name])
        return _upsilon_gamma_one(*(mats[n] for n in _UG_NAMES[:4]), x, *(mats[n] for n in _UG_NAMES[4:]), z)
    if x.ndim != 2:
        raise invalid("x_hat", "shape (D,) or (B, D)", f"shape {x.shape}")
    b = x.shape[0]
    mats = {}
    for name, value in raw.items():
        m = _matrix(value, name)
        if m.ndim == 2:
            m = np.broadcast_to(m, (b, *m.shape))
        elif m.ndim != 3 or m.shape[0] != b:
            raise invalid(name, f"2 dimensions (shared) or 3 with batch size {b}", f"shape {m.shape}")
        mats[name] = m
    _check_ug_shapes(mats, x, batched=True)
    for name in _UG_PSD:
        check_psd(name, mats[name])
    ups, gam = np.empty(b), np.empty(b)
    for i in range(b):
        item = {name: mats[name][i] for name in _UG_NAMES}
        ups[i], gam[i] = _upsilon_gamma_one(
            item["A"], item["B"], item["Phi"], item["Z"], x[i], item["Psi"], item["V"], item["W"], z
        )
    return ups, gam


def g_l(upsilon: float, gamma: float) -> float:
    """Scheduling lower bound, eq. (15): ``G_l(c) = min(max(c, 0), 1)`` with ``c = Gamma / Upsilon``;
    if ``Upsilon <= 0`` it is 1 when ``Gamma > 0`` and 0 otherwise (docs/model.md "Scheduling bound").
    NaN propagates.
    """
    ups, gam = scalar(upsilon, "upsilon"), scalar(gamma, "gamma")
    if ups <= 0.0:
        return 1.0 if gam > 0.0 else 0.0
    c = gam / ups
    if c < 0.0:
        return 0.0
    if c > 1.0:
        return 1.0
    return c
