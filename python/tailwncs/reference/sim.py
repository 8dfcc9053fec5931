"""Whole-horizon WNCS simulator, numpy reference of ``crates/tailcore/src/sim.rs`` (docs/model.md; Algorithm 1 step 2).

A plain loop, one run, one slot and one plant at a time, built from the reference kernels. Per slot k:

1. every controller predicts its state (x_hat, Psi) from what it knows before this slot's reception;
2. every system draws its channel F, its transmit power p and whether it can reach gamma_0;
3. the scheduler picks at most one sensor;
4. the scheduled sensor transmits; if it is eligible the MMSE receiver decodes x_tilde = G y;
5. AoI and (for the control-aware scheduler) the virtual queues are updated;
6. each controller applies its policy to the state it has, costs accumulate, the predictors are
   updated and the plants step; a state that is non-finite or beyond ``divergence_bound`` stops the run.

It takes the flat config dict of :func:`tailwncs.sim.build_config` and returns the same
:class:`tailwncs.sim.Result` as :func:`tailwncs.simulate`. Given the same ``injected`` draws the two
agree to round-off; without them the reference draws its own normals and uniforms from
``np.random.default_rng([seed, run_index])`` (a different stream from the Rust core's, in the same layout).

Round-off differences between the two cores stay at round-off in a well-controlled closed loop, but
not everywhere: an unstable or chaotic closed loop amplifies them, and the ARIMA fit (whose
Levenberg-Marquardt steps are accepted on a strict decrease of the sum of squares) resolves its
parameters only to about sqrt(eps) and is chaotic in its input on short windows. For those cases
:func:`simulate_config` can *follow* another simulation's trajectory, so that every slot starts
from the same state and the two cores can still be compared slot by slot.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InvalidInputError, NotPositiveDefiniteError, NotSchurStableError, SingularMatrixError
from ..scenario import Scenario
from ..sim import Method, Result, build_config, result_from_raw
from ._linalg import mm, solve
from .arima import arima_fit, arima_forecast
from .channel import (
    channel_from_normals,
    check_symmetric,
    is_positive_definite,
    mmse,
    receive_as_published,
    success_probability,
    transmit_power,
)
from .gpr import _fit_ml, posterior
from .lyapunov import dlyap, fit_gain, g_l, upsilon_gamma
from .observation import policy_input
from .policy import is_stochastic, offline_gain, sample_action
from .scheduler import (
    NUM_FEATURES,
    WhittleIndex,
    ca_queue_update,
    ca_weights,
    class_features,
    dpp_update,
    dpp_weights,
    rank,
    scheduler_features,
    scorer_inputs,
    scorer_scores,
    top_by,
    voi_value,
)

Array = NDArray[np.float64]

__all__ = ["draw_counts", "make_injected", "simulate", "simulate_config"]


# ----------------------------------------------------------------------------------------------
# Random draws.
# ----------------------------------------------------------------------------------------------


def draw_counts(channel: str, d: int) -> tuple[int, int]:
    """(normals per channel draw, rows of F): (2 D^2, 2D) for the complex channel, (D^2, D) for the real one."""
    if channel == "complex":
        return 2 * d * d, 2 * d
    return d * d, d


def _draw_run(
    rng: np.random.Generator, horizon: int, m: int, d: int, nh: int, rows: int, n: int, nr: int, c: int = 1
) -> dict[str, Array]:
    """One run's standard normals and uniforms, in the layout of draws.rs ``Injected`` without the
    run axis (C sub-channels: C channel draws per system and C uniforms per slot)."""
    return {
        "plant": rng.standard_normal((horizon, m, d)),
        "channel": rng.standard_normal((horizon, m, c * nh)),
        "receiver": rng.standard_normal((horizon, m, rows)),
        "uniform": rng.random(horizon) if c == 1 else rng.random((horizon, c)),
        "policy": rng.standard_normal((horizon, m, n)),
        "restarts": rng.random((horizon, m, nr)),
    }


def _restart_draws(gpr_hyper: str, restarts: int, d: int) -> int:
    """Uniforms per refit of one system: D x restarts x 2 with ``gpr_hyper = "per-slot"``, else 0."""
    return d * int(restarts) * 2 if gpr_hyper == "per-slot" else 0


#: Age bins of the prediction-error accumulator (sim.rs ``AGE_BINS``).
AGE_BINS = 30
#: The slot from which RRARIMATail.py fits its 50-entry window (predictor/arima.rs PUBLISHED_SWITCH).
ARIMA_PUBLISHED_SWITCH = 55

INJECTED_KEYS = ("plant", "channel", "receiver", "uniform", "policy", "restarts")


def make_injected(scenario: Scenario, runs: int, horizon: int, seed: int) -> dict[str, Array]:
    """Pre-drawn standard normals and uniforms for ``simulate(..., injected=...)``, both cores.

    Keys and shapes (draws.rs ``Injected``): ``plant`` (R, K, M, D), ``channel`` (R, K, M, C nh) with
    nh = 2 D^2 for the complex channel and D^2 for the real one (the C sub-channels' draws one
    after another), ``receiver`` (R, K, M, rows) with rows = 2D (complex) or D (real), ``uniform``
    (R, K), or (R, K, C) on C > 1 sub-channels, ``policy`` (R, K, M, N) normals of a
    stochastic policy, ``restarts`` (R, K, M, D x gpr_restarts x 2) uniforms of the GPR refit's
    starting points (empty unless ``gpr_hyper = "per-slot"``). Run r is drawn from
    ``np.random.default_rng([seed, r])``, the stream the reference simulator uses for run r without
    injected draws.
    """
    m, d, n = scenario.num_systems, scenario.state_dim, scenario.action_dim
    nh, rows = draw_counts(scenario.channel, d)
    nr = _restart_draws(scenario.gpr_hyper, scenario.gpr_restarts, d)
    c = scenario.channels
    parts = [_draw_run(np.random.default_rng([seed, r]), horizon, m, d, nh, rows, n, nr, c) for r in range(runs)]
    return {key: np.stack([p[key] for p in parts]) for key in INJECTED_KEYS}


def _injected_run(sim: _Sim, inj: Mapping[str, Any], r: int) -> dict[str, Array]:
    """Run r (indexed from 0 within the call) of the injected draws, checked against sim.rs's sizes."""
    runs, horizon, m, d, c = int(sim.run["runs"]), sim.horizon, sim.m, sim.d, sim.c
    nr = _restart_draws("per-slot" if sim.gpr_refit else "fixed", sim.gpr_restarts, d)
    per = {"plant": d, "channel": c * sim.nh, "receiver": sim.rows, "policy": sim.n, "restarts": nr}
    out: dict[str, Array] = {}
    for key, w in per.items():
        a = np.asarray(inj[key], dtype=np.float64).ravel()
        if a.size != runs * horizon * m * w:
            raise InvalidInputError(
                f"invalid `injected.{key}`: expected {runs * horizon * m * w} values "
                f"(runs x horizon x systems x draws), got {a.size}"
            )
        out[key] = a.reshape(runs, horizon, m, w)[r]
    u = np.asarray(inj["uniform"], dtype=np.float64).ravel()
    if u.size != runs * horizon * c:
        raise InvalidInputError(
            f"invalid `injected.uniform`: expected {runs * horizon * c} values (runs x horizon x channels), "
            f"got {u.size}"
        )
    out["uniform"] = u.reshape(runs, horizon)[r] if c == 1 else u.reshape(runs, horizon, c)[r]
    return out


