"""Wireless uplink, numpy reference of ``crates/tailcore/src/channel.rs`` (docs/model.md "Channel", "MMSE").

Unit conversions, the real-composite channel F built from standard normals (eq. 2), the uplink SNR
(eq. 3), the power policies and the linear MMSE receiver in the literal form of eq. (4)-(5).

This module also holds the small input checks the other reference modules share (the Rust core
keeps them in ``error.rs``); their messages follow the Rust ones:
``invalid `{param}`: expected {expected}, got {got}``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._convert import component, scalar
from .._convert import f64 as _f64
from ..errors import InvalidInputError, NotPositiveDefiniteError, UnknownComponentError
from ._linalg import mm, solve
from .fastmath import erfc

Array = NDArray[np.float64]

__all__ = [
    "channel_from_normals",
    "db_to_linear",
    "dbm_to_mw",
    "mmse",
    "mw_to_dbm",
    "snr",
    "success_probability",
    "transmit_power",
    "upper_gamma_regularized",
]


# ----------------------------------------------------------------------------------------------
# Input checks shared by the reference modules.
# ----------------------------------------------------------------------------------------------


def invalid(param: str, expected: str, got: object) -> InvalidInputError:
    """The :class:`InvalidInputError` the Rust core raises for a bad ``param``."""
    return InvalidInputError(f"invalid `{param}`: expected {expected}, got {got}")


def f64(x: ArrayLike, name: str) -> Array:
    """``x`` as a C-ordered float64 array (so that numpy's BLAS, whose rounding depends on the memory
    layout, gives the same bits for Fortran-ordered and strided inputs)."""
    a = _f64(x, name)
    return a if a.flags.c_contiguous else np.array(a, order="C")


def array_nd(x: ArrayLike, name: str, ndim: int) -> Array:
    """``x`` as a float64 array with exactly ``ndim`` dimensions."""
    a = f64(x, name)
    if a.ndim != ndim:
        raise invalid(name, f"a {ndim}-dimensional array", f"shape {a.shape}")
    return a


def check_finite(name: str, a: ArrayLike) -> None:
    """Rejects NaN and infinities."""
    values = np.asarray(a, dtype=np.float64)
    if not np.all(np.isfinite(values)):
        bad = values[~np.isfinite(values)].ravel()[0]
        raise invalid(name, "finite values", bad)


def check_positive(name: str, value: float) -> None:
    """Requires a finite ``value > 0``."""
    if not (math.isfinite(value) and value > 0.0):
        raise invalid(name, "a finite value > 0", value)


def check_nonnegative(name: str, value: float) -> None:
    """Requires a finite ``value >= 0``."""
    if not (math.isfinite(value) and value >= 0.0):
        raise invalid(name, "a finite value >= 0", value)


def check_symmetric(name: str, m: Array) -> None:
    """Rejects a matrix that is not symmetric to a relative 1e-10 (of its largest entry, at least 1)."""
    scale = max(1.0, float(np.max(np.abs(m), initial=0.0)))
    asym = np.abs(m - m.T)
    if np.any(asym > 1e-10 * scale):
        i, j = np.unravel_index(int(np.argmax(asym)), m.shape)
        raise invalid(name, "a symmetric matrix", f"entry ({i},{j}) = {m[i, j]} but ({j},{i}) = {m[j, i]}")


def is_positive_definite(m: Array) -> bool:
    """Whether the symmetric matrix ``m`` has a Cholesky factor."""
    try:
        np.linalg.cholesky(m)
    except np.linalg.LinAlgError:
        return False
    return True


# ----------------------------------------------------------------------------------------------
# Units, channel, SNR and power (eq. 2-3).
# ----------------------------------------------------------------------------------------------


def dbm_to_mw(dbm: ArrayLike) -> float | Array:
    """Power in dBm to mW: ``p_mW = 10^(dBm / 10)`` (an array for array input, else a float)."""
    a = _f64(dbm, "dbm")
    with np.errstate(over="ignore"):
        mw = 10.0 ** (a / 10.0)
    return mw if a.ndim else float(mw)


def mw_to_dbm(mw: ArrayLike) -> float | Array:
    """Power in mW to dBm: ``10 log10(p_mW)`` (0 mW is -inf dBm, negative powers NaN)."""
    a = _f64(mw, "mw")
    with np.errstate(divide="ignore", invalid="ignore"):
        dbm = 10.0 * np.log10(a)
    return dbm if a.ndim else float(dbm)


def db_to_linear(db: float) -> float:
    """A ratio in dB to linear: ``10^(dB / 10)`` (gamma_0 = 20 dB is 100)."""
    with np.errstate(over="ignore"):
        return float(np.float64(10.0) ** (scalar(db, "db") / 10.0))


def _channel_kind(kind: str) -> str:
    if kind not in ("complex", "real"):
        raise UnknownComponentError(f"invalid `channel`: expected one of 'complex', 'real', got \"{kind}\"")
    return kind


def channel_from_normals(kind: str, z: ArrayLike, omega: ArrayLike) -> tuple[Array, float]:
    """Real-composite channel F and ``||H||_F^2`` from standard normals ``z``, eq. (2).

    ``complex``: z holds 2 D^2 normals, ``H = (Z_re + i Z_im) / sqrt(2)`` with ``Z_re = z[:D^2]``,
    ``Z_im = z[D^2:]`` (row-major D x D), and the receiver sees ``F = [Omega Re H; Omega Im H]``
    (2D x D). ``real``: z holds D^2 normals, ``H = Z`` and ``F = Omega H`` (D x D).
    """
    kind = _channel_kind(component(kind, "channel"))
    om = array_nd(omega, "omega", 2)
    d = om.shape[0]
    if om.shape[1] != d:
        raise invalid("omega", "a square matrix", f"shape {om.shape}")
    zv = f64(z, "z").ravel()
    needed = 2 * d * d if kind == "complex" else d * d
    if zv.size != needed:
        raise invalid("z", f"{needed} normals", zv.size)
    if kind == "complex":
        h = (zv[: d * d].reshape(d, d) + 1j * zv[d * d :].reshape(d, d)) / math.sqrt(2.0)
        f = np.vstack([mm(om, h.real), mm(om, h.imag)])
    else:
        h = zv.reshape(d, d)
        f = mm(om, h)
    return f, float(np.sum(np.abs(h) ** 2))


def snr(p: float, h_fro2: float, n0: float = 1.0, bandwidth: float = 1.0) -> float:
    """Uplink SNR, eq. (3): ``gamma = p ||H||_F^2 / (N0 omega)`` (p in mW; IEEE semantics for 0/0)."""
    pv, hv = scalar(p, "p"), scalar(h_fro2, "h_fro2")
    n0v, bw = scalar(n0, "n0"), scalar(bandwidth, "bandwidth")
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return float(np.float64(pv) * np.float64(hv) / (np.float64(n0v) * np.float64(bw)))


def transmit_power(
    policy: str,
    h_fro2: float,
    gamma0: float,
    n0: float = 1.0,
    bandwidth: float = 1.0,
    p_max: float = 1000.0,
    p_fixed: float = 660.693448,
) -> tuple[float, bool]:
    """Power (mW) a system transmits with under ``policy``, and whether it then reaches ``gamma0``.

    ``fixed``: always ``p_fixed``; it succeeds iff ``snr(p_fixed) >= gamma0``. ``inversion``
    (truncated channel inversion): the least power reaching gamma_0, ``gamma0 N0 omega / ||H||^2``,
    if it is finite and at most ``p_max``; otherwise the system stays silent: ``(0, False)``.
    """
    policy = component(policy, "power")
    h_fro2, gamma0 = scalar(h_fro2, "h_fro2"), scalar(gamma0, "gamma0")
    n0, bandwidth = scalar(n0, "n0"), scalar(bandwidth, "bandwidth")
    p_max, p_fixed = scalar(p_max, "p_max"), scalar(p_fixed, "p_fixed")
    if policy == "fixed":
        p = p_fixed
        return p, snr(p, h_fro2, n0, bandwidth) >= gamma0
    if policy == "inversion":
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            p = float(np.float64(gamma0) * np.float64(n0) * np.float64(bandwidth) / np.float64(h_fro2))
        if math.isfinite(p) and p <= float(p_max):
            return p, True
        return 0.0, False
    raise UnknownComponentError(f"invalid `power`: expected one of 'fixed', 'inversion', got \"{policy}\"")


# ----------------------------------------------------------------------------------------------
# MMSE receiver (eq. 4-5).
# ----------------------------------------------------------------------------------------------


def _mmse_one(F: Array, S: Array, p: float, n0: float, at: str = "") -> tuple[Array, Array]:
    """Eq. (4)-(5) for one system; ``at`` is the batch suffix (``"[i]"``) of error messages."""
    check_finite(f"F{at}", F)
    check_finite(f"S{at}", S)
    check_positive(f"p{at}", p)
    check_positive(f"n0{at}", n0)
    check_symmetric(f"S{at}", S)
    if not is_positive_definite(S):
        raise NotPositiveDefiniteError(f"`S{at}` is not positive definite")
    r = F.shape[0]
    # Eq. (4): G = sqrt(p) S F^T (p F S F^T + n0 I)^-1. The inner matrix is symmetric, so
    # G^T = inner^-1 (sqrt(p) F S) and G is the transpose of one linear solve.
    inner = mm(mm(p * F, S), F.T) + n0 * np.eye(r)
    G = solve(inner, mm(math.sqrt(p) * F, S)).T
    # Eq. (5): V = S - G sqrt(p) F S.
    V = S - mm(G, mm(math.sqrt(p) * F, S))
    return G, V


def mmse(F: ArrayLike, S: ArrayLike, p: ArrayLike, n0: float) -> tuple[Array, Array]:
    """Linear MMSE receiver, eq. (4)-(5), in their literal r x r form (not the information form).

    ``G = sqrt(p) S F^T (p F S F^T + n0 I)^-1`` and ``V = S - G sqrt(p) F S``. ``F`` is (r, D) or
    batched (B, r, D); ``S`` (D, D), shared, or (B, D, D); ``p`` a scalar, shared, or (B,); ``n0`` a
    scalar. Returns ``(G, V)`` of shapes (D, r) and (D, D), with a leading B when batched.
    """
    Fa = f64(F, "F")
    n0v = scalar(n0, "n0")
    if Fa.ndim == 2:
        Sa = array_nd(S, "S", 2)
        d = Fa.shape[1]
        if Sa.shape != (d, d):
            raise invalid("S", f"shape ({d}, {d})", f"shape {Sa.shape}")
        return _mmse_one(Fa, Sa, scalar(p, "p"), n0v)
    if Fa.ndim != 3:
        raise invalid("F", "shape (r, D) or (B, r, D)", f"shape {Fa.shape}")
    b, _, d = Fa.shape
    Sa = f64(S, "S")
    if Sa.ndim == 2:
        Sa = np.broadcast_to(Sa, (b, *Sa.shape))
    if Sa.shape != (b, d, d):
        raise invalid("S", f"shape ({d}, {d}) (shared) or ({b}, {d}, {d})", f"shape {Sa.shape}")
    pa = f64(p, "p")
    if pa.ndim == 0:
        pa = np.full(b, float(pa))
    if pa.shape != (b,):
        raise invalid("p", f"a scalar (shared) or shape ({b},)", f"shape {pa.shape}")
    gs, vs = [], []
    for i in range(b):
        G, V = _mmse_one(Fa[i], Sa[i], float(pa[i]), n0v, at=f"[{i}]")
        gs.append(G)
        vs.append(V)
    r = Fa.shape[1]
    return np.array(gs).reshape(b, d, r), np.array(vs).reshape(b, d, d)


def receive_as_published(F: ArrayLike, S: ArrayLike, p: float, n0: float, x: ArrayLike, noise: ArrayLike) -> Array:
    """The receiver of the authors' scripts (docs/model.md decision 26; ``receive_as_published`` in
    channel.rs): with the effective channel G = G_r + i G_i (``F`` = [G_r; G_i], or G_r alone for the
    real channel), x_hat = Re(sqrt(p) S G^T (p G S G^T + n0 I)^-1 y), y = sqrt(p) G x + n, with the
    plain transpose where the conjugate one belongs and real noise n of standard deviation n0/2
    (``noise``: D standard normals). The complex solve runs in its real 2D x 2D form; raises
    ``np.linalg.LinAlgError`` when that system is singular."""
    F = np.asarray(F, dtype=np.float64)
    S = np.asarray(S, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    noise = np.asarray(noise, dtype=np.float64)
    d = S.shape[0]
    Gr = F[:d]
    Gi = F[d : 2 * d] if F.shape[0] == 2 * d else np.zeros_like(Gr)
    sp = math.sqrt(p)
    Ar, Ai = mm(Gr, S), mm(Gi, S)
    Cr = p * (mm(Ar, Gr.T) - mm(Ai, Gi.T)) + n0 * np.eye(d)
    Ci = p * (mm(Ar, Gi.T) + mm(Ai, Gr.T))
    big = np.block([[Cr, -Ci], [Ci, Cr]])
    y = np.concatenate([sp * mm(Gr, x) + (n0 / 2.0) * noise, sp * mm(Gi, x)])
    z = solve(big, y)
    t = mm(Gr.T, z[:d]) - mm(Gi.T, z[d:])
    out = sp * mm(S, t)
    if not np.all(np.isfinite(out)):
        raise np.linalg.LinAlgError("non-finite estimate")
    return out


# ----------------------------------------------------------------------------------------------
# Success probability given the CSI (config.rs ``ChannelConfig::success_probability``, docs/model.md decision 30).
# ----------------------------------------------------------------------------------------------


def upper_gamma_regularized(twice_a: int, x: float) -> float:
    """``Q(a, x)`` for ``a = twice_a / 2`` an integer or half-integer: ``e^-x sum_{j<n} x^j / j!``
    and ``erfc(sqrt x) + e^-x sum_{j<n} x^(j+1/2) / Gamma(j + 3/2)`` (Abramowitz and Stegun 6.5.13,
    6.5.18), with the terms in channel.rs's order."""
    if x <= 0.0:
        return 1.0
    n, half = twice_a // 2, twice_a % 2 == 1
    if half:
        term, base = math.sqrt(x) / (0.5 * math.sqrt(math.pi)), erfc(math.sqrt(x))
    else:
        term, base = 1.0, 0.0
    a0 = 1.5 if half else 1.0
    total = 0.0
    for j in range(n):
        if j > 0:
            term *= x / (j - 1.0 + a0)
        total += term
    return min(max(base + math.exp(-x) * total, 0.0), 1.0)


def success_probability(channel: dict, d: int, gain: float) -> float:
    """The probability that a system of mean channel power gain ``gain`` reaches gamma_0 on at
    least one of the ``channel["channels"]`` sub-channels in a slot: ``||H||_F^2 / gain`` is
    Gamma(D^2, 1) (complex) or chi-square with D^2 degrees (real), and the threshold is
    ``t = gamma_0 N0 omega / p`` with p the fixed power or P_max (truncated inversion)."""
    pw = channel["power"]
    p = float(pw["p_mw"]) if pw["kind"] == "fixed" else float(channel["p_max_mw"])
    t = float(channel["gamma0"]) * float(channel["n0"]) * float(channel["bandwidth"]) / (p * float(gain))
    if channel["kind"] == "complex":
        q = upper_gamma_regularized(2 * d * d, t)
    else:
        q = upper_gamma_regularized(d * d, 0.5 * t)
    if not math.isfinite(q):
        return 0.0
    c = int(channel["channels"])
    return q if c == 1 else 1.0 - (1.0 - q) ** c
