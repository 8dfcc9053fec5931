"""The Rust simulator (``tailwncs.simulate``) against the numpy reference (``tailwncs.reference.simulate``).

Both are fed the same injected standard normals and uniforms, and must give the same trajectories
and per-run costs to 1e-9. The scenarios are small (M = 3, K = 60, 2 runs) and kept well behaved
(a mildly unstable plant under control): round-off differences between the two cores (e.g. the MMSE
receiver in information form in Rust, in the literal eq. 4-5 form in the reference) then stay at
round-off instead of being amplified by a diverging closed loop.

ARIMA is the exception: its Levenberg-Marquardt fit accepts a step only on a strict decrease of
the sum of squares and stops on a relative improvement of 1e-12, so it resolves parameters to about
sqrt(eps), and on the short windows of the first slots the fit is chaotic in its input. Two cores
whose estimates differ at round-off therefore drift apart after the first ARIMA fit, whoever is right.
ARIMA runs are instead compared slot by slot: the reference *follows* the Rust trajectory (every
slot starts from the Rust plant states and used states), and each slot's schedule, estimates,
predictions, actions and the costs must agree to 1e-9 (on identical input the reference ARIMA fit
follows the Rust one bit for bit).

The control-aware scheduler's bound G_l is 1 in nearly every slot of the paper's setting, so the
schedule does not depend on it there; ``G_L`` is a setting where it does.
"""

from __future__ import annotations

import numpy as np
import pytest

import tailwncs
import tailwncs.reference as reference
from _equivalence import COSTS, COUNTERS, TOL, assert_same
from tailwncs import Scenario
from tailwncs.policy import linear_policy, mlp_policy, shipped_policy_path
from tailwncs.reference.sim import make_injected, simulate_config
from tailwncs.sim import METHODS, PREDICTORS, SCHEDULERS, Method, build_config, result_from_raw

K, RUNS = 60, 2

#: A mildly unstable, controllable plant (eigenvalues 1.02 and 0.95).
TAME = {"A": [[1.02, 0.1], [0.0, 0.95]], "B": [[0.0], [0.5]], "x0": [-1.5, 0.5]}
#: Truncated channel inversion with gamma_0 = 33 dB: a system is ineligible when ||H||^2 < 2 (about 14% of slots).
#: GPR hyperparameters with a smooth kernel (l = 1): with the sharper maximum-likelihood defaults
#: (l = 0.31) the MLP + GPR closed loop of this plant amplifies round-off by about 1e4 per 30 slots,
#: so whole runs stop being comparable at 1e-9 after ~40 slots; `test_default_gpr_slot_by_slot`
#: covers the defaults slot by slot instead.
SMOOTH_GPR = {"gpr_h": 1.0, "gpr_l": 1.0, "gpr_s": 50.0, "gpr_noise": 0.01}
BASE = Scenario.paper(3, system=TAME, power="inversion", gamma0_db=33.0, **SMOOTH_GPR)
#: A stable plant with little noise, and zeta = 0.9: the scheduling bound G_l then matters.
STABLE = {"A": [[0.9, 0.1], [0.0, 0.8]], "B": [[0.0], [1.0]], "x0": [-0.5, 0.5], "noise_var": 0.001}
G_L = BASE.replace(systems=[STABLE] * 3, zeta=0.9)
#: The same with zeta = 1 and even less noise: the ARIMA residual variance (Psi) then matters.
G_L_QUIET = G_L.replace(systems=[{**STABLE, "noise_var": 2e-4}] * 3, zeta=1.0)


def run_both(
    scenario: Scenario, method: Method | str, seed: int = 7, runs: int = RUNS, horizon: int = K
) -> tuple[tailwncs.Result, tailwncs.Result]:
    inj = make_injected(scenario, runs, horizon, seed)
    rust = tailwncs.simulate(scenario, method, runs=runs, horizon=horizon, seed=seed, trajectories=True, injected=inj)
    ref = reference.simulate(scenario, method, runs=runs, horizon=horizon, seed=seed, trajectories=True, injected=inj)
    return rust, ref


def check(
    scenario: Scenario, method: Method | str, seed: int = 7, tol: dict[str, float] = TOL
) -> tuple[tailwncs.Result, tailwncs.Result]:
    rust, ref = run_both(scenario, method, seed)
    assert_same(rust, ref, tol)
    return rust, ref


