"""Uplink schedulers, numpy reference of ``crates/tailcore/src/scheduler.rs`` (DESIGN.md "Control-aware scheduler").

Round robin, and one slot of the control-aware drift-plus-penalty rule of eq. (22).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._convert import boolean_array, integer, scalar
from .channel import array_nd, check_finite, check_nonnegative, check_positive, invalid

Array = NDArray[np.float64]

__all__ = ["control_aware_step", "round_robin"]


def round_robin(k: int, num_systems: int) -> int:
    """Round robin: system ``k mod M`` transmits in slot k."""
    k, m = integer(k, "k", maximum=2**63 - 1), integer(num_systems, "num_systems", maximum=2**63 - 1)
    if m < 1:
        raise invalid("num_systems", "M >= 1", m)
    if k < 0:
        raise invalid("k", "a slot index >= 0", k)
    return k % m


def _aux(target: float, queue: float, lo: float, hi: float) -> float:
    """Auxiliary variable ``clip((target - queue) / queue, lo, hi)``; an empty queue takes ``hi``."""
    if queue <= 0.0:
        return hi
    return min(max((target - queue) / queue, lo), hi)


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

    ``queues`` (M, 3) holds (Q_B, Q_P, Q_C) before the slot, ``beta`` the AoI beta_m(k-1), ``p_hat``
    the normalized power each system would use, ``eligible`` whether it can reach gamma_0, ``gl``
    its G_l(c_m). With weights ``w_m = Q_P p_hat_m - Q_C - Q_B beta_m(k-1)`` the eligible system of
    least weight (ties to the lowest index) transmits if its weight is negative. Then, with
    ``a_m`` = 1 for the chosen system, for every m:
    ``beta_m(k) = 1 if a_m else beta_m(k-1) + 1``,
    ``gamma_B = clip((V psi_beta - Q_B) / Q_B, 1, B_max)``, ``gamma_P = clip((V psi_p - Q_P) / Q_P, 0, 1)``,
    ``Q_B <- max(Q_B - gamma_B, 0) + beta_m(k)``, ``Q_P <- max(Q_P - gamma_P, 0) + a_m p_hat_m``,
    ``Q_C <- max(Q_C - xi_m, 0) + G_l(c_m)`` with ``xi_m = a_m`` (a chosen system is eligible, so it succeeds).

    Returns ``(chosen or -1, new queues, new AoI)``.
    """
    q = array_nd(queues, "queues", 2)
    m = q.shape[0]
    if q.shape[1] != 3:
        raise invalid("queues", f"shape ({m}, 3)", f"shape {q.shape}")
    check_finite("queues", q)
    vectors = {}
    for name, value in (("beta", beta), ("p_hat", p_hat), ("gl", gl)):
        a = array_nd(value, name, 1)
        if a.shape != (m,):
            raise invalid(name, f"shape ({m},)", f"shape {a.shape}")
        check_finite(name, a)
        vectors[name] = a
    el = boolean_array(eligible, "eligible").ravel()
    if el.size != m:
        raise invalid("eligible", f"{m} entries", el.size)
    V, pb, pp, bm = scalar(v, "v"), scalar(psi_beta, "psi_beta"), scalar(psi_p, "psi_p"), scalar(b_max, "b_max")
    check_positive("v", V)
    check_positive("b_max", bm)
    if bm < 1.0:  # gamma_B is clipped to [1, B_max]
        raise invalid("b_max", "a finite value >= 1", bm)
    check_nonnegative("psi_beta", pb)
    check_nonnegative("psi_p", pp)
    b, ph, g = vectors["beta"], vectors["p_hat"], vectors["gl"]

    weights = [q[i, 1] * ph[i] - q[i, 2] - q[i, 0] * b[i] for i in range(m)]
    chosen = -1
    for i in range(m):
        if el[i] and (chosen < 0 or weights[i] < weights[chosen]):
            chosen = i
    if chosen >= 0 and not weights[chosen] < 0.0:
        chosen = -1

    new_q = np.empty((m, 3))
    new_beta = np.empty(m)
    for i in range(m):
        a = i == chosen
        qb, qp, qc = (float(x) for x in q[i])
        new_beta[i] = 1.0 if a else b[i] + 1.0
        gamma_b = _aux(V * pb, qb, 1.0, bm)
        gamma_p = _aux(V * pp, qp, 0.0, 1.0)
        new_q[i, 0] = max(qb - gamma_b, 0.0) + new_beta[i]
        new_q[i, 1] = max(qp - gamma_p, 0.0) + (ph[i] if a else 0.0)
        new_q[i, 2] = max(qc - (1.0 if a else 0.0), 0.0) + g[i]
    return chosen, new_q, new_beta
