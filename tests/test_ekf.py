"""The ``ekf`` predictor (issue 29, predictor/ekf.rs): the plant's own map rolled forward with the
applied actions. On a linear plant it is ``kalman`` bit for bit; on the nonlinear mountain car it
follows the plant where ``kalman``'s linearization leaves it (docs/model.md, decision 28). Its
agreement with the numpy reference is in ``test_sim_equivalence.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

import tailwncs
from tailwncs import Scenario
from tailwncs.sim import Method

RESULT_ARRAYS = (
    "stability_cost",
    "control_cost",
    "comm_cost",
    "aoi",
    "power",
    "transmissions",
    "successes",
    "pred_err_sq",
    "pred_err_n",
)


@pytest.mark.parametrize("scheduler", ["round_robin", "voi"])
def test_ekf_is_kalman_bit_for_bit_on_a_linear_plant(scheduler: str) -> None:
    """The whole simulation, same seed: every cost, counter, prediction error and trajectory. The
    value of information prices a reception with Psi, so `voi` also checks the covariance."""
    sc = Scenario.paper(4, plant="linear")
    kw = {"runs": 2, "horizon": 150, "seed": 5, "trajectories": True}
    k = tailwncs.simulate(sc, Method(scheduler, "kalman", "tail"), **kw)
    e = tailwncs.simulate(sc, Method(scheduler, "ekf", "tail"), **kw)
    for key in RESULT_ARRAYS:
        np.testing.assert_array_equal(getattr(e, key), getattr(k, key), err_msg=key)
    assert sorted(e.trajectories) == sorted(k.trajectories)
    for r, tk in k.trajectories.items():
        for key, v in tk.items():
            np.testing.assert_array_equal(e.trajectories[r][key], v, err_msg=f"run {r} {key}")


def test_ekf_and_kalman_differ_on_the_mountain_car() -> None:
    """Not vacuous: on the nonlinear plant the two predictors' errors differ."""
    res = tailwncs.simulate(Scenario.paper(6), "V1", runs=2, horizon=120, seed=1, shadow_predictors=("kalman", "ekf"))
    assert not np.array_equal(res.shadow_err_sq[:, 0], res.shadow_err_sq[:, 1])


def test_ekf_beats_holding_and_kalman_on_equal_data() -> None:
    """Equal data (shadows of V1's loop, M = 30, the mountain car): at AoI 10..30 the rollout of the
    plant's map errs less than holding the last reception and than the linearized rollout, and at
    AoI 2 less than the linearized rollout. The margin is the measurement's (docs/model.md,
    decision 28; 32 runs x 3000 slots, seed 1): ekf's RMSE is at most 0.31 of none's and 0.10 of
    kalman's at AoI 10..30, 0.38 of kalman's at AoI 2. This run has an eighth of those data
    (another seed), which widens the measurement's 95% CIs by sqrt(8) (ekf's to 34% at AoI 10 and
    48% at AoI 2, kalman's to 23%, none's to 6%); ekf's upper bound stays below the others' lower
    bounds at every asserted age (closest: AoI 2, 1.63 < 2.22)."""
    res = tailwncs.simulate(
        Scenario.paper(30), "V1", runs=8, horizon=1500, seed=2, shadow_predictors=("none", "kalman", "ekf")
    )
    none, kalman, ekf = (res.shadow_rmse(p)[0] for p in ("none", "kalman", "ekf"))
    at = np.arange(10, 31) - 1
    assert np.all(ekf[at] < none[at]), (ekf[at], none[at])
    assert np.all(ekf[at] < kalman[at]), (ekf[at], kalman[at])
    assert ekf[1] < kalman[1], (ekf[1], kalman[1])
