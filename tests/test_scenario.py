"""Scenario: the paper's defaults, overrides, heterogeneous fleets, TOML round trips, input validation
(every bad parameter is an InvalidInputError naming it), divergence reporting and Parquet output."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

import tailwncs
from tailwncs import InvalidInputError, Method, Scenario, SystemConfig, UnknownComponentError
from tailwncs.sim import METRICS, PREDICTORS, SCHEDULERS, build_config

I2 = np.eye(2).tolist()
I3 = np.eye(3).tolist()
NAN = float("nan")
INF = float("inf")


# --- the paper's setting ----------------------------------------------------------------------


def test_paper_defaults() -> None:
    sc = Scenario.paper(plant="linear")
    assert sc.num_systems == 6 and sc.state_dim == 2 and sc.action_dim == 1
    assert sc.p_max_dbm == 30.0 and sc.p_dbm == 28.2
    assert sc.n0 == 1.0 and sc.bandwidth == 1.0
    assert sc.v == 1000.0 and sc.zeta == 0.1
    assert sc.psi_beta == 1.0 and sc.psi_p == 1.0
    assert sc.gamma0_db == 20.0
    assert sc.gpr_window == 10
    assert sc.channel == "complex" and sc.power == "fixed"
    alpha, b = 0.0025, 3.0
    for s in sc.systems:
        assert s.plant == "linear" and s.alpha == alpha and s.b == b
        A, B, W, Q, Y, eta, x0 = s.matrices()
        np.testing.assert_allclose(A, [[1 + alpha * b, 1.0], [alpha * b, 1.0]])  # eq. (31)
        np.testing.assert_allclose(B, [[1.0], [1.0]])
        np.testing.assert_allclose(W, 0.02 * np.eye(2))
        np.testing.assert_array_equal(Q, np.eye(2))
        np.testing.assert_array_equal(Y, [[1.0]])
        np.testing.assert_array_equal(eta, [0.1, 0.1])
        np.testing.assert_array_equal(x0, [-1.5, 0.0])


def test_paper_defaults_in_core_units() -> None:
    cfg = build_config(Scenario.paper(3, plant="linear"), "Full", runs=1, horizon=10, seed=0)
    ch = cfg["channel"]
    assert ch["power"]["p_mw"] == pytest.approx(10**2.82)
    assert ch["p_max_mw"] == pytest.approx(1000.0)
    assert ch["gamma0"] == pytest.approx(100.0)
    assert len(cfg["systems"]) == 3
    assert all(s["a"].shape == (2, 2) and s["b"].shape == (2, 1) for s in cfg["systems"])
    np.testing.assert_array_equal(ch["omega_obs"], np.eye(2))
    assert (cfg["scheduler"]["kind"], cfg["predictor"]["kind"]) == ("control_aware", "gpr")


def test_numpy_integer_num_systems() -> None:
    assert Scenario.paper(np.int64(4)).num_systems == 4


# --- overrides and heterogeneous fleets ------------------------------------------------------------


def test_overrides() -> None:
    sc = Scenario.paper(4, v=500.0, zeta=0.5, p_dbm=25.0, gamma0_db=10.0, channel="real", gpr_window=5, plant="linear")
    assert (sc.num_systems, sc.v, sc.zeta, sc.p_dbm, sc.gamma0_db, sc.channel, sc.gpr_window) == (
        4,
        500.0,
        0.5,
        25.0,
        10.0,
        "real",
        5,
    )
    sc = Scenario.paper(2, system={"noise_var": 0.05, "x0": [1.0, -1.0], "eta": [0.0, 0.2]}, plant="linear")
    _, _, W, _, _, eta, x0 = sc.systems[1].matrices()
    np.testing.assert_allclose(W, 0.05 * np.eye(2))
    np.testing.assert_array_equal(x0, [1.0, -1.0])
    np.testing.assert_array_equal(eta, [0.0, 0.2])
    sc = Scenario.paper(2, system=SystemConfig(alpha=0.004))
    assert all(s.alpha == 0.004 for s in sc.systems)
    np.testing.assert_allclose(sc.systems[0].matrices()[0], [[1.012, 1.0], [0.012, 1.0]])


def test_replace_validates() -> None:
    sc = Scenario.paper(3, plant="linear")
    sc2 = sc.replace(v=10.0)
    assert sc2.v == 10.0 and sc.v == 1000.0 and sc2.systems == sc.systems
    with pytest.raises(InvalidInputError, match="`v`"):
        sc.replace(v=-1.0)
    with pytest.raises(InvalidInputError, match="`zeta`"):
        sc.replace(zeta=2.0)


def test_scenario_is_frozen() -> None:
    sc = Scenario.paper(2, plant="linear")
    with pytest.raises(Exception):  # noqa: B017 - pydantic's frozen-instance error
        sc.v = 3.0  # type: ignore[misc]


def _fleet() -> list[SystemConfig]:
    return [
        SystemConfig(),
        SystemConfig(alpha=0.004, Q=[[2.0, 0.0], [0.0, 1.0]], Y=[[0.5]]),
        SystemConfig(A=[[1.02, 0.1], [0.0, 0.95]], B=[[0.0], [0.5]], W=[[0.01, 0.0], [0.0, 0.03]], x0=[1.0, 0.5]),
        SystemConfig(plant="mountain_car"),
    ]


def test_heterogeneous_fleet() -> None:
    sc = Scenario.paper(systems=_fleet())
    assert sc.num_systems == 4
    assert [s.plant for s in sc.systems] == ["linear", "linear", "linear", "mountain_car"]
    cfg = build_config(sc, Method("round_robin", "kalman", "lqr"), runs=1, horizon=10, seed=0)
    systems = cfg["systems"]
    np.testing.assert_allclose(systems[2]["a"], [[1.02, 0.1], [0.0, 0.95]])
    np.testing.assert_allclose(systems[1]["a"], [[1.012, 1.0], [0.012, 1.0]])
    np.testing.assert_allclose([s["y"][0, 0] for s in systems], [1.0, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(systems[2]["x0"], [1.0, 0.5])
    assert [s["plant"]["model"] for s in systems] == ["linear", "linear", "linear", "mountain_car"]
    assert len({s["policy"] for s in systems[:3]}) == 3  # an LQR gain per distinct plant
    res = tailwncs.simulate(sc, Method("round_robin", "kalman", "lqr"), runs=2, horizon=30)
    assert res.stability_cost.shape == (2, 4) and res.num_systems == 4


def test_fleet_from_dicts() -> None:
    sc = Scenario.paper(systems=[{}, {"alpha": 0.004}])
    assert sc.num_systems == 2 and isinstance(sc.systems[1], SystemConfig) and sc.systems[1].alpha == 0.004


# --- TOML ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "scenario",
    [
        Scenario.paper(plant="linear"),
        Scenario.paper(
            3,
            v=200.0,
            omega=[[1.0, 0.2], [0.2, 1.0]],
            S=[[2.0, 0.0], [0.0, 1.0]],
            arima_order=(2, 1, 1),
            plant="linear",
        ),
        Scenario.paper(systems=_fleet(), power="inversion", channel="real"),
    ],
    ids=["paper", "overrides", "fleet"],
)
def test_toml_round_trip(scenario: Scenario, tmp_path: Path) -> None:
    text = scenario.to_toml()
    assert Scenario.from_toml(text) == scenario
    path = tmp_path / "scenario.toml"
    assert scenario.to_toml(path) == text
    assert path.read_text() == text
    assert Scenario.from_toml(path) == scenario
    assert Scenario.from_toml(str(path)) == scenario


def test_toml_num_systems_and_system_table(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(
        "# four cars, a noisier plant\n"
        "num_systems = 4\n"
        "v = 500.0\n"
        "gamma0_db = 15.0\n"
        "\n"
        "[system]\n"
        "noise_var = 0.05\n"
        "Q = [[2.0, 0.0], [0.0, 1.0]]\n"
    )
    sc = Scenario.from_toml(path)
    expected = Scenario.paper(4, v=500.0, gamma0_db=15.0, system={"noise_var": 0.05, "Q": [[2.0, 0.0], [0.0, 1.0]]})
    assert sc == expected
    assert sc.num_systems == 4 and sc.v == 500.0
    np.testing.assert_allclose(sc.systems[3].matrices()[2], 0.05 * np.eye(2))
    assert Scenario.from_toml(path.read_text()) == expected
    assert Scenario.from_toml("v = 20.0\n") == Scenario.paper(6, v=20.0)  # num_systems defaults to 6


def test_toml_errors(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="`config`"):
        Scenario.from_toml(tmp_path / "missing.toml")
    with pytest.raises(InvalidInputError, match="`config`"):
        Scenario.from_toml("v = = 3\n")
    with pytest.raises(InvalidInputError, match="`num_systems`"):
        Scenario.from_toml("num_systems = 0\n")
    with pytest.raises(InvalidInputError, match="`zeta`"):
        Scenario.from_toml("num_systems = 2\nzeta = 3.0\n")
    with pytest.raises(InvalidInputError, match="`Q`"):
        Scenario.from_toml("num_systems = 2\n[system]\nQ = [[1.0, 0.0], [0.0, -1.0]]\n")
    with pytest.raises(InvalidInputError, match="`bogus`"):
        Scenario.from_toml("bogus = 1\n")


# --- validation ------------------------------------------------------------------------------------


def _paper(**kw: Any) -> Callable[[], object]:
    return lambda: Scenario.paper(2, **kw, plant="linear")


def _system(**kw: Any) -> Callable[[], object]:
    return lambda: Scenario.paper(2, system=kw)


def _sim(scenario: Scenario | None = None, method: Any = "Full", **kw: Any) -> Callable[[], object]:
    args = {"runs": 1, "horizon": 5} | kw
    return lambda: tailwncs.simulate(scenario or Scenario.paper(2, plant="linear"), method, **args)


# (case id, callable, the parameter name the message must contain)
INVALID: list[tuple[str, Callable[[], object], str]] = [
    # shapes, per system
    ("A3x3_B2x1", _system(A=I3, B=[[1.0], [1.0]]), "`A`"),
    ("A2x2_B3x1", _system(A=I2, B=[[1.0], [1.0], [1.0]]), "`A`"),
    ("A_not_square", _system(A=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], B=[[1.0], [1.0]]), "`A`"),
    ("A_ragged", _system(A=[[1.0, 0.0], [1.0]], B=[[1.0], [1.0]]), "`A`"),
    ("A_without_B", _system(A=I2), "`B`"),
    ("Q3x3", _system(Q=I3), "`Q`"),
    ("W3x3", _system(W=I3), "`W`"),
    ("Y2x2", _system(Y=I2), "`Y`"),
    ("x0_length", _system(x0=[0.0, 0.0, 0.0]), "`x0`"),
    ("eta_length", _system(eta=[0.1]), "`eta`"),
    # W, Q positive semidefinite and symmetric; Y > 0
    ("W_not_psd", _system(W=[[1.0, 0.0], [0.0, -0.1]]), "`W`"),
    ("Q_not_psd", _system(Q=[[1.0, 2.0], [2.0, 1.0]]), "`Q`"),
    ("W_not_symmetric", _system(W=[[1.0, 0.5], [0.0, 1.0]]), "`W`"),
    ("Q_not_symmetric", _system(Q=[[1.0, 0.0], [0.3, 1.0]]), "`Q`"),
    ("Y_zero", _system(Y=[[0.0]]), "`Y`"),
    ("Y_negative", _system(Y=[[-1.0]]), "`Y`"),
    ("W_inf", _system(W=[[INF, 0.0], [0.0, 1.0]]), "`W`"),
    ("noise_var_negative", _system(noise_var=-0.01), "`noise_var`"),
    ("noise_var_nan", _system(noise_var=NAN), "`noise_var`"),
    # non-finite values
    ("x0_nan", _system(x0=[NAN, 0.0]), "`x0`"),
    ("A_nan", _system(A=[[NAN, 1.0], [0.0, 1.0]], B=[[1.0], [1.0]]), "`A`"),
    ("B_inf", _system(A=I2, B=[[INF], [1.0]]), "`B`"),
    ("eta_negative", _system(eta=[-0.1, 0.1]), "`eta`"),
    # the mountain car is 2x1
    ("mountain_car_B2x2", _system(plant="mountain_car", A=I2, B=I2), "mountain car"),
    ("mountain_car_3d", _system(plant="mountain_car", A=I3, B=[[1.0], [0.0], [0.0]]), "mountain car"),
    ("unknown_plant", _system(plant="acrobot"), "`plant`"),
    ("unknown_system_field", _system(mass=1.0), "`mass`"),
    # radio
    ("p_above_p_max", _paper(p_dbm=30.5), "`p_dbm`"),
    ("p_max_below_p", _paper(p_max_dbm=20.0), "`p_dbm`"),
    ("p_nan", _paper(p_dbm=NAN), "`p_dbm`"),
    ("p_max_inf", _paper(p_max_dbm=INF), "`p_max_dbm`"),
    ("gamma0_nan", _paper(gamma0_db=NAN), "`gamma0_db`"),
    ("gamma0_inf", _paper(gamma0_db=INF), "`gamma0_db`"),
    ("n0_zero", _paper(n0=0.0), "`n0`"),
    ("n0_negative", _paper(n0=-1.0), "`n0`"),
    ("n0_nan", _paper(n0=NAN), "`n0`"),
    ("n0_inf", _paper(n0=INF), "`n0`"),
    ("bandwidth_zero", _paper(bandwidth=0.0), "`bandwidth`"),
    ("bandwidth_inf", _paper(bandwidth=INF), "`bandwidth`"),
    ("unknown_channel", _paper(channel="rician"), "`channel`"),
    ("unknown_power", _paper(power="water_filling"), "`power`"),
    ("omega_shape", _paper(omega=I3), "`omega`"),
    ("S_not_pd", _paper(S=[[1.0, 0.0], [0.0, 0.0]]), "`S`"),
    # Lyapunov / tail
    ("zeta_zero", _paper(zeta=0.0), "`zeta`"),
    ("zeta_above_one", _paper(zeta=1.01), "`zeta`"),
    ("zeta_nan", _paper(zeta=NAN), "`zeta`"),
    ("V_zero", _paper(v=0.0), "`v`"),
    ("V_negative", _paper(v=-5.0), "`v`"),
    ("V_inf", _paper(v=INF), "`v`"),
    ("psi_negative", _paper(psi_beta=-1.0), "`psi_beta`"),
    # number of systems, horizon, runs
    ("M0", lambda: Scenario.paper(0), "`num_systems`"),
    ("M-1", lambda: Scenario.paper(-1), "`num_systems`"),
    ("M1.5", lambda: Scenario.paper(1.5), "`num_systems`"),  # type: ignore[arg-type]
    ("M_bool", lambda: Scenario.paper(True), "`num_systems`"),
    ("empty_fleet", lambda: Scenario.paper(systems=[]), "`systems`"),
    ("K0", _sim(horizon=0), "`horizon`"),
    ("K-3", _sim(horizon=-3), "`horizon`"),
    ("runs0", _sim(runs=0), "`runs`"),
    ("runs_float", _sim(runs=2.0), "`runs`"),
    ("seed_negative", _sim(seed=-1), "`seed`"),
    ("scenario_not_a_scenario", lambda: tailwncs.simulate({"v": 1.0}, "Full", runs=1, horizon=5), "`scenario`"),
    # windows
    ("gpr_window0", _paper(gpr_window=0), "`gpr_window`"),
    ("arima_window0", _paper(arima_window=0), "`arima_window`"),
    ("gain_window0", _paper(gain_window=0), "`gain_window`"),
    ("gpr_h_zero", _paper(gpr_h=0.0), "`gpr_h`"),
    ("arima_order_negative", _paper(arima_order=(1, -1, 1)), "`arima_order"),
    # fleet: one state/action dimension
    (
        "mixed_state_dims",
        lambda: Scenario.paper(systems=[SystemConfig(), SystemConfig(A=I3, B=[[1.0], [0.0], [0.0]])]),
        "dimension",
    ),
    ("mixed_action_dims", lambda: Scenario.paper(systems=[SystemConfig(), SystemConfig(A=I2, B=I2)]), "dimension"),
    # actions and divergence
    ("u_min_above_u_max", _paper(u_min=2.0, u_max=1.0), "`u_min`"),
    ("u_min_nan", _paper(u_min=NAN), "`u_min`"),
    ("divergence_bound_zero", _paper(divergence_bound=0.0), "`divergence_bound`"),
    ("divergence_bound_negative", _paper(divergence_bound=-1.0), "`divergence_bound`"),
    ("divergence_bound_nan", _paper(divergence_bound=NAN), "`divergence_bound`"),
    # anything else
    ("unknown_field", _paper(velocity=1.0), "`velocity`"),
    ("missing_policy_file", _sim(method=Method("round_robin", "none", "nowhere/p.json")), "`policy`"),
]


@pytest.mark.parametrize(("make", "name"), [c[1:] for c in INVALID], ids=[c[0] for c in INVALID])
def test_invalid_input(make: Callable[[], object], name: str) -> None:
    with pytest.raises(InvalidInputError) as info:
        make()
    assert isinstance(info.value, ValueError) and isinstance(info.value, tailwncs.TailwncsError)
    msg = str(info.value)
    assert msg.startswith("invalid `"), msg
    assert name in msg, msg
    assert "\n" not in msg, msg


def test_direct_construction_raises_invalid_input() -> None:
    with pytest.raises(InvalidInputError, match="`Q`"):
        SystemConfig(Q=I3)
    with pytest.raises(InvalidInputError, match="`noise_var`"):
        SystemConfig(noise_var=-1.0)
    with pytest.raises(InvalidInputError, match="`zeta`"):
        Scenario(systems=[SystemConfig()], zeta=0.0)
    with pytest.raises(InvalidInputError, match=r"`systems\.1"):
        Scenario.paper(systems=[{}, {"Q": I3}])


def test_unknown_method() -> None:
    with pytest.raises(UnknownComponentError) as info:
        tailwncs.simulate(Scenario.paper(2), "V9", runs=1, horizon=5)
    msg = str(info.value)
    assert "`method`" in msg and "V9" in msg
    for name in tailwncs.METHODS:
        assert name in msg
    with pytest.raises(UnknownComponentError, match="`method`"):
        tailwncs.simulate(Scenario.paper(2), 3, runs=1, horizon=5)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "name", "valid"),
    [
        ({"scheduler": "fifo"}, "`scheduler`", SCHEDULERS),
        ({"predictor": "lstm"}, "`predictor`", PREDICTORS),
        ({"policy": "ddpg"}, "`policy`", ("tail", "classic", "lqr", "zero")),
    ],
    ids=["scheduler", "predictor", "policy"],
)
def test_unknown_component(kwargs: dict[str, str], name: str, valid: tuple[str, ...]) -> None:
    fields = {"scheduler": "round_robin", "predictor": "none", "policy": "lqr"} | kwargs
    for make in (lambda: Method(**fields), lambda: tailwncs.simulate(Scenario.paper(2), fields, runs=1, horizon=5)):
        with pytest.raises(UnknownComponentError) as info:
            make()
        msg = str(info.value)
        assert isinstance(info.value, InvalidInputError) and name in msg and next(iter(kwargs.values())) in msg
        for v in valid:
            assert v in msg, msg


def test_every_valid_component_is_accepted() -> None:
    for s in SCHEDULERS:
        for p in PREDICTORS:
            for pol in ("tail", "classic", "lqr", "zero"):
                assert Method(s, p, pol).label == f"{s}+{p}+{pol}"


# --- divergence and output -------------------------------------------------------------------------


def _mixed_divergence() -> tailwncs.Result:
    """A simulation in which some runs, not all, leave the divergence bound."""
    for bound in (10.0, 20.0, 5.0, 50.0):
        for seed in range(3):
            sc = Scenario.paper(3, divergence_bound=bound, system={"noise_var": 0.2}, plant="linear")
            res = tailwncs.simulate(sc, "Full", runs=8, horizon=200, seed=seed)
            if 0 < res.diverged.sum() < res.runs:
                return res
    pytest.fail("no setting with some, but not all, runs diverging")


def test_divergence_is_reported() -> None:
    res = _mixed_divergence()
    bad = res.diverged
    assert np.all(res.diverged_slot[bad] >= 0) and np.all(res.diverged_slot[bad] < res.horizon)
    assert np.all(res.diverged_slot[~bad] == -1)
    assert np.all((res.diverged_system[bad] >= 0) & (res.diverged_system[bad] < res.num_systems))
    for key in ("stability_cost", "control_cost", "comm_cost", "aoi", "power"):
        v = getattr(res, key)
        assert np.all(np.isnan(v[bad])), key
        assert np.all(np.isfinite(v[~bad])), key
    assert np.all(np.isnan(res.total_cost[bad]))
    s = res.summary()
    assert s["runs"] == res.runs and s["diverged_runs"] == int(bad.sum())
    for m in METRICS:
        ok = res.per_run(m)[~bad]
        assert s[m] == pytest.approx(ok.mean(), rel=1e-12), m
        if ok.size > 1:
            assert s[f"{m}_ci95"] == pytest.approx(1.96 * ok.std(ddof=1) / math.sqrt(ok.size), rel=1e-12), m
        assert math.isfinite(s[m])


def test_all_runs_diverge_at_slot_zero() -> None:
    res = tailwncs.simulate(
        Scenario.paper(3, divergence_bound=1.0, plant="linear"), "V1", runs=3, horizon=50
    )  # |x0| = 1.5 > 1
    np.testing.assert_array_equal(res.diverged_slot, [0, 0, 0])
    s = res.summary()
    assert s["diverged_runs"] == 3
    assert all(math.isnan(s[m]) for m in METRICS)


def test_to_parquet(tmp_path: Path) -> None:
    runs, m, horizon = 5, 3, 40
    res = tailwncs.simulate(Scenario.paper(m, plant="linear"), "V2", runs=runs, horizon=horizon, seed=7)
    path = tmp_path / "r.parquet"
    res.to_parquet(str(path))
    table = pq.read_table(path)
    assert table.num_rows == runs * m
    cols = {"method", "run", "system", "stability_cost", "control_cost", "comm_cost", "aoi", "power", "diverged_slot"}
    assert cols <= set(table.column_names)
    meta = table.schema.metadata
    assert meta[b"horizon"] == str(horizon).encode() and meta[b"seed"] == b"7"
    d = table.to_pydict()
    assert set(d["method"]) == {"V2"}
    assert sorted(zip(d["run"], d["system"], strict=True)) == [(r, s) for r in range(runs) for s in range(m)]
    for row in range(table.num_rows):
        r, s = d["run"][row], d["system"][row]
        for key in ("stability_cost", "control_cost", "comm_cost", "aoi", "power"):
            assert d[key][row] == getattr(res, key)[r, s]
        assert d["diverged_slot"][row] == res.diverged_slot[r]


def test_result_file_round_trip(tmp_path: Path) -> None:
    """A result file says what it is (the scenario, the method's components, the version, the
    command) and gives back the Result and the Scenario exactly; pandas and DuckDB read it."""
    import dataclasses

    fleet = Scenario.from_toml(Path(tailwncs.__file__).parent / "data" / "scenarios" / "fleet3.toml")
    scenario = fleet.replace(channels=2, v=50.0)
    res = tailwncs.simulate(scenario, "Full+", runs=4, horizon=30, seed=3, shadow_predictors=["kalman", "arima"])
    header = res.header()
    for part in ("Full+", "scheduler=control_aware", "predictor=gpr_residual", "policy=tail_mc", "C=2", "seed=3"):
        assert part in header, part
    assert "M=3 (1 x mountain_car(alpha=0.0015, noise_var=0.01) + 1 x mountain_car + " in header
    path = tmp_path / "r.parquet"
    res.to_parquet(path)
    meta = {k.decode(): v.decode() for k, v in pq.read_schema(path).metadata.items()}
    assert Scenario.from_json(meta["scenario"]) == scenario
    assert json.loads(meta["components"]) == {
        "name": "Full+",
        "scheduler": "control_aware",
        "predictor": "gpr_residual",
        "policy": "tail",
        "policy_runs": "tail_mc",
    }
    assert meta["tailwncs_version"] == tailwncs.__version__

    back, sc = tailwncs.load_result(path)
    assert sc == scenario and back.scenario == scenario and back.header() == header
    for f in dataclasses.fields(res):
        want, got = getattr(res, f.name), getattr(back, f.name)
        if isinstance(want, np.ndarray):
            assert got.dtype == want.dtype and got.shape == want.shape, f.name
            np.testing.assert_array_equal(got, want, err_msg=f.name)
        elif f.name != "scenario":
            assert got == want, f.name
    # The default command is the Python call that gives the result back from the file's scenario.
    again = eval(meta["command"].split("  #")[0], {"tailwncs": tailwncs, "scenario": sc})
    np.testing.assert_array_equal(again.total_cost, res.total_cost)

    import pandas as pd

    df = pd.read_parquet(path)
    assert len(df) == 4 * 3 and df["stability_cost"].sum() == pytest.approx(res.stability_cost.sum(), rel=1e-12)
    assert len(df["pred_err_n"].iloc[0]) == tailwncs.names.AGE_BINS
    duckdb = pytest.importorskip("duckdb")
    rows = duckdb.connect().execute(f"SELECT count(*), sum(aoi) FROM read_parquet('{path}')").fetchone()
    assert rows[0] == 12 and rows[1] == pytest.approx(res.aoi.sum(), rel=1e-12)


def test_load_result_errors(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="`path`.*cannot read"):
        tailwncs.load_result(tmp_path / "missing.parquet")
    import pyarrow as pa

    other = tmp_path / "other.parquet"
    pq.write_table(pa.table({"run": [0]}), other)
    with pytest.raises(InvalidInputError, match="`path`.*no `scenario`"):
        tailwncs.load_result(other)


# --- the paper as written: the mountain car and the policies trained on each plant ------------------


def test_paper_is_the_reports_paper_setting(tmp_path: Path) -> None:
    """``Scenario.paper(M)`` is the report's "paper as written" (the nonlinear mountain car, the
    policies trained on it): the same scenario, and V1 gives the report's paper cell run for run."""
    from tailwncs.experiments.reproduce import _setting_spec
    from tailwncs.experiments.settings import scenario_for

    assert Scenario.paper(6) == scenario_for("paper", 6)
    assert {s.plant for s in Scenario.paper(6).systems} == {"mountain_car"}
    res = tailwncs.simulate(Scenario.paper(6), "V1", runs=4, horizon=60, seed=2)
    table = tailwncs.sweep(_setting_spec("paper", ["V1"], (6,), 4, 60, 2, {}), tmp_path, progress=False)
    rows = sorted(table.to_pylist(), key=lambda r: r["run"])
    assert [r["run"] for r in rows] == [0, 1, 2, 3]
    assert [r["total_cost"] for r in rows] == res.total_cost.tolist()
    assert res.components["policy_runs"] == "tail_mc"


