"""Schedulers that price a reception (issue 19): ``voi``, ``whittle`` and ``dpp``, the Rust core
against the numpy reference, and their closed forms.

The value of information (``scheduler/voi.rs``) is a sum over H look-ahead slots of differences of
products of at most 2H + 2 small matrices; both cores form each product in the same order without
fused multiply-adds (``reference/_linalg.py``), so their values agree to a few ulp of the largest
term summed, which is what the kernel test allows.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tailwncs
from _equivalence import assert_same
from tailwncs import Scenario, kernels
from tailwncs.errors import InvalidInputError
from tailwncs.reference import scheduler as rsched
from tailwncs.reference.sim import make_injected
from tailwncs.sim import Method

EPS = np.finfo(float).eps
TAME = {"A": [[1.02, 0.1], [0.0, 0.95]], "B": [[0.0], [0.5]], "x0": [-1.5, 0.5]}
SMOOTH_GPR = {"gpr_h": 1.0, "gpr_l": 1.0, "gpr_s": 50.0, "gpr_noise": 0.01}
BASE = Scenario.paper(3, system=TAME, power="inversion", gamma0_db=33.0, **SMOOTH_GPR)
#: Three loop classes of different instability and noise (a heterogeneous fleet).
FLEET = [
    {"A": [[1.02, 0.1], [0.0, 0.95]], "B": [[0.0], [0.5]], "x0": [-1.5, 0.5]},
    {"A": [[1.10, 0.1], [0.0, 0.97]], "B": [[0.0], [0.5]], "x0": [1.0, 0.0], "noise_var": 0.02},
    {"A": [[0.90, 0.1], [0.0, 0.80]], "B": [[0.0], [1.0]], "x0": [0.5, 0.0], "noise_var": 0.001},
]
HETERO = Scenario.paper(systems=FLEET * 2, power="inversion", gamma0_db=33.0, **SMOOTH_GPR)


def _psd(rng: np.random.Generator, d: int, scale: float) -> np.ndarray:
    g = rng.standard_normal((d, d))
    return scale * (g @ g.T) / d + 1e-3 * np.eye(d)


def _loop(seed: int, d: int, n: int, tail: bool) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "A": np.eye(d) + 0.2 * rng.standard_normal((d, d)),
        "B": rng.standard_normal((d, n)),
        "Phi": 0.3 * rng.standard_normal((n, d)),
        "Q": np.diag(rng.uniform(0.1, 2.0, d)) if tail else _psd(rng, d, 1.0),
        "Y": _psd(rng, n, 0.1),
        "W": _psd(rng, d, 0.05),
        "eta": rng.uniform(0.05, 1.0, d) if tail else np.zeros(d),
        "x_hat": rng.standard_normal(d),
        "Psi": _psd(rng, d, 1.0),
        "V": _psd(rng, d, 0.2),
    }


def _both(p: dict[str, np.ndarray], h: int) -> tuple[float, float]:
    args = [p[k] for k in ("A", "B", "Phi", "Q", "Y", "W", "eta", "x_hat", "Psi", "V")]
    return kernels.voi_value(*args, horizon=h), rsched.voi_value(*args, h)


def _scale(p: dict[str, np.ndarray], h: int) -> float:
    """The magnitude of the terms the value sums: H times the largest ||A^h||^2 (||Psi|| + ||V|| +
    ||W|| H) ||Q|| plus the action terms, bounded through the spectral norms of |entries|."""
    nrm = lambda m: float(np.linalg.norm(np.abs(m), 2))  # noqa: E731
    a = max(nrm(p["A"]), nrm(p["A"] - p["B"] @ p["Phi"]), 1.0) ** (2 * h)
    cov = nrm(p["Psi"]) + nrm(p["V"]) + h * nrm(p["W"]) + float(np.sum(p["x_hat"] ** 2))
    return h * a * cov * (nrm(p["Q"]) + nrm(p["Phi"]) ** 2 * nrm(p["Y"]))


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    d=st.integers(1, 4),
    n=st.integers(1, 2),
    h=st.integers(1, 8),
    tail=st.booleans(),
)
def test_voi_kernel_matches_the_reference(seed: int, d: int, n: int, h: int, tail: bool) -> None:
    p = _loop(seed, d, n, tail)
    core, ref = _both(p, h)
    # Each side rounds every product once per operation: 16 (2H + 2) D eps of the scale bounds
    # the difference of two such evaluations.
    assert abs(core - ref) <= 16 * (2 * h + 2) * d * EPS * _scale(p, h)


def test_voi_quadratic_closed_form() -> None:
    """Scalar loop, quadratic cost: VoI = sum_h (a^2h - acl^2h) q (Psi - V) - sum_{h<H} acl^2h phi^2 y (Psi - V)."""
    a, b, phi, q, y, w, psi, v, x = 1.2, 1.0, 0.9, 2.0, 0.3, 0.1, 1.5, 0.25, 0.7
    acl = a - b * phi
    for h in (1, 3, 7):
        want = sum((a ** (2 * j) - acl ** (2 * j)) * q * (psi - v) for j in range(1, h + 1))
        want -= sum(acl ** (2 * j) * phi * y * phi * (psi - v) for j in range(h))
        args = [[[a]], [[b]], [[phi]], [[q]], [[y]], [[w]], [0.0], [x], [[psi]], [[v]]]
        assert kernels.voi_value(*args, horizon=h) == pytest.approx(want, rel=1e-13)
        assert rsched.voi_value(*args, h) == pytest.approx(want, rel=1e-13)


@pytest.mark.parametrize("tail", [False, True])
def test_voi_is_zero_when_a_reception_teaches_nothing(tail: bool) -> None:
    """V = Psi: both branches have the same law, so the value is 0 (exactly: the same operations)."""
    p = _loop(5, 2, 1, tail)
    p["V"] = p["Psi"].copy()
    core, ref = _both(p, 6)
    assert core == 0.0 and ref == 0.0


def test_voi_grows_with_the_information_a_reception_brings() -> None:
    p = _loop(8, 2, 1, True)
    values = []
    for s in (0.5, 1.0, 2.0, 4.0):
        p["Psi"] = s * np.eye(2)
        p["V"] = 0.1 * np.eye(2)
        values.append(_both(p, 5)[0])
    assert all(b > a for a, b in zip(values, values[1:], strict=False))


def test_tail_second_moment_against_quadrature() -> None:
    for mu, s2, eta in [(0.0, 1.0, 0.5), (1.3, 0.2, 0.4), (-2.0, 3.0, 1.5), (0.1, 1e-4, 0.05), (0.0, 2.0, 0.0)]:
        want = 0.0
        for lo, hi in ((eta, 40.0), (-40.0, -eta)):  # smooth on each side of the threshold
            x = np.linspace(lo, hi, 400_001)
            dens = np.exp(-0.5 * (x - mu) ** 2 / s2) / math.sqrt(2 * math.pi * s2)
            want += float(np.trapezoid(x**2 * dens, x))
        # erfc's fit has a fractional error below 1.2e-7; the trapezoid rule's is below 1e-9 here.
        assert rsched.tail_second_moment(mu, s2, eta) == pytest.approx(want, rel=3e-7, abs=1e-9)
    assert rsched.tail_second_moment(0.5, 0.0, 0.4) == 0.25
    assert rsched.tail_second_moment(0.3, 0.0, 0.4) == 0.0


def test_erfc_fit_is_within_its_stated_error() -> None:
    for x in np.linspace(-6, 6, 241):
        assert rsched.erfc(float(x)) == pytest.approx(math.erfc(float(x)), rel=1.2e-7)


def test_voi_kernel_rejects_bad_input() -> None:
    p = _loop(1, 2, 1, False)
    args = [p[k] for k in ("A", "B", "Phi", "Q", "Y", "W", "eta", "x_hat", "Psi", "V")]
    with pytest.raises(InvalidInputError, match="voi_horizon"):
        kernels.voi_value(*args, horizon=0)
    bad = list(args)
    bad[8] = np.eye(3)
    with pytest.raises(InvalidInputError, match="Psi"):
        kernels.voi_value(*bad, horizon=3)
    bad = list(args)
    bad[7] = [np.nan, 0.0]
    with pytest.raises(InvalidInputError, match="x_hat"):
        kernels.voi_value(*bad, horizon=3)


def test_whittle_index_closed_form() -> None:
    """Scalar loop: f(h) = q w sum_{j<h} a^2j and W(h) = h f(h+1) - sum_{j<=h} f(j)."""
    a, w, q = 1.1, 0.3, 2.0
    f = lambda h: q * w * sum(a ** (2 * j) for j in range(h))  # noqa: E731
    idx = rsched.WhittleIndex([np.array([[a]])], [np.array([[w]])], [np.array([[q]])])
    for h in range(1, 12):
        assert idx.index[0] == pytest.approx(h * f(h + 1) - sum(f(j) for j in range(1, h + 1)), rel=1e-12)
        idx.update([h + 1.0])
    idx.update([1.0])
    assert idx.index[0] == pytest.approx(f(2) - f(1), rel=1e-12)


# -- whole simulations, core against reference --------------------------------------------------


def run_both(scenario: Scenario, method: Method, runs: int = 2, horizon: int = 60, seed: int = 7):  # noqa: ANN201
    inj = make_injected(scenario, runs, horizon, seed)
    kw = {"runs": runs, "horizon": horizon, "seed": seed, "trajectories": True, "injected": inj}
    return tailwncs.simulate(scenario, method, **kw), tailwncs.reference.simulate(scenario, method, **kw)


@pytest.mark.parametrize("predictor", ["none", "kalman", "gpr_residual"])
@pytest.mark.parametrize("scheduler", ["voi", "whittle", "dpp"])
@pytest.mark.parametrize("fleet", ["identical", "heterogeneous"])
def test_pricing_schedulers_match_the_reference(fleet: str, scheduler: str, predictor: str) -> None:
    scenario = BASE if fleet == "identical" else HETERO
    rust, ref = run_both(scenario, Method(scheduler, predictor, "tail"))
    assert_same(rust, ref)
    assert np.all(rust.transmissions > 0)


@pytest.mark.parametrize("scheduler", ["voi", "dpp"])
def test_pricing_on_the_quadratic_cost_and_longer_lookahead(scheduler: str) -> None:
    scenario = HETERO.replace(voi_horizon=12, dpp_aoi_budget=2.0, v=10.0)
    scenario = scenario.replace(systems=[{**s, "eta": [0.0, 0.0]} for s in FLEET * 2])
    rust, ref = run_both(scenario, Method(scheduler, "kalman", "lqr"))
    assert_same(rust, ref)


def _schedule(scenario: Scenario, method: Method, horizon: int = 300) -> np.ndarray:
    r = tailwncs.simulate(scenario, method, runs=1, horizon=horizon, seed=3, trajectories=True)
    return r.trajectories[0]["scheduled"]


def test_whittle_is_max_age_on_identical_loops_and_not_on_a_fleet() -> None:
    same = Scenario.paper(6, plant="linear")
    assert np.array_equal(
        _schedule(same, Method("whittle", "kalman", "tail")), _schedule(same, Method("max_age", "kalman", "tail"))
    )
    r = tailwncs.simulate(same, Method("whittle", "kalman", "tail"), runs=2, horizon=300, seed=3)
    assert np.all(r.ca_differs == 0)
    het = tailwncs.simulate(HETERO, Method("whittle", "kalman", "tail"), runs=2, horizon=300, seed=3)
    assert np.all(het.ca_differs > 0)
    # The most unstable, noisiest class (index 1 mod 3) is served more often than the stable one.
    sched = _schedule(HETERO, Method("whittle", "kalman", "tail"))
    counts = np.bincount(sched[sched >= 0] % 3, minlength=3)
    assert counts[1] > counts[2]


def test_voi_departs_from_max_age() -> None:
    r = tailwncs.simulate(
        Scenario.paper(6, plant="linear"), Method("voi", "kalman", "tail"), runs=2, horizon=300, seed=3
    )
    assert np.all(r.ca_differs > 0)


def test_dpp_trades_control_cost_for_power_along_v() -> None:
    """Small V: the budgets rule, and the mean power meets the power budget; large V: the value of
    information rules, more slots are used (the power budget is exceeded) and the AoI falls."""
    scenario = Scenario.paper(6, dpp_power_budget=0.3, dpp_aoi_budget=50.0, plant="linear")
    res = {
        v: tailwncs.simulate(scenario.replace(v=v), Method("dpp", "kalman", "tail"), runs=4, horizon=600, seed=5)
        for v in (1e-3, 1e3)
    }
    small, large = res[1e-3], res[1e3]
    assert small.transmissions.mean() < large.transmissions.mean()
    assert small.aoi.mean() > large.aoi.mean()
    # The power queue keeps the time-average power within the budget up to its O(1/K) backlog.
    assert small.power.sum(axis=1).mean() <= 0.3 + 0.02
    assert large.power.sum(axis=1).mean() > 0.3 + 0.02


def test_bad_scheduler_parameters_name_themselves() -> None:
    with pytest.raises(InvalidInputError, match="voi_horizon"):
        Scenario.paper(3, voi_horizon=0, plant="linear")
    with pytest.raises(InvalidInputError, match="dpp_aoi_budget"):
        Scenario.paper(3, dpp_aoi_budget=-1.0, plant="linear")
    with pytest.raises(InvalidInputError, match="dpp_power_budget"):
        Scenario.paper(3, dpp_power_budget=0.0, plant="linear")


# -- the multi-channel uplink -------------------------------------------------------------------

#: sha256 digests (first 32 hex digits) of results and trajectories recorded with the
#: single-channel slot loop before the uplink had sub-channels (commit a1cda41), for
#: Scenario.paper(4, power="inversion", gamma0_db=33, plant="linear"), tail_mc, 2 runs x 200 slots, seed 19.
SINGLE_CHANNEL_DIGESTS = {
    "round_robin+none": "40c18b6511f929534001752f4b3f25ab",
    "round_robin+kalman": "19211d89f4753c16c4c7882165e7b411",
    "round_robin+gpr": "5fae5a55c3e3269ff6cbafcf109b2892",
    "round_robin+gpr_residual": "019bab3980f504e445c282b596eeb92e",
    "control_aware+none": "6545875439c8f22274917f1700e7a699",
    "control_aware+kalman": "f8dc237f66c5b7f82a1cd8203d89a230",
    "control_aware+gpr": "2ad9708a0bfacbfc2240a90c7af450b3",
    "control_aware+gpr_residual": "e76d4e45732f97b643c11fcdcaf63ba2",
    "max_age+none": "70184f3872bfe9fe46da08087214de1a",
    "max_age+kalman": "3b9341e989a32d201de63531d973cad0",
    "max_age+gpr": "6c13932b528d1430417bc85481f46119",
    "max_age+gpr_residual": "2af52d28ac1e193a6f784909135e9732",
    "random+none": "144646414c69741b21d79dc5df4ef658",
    "random+kalman": "fdd878d7b8aa8f3c6da84b19c585ea06",
    "random+gpr": "65103b4cacb508bd86cce44d7f40bea5",
    "random+gpr_residual": "156ab9868fcb22a1d804589d7a0ff81e",
}


def _digest(r: tailwncs.Result) -> str:
    import hashlib

    h = hashlib.sha256()
    for k in ("stability_cost", "control_cost", "aoi", "power", "transmissions", "successes"):
        h.update(np.ascontiguousarray(getattr(r, k)).tobytes())
    for i in sorted(r.trajectories):
        for k in sorted(r.trajectories[i]):
            h.update(np.ascontiguousarray(r.trajectories[i][k]).tobytes())
    return h.hexdigest()[:32]


@pytest.mark.parametrize("case", sorted(SINGLE_CHANNEL_DIGESTS))
def test_one_channel_is_the_single_channel_loop_bit_for_bit(case: str) -> None:
    sched, pred = case.split("+")
    sc = Scenario.paper(4, power="inversion", gamma0_db=33.0, plant="linear")
    r = tailwncs.simulate(sc, Method(sched, pred, "tail_mc"), runs=2, horizon=200, seed=19, trajectories=True)
    assert _digest(r) == SINGLE_CHANNEL_DIGESTS[case]


TWO = BASE.replace(channels=2)
SCHEDULERS_ALL = ("round_robin", "control_aware", "max_age", "random", "voi", "whittle", "dpp")


@pytest.mark.parametrize("predictor", ["none", "kalman", "gpr"])
@pytest.mark.parametrize("scheduler", SCHEDULERS_ALL)
def test_two_channels_match_the_reference(scheduler: str, predictor: str) -> None:
    rust, ref = run_both(TWO, Method(scheduler, predictor, "lqr"))
    assert_same(rust, ref)
    sched = rust.trajectories[0]["scheduled"]
    assert sched.shape == (60, 2)
    both = sched[(sched >= 0).all(axis=1)]
    assert np.all(both[:, 0] != both[:, 1])  # distinct systems on the two channels


@pytest.mark.parametrize("scheduler", ["round_robin", "max_age", "voi", "dpp", "random"])
def test_channels_on_a_heterogeneous_fleet_match_the_reference(scheduler: str) -> None:
    scenario = HETERO.replace(channels=3)
    rust, ref = run_both(scenario, Method(scheduler, "kalman", "tail"))
    assert_same(rust, ref)


def test_more_channels_serve_more_systems() -> None:
    sc = Scenario.paper(6, plant="linear")
    one = tailwncs.simulate(sc, Method("round_robin", "kalman", "tail"), runs=2, horizon=300, seed=3, trajectories=True)
    two = tailwncs.simulate(
        sc.replace(channels=2), Method("round_robin", "kalman", "tail"), runs=2, horizon=300, seed=3, trajectories=True
    )
    assert np.all(two.transmissions == 2 * one.transmissions)
    # Round robin on 2 channels: systems 2k and 2k + 1 (mod M) in slot k; the mean AoI of a
    # loss-free round robin over M/2 slots is (M/2 + 1)/2.
    np.testing.assert_array_equal(two.trajectories[0]["scheduled"][:3], [[0, 1], [2, 3], [4, 5]])
    assert two.aoi.mean() == pytest.approx((3 + 1) / 2, abs=0.02)
    # As many channels as systems: every system is received every slot.
    full = tailwncs.simulate(sc.replace(channels=6), Method("max_age", "kalman", "tail"), runs=1, horizon=100, seed=3)
    assert full.aoi.mean() == pytest.approx(1.0, abs=0.011)


def test_channels_are_validated() -> None:
    with pytest.raises(InvalidInputError, match="channels"):
        Scenario.paper(3, channels=0, plant="linear")
    with pytest.raises(InvalidInputError, match="channels"):
        Scenario.paper(3, channels=65, plant="linear")
