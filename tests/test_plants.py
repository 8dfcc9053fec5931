"""The cart-pole and the pendulum (issue 32): their linearizations, their Euler steps in the numpy
reference against finite differences and against the linearization near the upright, the
fleets they make, and the errors naming a bad parameter. The core against the reference slot by
slot is in ``test_sim_equivalence.py``; the core's own Jacobians in plant.rs and ekf.rs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import tailwncs
from tailwncs import Scenario, SystemConfig
from tailwncs.errors import InvalidInputError
from tailwncs.reference.sim import ekf_step, step_plant
from tailwncs.scenario import PLANT_PARAMS, cart_pole_linearization, pendulum_linearization
from tailwncs.sim import Method, build_config, core_input

CARTPOLE_FLEET = Path(__file__).resolve().parents[1] / "examples" / "cartpole_fleet.toml"

#: Small plant noise: the defaults' 0.02 per slot is the mountain car's scale, ~7 degrees of
#: angle per 20 ms slot for a cart-pole.
CART = {"plant": "cart_pole", "noise_var": 1e-5}
PEND = {"plant": "pendulum", "noise_var": 1e-5, "damping": 0.1}
OTHER = {
    "cart_pole": {"gravity": 3.7, "masscart": 2.5, "masspole": 0.7, "length": 1.3, "dt": 0.01},
    "pendulum": {"gravity": 9.81, "mass": 0.3, "length": 0.4, "damping": 0.6, "dt": 0.01},
}


def _system(plant: str, params: dict[str, float]) -> SystemConfig:
    return SystemConfig(plant=plant, **params)


def _numeric(plant: dict, x: np.ndarray, u: float, h: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of the reference step in x (D x D) and u (D)."""
    d = len(x)
    zero, eye = np.zeros(d), np.eye(d)

    def f(x: np.ndarray, u: float) -> np.ndarray:
        return step_plant(plant, eye, np.zeros((d, 1)), x, np.array([u]), zero)

    fx = np.column_stack([(f(x + h * e, u) - f(x - h * e, u)) / (2 * h) for e in eye])
    return fx, (f(x, u + h) - f(x, u - h)) / (2 * h)


@pytest.mark.parametrize("plant", sorted(PLANT_PARAMS))
@pytest.mark.parametrize("which", ["default", "other"])
def test_the_linearization_is_the_steps_jacobian_at_the_upright(plant: str, which: str) -> None:
    """A, B written out (scenario.py) against central differences of the reference's Euler step
    (error ~ h^2 x the third derivatives, below 1e-9 here)."""
    s = _system(plant, {} if which == "default" else OTHER[plant])
    A, B = s.matrices()[:2]
    fx, fu = _numeric(s.plant_wire(), np.zeros(A.shape[0]), 0.0)
    np.testing.assert_allclose(fx, A, atol=1e-9)
    np.testing.assert_allclose(fu, B[:, 0], atol=1e-9)
    lin = cart_pole_linearization if plant == "cart_pole" else pendulum_linearization
    np.testing.assert_array_equal(np.array(lin(**s.plant_params())[0]), A)


def test_the_cart_pole_is_gymnasiums() -> None:
    """CartPole-v1's textbook linearization: thetaacc = 15.78 theta - 1.463 F, xacc = -0.717 theta + 0.976 F."""
    A, B = SystemConfig(plant="cart_pole").matrices()[:2]
    dt = 0.02
    got = [A[3, 2] / dt, A[1, 2] / dt, B[3, 0] / dt, B[1, 0] / dt]
    np.testing.assert_allclose(got, [15.776, -0.7171, -1.4634, 0.9756], atol=1e-3)


@pytest.mark.parametrize("plant", sorted(PLANT_PARAMS))
def test_the_step_leaves_its_linearization_at_second_order(plant: str) -> None:
    """Near the upright the gap between the nonlinear step and A x + B u is O(|x|^2): below
    |x|^2 in size, and shrinking at least 4x per halving of (x, u). Both maps are odd in (x, u)
    (a motion's mirror image is a motion), so it is in fact third order: 8x per halving."""
    s = _system(plant, OTHER[plant])
    A, B = s.matrices()[:2]
    d = A.shape[0]
    direction = np.linspace(1.0, -0.6, d)
    gaps = []
    for eps in (0.04, 0.02, 0.01):
        x, u = eps * direction, np.array([0.5 * eps])
        gaps.append(np.abs(step_plant(s.plant_wire(), A, B, x, u, np.zeros(d)) - (A @ x + B @ u)).max())
        assert gaps[-1] < eps**2
    assert gaps[0] > 0 and gaps[0] / gaps[1] > 3.9 and gaps[1] / gaps[2] > 3.9, gaps
    np.testing.assert_allclose([gaps[0] / gaps[1], gaps[1] / gaps[2]], 8.0, rtol=0.03)


