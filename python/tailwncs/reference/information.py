"""The training environments' information stage, numpy reference of
``crates/tailcore/src/information.rs`` (``tailwncs.rl.information`` runs the core's): what the
controller of one system among M knows, slot by slot, with its draws taken from one generator.

Per slot: the predictor's (x_hat, Psi) from what the controller knew before the slot; round robin
over M (slot k goes to system k mod M, the trained one is ``index``); a scheduled transmission
through the fading (eq. 2), the power policy (eq. 3; an ineligible slot is lost) and the MMSE
receiver (eq. 4-5, here in the literal form of ``channel.mmse``); the AoI; the policy input
(``observation.py``); after the action the predictor learns the slot. The predictors are those of
``reference/sim.py`` for one system: ``none``, ``kalman``, ``ekf`` (the plant's own map, given as
``plant``, its wire mapping), ``gpr`` (the GP over the last
receptions) and ``gpr_residual`` (the model rollout corrected by a GP over its per-step
residuals), with the paper's periodic kernel and fixed hyperparameters.

Draws, per environment generator: at a reset M, then ``index``, then slot 0's fading and receiver
normals if it is the system's; per step the plant noise, then the next slot's fading and receiver
normals if it is the system's (the receiver's are drawn even when the slot is lost).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._linalg import mm, trace
from .channel import channel_from_normals, mmse, transmit_power
from .gpr import gpr_predict
from .observation import EXTRA, age_feature, cov_feature
from .sim import ekf_step, gap_residual

Array = NDArray[np.float64]


class _NoPrediction:
    """``none.rs``: the last reception with Psi = W; the controller acts only on receptions."""

    acts = False

    def __init__(self, A: Array, B: Array, W: Array, x0: Array, gp: dict) -> None:
        self.W = W

    def predict(self, k: int, last_rx: Array) -> tuple[Array, Array]:
        return last_rx, self.W

    def observe(self, k: int, fresh: Any, used: Array, u: Array, psi: Array) -> None:
        pass


class _Kalman:
    """``kalman.rs``: x_hat' = A x + B u, P' = A P A^T + W, restarting from (x_tilde, V)."""

    acts = True

    def __init__(self, A: Array, B: Array, W: Array, x0: Array, gp: dict) -> None:
        self.A, self.B, self.W = A, B, W
        self.x, self.P = x0.copy(), np.zeros_like(W)

    def predict(self, k: int, last_rx: Array) -> tuple[Array, Array]:
        return self.x, self.P

    def observe(self, k: int, fresh: Any, used: Array, u: Array, psi: Array) -> None:
        base, P = fresh if fresh is not None else (self.x, psi)
        self.x = mm(self.A, base) + mm(self.B, u)
        self.P = mm(mm(self.A, P), self.A.T) + self.W


class _Ekf:
    """``ekf.rs``: the plant's own map and its Jacobians (``sim.ekf_step``), restarting from
    (x_tilde, V); on a linear plant ``kalman``'s step."""

    acts = True

    def __init__(self, A: Array, B: Array, W: Array, x0: Array, gp: dict) -> None:
        self.A, self.B, self.W, self.plant = A, B, W, gp["plant"]
        self.x, self.P = x0.copy(), np.zeros_like(W)

    def predict(self, k: int, last_rx: Array) -> tuple[Array, Array]:
        return self.x, self.P

    def observe(self, k: int, fresh: Any, used: Array, u: Array, psi: Array) -> None:
        base, P = fresh if fresh is not None else (self.x, psi)
        self.x, self.P = ekf_step(self.plant, self.A, self.B, self.W, base, P, u)


class _Gpr:
    """``gpr.rs`` on the last ``window`` receptions: the GP posterior at slot k (periodic kernel,
    fixed h, l, s, noise), Psi = latent var I."""

    acts = True

    def __init__(self, A: Array, B: Array, W: Array, x0: Array, gp: dict) -> None:
        self.W, self.gp = W, gp
        self.t: list[float] = []
        self.y: list[Array] = []

    def predict(self, k: int, last_rx: Array) -> tuple[Array, Array]:
        if not self.t:
            return last_rx, self.W
        mean, var = gpr_predict(self.t, np.array(self.y), float(k), *self.gp["hyper"])
        return np.asarray(mean, dtype=float), float(var) * np.eye(self.W.shape[0])

    def observe(self, k: int, fresh: Any, used: Array, u: Array, psi: Array) -> None:
        if fresh is None:
            return
        self.t.append(float(k))
        self.y.append(fresh[0].copy())
        if len(self.t) > self.gp["window"]:
            del self.t[0], self.y[0]


class _ResidualGpr:
    """``residual.rs``: the model rollout from the last reception corrected by a GP over the
    model's per-step residuals; Psi = P + latent var I."""

    acts = True

    def __init__(self, A: Array, B: Array, W: Array, x0: Array, gp: dict) -> None:
        self.A, self.B, self.W, self.gp = A, B, W, gp
        self.t: list[float] = []
        self.r: list[Array] = []
        self.anchor = 0
        self.plain, self.x, self.P = x0.copy(), x0.copy(), np.zeros_like(W)

    def _residual(self, t: float) -> tuple[Array, float]:
        if not self.t:
            return np.zeros(self.W.shape[0]), 0.0
        mean, var = gpr_predict(self.t, np.array(self.r), t, *self.gp["hyper"])
        return np.asarray(mean, dtype=float), float(var)

    def predict(self, k: int, last_rx: Array) -> tuple[Array, Array]:
        return self.x, self.P + self._residual(float(k))[1] * np.eye(self.W.shape[0])

    def observe(self, k: int, fresh: Any, used: Array, u: Array, psi: Array) -> None:
        A, B = self.A, self.B
        drive = mm(B, u)
        if fresh is not None:
            g = k - self.anchor
            if g >= 1:
                r = gap_residual(A, fresh[0] - self.plain, g)
                if np.all(np.isfinite(r)):
                    self.t.append((self.anchor + 1 + k) / 2.0)
                    self.r.append(r)
                    if len(self.t) > self.gp["window"]:
                        del self.t[0], self.r[0]
            self.anchor = k
            self.plain = mm(A, fresh[0]) + drive
            self.x = self.plain + self._residual(k + 1.0)[0]
            self.P = mm(mm(A, fresh[1]), A.T) + self.W
        else:
            self.plain = mm(A, self.plain) + drive
            self.x = mm(A, self.x) + drive + self._residual(k + 1.0)[0]
            self.P = mm(mm(A, self.P), A.T) + self.W


