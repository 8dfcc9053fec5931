"""The Rust-vs-reference comparison shared by the simulator equivalence tests."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

import tailwncs

TOL = {"rtol": 1e-9, "atol": 1e-9}
COSTS = ("stability_cost", "control_cost", "comm_cost", "aoi", "power")
COUNTERS = ("diverged_slot", "diverged_system", "z_fallbacks", "gain_fallbacks", "transmissions", "successes")
#: The counters with the slots where the rule chose differently from max-age.
CA_COUNTERS = (*COUNTERS, "ca_differs")
TRAJ_FLOAT = ("x", "u", "x_used", "aoi", "power")
TRAJ_EXACT = ("scheduled", "success")


def assert_same(
    rust: tailwncs.Result,
    ref: tailwncs.Result,
    tol: dict[str, float] = TOL,
    counters: Sequence[str] = COUNTERS,
) -> None:
    """Costs and recorded trajectories equal to ``tol``, counters and decisions exactly."""
    assert rust.method == ref.method
    for key in COSTS:
        np.testing.assert_allclose(getattr(rust, key), getattr(ref, key), err_msg=key, **tol)
    for key in counters:
        np.testing.assert_array_equal(getattr(rust, key), getattr(ref, key), err_msg=key)
    assert sorted(rust.trajectories) == sorted(ref.trajectories)
    for r, tr in rust.trajectories.items():
        tf = ref.trajectories[r]
        assert sorted(tr) == sorted(tf)
        # Decisions first: a differing schedule explains any later difference.
        for key in TRAJ_EXACT:
            np.testing.assert_array_equal(tr[key], tf[key], err_msg=f"run {r} {key}")
        for key in TRAJ_FLOAT:
            assert tr[key].shape == tf[key].shape, (r, key)
            np.testing.assert_allclose(tr[key], tf[key], err_msg=f"run {r} {key}", **tol)