def test_methods_resolve_their_policies_for_the_plant() -> None:
    import warnings

    from tailwncs.errors import PlantMismatchWarning
    from tailwncs.policy import load_policy

    def policies(sc: Scenario, method: Any) -> list[Any]:
        with warnings.catch_warnings():
            warnings.simplefilter("error", PlantMismatchWarning)  # none unless a policy is named
            cfg = build_config(sc, method, runs=1, horizon=5, seed=0)
        return [cfg["control"]["policies"][s["policy"]]["meta"] for s in cfg["systems"]]

    def command(name: str) -> dict[str, Any]:
        return load_policy(name)["meta"]

    assert policies(Scenario.paper(2), "V1") == [command("tail_mc")] * 2
    assert policies(Scenario.paper(2), "V4") == [command("classic_mc")] * 2
    assert policies(Scenario.paper(2), "V1+A") == [command("tail_age")] * 2
    assert policies(Scenario.paper(2, plant="linear"), "V3") == [command("classic")] * 2
    # A mixed fleet: each system the policy trained on its plant.
    mixed = Scenario.paper(systems=[{"plant": "linear"}, {}])
    assert policies(mixed, "Full") == [command("tail"), command("tail_mc")]
    assert tailwncs.simulate(mixed, "V1", runs=1, horizon=5).components["policy_runs"] == "tail, tail_mc"
    # None trained on the plant: an error naming the field, until one is named.
    with pytest.raises(InvalidInputError, match="`aware_policy`.*linear"):
        build_config(Scenario.paper(2, plant="linear"), "V1+A", runs=1, horizon=5, seed=0)
    # A policy of another plant runs when named, with a warning; one of its own plant without.
    for sc, method in [
        (Scenario.paper(2, plant="linear", aware_policy="tail_age"), "V1+A"),
        (Scenario.paper(2, tail_policy="tail"), "V1"),  # the field names the file: the linear plant's
        (Scenario.paper(2, tail_policy="classic"), "V1"),
    ]:
        with pytest.warns(PlantMismatchWarning, match="trained on the"):
            build_config(sc, method, runs=1, horizon=5, seed=0)
    assert policies(Scenario.paper(2), Method("round_robin", "none", "tail_mc")) == [command("tail_mc")] * 2
    assert policies(Scenario.authors(2), "V1") == [command("authors_tail")] * 2  # named, of its plant


