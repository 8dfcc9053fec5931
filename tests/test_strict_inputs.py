"""Strict inputs and loaders (issue 11, items 4 and 5): every concrete bad input of the issue is
refused with a typed error naming the parameter (and the file, for loaders), and the command line
reports user errors in one line with exit status 2 before doing any work.

The limits before allocation and the panic guard of the same issue are tested in test_limits.py.
"""

from __future__ import annotations

import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import tailwncs
from tailwncs import InvalidInputError, Method, Scenario, SystemConfig, UnknownComponentError
from tailwncs import kernels as K
from tailwncs import reference as R
from tailwncs.cli import main
from tailwncs.experiments.sweep import SweepSpec
from tailwncs.policy import from_json, load_policy, mlp_policy, to_json
from tailwncs.reference.sim import make_injected

SC2 = Scenario.paper(2, plant="linear")
I2 = np.eye(2)
UG = dict(
    A=np.array([[1.0075, 1.0], [0.0075, 1.0]]),
    B=np.array([[1.0], [1.0]]),
    Phi=np.array([[0.4, 0.9]]),
    Z=I2,
    x_hat=np.array([0.3, -0.7]),
    Psi=0.2 * I2,
    V=0.1 * I2,
    W=0.02 * I2,
    zeta=0.1,
)
Y40 = np.cumsum(np.random.default_rng(0).normal(size=40))


