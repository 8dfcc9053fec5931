"""Uplink schedulers, numpy reference of ``crates/tailcore/src/scheduler/`` (docs/model.md "Control-aware scheduler").

Round robin, one slot of the control-aware drift-plus-penalty rule of eq. (22), and the rules that
price a reception (docs/model.md, decisions 21-23): the value of information (``voi_value``), the
Whittle index of Gauss-Markov remote estimation (``WhittleIndex``) and drift-plus-penalty with the
control cost as penalty (``dpp_weights`` / ``dpp_update``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._convert import boolean_array, integer, scalar, scorer_inputs
from ..errors import NotSchurStableError
from ._linalg import mm, trace
from .channel import array_nd, check_finite, check_nonnegative, check_positive, invalid
from .fastmath import erfc

Array = NDArray[np.float64]

__all__ = [
    "WhittleIndex",
    "ca_queue_update",
    "ca_weights",
    "control_aware_step",
    "dpp_update",
    "dpp_weights",
    "erfc",
    "rank",
    "round_robin",
    "scheduler_features",
    "scorer_scores",
    "tail_second_moment",
    "top_by",
    "voi_value",
]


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
        new_beta[i] = 1.0 if a else b[i] + 1.0
        new_q[i] = ca_queue_update(q[i], new_beta[i], ph[i] if a else 0.0, 1.0 if a else 0.0, g[i], V, pb, pp, bm)
    return chosen, new_q, new_beta


def ca_queue_update(
    q: ArrayLike,
    beta_now: float,
    a_p_hat: float,
    xi: float,
    gl: float,
    v: float,
    psi_beta: float,
    psi_p: float,
    b_max: float,
) -> Array:
    """One system's queues after a slot (eq. 22): ``Q_B <- max(Q_B - gamma_B, 0) + beta(k)``,
    ``Q_P <- max(Q_P - gamma_P, 0) + a p_hat``, ``Q_C <- max(Q_C - xi, 0) + G_l(c)``."""
    qb, qp, qc = (float(x) for x in np.asarray(q, dtype=np.float64))
    gamma_b = _aux(v * psi_beta, qb, 1.0, b_max)
    gamma_p = _aux(v * psi_p, qp, 0.0, 1.0)
    return np.array(
        [
            max(qb - gamma_b, 0.0) + float(beta_now),
            max(qp - gamma_p, 0.0) + float(a_p_hat),
            max(qc - xi, 0.0) + float(gl),
        ]
    )


def ca_weights(queues: ArrayLike, beta: ArrayLike, p_hat: ArrayLike) -> Array:
    """``w_m = Q_P p_hat_m - Q_C - Q_B beta_m(k-1)`` of eq. (22)."""
    q = np.asarray(queues, dtype=np.float64)
    return np.array([q[i, 1] * p_hat[i] - q[i, 2] - q[i, 0] * beta[i] for i in range(q.shape[0])])


def top_by_key(eligible: ArrayLike, count: int, better: Callable[[int, int], bool]) -> list[int]:
    """Up to ``count`` eligible systems in order of ``better(i, j)`` (system i ranks before j; ties
    to the lowest index), by repeated selection (scheduler/mod.rs ``top_by_key``)."""
    el = [bool(x) for x in np.asarray(eligible, dtype=bool)]
    out: list[int] = []
    for _ in range(count):
        best: int | None = None
        for m in range(len(el)):
            if el[m] and m not in out and (best is None or better(m, best)):
                best = m
        if best is None:
            break
        out.append(best)
    return out


def top_by(score: ArrayLike, eligible: ArrayLike, count: int, better: Callable[[float, float], bool]) -> list[int]:
    """Up to ``count`` eligible systems in order of ``better`` (ties to the lowest index), by
    repeated selection (scheduler/mod.rs ``top_by``)."""
    sc = [float(x) for x in np.asarray(score, dtype=np.float64)]
    return top_by_key(np.asarray(eligible, dtype=bool)[: len(sc)], count, lambda i, j: better(sc[i], sc[j]))


def rank(
    scheduler: str,
    k: int,
    channels: int,
    beta: Array,
    p_hat: Array,
    eligible: Array,
    score: Array | None,
    uniforms: Array,
    *,
    nobody: float = -math.inf,
) -> list[int]:
    """The scheduler's ranked systems (scheduler/*.rs ``choose``): blind rules (round robin,
    random) give min(C, M) systems; the others eligible candidates, one on a single channel and
    all of them on C > 1. ``score`` is the rule's per-system score: the VoI (voi), the Whittle
    index (whittle), the dpp or eq. (22) weight (dpp, control_aware), the scorer network's output
    (learned: only the eligible systems scoring strictly above ``nobody``, best first; a NaN score
    is never ranked; docs/model.md, decision 25)."""
    m = beta.size
    want = 1 if channels == 1 else m
    if scheduler == "round_robin":
        return [(k * channels + i) % m for i in range(min(channels, m))]
    if scheduler == "random":
        out: list[int] = []
        for i in range(min(channels, m)):
            left = m - i
            j = min(int(math.floor(float(uniforms[i]) * left)), left - 1)
            out.append([s for s in range(m) if s not in out][j])
        return out
    if scheduler == "max_age":
        return top_by(beta, eligible, want, lambda a, b: a > b)
    assert score is not None
    if scheduler in ("whittle", "opportunistic") and any(float(x) == math.inf for x in np.asarray(score)):
        # Loops past their critical loss rate first, oldest first (whittle.rs ``choose_by_index``).
        sc = [float(x) for x in np.asarray(score)]

        def first(i: int, j: int) -> bool:
            if sc[i] == math.inf and sc[j] == math.inf:
                return bool(beta[i] > beta[j])
            return sc[i] > sc[j] or math.isnan(sc[j])

        return top_by_key(eligible, want, first)
    if scheduler in ("voi", "whittle", "opportunistic"):
        return top_by(score, eligible, want, lambda a, b: a > b or math.isnan(b))
    if scheduler == "learned":
        sc = np.asarray(score, dtype=np.float64)
        above = [bool(e) and float(v) > nobody for e, v in zip(np.asarray(eligible, dtype=bool), sc, strict=True)]
        return top_by(sc, above, want, lambda a, b: a > b)
    out = top_by(score, eligible, want, lambda a, b: a < b)  # least negative weight
    while out and not score[out[-1]] < 0.0:
        out.pop()
    return out


# -- the learned scheduler (docs/model.md, decision 25) ---------------------------

#: Features per system of the learned scheduler.
NUM_FEATURES = 6
#: Class descriptors per system that a scorer may take after the features.
CLASS_FEATURES = 3


def class_features(A: ArrayLike, Q: ArrayLike, W: ArrayLike, gain: float) -> Array:
    """A system's class descriptors (docs/model.md, "Learned scheduling"; ``observation.rs``
    ``class_features``): asinh(100 ln rho(A)), rho the spectral radius of the (linearized) A,
    asinh(1000 tr(Q W)), tr summed in row-major order, and log10 of the channel gain; rho is
    clipped below at the least positive normal float, so a nilpotent A stays finite."""
    a, q, w = (array_nd(v, name, 2) for v, name in ((A, "A"), (Q, "Q"), (W, "W")))
    d = a.shape[0]
    rho = float(np.max(np.abs(np.linalg.eigvals(a)))) if d else 0.0
    tr = 0.0
    for i in range(d):
        for j in range(d):
            tr += float(q[i, j]) * float(w[j, i])
    return np.array(
        [
            math.asinh(100.0 * math.log(max(rho, np.finfo(float).tiny))),
            math.asinh(1000.0 * tr),
            math.log10(gain),
        ]
    )


def scheduler_features(
    beta: ArrayLike,
    elig_any: ArrayLike,
    p_hat: ArrayLike,
    Q: ArrayLike,
    x_hat: ArrayLike,
    psi: ArrayLike,
    value: ArrayLike,
) -> Array:
    """The learned scheduler's (M, 6) features of slot k (docs/model.md, decision 25), each system
    on its best channel, from what the pricing stage computes for the ``voi`` scheduler:
    ``f0 = ln(1 + beta_m)`` (AoI before the slot, beta_m(k-1)), ``f1`` = 1 if eligible on some
    channel else 0, ``f2 = p_hat_m = p_best / P_max``, ``f3 = ln(1 + tr(Q_m Psi_m))`` (Psi_m the
    prediction covariance), ``f4 = ln(1 + x_hat^T Q_m x_hat)`` (x_hat the prediction),
    ``f5 = asinh(VoI_m)`` (``voi_value``). The trace and the quadratic form are summed in row-major
    order and clipped below at 0 (a round-off negative value), as ``scheduler/learned.rs``.

    Shapes: ``beta``, ``elig_any``, ``p_hat``, ``value`` (M,); ``Q``, ``psi`` (M, D, D); ``x_hat`` (M, D).
    """
    b = array_nd(beta, "beta", 1)
    m = b.size
    el = boolean_array(elig_any, "elig_any").ravel()
    if el.size != m:
        raise invalid("elig_any", f"{m} entries", el.size)
    ph, val = array_nd(p_hat, "p_hat", 1), array_nd(value, "value", 1)
    for name, a in (("p_hat", ph), ("value", val)):
        if a.shape != (m,):
            raise invalid(name, f"shape ({m},)", f"shape {a.shape}")
    q, x, ps = array_nd(Q, "Q", 3), array_nd(x_hat, "x_hat", 2), array_nd(psi, "psi", 3)
    d = x.shape[1] if x.shape[0] == m else -1
    for name, a, shape in (("Q", q, (m, d, d)), ("x_hat", x, (m, d)), ("psi", ps, (m, d, d))):
        if a.shape != shape or d < 1:
            raise invalid(name, f"shape {shape}", f"shape {a.shape}")
    out = np.empty((m, NUM_FEATURES))
    for i in range(m):
        # tr(Q Psi) and x^T Q x summed in row-major order, as scheduler/learned.rs; a round-off
        # negative sum is taken as 0.
        tr = quad = 0.0
        for r in range(d):
            for c in range(d):
                tr += float(q[i, r, c]) * float(ps[i, c, r])
                quad += float(x[i, r]) * float(q[i, r, c]) * float(x[i, c])
        out[i] = (
            math.log1p(float(b[i])),
            1.0 if el[i] else 0.0,
            float(ph[i]),
            math.log1p(tr if tr > 0.0 else 0.0),  # NaN to 0 too, as f64::max
            math.log1p(quad if quad > 0.0 else 0.0),
            math.asinh(float(val[i])),
        )
    return out


def _scorer_layers(net: Mapping[str, Any]) -> tuple[list[tuple[Array, Array]], str]:
    """The scorer dict's layers as (W (out, in), b (out,)) pairs, checked, and its activation."""
    if not isinstance(net, Mapping):
        raise invalid("scheduler_net", "a scorer dict", type(net).__name__)
    if net.get("kind", "scorer") != "scorer":
        raise invalid("scheduler_net.kind", '"scorer"', repr(net.get("kind")))
    feats = integer(scorer_inputs(net), "scheduler_net.features")
    if feats not in (NUM_FEATURES, NUM_FEATURES + CLASS_FEATURES):
        raise invalid("scheduler_net.features", f"{NUM_FEATURES} or {NUM_FEATURES + CLASS_FEATURES}", feats)
    act = net.get("activation", "tanh")
    if act not in ("tanh", "relu"):
        raise invalid("scheduler_net.activation", "one of 'tanh', 'relu'", repr(act))
    raw = net.get("layers")
    if not isinstance(raw, (list, tuple)) or not raw:
        raise invalid("scheduler_net.layers", "a non-empty list of {weight, bias} layers", repr(raw))
    layers: list[tuple[Array, Array]] = []
    width = feats
    for i, layer in enumerate(raw):
        if isinstance(layer, Mapping):
            w_raw, b_raw = layer.get("weight"), layer.get("bias")
        else:
            w_raw, b_raw = layer
        w = array_nd(w_raw, f"scheduler_net.layers[{i}].weight", 2)
        bias = array_nd(b_raw, f"scheduler_net.layers[{i}].bias", 1)
        if w.shape[1] != width or w.shape[0] < 1 or bias.shape != (w.shape[0],):
            raise invalid(
                f"scheduler_net.layers[{i}]",
                f"weight (out, {width}) and bias (out,)",
                f"weight {w.shape}, bias {bias.shape}",
            )
        check_finite(f"scheduler_net.layers[{i}].weight", w)
        check_finite(f"scheduler_net.layers[{i}].bias", bias)
        layers.append((w, bias))
        width = w.shape[0]
    if width != 1:
        raise invalid("scheduler_net.layers", "a last layer of 1 output", f"{width} outputs")
    return layers, str(act)