# ----------------------------------------------------------------------------------------------
# Scheduler x predictor.
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("predictor", [p for p in PREDICTORS if p != "arima"])
@pytest.mark.parametrize("scheduler", SCHEDULERS)
def test_scheduler_predictor(scheduler: str, predictor: str) -> None:
    rust, _ = check(BASE, Method(scheduler, predictor, "lqr"))
    assert np.all(rust.transmissions > 0)
    if scheduler in ("round_robin", "random"):  # they schedule blindly: some transmissions fail
        assert np.all(rust.successes < rust.transmissions)


def test_the_schedulers_differ() -> None:
    """The grid above is not copies of one schedule (the Whittle index is max-age on these
    identical loops, by design: test_schedulers.py)."""
    distinct = [s for s in SCHEDULERS if s != "whittle"]
    schedules = {
        s: tailwncs.simulate(BASE, Method(s, "gpr", "lqr"), runs=1, horizon=K, seed=7, trajectories=True)
        .trajectories[0]["scheduled"]
        .tolist()
        for s in distinct
    }
    assert len({tuple(v) for v in schedules.values()}) == len(distinct)


def check_followed(
    scenario: Scenario, method: Method | str, seed: int = 7, runs: int = RUNS, horizon: int = K
) -> tuple[tailwncs.Result, tailwncs.Result]:
    """Slot-by-slot comparison: the reference follows the Rust trajectory (each slot starts from the
    Rust plant states and the states the Rust controllers used, see ``simulate_config``), and
    every slot's decisions, estimates, predictions, actions and the costs must agree to 1e-9."""
    inj = make_injected(scenario, runs, horizon, seed)
    rust = tailwncs.simulate(scenario, method, runs=runs, horizon=horizon, seed=seed, trajectories=True, injected=inj)
    cfg = build_config(scenario, method, runs, horizon, seed, True, 0, inj)
    ref = result_from_raw(simulate_config(cfg, follow=rust.trajectories), cfg)
    assert_same(rust, ref)
    return rust, ref


@pytest.mark.parametrize("scheduler", SCHEDULERS)
def test_arima_slot_by_slot(scheduler: str) -> None:
    check_followed(BASE.replace(arima_window=12), Method(scheduler, "arima", "lqr"), runs=1, horizon=30)


@pytest.mark.simd
@pytest.mark.parametrize("order", [(1, 1, 0), (0, 1, 1), (1, 0, 0)])
def test_arima_orders_slot_by_slot(order: tuple[int, int, int]) -> None:
    scenario = G_L_QUIET.replace(arima_window=12, arima_order=order)
    check_followed(scenario, Method("control_aware", "arima", "lqr"), runs=1, horizon=40)


def test_arima_full_simulation_until_the_first_fit() -> None:
    """Without following, the two simulations agree to round-off until the first ARIMA fit (before
    it, the predictor holds the last value), and the state-blind schedules, AoI and powers throughout."""
    first_fit = sum(BASE.arima_order) + 2
    for scheduler in ("round_robin", "max_age", "random"):
        rust, ref = run_both(BASE.replace(arima_window=10), Method(scheduler, "arima", "lqr"), horizon=12)
        for key in ("transmissions", "successes", "diverged_slot"):
            np.testing.assert_array_equal(getattr(rust, key), getattr(ref, key))
        np.testing.assert_allclose(rust.aoi, ref.aoi, **TOL)
        np.testing.assert_allclose(rust.power, ref.power, **TOL)
        for r, tr in rust.trajectories.items():
            tf = ref.trajectories[r]
            for key in ("scheduled", "success", "aoi", "power"):
                np.testing.assert_allclose(tr[key], tf[key], err_msg=key, **TOL)
            for key in ("x", "u", "x_used"):
                np.testing.assert_allclose(tr[key][:first_fit], tf[key][:first_fit], err_msg=key, **TOL)


# ----------------------------------------------------------------------------------------------
# The scheduling bound G_l.
# ----------------------------------------------------------------------------------------------


