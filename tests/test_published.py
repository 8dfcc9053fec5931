"""The published scripts' bugs as options (docs/model.md decision 26): each in the Rust core
against the numpy reference, the data layouts against the scripts' own indexing, the receiver
against complex arithmetic, and ``Scenario.authors(M, as_published=...)``.

Tolerances: the receiver and the last system's bound involve no iterative fit, so whole runs agree
to round-off (1e-9, as in ``test_sim_equivalence.py``). The ARIMA runs are compared slot by slot
(the reference follows the Rust trajectory), because a whole ARIMA run is chaotic in its round-off
(``arima_whole_run_tolerance`` there); each slot's fits then see the same data and agree to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tailwncs
import tailwncs.reference as reference
from _equivalence import CA_COUNTERS as COUNTERS
from _equivalence import TOL, assert_same
from tailwncs import InvalidInputError, Scenario
from tailwncs.experiments.settings import BUG_FACTORS, FACTORS, scenario_for
from tailwncs.reference.channel import receive_as_published
from tailwncs.reference.sim import ARIMA_PUBLISHED_SWITCH, _Sim, _System, make_injected, simulate_config
from tailwncs.scenario import PUBLISHED_FIELDS, PUBLISHED_SCRIPT
from tailwncs.sim import Method, build_config, result_from_raw


def run_both(scenario: Scenario, method: object, horizon: int, seed: int = 7, runs: int = 2) -> tailwncs.Result:
    inj = make_injected(scenario, runs, horizon, seed)
    kw = {"runs": runs, "horizon": horizon, "seed": seed, "trajectories": True, "injected": inj}
    rust = tailwncs.simulate(scenario, method, **kw)
    assert_same(rust, reference.simulate(scenario, method, **kw), TOL, counters=COUNTERS)
    return rust


def followed(scenario: Scenario, method: object, horizon: int, seed: int = 7, runs: int = 1) -> tailwncs.Result:
    """Slot by slot: the reference starts every slot from the Rust states (``simulate_config``)."""
    inj = make_injected(scenario, runs, horizon, seed)
    rust = tailwncs.simulate(scenario, method, runs=runs, horizon=horizon, seed=seed, trajectories=True, injected=inj)
    cfg = build_config(scenario, method, runs, horizon, seed, True, 0, inj)
    assert_same(rust, result_from_raw(simulate_config(cfg, follow=rust.trajectories), cfg), TOL, counters=COUNTERS)
    return rust


# ----------------------------------------------------------------------------------------------
# The scenario and the factors.
# ----------------------------------------------------------------------------------------------


def test_as_published_scenarios() -> None:
    clean = Scenario.authors(6)
    assert (clean.arima_data, clean.receiver, clean.last_system_bound) == ("series", "mmse", False)
    shared = Scenario.authors(6, as_published=True)
    for k, v in PUBLISHED_FIELDS.items():
        assert getattr(shared, k) == v
    assert shared.warmup_slots == 5 and shared.systems[0].b == 3.0
    for v in ("V1", "V2", "V3"):
        sc = Scenario.authors(6, as_published=v)
        assert sc.warmup_slots == 0 and sc.systems[0].b == 3.0 and sc.receiver == "as_published"
    for v in ("V4", "Full"):
        sc = Scenario.authors(6, as_published=v)
        assert sc.warmup_slots == 5 and all(s.b == 4.0 for s in sc.systems) and sc.last_system_bound
    # Overrides apply last.
    assert Scenario.authors(6, as_published="V1", warmup_slots=2).warmup_slots == 2
    assert set(PUBLISHED_SCRIPT) == {"V1", "V2", "V3", "V4", "Full"}
    for bad in ("V5", 1, None, ["V1"]):
        with pytest.raises(InvalidInputError, match="as_published"):
            Scenario.authors(6, as_published=bad)
    with pytest.raises(InvalidInputError, match="last_system_bound"):
        Scenario.authors(6, last_system_bound=1)
    with pytest.raises(InvalidInputError, match="receiver"):
        Scenario.authors(6, receiver="transpose")


def test_bug_factors_switch_one_option_each() -> None:
    base = scenario_for("authors", 3)
    for name in BUG_FACTORS:
        assert name in FACTORS
        sc = scenario_for("authors", 3, (name,))
        diff = {k for k in Scenario.model_fields if k != "systems" and getattr(sc, k) != getattr(base, k)}
        sys_diff = {
            k for k in type(base.systems[0]).model_fields if getattr(sc.systems[0], k) != getattr(base.systems[0], k)
        }
        assert len(diff) + len(sys_diff) == 1, (name, diff, sys_diff)
    every = scenario_for("authors", 3, BUG_FACTORS)
    full = Scenario.authors(3, as_published="Full")
    assert every.model_dump() == full.model_dump()


# ----------------------------------------------------------------------------------------------
# The ARIMA data as published.
# ----------------------------------------------------------------------------------------------


def _script_dataset(row: np.ndarray, k: int, window: int = 50) -> list[np.ndarray]:
    """What RRARIMATail.py fits at slot t = k for each dimension, written with its own indexing:
    ``systems_schedule`` is (D, K+1) for one system and run, filled up to slot k-1."""
    d = row.shape[0]
    if k < 55:
        return [np.real(row[j, :]) for j in range(d)]
    j = d - 1  # left over from the previous `for j in range(NumState)` loop
    dataset = [np.real(row[j, k - count]) for count in range(window)]
    return [np.array(dataset) for _ in range(d)]


@pytest.mark.parametrize("k", [1, 2, 30, 54, 55, 56, 80, 99])
def test_arima_published_data_is_the_scripts(k: int) -> None:
    horizon = 100
    sc = Scenario.authors(2, as_published="V2")
    sim = _Sim(build_config(sc, "V2", 1, horizon, 0))
    gen = np.random.default_rng(k)
    used = gen.normal(size=(k, 2))
    s = _System(x=np.zeros(2), last_rx=np.zeros(2))
    s.series = [__import__("collections").deque(maxlen=max(ARIMA_PUBLISHED_SWITCH, 50)) for _ in range(2)]
    for u in used:
        for i in range(2):
            s.series[i].append(float(u[i]))
    row = np.zeros((2, horizon + 1))
    row[:, :k] = used.T
    want = _script_dataset(row, k)
    for i in range(2):
        np.testing.assert_array_equal(sim.arima_data(s, i, k), want[i])


@pytest.mark.parametrize("variant", ["V2", "V3"])
def test_arima_published_slot_by_slot(variant: str) -> None:
    """The core's published ARIMA against the reference's across the switch at slot 55, with the
    scripts' (no) warm-up and with 5 warm-up slots."""
    for sc in (Scenario.authors(2, as_published=variant), Scenario.authors(2, arima_data="as_published")):
        rust = followed(sc, variant, horizon=62)
        tr = rust.trajectories[0]
        # Past the switch both dimensions fit one window: the two predictions of an unscheduled
        # system differ only by their warm starts.
        late = tr["x_used"][ARIMA_PUBLISHED_SWITCH + 1 :]
        assert np.all(np.isfinite(late))