# ----------------------------------------------------------------------------------------------
# Policies: the config's specs in the form tailwncs.reference.policy takes.
# ----------------------------------------------------------------------------------------------


def _reference_policy(spec: Mapping[str, Any], d: int, n: int) -> dict[str, Any]:
    """The policy spec of ``build_config`` (MLP layers as ``{"weight", "bias"}`` dicts) as a spec of
    :mod:`tailwncs.reference.policy` (layers as ``(W, b)`` pairs, the zero policy's N explicit)."""
    kind = spec["kind"]
    if kind == "zero":
        return {"kind": "zero", "n": n}
    if kind == "linear":
        return {"kind": "linear", "K": np.asarray(spec["K"], dtype=np.float64).reshape(n, d)}
    if kind == "gaussian":
        return {
            "kind": "gaussian",
            "mean": np.asarray(spec["mean"], dtype=np.float64).reshape(n, d),
            "std": np.asarray(spec["std"], dtype=np.float64).reshape(n, d),
        }
    layers = []
    for layer in spec["layers"]:
        if isinstance(layer, Mapping):
            layers.append((np.asarray(layer["weight"], dtype=np.float64), np.asarray(layer["bias"], dtype=np.float64)))
        else:
            w, b = layer
            layers.append((np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)))
    out: dict[str, Any] = {"kind": "mlp", "layers": layers}
    for key in ("activation", "squash", "out_scale", "out_offset", "observation"):
        if key in spec:
            out[key] = spec[key]
    return out


def gap_residual(A: Array, e: Array, g: int) -> Array:
    """predictor/residual.rs: the constant per-step residual r that the model turns into the gap
    e over g steps, sum_{i<g} A^i r = e (e / g if that sum of powers is singular)."""
    S, Ai = np.zeros_like(A), np.eye(A.shape[0])
    for _ in range(g):
        S, Ai = S + Ai, mm(Ai, A)
    try:
        return solve(S, e)
    except np.linalg.LinAlgError:
        return e / g


# ----------------------------------------------------------------------------------------------
# Per-system state.
# ----------------------------------------------------------------------------------------------


@dataclass
class _System:
    """What one plant and its controller hold during a run (``SysState`` in sim.rs)."""

    x: Array  # true plant state
    last_rx: Array  # last received estimate (x0 before the first reception)
    beta: float = 1.0  # AoI
    queues: Array = field(default_factory=lambda: np.zeros(3))  # (Q_B, Q_P, Q_C)
    # GPR: times and states of the training entries (the last receptions, or the per-slot series).
    obs_t: deque[float] = field(default_factory=deque)
    obs_x: deque[Array] = field(default_factory=deque)
    gp_stale: bool = False  # entries changed since the posterior was built
    gp_post: list[tuple[Array, float, float, float]] | None = None  # per-dimension fits (refit)
    # Residual GPR: residual samples, the anchor (last reception) slot, the plain and corrected
    # model rollouts and the open-loop covariance.
    res_t: deque[float] = field(default_factory=deque)
    res_r: deque[Array] = field(default_factory=deque)
    anchor_k: int = 0
    plain: Array = field(default_factory=lambda: np.zeros(0))
    rx: Array = field(default_factory=lambda: np.zeros(0))
    rp: Array = field(default_factory=lambda: np.zeros((0, 0)))
    # ARIMA: per-dimension series of the states the controller used, warm starts and residual variances.
    series: list[deque[float]] = field(default_factory=list)
    arima_params: list[Array | None] = field(default_factory=list)
    arima_sigma2: Array = field(default_factory=lambda: np.zeros(0))
    # Kalman and EKF predictors: the rolled-forward mean and covariance.
    kx: Array = field(default_factory=lambda: np.zeros(0))
    kp: Array = field(default_factory=lambda: np.zeros((0, 0)))
    # (used state, action) pairs of the online gain fit, eq. (12).
    gains: deque[tuple[Array, Array]] = field(default_factory=deque)
    # Accumulated costs.
    stab: float = 0.0
    ctrl: float = 0.0
    aoi: float = 0.0
    pow: float = 0.0


def _css_residual_variance(y: Array, order: tuple[int, int, int], params: Array) -> float:
    """Residual variance of a CSS fit: ``sum_{t >= p} e_t^2 / max(n - p, 1)`` on the d-times
    differenced series (``arima_fit_ws`` in arima.rs), with
    ``e_t = z_t - c - sum_i phi_i z_{t-1-i} - sum_j theta_j e_{t-1-j}`` and e_t = 0 for t < p."""
    p, d, q = order
    z = np.array(y, dtype=np.float64)
    for _ in range(d):
        z = z[1:] - z[:-1]
    n = z.size
    c, phi, theta = params[0], params[1 : 1 + p], params[1 + p :]
    e = np.zeros(n)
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
    return sse / max(n - p, 1)


# ----------------------------------------------------------------------------------------------
# The simulation.
# ----------------------------------------------------------------------------------------------


def _tail_indicator(kind: str, x: Array, eta: Array) -> bool:
    """The tail indicator f of the stability cost (``stage_cost`` in sim.rs): ``any`` |x_d| > eta_d;
    ``position`` |x_0| > eta_0; ``directional`` (the authors' ``cal_cost``): 0 only when
    |x_0| <= eta_0 and the velocity lies in the band of width eta_1 pointing back to the origin."""
    if kind == "any":
        return bool(np.any(np.abs(x) > eta))
    if kind == "position":
        return bool(abs(x[0]) > eta[0])
    toward = (0.0 <= x[1] <= eta[1]) if x[0] < 0 else (-eta[1] <= x[1] <= 0.0)
    return not (abs(x[0]) <= eta[0] and toward)


def _cart_pole(p: Mapping[str, Any], x: Array, u: float, jacobian: bool) -> tuple[Array, Array | None]:
    """``CartPole::step_with_jacobian`` (plant.rs): gymnasium's ``CartPole-v1`` accelerations in
    its order of operations, one explicit Euler step of ``dt``, and F = df/dx = I + dt J."""
    g, mc, mp, length, t = (float(p[k]) for k in ("gravity", "masscart", "masspole", "length", "dt"))
    theta, omega = float(x[2]), float(x[3])
    sin, cos = math.sin(theta), math.cos(theta)
    total = mp + mc
    ml = mp * length
    temp = (u + ml * (omega * omega) * sin) / total
    den = length * (4.0 / 3.0 - mp * (cos * cos) / total)
    thetaacc = (g * sin - cos * temp) / den
    xacc = temp - ml * thetaacc * cos / total
    nxt = np.array([x[0] + t * x[1], x[1] + t * xacc, x[2] + t * x[3], x[3] + t * thetaacc])
    if not jacobian:
        return nxt, None
    dtemp_dtheta = ml * (omega * omega) * cos / total
    dtemp_domega = 2.0 * ml * omega * sin / total
    dden_dtheta = length * 2.0 * mp * cos * sin / total
    dnum_dtheta = g * cos + sin * temp - cos * dtemp_dtheta
    dth_dtheta = (dnum_dtheta - thetaacc * dden_dtheta) / den
    dth_domega = -cos * dtemp_domega / den
    dx_dtheta = dtemp_dtheta - ml / total * (dth_dtheta * cos - thetaacc * sin)
    dx_domega = dtemp_domega - ml / total * cos * dth_domega
    F = np.array(
        [
            [1.0, t, 0.0, 0.0],
            [0.0, 1.0, t * dx_dtheta, t * dx_domega],
            [0.0, 0.0, 1.0, t],
            [0.0, 0.0, t * dth_dtheta, 1.0 + t * dth_domega],
        ]
    )
    return nxt, F