def test_scheduling_bound() -> None:
    """Settings where G_l (eq. 15) takes values inside (0, 1) as well as 0 and 1, and changes the
    control-aware schedule (with the paper's zeta = 0.1 and a plant near instability it is 1 nearly
    always, and the schedule does not depend on it)."""
    check(G_L, Method("control_aware", "gpr", "lqr"))
    check(G_L.replace(zeta=1.0), Method("control_aware", "gpr", POLICIES["mlp"]))
    check(G_L_QUIET, Method("control_aware", "kalman", "lqr"))


def test_comparisons_are_not_vacuous(monkeypatch: pytest.MonkeyPatch) -> None:
    """A reference with G_l off by 10%, an ARIMA residual variance (the control-aware Psi) off by
    10%, or ARIMA fits without warm starts, is caught."""
    import tailwncs.reference.sim as rsim

    g_l, fit, var = rsim.g_l, rsim.arima_fit, rsim._css_residual_variance
    with monkeypatch.context() as mp:
        mp.setattr(rsim, "g_l", lambda ups, gam: 0.9 * g_l(ups, gam))
        with pytest.raises(AssertionError):
            check(G_L, Method("control_aware", "gpr", "lqr"))
    with monkeypatch.context() as mp:
        mp.setattr(rsim, "arima_fit", lambda y, order, init: fit(y, order, None))
        with pytest.raises(AssertionError):
            check_followed(BASE.replace(arima_window=12), Method("round_robin", "arima", "lqr"), runs=1, horizon=20)
    with monkeypatch.context() as mp:
        mp.setattr(rsim, "_css_residual_variance", lambda y, order, p: 1.1 * var(y, order, p))
        scenario = G_L_QUIET.replace(arima_window=12, arima_order=(1, 1, 0))
        with pytest.raises(AssertionError):
            check_followed(scenario, Method("control_aware", "arima", "lqr"), runs=1, horizon=40)


# ----------------------------------------------------------------------------------------------
# Policies.
# ----------------------------------------------------------------------------------------------


def _mlp(seed: int, **kwargs: object) -> dict:
    rng = np.random.default_rng(seed)
    layers = [
        (0.5 * rng.standard_normal((8, 2)), 0.1 * rng.standard_normal(8)),
        (0.5 * rng.standard_normal((1, 8)), [0.05]),
    ]
    return mlp_policy(layers, "tanh", **kwargs)


POLICIES = {
    "zero": "zero",
    "lqr": "lqr",
    "linear": linear_policy([[0.35, 0.9]]),
    "mlp": _mlp(1),
    "mlp_squash": _mlp(2, squash=True, out_scale=[10.0]),
}


@pytest.mark.simd
@pytest.mark.parametrize("method", ["round_robin+none", "control_aware+kalman", "control_aware+gpr"])
@pytest.mark.parametrize("policy", list(POLICIES))
def test_policies(policy: str, method: str) -> None:
    scheduler, predictor = method.split("+")
    rust, _ = check(BASE, Method(scheduler, predictor, POLICIES[policy]))
    if scheduler == "control_aware" and policy == "zero":
        # Phi = 0: A_c = A is not Schur stable, Z = I every slot for every system.
        np.testing.assert_array_equal(rust.z_fallbacks, 3 * K)


def test_online_gain_fit_is_used() -> None:
    """With a short gain window the control-aware scheduler fits Phi online from the first slots."""
    check(BASE.replace(gain_window=5), Method("control_aware", "kalman", POLICIES["mlp_squash"]))
    check(BASE.replace(gain_window=3), Method("control_aware", "none", POLICIES["mlp"]))


def test_gain_fit_on_collinear_states_falls_back() -> None:
    # Between a system's first and second reception the GPR means are multiples of its one
    # observation, so a 3-slot gain window holds collinear states (X of rank 1).
    check(BASE.replace(gain_window=3), Method("control_aware", "gpr", POLICIES["mlp"]))


@pytest.mark.parametrize("policy", ["lqr", "mlp_squash"])
def test_default_gpr_slot_by_slot(policy: str) -> None:
    scenario = Scenario.paper(3, system=TAME, power="inversion", gamma0_db=33.0)
    check_followed(scenario, Method("control_aware", "gpr", POLICIES.get(policy, policy)))


@pytest.mark.simd
@pytest.mark.parametrize("name", ["V1", "V4", "Full"])
def test_presets(name: str) -> None:
    method = METHODS[name]
    if not shipped_policy_path(str(method.policy)).exists():
        pytest.skip(f"the shipped policy {method.policy!r} is not there yet")
    check(BASE, name)


