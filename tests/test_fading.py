"""Sensors at different distances and fading that lasts (issue 29, items 1-2): per-system path
loss and a first-order Gauss-Markov channel, the core against the numpy reference fed the same
draws, the defaults' bits, the hostile inputs and Jakes' correlation."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tailwncs
from _equivalence import CA_COUNTERS, TOL, assert_same
from tailwncs import Scenario, reference
from tailwncs.errors import InvalidInputError
from tailwncs.reference.sim import make_injected
from tailwncs.scenario import jakes_rho
from tailwncs.sim import Method, build_config, core_input

TAME = {"plant": "linear", "A": [[1.02, 0.1], [0.0, 0.95]], "B": [[0.0], [0.5]], "x0": [-1.5, 0.5]}
#: Three sensors 0, 9 and 12 dB farther than the paper's, on a fixed 28.2 dBm uplink with an SNR
#: threshold of 24 dB and two sub-channels: under max-age the farthest waits 7 slots on average
#: between receptions (1.8 for the middle one), real outages.
LOSSY = Scenario.paper(
    systems=[{**TAME, "path_loss_db": pl} for pl in (0.0, 9.0, 12.0)],
    gamma0_db=24.0,
    fading_rho=0.9,
    channels=2,
)


def _both(scenario: Scenario, method: Method, runs: int = 2, horizon: int = 60, seed: int = 3):
    inj = make_injected(scenario, runs, horizon, seed)
    kw = {"runs": runs, "horizon": horizon, "seed": seed, "trajectories": True, "injected": inj}
    return tailwncs.simulate(scenario, method, **kw), reference.simulate(scenario, method, **kw)


@pytest.mark.parametrize(
    "method",
    [Method("max_age", "kalman", "lqr"), Method("voi", "kalman", "lqr"), Method("random", "none", "lqr")],
    ids=str,
)
def test_lossy_correlated_uplink_core_equals_reference(method: Method) -> None:
    rust, ref = _both(LOSSY, method)
    assert_same(rust, ref, TOL, counters=CA_COUNTERS)
    # The far sensor is out of reach in many slots (its AoI grows), and a channel-blind rule
    # that sends it anyway loses the packet: the losses are what the scheduler must handle.
    assert rust.aoi[:, 2].mean() > rust.aoi[:, 0].mean()
    if method.scheduler == "random":
        assert 0 < rust.successes.sum() < rust.transmissions.sum()


def test_fading_correlation_and_mean_gain() -> None:
    """The fading (the reference's, which the core equals above) keeps rho from slot to slot and
    has the mean power gain 10^(-PL/10): over 20000 slots of 2 systems x 8 normals, the lag-1
    correlation and E h^2 within 4 standard errors: h^2 of a Gaussian AR(1) has lag-k
    correlation rho^(2k), so its sample mean's variance is inflated by (1 + rho^2) / (1 - rho^2)
    = 9.5 at rho = 0.9; the lag-1 sample correlation has variance (1 - rho^2) / n (Bartlett)."""
    from tailwncs.reference.sim import _Sim

    sim = _Sim(build_config(LOSSY, Method("max_age", "kalman", "lqr"), runs=1, horizon=5, seed=0))
    rng = np.random.default_rng(0)
    n = 20_000
    h = np.array([[sim.fading(m, rng.standard_normal(16)) for m in (0, 2)] for _ in range(n)])
    gain = 10 ** (-12.0 / 10)
    se = math.sqrt(2 * (1.81 / 0.19) / (n * 16))  # of the mean of h^2 / g (chi-square_1: variance 2)
    assert abs((h[:, 0] ** 2).mean() - 1.0) < 4 * se
    assert abs((h[:, 1] ** 2).mean() / gain - 1.0) < 4 * se
    for m in (0, 1):
        lag1 = np.mean([np.corrcoef(h[:-1, m, i], h[1:, m, i])[0, 1] for i in range(16)])
        assert lag1 == pytest.approx(0.9, abs=4 * math.sqrt((1 - 0.81) / (n * 16)))


def test_defaults_are_the_iid_channel_bit_for_bit() -> None:
    """rho = 0 and 0 dB are today's draws: the same run with the fields spelt out is identical."""
    base = Scenario.paper(3, plant="linear", aware_policy="tail_age")
    spelt = base.replace(fading_rho=0.0, systems=[{**s.model_dump(), "path_loss_db": 0.0} for s in base.systems])
    a = tailwncs.simulate(base, "V1+K", runs=2, horizon=80, seed=5)
    b = tailwncs.simulate(spelt, "V1+K", runs=2, horizon=80, seed=5)
    np.testing.assert_array_equal(a.stability_cost, b.stability_cost)
    np.testing.assert_array_equal(a.successes, b.successes)


def test_a_path_loss_that_loses_every_packet_is_a_defined_run() -> None:
    sc = Scenario.paper(systems=[{**TAME, "path_loss_db": 200.0}] * 2)
    res = tailwncs.simulate(sc, Method("max_age", "kalman", "lqr"), runs=1, horizon=50)
    assert res.successes.sum() == 0 and res.transmissions.sum() == 0  # never eligible, never sent
    assert np.all(res.aoi > 20)


@pytest.mark.parametrize("rho", [1.0, -0.1, 1.5, math.nan])
def test_rho_outside_its_range_is_refused(rho: float) -> None:
    with pytest.raises(InvalidInputError, match="fading_rho"):
        Scenario.paper(2, fading_rho=rho)


@pytest.mark.parametrize("pl", [math.nan, math.inf, 4000.0])
def test_a_bad_path_loss_is_refused(pl: float) -> None:
    with pytest.raises(InvalidInputError, match="path_loss_db"):
        Scenario.paper(systems=[{**TAME, "path_loss_db": pl}])


def test_the_core_names_bad_fading_fields() -> None:
    from tailwncs import _tailcore

    cfg, _ = core_input(build_config(Scenario.paper(2, plant="linear"), "V1", runs=1, horizon=5, seed=0))
    cfg["channel"]["fading_rho"] = 1.0
    with pytest.raises(InvalidInputError, match="`fading_rho`"):
        _tailcore.simulate(cfg)
    cfg["channel"]["fading_rho"] = 0.5
    cfg["systems"][1]["gain"] = -1.0
    with pytest.raises(InvalidInputError, match=r"`systems\[1\].gain`"):
        _tailcore.simulate(cfg)


def test_jakes_rho() -> None:
    # J0(1) = 0.7651976865579666 (Abramowitz and Stegun, Table 9.1).
    assert jakes_rho(1.0 / (2 * math.pi), 1.0) == pytest.approx(0.7651976865579666, abs=1e-15)
    assert jakes_rho(10.0, 1e-3) == pytest.approx(0.9990130, abs=1e-6)  # 10 Hz Doppler, 1 ms slots
    assert jakes_rho(0.0, 1e-3) < 1.0
    with pytest.raises(InvalidInputError, match="doppler_hz"):
        jakes_rho(100.0, 5e-3)  # f_d T = 0.5: past J0's first zero
    with pytest.raises(InvalidInputError, match="slot_s"):
        jakes_rho(10.0, -1.0)