@pytest.mark.parametrize("plant", sorted(PLANT_PARAMS))
def test_the_reference_ekf_jacobian_is_central_differences(plant: str) -> None:
    """ekf_step's covariance step F P F^T + W (G = I: w enters after the step) at states away
    from the upright, P = E_jj picking each column of F; its mean is the noise-free step."""
    s = _system(plant, OTHER[plant])
    A, B, _, _, _, _, _ = s.matrices()
    d = A.shape[0]
    W = 0.01 * np.eye(d) + 0.001
    rng = np.random.default_rng(4)
    for _ in range(3):
        x = rng.uniform(-2.0, 2.0, d)
        fx, _ = _numeric(s.plant_wire(), x, 0.7)
        mean, P0 = ekf_step(s.plant_wire(), A, B, W, x, np.zeros((d, d)), np.array([0.7]))
        np.testing.assert_array_equal(mean, step_plant(s.plant_wire(), A, B, x, np.array([0.7]), np.zeros(d)))
        np.testing.assert_allclose(P0, W, atol=1e-15)
        for j in range(d):
            P = np.zeros((d, d))
            P[j, j] = 1.0
            Pj = ekf_step(s.plant_wire(), A, B, W, x, P, np.array([0.7]))[1]
            np.testing.assert_allclose(Pj, np.outer(fx[:, j], fx[:, j]) + W, atol=1e-8)


CART_FLEET = Scenario.paper(4, systems=[CART, {**CART, "masspole": 0.2, "length": 0.6}] * 2)
PEND_FLEET = Scenario.paper(4, systems=[PEND, {**PEND, "mass": 0.5}] * 2)


@pytest.mark.parametrize(
    "method",
    [
        Method("round_robin", "none", "lqr", "V1-lqr"),
        Method("round_robin", "kalman", "lqr", "V1+K-lqr"),
        Method("max_age", "kalman", "lqr"),
        Method("max_age", "ekf", "lqr"),
    ],
    ids=lambda m: f"{m.scheduler}-{m.predictor}",
)
@pytest.mark.parametrize("fleet", ["cart_pole", "pendulum"])
def test_fleets_of_the_new_plants_simulate_and_stay_up(fleet: str, method: Method) -> None:
    """V1-style (round robin, no predictor) and V1+A-style (a predictor, here with LQR) methods
    run for 400 slots without diverging. With a predictor every loop stays near the upright
    (|angle| < 0.3 rad); without one a controller holds each reception for M = 4 slots, and the
    poles fall (measured on cart-poles: M <= 2 stays up)."""
    scenario = CART_FLEET if fleet == "cart_pole" else PEND_FLEET
    res = tailwncs.simulate(scenario, method, runs=2, horizon=400, seed=3, trajectories=[0])
    assert not np.any(res.diverged_slot >= 0)
    assert np.all(np.isfinite(res.stability_cost)) and np.all(res.successes > 0)
    angle = res.trajectories[0]["x"][..., 2 if fleet == "cart_pole" else 0]
    if method.predictor != "none":
        assert np.abs(angle).max() < 0.3, np.abs(angle).max()


@pytest.mark.parametrize("preset", tailwncs.sim.METHODS)
def test_every_preset_runs_on_the_cart_pole_fleet(preset: str) -> None:
    """Each method preset on cart-poles, its policy roles given as each system's LQR gain (no
    shipped policy was trained on a cart-pole; `tailwncs train --config` trains them): it runs,
    and stays finite for 200 slots (the presets' predictors include the GPR and ARIMA ones,
    whose fits are not tuned to this plant, so staying up is not claimed)."""
    fleet = CART_FLEET.replace(tail_policy="lqr", classic_policy="lqr", aware_policy="lqr")
    res = tailwncs.simulate(fleet, preset, runs=1, horizon=200, seed=3)
    assert res.method == preset and np.all(np.isfinite(res.total_cost))


def test_ekf_differs_from_kalman_on_the_cart_pole() -> None:
    """Not vacuous: away from the upright the EKF's map is not the linearization's."""
    sc = Scenario.paper(4, system={**CART, "x0": [0.0, 0.0, 0.25, 0.0]})
    kw = {"runs": 1, "horizon": 60, "seed": 1, "shadow_predictors": ("kalman", "ekf")}
    res = tailwncs.simulate(sc, Method("round_robin", "none", "lqr"), **kw)
    assert not np.array_equal(res.shadow_err_sq[:, 0], res.shadow_err_sq[:, 1])


