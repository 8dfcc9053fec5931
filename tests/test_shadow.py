"""Shadow predictors (``simulate(..., shadow_predictors=...)``): predictors that watch a loop
without acting, so that their errors compare them on equal data (issue 21).

The reference simulator has none. The core's shadows are checked against the core's own
predictors, which ``test_sim_equivalence.py`` checks against the reference: in a loop whose actions
cannot depend on any prediction (the zero policy), a predictor in control and the same predictor
as a shadow see the same receptions, actions and own predictions, so their errors are equal bit
for bit; and a shadow never changes the loop it watches.
"""

from __future__ import annotations

import numpy as np
import pytest

import tailwncs
from tailwncs import InvalidInputError, Scenario
from tailwncs.reference.sim import make_injected
from tailwncs.sim import Method

SHADOWED = ("arima", "gpr", "gpr_residual", "kalman", "ekf", "none")


@pytest.mark.parametrize(
    "scenario",
    [
        Scenario.paper(4, arima_window=12, plant="linear"),
        Scenario.authors(3, arima_data="as_published"),
        Scenario.paper(3, gpr_hyper="per-slot", gpr_restarts=2, channels=2, plant="linear"),
    ],
    ids=["paper", "authors_published_arima", "per_slot_gpr_c2"],
)
def test_a_shadow_equals_the_predictor_in_control(scenario: Scenario) -> None:
    """Injected draws: the GPR refit's random restarts are then indexed by slot and system, the same
    for a predictor in control and a shadow (without injection the shadows draw from a stream of
    their own, so that watching never moves the loop's draws)."""
    kw = {"runs": 3, "horizon": 70, "seed": 4, "injected": make_injected(scenario, 3, 70, 4)}
    # The residual GP needs fixed hyperparameters on the receptions.
    shadowed = tuple(p for p in SHADOWED if p != "gpr_residual" or scenario.gpr_hyper == "fixed")
    watched = tailwncs.simulate(scenario, Method("round_robin", "none", "zero"), shadow_predictors=shadowed, **kw)
    assert watched.shadow_err_sq.shape == (3, len(shadowed), 30)
    for i, pred in enumerate(shadowed):
        own = tailwncs.simulate(scenario, Method("round_robin", pred, "zero"), **kw)
        np.testing.assert_array_equal(watched.shadow_err_sq[:, i], own.pred_err_sq, err_msg=pred)
        np.testing.assert_array_equal(watched.shadow_err_n[:, i], own.pred_err_n, err_msg=pred)
        rmse, _ = watched.shadow_rmse(pred)
        np.testing.assert_array_equal(rmse, own.prediction_rmse()[0])


@pytest.mark.parametrize("method", ["V1", "V2", "Full", "V1+K"])
@pytest.mark.parametrize("setting", ["paper", "authors"])
def test_shadows_do_not_change_the_loop(method: str, setting: str) -> None:
    """Also with a GPR refit shadow, which draws random restarts (from its own stream)."""
    sc = Scenario.paper(3, plant="linear") if setting == "paper" else Scenario.authors(3)
    kw = {"runs": 2, "horizon": 40, "seed": 2, "trajectories": True}
    a = tailwncs.simulate(sc, method, **kw)
    b = tailwncs.simulate(sc, method, shadow_predictors=("kalman", "arima", "gpr"), **kw)
    for key in ("stability_cost", "control_cost", "comm_cost", "pred_err_sq", "pred_err_n"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    for r in a.trajectories:
        for key, v in a.trajectories[r].items():
            np.testing.assert_array_equal(v, b.trajectories[r][key], err_msg=key)


def test_shadows_in_chunks_and_errors() -> None:
    sc = Scenario.paper(3, plant="linear")
    whole = tailwncs.simulate(sc, "V1", runs=8, horizon=30, seed=1, shadow_predictors=("kalman",))
    chunked = tailwncs.simulate(sc, "V1", runs=8, horizon=30, seed=1, shadow_predictors=("kalman",), progress=True)
    np.testing.assert_array_equal(whole.shadow_err_sq, chunked.shadow_err_sq)
    assert chunked.shadow_predictors == ("kalman",)
    for bad in ("kalman", ["kalman", "kalman"], ["lstm"], [3]):
        with pytest.raises(InvalidInputError, match="shadow_predictors"):
            tailwncs.simulate(sc, "V1", runs=1, horizon=5, shadow_predictors=bad)
    with pytest.raises(InvalidInputError, match="predictor"):
        whole.shadow_rmse("arima")
    with pytest.raises(InvalidInputError, match="gpr_residual"):
        tailwncs.simulate(Scenario.authors(3), "V1", runs=1, horizon=5, shadow_predictors=("gpr_residual",))
    with pytest.raises(InvalidInputError, match="shadow_predictors"):
        tailwncs.reference.simulate(sc, "V1", runs=1, horizon=5, shadow_predictors=("kalman",))
