"""What a controller knows, slot by slot, as the simulator gives it (issue 18): the training
environments' view of one system among M sharing the uplink.

Per slot, in the order of ``sim.rs::run_one``:

1. the system is scheduled by round robin over M systems (slot k goes to system k mod M; the
   trained system is system ``index``, M and ``index`` drawn per episode);
2. a scheduled transmission goes through the scenario's channel: fading normals (eq. 2), the
   power policy and its eligibility (eq. 3; an ineligible slot is a loss), and the MMSE receiver
   (eq. 4-5), ``x_tilde = V F^T y sqrt(p) / nv`` with ``V = (S^-1 + p F^T F / nv)^-1``;
3. the AoI becomes 1 on a reception, else grows by 1;
4. the controller's state is ``x_tilde`` on a reception, else its predictor's ``x_hat``:
   ``kalman`` rolls the model forward with the applied actions (``predictor/kalman.rs``), ``none``
   acts only on receptions (u = 0 otherwise, as V1);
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
from ..policy import OBSERVATIONS, policy_input

#: The predictors the training environments run between receptions.
PREDICTORS = ("none", "kalman")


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
    ) -> None:
        if predictor not in PREDICTORS:
            raise InvalidInputError(f"invalid `predictor`: expected one of {', '.join(PREDICTORS)}, got {predictor!r}")
        if observation not in OBSERVATIONS:
            raise InvalidInputError(
                f"invalid `observation`: expected one of {', '.join(OBSERVATIONS)}, got {observation!r}"
            )
        self.A, self.B, self.W = A, B, W
        self.uplink, self.predictor, self.observation = uplink, predictor, observation
        self.lo, self.hi = num_systems
        self.obs_dim = A.shape[0] + OBSERVATIONS[observation]

    def reset(self, x0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A new episode from the known state ``x0``; returns slot 0's policy input."""
        self.M = int(rng.integers(self.lo, self.hi + 1))
        self.index = int(rng.integers(self.M))
        self.k = 0
        self.beta = 1.0
        self.x_hat, self.P = x0.copy(), np.zeros_like(self.W)
        self.last_rx = x0.copy()
        return self._slot(x0, rng)

    def _slot(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        self.fresh = self.uplink.receive(x, rng) if self.k % self.M == self.index else None
        self.beta = 1.0 if self.fresh is not None else self.beta + 1.0
        if self.fresh is not None:
            used, cov, self.acts = self.fresh[0], self.fresh[1], True
        elif self.predictor == "kalman":
            used, cov, self.acts = self.x_hat, self.P, True
        else:
            used, cov, self.acts = self.last_rx, self.W, False
        return policy_input(self.observation, used, self.beta, np.trace(cov))

    def step(self, u: np.ndarray, x_next: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Learns the slot with the applied action ``u``; returns the next slot's policy input."""
        base, P = self.fresh if self.fresh is not None else (self.x_hat, self.P)
        self.x_hat = self.A @ base + self.B @ u
        self.P = self.A @ P @ self.A.T + self.W
        if self.fresh is not None:
            self.last_rx = self.fresh[0]
        self.k += 1
        return self._slot(x_next, rng)