def test_arima_published_differs_from_series() -> None:
    sc = Scenario.authors(2, warmup_slots=0)
    kw = {"runs": 1, "horizon": 60, "seed": 3, "trajectories": True}
    a = tailwncs.simulate(sc, "V2", **kw).trajectories[0]["x_used"]
    b = tailwncs.simulate(sc.replace(arima_data="as_published"), "V2", **kw).trajectories[0]["x_used"]
    assert np.max(np.abs(a - b)) > 1e-3
    # Before any fit both hold x0; the published fits start at slot 1.
    np.testing.assert_array_equal(a[0], b[0])


# ----------------------------------------------------------------------------------------------
# The receiver as published.
# ----------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    d=st.integers(1, 4),
    complex_channel=st.booleans(),
    p=st.floats(1e-3, 1e3),
    n0=st.floats(1e-3, 10.0),
)
def test_receiver_as_published_is_the_scripts_formula(
    seed: int, d: int, complex_channel: bool, p: float, n0: float
) -> None:
    """The real 2D x 2D form equals the scripts' complex expression Cxy Cyy^-1 y."""
    gen = np.random.default_rng(seed)
    h = gen.normal(size=(d, d)) + (1j * gen.normal(size=(d, d)) if complex_channel else 0.0)
    a = gen.normal(size=(d, d))
    s = a @ a.T + d * np.eye(d)
    x = gen.normal(size=d)
    z = gen.normal(size=d)
    f = np.vstack([h.real, h.imag]) if complex_channel else h.real
    cxy = np.sqrt(p) * s @ h.T
    cyy = p * h @ s @ h.T + n0 * np.eye(d)
    y = np.sqrt(p) * h @ x + (n0 / 2) * z
    want = np.real(cxy @ np.linalg.solve(cyy, y))
    got = receive_as_published(f, s, p, n0, x, z)
    # The two evaluations round differently: error ~ cond(Cyy) eps relative to the terms.
    scale = np.abs(np.sqrt(p) * s).sum() * np.abs(np.linalg.solve(cyy, y)).max() * np.abs(h).max()
    cond = np.linalg.cond(cyy)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e3 * cond * np.finfo(float).eps * max(scale, 1.0))


