"""Age-aware policies (issue 18): the Rust core's policy input (``observation.rs``) against the
numpy reference, and what the features are."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tailwncs
from _equivalence import TOL, assert_same
from tailwncs import Scenario
from tailwncs.errors import InvalidInputError, UnknownComponentError
from tailwncs.policy import actions, from_json, mlp_policy, offline_gain, policy_input, to_json
from tailwncs.reference import policy as rpolicy
from tailwncs.reference.sim import make_injected
from tailwncs.sim import Method

TAME = {"A": [[1.02, 0.1], [0.0, 0.95]], "B": [[0.0], [0.5]], "x0": [-1.5, 0.5]}
SMOOTH_GPR = {"gpr_h": 1.0, "gpr_l": 1.0, "gpr_s": 50.0, "gpr_noise": 0.01}
BASE = Scenario.paper(4, system=TAME, power="inversion", gamma0_db=33.0, **SMOOTH_GPR)
EXTRA = {"state": 0, "state+age": 1, "state+age+cov": 2}


def _mlp(seed: int, observation: str, feature_scale: float = 1.0) -> dict:
    rng = np.random.default_rng(seed)
    w_state = 0.5 * rng.standard_normal((8, 2))
    b0, w1 = 0.1 * rng.standard_normal(8), 0.5 * rng.standard_normal((1, 8))
    w_feat = feature_scale * rng.standard_normal((8, EXTRA[observation]))
    layers = [(np.hstack([w_state, w_feat]), b0), (w1, [0.05])]
    return mlp_policy(layers, "tanh", observation=observation)


@pytest.mark.parametrize("predictor", ["none", "kalman", "gpr", "gpr_residual"])
@pytest.mark.parametrize("observation", ["state+age", "state+age+cov"])
@pytest.mark.parametrize("scheduler", ["round_robin", "control_aware"])
def test_age_aware_policy_matches_the_reference(scheduler: str, observation: str, predictor: str) -> None:
    method = Method(scheduler, predictor, _mlp(3, observation))
    inj = make_injected(BASE, 3, 60, 11)
    rust = tailwncs.simulate(BASE, method, runs=3, horizon=60, seed=11, trajectories=True, injected=inj)
    ref = tailwncs.reference.simulate(BASE, method, runs=3, horizon=60, seed=11, trajectories=True, injected=inj)
    assert_same(rust, ref, TOL)


def test_zero_feature_weights_give_the_state_policy_bit_for_bit() -> None:
    """ln beta and ln(1 + tr Sigma) enter through the first layer only: with their weights 0 the
    policy is the state-only one (adding 0 * f changes no bit), and with weights the run differs."""
    state = _mlp(5, "state")
    blind = _mlp(5, "state+age+cov", feature_scale=0.0)
    np.testing.assert_array_equal(blind["layers"][0]["weight"][:, :2], state["layers"][0]["weight"])
    aware = _mlp(5, "state+age+cov")
    runs = {}
    for name, pol in (("state", state), ("blind", blind), ("aware", aware)):
        runs[name] = tailwncs.simulate(BASE, Method("round_robin", "kalman", pol), runs=2, horizon=200, seed=3)
    np.testing.assert_array_equal(runs["blind"].total_cost, runs["state"].total_cost)
    assert not np.array_equal(runs["aware"].total_cost, runs["state"].total_cost)


def test_features_in_a_trajectory() -> None:
    """The age feature a run sees: replaying its trajectory through the policy gives its actions."""
    pol = _mlp(7, "state+age")
    sc = BASE.replace(warmup_slots=0)
    res = tailwncs.simulate(sc, Method("round_robin", "kalman", pol), runs=1, horizon=40, seed=2, trajectories=True)
    t = res.trajectories[0]
    x_used, aoi, u = (np.asarray(t[k]) for k in ("x_used", "aoi", "u"))
    inp = policy_input("state+age", x_used.reshape(-1, 2), aoi.ravel())
    np.testing.assert_allclose(actions(pol, inp), u.reshape(-1, 1), rtol=0, atol=1e-14)
    # Round robin over 4 with losses (inversion power): ages from 1 to beyond 4.
    assert inp[:, 2].min() == 0.0 and inp[:, 2].max() > math.log(4.0)


def test_policy_input_and_offline_gain() -> None:
    x = np.array([[0.5, -1.0], [2.0, 0.0]])
    inp = policy_input("state+age+cov", x, [1.0, 5.0], [0.0, 2.0])
    np.testing.assert_array_equal(inp[:, :2], x)
    np.testing.assert_array_equal(inp[:, 2], [0.0, math.log(5.0)])
    np.testing.assert_array_equal(inp[:, 3], [0.0, math.log(3.0)])
    pol = _mlp(9, "state+age+cov")
    # The offline fit evaluates the policy at its fresh features (0, 0).
    fit = offline_gain(pol, 2)
    ref = rpolicy.offline_gain({**pol, "layers": [(lay["weight"], lay["bias"]) for lay in pol["layers"]]}, 2, 1)
    np.testing.assert_allclose(fit, ref, rtol=1e-12, atol=1e-13)


def test_json_round_trip_and_bad_input() -> None:
    pol = _mlp(1, "state+age")
    back = from_json(to_json(pol))
    assert back["observation"] == "state+age"
    np.testing.assert_array_equal(back["layers"][0]["weight"], pol["layers"][0]["weight"])
    assert "observation" not in _mlp(1, "state")
    with pytest.raises(UnknownComponentError, match="observation"):
        mlp_policy([(np.ones((1, 2)), [0.0])], observation="age")
    with pytest.raises(InvalidInputError, match="layers"):  # a state+age policy needs D + 1 inputs
        tailwncs.simulate(
            BASE,
            Method("round_robin", "none", mlp_policy([(np.ones((1, 2)), [0.0])], observation="state+age")),
            runs=1,
            horizon=5,
        )
    with pytest.raises(InvalidInputError, match="`x`"):
        actions(_mlp(1, "state+age+cov"), np.zeros((3, 1)))