def scorer_scores(net: Mapping[str, Any], feats: ArrayLike) -> Array:
    """The scorer network's score per system (docs/model.md, decision 25): an MLP on each
    row of the (M, 6) ``feats``, hidden layers ``a <- act(b + W a)`` (tanh, or relu with NaN to 0
    as Rust's ``f64::max``), a linear last layer of one output. Each layer is accumulated as the
    Rust core does, ``b + sum_j W[:, j] a_j`` in the order j = 0, 1, ..."""
    layers, act = _scorer_layers(net)
    f = array_nd(feats, "features", 2)
    if f.shape[1] != layers[0][0].shape[1]:
        raise invalid("features", f"shape (M, {layers[0][0].shape[1]})", f"shape {f.shape}")
    out = np.empty(f.shape[0])
    last = len(layers) - 1
    for m in range(f.shape[0]):
        a = f[m].copy()
        for li, (w, bias) in enumerate(layers):
            acc = bias.copy()
            for j in range(a.size):
                acc += w[:, j] * a[j]
            if li < last:
                if act == "tanh":
                    acc = np.array([math.tanh(v) for v in acc])
                else:
                    acc = np.array([v if v > 0.0 else 0.0 for v in acc])
            a = acc
        out[m] = a[0]
    return out


# -- value of information (voi.rs) -------------------------------------------------------------


