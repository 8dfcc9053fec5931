"""The components of the authors' published setting (``Scenario.authors``): Rust core against the
numpy reference, the bounded maximum-likelihood GPR refit against scikit-learn, and edge cases.

Tolerances are statements about the numerics:

- Paths without the per-slot refit (fixed GPR hyperparameters, Kalman, no predictor) evaluate the
  same formulas in both cores and, in these well-controlled closed loops, agree to 1e-9 (as in
  ``test_sim_equivalence.py``).
- The per-slot refit is an iterative optimizer: a projected BFGS with Armijo backtracking that
  stops on a relative decrease of f = -log p below ftol = 1e7 eps ~ 2.2e-9. From one start both
  cores take the same steps up to round-off, and whole runs agree to 1e-9 (``gpr_restarts = 0``).
  With restarts, several starts converge to the same optimum and each stops at its own point
  within ~ftol |f| of it; which of them wins is decided by LML values that agree to ~1e-9, i.e. by
  round-off. Near an optimum f - f* ~ (1/2) dtheta^T H dtheta, so an optimum resolved to ftol in f
  is resolved to ~sqrt(ftol) ~ 4.7e-5 in theta = (log h^2, log l): the predictions (and the
  actions, states and costs derived from them) are compared to ``REFIT_TOL`` = 5e-5, not to round-off.
- Where the likelihood does not determine the hyperparameters at all, no tolerance helps: with one
  observation the LML does not depend on l, and with l so small that every kernel entry between
  distinct observation times underflows it is flat in l, yet the prediction at a later time still
  depends on l; the winning start is then decided by round-off. The paper-setting refit below is
  therefore compared with a warm-up (the receptions window starts with >= 2 exact states) and
  l >= 0.3 (kernel entries at the smallest spacing stay O(1)).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import tailwncs
import tailwncs.kernels as kernels
import tailwncs.reference as reference
from _equivalence import CA_COUNTERS as COUNTERS
from _equivalence import TOL
from _equivalence import assert_same as _assert_same
from tailwncs import Scenario, SystemConfig
from tailwncs.policy import gaussian_policy, linear_policy, shipped_policy_path
from tailwncs.reference.gpr import neg_lml_log, posterior
from tailwncs.reference.sim import _tail_indicator, make_injected, simulate_config
from tailwncs.scenario import AUTHORS_FIELDS, AUTHORS_SYSTEM
from tailwncs.sim import Method, build_config, result_from_raw

#: See the module docstring: the refit with restarts resolves theta to ~sqrt(ftol) ~ 4.7e-5.
REFIT_TOL = {"rtol": 5e-5, "atol": 5e-5}
RUNS = 2

#: The paper's setting on the nonlinear mountain car with the authors' position-only tail.
PAPER_MC = Scenario.paper(3, system={"plant": "mountain_car", "tail": "position"})
MA_GPR = {"scheduler": "max_age", "predictor": "gpr", "policy": "authors_tail"}
CA_KALMAN = {"scheduler": "control_aware", "predictor": "kalman", "policy": "authors_tail"}
PAPER_METHODS = {"Full": "Full", "V4": "V4", "max_age+gpr": MA_GPR, "ca+kalman": CA_KALMAN}


# ----------------------------------------------------------------------------------------------
# Helpers.
# ----------------------------------------------------------------------------------------------


def run_both(
    scenario: Scenario, method: object, seed: int = 7, runs: int = RUNS, horizon: int = 40
) -> tuple[tailwncs.Result, tailwncs.Result]:
    inj = make_injected(scenario, runs, horizon, seed)
    kw = {"runs": runs, "horizon": horizon, "seed": seed, "trajectories": True, "injected": inj}
    return tailwncs.simulate(scenario, method, **kw), reference.simulate(scenario, method, **kw)


def assert_same(rust: tailwncs.Result, ref: tailwncs.Result, tol: dict[str, float] = TOL) -> None:
    _assert_same(rust, ref, tol, counters=COUNTERS)


def check(
    scenario: Scenario, method: object, seed: int = 7, horizon: int = 40, tol: dict[str, float] = TOL
) -> tuple[tailwncs.Result, tailwncs.Result]:
    rust, ref = run_both(scenario, method, seed, horizon=horizon)
    assert_same(rust, ref, tol)
    return rust, ref


def check_followed(
    scenario: Scenario, method: object, seed: int = 7, horizon: int = 30, tol: dict[str, float] = TOL
) -> tuple[tailwncs.Result, tailwncs.Result]:
    """Slot by slot: the reference follows the Rust trajectory (see ``simulate_config``)."""
    inj = make_injected(scenario, RUNS, horizon, seed)
    rust = tailwncs.simulate(scenario, method, runs=RUNS, horizon=horizon, seed=seed, trajectories=True, injected=inj)
    cfg = build_config(scenario, method, RUNS, horizon, seed, True, 0, inj)
    ref = result_from_raw(simulate_config(cfg, follow=rust.trajectories), cfg)
    assert_same(rust, ref, tol)
    return rust, ref


# ----------------------------------------------------------------------------------------------
# 1. Rust vs reference simulator.
# ----------------------------------------------------------------------------------------------


def test_authors_v1() -> None:
    """Round robin, no predictor, the authors' Gaussian policy (its normals injected), warm-up,
    directional tail, action scale, channel inversion: no refit, so round-off agreement."""
    for m in (2, 3):
        rust, _ = check(Scenario.authors(m), "V1", horizon=60)
        assert np.all(rust.transmissions == 60 - 5)


@pytest.mark.parametrize(("m", "horizon"), [(2, 30), (3, 20)])
def test_authors_full(m: int, horizon: int) -> None:
    """The whole authors' setting: rbf kernel on the per-slot series with lag 1, refit every slot
    with 9 restarts from the injected uniforms, control-aware scheduling. Whole runs to REFIT_TOL
    (module docstring); the observed differences are ~5e-6 on the predictions and ~5e-7 on states."""
    rust, _ = check(Scenario.authors(m), "Full", horizon=horizon, tol=REFIT_TOL)
    assert np.all(rust.transmissions > 0)


def test_authors_full_comparison_is_not_vacuous(monkeypatch: pytest.MonkeyPatch) -> None:
    """REFIT_TOL still catches a reference that ignores the restart draws, or reads each start's two
    uniforms in the wrong order (log h^2 <-> log l)."""
    import tailwncs.reference.sim as rsim

    fit = rsim._fit_ml
    wrong = {
        "no restarts": lambda kernel, t, y, h, l, s, noise, lo, hi, starts: fit(
            kernel, t, y, h, l, s, noise, lo, hi, []
        ),
        "swapped": lambda kernel, t, y, h, l, s, noise, lo, hi, starts: fit(
            kernel, t, y, h, l, s, noise, lo, hi, [lo + (hi - lo) * ((st - lo) / (hi - lo))[::-1] for st in starts]
        ),
    }
    for patched in wrong.values():
        with monkeypatch.context() as mp:
            mp.setattr(rsim, "_fit_ml", patched)
            with pytest.raises(AssertionError):
                check(Scenario.authors(2), "Full", horizon=30, tol=REFIT_TOL)


def test_authors_full_is_not_round_off_close_by_accident() -> None:
    """The refit is really exercised: with fixed hyperparameters the same setting gives other
    predictions (so the comparison above is not of two runs that never refit)."""
    sc = Scenario.authors(2)
    inj = make_injected(sc, 1, 12, 7)
    refit = tailwncs.simulate(sc, "Full", runs=1, horizon=12, seed=7, trajectories=True, injected=inj)
    fixed_sc = sc.replace(gpr_hyper="fixed")
    fixed = tailwncs.simulate(
        fixed_sc, "Full", runs=1, horizon=12, seed=7, trajectories=True, injected=make_injected(fixed_sc, 1, 12, 7)
    )
    a, b = refit.trajectories[0]["x_used"][5:], fixed.trajectories[0]["x_used"][5:]
    assert np.max(np.abs(a - b)) > 1e-3


PAPER_FACTORS = {
    "position_tail": PAPER_MC,
    "rbf": PAPER_MC.replace(gpr_kernel="rbf"),
    "series_lag1": PAPER_MC.replace(gpr_data="series", gpr_lag=1),
    "warmup5": PAPER_MC.replace(warmup_slots=5),
    "action_scale": PAPER_MC.replace(action_scale=0.5),
    # One start, (gpr_h, gpr_l): both cores take the same BFGS steps up to round-off.
    "per_slot_one_start": PAPER_MC.replace(gpr_hyper="per-slot", gpr_restarts=0),
}


def test_paper_factors_change_the_runs() -> None:
    """Each factor switched on its own changes the run (the comparisons below are not of one run)."""
    inj = make_injected(PAPER_MC, 1, 30, 7)
    kw = {"runs": 1, "horizon": 30, "seed": 7, "trajectories": True}
    for method in ("Full", CA_KALMAN):
        base = tailwncs.simulate(PAPER_MC, method, injected=inj, **kw).trajectories[0]
        for name, sc in PAPER_FACTORS.items():
            if name == "position_tail" or (
                method == CA_KALMAN and name in ("rbf", "series_lag1", "per_slot_one_start")
            ):
                continue  # the baseline, or a GPR option under the Kalman predictor
            other = tailwncs.simulate(sc, method, injected=make_injected(sc, 1, 30, 7), **kw).trajectories[0]
            assert np.max(np.abs(other["x_used"] - base["x_used"])) > 1e-6, (method, name)
    # The position tail changes the cost only: compare with the default "any" indicator.
    any_tail = Scenario.paper(3, system={"plant": "mountain_car"})
    a = tailwncs.simulate(any_tail, "Full", runs=1, horizon=30, seed=7, injected=inj)
    b = tailwncs.simulate(PAPER_MC, "Full", runs=1, horizon=30, seed=7, injected=inj)
    assert not np.allclose(a.stability_cost, b.stability_cost)


@pytest.mark.parametrize("method", list(PAPER_METHODS))
@pytest.mark.parametrize("factor", list(PAPER_FACTORS))
def test_paper_mountain_car_factor(factor: str, method: str) -> None:
    m = PAPER_METHODS[method]
    if isinstance(m, str) and not shipped_policy_path(str(tailwncs.METHODS[m].policy)).exists():
        pytest.skip(f"the shipped policy of {m} is not there yet")
    check(PAPER_FACTORS[factor], m, horizon=30)


@pytest.mark.parametrize("method", ["Full", "max_age+gpr"])
def test_paper_mountain_car_per_slot_refit_with_restarts(method: str) -> None:
    """The periodic-kernel refit with 9 restarts on the receptions, slot by slot: the closed loop
    of the paper's mountain car amplifies the refit's ~sqrt(ftol) resolution over whole runs. Warm-up
    and l >= 0.3 keep the likelihood informative about l (module docstring)."""
    sc = PAPER_MC.replace(gpr_hyper="per-slot", warmup_slots=2, gpr_l_bounds=(0.3, 100.0))
    check_followed(sc, PAPER_METHODS[method], horizon=20, tol=REFIT_TOL)


# ----------------------------------------------------------------------------------------------
# 2. gpr_fit_ml: Rust vs reference, and against scikit-learn.
# ----------------------------------------------------------------------------------------------

#: Both cores' LML: each stops within ~ftol |f| (ftol ~ 2.2e-9) of the same optimum, at points that
#: may differ by one BFGS iteration; 1e-7 relative leaves a margin of ~50 ftol.
LML_RTOL = 1e-7
FTOL = 1e7 * float(np.finfo(float).eps)
AMP_BOUNDS, L_BOUNDS = (1e-5, 1e5), (1e-2, 1e2)
LO, HI = np.log([AMP_BOUNDS[0], L_BOUNDS[0]]), np.log([AMP_BOUNDS[1], L_BOUNDS[1]])


def _theta(h: float, l: float) -> np.ndarray:  # noqa: E741
    return np.array([2.0 * math.log(h), math.log(l)])


def _neg_lml(kernel: str, t, y, theta: np.ndarray, s: float, noise: float):  # noqa: ANN001, ANN202
    return neg_lml_log(kernel, t, y, math.exp(0.5 * theta[0]), math.exp(theta[1]), s, noise)


def _hessian(kernel: str, t, y, theta: np.ndarray, s: float, noise: float, eps: float = 1e-5) -> np.ndarray:  # noqa: ANN001
    """Central differences of the analytic gradient of -log p in theta = (log h^2, log l)."""
    H = np.zeros((2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = eps
        H[:, j] = (_neg_lml(kernel, t, y, theta + e, s, noise)[1] - _neg_lml(kernel, t, y, theta - e, s, noise)[1]) / (
            2 * eps
        )
    return 0.5 * (H + H.T)


@given(
    st.integers(0, 2**32 - 1).map(np.random.default_rng),
    st.integers(2, 10),
    st.sampled_from(["periodic", "rbf"]),
    st.sampled_from([1e-6, 1e-3, 0.018, 0.1]),
    st.integers(0, 9),
)
def test_gpr_fit_ml_matches_reference(rng: np.random.Generator, n: int, kernel: str, noise: float, r: int) -> None:
    """Distinct times (spacing >= 0.5, all within one period s = 59.12 of each other), y of moderate
    size, noise >= 1e-6 (cond(K) <= 1 + n h^2 / noise stays far from 1/eps), 0-9 restarts."""
    s = 59.12
    t = np.sort(rng.choice(26, size=n, replace=False)).astype(float) * rng.choice([0.5, 1.0, 2.0])
    y = rng.uniform(0.1, 3.0) * rng.standard_normal(n)
    h0, l0 = math.exp(rng.uniform(-2, 2)), math.exp(rng.uniform(-2, 2))
    starts = rng.random((r, 2))
    args = (t, y, kernel, h0, l0, s, noise, AMP_BOUNDS, L_BOUNDS, starts)
    a = kernels.gpr_fit_ml(*args)
    b = reference.gpr_fit_ml(*args)
    assert all(math.isfinite(v) for v in (*a, *b)), (a, b)
    f_tol = LML_RTOL * max(1.0, abs(b[2]))
    # The same best log marginal likelihood.
    assert abs(a[2] - b[2]) <= f_tol, (a, b)
    # Each returned (h, l) is where its LML was evaluated, and in the box.
    for h, l, lml in (a, b):  # noqa: E741
        th = _theta(h, l)
        assert np.all(th >= LO - 1e-12) and np.all(th <= HI + 1e-12)
        f, _ = _neg_lml(kernel, t, y, th, s, noise)
        assert abs(-f - lml) <= f_tol, (h, l, lml, -f)
    # Where the maximizer is determined (curvature lam >= 1e-2 in the free coordinates, a clear
    # push against the active bounds), f - f* <= f_tol at both points bounds |dtheta| by
    # 2 sqrt(2 f_tol / lam) (quadratic model near the optimum).
    ta, tb = _theta(a[0], a[1]), _theta(b[0], b[1])
    _, g = _neg_lml(kernel, t, y, tb, s, noise)
    at_bound = (np.abs(tb - LO) < 1e-9) | (np.abs(tb - HI) < 1e-9)
    free = ~at_bound
    if np.any(at_bound & (np.abs(g) < 1e-3)):
        return  # a bound that is only barely active: the face is flat
    if np.any(free):
        H = _hessian(kernel, t, y, tb, s, noise)[np.ix_(free, free)]
        lam = float(np.linalg.eigvalsh(H).min())
        if lam < 1e-2:
            return  # a flat direction: the likelihood does not determine theta there
        bound = 2.0 * math.sqrt(2.0 * f_tol / lam)
        np.testing.assert_array_less(np.abs(ta - tb)[free], bound + 1e-12)
    np.testing.assert_allclose(ta[at_bound], tb[at_bound], rtol=0, atol=1e-9)


def test_gpr_fit_ml_without_restarts_and_clipped_start() -> None:
    """No restarts: only the start (h, l), clipped into the box, is optimized, identically in both."""
    t = np.arange(6.0)
    y = np.sin(0.7 * t) + 0.1 * np.cos(3.1 * t)
    for kernel in ("periodic", "rbf"):
        for h0, l0 in ((1.0, 1.0), (1e4, 1e-4)):  # the second start lies outside the l box
            args = (t, y, kernel, h0, l0, 59.12, 1e-3, AMP_BOUNDS, L_BOUNDS, np.empty((0, 2)))
            a, b = kernels.gpr_fit_ml(*args), reference.gpr_fit_ml(*args)
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=0)
            th = _theta(a[0], a[1])
            assert np.all(th >= LO - 1e-12) and np.all(th <= HI + 1e-12)


def _sklearn_window(seed: int) -> tuple[np.ndarray, np.ndarray, np.random.Generator]:
    """5 equispaced times and a random smooth sequence plus noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(5.0) + float(rng.integers(0, 50))
    amp, freq, phase = rng.normal(), rng.uniform(0.1, 1.0), rng.uniform(0.0, 2 * math.pi)
    y = amp * np.sin(freq * t + phase) + 0.3 * rng.normal() + 0.05 * rng.standard_normal(5)
    return t, y, rng