def _raises(call: Callable[[], object], name: str, cls: type[Exception] = InvalidInputError) -> str:
    """Asserts ``call`` raises ``cls`` (never a warning on the way) naming ``name``; the message."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(cls) as info:
            call()
    msg = str(info.value)
    assert name in msg, msg
    assert "\n" not in msg, msg
    return msg


# --- Scenario: booleans, strings and complex values where numbers are expected ---------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("v", True),
        ("v", "3"),
        ("v", "1e3"),
        ("v", 3 + 0j),
        ("zeta", False),
        ("n0", b"1"),
        ("p_dbm", "28.2"),
        ("gamma0_db", True),
        ("u_max", None),
        ("gpr_window", 10.0),  # an integer field: 10.0 is not silently 10
        ("gpr_window", True),
        ("gpr_window", "10"),
        ("warmup_slots", 1.5),
        ("gpr_amp_bounds", (1e-5, "1e5")),
        ("gpr_amp_bounds", "ab"),
        ("arima_order", np.array(0.0)),  # found by the fuzz tests: a 0-d array was a TypeError
        ("gpr_l_bounds", np.ones((2, 1))),
        ("tail_policy", b"tail"),
        ("tail_policy", 3),
    ],
)
def test_scenario_refuses_non_numbers(field: str, value: Any) -> None:
    msg = _raises(lambda: Scenario.paper(2, **{field: value}, plant="linear"), f"`{field}")
    assert msg.startswith(f"invalid `{field}"), msg


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("alpha", True),
        ("b", "3"),
        ("noise_var", 1j),
        ("A", [[1.0, True], [0.0, 1.0]]),
        ("A", [[1.0, "0"], [0.0, 1.0]]),
        ("A", np.array([[1.0, 0.0], [0.0, 1.0]], dtype=complex)),
        ("A", np.eye(2, dtype=bool)),
        ("A", "[[1, 0], [0, 1]]"),
        ("x0", ["-1.5", 0.0]),
        ("x0", [False, 0.0]),
        ("eta", 0.1),
        ("Q", [[1.0, 0.0], 3.0]),
    ],
)
def test_system_refuses_non_numbers(field: str, value: Any) -> None:
    kw: dict[str, Any] = {field: value}
    if field == "A":
        kw["B"] = [[1.0], [1.0]]
    msg = _raises(lambda: Scenario.paper(2, system=kw), f"`{field}`")
    assert "expected" in msg


def test_ints_and_numpy_numbers_are_still_accepted() -> None:
    sc = Scenario.paper(
        np.int64(2),
        v=500,
        n0=np.float32(0.5),
        gpr_window=np.int64(5),
        gamma0_db=15,
        system={"A": np.eye(2, dtype=int), "B": [[1], [1]]},
    )
    assert (sc.v, sc.n0, sc.gpr_window, sc.gamma0_db) == (500.0, 0.5, 5, 15.0)
    assert isinstance(sc.v, float) and isinstance(sc.gpr_window, int)
    assert sc.systems[0].A == [[1.0, 0.0], [0.0, 1.0]]
    sc = Scenario.paper(2, system={"A": ((1.0, 0.0), (0.0, 1.0)), "B": np.ones((2, 1))}, arima_order=[2, 1, 1])
    assert sc.arima_order == (2, 1, 1)
    assert Scenario.from_toml(sc.to_toml()) == sc  # the TOML round trip (lists for tuples) still works


def test_toml_ints_for_floats(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text("num_systems = 2\nv = 50\ngamma0_db = 15\n[system]\nx0 = [-1, 0]\n")
    assert Scenario.from_toml(path) == Scenario.paper(2, v=50.0, gamma0_db=15.0, system={"x0": [-1.0, 0.0]})


# --- Scenario: values that pass validation and overflow later --------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [("gamma0_db", 4000.0), ("p_max_dbm", 1e5), ("p_dbm", -3001.0), ("gamma0_db", -1e4), ("p_max_dbm", 10**400)],
)
def test_db_fields_whose_linear_value_overflows(field: str, value: float) -> None:
    msg = _raises(lambda: Scenario.paper(2, **{field: value}, plant="linear"), f"`{field}`")
    assert "3000" in msg or "float range" in msg


def test_db_limits_are_inclusive_and_give_finite_core_units() -> None:
    from tailwncs.sim import build_config

    sc = Scenario.paper(2, p_max_dbm=3000.0, p_dbm=-3000.0, gamma0_db=-3000.0, power="fixed", plant="linear")
    cfg = build_config(sc, "V1", runs=1, horizon=5, seed=0)
    ch = cfg["channel"]
    for key, v in (("p_mw", ch["power"]["p_mw"]), ("p_max_mw", ch["p_max_mw"]), ("gamma0", ch["gamma0"])):
        assert np.isfinite(v) and v > 0, key
    res = tailwncs.simulate(sc, "V1", runs=1, horizon=5)
    assert res.stability_cost.shape == (1, 2)


# --- Scenario.paper: conflicting arguments -----------------------------------------------------------


def test_paper_refuses_conflicting_fleet_arguments() -> None:
    fleet = [SystemConfig(), SystemConfig(alpha=0.004)]
    msg = _raises(lambda: Scenario.paper(num_systems=3, system={"alpha": 0.1}, systems=fleet), "`systems`")
    assert "`system`" in msg and "`num_systems` = 3" in msg
    _raises(lambda: Scenario.paper(system={"alpha": 0.1}, systems=fleet), "`system`")
    _raises(lambda: Scenario.paper(3, systems=fleet), "`num_systems` = 3")
    _raises(lambda: Scenario.authors(3, systems=fleet), "`num_systems` = 3")
    _raises(lambda: Scenario.authors(system={"b": 2.0}, systems=fleet), "`system`")
    _raises(lambda: Scenario.paper(2, system=3), "`system`")
    # no conflict: the fleet alone, or with its own length
    assert Scenario.paper(systems=fleet).num_systems == 2
    assert Scenario.paper(2, systems=fleet).num_systems == 2
    assert Scenario.paper().num_systems == 6


def test_toml_with_conflicting_fleet(tmp_path: Path) -> None:
    path = tmp_path / "fleet.toml"
    path.write_text("num_systems = 3\n[[systems]]\nalpha = 0.001\n")
    msg = _raises(lambda: Scenario.from_toml(path), "`num_systems` = 3")
    assert str(path) in msg


# --- loaders: scenario TOML, policy JSON, sweep files -----------------------------------------------

BINARY = b"\x00\xff\xfe\x80 not text \xc3\x28"


def test_scenario_toml_binary_and_wrong_types(tmp_path: Path) -> None:
    binary = tmp_path / "binary.toml"
    binary.write_bytes(BINARY)
    msg = _raises(lambda: Scenario.from_toml(binary), "`config`")
    assert str(binary) in msg and "UTF-8" in msg
    broken = tmp_path / "broken.toml"
    broken.write_text("v = = 3\n")
    msg = _raises(lambda: Scenario.from_toml(broken), "`config`")
    assert str(broken) in msg and "TOML" in msg
    for text, name in (
        ('v = "3"\n', "`v`"),
        ("v = true\n", "`v`"),
        ("gpr_window = 10.5\n", "`gpr_window`"),
        ("arima_order = [1.7, 0, 1]\n", "`arima_order"),
        ("[system]\nA = [[1, 0], [0, 1]]\nB = [[1], [true]]\n", "`B`"),
        ("num_systems = 2.0\n", "`num_systems`"),
        ("num_systems = '2'\n", "`num_systems`"),
        ("system = 3\n", "`system`"),
        ("zeta = 1979-05-27\n", "`zeta`"),
    ):
        path = tmp_path / "bad.toml"
        path.write_text(text)
        msg = _raises(lambda p=path: Scenario.from_toml(p), name)
        assert f"in scenario file {str(path)!r}" in msg, msg
    assert "scenario TOML text" in _raises(lambda: Scenario.from_toml('v = "3"\n'), "`v`")
    _raises(lambda: Scenario.from_toml(3), "`config`")  # type: ignore[arg-type]


def _policy_file(tmp_path: Path, content: str | bytes) -> Path:
    path = tmp_path / "p.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path


@pytest.mark.parametrize(
    ("content", "name"),
    [
        ('{"kind": "linear", "K": [[0.1, 0.2]]', "`policy`"),  # broken JSON (was JSONDecodeError)
        ("", "`policy`"),
        (BINARY, "`policy`"),  # binary (was UnicodeDecodeError)
        ('{"kind": "linear"}', "`K`"),  # missing key (was KeyError)
        ('{"kind": "mlp", "layers": [{"weight": [[1.0, 1.0]]}]}', "`layers[0]`"),
        ('{"kind": "mlp", "layers": 3}', "`layers`"),  # wrong type (was TypeError / AttributeError)
        ('{"kind": "mlp", "layers": ["w"]}', "`layers[0]`"),
        ('{"kind": "mlp", "layers": [{"weight": [[1.0, 1.0]], "bias": [0.0]}], "squash": "yes"}', "`squash`"),
        ('{"kind": "mlp", "layers": [{"weight": [[1.0, 1.0]], "bias": [0.0, 1.0]}]}', "`layers[0].bias`"),
        ('{"kind": "mlp", "layers": [{"weight": [[1.0, 1.0]], "bias": [0.0]}], "activation": 3}', "`activation`"),
        ('{"kind": "linear", "K": [[0.1, "a"]]}', "`K`"),
        ('{"kind": "linear", "K": [[0.1, true]]}', "`K`"),
        ('{"kind": "linear", "K": [[0.1], [0.2, 0.3]]}', "`K`"),
        ('{"kind": "linear", "K": [[0.1, 0.2]], "gain": 3}', "`gain`"),
        ('{"kind": "gaussian", "mean": [[0.1, 0.2]]}', "`std`"),
        ('{"kind": "ddpg"}', "`kind`"),
        ('{"K": [[0.1, 0.2]]}', "`kind`"),
        ("[1, 2]", "`policy`"),
        ("3", "`policy`"),
    ],
)
def test_policy_json_errors_name_the_file_and_field(tmp_path: Path, content: str | bytes, name: str) -> None:
    path = _policy_file(tmp_path, content)
    msg = _raises(lambda: load_policy(path), name)
    assert str(path) in msg, msg
    # the same through simulate
    _raises(lambda: tailwncs.simulate(SC2, Method("round_robin", "none", str(path)), runs=1, horizon=5), name)


def test_policy_json_round_trip_still_works(tmp_path: Path) -> None:
    spec = mlp_policy([(np.ones((3, 2)), np.zeros(3)), (np.ones((1, 3)), np.zeros(1))], squash=True, out_scale=[2.0])
    back = from_json(to_json(spec, {"note": "x"}))
    assert back["meta"] == {"note": "x"} and back["squash"] is True
    np.testing.assert_array_equal(back["out_scale"], [2.0])
    for name in ("tail", "classic", "tail_stale21", "authors_tail", "authors_classic"):
        assert load_policy(name)["kind"] in ("mlp", "gaussian")


@pytest.mark.parametrize(
    ("text", "name"),
    [
        ("runs = true\n", "`runs`"),
        ("runs = 2.5\n", "`runs`"),
        ("methods = 'V1'\n", "`methods`"),
        ("methods = [1]\n", "`methods`"),
        ("methods = ['V9']\n", "`method`"),
        ("scenario = 3\n", "`scenario`"),
        ("[axes]\nv = 3\n", "`axes.v`"),
        ("[axes]\nv = ['x']\n", "`v`"),
        ("[axes]\nnum_systems = [2.5]\n", "`num_systems`"),
        ("[system]\nalpha = true\n", "alpha`"),  # systems.0.alpha
    ],
)
def test_sweep_file_errors_name_the_file_and_field(tmp_path: Path, text: str, name: str) -> None:
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    msg = _raises(lambda: SweepSpec.from_toml(path), name)
    assert str(path) in msg, msg


def test_sweep_file_binary(tmp_path: Path) -> None:
    path = tmp_path / "sweep.toml"
    path.write_bytes(BINARY)
    assert str(path) in _raises(lambda: SweepSpec.from_toml(path), "sweep file")
    _raises(lambda: tailwncs.sweep(3, tmp_path / "out"), "`spec`")  # type: ignore[arg-type]


# --- simulate: method dicts, trajectories, injected --------------------------------------------------


@pytest.mark.parametrize(
    ("method", "names"),
    [
        ({"scheduler": "round_robin"}, ["predictor", "policy"]),
        ({}, ["scheduler", "predictor", "policy"]),
        ({"scheduler": "round_robin", "predictor": "none", "policy": "lqr", "x": 1}, ["x"]),
        ({"scheduler": "round_robin", "predictor": "none", "policy": "lqr", 3: 1}, ["3"]),
    ],
)
def test_method_dict_keys(method: dict, names: list[str]) -> None:
    msg = _raises(lambda: tailwncs.simulate(SC2, method, runs=1, horizon=5), "`method`")
    for n in names:
        assert repr(n) in msg, msg


@pytest.mark.parametrize(
    ("fields", "name"),
    [
        ({"scheduler": 3}, "`scheduler`"),
        ({"predictor": ["none"]}, "`predictor`"),
        ({"policy": 3}, "`policy`"),
        ({"policy": {"kind": "linear", "K": "abc"}}, "`K`"),
        ({"policy": {"kind": "linear", "K": [[0.1, 0.2]], "x": 1}}, "`x`"),
        ({"name": 3}, "`name`"),
    ],
)
def test_method_field_types(fields: dict, name: str) -> None:
    method = {"scheduler": "round_robin", "predictor": "none", "policy": "lqr"} | fields
    _raises(lambda: tailwncs.simulate(SC2, method, runs=1, horizon=5), name)


def test_method_dict_with_name_and_policy_dict() -> None:
    method = {"scheduler": "max_age", "predictor": "kalman", "policy": {"kind": "linear", "K": [[0.1, 0.2]]}}
    res = tailwncs.simulate(SC2, {**method, "name": "mine"}, runs=2, horizon=10)
    assert res.method == "mine" and res.stability_cost.shape == (2, 2)


@pytest.mark.parametrize(
    "trajectories",
    [[5], [2], [-1], [0, 2], "0", b"0", 3, 1.0, [True], [0.0], {0: 1}, np.array([0.5]), np.zeros((1, 1), int)],
    ids=repr,
)
def test_trajectories_type_and_range(trajectories: Any) -> None:
    _raises(lambda: tailwncs.simulate(SC2, "V1", runs=2, horizon=5, trajectories=trajectories), "`trajectories`")


def test_trajectories_accepted_forms() -> None:
    for traj, want in (
        ([1], {1}),
        ((0, 1), {0, 1}),
        (np.array([1, 1]), {1}),
        (True, {0, 1}),
        (False, set()),
        ([], set()),
    ):
        assert set(tailwncs.simulate(SC2, "V1", runs=2, horizon=5, trajectories=traj).trajectories) == want
    # indices are run indices: with run_offset they lie in run_offset .. run_offset + runs - 1
    res = tailwncs.simulate(SC2, "V1", runs=2, horizon=5, trajectories=[6], run_offset=5)
    assert set(res.trajectories) == {6}
    _raises(lambda: tailwncs.simulate(SC2, "V1", runs=2, horizon=5, trajectories=[0], run_offset=5), "`trajectories`")


@pytest.mark.parametrize(("runs", "horizon", "param"), [(2**40, 1, "horizon"), (2**30, 10, "trajectories")])
def test_every_run_recorded_is_refused_before_listing_the_runs(runs: int, horizon: int, param: str) -> None:
    """Found by the fuzz tests: trajectories=True built the list of every run index (a
    MemoryError for 2^40 runs) before the core could refuse the size."""
    from tailwncs import ResourceLimitError

    msg = _raises(lambda: tailwncs.simulate(SC2, "V1", runs=runs, horizon=horizon, trajectories=True), f"`{param}`")
    with pytest.raises(ResourceLimitError, match=f"`{param}`"):
        tailwncs.simulate(SC2, "V1", runs=runs, horizon=horizon, trajectories=True)
    assert "limit" in msg


def _injected(**over: Any) -> dict[str, Any]:
    return {**make_injected(SC2, 2, 5, 0), **over}


@pytest.mark.parametrize(
    ("injected", "name"),
    [
        (3, "`injected`"),
        ([1.0, 2.0], "`injected`"),
        ({}, "`injected`"),
        ({k: v for k, v in _injected().items() if k != "plant"}, "'plant'"),
        (_injected(extra=np.zeros(3)), "'extra'"),
        (_injected(plant=np.zeros((2, 5, 2))), "`injected.plant`"),
        (_injected(uniform=np.zeros(10)), "`injected.uniform`"),
        (_injected(channel="abc"), "`injected.channel`"),
        (_injected(receiver=np.zeros((2, 5, 2, 4), dtype=bool)), "`injected.receiver`"),
        (_injected(plant=np.zeros((2, 5, 2, 2), dtype=complex)), "`injected.plant`"),
        (_injected(plant=np.full((2, 5, 2, 2), np.nan)), "`injected.plant`"),
    ],
)
def test_injected_type_and_shapes(injected: Any, name: str) -> None:
    _raises(lambda: tailwncs.simulate(SC2, "V1", runs=2, horizon=5, injected=injected), name)
    _raises(lambda: R.simulate(SC2, "V1", runs=2, horizon=5, injected=injected), name)


def test_injected_valid_is_accepted() -> None:
    res = tailwncs.simulate(SC2, "V1", runs=2, horizon=5, injected=_injected())
    assert res.stability_cost.shape == (2, 2)


# --- kernels: the converters -------------------------------------------------------------------------

BAD_ARRAYS = [
    ("bool", np.ones(3, dtype=bool)),
    ("str", np.array(["1", "2", "3"])),
    ("list-of-str", ["1", "2", "3"]),
    ("list-with-bool", [0.5, True, 1.0]),  # numpy alone reads it as floats
    ("object", np.array([1.0, None, 2.0], dtype=object)),
    ("complex", np.ones(3) + 1j),
    ("complex-zero-imag", np.ones(3, dtype=complex)),
    ("str-scalar", "3"),
    ("bytes", b"3"),
    ("ragged", [[1.0], [1.0, 2.0]]),
]


@pytest.mark.parametrize("impl", [K, R], ids=["kernels", "reference"])
@pytest.mark.parametrize(("kind", "bad"), BAD_ARRAYS, ids=[b[0] for b in BAD_ARRAYS])
def test_kernel_arrays_refuse_non_reals(impl: Any, kind: str, bad: Any) -> None:
    _raises(lambda: impl.periodic_kernel(bad, np.ones(3), 1.0, 1.0, 5.0), "`t1`")
    _raises(lambda: impl.fit_gain(bad, np.ones(3)), "`X`")
    _raises(lambda: impl.arima_fit(bad, (1, 0, 1)), "`y`")
    _raises(lambda: impl.dbm_to_mw(bad), "`dbm`")


SCALAR_CALLS: list[tuple[str, Callable[[Any, Any], object], str]] = [
    ("periodic-h", lambda m, v: m.periodic_kernel(np.ones(3), np.ones(3), v, 1.0, 5.0), "`h`"),
    ("mmse-n0", lambda m, v: m.mmse(np.ones((4, 2)), I2, 1.0, v), "`n0`"),
    ("mmse-p", lambda m, v: m.mmse(np.ones((4, 2)), I2, v, 1.0), "`p`"),
    ("gpr-noise", lambda m, v: m.gpr_predict([0.0, 1.0], [[1.0], [2.0]], 2.0, 1.0, 1.0, 5.0, v), "`noise`"),
    ("ug-zeta", lambda m, v: m.upsilon_gamma(**{**UG, "zeta": v}), "`zeta`"),
    ("g_l", lambda m, v: m.g_l(v, 1.0), "`upsilon`"),
    ("snr", lambda m, v: m.snr(v, 1.0), "`p`"),
    ("db", lambda m, v: m.db_to_linear(v), "`db`"),
    ("power", lambda m, v: m.transmit_power("fixed", v, 100.0), "`h_fro2`"),
    (
        "ca-v",
        lambda m, v: m.control_aware_step(np.ones((2, 3)), [1, 2], [0.5, 0.5], [True, True], [0.1, 0.2], v=v),
        "`v`",
    ),
    (
        "fit-ml-bounds",
        lambda m, v: m.gpr_fit_ml([0.0, 1.0], [1.0, 2.0], "rbf", 1, 1, 1, 0.1, (v, 1e5), (1e-2, 1e2), np.zeros((0, 2))),
        "`amp_bounds`",
    ),
]


@pytest.mark.parametrize("impl", [K, R], ids=["kernels", "reference"])
@pytest.mark.parametrize("value", [True, "0.5", 0.5 + 1j, None], ids=["bool", "str", "complex", "None"])
@pytest.mark.parametrize(("case", "call", "name"), SCALAR_CALLS, ids=[c[0] for c in SCALAR_CALLS])
def test_kernel_scalars_refuse_non_reals(impl: Any, value: Any, case: str, call: Callable, name: str) -> None:
    _raises(lambda: call(impl, value), name)


@pytest.mark.parametrize("impl", [K, R], ids=["kernels", "reference"])
def test_kernel_integers_and_names(impl: Any) -> None:
    for order in ((1.7, 0, 1), (True, 0, 1), (1, 0, "1"), (1, 0), "101", 3, (1, 0, 10**6), np.array(1)):
        _raises(lambda o=order: impl.arima_fit(Y40, o), "`order`")
        _raises(lambda o=order: impl.arima_forecast(Y40, o), "`order`")
    assert impl.arima_fit(Y40, (np.int64(1), 0, 1)).shape == (3,)
    assert impl.arima_fit(Y40, np.array([1, 0, 1])).shape == (3,)
    for k, m in ((1.7, 3), (True, 3), ("1", 3), (1, 3.0), (1, 2**64)):
        _raises(lambda k=k, m=m: impl.round_robin(k, m), "`")
    assert impl.round_robin(np.int64(7), 3) == 1
    _raises(lambda: impl.channel_from_normals(3, np.ones(8), I2), "`channel`", UnknownComponentError)
    _raises(lambda: impl.transmit_power(None, 1.0, 100.0), "`power`", UnknownComponentError)
    eligible = ["yes", "no"]
    _raises(lambda: impl.control_aware_step(np.ones((2, 3)), [1, 2], [0.5, 0.5], eligible, [0.1, 0.2]), "`eligible`")
    assert impl.control_aware_step(np.ones((2, 3)), [1, 2], [0.5, 0.5], [1, 0], [0.1, 0.2])[0] in (-1, 0)


def test_complex_is_an_error_not_a_warning() -> None:
    # numpy alone would only warn (ComplexWarning) and drop the imaginary part
    _raises(lambda: K.gpr_predict([0.0, 1.0], np.array([[1.0], [2.0]]) + 0.5j, 2.0, 1.0, 1.0, 5.0, 0.1), "`y_obs`")
    _raises(lambda: K.mmse(np.ones((4, 2)) * 1j, I2, 1.0, 1.0), "`F`")


# --- kernels: upsilon_gamma's domain -----------------------------------------------------------------


@pytest.mark.parametrize("impl", [K, R], ids=["kernels", "reference"])
@pytest.mark.parametrize(
    ("over", "name"),
    [
        ({"zeta": 0.0}, "`zeta`"),
        ({"zeta": -0.1}, "`zeta`"),
        ({"zeta": 1.5}, "`zeta`"),
        ({"zeta": float("nan")}, "`zeta`"),
        ({"Z": -I2}, "`Z`"),
        ({"Z": np.array([[1.0, 2.0], [2.0, 1.0]])}, "`Z`"),  # symmetric, indefinite
        ({"Z": np.array([[1.0, 0.5], [0.0, 1.0]])}, "`Z`"),  # not symmetric
        ({"V": np.diag([0.1, -0.1])}, "`V`"),
        ({"Psi": np.diag([-1.0, 1.0])}, "`Psi`"),
        ({"W": np.array([[0.0, 1.0], [1.0, 0.0]])}, "`W`"),
        ({"x_hat": np.ones((3, 2)), "V": np.stack([0.1 * I2, -I2, I2])}, "`V[1]`"),
    ],
)
def test_upsilon_gamma_domain(impl: Any, over: dict, name: str) -> None:
    _raises(lambda: impl.upsilon_gamma(**{**UG, **over}), name)


@pytest.mark.parametrize("impl", [K, R], ids=["kernels", "reference"])
def test_upsilon_gamma_boundary_values_accepted(impl: Any) -> None:
    ups, gam = impl.upsilon_gamma(**{**UG, "zeta": 1.0, "V": np.zeros((2, 2)), "Psi": np.diag([1.0, 0.0])})
    assert np.isfinite(ups) and np.isfinite(gam)


# --- Python API of the experiments -------------------------------------------------------------------


def test_reproduce_and_ablate_api_refuse_zero_runs(tmp_path: Path) -> None:
    from tailwncs.experiments.ablate import ablate
    from tailwncs.experiments.reproduce import reproduce

    for fn in (reproduce, ablate):
        _raises(lambda f=fn: f(tmp_path / "r", runs=0), "`runs`")
        _raises(lambda f=fn: f(tmp_path / "r", runs=1), "`runs`")
        _raises(lambda f=fn: f(tmp_path / "r", horizon=0), "`horizon`")
        _raises(lambda f=fn: f(tmp_path / "r", seed=-1), "`seed`")
        _raises(lambda f=fn: f(tmp_path / "r", executor="dask"), "`executor`")
    assert not (tmp_path / "r").exists()  # refused before anything is written


# --- the command line ----------------------------------------------------------------------------------


def _one_error_line(capsys: pytest.CaptureFixture[str], rc: int) -> str:
    cap = capsys.readouterr()
    assert rc == 2, (rc, cap.err)
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), cap.err
    assert "Traceback" not in cap.err
    return lines[0]


SIM = ["simulate", "--no-progress", "--systems", "2", "--runs", "2", "--horizon", "5"]


@pytest.mark.parametrize(
    ("content", "name"),
    [
        ('{"kind": "linear", "K": [[0.1, 0.2]]', "`policy`"),
        (BINARY, "`policy`"),
        ('{"kind": "linear"}', "`K`"),
        ('{"kind": "mlp", "layers": 3}', "`layers`"),
    ],
)
def test_cli_bad_policy_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str | bytes, name: str
) -> None:
    path = _policy_file(tmp_path, content)
    line = _one_error_line(capsys, main([*SIM, "--policy", str(path)]))
    assert name in line and str(path) in line


def test_cli_bad_scenario_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    binary = tmp_path / "binary.toml"
    binary.write_bytes(BINARY)
    line = _one_error_line(capsys, main([*SIM, "--config", str(binary)]))
    assert "`config`" in line and str(binary) in line
    typed = tmp_path / "typed.toml"
    typed.write_text('num_systems = 2\nv = "1000"\n')
    line = _one_error_line(capsys, main([*SIM, "--config", str(typed)]))
    assert "`v`" in line and str(typed) in line


def test_cli_sweep_bad_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "sweep.toml"
    path.write_bytes(BINARY)
    line = _one_error_line(capsys, main(["sweep", str(path), "--out", str(tmp_path / "store")]))
    assert str(path) in line
    assert not (tmp_path / "store").exists()


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", "--out", ""],
        ["reproduce", "--out", ""],
        ["ablate", "--out", ""],
        ["leaderboard", "--out", ""],
        ["sweep", "SWEEP", "--out", ""],
        ["fit-gpr", "--out", ""],
        ["train", "--out", ""],
    ],
    ids=lambda a: a[0],
)
def test_cli_empty_out(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str]) -> None:
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text("runs = 2\nhorizon = 5\nmethods = ['V1']\n[axes]\nnum_systems = [2]\n")
    args = [str(sweep_file) if a == "SWEEP" else a for a in args]
    line = _one_error_line(capsys, main(args))
    assert "`--out`" in line and "''" in line


@pytest.mark.parametrize(
    "args",
    [
        ["reproduce", "--runs", "0"],
        ["reproduce", "--runs", "1"],
        ["reproduce", "--runs", "-3"],
        ["reproduce", "--horizon", "0"],
        ["reproduce", "--horizon", "-5"],
        ["reproduce", "--seed", "-1"],
        ["ablate", "--runs", "0"],
        ["ablate", "--horizon", "0"],
        ["leaderboard", "--runs", "1"],
        ["leaderboard", "--seed", "-1"],
        ["train", "--epochs", "0"],
        ["train", "--episodes-per-epoch", "0"],
        ["train", "--n-envs", "-1"],
        ["train", "--aoi-period", "0"],
        ["train", "--hidden", "16,x"],
        ["train", "--hidden", "0"],
        ["fit-gpr", "--seed", "-1"],
    ],
    ids=" ".join,
)
def test_cli_bad_sizes_are_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str]) -> None:
    out = tmp_path / "out"
    extra = [] if args[0] == "fit-gpr" else ["--out", str(out)]
    line = _one_error_line(capsys, main([*args, *extra]))
    assert f"`{args[1]}`" in line
    assert not out.exists()  # nothing was started


def test_cli_out_not_writable_is_refused_before_simulating(tmp_path: Path) -> None:
    """A simulation of about a minute with an --out that cannot be written: refused at once."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    cases = [
        ["simulate", "--systems", "50", "--runs", "400", "--horizon", "100000", "--out", str(blocker / "x.parquet")],
        ["simulate", "--systems", "50", "--runs", "400", "--horizon", "100000", "--out", str(tmp_path)],
        ["reproduce", "--out", str(blocker)],
        ["ablate", "--out", str(blocker / "sub")],
        ["fit-gpr", "--out", str(blocker / "gpr.toml")],
    ]
    for args in cases:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "tailwncs", *args], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: invalid `--out`"), r.stderr
        assert time.monotonic() - t0 < 30, args  # it did not simulate first