@pytest.mark.simd
@pytest.mark.parametrize("name", ["V2", "V3"])
def test_arima_presets_slot_by_slot(name: str) -> None:
    method = METHODS[name]
    if not shipped_policy_path(str(method.policy)).exists():
        pytest.skip(f"the shipped policy {method.policy!r} is not there yet")
    check_followed(BASE.replace(arima_window=12), name, runs=1, horizon=30)


# ----------------------------------------------------------------------------------------------
# Channels, power policies, plants, fleets, divergence.
# ----------------------------------------------------------------------------------------------


@pytest.mark.simd
@pytest.mark.parametrize("power", ["fixed", "inversion"])
@pytest.mark.parametrize("channel", ["complex", "real"])
def test_channels_and_power(channel: str, power: str) -> None:
    # Fixed 28.2 dBm needs ||H||^2 >= 1.9 at 31 dB; inversion needs ||H||^2 >= 2 at 33 dB.
    gamma0 = 31.0 if power == "fixed" else 33.0
    scenario = BASE.replace(channel=channel, power=power, gamma0_db=gamma0)
    for method in (Method("round_robin", "kalman", "lqr"), Method("control_aware", "gpr", "lqr")):
        rust, _ = check(scenario, method)
        if method.scheduler == "round_robin":
            assert np.all(rust.successes < rust.transmissions)  # some slots were ineligible


def test_noise_omega_and_prior() -> None:
    """Non-default N0, bandwidth, Omega and S (the receiver's prior) reach both cores alike."""
    scenario = BASE.replace(n0=0.5, bandwidth=2.0, omega=[[1.0, 0.2], [0.0, 0.8]], S=[[2.0, 0.3], [0.3, 1.0]])
    check(scenario, Method("control_aware", "kalman", "lqr"))
    check(scenario.replace(channel="real", power="fixed", gamma0_db=30.0), Method("max_age", "gpr", "lqr"))


@pytest.mark.simd
def test_mountain_car() -> None:
    """The nonlinear plant, under LQR (its random-MLP closed loop is chaotic: round-off grows without bound)."""
    scenario = Scenario.paper(3, system={"plant": "mountain_car", "x0": [-0.5, 0.0]})
    check(scenario, Method("round_robin", "none", "lqr"))
    check(scenario, Method("control_aware", "kalman", "lqr"))
    check(scenario, Method("random", "kalman", "lqr"))
    inversion = scenario.replace(power="inversion", gamma0_db=30.0)
    check(inversion, Method("max_age", "kalman", "lqr"))
    check(inversion, Method("control_aware", "kalman", "lqr"))


def _cov_aware_mlp() -> dict:
    """A small tanh MLP on (x, ln beta, ln(1 + tr Psi)): its actions read the predictor's covariance."""
    rng = np.random.default_rng(3)
    layers = [
        (0.3 * rng.standard_normal((8, 4)), 0.1 * rng.standard_normal(8)),
        (0.3 * rng.standard_normal((1, 8)), [0.0]),
    ]
    return mlp_policy(layers, "tanh", observation="state+age+cov")


@pytest.mark.parametrize("scheduler", ["control_aware", "voi"])
@pytest.mark.parametrize("policy", ["lqr", "cov_aware"])
def test_ekf_on_the_mountain_car(scheduler: str, policy: str) -> None:
    """The plant's own map and its Jacobians (predictor/ekf.rs) against the reference's on the
    nonlinear plant (the parametrized tests above run ekf on a linear plant only); the actions of
    the covariance-aware policy read its covariance."""
    scenario = Scenario.paper(3, system={"plant": "mountain_car", "x0": [-0.5, 0.0]})
    rust, _ = check(scenario, Method(scheduler, "ekf", _cov_aware_mlp() if policy == "cov_aware" else policy))
    assert np.all(rust.transmissions > 0)