def test_gpr_fit_ml_against_sklearn() -> None:
    """scikit-learn's GaussianProcessRegressor(ConstantKernel * RBF, alpha = 1e-10, 9 restarts):
    both are local optimizers (L-BFGS-B with factr 1e7, our projected BFGS with the same ftol) with
    9 random restarts in the same log box, so neither is guaranteed the global optimum, but ours
    must not be worse beyond the stopping resolution ftol |f|. Where the two LMLs agree to 1e-6 they
    found the same optimum, and (h^2, l) agree to ~sqrt(ftol)-level resolution: 1e-4 relative; the
    posterior mean two steps ahead, smooth in theta with slope ~|y|, to 1e-4 max(1, |y|)."""
    pytest.importorskip("sklearn")
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel
    from threadpoolctl import threadpool_limits

    compared = 0
    with threadpool_limits(limits=1), warnings.catch_warnings():  # tiny problems: BLAS threads only cost
        warnings.simplefilter("ignore")  # sklearn's ConvergenceWarning at a bound
        for seed in range(20):
            t, y, rng = _sklearn_window(seed)
            kern = ConstantKernel(1.0, AMP_BOUNDS) * RBF(1.0, L_BOUNDS)
            gp = GaussianProcessRegressor(kern, alpha=1e-10, n_restarts_optimizer=9, random_state=seed)
            gp.fit(t[:, None], y)
            sk_lml = float(gp.log_marginal_likelihood_value_)
            h, l, lml = kernels.gpr_fit_ml(t, y, "rbf", 1.0, 1.0, 1.0, 1e-10, AMP_BOUNDS, L_BOUNDS, rng.random((9, 2)))
            assert lml >= sk_lml - 10 * FTOL * max(1.0, abs(sk_lml)), (seed, lml, sk_lml)
            if abs(lml - sk_lml) > 1e-6:
                continue
            compared += 1
            c_sk, l_sk = gp.kernel_.k1.constant_value, gp.kernel_.k2.length_scale
            np.testing.assert_allclose([h * h, l], [c_sk, l_sk], rtol=1e-4, err_msg=f"seed {seed}")
            tq = float(t.max() + 2.0)
            post = posterior("rbf", t, y[:, None], tq, h, l, 1.0, 1e-10)
            assert post is not None
            mean_sk = float(gp.predict(np.array([[tq]]))[0])
            assert abs(float(post[0][0]) - mean_sk) <= 1e-4 * max(1.0, float(np.abs(y).max())), seed
    assert compared >= 15  # the comparison of (h^2, l) is not vacuous


