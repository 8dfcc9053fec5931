"""The training environments' information stage runs in the core (issue 28): the vector
environment's trajectories against the numpy reference of the stage
(``tailwncs.reference.information``), fed the same per-environment generators.

Tolerance. Both sides consume the same draws in the same order and take the same discrete
decisions (schedule, eligibility, AoI), so they differ only by rounding: the core's 2 x 2
products sum in nalgebra's order, its MMSE receiver is in information form with a Cholesky
inverse (the reference: eq. 4-5 with its own solves), and its GP factors differently. Each slot
rounds ~20 such operations, a few ulp (u = 1.1e-16) each relative to the scale of the states; a
gap without a reception carries the error through the rollout, which grows it by at most
rho(A)^g (rho = 1.09 for the paper's plant; the gaps of M <= 6 with ~40% losses stay under ~30
slots: 1.09^30 = 13), over at most 50 slots of an episode before it restarts from a fresh state;
the GP predictions add the condition number of their kernel matrices (< 1e4 with the paper's
noise 0.018). So the deviation stays below ~20 x 4 u x 50 x 13 x 1e4 = 6e-9 times the scale of
the states (the largest entry, at least 1; the unstable plant under random actions reaches
~1e3): TOL = 1e-8 of it. Measured: at most 1e-14 of it (1e-11 absolute), and any wrong stage
differs by O(1e-2) and up.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import tailwncs.rl as rl  # noqa: E402
from tailwncs import Scenario  # noqa: E402
from tailwncs.reference._linalg import mm  # noqa: E402
from tailwncs.reference.information import Information  # noqa: E402
from tailwncs.reference.sim import step_plant  # noqa: E402
from tailwncs.rl.information import PREDICTORS  # noqa: E402
from tailwncs.scenario import SystemConfig  # noqa: E402

TOL = 1e-8


def _close(got: np.ndarray, want: np.ndarray) -> None:
    """Within TOL of the scale of `want` (its largest entry, at least 1)."""
    scale = max(1.0, float(np.abs(want).max()))
    assert np.abs(np.asarray(got) - want).max() <= TOL * scale, (got, want)


OBSERVATION = "state+age+cov"
SYSTEM = SystemConfig()  # the linear plant (the reference steps each plant in numpy)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    ("predictor", "plant"),
    [*((p, "linear") for p in PREDICTORS), ("ekf", "mountain_car"), ("ekf", "cart_pole")],
    ids=str,
)
def test_core_stage_matches_the_reference(predictor: str, plant: str, seed: int) -> None:
    """Every training predictor on the linear plant, and ``ekf`` on the mountain car and on a
    cart-pole of other parameters whose sensor has a path loss (their own nonlinear maps; the
    fading scaled by the path loss), the core's stage against the reference's, the plant stepped
    in numpy."""
    system = {
        "linear": SYSTEM,
        "mountain_car": SystemConfig(plant="mountain_car"),
        "cart_pole": SystemConfig(plant="cart_pole", masspole=0.3, noise_var=1e-5, path_loss_db=6.0),
    }[plant]
    # Truncated inversion at gamma_0 = 35 dB: ||H||^2 < 3.2 is lost (~40% of the transmissions).
    sc = Scenario.paper(1, system=system, power="inversion", gamma0_db=35.0)
    n, horizon, m_range = 3, 40, (2, 6)
    vec = rl.TailControlVecEnv(
        n_envs=n,
        seed=seed,
        system=system,
        horizon=horizon,
        num_systems=m_range,
        predictor=predictor,
        observation=OBSERVATION,
        scenario=sc,
    )
    p = vec.plant
    rngs = [np.random.default_rng([seed, i]) for i in range(n)]
    model = system.plant_wire()
    gain = 10 ** (-system.path_loss_db / 10)
    refs = [Information(p.A, p.B, p.W, sc, predictor, OBSERVATION, m_range, plant=model, gain=gain) for _ in range(n)]

    def start(i: int) -> tuple[np.ndarray, np.ndarray]:
        x0 = rngs[i].uniform(-vec.init_range, vec.init_range, size=p.d)
        return x0, refs[i].reset(x0.copy(), rngs[i])

    xs, obs = map(list, zip(*(start(i) for i in range(n)), strict=True))
    vec.reset()
    act_rng = np.random.default_rng(seed)
    received = lost = 0
    for _ in range(2 * horizon + 3):
        _close(vec._obs, np.stack(obs))
        _close(vec._x, np.stack(xs))
        for i, ref in enumerate(refs):
            assert vec.info.M[i] == ref.M and vec.info.index[i] == ref.index
            assert vec.info.beta[i] == ref.beta and vec.info.acts[i] == ref.acts
            assert vec.info.received[i] == (ref.fresh is not None)
            if ref.fresh is not None:
                _close(vec.info.cov[i], ref.fresh[1])
            scheduled = ref.k % ref.M == ref.index
            received += ref.fresh is not None
            lost += scheduled and ref.fresh is None
        a = act_rng.uniform(-3, 3, size=(n, 1)).astype(np.float32)
        _, _, dones, _ = vec.step(a)
        for i, ref in enumerate(refs):
            u = np.clip(a[i].astype(np.float64) if ref.acts else np.zeros(1), p.u_min, p.u_max)
            z = rngs[i].standard_normal(p.d)
            xs[i] = step_plant(model, p.A, p.B, xs[i], u, mm(p.L, z))
            obs[i] = ref.step(u, xs[i], rngs[i])
            if dones[i]:
                xs[i], obs[i] = start(i)
    assert received > 20 and lost > 5, (received, lost)  # receptions and losses both happened


def test_single_env_is_environment_zero_of_the_batch() -> None:
    """TailControlEnv runs a one-environment batch: the same draws, so the same trajectory as
    environment 0 of the vector env (seeded alike)."""
    kw = {"system": SYSTEM, "horizon": 12, "num_systems": (1, 4), "predictor": "gpr_residual"}
    vec = rl.TailControlVecEnv(n_envs=2, seed=3, **kw)
    single = rl.TailControlEnv(**kw)
    single.np_random = np.random.default_rng([3, 0])
    o = single.reset()[0]
    np.testing.assert_array_equal(vec.reset()[0], o)
    for k in range(30):
        a = np.array([[0.5 * np.sin(k)], [0.0]], dtype=np.float32)
        ov, rv, dv, iv = vec.step(a)
        o, r, _, trunc, info = single.step(a[0])
        assert r == pytest.approx(float(rv[0]), rel=1e-6, abs=1e-6)
        assert info["aoi"] == single.info.beta
        if trunc:
            np.testing.assert_array_equal(iv[0]["terminal_observation"], o)
            o, _ = single.reset()
        np.testing.assert_array_equal(ov[0], o)


def test_core_rejects_bad_inputs() -> None:
    from tailwncs.errors import InvalidInputError

    vec = rl.TailControlVecEnv(n_envs=2, seed=0, system=SYSTEM, num_systems=3)
    core = vec.info.core
    vec.reset()
    with pytest.raises(InvalidInputError, match="u"):
        core.step(vec._x, np.full((2, 1), np.nan), np.zeros((2, 2)), np.zeros(2, dtype=bool), np.zeros((2, 12)))
    with pytest.raises(InvalidInputError, match="link"):
        core.step(vec._x, np.zeros((2, 1)), np.zeros((2, 2)), np.zeros(2, dtype=bool), np.zeros((2, 3)))
    with pytest.raises(InvalidInputError, match="envs"):
        core.reset([5], np.zeros((1, 2)), np.zeros(1, dtype=bool), np.zeros((1, 12)))


def test_a_path_loss_loses_the_closed_form_share_of_transmissions() -> None:
    """A class trains on its own loss rate: with M = 1 every slot is a transmission, and under
    fixed power a sensor 12 dB out reaches gamma_0 in the share ``success_probability`` of them
    (the channel's chi-square law), within 5 binomial standard errors."""
    from tailwncs.reference.channel import success_probability
    from tailwncs.sim import build_config

    system = SystemConfig(path_loss_db=12.0)
    sc = Scenario.paper(1, system=system)
    vec = rl.TailControlVecEnv(n_envs=8, seed=4, system=system, horizon=50, num_systems=1, scenario=sc)
    vec.reset()
    received = sent = 0
    for _ in range(500):
        vec.step(np.zeros((8, 1), dtype=np.float32))
        received += int(vec.info.received.sum())
        sent += 8
    p = success_probability(build_config(sc, "V1", 1, 1, 0)["channel"], 2, 10 ** (-1.2))
    assert 0.2 < p < 0.95  # a real share of losses, not the paper's p = 0.99998
    assert abs(received / sent - p) < 5 * np.sqrt(p * (1 - p) / sent), (received / sent, p)