def test_the_gated_role_runs_the_role_its_load_gives() -> None:
    """``gated`` builds the configuration of ``tail`` on a fleet of load M / C <= gate_load and of
    ``aware`` beyond, so its runs are that design's, bit for bit; CoDesign runs it."""
    for m, c, load, role in [(6, 1, 5.0, "aware"), (6, 1, 6.0, "tail"), (10, 2, 5.0, "tail"), (3, 1, 0.0, "aware")]:
        sc = Scenario.paper(m, channels=c, gate_load=load)
        gated = tailwncs.simulate(sc, "opportunistic+ekf+gated", runs=2, horizon=30, seed=4)
        plain = tailwncs.simulate(sc, f"opportunistic+ekf+{role}", runs=2, horizon=30, seed=4)
        np.testing.assert_array_equal(gated.total_cost, plain.total_cost)
        assert gated.components["policy_runs"] == plain.components["policy_runs"]
    assert tailwncs.METHODS["CoDesign"].policy == "gated"
    with pytest.raises(InvalidInputError, match="`gate_load`"):
        Scenario.paper(3, gate_load=-1.0)
    # A fleet that names no aware policy for its plant runs gated where the load asks only for tail.
    lin = Scenario.paper(2, plant="linear")
    assert tailwncs.simulate(lin, "round_robin+kalman+gated", runs=1, horizon=5).components["policy_runs"] == "tail"
    with pytest.raises(InvalidInputError, match="`aware_policy`"):
        build_config(Scenario.paper(2, plant="linear", gate_load=1.0), "round_robin+kalman+gated", 1, 5, 0)


def test_paper_plant_argument() -> None:
    assert Scenario.paper(2, plant="linear") == Scenario.paper(2, system={"plant": "linear"})
    # A system given by its own matrices is linear, the paper's defaults otherwise.
    assert Scenario.paper(1, system={"A": [[1.0, 0.1], [0.0, 1.0]], "B": [[0.0], [1.0]]}).systems[0].plant == "linear"
    assert Scenario.paper(1, system={"noise_var": 0.01}).systems[0].plant == "mountain_car"
    with pytest.raises(UnknownComponentError, match="`plant`"):
        Scenario.paper(2, plant="acrobot")
    with pytest.raises(InvalidInputError, match="`plant`.*contradicts"):
        Scenario.paper(2, plant="linear", system={"plant": "mountain_car"})