# ----------------------------------------------------------------------------------------------
# 3. Edge and behaviour cases.
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["V1", "Full", MA_GPR])
def test_warmup_slots(method: object) -> None:
    w, horizon = 5, 12
    sc = PAPER_MC.replace(warmup_slots=w)
    rust, ref = run_both(sc, method, horizon=horizon)
    assert_same(rust, ref)
    for res in (rust, ref):
        for tr in res.trajectories.values():
            np.testing.assert_array_equal(tr["scheduled"][:w], -1)
            assert not np.any(tr["success"][:w])
            np.testing.assert_array_equal(tr["aoi"][:w], 1.0)
            np.testing.assert_array_equal(tr["power"][:w], 0.0)
            np.testing.assert_array_equal(tr["x_used"][:w], tr["x"][:w])  # the exact state
        assert np.all(res.transmissions <= horizon - w)
    if method == "V1":  # round robin transmits in every slot after the warm-up, system k mod M
        np.testing.assert_array_equal(rust.transmissions, horizon - w)
        np.testing.assert_array_equal(rust.trajectories[0]["scheduled"][w:], np.arange(w, horizon) % 3)


def test_warmup_covering_the_horizon() -> None:
    """Nobody ever transmits: AoI 1 and power 0 throughout, comm cost psi_beta log 2."""
    sc = PAPER_MC.replace(warmup_slots=15)
    for method in ("Full", MA_GPR):
        rust, ref = run_both(sc, method, horizon=10)
        assert_same(rust, ref)
        np.testing.assert_array_equal(rust.transmissions, 0)
        np.testing.assert_array_equal(rust.aoi, 1.0)
        np.testing.assert_allclose(rust.comm_cost, math.log(2.0), rtol=1e-15)