def _pendulum(p: Mapping[str, Any], x: Array, u: float, jacobian: bool) -> tuple[Array, Array | None]:
    """``Pendulum::step_with_jacobian`` (plant.rs): theta'' = (g / l) sin(theta) - damping theta' +
    u / (m l^2), one explicit Euler step of ``dt``, F = [[1, dt], [dt (g / l) cos(theta), 1 - dt damping]]."""
    g, mass, length, damping, t = (float(p[k]) for k in ("gravity", "mass", "length", "damping", "dt"))
    acc = (g / length) * math.sin(x[0]) - damping * x[1] + u / (mass * length * length)
    nxt = np.array([x[0] + t * x[1], x[1] + t * acc])
    if not jacobian:
        return nxt, None
    return nxt, np.array([[1.0, t], [t * (g / length) * math.cos(x[0]), 1.0 - t * damping]])


#: The plants stepped by one Euler step of their dynamics, then x' += w (plant.rs).
_EULER_PLANTS = {"cart_pole": _cart_pole, "pendulum": _pendulum}


def step_plant(plant: Mapping[str, Any], A: Array, B: Array, x: Array, u: Array, w: Array) -> Array:
    """A plant's transition (``plant::step_plant``) for the plant's wire mapping ``plant``
    (``{"model": .., parameters}``, ``SystemConfig.plant_wire``): eq. (1); the mountain car of
    Section V, v' = v + u + alpha sin(b delta) + w_2, delta' = delta + v' + w_1; the cart-pole and
    the pendulum, one explicit Euler step of their dynamics, plus w."""
    model = plant["model"]
    if model == "mountain_car":
        alpha, b = float(plant.get("alpha", 0.0)), float(plant.get("b", 0.0))
        v_next = x[1] + u[0] + alpha * math.sin(b * x[0]) + w[1]
        d_next = x[0] + v_next + w[0]
        return np.array([d_next, v_next])
    if model in _EULER_PLANTS:
        return _EULER_PLANTS[model](plant, x, float(u[0]), False)[0] + w
    return mm(A, x) + mm(B, u) + w


def ekf_step(
    plant: Mapping[str, Any], A: Array, B: Array, W: Array, x: Array, P: Array, u: Array
) -> tuple[Array, Array]:
    """predictor/ekf.rs ``ekf_step``: the plant's noise-free map and F P F^T + G W G^T with the
    Jacobians at x; on a linear plant ``kalman``'s step (A x + B u, A P A^T + W)."""
    model = plant["model"]
    if model in _EULER_PLANTS:
        # w is added after the step: G = I.
        nxt, F = _EULER_PLANTS[model](plant, x, float(u[0]), True)
        return nxt, mm(mm(F, P), F.T) + W
    if model != "mountain_car":
        return mm(A, x) + mm(B, u), mm(mm(A, P), A.T) + W
    # F = df/dx at x; G W G^T with G = df/dw = [[1, 1], [0, 1]] (w_2 enters delta' through v').
    alpha, b = float(plant.get("alpha", 0.0)), float(plant.get("b", 0.0))
    c = alpha * b * math.cos(b * x[0])
    F = np.array([[1.0 + c, 1.0], [c, 1.0]])
    gwg = np.array(
        [
            [(W[0, 0] + W[1, 0]) + (W[0, 1] + W[1, 1]), W[0, 1] + W[1, 1]],
            [W[1, 0] + W[1, 1], W[1, 1]],
        ]
    )
    return step_plant(plant, A, B, x, u, np.zeros(2)), mm(mm(F, P), F.T) + gwg