@pytest.mark.parametrize(
    ("fields", "param"),
    [
        ({"plant": "cart_pole", "masscart": 0.0}, "masscart"),
        ({"plant": "cart_pole", "masspole": -0.1}, "masspole"),
        ({"plant": "cart_pole", "length": float("nan")}, "length"),
        ({"plant": "cart_pole", "dt": 0.0}, "dt"),
        ({"plant": "cart_pole", "gravity": float("inf")}, "gravity"),
        ({"plant": "pendulum", "mass": 0.0}, "mass"),
        ({"plant": "pendulum", "damping": -1.0}, "damping"),
        ({"plant": "pendulum", "masscart": 1.0}, "masscart"),
        ({"plant": "mountain_car", "length": 1.0}, "length"),
        ({"plant": "cart_pole", "A": [[1.0, 0.1], [0.0, 1.0]], "B": [[0.0], [0.1]]}, "D = 4, N = 1"),
        ({"plant": "pendulum", "A": [[1.0, 0.1], [0.0, 1.0]], "B": [[0.0, 1.0], [0.1, 0.0]]}, "D = 2, N = 1"),
    ],
)
def test_bad_parameters_are_named(fields: dict, param: str) -> None:
    with pytest.raises(InvalidInputError, match=param):
        SystemConfig(**fields)


def test_the_core_names_bad_plant_parameters() -> None:
    from tailwncs import _tailcore

    cfg, _ = core_input(build_config(CART_FLEET, Method("round_robin", "kalman", "lqr"), runs=1, horizon=5, seed=0))
    cfg["systems"][1]["plant"]["masspole"] = -1.0
    with pytest.raises(InvalidInputError, match=r"`systems\[1\].masspole`"):
        _tailcore.simulate(cfg)
    cfg["systems"][1]["plant"] = {"model": "mountain_car", "alpha": 0.0025, "b": 3.0, "masscart": 1.0}
    with pytest.raises(InvalidInputError, match=r"`systems\[1\].plant.masscart`"):
        _tailcore.simulate(cfg)
    cfg["systems"][1]["plant"] = {"model": "pendulum"}
    with pytest.raises(InvalidInputError, match=r"`systems\[1\].plant`: expected D = 2, N = 1 for the pendulum"):
        _tailcore.simulate(cfg)


def test_a_fleet_shares_one_slot_length() -> None:
    """Pendulums stepping at 0.05 and 0.02 s cannot share the uplink's slots; the cart-pole's
    default step is the scenario's dt."""
    with pytest.raises(InvalidInputError, match="dt"):
        Scenario.paper(2, systems=[PEND, {**PEND, "dt": 0.02}])
    assert CART_FLEET.dt == 0.02 and PEND_FLEET.dt == 0.05


def test_a_scenario_of_new_plants_reads_back_and_describes_itself() -> None:
    back = Scenario.from_toml(CART_FLEET.to_toml())
    assert back == CART_FLEET
    assert CART_FLEET.describe_fleet() == (
        "2 x cart_pole(noise_var=1e-05) + 2 x cart_pole(masspole=0.2, length=0.6, noise_var=1e-05)"
    )


def test_the_training_environments_step_the_new_plants_with_their_parameters() -> None:
    """The control environment's core step (one call for the batch) is the plant's own Euler map
    with the system's parameters, noise added after it, as the reference steps it: not the
    default plant's. Both evaluate the same formulas; only the summation order of L z and of the
    step's few sums may differ, so they agree to a few roundings of the state's magnitude (< 10
    here): 1e-13 absolute."""
    import copy

    from tailwncs.rl import TailControlEnv

    for plant, params in OTHER.items():
        system = _system(plant, {**params, "noise_var": 1e-4})
        env = TailControlEnv(system=system, objective="classic", init_range=0.2)
        env.reset(seed=3)
        A, B, W, *_ = system.matrices()
        L = np.linalg.cholesky(W)
        default = _system(plant, {"noise_var": 1e-4}).plant_wire()
        for k in range(20):
            x, g = env._x.copy(), copy.deepcopy(env.np_random)
            u = np.array([0.7 * np.sin(k)], dtype=np.float32)
            env.step(u)
            w = L @ g.standard_normal(len(x))
            want = step_plant(system.plant_wire(), A, B, x, u.astype(np.float64), w)
            np.testing.assert_allclose(env._x, want, rtol=0, atol=1e-13, err_msg=f"{plant} step {k}")
            other = step_plant(default, A, B, x, u.astype(np.float64), w)
            assert np.abs(other - want).max() > 1e-9, "the defaults would pass too: not a test of the parameters"