#: Hand-made states with eta = (0.1, 0.05), and the directional indicator f: 0 only when
#: |x0| <= 0.1 and the velocity lies in the band of width 0.05 pointing back to the origin.
ETA = np.array([0.1, 0.05])
DIRECTIONAL = [
    ((-0.05, 0.02), False),  # left of the goal, moving right within the band
    ((-0.05, -0.02), True),  # left, moving away
    ((0.05, -0.02), False),  # right, moving left within the band
    ((0.05, 0.02), True),  # right, moving away
    ((0.0, 0.0), False),  # x0 = 0 takes the x0 >= 0 branch, x1 = 0 in [-eta1, 0]
    ((0.0, 0.01), True),
    ((-0.1, 0.05), False),  # closed band edges
    ((0.1, -0.05), False),
    ((-0.05, 0.0), False),
    ((0.1000001, 0.0), True),  # position outside
    ((-0.05, 0.0500001), True),  # too fast
    ((-0.5, 0.02), True),
]


@pytest.mark.parametrize(("x", "f"), DIRECTIONAL)
def test_directional_tail_indicator(x: tuple[float, float], f: bool) -> None:
    assert _tail_indicator("directional", np.array(x), ETA) is f
    # The position-only and any-coordinate indicators on the same state.
    assert _tail_indicator("position", np.array(x), ETA) is bool(abs(x[0]) > ETA[0])
    assert _tail_indicator("any", np.array(x), ETA) is bool(np.any(np.abs(x) > ETA))