_INV_SQRT_2PI = 0.3989422804014327


def _pdf(z: float) -> float:
    return _INV_SQRT_2PI * math.exp(-0.5 * z * z)


def _sf(z: float) -> float:
    return 0.5 * erfc(z * 0.7071067811865476)


def tail_second_moment(mu: float, s2: float, eta: float) -> float:
    """``E[x^2 1{|x| > eta}]`` for ``x ~ N(mu, s2)``: with ``s = sqrt(s2)``, ``a = (eta - mu)/s``,
    ``b = (-eta - mu)/s``: ``(mu^2 + s2)(1 - Phi(a) + Phi(b)) + s (phi(a)(mu + eta) - phi(b)(mu - eta))``;
    ``s2 <= 0`` is the point mass at mu."""
    mu, s2, eta = float(mu), float(s2), float(eta)
    if s2 <= 0.0 or math.isnan(s2):
        return mu * mu if abs(mu) > eta else 0.0
    s = math.sqrt(s2)
    a = (eta - mu) / s
    b = (-eta - mu) / s
    m2 = mu * mu + s2
    return m2 * (_sf(a) + _sf(-b)) + s * (_pdf(a) * (mu + eta) - _pdf(b) * (mu - eta))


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
    """Value of information of one system over ``horizon`` = H slots (docs/model.md, decision 21).

    With ``Acl = A - B Phi``, ``N_h = sum_{j<h} A^j W A^j^T`` and ``D = Psi - V``:
    ``sum_{h=1..H} [c(Acl^h x_hat, A^h Psi A^h^T + N_h) - c(Acl^h x_hat, Acl^h D Acl^h^T + A^h V A^h^T + N_h)]
    - sum_{h=0..H-1} tr(Phi^T Y Phi Acl^h D Acl^h^T)``, where ``c(mu, S) = mu^T Q mu + tr(Q S)`` for the
    quadratic cost (every eta = 0; then the mean terms cancel) and ``sum_d Q_dd E[x_d^2 1{|x_d| > eta_d}]``
    (``tail_second_moment`` of the marginals) for the tail cost."""
    A, B, phi = (np.asarray(v, dtype=np.float64) for v in (A, B, Phi))
    Q, Y, W = (np.asarray(v, dtype=np.float64) for v in (Q, Y, W))
    x_hat, psi, V = (np.asarray(v, dtype=np.float64) for v in (x_hat, Psi, V))
    eta = np.asarray(eta, dtype=np.float64)
    H = integer(horizon, "voi_horizon", maximum=1000)
    if H < 1:
        raise invalid("voi_horizon", "1 <= H <= 1000 slots", H)
    d = A.shape[0]
    a_cl = A - mm(B, phi)
    dpsi = psi - V
    k_u = mm(mm(phi.T, Y), phi)
    quadratic = all(float(e) == 0.0 for e in eta)
    P = np.eye(d)
    Ah, Nh = np.eye(d), np.zeros((d, d))
    val = 0.0
    for _ in range(H):
        Nh = mm(mm(A, Nh), A.T) + W
        Ah = mm(A, Ah)
        pd = mm(mm(P, dpsi), P.T)
        val -= trace(mm(k_u, pd))
        P = mm(a_cl, P)
        s_no = mm(mm(Ah, psi), Ah.T)
        s_rx = mm(mm(P, dpsi), P.T) + mm(mm(Ah, V), Ah.T)
        if quadratic:
            val += trace(mm(Q, s_no - s_rx))
        else:
            mu = mm(P, x_hat)
            sn, sr = s_no + Nh, s_rx + Nh
            c_no = c_rx = 0.0
            for i in range(d):
                c_no += float(Q[i, i]) * tail_second_moment(mu[i], sn[i, i], eta[i])
            for i in range(d):
                c_rx += float(Q[i, i]) * tail_second_moment(mu[i], sr[i, i], eta[i])
            val += c_no - c_rx
    return val