def test_cli_simulate_out_creates_its_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "new" / "dir" / "r.parquet"
    assert main([*SIM, "--out", str(out)]) == 0
    assert out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".tailwncs")]  # no probe file left


MISSING = """
import sys
sys.modules[{module!r}] = None  # the rl extra is not installed
from tailwncs.cli import main
sys.exit(main({args!r}))
"""


@pytest.mark.parametrize(
    ("module", "args"),
    [
        ("stable_baselines3", ["reproduce", "--retrain", "--quick", "--runs", "2", "--horizon", "5"]),
        ("torch", ["reproduce", "--retrain", "--quick"]),
        ("stable_baselines3", ["train", "--epochs", "1"]),
        ("gymnasium", ["train", "--algo", "enac", "--epochs", "1"]),
    ],
    ids=lambda v: v if isinstance(v, str) else " ".join(v[:2]),
)
def test_cli_missing_rl_extra(tmp_path: Path, module: str, args: list[str]) -> None:
    out = tmp_path / "out"
    code = MISSING.format(module=module, args=[*args, "--out", str(out)])
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ") and "install it with: pip install 'tailwncs[rl]'" in lines[0], r.stderr
    assert module in lines[0] and "Traceback" not in r.stderr
    assert not (out / "policies").exists() and not (out / "paper").exists()  # no work was done


def test_cli_error_message_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("num_systems = 2\nv = -1\nzeta = 3\n")  # two errors, one line
    line = _one_error_line(capsys, main([*SIM, "--config", str(bad)]))
    assert "`v`" in line and "`zeta`" in line