@pytest.mark.parametrize("tail", ["directional", "position", "any"])
def test_tail_cost_in_simulation(tail: str) -> None:
    """A fleet with one hand-made initial state per system: the stability cost of a 1-slot run is
    x0^T Q x0 f(x0), and of a 3-slot run sum_k x_k^T Q x_k f(x_k) / K over the recorded states."""
    Q = [[2.0, 0.5], [0.5, 1.0]]
    systems = [
        {"plant": "mountain_car", "tail": tail, "eta": ETA.tolist(), "Q": Q, "x0": list(x), "noise_var": 0.001}
        for x, _ in DIRECTIONAL
    ]
    sc = Scenario.paper(len(systems), systems=systems)
    Qa = np.array(Q)
    for horizon in (1, 3):
        rust, ref = run_both(sc, Method("round_robin", "none", "lqr"), runs=1, horizon=horizon)
        assert_same(rust, ref)
        x = rust.trajectories[0]["x"]
        expected = [
            sum(float(x[k, m] @ Qa @ x[k, m]) * _tail_indicator(tail, x[k, m], ETA) for k in range(horizon)) / horizon
            for m in range(len(systems))
        ]
        np.testing.assert_allclose(rust.stability_cost[0], expected, rtol=1e-14, atol=0)
        if horizon == 1:
            f = [_tail_indicator(tail, np.array(x0), ETA) for x0, _ in DIRECTIONAL]
            if tail == "directional":
                assert f == [ff for _, ff in DIRECTIONAL]
            np.testing.assert_array_equal(rust.stability_cost[0] > 0, f)