class _Sim:
    """The config unpacked once (``Prepared`` in sim.rs), and ``run_one``."""

    def __init__(self, cfg: Mapping[str, Any]) -> None:
        self.cfg = cfg
        systems, ch, sc = cfg["systems"], cfg["channel"], cfg["scheduler"]
        pr, co, run = cfg["predictor"], cfg["control"], cfg["run"]
        self.ch, self.sc, self.pr, self.co, self.comm, self.run = ch, sc, pr, co, cfg["comm"], run
        self.d, self.n = int(cfg["d"]), int(cfg["n"])
        self.m = len(systems)
        self.horizon = int(run["horizon"])

        def stack(key: str, shape: tuple[int, ...]) -> Array:
            return np.stack([np.asarray(s[key], dtype=np.float64).reshape(shape) for s in systems])

        d, n = self.d, self.n
        self.A, self.B, self.W = stack("a", (d, d)), stack("b", (d, n)), stack("w", (d, d))
        self.L, self.Q, self.Y = stack("w_factor", (d, d)), stack("q", (d, d)), stack("y", (n, n))
        self.eta, self.x0 = stack("eta", (d,)), stack("x0", (d,))
        self.plant = [dict(s["plant"]) for s in systems]
        self.u_min, self.u_max = float(co["u_min"]), float(co["u_max"])
        index = [int(s["policy"]) for s in systems]
        specs = [_reference_policy(p, self.d, self.n) for p in co["policies"]]
        self.policy = [specs[i] for i in index]
        self.action_scale = float(co["action_scale"])
        self.warmup = int(run["warmup_slots"])
        self.tail = [s["tail"] for s in systems]
        gains = [offline_gain(s, self.d, self.n, self.u_min, self.u_max) * self.action_scale for s in specs]
        self.offline_gain = [gains[i] for i in index]
        self.S = np.asarray(ch["s_prior"], dtype=np.float64).reshape(d, d)
        check_symmetric("S", self.S)
        if not is_positive_definite(self.S):
            raise NotPositiveDefiniteError("`S` is not positive definite")
        self.omega = np.asarray(ch["omega_obs"], dtype=np.float64).reshape(d, d)
        self.channel, self.power = ch["kind"], ch["power"]["kind"]
        self.p_mw = float(ch["power"].get("p_mw", 0.0))
        self.nh, self.rows = draw_counts(self.channel, self.d)
        # Receiver noise variance per real dimension: N0/2 for the complex channel, N0 for the real one.
        self.nv = 0.5 * ch["n0"] if self.channel == "complex" else float(ch["n0"])
        self.p_max = float(ch["p_max_mw"])
        # The fading (channel.rs `Fading`): Gauss-Markov in time, scaled by each path loss.
        self.fading_rho = float(ch.get("fading_rho", 0.0))
        self.fading_innov = math.sqrt(1.0 - self.fading_rho * self.fading_rho)
        self.gains = [float(s.get("gain", 1.0)) for s in systems]
        self.amp = [math.sqrt(g) for g in self.gains]
        # With ``loss_aware``, every system's success probability (docs/model.md decision 30).
        self.success = (
            [success_probability(ch, self.d, float(s.get("gain", 1.0))) for s in systems]
            if sc.get("loss_aware", False)
            else None
        )
        self._fade: list[Array | None] = [None] * self.m
        self.scheduler = sc["kind"]
        # The residual GP is the GP predictor over the model rollout's residuals.
        self.residual = pr["kind"] == "gpr_residual"
        self.predictor = "gpr" if self.residual else pr["kind"]
        self.c = int(ch["channels"])
        order = pr["arima"]["order"]
        self.order = (int(order["p"]), int(order["d"]), int(order["q"]))
        self.arima_window = int(pr["arima"]["window"])
        # The scripts' bugs (docs/model.md decision 26), each off by default.
        self.arima_published = pr["arima"]["data"] == "as_published"
        self.receiver_published = ch["receiver"] == "as_published"
        self.last_system_bound = bool(sc["last_system_bound"])
        if pr["shadows"]:
            raise InvalidInputError(
                "invalid `shadow_predictors`: the reference simulator has no shadow predictors (the core's "
                "are checked against its own predictors on a loop they cannot change)"
            )
        gp = pr["gpr"]
        hyper = gp["hyper"]
        self.gpr = (hyper["h"], hyper["l"], hyper["s"], hyper["noise"])
        self.gpr_kernel, self.gpr_data = gp["kernel"], gp["data"]
        self.gpr_window = int(gp["window"])
        self.gpr_lag, self.gpr_refit = int(gp["lag"]), gp["refit"] == "per-slot"
        self.gpr_restarts = int(gp["restarts"])
        self.gpr_lo = np.log([gp["bounds"]["amp"][0], gp["bounds"]["l"][0]])
        self.gpr_hi = np.log([gp["bounds"]["amp"][1], gp["bounds"]["l"][1]])
        self.bound = float(run["divergence_bound"])
        # The learned scheduler's scorer (docs/model.md, decision 25) and its threshold.
        self.scheduler_net = sc.get("scorer")
        #: Every system's class descriptors (what a scorer with 9 inputs and the training
        #: environment's observation add after the features).
        self.class_rows = np.array(
            [class_features(self.A[m], self.Q[m], self.W[m], self.gains[m]) for m in range(len(systems))]
        )
        self.nobody = -math.inf
        if self.scheduler == "learned":
            if not isinstance(self.scheduler_net, Mapping):
                raise InvalidInputError(
                    f"invalid `scheduler.scorer`: expected a scorer dict for the learned scheduler, got "
                    f"{type(self.scheduler_net).__name__}"
                )
            self.nobody = float(self.scheduler_net.get("nobody", -math.inf))
        # Set by ``_run(..., external=True)`` after each slot's control stage: the slot's stage
        # costs (stability, control) per system and what happened on the uplink.
        self.last_slot_costs: tuple[Array, Array] | None = None
        self.last_slot: dict[str, Any] | None = None

    # -- step 1: prediction ------------------------------------------------------------------

    def predict(self, s: _System, m: int, k: int, draws: Mapping[str, Array]) -> tuple[Array, Array]:
        """The controller's (x_hat, Psi) for slot k, before this slot's reception (``predict`` of
        the predictors in predictor/*.rs)."""
        W = self.W[m]
        if self.predictor == "none":
            return s.last_rx.copy(), W.copy()
        if self.predictor in ("kalman", "ekf"):  # both roll (kx, kp) forward in update_predictor
            return s.kx.copy(), s.kp.copy()
        if self.predictor == "gpr" and self.residual:
            _, var = self.residual_gp(s, float(k))
            return s.rx.copy(), s.rp + var * np.eye(self.d)
        if self.predictor == "gpr":
            return self.predict_gpr(s, m, k, draws)
        # ARIMA, per dimension, on the series of used states.
        p, dd, q = self.order
        x_hat = s.last_rx.copy()
        fits = len(s.series[0]) > 0 if self.arima_published else len(s.series[0]) >= p + dd + q + 2
        if fits:
            for i in range(self.d):
                y = self.arima_data(s, i, k)
                try:
                    params = arima_fit(y, self.order, s.arima_params[i])
                    sigma2 = _css_residual_variance(y, self.order, params)
                    f = arima_forecast(y, self.order, params)
                except InvalidInputError:  # non-finite data or parameters: the fit failed
                    params, sigma2, f = None, math.nan, math.nan
                if math.isfinite(f) and math.isfinite(sigma2):
                    x_hat[i] = f
                    s.arima_sigma2[i] = sigma2
                    s.arima_params[i] = params
                else:  # hold the last value, start the next fit afresh
                    x_hat[i] = s.series[i][-1]
                    s.arima_sigma2[i] = W[i, i]
                    s.arima_params[i] = None
            return x_hat, np.diag(s.arima_sigma2)
        if s.series[0]:
            x_hat = np.array([s.series[i][-1] for i in range(self.d)])
        return x_hat, W.copy()

    def arima_data(self, s: _System, i: int, k: int) -> Array:
        """What dimension i's ARIMA is fitted to at slot k: the series, or as ``RRARIMATail.py``
        builds it (``fill_data`` in predictor/arima.rs)."""
        if not self.arima_published:
            return np.array(s.series[i], dtype=np.float64)
        if k < ARIMA_PUBLISHED_SWITCH:
            # systems_schedule[i, m, n, :]: slots 0..k-1 filled, k..K still zero.
            filled = list(s.series[i])[-k:] if k else []
            return np.concatenate([np.array(filled, dtype=np.float64), np.zeros(self.horizon + 1 - len(filled))])
        # dataset[count] = systems_schedule[j, m, n, k - count] with j = D - 1 left over from a loop.
        last = list(s.series[self.d - 1])[::-1][: self.arima_window - 1]
        return np.array([0.0, *last], dtype=np.float64)

    def residual_gp(self, s: _System, t: float) -> tuple[Array, float]:
        """GP mean and latent variance of the per-step model residual at time t (predictor/residual.rs);
        zero without samples or when the kernel matrix cannot be factored."""
        if not s.res_t:
            return np.zeros(self.d), 0.0
        h, l, sp, noise = self.gpr  # noqa: E741
        post = posterior(self.gpr_kernel, np.array(s.res_t), np.array(s.res_r), t, h, l, sp, noise)
        if post is None:
            return np.zeros(self.d), 0.0
        return np.asarray(post[0], dtype=np.float64), float(post[1])

    def observe_residual(self, s: _System, m: int, k: int, fresh: tuple[Array, Array] | None, u: Array) -> None:
        """predictor/residual.rs ``observe``: at a reception the gap's residual e = x_tilde - x_plain is
        divided over the g steps as r with sum_{i<g} A^i r = e and recorded at the gap's centre; then both
        rollouts step with the model and the action, the corrected one adding the GP mean at k + 1."""
        A, B, W = self.A[m], self.B[m], self.W[m]
        if fresh is not None:
            g = k - s.anchor_k
            if g >= 1:
                r = gap_residual(A, fresh[0] - s.plain, g)
                if np.all(np.isfinite(r)):
                    s.res_t.append((s.anchor_k + 1 + k) / 2.0)
                    s.res_r.append(r)
            s.anchor_k = k
            s.plain, s.rx, s.rp = fresh[0].copy(), fresh[0].copy(), fresh[1].copy()
        r_next, _ = self.residual_gp(s, float(k + 1))
        s.plain = mm(A, s.plain) + mm(B, u)
        s.rx = mm(A, s.rx) + mm(B, u) + r_next
        s.rp = mm(mm(A, s.rp), A.T) + W

    def predict_gpr(self, s: _System, m: int, k: int, draws: Mapping[str, Array]) -> tuple[Array, Array]:
        """predictor/gpr.rs: the posterior at k of the training entries (all receptions kept, or
        the series without its newest ``gpr_lag``); with ``per-slot`` hyperparameters (h, l) are
        refit per dimension whenever the entries changed, from (gpr_h, gpr_l) and the slot's
        restart uniforms."""
        W = self.W[m]
        n = len(s.obs_t) if self.gpr_data == "receptions" else max(len(s.obs_t) - self.gpr_lag, 0)
        if n == 0:
            return s.last_rx.copy(), W.copy()
        t = np.array(list(s.obs_t)[:n])
        X = np.array(list(s.obs_x)[:n])
        h, l, sp, noise = self.gpr  # noqa: E741
        if not self.gpr_refit:
            post = posterior(self.gpr_kernel, t, X, float(k), h, l, sp, noise)
            if post is None:
                return s.last_rx.copy(), W.copy()
            return np.asarray(post[0], dtype=np.float64), float(post[1]) * np.eye(self.d)
        if s.gp_stale:  # refit on the changed window with this slot's restart draws
            u = draws["restarts"][k, m].reshape(self.d, self.gpr_restarts, 2)
            fits = []
            for i in range(self.d):
                starts = [self.gpr_lo + ui * (self.gpr_hi - self.gpr_lo) for ui in u[i]]
                hi_, li_, _ = _fit_ml(self.gpr_kernel, t, X[:, i], h, l, sp, noise, self.gpr_lo, self.gpr_hi, starts)
                fits.append((X[:, i].copy(), hi_, li_, sp))
            s.gp_post = fits
            s.gp_stale = False
        assert s.gp_post is not None
        x_hat, psi = np.zeros(self.d), np.zeros((self.d, self.d))
        for i, (y, hi_, li_, _) in enumerate(s.gp_post):
            post = posterior(self.gpr_kernel, t, y[:, None], float(k), hi_, li_, sp, noise)
            if post is None:
                return s.last_rx.copy(), W.copy()
            x_hat[i], psi[i, i] = float(post[0][0]), post[1]
        return x_hat, psi

    # -- step 3: the control-aware scheduler's inputs ----------------------------------------

    def current_gain(self, s: _System, m: int) -> tuple[Array, bool]:
        """Phi of eq. (12), ``u ~ -Phi x``, fitted by least squares to the last gain_window (used, u)
        pairs, or the policy's offline fit while fewer exist; also whether the fit was singular
        (X of rank below D, or not finite: then the offline fit is used too).

        Both cores solve the column-equilibrated normal equations (``fit_gain_normal``)."""
        if len(s.gains) < self.co["gain_window"]:
            return self.offline_gain[m], False
        X = np.array([x for x, _ in s.gains])
        U = np.array([u for _, u in s.gains])
        try:
            return fit_gain(X, U), False
        except (SingularMatrixError, InvalidInputError):
            return self.offline_gain[m], True

    def mmse_cov(self, F: Array, p: float) -> Array:
        """V of eq. (5) with noise variance nv; with p = 0 (a silent system) nothing is learnt: V = S."""
        if p <= 0.0:
            return self.S.copy()
        return mmse(F, self.S, p, self.nv)[1]

    # -- the run -----------------------------------------------------------------------------

    # -- the slot's stages (slot.rs) ------------------------------------------------------------

    def fading(self, m: int, z: Array) -> Array:
        """System m's channel normals of this slot turned into its fading: h = rho h_prev +
        sqrt(1 - rho^2) z (h = z at the first slot drawn), times sqrt(gain)."""
        if self.fading_rho != 0.0:
            prev = self._fade[m]
            h = z.copy() if prev is None else self.fading_rho * prev + self.fading_innov * z
            self._fade[m] = h
            z = h
        a = self.amp[m]
        return z * a if a != 1.0 else z

    def channels_stage(self, k: int, draws: Mapping[str, Array]) -> dict[str, Any]:
        """Each system's fading, power and eligibility on each of the C sub-channels, row-major
        over (system, channel), and its best channel: the eligible one of least power (ties to
        the lowest index), else the one of least power."""
        M, C = self.m, self.c
        F, p_tx, elig = [], np.zeros(M * C), np.zeros(M * C, dtype=bool)
        best = np.zeros(M, dtype=np.int64)
        rel_gain = np.zeros(M)
        for m in range(M):
            z = self.fading(m, np.asarray(draws["channel"][k, m], dtype=np.float64)).reshape(C, -1)
            b: tuple[int, float, bool, float] | None = None
            for ch in range(C):
                f, h2 = channel_from_normals(self.channel, z[ch], self.omega)
                F.append(f)
                j = m * C + ch
                p_tx[j], elig[j] = transmit_power(
                    self.power, h2, self.ch["gamma0"], self.ch["n0"], self.ch["bandwidth"], self.p_max, self.p_mw
                )
                p, ok = float(p_tx[j]), bool(elig[j])
                if b is None or (ok and not b[2]) or (ok == b[2] and p < b[1]):
                    b = (ch, p, ok, float(h2))
            assert b is not None
            best[m] = b[0]
            rel_gain[m] = b[3] / (self.gains[m] * float(self.d * self.d))
        j_best = np.arange(M) * C + best
        return {
            "F": F,
            "p_tx": p_tx,
            "elig": elig,
            "best": best,
            "p_best": p_tx[j_best],
            "p_hat": p_tx[j_best] / self.p_max,
            "elig_any": elig[j_best],
            "rel_gain": rel_gain,
        }

    def price_stage(
        self,
        st: list[_System],
        pred: list[tuple[Array, Array]],
        up: Mapping[str, Any],
        betas: Array,
        whittle: WhittleIndex | None,
        dpp_z: Array,
        dpp_zp: float,
    ) -> dict[str, Any]:
        """The rule's per-system score, each system on its best channel: eq. (22)'s weights from
        G_l(c) (control_aware), the value of information (voi; dpp's weights), the Whittle index,
        the scorer network's output on the features of docs/model.md decision 25 (learned; ``features``
        (M, 6) also for the externally driven ``external``, whose score is None)."""
        M, D = self.m, self.d
        out: dict[str, Any] = {"score": None, "gl": np.zeros(M), "gain_fallbacks": 0, "z_fallbacks": 0}
        if self.scheduler == "whittle":
            assert whittle is not None
            out["score"] = whittle.index.copy()
        if self.scheduler == "opportunistic":  # opportunistic.rs: W_m(h) r_m(k)
            assert whittle is not None
            out["score"] = np.array(
                [w if w == math.inf else w * float(g) for w, g in zip(whittle.index, up["rel_gain"], strict=True)]
            )
        if self.scheduler not in ("control_aware", "voi", "dpp", "learned", "external"):
            return out
        value = np.zeros(M)
        shared = None
        if self.last_system_bound:  # Proposed.py / LQR.py: the last system's gain for every system
            shared = self.current_gain(st[M - 1], M - 1)
            out["gain_fallbacks"] += int(shared[1])
        for m in range(M):
            s, (x_hat, psi) = st[m], pred[m]
            if shared is None:
                phi, singular = self.current_gain(s, m)
                out["gain_fallbacks"] += int(singular)
            else:
                phi = shared[0]
            j = m * self.c + int(up["best"][m])
            V = self.mmse_cov(up["F"][j], float(up["p_best"][m]))
            if self.scheduler == "control_aware" and shared is not None and m != M - 1:
                continue
            if self.scheduler == "control_aware":
                try:
                    Z = dlyap(self.A[m] - mm(self.B[m], phi), np.eye(D))
                except NotSchurStableError:
                    Z = np.eye(D)
                    out["z_fallbacks"] += 1
                ups, gam = upsilon_gamma(self.A[m], self.B[m], phi, Z, x_hat, psi, V, self.W[m], self.sc["zeta"])
                out["gl"][m] = g_l(ups, gam)
            else:
                value[m] = voi_value(
                    self.A[m], self.B[m], phi, self.Q[m], self.Y[m], self.W[m], self.eta[m],
                    x_hat, psi, V, self.sc["voi_horizon"],
                )  # fmt: skip
        if self.scheduler == "control_aware" and shared is not None:
            out["gl"][:] = out["gl"][M - 1]  # m_u_sup, read after the system loop
        if self.success is not None and self.scheduler in ("voi", "dpp"):
            # VoI_m / p_m (voi.rs ``weigh``).
            inv = [1.0 / p if p > 0.0 else math.inf for p in self.success]
            value = np.array([float(value[m]) * inv[m] for m in range(M)])
        if self.scheduler == "control_aware":
            out["score"] = ca_weights(np.array([s.queues for s in st]), betas, up["p_hat"])
        elif self.scheduler == "voi":
            out["score"] = value
        elif self.scheduler in ("learned", "external"):
            x_hats = np.array([x_hat for x_hat, _ in pred])
            psis = np.array([psi for _, psi in pred])
            out["features"] = scheduler_features(betas, up["elig_any"], up["p_hat"], self.Q, x_hats, psis, value)
            if self.scheduler == "learned":
                f = out["features"]
                if scorer_inputs(self.scheduler_net) != NUM_FEATURES:
                    f = np.hstack([f, self.class_rows])
                out["score"] = scorer_scores(self.scheduler_net, f)
        else:
            out["score"] = dpp_weights(dpp_z, dpp_zp, betas, up["p_hat"], value, self.sc["v"])
        return out

    def assign(self, ranked: list[int], up: Mapping[str, Any]) -> list[tuple[int, int]]:
        """The first ranked systems on distinct channels: each takes the free channel it can use
        with least power (ties to the lowest index); a blind rule's pick with none takes the
        lowest free channel (and fails), another rule's is passed over."""
        C = self.c
        free = [True] * C
        out: list[tuple[int, int]] = []
        for m in ranked:
            if len(out) == C:
                break
            pick: int | None = None
            for ch in range(C):
                j = m * C + ch
                if free[ch] and up["elig"][j] and (pick is None or up["p_tx"][j] < up["p_tx"][m * C + pick]):
                    pick = ch
            if pick is None and self.scheduler in ("round_robin", "random"):
                pick = next((ch for ch in range(C) if free[ch]), None)
            if pick is not None:
                free[pick] = False
                out.append((m, pick))
        return out

    def initial_state(self, m: int) -> _System:
        """System m at the start of a run: x = x0, AoI 1, queues (B_max = K, 1, 1), empty windows."""
        D = self.d
        x0 = np.array(self.x0[m], dtype=np.float64)
        return _System(
            x=x0.copy(),
            last_rx=x0.copy(),
            queues=np.array([float(self.horizon), 1.0, 1.0]),
            obs_t=deque(maxlen=self.gpr_window + (self.gpr_lag if self.gpr_data == "series" else 0)),
            obs_x=deque(maxlen=self.gpr_window + (self.gpr_lag if self.gpr_data == "series" else 0)),
            series=[
                deque(
                    maxlen=max(ARIMA_PUBLISHED_SWITCH, self.arima_window) if self.arima_published else self.arima_window
                )
                for _ in range(D)
            ],
            arima_params=[None] * D,
            arima_sigma2=np.zeros(D),
            kx=x0.copy(),
            kp=np.zeros((D, D)),
            res_t=deque(maxlen=self.gpr_window),
            res_r=deque(maxlen=self.gpr_window),
            plain=x0.copy(),
            rx=x0.copy(),
            rp=np.zeros((D, D)),
            gains=deque(maxlen=self.co["gain_window"]),
        )

    def run_one(
        self, r: int, draws: Mapping[str, Array], record: bool, follow: Mapping[str, Array] | None = None
    ) -> dict[str, Any]:
        """One run. ``follow``: a trajectory (of another simulation of the same config and draws)
        whose plant states and used states replace the run's own at every slot, after the run's own
        used state was recorded; see :func:`simulate_config`."""
        gen = self._run(r, draws, record, follow)
        try:
            next(gen)
        except StopIteration as done:
            return done.value
        raise AssertionError("the simulator asked for a decision without an external scheduler")

    def _run(
        self,
        r: int,
        draws: Mapping[str, Array],
        record: bool,
        follow: Mapping[str, Array] | None = None,
        external: bool = False,
    ) -> Generator[dict[str, Any], list[int], dict[str, Any]]:
        """``run_one`` as a generator; returns (``StopIteration.value``) the run's output dict.

        With ``external`` the scheduler's decision is taken from outside (the scheduling env of
        issue 20): at every slot after the warm-up it yields the view ``{"k", "features" (M, 6),
        "beta", "elig_any", "p_hat", "M", "C"}`` and is sent the ranked systems (distinct indices
        < M, best first), which get channels by ``assign`` with a non-blind rule. After each slot's
        control stage it sets ``last_slot_costs`` (the slot's stability and control stage costs per
        system, 0 for systems after a divergence) and ``last_slot`` (``scheduled``, ``success`` per
        channel and ``diverged``: (slot, system) or None). Without ``external`` it never yields."""
        if external and self.scheduler not in ("learned", "external"):
            raise InvalidInputError(
                f"invalid `scheduler`: expected 'external' or 'learned' for an externally driven run, "
                f"got {self.scheduler!r}"
            )
        M, D, N, K = self.m, self.d, self.n, self.horizon
        b_max = float(K)
        st = [self.initial_state(m) for m in range(M)]
        self._fade = [None] * M
        traj = None
        if record:
            traj = {
                "x": np.full((K, M, D), np.nan),
                "u": np.full((K, M, N), np.nan),
                "x_used": np.full((K, M, D), np.nan),
                "aoi": np.full((K, M), np.nan),
                "power": np.full((K, M), np.nan),
                "scheduled": np.full((K, self.c) if self.c > 1 else K, -1, dtype=np.int64),
                "success": np.zeros((K, self.c) if self.c > 1 else K, dtype=bool),
            }
        z_fallbacks = gain_fallbacks = transmissions = successes = 0
        diverged: tuple[int, int] | None = None

        ca_differs = 0
        whittle = (
            WhittleIndex(self.A, self.W, self.Q, self.success)
            if self.scheduler in ("whittle", "opportunistic")
            else None
        )
        dpp_z, dpp_zp = np.zeros(M), 0.0
        pred_err_sq, pred_err_n = np.zeros(AGE_BINS), np.zeros(AGE_BINS, dtype=np.int64)
        for k in range(K):
            forced = follow is not None and k < follow["x"].shape[0]
            if forced:
                for m in range(M):
                    st[m].x = np.array(follow["x"][k, m], dtype=np.float64)
            warmup = k < self.warmup
            rx: dict[int, tuple[Array, Array]] = {}
            sent, p_sent = np.zeros(M, dtype=bool), np.zeros(M)
            on_channel, ok_channel = np.full(self.c, -1, dtype=np.int64), np.zeros(self.c, dtype=bool)
            pred: list[tuple[Array, Array]] = [(st[m].x.copy(), np.zeros((D, D))) for m in range(M)]
            if not warmup:
                # 1. Predictions for every controller, and their error by the age of the information.
                pred = [self.predict(st[m], m, k, draws) for m in range(M)]
                for m in range(M):
                    b = min(max(int(st[m].beta), 1), AGE_BINS) - 1
                    pred_err_sq[b] += float(np.sum((pred[m][0] - st[m].x) ** 2))
                    pred_err_n[b] += 1
                # 2. Channels, powers and eligibility on each sub-channel.
                up = self.channels_stage(k, draws)
                betas = np.array([s.beta for s in st])
                # 3. Pricing: the bound G_l of eq. (21) or the values of information.
                score = self.price_stage(st, pred, up, betas, whittle, dpp_z, dpp_zp)
                gain_fallbacks += score["gain_fallbacks"]
                z_fallbacks += score["z_fallbacks"]
                # 4. Ranking and channel assignment.
                uniforms = np.atleast_1d(draws["uniform"][k])
                if external:
                    view = {
                        "k": k, "features": score["features"], "beta": betas, "elig_any": up["elig_any"],
                        "p_hat": up["p_hat"], "M": M, "C": self.c,
                    }  # fmt: skip
                    ranked = [int(v) for v in (yield view)]
                    if len(set(ranked)) != len(ranked) or any(not 0 <= v < M for v in ranked):
                        raise InvalidInputError(f"invalid ranking: expected distinct systems < {M}, got {ranked}")
                else:
                    ranked = rank(
                        self.scheduler, k, self.c, betas, up["p_hat"], up["elig_any"], score["score"], uniforms,
                        nobody=self.nobody,
                    )  # fmt: skip
                assigned = self.assign(ranked, up)
                age = top_by(betas, up["elig_any"], min(self.c, M), lambda x, y: x > y)
                ca_differs += int(sorted(age) != sorted(mm_ for mm_, _ in assigned))
                # 5. Transmissions in system order and MMSE decoding (success iff eligible), AoI,
                # and the scheduler's state.
                for m_, ch in sorted(assigned):
                    j = m_ * self.c + ch
                    p = float(up["p_tx"][j])
                    transmissions += 1
                    sent[m_], p_sent[m_] = True, p / self.p_max
                    on_channel[ch] = m_
                    if not up["elig"][j]:
                        continue
                    successes += 1
                    G, V = mmse(up["F"][j], self.S, p, self.nv)
                    y = mm(math.sqrt(p) * up["F"][j], st[m_].x) + math.sqrt(self.nv) * draws["receiver"][k, m_]
                    est = mm(G, y)
                    if self.receiver_published:
                        try:
                            est = receive_as_published(
                                up["F"][j],
                                self.S,
                                p,
                                float(self.ch["n0"]),
                                st[m_].x,
                                draws["receiver"][k, m_][: self.d],
                            )
                        except np.linalg.LinAlgError:  # singular (probability zero): the MMSE estimate
                            pass
                    rx[m_] = (est, V)
                    ok_channel[ch] = True
                for m in range(M):
                    st[m].beta = 1.0 if m in rx else st[m].beta + 1.0
                beta_now = np.array([s.beta for s in st])
                if self.scheduler == "control_aware":
                    for m in range(M):
                        st[m].queues = ca_queue_update(
                            st[m].queues, beta_now[m], p_sent[m], 1.0 if m in rx else 0.0, score["gl"][m],
                            self.sc["v"], self.comm["psi_beta"], self.comm["psi_p"], b_max,
                        )  # fmt: skip
                elif self.scheduler in ("whittle", "opportunistic"):
                    assert whittle is not None
                    whittle.update(beta_now)
                elif self.scheduler == "dpp":
                    dpp_z, dpp_zp = dpp_update(
                        dpp_z, dpp_zp, beta_now, sent, p_sent, self.sc["dpp_aoi_budget"], self.sc["dpp_power_budget"]
                    )
            if traj is not None:
                traj["scheduled"][k] = on_channel if self.c > 1 else on_channel[0]
                traj["success"][k] = ok_channel if self.c > 1 else ok_channel[0]
            # 6. Control, costs, predictor updates, plant step.
            if external:
                slot_stab, slot_ctrl = np.zeros(M), np.zeros(M)
            for m in range(M):
                s = st[m]
                x_hat, psi = pred[m]
                if warmup:  # fully observed: the exact state, without error
                    fresh = (s.x.copy(), np.zeros((D, D)))
                else:
                    fresh = rx.get(m)
                if fresh is not None:
                    used, applied = fresh[0], True
                elif self.predictor == "none":  # no fresh state and no predictor: u = 0
                    used, applied = s.last_rx.copy(), False
                else:
                    used, applied = x_hat, True
                own_used = used
                if forced:
                    used = np.array(follow["x_used"][k, m], dtype=np.float64)
                    if fresh is not None:
                        fresh = (used, fresh[1])
                if applied:
                    z = draws["policy"][k, m] if is_stochastic(self.policy[m]) else np.zeros(N)
                    cov = fresh[1] if fresh is not None else psi
                    inp = policy_input(self.policy[m], used, s.beta, cov)
                    u = self.action_scale * sample_action(self.policy[m], inp, z, self.u_min, self.u_max)
                else:
                    u = np.zeros(N)
                x = s.x
                if _tail_indicator(self.tail[m], x, self.eta[m]):
                    stab = float(mm(mm(x, self.Q[m]), x))
                    s.stab += stab
                    if external:
                        slot_stab[m] = stab
                ctrl = float(mm(mm(u, self.Y[m]), u))
                s.ctrl += ctrl
                if external:
                    slot_ctrl[m] = ctrl
                s.aoi += s.beta
                if sent[m]:
                    s.pow += p_sent[m]
                if traj is not None:
                    traj["x"][k, m] = x
                    traj["u"][k, m] = u
                    traj["x_used"][k, m] = own_used
                    traj["aoi"][k, m] = s.beta
                    traj["power"][k, m] = p_sent[m]
                if applied:
                    s.gains.append((used.copy(), u.copy()))
                self.update_predictor(s, m, k, fresh, used, u, psi)
                # Plant step.
                s.x = self.step_plant(m, x, u, mm(self.L[m], draws["plant"][k, m]))
                if not np.all(np.isfinite(s.x)) or np.any(np.abs(s.x) > self.bound):
                    diverged = (k, m)
                    break
            if external:
                self.last_slot_costs = (slot_stab, slot_ctrl)
                self.last_slot = {"scheduled": on_channel.copy(), "success": ok_channel.copy(), "diverged": diverged}
            if diverged is not None:
                break

        out: dict[str, Any] = {
            "stability": np.full(M, np.nan),
            "control": np.full(M, np.nan),
            "aoi": np.full(M, np.nan),
            "power": np.full(M, np.nan),
            "comm": np.full(M, np.nan),
            "diverged_slot": -1 if diverged is None else diverged[0],
            "diverged_system": -1 if diverged is None else diverged[1],
            "z_fallbacks": z_fallbacks,
            "gain_fallbacks": gain_fallbacks,
            "transmissions": transmissions,
            "successes": successes,
            "ca_differs": ca_differs,
            "pred_err_sq": pred_err_sq,
            "pred_err_n": pred_err_n,
            "trajectory": None,
        }
        if traj is not None:
            kept = K if diverged is None else diverged[0]  # whole slots only
            out["trajectory"] = {key: v[:kept].copy() for key, v in traj.items()}
        if diverged is None:
            for m, s in enumerate(st):
                out["stability"][m] = s.stab / K
                out["control"][m] = s.ctrl / K
                out["aoi"][m] = s.aoi / K
                out["power"][m] = s.pow / K
                out["comm"][m] = self.comm["psi_beta"] * math.log(1.0 + out["aoi"][m]) + self.comm["psi_p"] * math.log(
                    1.0 + out["power"][m]
                )
        return out

    def step_plant(self, m: int, x: Array, u: Array, w: Array) -> Array:
        """System m's plant transition (:func:`step_plant`)."""
        return step_plant(self.plant[m], self.A[m], self.B[m], x, u, w)

    def ekf_step(self, m: int, x: Array, P: Array, u: Array) -> tuple[Array, Array]:
        """System m's EKF step (:func:`ekf_step`)."""
        return ekf_step(self.plant[m], self.A[m], self.B[m], self.W[m], x, P, u)

    def update_predictor(
        self, s: _System, m: int, k: int, fresh: tuple[Array, Array] | None, used: Array, u: Array, psi: Array
    ) -> None:
        """``update_predictor`` in sim.rs."""
        if fresh is not None:
            s.last_rx = fresh[0].copy()
        if self.predictor == "gpr" and self.residual:
            self.observe_residual(s, m, k, fresh, u)
        elif self.predictor == "gpr":
            # The deques drop the oldest entry beyond their length.
            if self.gpr_data == "series":
                s.obs_t.append(float(k))
                s.obs_x.append(used.copy())
                s.gp_stale = True
            elif fresh is not None:
                s.obs_t.append(float(k))
                s.obs_x.append(fresh[0].copy())
                s.gp_stale = True
        elif self.predictor == "arima":
            for i in range(self.d):
                s.series[i].append(float(used[i]))
        elif self.predictor == "kalman":
            base, P = fresh if fresh is not None else (s.kx, psi)
            s.kx = mm(self.A[m], base) + mm(self.B[m], u)
            s.kp = mm(mm(self.A[m], P), self.A[m].T) + self.W[m]
        elif self.predictor == "ekf":
            base, P = fresh if fresh is not None else (s.kx, psi)
            s.kx, s.kp = self.ekf_step(m, base, P, u)