# -- Whittle index (whittle.rs) ----------------------------------------------------------------


class WhittleIndex:
    """The Whittle index ``W(h) = h f(h+1) - sum_{j=1..h} f(j)`` with ``f(h) = tr(Q E_h)``,
    ``E_h = sum_{j<h} A^j W A^j^T`` (Tripathi and Modiano, Allerton 2019), per system, carried
    incrementally and reset on a reception. With success probabilities ``p`` (``loss_aware``,
    whittle.rs): ``W_p(h) = p G(h+1) (h - 1 + 1/p) - S(h-1) - G(h)``, ``G(h) = tr(P E_h) +
    ((1-p)/p) tr(P W)``, ``P = Q + (1-p) A^T P A``; +inf past the critical loss rate
    ``(1-p) rho(A)^2 >= 1``; Tripathi and Modiano's where ``p = 1``."""

    def __init__(self, A: list[Array], W: list[Array], Q: list[Array], p: list[float] | None = None) -> None:
        from .lyapunov import dlyap

        self.A = [np.asarray(a, dtype=np.float64) for a in A]
        self.W = [np.asarray(w, dtype=np.float64) for w in W]
        self.Q = [np.asarray(q, dtype=np.float64) for q in Q]
        m = len(self.A)
        self.e_next: list[Array] = [np.zeros_like(a) for a in self.A]
        self.f_next, self.f_sum, self.index = np.zeros(m), np.zeros(m), np.zeros(m)
        self.p = None if p is None else [float(x) for x in p]
        self.P: list[Array | None] = [None] * m
        self.g0 = np.zeros(m)
        self.s_prev, self.g_cur, self.g_next = np.zeros(m), np.zeros(m), np.zeros(m)
        if self.p is not None:
            for i, pi in enumerate(self.p):
                if pi >= 1.0:
                    continue
                try:
                    if not pi > 0.0:
                        raise NotSchurStableError("never reachable")
                    self.P[i] = dlyap(math.sqrt(1.0 - pi) * self.A[i], self.Q[i])
                    self.g0[i] = (1.0 - pi) / pi * self._tr_of(self.P[i], self.W[i])
                except NotSchurStableError:
                    self.g0[i] = math.inf
        for i in range(m):
            self.reset(i)

    @staticmethod
    def _tr_of(q: Array, e: Array) -> float:
        d = e.shape[0]
        t = 0.0
        for r in range(d):
            for c in range(d):
                t += float(q[r, c]) * float(e[c, r])
        return t

    def _tr(self, i: int, e: Array) -> float:
        return self._tr_of(self.Q[i], e)

    def _lossy(self, i: int, h: float) -> float | None:
        if self.p is None or (self.P[i] is None and self.g0[i] != math.inf):
            return None
        if self.P[i] is None:
            return math.inf
        p, g0 = self.p[i], float(self.g0[i])
        g_next, g_cur = float(self.g_next[i]) + g0, float(self.g_cur[i]) + g0
        return p * g_next * (h - 1.0 + 1.0 / p) - float(self.s_prev[i]) - g_cur

    def reset(self, i: int) -> None:
        """Age 1: sum f(1), E_2 = A W A^T + W, f_next = f(2)."""
        self.e_next[i] = self.W[i].copy()
        self.f_sum[i] = 0.0
        self.f_next[i] = self._tr(i, self.e_next[i])
        P = self.P[i]
        self.g_next[i] = 0.0 if P is None else self._tr_of(P, self.e_next[i])
        self.advance(i)
        lossy = self._lossy(i, 1.0)
        self.index[i] = self.f_next[i] - self.f_sum[i] if lossy is None else lossy

    def advance(self, i: int) -> None:
        """Age h to h + 1: f_sum += f(h+1), E_{h+2} = A E_{h+1} A^T + W."""
        self.s_prev[i] = self.f_sum[i]
        self.g_cur[i] = self.g_next[i]
        self.f_sum[i] += self.f_next[i]
        a = self.A[i]
        self.e_next[i] = mm(mm(a, self.e_next[i]), a.T) + self.W[i]
        self.f_next[i] = self._tr(i, self.e_next[i])
        P = self.P[i]
        if P is not None:
            self.g_next[i] = self._tr_of(P, self.e_next[i])

    def update(self, beta_now: ArrayLike) -> None:
        """After a slot, with every system's AoI beta(k)."""
        for i, b in enumerate(np.asarray(beta_now, dtype=np.float64)):
            if b == 1.0:
                self.reset(i)
            else:
                self.advance(i)
                lossy = self._lossy(i, float(b))
                self.index[i] = float(b) * self.f_next[i] - self.f_sum[i] if lossy is None else lossy