def test_tail_comparison_is_not_vacuous(monkeypatch: pytest.MonkeyPatch) -> None:
    """A reference that uses the position-only indicator for the directional one is caught."""
    import tailwncs.reference.sim as rsim

    ind = rsim._tail_indicator
    monkeypatch.setattr(rsim, "_tail_indicator", lambda kind, x, eta: ind("position", x, eta))
    systems = [
        {"plant": "mountain_car", "tail": "directional", "eta": ETA.tolist(), "x0": list(x)} for x, _ in DIRECTIONAL
    ]
    with pytest.raises(AssertionError, match="stability_cost"):
        assert_same(*run_both(Scenario.paper(len(systems), systems=systems), "V1", runs=1, horizon=1))


def test_gaussian_policy_with_zero_std_is_the_linear_policy() -> None:
    """W_sigma = 0 leaves MushroomRL's std floor 1e-6: the action is W_mu x + 1e-6 z. With the
    policy normals injected as zeros it is the linear policy K = -W_mu exactly; with the normals
    drawn, the first action differs by exactly action_scale 1e-6 z."""
    mean = [[-0.3, -0.9]]
    sc = Scenario.authors(2).replace(gpr_hyper="fixed")
    gauss, lin = gaussian_policy(mean, [[0.0, 0.0]]), linear_policy([[0.3, 0.9]])
    horizon = 25
    inj = make_injected(sc, 1, horizon, 3)
    zero = dict(inj, policy=np.zeros_like(inj["policy"]))
    kw = {"runs": 1, "horizon": horizon, "seed": 3, "trajectories": True}
    for core in (tailwncs.simulate, reference.simulate):
        for sched, pred in (("round_robin", "none"), ("control_aware", "gpr")):
            g = core(sc, Method(sched, pred, gauss), injected=zero, **kw)
            li = core(sc, Method(sched, pred, lin), injected=zero, **kw)
            for key in ("x", "u", "x_used", "scheduled"):
                np.testing.assert_array_equal(g.trajectories[0][key], li.trajectories[0][key], err_msg=key)
            noisy = core(sc, Method(sched, pred, gauss), injected=inj, **kw)
            du = noisy.trajectories[0]["u"][0] - li.trajectories[0]["u"][0]
            np.testing.assert_allclose(du, sc.action_scale * 1e-6 * inj["policy"][0, 0], rtol=1e-6, atol=1e-18)