#: Cart-poles and pendulums (issue 32) of two classes each, with little plant noise (their
#: default 0.02 per slot is the mountain car's scale) and off the upright at the start.
CART_POLES = Scenario.paper(
    3,
    systems=[
        {"plant": "cart_pole", "noise_var": 1e-5, "x0": [0.2, 0.0, 0.1, -0.2]},
        {"plant": "cart_pole", "noise_var": 1e-5, "masspole": 0.2, "length": 0.6},
        {"plant": "cart_pole", "noise_var": 1e-5, "x0": [-0.1, 0.1, -0.15, 0.0]},
    ],
    power="inversion",
    gamma0_db=30.0,
)
PENDULUMS = Scenario.paper(
    3,
    systems=[
        {"plant": "pendulum", "noise_var": 1e-5, "x0": [0.2, -0.1]},
        {"plant": "pendulum", "noise_var": 1e-5, "mass": 0.5, "damping": 0.2},
        {"plant": "pendulum", "noise_var": 1e-5, "x0": [-0.15, 0.3]},
    ],
    power="inversion",
    gamma0_db=30.0,
)


@pytest.mark.parametrize("fleet", ["cart_pole", "pendulum"])
@pytest.mark.parametrize(
    "method",
    [Method("round_robin", "none", "lqr"), Method("max_age", "kalman", "lqr"), Method("control_aware", "ekf", "lqr")],
    ids=lambda m: f"{m.scheduler}-{m.predictor}",
)
def test_cart_poles_and_pendulums(fleet: str, method: Method) -> None:
    """The new plants' Euler steps (plant.rs) and the EKF's Jacobians (ekf.rs) against the
    reference's, slot by slot on injected draws; truncated inversion loses some receptions."""
    rust, _ = check(CART_POLES if fleet == "cart_pole" else PENDULUMS, method)
    assert np.all(rust.transmissions > 0) and not np.any(rust.diverged)


@pytest.mark.simd
def test_heterogeneous_fleet_of_mountain_cars() -> None:
    cars = BASE.replace(
        systems=[
            {"plant": "mountain_car", "alpha": 0.004, "b": 2.0, "x0": [-0.6, 0.1]},
            {"plant": "mountain_car", "alpha": 0.0025, "b": 3.0, "noise_var": 0.01, "eta": [0.2, 0.05]},
            {"plant": "mountain_car", "alpha": 0.002, "b": 4.0, "x0": [0.3, -0.1], "Q": [[2.0, 0.0], [0.0, 0.5]]},
        ]
    )
    rust, _ = check(cars, Method("control_aware", "kalman", "lqr"))
    check(cars, Method("round_robin", "none", "lqr"))
    assert len({tuple(np.round(c, 12)) for c in rust.stability_cost.T}) == 3


def test_heterogeneous_fleet_of_linear_plants() -> None:
    fleet = BASE.replace(
        systems=[
            TAME,
            {"A": [[0.98, 0.2], [-0.05, 1.03]], "B": [[0.1], [0.6]], "W": [[0.03, 0.01], [0.01, 0.02]]},
            {"A": [[1.05, 0.0], [0.1, 0.9]], "B": [[0.4], [0.2]], "noise_var": 0.005, "x0": [0.2, 1.2], "Y": [[3.0]]},
        ]
    )
    check(fleet, Method("control_aware", "gpr", "lqr"))
    check(fleet, Method("random", "kalman", POLICIES["linear"]))
    check(fleet, Method("max_age", "none", "lqr"))


def test_divergence() -> None:
    """A tiny divergence bound: both cores stop the run at the same slot and system, report NaN costs
    and keep the whole slots simulated before it."""
    scenario = Scenario.paper(3, divergence_bound=4.0, plant="linear")
    for method in (Method("round_robin", "none", "zero"), Method("control_aware", "gpr", "zero")):
        rust, ref = check(scenario, method)
        assert np.all(rust.diverged) and np.all(ref.diverged)
        assert np.all(np.isnan(ref.stability_cost)) and np.all(np.isnan(ref.comm_cost))
        for r, tr in ref.trajectories.items():
            assert tr["x"].shape[0] == tr["scheduled"].shape[0] == ref.diverged_slot[r] > 0


def test_divergence_of_one_run_only() -> None:
    # |x| peaks at 1.72 in run 0 and 1.97 in run 1 of this draw.
    rust, ref = check(BASE.replace(divergence_bound=1.85), Method("round_robin", "none", "lqr"), seed=0)
    assert ref.diverged.tolist() == [False, True]
    assert np.all(np.isfinite(ref.stability_cost[0])) and np.all(np.isnan(ref.stability_cost[1]))
    assert ref.trajectories[0]["x"].shape[0] == K > ref.trajectories[1]["x"].shape[0]