def test_an_lqr_warm_started_policy_holds_the_cart_pole_as_lqr_does(tmp_path) -> None:
    """``train(warm_start="lqr")``: the PPO actor starts fitted to the plant's LQR law on the
    observations it visits (docs/own_plant.md), so after one short epoch it already holds a
    cart-pole under round robin over four loops, as LQR does, at a cost near LQR's; the fit's
    residual is recorded. A randomly initialised actor's first epochs let the pole fall."""
    pytest.importorskip("torch")
    from tailwncs.policy import load_policy
    from tailwncs.rl.train import train

    system = SystemConfig(plant="cart_pole", noise_var=1e-5, x0=[0.0, 0.0, 0.1, 0.0])
    scenario = Scenario(systems=[system] * 4)
    r = train(
        "classic",
        "ppo",
        "mlp",
        epochs=1,
        episodes_per_epoch=8,
        seed=0,
        out=tmp_path,
        progress=False,
        command="t",
        system=system,
        horizon=50,
        num_systems=4,
        observation="state+age+cov",
        init_range=0.2,
        scenario=scenario,
        gamma=0.99,
        warm_start="lqr",
    )
    warm = load_policy(r.policy_path)["meta"]["warm_start"]
    assert warm["kind"] == "lqr" and warm["samples"] > 1000
    # The LQR force on the data is a few newtons (K's angle entry is ~30 N/rad at up to 0.2 rad):
    # a residual of 0.2 N is a fit of the law, not of its scale.
    assert warm["rms_action_error"] < 0.2, warm
    res = {}
    for name, policy in (("warm", str(r.policy_path)), ("lqr", "lqr")):
        sc = scenario.model_copy(update={"aware_policy": policy} if name == "warm" else {})
        pol = "aware" if name == "warm" else "lqr"
        res[name] = tailwncs.simulate(
            sc, Method("round_robin", "kalman", pol), runs=10, horizon=500, seed=1, trajectories=True
        )
    for name, rr in res.items():
        assert not rr.diverged.any(), name
        assert max(np.abs(t["x"][:, :, 2]).max() for t in rr.trajectories.values()) < 0.5, name
    ratio = res["warm"].summary()["total_cost"] / res["lqr"].summary()["total_cost"]
    assert ratio < 1.2, ratio


def test_a_warm_start_needs_a_ppo_mlp_actor(tmp_path) -> None:
    pytest.importorskip("torch")
    from tailwncs.rl.train import train

    for kwargs, param in (({"warm_start": "dare"}, "warm_start"), ({"warm_start": "lqr", "algo": "sac"}, "warm_start")):
        with pytest.raises(InvalidInputError, match=f"`{param}`"):
            train(**{"objective": "classic", "epochs": 1, "out": tmp_path, "progress": False, **kwargs})


def test_train_check_counts_the_runs_in_which_a_pole_fell(capsys) -> None:
    """``train --check`` on a cart-pole fleet: with a predictor LQR keeps every pole within 0.5 rad;
    without one (each reception held for four slots) the poles fall, and the count says so."""
    from tailwncs.cli import main

    counts = {}
    for predictor in ("kalman", "none"):
        assert (
            main(
                [
                    "train",
                    "--check",
                    "lqr",
                    "--config",
                    str(CARTPOLE_FLEET),
                    "--predictor",
                    predictor,
                    "--runs",
                    "5",
                    "--slots",
                    "300",
                    "--seed",
                    "1",
                ]
            )
            == 0
        )
        row = capsys.readouterr().out.splitlines()[-1]  # the last row, LQR's
        counts[predictor] = [int(v) for v in row.split()[-4:]]
    assert counts["kalman"] == [0, 0, 0, 0]
    assert sum(counts["none"]) > 0, counts


def test_the_warm_start_defaults_to_lqr_for_the_upright_plants_only() -> None:
    from tailwncs.train_command import resolve_warm_start

    assert [resolve_warm_start("auto", "ppo", "mlp", p) for p in ("cart_pole", "pendulum")] == ["lqr", "lqr"]
    assert [resolve_warm_start("auto", "ppo", "mlp", p) for p in ("mountain_car", "linear")] == ["none", "none"]
    assert resolve_warm_start("auto", "sac", "mlp", "cart_pole") == "none"
    assert resolve_warm_start("none", "ppo", "mlp", "cart_pole") == "none"