def test_gaussian_policy_draws() -> None:
    """The authors' tail policy samples: the same seed (or the same injected normals) gives identical
    runs, another seed (or other policy normals, everything else equal) different actions."""
    sc = Scenario.authors(2)
    kw = {"runs": 2, "horizon": 20, "trajectories": True}
    a = tailwncs.simulate(sc, "V1", seed=3, **kw)
    b = tailwncs.simulate(sc, "V1", seed=3, **kw)
    c = tailwncs.simulate(sc, "V1", seed=4, **kw)
    for r in range(2):
        for key, v in a.trajectories[r].items():
            np.testing.assert_array_equal(v, b.trajectories[r][key], err_msg=key)
        assert not np.array_equal(a.trajectories[r]["u"], c.trajectories[r]["u"])
    inj = make_injected(sc, 2, 20, 3)
    other = dict(inj, policy=np.random.default_rng(99).standard_normal(inj["policy"].shape))
    for core in (tailwncs.simulate, reference.simulate):
        x = core(sc, "V1", seed=3, injected=inj, **kw)
        y = core(sc, "V1", seed=3, injected=other, **kw)
        for r in range(2):
            # Slot 0: same state, the actions differ by the std times the normals' difference.
            u0, v0 = x.trajectories[r]["u"][0], y.trajectories[r]["u"][0]
            assert np.all(u0 != v0)
            np.testing.assert_array_equal(x.trajectories[r]["x"][0], y.trajectories[r]["x"][0])


def test_authors_scenario_fields() -> None:
    sc = Scenario.authors(6)
    assert sc.num_systems == 6
    assert sc.n0 == 0.02 and sc.power == "inversion"
    assert sc.warmup_slots == 5 and sc.action_scale == 0.01
    assert (sc.u_min, sc.u_max) == (-1000.0, 1000.0)
    assert (sc.gpr_kernel, sc.gpr_data, sc.gpr_window, sc.gpr_lag) == ("rbf", "series", 5, 1)
    assert (sc.gpr_hyper, sc.gpr_restarts) == ("per-slot", 9)
    assert sc.gpr_amp_bounds == (1e-5, 1e5) and sc.gpr_l_bounds == (1e-2, 1e2)
    assert sc.tail_policy == "authors_tail"
    for s in sc.systems:
        assert s.plant == "mountain_car" and s.alpha == 2.5e-5 and s.noise_var == 0.0
        assert s.tail == "directional"
        np.testing.assert_array_equal(s.matrices()[2], np.zeros((2, 2)))  # W = 0
    for key, v in AUTHORS_FIELDS.items():
        assert getattr(sc, key) == v, key
    for key, v in AUTHORS_SYSTEM.items():
        assert getattr(sc.systems[0], key) == v, key


def test_authors_overrides_and_toml(tmp_path) -> None:  # noqa: ANN001
    sc = Scenario.authors(3, v=10.0)
    assert sc.v == 10.0 and sc.num_systems == 3
    assert sc.replace(v=Scenario.authors(3).v) == Scenario.authors(3)  # nothing else changed
    car = Scenario.authors(2, system={"alpha": 1e-3})
    assert car.systems[0].alpha == 1e-3 and car.systems[0].tail == "directional"
    assert car.systems[0].plant == "mountain_car"
    car2 = Scenario.authors(2, system=SystemConfig(plant="mountain_car", alpha=1e-3))
    assert car2.systems[0].alpha == 1e-3
    for s in (Scenario.authors(6), sc, car):
        assert Scenario.from_toml(s.to_toml()) == s
        path = tmp_path / "authors.toml"
        s.to_toml(path)
        assert Scenario.from_toml(path) == s


