"""What a controller knows, slot by slot, as the simulator gives it (issue 18): the training
environments' view of one system among M sharing the uplink, advanced in the Rust core
(``crates/tailcore/src/information.rs``) for a batch of environments, with their plants, in one
call per batched step.

Per slot, the stages of the simulator (``slot.rs``) for that one system:

1. the system is scheduled by round robin over M systems (slot k goes to system k mod M; the
   trained system is system ``index``, M and ``index`` drawn per episode): decided here, since it
   says which draws the slot takes;
2. the predictor's (x_hat, Psi) from what the controller knew before the slot (the simulator's
   predictors, ``predictor/*.rs``): ``kalman`` rolls the model forward with the applied actions,
   ``gpr`` is the GP over the last receptions and ``gpr_residual`` the rollout corrected by a GP
   over its residuals (both with the paper's periodic kernel and fixed hyperparameters), ``none``
   acts only on receptions (u = 0 otherwise, as V1);
3. a scheduled transmission goes through the scenario's channel: fading (eq. 2), the power policy
   and its eligibility (eq. 3; an ineligible slot is a loss), and the MMSE receiver (eq. 4-5);
4. the AoI becomes 1 on a reception, else grows by 1;
5. the policy input is the state used (``x_tilde`` on a reception, else ``x_hat``) and the
   features of ``observation`` (``observation.rs``);
6. after the action and the plant step the predictor learns the slot (``Predict::observe``).

Every draw comes from the environment's own generator in a fixed order (plant noise, then the
next slot's fading and receiver normals when it is scheduled), so a single environment and the
vector environment seeded alike give the same trajectories. The numpy statement of this stage is
``tailwncs.reference.information``; the tests compare the two.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _tailcore
from ..errors import InvalidInputError
from ..names import TRAINING_PREDICTORS
from ..policy import OBSERVATIONS

#: The predictors the training environments run between receptions (``predictor/*.rs``).
PREDICTORS = TRAINING_PREDICTORS


def gpr_settings(scenario: Any, predictor: str) -> dict:
    """The scenario's GPR as the training predictors run it: the paper's (periodic kernel, fixed
    hyperparameters, the last receptions); any other GPR setting is refused."""
    if predictor in ("gpr", "gpr_residual") and (
        scenario.gpr_kernel != "periodic"
        or scenario.gpr_hyper != "fixed"
        or (predictor == "gpr" and (scenario.gpr_data != "receptions" or scenario.gpr_target != "state"))
    ):
        raise InvalidInputError(
            "invalid `scenario`: the training predictors run the paper's GPR (periodic kernel, fixed "
            "hyperparameters, the last receptions), got "
            f"gpr_kernel={scenario.gpr_kernel!r}, gpr_hyper={scenario.gpr_hyper!r}, gpr_data={scenario.gpr_data!r}"
        )
    hyper = (float(scenario.gpr_h), float(scenario.gpr_l), float(scenario.gpr_s), float(scenario.gpr_noise))
    return {"gpr_kernel": "periodic", "gpr_hyper": hyper, "gpr_window": int(scenario.gpr_window)}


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


def _uplink(scenario: Any, d: int) -> dict:
    """The scenario's channel, power policy and MMSE receiver for one D-dimensional system."""
    omega = np.asarray(scenario.omega, dtype=float) if scenario.omega is not None else np.eye(d)
    S = np.asarray(scenario.S, dtype=float) if scenario.S is not None else np.eye(d)
    return {
        "channel": scenario.channel,
        "power": scenario.power,
        "p": 10 ** (scenario.p_dbm / 10),
        "p_max": 10 ** (scenario.p_max_dbm / 10),
        "n0": float(scenario.n0),
        "bandwidth": float(scenario.bandwidth),
        "gamma0": 10 ** (scenario.gamma0_db / 10),
        "omega": np.ascontiguousarray(omega),
        "s": np.ascontiguousarray(S),
    }