def simulate_config(cfg: Mapping[str, Any], follow: Mapping[int, Mapping[str, Array]] | None = None) -> dict[str, Any]:
    """Runs the config dict of :func:`tailwncs.sim.build_config`; returns the raw dict the Rust
    core's ``simulate`` returns (per-run arrays and the recorded trajectories by global run index).

    ``follow`` (for testing), trajectories by global run index: in those runs, at every slot the
    plant states are set to the followed ``x`` and, once each controller has computed the state
    it would use (that is what is recorded as ``x_used``), it is replaced by the followed
    ``x_used`` before the policy, the costs and the predictor updates use it. Every slot then
    starts from the followed simulation's state, so two cores can be compared slot by slot even
    where round-off differences would grow chaotically (the ARIMA fit, an unstable closed loop).
    """
    sim = _Sim(cfg)
    run = cfg["run"]
    runs, offset = int(run["runs"]), int(run["run_offset"])
    record = {int(i) for i in run["trajectory_runs"]}
    outs = []
    for r in range(runs):
        run_index = offset + r
        if cfg.get("injected") is not None:
            draws = _injected_run(sim, cfg["injected"], r)
        else:
            rng = np.random.default_rng([int(run["seed"]), run_index])
            nr = _restart_draws("per-slot" if sim.gpr_refit else "fixed", sim.gpr_restarts, sim.d)
            draws = _draw_run(rng, sim.horizon, sim.m, sim.d, sim.nh, sim.rows, sim.n, nr, sim.c)
        followed = None if follow is None else follow.get(run_index)
        outs.append(sim.run_one(r, draws, run_index in record, followed))
    raw: dict[str, Any] = {
        "stability_cost": np.array([o["stability"] for o in outs]).reshape(runs, sim.m),
        "control_cost": np.array([o["control"] for o in outs]).reshape(runs, sim.m),
        "aoi": np.array([o["aoi"] for o in outs]).reshape(runs, sim.m),
        "power": np.array([o["power"] for o in outs]).reshape(runs, sim.m),
        "comm_cost": np.array([o["comm"] for o in outs]).reshape(runs, sim.m),
    }
    for key in (
        "diverged_slot",
        "diverged_system",
        "z_fallbacks",
        "gain_fallbacks",
        "transmissions",
        "successes",
        "ca_differs",
    ):
        raw[key] = np.array([o[key] for o in outs], dtype=np.int64)
    raw["pred_err_sq"] = np.array([o["pred_err_sq"] for o in outs]).reshape(runs, AGE_BINS)
    raw["pred_err_n"] = np.array([o["pred_err_n"] for o in outs], dtype=np.int64).reshape(runs, AGE_BINS)
    raw["trajectories"] = {offset + r: o["trajectory"] for r, o in enumerate(outs) if o["trajectory"] is not None}
    return raw


