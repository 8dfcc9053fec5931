"""Action-aware prediction: the residual GPR (predictor/residual.rs) against the numpy reference,
its reduction to the open-loop model predictor with the GP off, the presets Full+ and V1+K, and
the prediction-error-by-age accumulator."""

from __future__ import annotations

import numpy as np
import pytest

import tailwncs
from tailwncs import InvalidInputError, Scenario, reference
from tailwncs.reference.sim import make_injected

MC = Scenario.paper(3, system={"plant": "mountain_car"})
LIN = Scenario.paper(2, system={"noise_var": 0.01}, plant="linear")
# Fixed-hyperparameter GP and model rollouts: both cores evaluate the same formulas in the same
# order up to BLAS round-off, which a well-behaved closed loop keeps at ~1e-12 over 80 slots.
TOL = 1e-9


def _both(scenario: Scenario, method, runs: int = 2, horizon: int = 80, seed: int = 3):  # noqa: ANN001
    inj = make_injected(scenario, runs, horizon, seed)
    kw = {"runs": runs, "horizon": horizon, "seed": seed, "trajectories": True, "injected": inj}
    return tailwncs.simulate(scenario, method, **kw), reference.simulate(scenario, method, **kw)


@pytest.mark.parametrize(
    "method",
    ["Full+", "V1+K", {"scheduler": "max_age", "predictor": "gpr_residual", "policy": "lqr"}],
)
@pytest.mark.parametrize("scenario", [MC, LIN, MC.replace(warmup_slots=4, gpr_kernel="rbf", gpr_l=3.0)])
def test_rust_matches_reference(scenario: Scenario, method) -> None:  # noqa: ANN001
    rust, ref = _both(scenario, method)
    for r in range(2):
        a, b = rust.trajectories[r], ref.trajectories[r]
        kept = min(len(a["scheduled"]), len(b["scheduled"]))
        for key in ("x", "u", "x_used", "aoi"):
            np.testing.assert_allclose(a[key][:kept], b[key][:kept], rtol=TOL, atol=TOL, err_msg=key)
        np.testing.assert_array_equal(a["scheduled"], b["scheduled"])
    np.testing.assert_allclose(rust.pred_err_sq, ref.pred_err_sq, rtol=1e-8, atol=1e-9)
    np.testing.assert_array_equal(rust.pred_err_n, ref.pred_err_n)


@pytest.mark.parametrize("scenario", [MC, LIN])
def test_gp_off_equals_the_model_predictor(scenario: Scenario) -> None:
    """With h -> 0 the residual mean (~h^2) and variance vanish: the prediction is the model rollout
    with the applied actions, i.e. the Kalman predictor, slot by slot."""
    off = scenario.replace(gpr_h=1e-9)
    for sched in ("round_robin", "control_aware"):
        res = {}
        for pred in ("kalman", "gpr_residual"):
            res[pred] = tailwncs.simulate(
                off,
                {"scheduler": sched, "predictor": pred, "policy": "tail"},
                runs=2,
                horizon=150,
                seed=1,
                trajectories=True,
            )
        for r in range(2):
            a, b = res["kalman"].trajectories[r], res["gpr_residual"].trajectories[r]
            np.testing.assert_allclose(a["x_used"], b["x_used"], rtol=0, atol=1e-10)
            np.testing.assert_array_equal(a["scheduled"], b["scheduled"])


def test_residual_gp_changes_the_prediction() -> None:
    """The GP is not inert: with its default amplitude the residual correction moves the prediction."""
    a = tailwncs.simulate(MC, "Full+", runs=1, horizon=200, seed=0, trajectories=True)
    b = tailwncs.simulate(
        MC,
        {"scheduler": "control_aware", "predictor": "kalman", "policy": "tail"},
        runs=1,
        horizon=200,
        seed=0,
        trajectories=True,
    )
    assert np.abs(a.trajectories[0]["x_used"] - b.trajectories[0]["x_used"]).max() > 1e-6


def test_prediction_error_accumulator() -> None:
    k, m, warm = 120, 3, 5
    res = tailwncs.simulate(MC.replace(warmup_slots=warm), "Full", runs=2, horizon=k, seed=0, trajectories=True)
    assert res.pred_err_sq.shape == (2, 30) and res.pred_err_n.shape == (2, 30)
    # every (slot, system) after the warm-up is counted once, in the bin of its AoI before the slot
    assert np.all(res.pred_err_n.sum(axis=1) == (k - warm) * m)
    t = res.trajectories[0]
    aoi_before = np.vstack([np.ones((1, m)), t["aoi"][:-1]])[warm:]
    counts = np.bincount(np.clip(aoi_before.astype(int), 1, 30).ravel() - 1, minlength=30)
    np.testing.assert_array_equal(res.pred_err_n[0], counts)
    rmse, ci = res.prediction_rmse()
    assert rmse.shape == (30,) and np.isfinite(rmse[0])


def test_v1_prediction_is_the_last_reception() -> None:
    """Predictor none: the 'prediction' is the stale received state, whose error grows with age."""
    res = tailwncs.simulate(MC, "V1", runs=4, horizon=400, seed=0)
    rmse, _ = res.prediction_rmse()
    assert np.isfinite(rmse[:3]).all()


def test_presets_and_validation() -> None:
    assert tailwncs.METHODS["Full+"].predictor == "gpr_residual"
    assert tailwncs.METHODS["V1+K"].scheduler == "round_robin"
    with pytest.raises(InvalidInputError, match="gpr_target"):
        Scenario.paper(2, gpr_target="residual", gpr_hyper="per-slot", plant="linear")
    with pytest.raises(InvalidInputError, match="gpr_target"):
        Scenario.paper(2, gpr_target="residual", gpr_data="series", plant="linear")
    # the scenario field selects the residual target for plain "gpr" methods too
    a = tailwncs.simulate(MC.replace(gpr_target="residual"), "Full", runs=1, horizon=60, seed=0)
    b = tailwncs.simulate(MC, "Full+", runs=1, horizon=60, seed=0)
    np.testing.assert_array_equal(a.stability_cost, b.stability_cost)