def test_receiver_as_published_edge_cases() -> None:
    # A noiseless reception through the identity channel returns S (S + n0 I)^-1 x for S = I.
    x = np.array([0.3, -2.0])
    got = receive_as_published(np.vstack([np.eye(2), np.zeros((2, 2))]), np.eye(2), 1.0, 0.5, x, np.zeros(2))
    np.testing.assert_allclose(got, x / 1.5, rtol=1e-15)
    # A purely imaginary channel: H^T where H^H belongs flips the sign of the estimate.
    got = receive_as_published(np.vstack([np.zeros((2, 2)), np.eye(2)]), np.eye(2), 1.0, 0.5, x, np.zeros(2))
    np.testing.assert_allclose(got, -x / (0.5 - 1.0), rtol=1e-15)
    with pytest.raises(np.linalg.LinAlgError):
        receive_as_published(np.zeros((4, 2)), np.eye(2), 1.0, 0.0, x, np.zeros(2))


@pytest.mark.parametrize("channel", ["complex", "real"])
def test_receiver_as_published_whole_runs(channel: str) -> None:
    sc = Scenario.authors(3, receiver="as_published", channel=channel)
    rust = run_both(sc, "V1", horizon=50)
    clean = tailwncs.simulate(sc.replace(receiver="mmse"), "V1", runs=2, horizon=50, seed=7, trajectories=True)
    assert np.max(np.abs(rust.trajectories[0]["x_used"] - clean.trajectories[0]["x_used"])) > 1e-4


# ----------------------------------------------------------------------------------------------
# The last system's bound and gain.
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "method",
    [
        Method("control_aware", "kalman", "authors_tail"),
        Method("control_aware", "none", "authors_tail"),
        Method("voi", "kalman", "authors_tail"),
    ],
)
def test_last_system_bound_whole_runs(method: Method) -> None:
    sc = Scenario.authors(3, last_system_bound=True, n0=1.0, power="fixed")
    rust = run_both(sc, method, horizon=60)
    assert np.all(rust.transmissions > 0)


def test_last_system_bound_prices_with_the_last_gain() -> None:
    """The value of information each system is priced at uses the last system's gain: on a fleet
    whose loops differ (fleet3 cycled to M = 15) it changes voi's schedule (from slot 26 in this
    run), and the core's run equals the reference's. (Under the control-aware rule the bound only
    breaks ties, docs/model.md decision 24: its runs are compared above.)"""
    from tailwncs.experiments.settings import fleet_scenario

    own = fleet_scenario("fleet3", 15)
    method = Method("voi", "kalman", "tail_mc")
    rust = run_both(own.replace(last_system_bound=True), method, horizon=40, runs=1)
    inj = make_injected(own, 1, 40, 7)
    base = tailwncs.simulate(own, method, runs=1, horizon=40, seed=7, trajectories=True, injected=inj)
    assert np.any(rust.trajectories[0]["scheduled"] != base.trajectories[0]["scheduled"])


# ----------------------------------------------------------------------------------------------
# All together, against the reference.
# ----------------------------------------------------------------------------------------------


def test_as_published_full_with_fixed_gpr() -> None:
    """Full as published (receiver, last system's bound, sin(4 x), 5 warm-up slots) with fixed GPR
    hyperparameters, so no refit: whole runs to round-off."""
    sc = Scenario.authors(3, as_published="Full", gpr_hyper="fixed")
    run_both(sc, "Full", horizon=40)


def test_as_published_v1_whole_runs() -> None:
    sc = Scenario.authors(3, as_published="V1")
    rust = run_both(sc, "V1", horizon=40)
    # RR.py: no warm-up, so system 0 transmits in slot 0.
    assert rust.trajectories[0]["scheduled"][0] == 0