# ----------------------------------------------------------------------------------------------
# Results depend on (seed, run index) only.
# ----------------------------------------------------------------------------------------------


def _assert_identical(a: tailwncs.Result, b: tailwncs.Result) -> None:
    for key in (*COSTS, *COUNTERS):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert sorted(a.trajectories) == sorted(b.trajectories)
    for r, tr in a.trajectories.items():
        for key, v in tr.items():
            np.testing.assert_array_equal(v, b.trajectories[r][key], err_msg=f"{r} {key}")


def test_threads_do_not_change_results() -> None:
    method = Method("control_aware", "gpr", "lqr")
    one = tailwncs.simulate(BASE, method, runs=6, horizon=K, seed=11, trajectories=True, threads=1)
    two = tailwncs.simulate(BASE, method, runs=6, horizon=K, seed=11, trajectories=True, threads=2)
    _assert_identical(one, two)


def test_chunked_simulation_equals_unchunked() -> None:
    method = Method("control_aware", "kalman", "lqr")
    whole = tailwncs.simulate(BASE, method, runs=5, horizon=K, seed=3, trajectories=[1, 4])
    chunked = tailwncs.simulate(BASE, method, runs=5, horizon=K, seed=3, trajectories=[1, 4], progress=True)
    _assert_identical(whole, chunked)


@pytest.mark.parametrize("i", range(5))
def test_run_depends_on_its_index_only(i: int) -> None:
    method = Method("max_age", "gpr", "lqr")
    full = tailwncs.simulate(BASE, method, runs=5, horizon=K, seed=5)
    alone = tailwncs.simulate(BASE, method, runs=5, horizon=K, seed=5, trajectories=[i])
    assert list(alone.trajectories) == [i]
    for key in (*COSTS, *COUNTERS):
        np.testing.assert_array_equal(getattr(full, key), getattr(alone, key), err_msg=key)
    everything = tailwncs.simulate(BASE, method, runs=5, horizon=K, seed=5, trajectories=True)
    for key, v in alone.trajectories[i].items():
        np.testing.assert_array_equal(v, everything.trajectories[i][key], err_msg=key)


def test_reference_stream_is_make_injected() -> None:
    """Without injected draws the reference draws run r from default_rng([seed, r]), as make_injected does."""
    method = Method("control_aware", "gpr", "lqr")
    own = reference.simulate(BASE, method, runs=2, horizon=30, seed=9, trajectories=True)
    inj = reference.simulate(
        BASE, method, runs=2, horizon=30, seed=9, trajectories=True, injected=make_injected(BASE, 2, 30, 9)
    )
    _assert_identical(own, inj)
    other = reference.simulate(BASE, method, runs=2, horizon=30, seed=10)
    assert not np.array_equal(own.stability_cost, other.stability_cost)


def test_injected_shapes_are_checked() -> None:
    inj = make_injected(BASE, 2, 10, 0)
    assert inj["plant"].shape == (2, 10, 3, 2)
    assert inj["channel"].shape == (2, 10, 3, 8)
    assert inj["receiver"].shape == (2, 10, 3, 4)
    assert inj["uniform"].shape == (2, 10)
    real = make_injected(BASE.replace(channel="real"), 2, 10, 0)
    assert real["channel"].shape == (2, 10, 3, 4) and real["receiver"].shape == (2, 10, 3, 2)
    bad = dict(inj, plant=inj["plant"][:1])
    with pytest.raises(tailwncs.InvalidInputError, match="injected.plant"):
        reference.simulate(BASE, Method("round_robin", "none", "lqr"), runs=2, horizon=10, injected=bad)
    with pytest.raises(tailwncs.InvalidInputError, match="injected.plant"):
        tailwncs.simulate(BASE, Method("round_robin", "none", "lqr"), runs=2, horizon=10, injected=bad)


def _worst_relative(a: tailwncs.Result, b: tailwncs.Result, keys: tuple[str, ...] = ("x", "u", "x_used")) -> float:
    """max |a - b| / (|b| + 1) over the recorded trajectories ``keys``."""
    worst = 0.0
    for r, tr in a.trajectories.items():
        for key in keys:
            ref = b.trajectories[r][key]
            worst = max(worst, float(np.max(np.abs(tr[key] - ref) / (np.abs(ref) + 1.0))))
    return worst