class Information:
    """The receptions, AoI and predictor of ``n_envs`` environments of one plant (``plant``: the
    environments' ``_Plant``), with their plant steps, advanced in the core (see the module
    docstring). Per environment, after each call: ``M``, ``index``, ``beta``,
    ``acts`` (whether the controller acts on the slot), ``received``, ``used`` and ``cov`` (the
    state used and its covariance: V on a reception, else Psi)."""

    def __init__(
        self,
        plant: Any,
        scenario: Any,
        predictor: str,
        observation: str,
        num_systems: tuple[int, int],
        n_envs: int = 1,
    ) -> None:
        if predictor not in PREDICTORS:
            raise InvalidInputError(f"invalid `predictor`: expected one of {', '.join(PREDICTORS)}, got {predictor!r}")
        if observation not in OBSERVATIONS:
            raise InvalidInputError(
                f"invalid `observation`: expected one of {', '.join(OBSERVATIONS)}, got {observation!r}"
            )
        s = plant.system
        self.core = _tailcore.InformationCore(
            n_envs=n_envs,
            plant=s.plant_wire(),
            a=plant.A,
            b=plant.B,
            w=plant.W,
            w_factor=plant.L,
            q=plant.Q,
            y=plant.Y,
            eta=plant.eta,
            tail=plant.tail,
            u_min=plant.u_min,
            u_max=plant.u_max,
            predictor=predictor,
            observation=observation,
            **gpr_settings(scenario, predictor),
            **_uplink(scenario, plant.d),
            gain=10 ** (-s.path_loss_db / 10),
        )
        self.lo, self.hi = num_systems
        self.d, self.obs_dim, self._link = plant.d, self.core.obs_dim, self.core.link_draws
        self.M = np.ones(n_envs, dtype=np.int64)
        self.index = np.zeros(n_envs, dtype=np.int64)
        self.k = np.zeros(n_envs, dtype=np.int64)
        self.beta = np.ones(n_envs)
        self.acts = np.zeros(n_envs, dtype=bool)
        self.received = np.zeros(n_envs, dtype=bool)
        self.used = np.zeros((n_envs, self.d))
        self.cov = np.zeros((n_envs, self.d, self.d))

    def _take(self, rows: Any, out: dict) -> np.ndarray:
        for name in ("beta", "acts", "received", "used", "cov"):
            getattr(self, name)[rows] = out[name]
        return out["obs"]

    def reset(self, envs: Any, x0: np.ndarray, rngs: list[np.random.Generator]) -> np.ndarray:
        """New episodes of environments ``envs`` from the known states ``x0`` (one row each),
        drawing M, ``index`` and slot 0's draws from ``rngs`` (one per entry of ``envs``); returns
        their slot 0 policy inputs."""
        envs = np.asarray(envs, dtype=np.int64)
        link = np.zeros((envs.size, self._link))
        for r, (i, rng) in enumerate(zip(envs, rngs, strict=True)):
            self.M[i] = int(rng.integers(self.lo, self.hi + 1))
            self.index[i] = int(rng.integers(self.M[i]))
            if self.index[i] == 0:  # slot 0 is the system's
                link[r] = rng.standard_normal(self._link)
        self.k[envs] = 0
        scheduled = self.index[envs] == 0
        out = self.core.reset(envs.tolist(), np.ascontiguousarray(x0, dtype=np.float64), scheduled, link)
        return self._take(envs, out)

    def step(
        self, x: np.ndarray, u: np.ndarray, rngs: list[np.random.Generator]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Steps every environment's plant from ``x`` (E, D) with the actions ``u`` (E, N; the
        core applies 0 where the controller does not act), drawing the plant noise and the next
        slot's draws from ``rngs``; returns (x_next, stability cost, control cost, policy input)."""
        self.k += 1
        scheduled = self.k % self.M == self.index
        d, n = self.d, self.M.size
        z = np.empty((n, d))
        link = np.zeros((n, self._link))
        for i, rng in enumerate(rngs):
            # One call for the plant noise and the slot's draws: the same stream as one by one.
            draws = rng.standard_normal(d + self._link if scheduled[i] else d)
            z[i] = draws[:d]
            if scheduled[i]:
                link[i] = draws[d:]
        out = self.core.step(
            np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(u, dtype=np.float64), z, scheduled, link
        )
        obs = self._take(slice(None), out)
        return out["x_next"], out["stability_cost"], out["control_cost"], obs

    def fresh(self, i: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(x_tilde, V) of environment i's reception in the current slot, or None."""
        return (self.used[i].copy(), self.cov[i].copy()) if self.received[i] else None


class OneInformation:
    """Environment 0 of a one-environment :class:`Information` (``TailControlEnv.info``), with
    scalar attributes: ``index``, ``beta``, ``acts``, ``fresh``."""

    def __init__(self, batch: Information) -> None:
        self.batch = batch
        self.obs_dim = batch.obs_dim

    @property
    def index(self) -> int:
        return int(self.batch.index[0])

    @property
    def beta(self) -> float:
        return float(self.batch.beta[0])

    @property
    def acts(self) -> bool:
        return bool(self.batch.acts[0])

    @property
    def fresh(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self.batch.fresh(0)

    def reset(self, x0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self.batch.reset([0], x0[None, :], [rng])[0]

    def step(
        self, x: np.ndarray, u: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, float, float, np.ndarray]:
        xn, stab, ctrl, obs = self.batch.step(x[None, :], u, [rng])
        return xn[0], float(stab[0]), float(ctrl[0]), obs[0]