def test_validation_errors() -> None:
    lin3 = {"A": np.eye(3).tolist(), "B": [[0.0], [0.0], [1.0]]}
    with pytest.raises(tailwncs.InvalidInputError, match="directional"):
        SystemConfig(**lin3, tail="directional")
    with pytest.raises(tailwncs.InvalidInputError, match="directional"):
        Scenario.paper(2, system={**lin3, "tail": "directional"}, plant="linear")
    SystemConfig(**lin3, tail="position")  # position and any work for any D
    bad = {
        "gpr_amp_bounds": (2.0, 1.0),
        "gpr_l_bounds": (0.0, 1.0),
        "gpr_kernel": "matern",
        "gpr_data": "everything",
        "gpr_hyper": "sometimes",
        "gpr_lag": -1,
        "gpr_restarts": 101,
        "warmup_slots": -1,
        "action_scale": 0.0,
    }
    for key, value in bad.items():
        with pytest.raises(tailwncs.InvalidInputError, match=key):
            Scenario.paper(2, **{key: value}, plant="linear")
    with pytest.raises(tailwncs.InvalidInputError, match="gpr_window"):
        Scenario.paper(2, gpr_hyper="per-slot", gpr_window=40, plant="linear")
    Scenario.paper(2, gpr_hyper="per-slot", gpr_window=32, plant="linear")
    Scenario.paper(2, gpr_hyper="fixed", gpr_window=40, plant="linear")
    with pytest.raises(tailwncs.InvalidInputError, match="gpr_amp_bounds"):
        Scenario.authors(2).replace(gpr_amp_bounds=(2.0, 1.0))
    with pytest.raises(tailwncs.InvalidInputError):
        SystemConfig(tail="sideways")
    assert issubclass(tailwncs.InvalidInputError, tailwncs.TailwncsError)
    args = ([0.0, 1.0], [1.0, 2.0], "matern", 1.0, 1.0, 1.0, 0.01, AMP_BOUNDS, L_BOUNDS, np.full((1, 2), 0.5))
    for fit in (kernels.gpr_fit_ml, reference.gpr_fit_ml):
        with pytest.raises(tailwncs.UnknownComponentError, match="gpr_kernel"):
            fit(*args)
        with pytest.raises(tailwncs.InvalidInputError, match="gpr_amp_bounds"):
            fit(*args[:2], "rbf", *args[3:7], (2.0, 1.0), L_BOUNDS, args[9])
        with pytest.raises(tailwncs.InvalidInputError, match="starts"):
            fit(*args[:2], "rbf", *args[3:9], np.full((1, 2), 1.5))


#: A stable plant with fixed power and gamma_0 = -30 dB: every system is eligible in every slot
#: (||H||^2 >= 1.5e-6), so the max-age choice is the first system of largest AoI before the slot.
STABLE = {"A": [[0.9, 0.1], [0.0, 0.8]], "B": [[0.0], [1.0]], "x0": [-0.5, 0.5], "noise_var": 0.001}
ALL_ELIGIBLE = Scenario.paper(3, system=STABLE, zeta=0.9, gamma0_db=-30.0)


def test_ca_differs() -> None:
    horizon = 40
    # Every scheduler's count: max-age's is 0; round robin is max-age on an always-eligible
    # fleet; the random scheduler is not.
    for sched, zero in (("round_robin", True), ("max_age", True), ("random", False)):
        rust, ref = run_both(ALL_ELIGIBLE, Method(sched, "gpr", "lqr"), horizon=horizon)
        np.testing.assert_array_equal(rust.ca_differs, ref.ca_differs)
        assert np.all(rust.ca_differs == 0) == zero
    rust, ref = run_both(ALL_ELIGIBLE, Method("control_aware", "gpr", "lqr"), horizon=horizon)
    assert_same(rust, ref)  # includes ca_differs
    assert np.all((rust.ca_differs >= 0) & (rust.ca_differs <= horizon))
    assert np.any(rust.ca_differs > 0)  # not vacuous
    for r, tr in rust.trajectories.items():
        sched = tr["scheduled"]
        assert np.all(tr["success"][sched >= 0])  # every scheduled system was eligible
        before = np.vstack([np.ones((1, 3)), tr["aoi"][:-1]])  # the AoI before each slot
        age_choice = np.argmax(before, axis=1)  # the first of the largest
        assert rust.ca_differs[r] == int(np.sum(sched != age_choice))
    # With a warm-up the count runs over the scheduled slots only.
    w = ALL_ELIGIBLE.replace(warmup_slots=30)
    rust, ref = run_both(w, Method("control_aware", "gpr", "lqr"), horizon=horizon)
    assert_same(rust, ref)
    assert np.all(rust.ca_differs <= horizon - 30)