# -- drift-plus-penalty on the control cost (dpp.rs) --------------------------------------------


def dpp_weights(
    z_age: ArrayLike, z_power: float, beta: ArrayLike, p_hat: ArrayLike, value: ArrayLike, v: float
) -> Array:
    """``w_m = Z_P p_hat_m - Z_m beta_m(k-1) - V VoI_m`` (docs/model.md, decision 23); the eligible
    system of least negative weight transmits (``ca_choose``'s rule), else nobody."""
    z, b, ph, val = (np.asarray(x, dtype=np.float64) for x in (z_age, beta, p_hat, value))
    return np.array([z_power * ph[m] - z[m] * b[m] - v * val[m] for m in range(z.size)])


def dpp_update(
    z_age: ArrayLike,
    z_power: float,
    beta_now: ArrayLike,
    sent: ArrayLike,
    p_sent: ArrayLike,
    aoi_budget: float,
    power_budget: float,
) -> tuple[Array, float]:
    """``Z_m <- max(Z_m + beta_m(k) - A_bar, 0)``, ``Z_P <- max(Z_P + sum_m a_m p_hat_m - P_bar, 0)``
    (dpp.rs ``update``), with ``sent`` the systems that transmitted and ``p_sent`` their power."""
    z, b, ps = (np.asarray(x, dtype=np.float64) for x in (z_age, beta_now, p_sent))
    a = np.asarray(sent, dtype=bool)
    new = np.array([max(z[m] + b[m] - aoi_budget, 0.0) for m in range(z.size)])
    power = 0.0
    for m in range(z.size):
        if a[m]:
            power += float(ps[m])
    return new, max(z_power + power - power_budget, 0.0)