PREDICTORS = {"none": _NoPrediction, "kalman": _Kalman, "ekf": _Ekf, "gpr": _Gpr, "gpr_residual": _ResidualGpr}


class Uplink:
    """The scenario's channel, power policy and MMSE receiver for one D-dimensional system of
    mean channel power ``gain`` (its path loss: the fading normals scaled by sqrt(gain), as the
    simulator's fading scales them)."""

    def __init__(self, scenario: Any, d: int, gain: float = 1.0) -> None:
        self.amp = math.sqrt(gain)
        self.kind = scenario.channel
        self.omega = np.asarray(scenario.omega, dtype=float) if scenario.omega is not None else np.eye(d)
        self.S = np.asarray(scenario.S, dtype=float) if scenario.S is not None else np.eye(d)
        self.nv = 0.5 * scenario.n0 if self.kind == "complex" else scenario.n0
        self.normals = (2 if self.kind == "complex" else 1) * d * d
        self.power = scenario.power
        self.args = (
            10 ** (scenario.gamma0_db / 10),
            scenario.n0,
            scenario.bandwidth,
            10 ** (scenario.p_max_dbm / 10),
            10 ** (scenario.p_dbm / 10),
        )

    def receive(self, x: Array, rng: np.random.Generator) -> tuple[Array, Array] | None:
        """(x_tilde, V) of a transmission of state ``x``, or None when the slot is lost."""
        z = rng.standard_normal(self.normals)
        if self.amp != 1.0:
            z = z * self.amp
        F, h2 = channel_from_normals(self.kind, z, self.omega)
        p, ok = transmit_power(self.power, h2, *self.args)
        noise = rng.standard_normal(F.shape[0])  # drawn even when lost, so the stream is fixed
        if not ok:
            return None
        G, V = mmse(F, self.S, p, self.nv)
        y = np.sqrt(p) * mm(F, x) + np.sqrt(self.nv) * noise
        return mm(G, y), V


class Information:
    """One system's receptions, AoI and predictor over an episode (the module docstring), for the
    controller's model (A, B, W) and the scenario's uplink and GPR."""

    def __init__(
        self,
        A: Array,
        B: Array,
        W: Array,
        scenario: Any,
        predictor: str,
        observation: str,
        num_systems: tuple[int, int],
        plant: Mapping[str, Any] | None = None,
        gain: float = 1.0,
    ) -> None:
        self.A, self.B, self.W = A, B, W
        self.uplink = Uplink(scenario, A.shape[0], gain)
        self.predictor, self.extra = predictor, EXTRA[observation]
        hyper = (scenario.gpr_h, scenario.gpr_l, scenario.gpr_s, scenario.gpr_noise)
        # The predictors' options; `plant` (the wire mapping, `SystemConfig.plant_wire`) is the map
        # `ekf` rolls forward.
        plant = {"model": "linear"} if plant is None else plant
        self.gp = {"hyper": hyper, "window": int(scenario.gpr_window), "plant": plant}
        self.lo, self.hi = num_systems

    def reset(self, x0: Array, rng: np.random.Generator) -> Array:
        """A new episode from the known state ``x0``; returns slot 0's policy input."""
        self.M = int(rng.integers(self.lo, self.hi + 1))
        self.index = int(rng.integers(self.M))
        self.k = 0
        self.beta = 1.0
        self.pred = PREDICTORS[self.predictor](self.A, self.B, self.W, x0, self.gp)
        self.last_rx = x0.copy()
        return self._slot(x0, rng)

    def _slot(self, x: Array, rng: np.random.Generator) -> Array:
        # The prediction from what the controller knew before this slot's reception.
        self.x_hat, self.psi = self.pred.predict(self.k, self.last_rx)
        self.fresh = self.uplink.receive(x, rng) if self.k % self.M == self.index else None
        self.beta = 1.0 if self.fresh is not None else self.beta + 1.0
        if self.fresh is not None:
            self.used, cov, self.acts = self.fresh[0], self.fresh[1], True
        else:
            self.used, cov, self.acts = self.x_hat, self.psi, self.pred.acts
        feats = [age_feature(self.beta), cov_feature(trace(cov))][: self.extra]
        return np.concatenate([np.asarray(self.used, dtype=float), feats])

    def step(self, u: Array, x_next: Array, rng: np.random.Generator) -> Array:
        """Learns the slot with the applied action ``u``; returns the next slot's policy input
        on the plant's next state ``x_next`` (its noise already drawn from ``rng``)."""
        self.pred.observe(self.k, self.fresh, self.used, u, self.psi)
        if self.fresh is not None:
            self.last_rx = self.fresh[0]
        self.k += 1
        return self._slot(x_next, rng)