def simulate(
    scenario: Scenario,
    method: str | Method | dict[str, Any] = "Full",
    runs: int = 100,
    horizon: int = 1000,
    seed: int = 0,
    trajectories: bool | Sequence[int] = False,
    *,
    threads: int = 0,
    injected: dict[str, np.ndarray] | None = None,
    progress: bool = False,
    run_offset: int = 0,
    shadow_predictors: Sequence[str] = (),
) -> Result:
    """Reference of :func:`tailwncs.simulate`, same signature and result (without shadow
    predictors: a non-empty ``shadow_predictors`` is an :class:`InvalidInputError`).

    ``injected``: pre-drawn standard normals / uniforms with the keys and shapes of
    :func:`make_injected` (``plant`` (R, K, M, D), ``channel`` (R, K, M, nh), ``receiver``
    (R, K, M, rows), ``uniform`` (R, K)); fed the same arrays, this and the Rust core agree to
    round-off. Without them run r draws from ``np.random.default_rng([seed, r])``. ``threads`` and
    ``progress`` are accepted for compatibility and change nothing: the loop is serial.
    """
    del progress  # the reference is serial; results never depend on chunking
    cfg = build_config(
        scenario, method, runs, horizon, seed, trajectories, threads, injected, int(run_offset), shadow_predictors
    )
    return result_from_raw(simulate_config(cfg), cfg)
