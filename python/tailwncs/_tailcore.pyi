"""Type stubs of the Rust extension (crates/tailcore-py). Use ``tailwncs.kernels`` for the
documented, array-like-accepting API; these are the raw bindings it calls."""

from typing import Any

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__version__: str
GAUSSIAN_STD_EPS: float

def mmse(f: F64, s: F64, p: float, n0: float) -> tuple[F64, F64]: ...
def mmse_batch(f: F64, s: F64, p: F64, n0: float) -> tuple[F64, F64]: ...
def periodic_kernel(t1: F64, t2: F64, h: float, l: float, s: float) -> F64: ...  # noqa: E741
def gpr_predict(
    t_obs: F64,
    y_obs: F64,
    t_query: float,
    h: float,
    l: float,
    s: float,
    noise: float,  # noqa: E741
) -> tuple[F64, float]: ...
def gpr_predict_batch(
    t_obs: F64,
    y_obs: F64,
    t_query: F64,
    h: float,
    l: float,
    s: float,
    noise: float,  # noqa: E741
) -> tuple[F64, F64]: ...
def gpr_log_marginal_likelihood_grad(
    t_obs: F64,
    y: F64,
    h: float,
    l: float,
    s: float,
    noise: float,  # noqa: E741
) -> tuple[float, F64]: ...
def gpr_fit_ml(
    t_obs: F64,
    y: F64,
    kernel: str,
    h: float,
    l: float,  # noqa: E741
    s: float,
    noise: float,
    amp_bounds: tuple[float, float],
    l_bounds: tuple[float, float],
    starts: F64,
) -> tuple[float, float, float]: ...
def _panic_for_test(message: str) -> None: ...
def simd_paths() -> list[tuple[str, str]]: ...
def names() -> list[tuple[str, list[str]]]: ...
def limits() -> list[tuple[str, int]]: ...
def dare(a: F64, b: F64, q: F64, r: F64) -> F64: ...
def lqr_gain(a: F64, b: F64, q: F64, r: F64) -> F64: ...
def dlyap(ac: F64, qz: F64) -> F64: ...
def fit_gain(x: F64, u: F64) -> F64: ...
def upsilon_gamma(
    a: F64, b: F64, phi: F64, z: F64, x_hat: F64, psi: F64, v: F64, w: F64, zeta: float
) -> tuple[float, float]: ...
def upsilon_gamma_batch(
    a: F64, b: F64, phi: F64, z: F64, x_hat: F64, psi: F64, v: F64, w: F64, zeta: float
) -> tuple[F64, F64]: ...
def g_l(upsilon: float, gamma: float) -> float: ...
def arima_fit(y: F64, p: int, d: int, q: int, init: F64 | None = None) -> F64: ...
def arima_forecast(y: F64, p: int, d: int, q: int, params: F64 | None = None) -> float: ...
def dbm_to_mw(dbm: float) -> float: ...
def mw_to_dbm(mw: float) -> float: ...
def db_to_linear(db: float) -> float: ...
def channel_from_normals(kind: str, z: F64, omega: F64) -> tuple[F64, float]: ...
def snr(p: float, h_fro2: float, n0: float, bandwidth: float) -> float: ...
def transmit_power(
    policy: str, h_fro2: float, gamma0: float, n0: float, bandwidth: float, p_max: float, p_fixed: float
) -> tuple[float, bool]: ...
def round_robin(k: int, num_systems: int) -> int: ...
def control_aware_step(
    queues: F64,
    beta: F64,
    p_hat: F64,
    eligible: NDArray[np.bool_],
    gl: F64,
    v: float,
    psi_beta: float,
    psi_p: float,
    b_max: float,
) -> tuple[int, F64, F64]: ...
def voi_value(
    a: F64, b: F64, phi: F64, q: F64, y: F64, w: F64, eta: F64, x_hat: F64, psi: F64, v: F64, horizon: int
) -> float: ...
def simulate(config: dict[str, Any], injected: dict[str, F64] | None = None) -> dict[str, Any]:
    """One simulation: ``config`` is the nested mapping of ``tailwncs.sim.build_config`` in plain
    types (``tailwncs.sim.core_input``), deserialized into ``tailcore::config::SimConfig``."""

def env_step(
    plant: dict[str, Any],
    a: F64,
    b: F64,
    w_factor: F64,
    q: F64,
    y: F64,
    eta: F64,
    x: F64,
    u: F64,
    z: F64,
    u_min: float,
    u_max: float,
    tail: str,
) -> tuple[F64, F64, F64]: ...
def policy_actions(spec: dict[str, Any], x: F64, n: int, u_min: float, u_max: float) -> F64: ...
def policy_offline_gain(spec: dict[str, Any], d: int, n: int, u_min: float, u_max: float) -> F64: ...

class InformationCore:
    """The training environments' information stage with their plants (``tailwncs.rl.information``)."""

    def __init__(
        self,
        n_envs: int,
        plant: dict[str, Any],
        a: F64,
        b: F64,
        w: F64,
        w_factor: F64,
        q: F64,
        y: F64,
        eta: F64,
        tail: str,
        u_min: float,
        u_max: float,
        predictor: str,
        observation: str,
        gpr_kernel: str,
        gpr_hyper: tuple[float, float, float, float],
        gpr_window: int,
        channel: str,
        power: str,
        p: float,
        p_max: float,
        n0: float,
        bandwidth: float,
        gamma0: float,
        omega: F64,
        s: F64,
        gain: float,
    ) -> None: ...
    @property
    def n_envs(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def link_draws(self) -> int: ...
    def reset(self, envs: list[int], x0: F64, scheduled: NDArray[np.bool_], link: F64) -> dict[str, NDArray[Any]]: ...
    def step(self, x: F64, u: F64, z: F64, scheduled: NDArray[np.bool_], link: F64) -> dict[str, NDArray[Any]]: ...

class SchedulingCore:
    """A batch of scheduling environments stepped in the core (``tailwncs.rl.scheduling``)."""

    def __init__(
        self,
        configs: list[dict[str, Any]],
        max_systems: int,
        injected: list[dict[str, F64] | None] | None = None,
        n_envs: int | None = None,
    ) -> None: ...
    @property
    def n_envs(self) -> int: ...
    @property
    def max_systems(self) -> int: ...
    @property
    def max_channels(self) -> int: ...
    @property
    def systems(self) -> list[int]: ...
    @property
    def channels(self) -> list[int]: ...
    def restart(self, first_episode: int) -> None: ...
    def reset(self) -> F64: ...
    def step(self, actions: I64) -> dict[str, NDArray[Any]]: ...