#: Perturbed runs that sample a whole ARIMA run's response to round-off, and the factor between
#: the largest response seen in them and the tolerance (see `arima_whole_run_tolerance`).
ENVELOPE_RUNS, ENVELOPE_FACTOR = 8, 4.0


def arima_whole_run_tolerance(scenario: Scenario, method: Method, seed: int = 7) -> float:
    """The relative tolerance of a whole ARIMA run, derived from the run's own conditioning.

    Every fit takes the same Levenberg-Marquardt steps on both sides on the same input, but the two
    cores round differently elsewhere (the MMSE receiver in information form against eq. 4-5, the
    Lyapunov solve, ...), and a 50-point CSS optimum moves ~1e5 times a perturbation of its data,
    with accept/reject decisions that can flip: a whole run is chaotic in its round-off. So:

    1. ``c``: the cores' per-slot disagreement in ulps, measured with the reference following the
       Rust run (the states each side would use, and the actions; 30 to 40 ulps here);
    2. the run's response to round-off of that size: the Rust run again with every injected plant
       and receiver draw perturbed by an independent relative ``U(-c, c) eps``, ``ENVELOPE_RUNS``
       times, and the largest relative deviation seen;
    3. times ``ENVELOPE_FACTOR`` = 4: the largest of 8 samples of a heavy-tailed deviation is an
       estimate, not a bound (the cores' actual difference was up to 1.8 times it on these cases).

    Both cores are CPU-independent (the reference's products and solves avoid BLAS, see
    ``reference/_linalg.py``; every Rust SIMD path gives the same bits), so the tolerance and the
    difference are the same on every machine. The floor of 1e-9 is the non-chaotic tolerance.
    """
    eps = float(np.finfo(np.float64).eps)
    inj = make_injected(scenario, RUNS, K, seed)
    kw = dict(runs=RUNS, horizon=K, seed=seed, trajectories=True)
    rust = tailwncs.simulate(scenario, method, injected=inj, **kw)
    cfg = build_config(scenario, method, RUNS, K, seed, True, 0, inj)
    followed = result_from_raw(simulate_config(cfg, follow=rust.trajectories), cfg)
    c = max(_worst_relative(rust, followed, ("u", "x_used")) / eps, 1.0)
    gen = np.random.default_rng(12345)
    envelope = 0.0
    for _ in range(ENVELOPE_RUNS):
        p = dict(inj)
        for key in ("plant", "receiver"):
            p[key] = inj[key] * (1.0 + c * eps * gen.uniform(-1.0, 1.0, size=inj[key].shape))
        envelope = max(envelope, _worst_relative(tailwncs.simulate(scenario, method, injected=p, **kw), rust))
    tol = max(ENVELOPE_FACTOR * envelope, 1e-9)
    # A run so ill-conditioned that round-off moves it by 1e-5 compares nothing: fail, don't pass.
    assert tol <= 1e-5, f"whole-run tolerance {tol:.3g}: the run is too ill-conditioned to compare"
    return tol


#: The rules that price a reception (voi, dpp) choose by the ARIMA forecasts themselves, so a
#: round-off flip of one choice changes a whole run: they are compared slot by slot only
#: (`test_arima_slot_by_slot`), as is the Whittle index (it is max-age on these loops).
WHOLE_RUN_SCHEDULERS = ("round_robin", "control_aware", "max_age", "random")


@pytest.mark.parametrize("scheduler", WHOLE_RUN_SCHEDULERS)
def test_arima_whole_runs(scheduler: str) -> None:
    method = Method(scheduler, "arima", "lqr")
    tol = arima_whole_run_tolerance(BASE, method)
    check(BASE, method, tol={"rtol": tol, "atol": tol})


@pytest.mark.simd
@pytest.mark.parametrize("name", ["V2", "V3"])
def test_arima_presets_whole_runs(name: str) -> None:
    method = METHODS[name]
    if not shipped_policy_path(str(method.policy)).exists():
        pytest.skip(f"shipped policy {method.policy!r} not present")
    tol = arima_whole_run_tolerance(BASE, method)
    check(BASE, method, tol={"rtol": tol, "atol": tol})
