"""What a controller knows, slot by slot, as the simulator gives it (issue 18): the training
environments' view of one system among M sharing the uplink.

Per slot, in the order of ``sim.rs::run_one``:

1. the system is scheduled by round robin over M systems (slot k goes to system k mod M; the
   trained system is system ``index``, M and ``index`` drawn per episode);
2. a scheduled transmission goes through the scenario's channel: fading normals (eq. 2), the
   power policy and its eligibility (eq. 3; an ineligible slot is a loss), and the MMSE receiver
   (eq. 4-5), ``x_tilde = V F^T y sqrt(p) / nv`` with ``V = (S^-1 + p F^T F / nv)^-1``;
3. the AoI becomes 1 on a reception, else grows by 1;
4. the controller's state is ``x_tilde`` on a reception, else its predictor's ``x_hat`` (the
   simulator's predictors, ``predictor/*.rs``, each predicting before the slot's reception and
   learning after it): ``kalman`` rolls the model forward with the applied actions, ``gpr`` is
   the GP over the last receptions and ``gpr_residual`` the rollout corrected by a GP over its
   residuals (both with the paper's periodic kernel and fixed hyperparameters), ``none`` acts only
   on receptions (u = 0 otherwise, as V1);
5. the policy input is that state and the features of ``observation`` (``observation.rs``);
6. after the action the predictor learns the slot (``Predict::observe``).

Every draw comes from the environment's own generator in a fixed order (plant noise, then the
next slot's fading and receiver normals when it is scheduled), so a single environment and the
vector environment seeded alike give the same trajectories.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import kernels
from ..errors import InvalidInputError
from ..names import TRAINING_PREDICTORS
from ..policy import OBSERVATIONS, policy_input
from ..reference.sim import gap_residual

#: The predictors the training environments run between receptions (``predictor/*.rs``).
PREDICTORS = TRAINING_PREDICTORS


class _NoPrediction:
    """``none.rs``: the last reception with Psi = W; the controller acts only on receptions."""

    acts = False

    def __init__(self, A: np.ndarray, B: np.ndarray, W: np.ndarray, x0: np.ndarray, gp: dict) -> None:
        self.W = W

    def predict(self, k: int, last_rx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return last_rx, self.W

    def observe(self, k: int, fresh: Any, used: np.ndarray, u: np.ndarray, psi: np.ndarray) -> None:
        pass


class _Kalman:
    """``kalman.rs``: x_hat' = A x + B u, P' = A P A^T + W, restarting from (x_tilde, V)."""

    acts = True

    def __init__(self, A: np.ndarray, B: np.ndarray, W: np.ndarray, x0: np.ndarray, gp: dict) -> None:
        self.A, self.B, self.W = A, B, W
        self.x, self.P = x0.copy(), np.zeros_like(W)

    def predict(self, k: int, last_rx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.x, self.P

    def observe(self, k: int, fresh: Any, used: np.ndarray, u: np.ndarray, psi: np.ndarray) -> None:
        base, P = fresh if fresh is not None else (self.x, psi)
        self.x = self.A @ base + self.B @ u
        self.P = self.A @ P @ self.A.T + self.W


class _Gpr:
    """``gpr.rs`` with the paper's data and hyperparameters: the GP posterior at slot k over the
    last ``gpr_window`` receptions (periodic kernel, fixed h, l, s, noise), Psi = latent var I."""

    acts = True

    def __init__(self, A: np.ndarray, B: np.ndarray, W: np.ndarray, x0: np.ndarray, gp: dict) -> None:
        self.W, self.gp = W, gp
        self.t: list[float] = []
        self.y: list[np.ndarray] = []

    def predict(self, k: int, last_rx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self.t:
            return last_rx, self.W
        mean, var = kernels.gpr_predict(self.t, np.array(self.y), float(k), *self.gp["hyper"])
        return np.asarray(mean, dtype=float), float(var) * np.eye(self.W.shape[0])

    def observe(self, k: int, fresh: Any, used: np.ndarray, u: np.ndarray, psi: np.ndarray) -> None:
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

    def __init__(self, A: np.ndarray, B: np.ndarray, W: np.ndarray, x0: np.ndarray, gp: dict) -> None:
        self.A, self.B, self.W, self.gp = A, B, W, gp
        self.t: list[float] = []
        self.r: list[np.ndarray] = []
        self.anchor = 0
        self.plain, self.x, self.P = x0.copy(), x0.copy(), np.zeros_like(W)

    def _residual(self, t: float) -> tuple[np.ndarray, float]:
        if not self.t:
            return np.zeros(self.W.shape[0]), 0.0
        mean, var = kernels.gpr_predict(self.t, np.array(self.r), t, *self.gp["hyper"])
        return np.asarray(mean, dtype=float), float(var)

    def predict(self, k: int, last_rx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.x, self.P + self._residual(float(k))[1] * np.eye(self.W.shape[0])

    def observe(self, k: int, fresh: Any, used: np.ndarray, u: np.ndarray, psi: np.ndarray) -> None:
        A, B = self.A, self.B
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
            self.plain = A @ fresh[0] + B @ u
            self.x = self.plain + self._residual(k + 1.0)[0]
            self.P = A @ fresh[1] @ A.T + self.W
        else:
            self.plain = A @ self.plain + B @ u
            self.x = A @ self.x + B @ u + self._residual(k + 1.0)[0]
            self.P = A @ self.P @ A.T + self.W


_PREDICTOR_CLASSES = {"none": _NoPrediction, "kalman": _Kalman, "gpr": _Gpr, "gpr_residual": _ResidualGpr}


def gpr_settings(scenario: Any, predictor: str) -> dict:
    """The scenario's GPR as the training predictors run it: the paper's (periodic kernel, fixed
    hyperparameters, the last receptions); any other GPR setting is refused."""
    if predictor not in ("gpr", "gpr_residual"):
        return {}
    if (
        scenario.gpr_kernel != "periodic"
        or scenario.gpr_hyper != "fixed"
        or (predictor == "gpr" and (scenario.gpr_data != "receptions" or scenario.gpr_target != "state"))
    ):
        raise InvalidInputError(
            "invalid `scenario`: the training predictors run the paper's GPR (periodic kernel, fixed "
            "hyperparameters, the last receptions), got "
            f"gpr_kernel={scenario.gpr_kernel!r}, gpr_hyper={scenario.gpr_hyper!r}, gpr_data={scenario.gpr_data!r}"
        )
    hyper = (scenario.gpr_h, scenario.gpr_l, scenario.gpr_s, scenario.gpr_noise)
    return {"hyper": hyper, "window": int(scenario.gpr_window)}


def check_num_systems(num_systems: Any) -> tuple[int, int]:
    """``M`` or an inclusive range ``(lo, hi)`` of M drawn uniformly per episode."""
    if isinstance(num_systems, (int, np.integer)) and not isinstance(num_systems, bool):
        lo = hi = int(num_systems)
    elif isinstance(num_systems, (tuple, list)) and len(num_systems) == 2:
        lo, hi = (int(v) for v in num_systems)
    else:
        raise InvalidInputError(f"invalid `num_systems`: expected M or a range (lo, hi), got {num_systems!r}")
    if not 1 <= lo <= hi:
        raise InvalidInputError(f"invalid `num_systems`: expected 1 <= lo <= hi, got ({lo}, {hi})")
    return lo, hi


class Uplink:
    """The scenario's channel, power policy and MMSE receiver for one D-dimensional system."""

    def __init__(self, scenario: Any, d: int) -> None:
        self.kind = scenario.channel
        self.d = d
        self.omega = np.asarray(scenario.omega, dtype=float) if scenario.omega is not None else np.eye(d)
        S = np.asarray(scenario.S, dtype=float) if scenario.S is not None else np.eye(d)
        self.s_inv = np.linalg.inv(S)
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

    def receive(self, x: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
        """(x_tilde, V) of a transmission of state ``x``, or None when the slot is lost."""
        F, h2 = kernels.channel_from_normals(self.kind, rng.standard_normal(self.normals), self.omega)
        p, ok = kernels.transmit_power(self.power, h2, *self.args)
        noise = rng.standard_normal(F.shape[0])  # drawn even when lost, so the stream is fixed
        if not ok:
            return None
        V = np.linalg.inv(self.s_inv + p * (F.T @ F) / self.nv)
        y = np.sqrt(p) * (F @ x) + np.sqrt(self.nv) * noise
        return V @ (F.T @ y) * (np.sqrt(p) / self.nv), V


class Information:
    """One system's receptions, AoI and predictor over an episode (see the module docstring)."""

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        W: np.ndarray,
        uplink: Uplink,
        predictor: str,
        observation: str,
        num_systems: tuple[int, int],
        gp: dict | None = None,
    ) -> None:
        if predictor not in PREDICTORS:
            raise InvalidInputError(f"invalid `predictor`: expected one of {', '.join(PREDICTORS)}, got {predictor!r}")
        if observation not in OBSERVATIONS:
            raise InvalidInputError(
                f"invalid `observation`: expected one of {', '.join(OBSERVATIONS)}, got {observation!r}"
            )
        self.A, self.B, self.W = A, B, W
        self.uplink, self.predictor, self.observation = uplink, predictor, observation
        self.gp = gp or {}
        self.lo, self.hi = num_systems
        self.obs_dim = A.shape[0] + OBSERVATIONS[observation]

    def reset(self, x0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A new episode from the known state ``x0``; returns slot 0's policy input."""
        self.M = int(rng.integers(self.lo, self.hi + 1))
        self.index = int(rng.integers(self.M))
        self.k = 0
        self.beta = 1.0
        self.pred = _PREDICTOR_CLASSES[self.predictor](self.A, self.B, self.W, x0, self.gp)
        self.last_rx = x0.copy()
        return self._slot(x0, rng)

    def _slot(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        # The prediction from what the controller knew before this slot's reception.
        self.x_hat, self.psi = self.pred.predict(self.k, self.last_rx)
        self.fresh = self.uplink.receive(x, rng) if self.k % self.M == self.index else None
        self.beta = 1.0 if self.fresh is not None else self.beta + 1.0
        if self.fresh is not None:
            self.used, cov, self.acts = self.fresh[0], self.fresh[1], True
        else:
            self.used, cov, self.acts = self.x_hat, self.psi, self.pred.acts
        return policy_input(self.observation, self.used, self.beta, np.trace(cov))

    def step(self, u: np.ndarray, x_next: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Learns the slot with the applied action ``u``; returns the next slot's policy input."""
        self.pred.observe(self.k, self.fresh, self.used, u, self.psi)
        if self.fresh is not None:
            self.last_rx = self.fresh[0]
        self.k += 1
        return self._slot(x_next, rng)
