"""Plants of one's own (issue 32, items 1 and 4): python-control ``StateSpace`` models and
continuous ``Ac``, ``Bc`` with ``dt`` in a system spec, sampled by ``control.c2d``; the refusals
of bad models; the ``control`` extra's error without python-control."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import typing

import control  # the test extra installs python-control
import numpy as np
import pytest
import scipy.linalg

import tailwncs
from tailwncs import InvalidInputError, Scenario, SystemConfig
from tailwncs._args import MissingExtraError
from tailwncs.statespace import DISCRETIZATIONS, NORM_LIMIT

DT = 0.01


def dc_motor(J: float = 0.01, C: object = ((1.0, 0.0, 0.0),)) -> control.StateSpace:
    """A DC motor's position model, x = [angle, speed, current], u = voltage."""
    b, K, R, L = 0.1, 0.01, 1.0, 0.5
    A = [[0.0, 1.0, 0.0], [0.0, -b / J, K / J], [0.0, -K / L, -R / L]]
    C = np.asarray(C, dtype=float)
    return control.ss(A, [[0.0], [0.0], [1.0 / L]], C, np.zeros((C.shape[0], 1)))


def zoh_by_expm(Ac: np.ndarray, Bc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold from the exponential of the augmented matrix [[Ac, Bc], [0, 0]] dt (Van
    Loan), independently of python-control."""
    d, n = Bc.shape
    M = np.zeros((d + n, d + n))
    M[:d, :d], M[:d, d:] = Ac, Bc
    E = scipy.linalg.expm(M * dt)
    return E[:d, :d], E[:d, d:]


# --- the sampling ------------------------------------------------------------------------------


def test_dc_motor_is_sampled_as_control_c2d_and_simulates() -> None:
    motor = dc_motor()
    system = SystemConfig.from_control(motor, DT)
    A, B = system.matrices()[:2]
    direct = control.c2d(motor, DT)
    np.testing.assert_allclose(A, direct.A, rtol=0, atol=1e-12)
    np.testing.assert_allclose(B, direct.B, rtol=0, atol=1e-12)
    # ... and as the matrix exponential says, so the slot length reached c2d unchanged.
    A2, B2 = zoh_by_expm(np.asarray(motor.A), np.asarray(motor.B), DT)
    np.testing.assert_allclose(A, A2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(B, B2, rtol=0, atol=1e-12)
    assert system.plant == "linear" and system.dt == DT and system.discretization == "zoh"

    sc = Scenario.from_control(motor, DT, 3, noise_var=1e-4, u_max=5.0)
    assert sc.num_systems == 3 and sc.state_dim == 3 and sc.action_dim == 1 and sc.dt == DT and sc.u_max == 5.0
    res = tailwncs.simulate(sc, "round_robin+kalman+lqr", runs=2, horizon=60, seed=0)
    s = res.summary()
    assert s["diverged_runs"] == 0 and np.isfinite(s["total_cost"]) and s["total_cost"] > 0


@pytest.mark.parametrize("method", [m for m in DISCRETIZATIONS if m != "zoh"])
def test_the_named_method_is_control_c2d_s(method: str) -> None:
    motor = dc_motor()
    A, B = SystemConfig.from_control(motor, DT, method=method).matrices()[:2]
    direct = control.c2d(motor, DT, method=method)
    np.testing.assert_allclose(A, direct.A, rtol=0, atol=1e-12)
    np.testing.assert_allclose(B, direct.B, rtol=0, atol=1e-12)


def test_the_field_accepts_exactly_the_methods() -> None:
    literal, none = typing.get_args(SystemConfig.model_fields["discretization"].annotation)
    assert typing.get_args(literal) == DISCRETIZATIONS and none is type(None)


def test_a_discrete_model_brings_its_own_slot() -> None:
    sysd = control.c2d(dc_motor(), 0.02)
    system = SystemConfig.from_control(sysd)
    assert system.dt == 0.02 and system.Ac is None
    np.testing.assert_array_equal(system.matrices()[0], sysd.A)
    assert SystemConfig.from_control(sysd, 0.02) == system
    with pytest.raises(InvalidInputError, match=r"invalid `dt`: the model is discrete with its own sampling time 0.02"):
        SystemConfig.from_control(sysd, 0.01)
    with pytest.raises(InvalidInputError, match="`method`.*already discrete"):
        SystemConfig.from_control(sysd, method="tustin")
    # dt = True: discrete with an unspecified sampling time; the given dt (or none) is the slot.
    unspecified = control.ss(sysd.A, sysd.B, np.eye(3), np.zeros((3, 1)), dt=True)
    assert SystemConfig.from_control(unspecified).dt is None
    assert SystemConfig.from_control(unspecified, 0.5).dt == 0.5


def test_outputs_c_and_d_are_not_used() -> None:
    """The uplink carries the whole state: a model measuring the angle only and one measuring
    every state are the same plant."""
    assert SystemConfig.from_control(dc_motor(), DT) == SystemConfig.from_control(dc_motor(C=np.eye(3)), DT)


def test_fields_are_routed_to_the_system_and_the_scenario() -> None:
    Q = np.diag([1.0, 0.1, 0.0])
    sc = Scenario.from_control(dc_motor(), DT, 2, Q=Q, Y=[[0.5]], eta=[0.05, 1.0, 1.0], x0=[1.0, 0.0, 0.0], channels=2)
    s = sc.systems[0]
    np.testing.assert_array_equal(s.matrices()[3], Q)
    assert s.Y == [[0.5]] and s.eta == [0.05, 1.0, 1.0] and s.x0 == [1.0, 0.0, 0.0] and sc.channels == 2
    assert not set(SystemConfig.model_fields) & set(Scenario.model_fields)  # routing by name is unambiguous
    with pytest.raises(InvalidInputError, match="`A`: expected it from the model"):
        SystemConfig.from_control(dc_motor(), DT, A=np.eye(3))
    with pytest.raises(InvalidInputError, match="`discretization`.*`method`"):
        SystemConfig.from_control(dc_motor(), DT, discretization="euler")
    with pytest.raises(InvalidInputError, match="`system`"):
        Scenario.from_control(dc_motor(), DT, system={"noise_var": 0.1})


# --- the fleet file ----------------------------------------------------------------------------

FLEET = """
[[systems]]
Ac = [[0.0, 1.0], [0.0, -0.5]]
Bc = [[0.0], [2.0]]
dt = 0.05
noise_var = 0.001

[[systems]]
Ac = [[0.0, 1.0], [3.0, 0.0]]
Bc = [[0.0], [1.0]]
dt = 0.05
discretization = "euler"

[[systems]]
A = [[1.0, 0.05], [0.0, 1.0]]
B = [[0.0], [0.05]]
"""


def test_a_fleet_file_gives_continuous_models_with_dt() -> None:
    sc = Scenario.from_toml(FLEET)
    first, second, third = sc.systems
    assert [s.plant for s in sc.systems] == ["linear"] * 3  # Ac, Bc make a plant linear, as A, B do
    assert first.discretization == "zoh" and second.discretization == "euler" and third.dt is None
    assert sc.dt == 0.05
    A, B = zoh_by_expm(np.array(first.Ac), np.array(first.Bc), 0.05)
    np.testing.assert_allclose(first.matrices()[0], A, rtol=0, atol=1e-12)
    np.testing.assert_allclose(first.matrices()[1], B, rtol=0, atol=1e-12)
    np.testing.assert_allclose(second.matrices()[0], np.eye(2) + 0.05 * np.array(second.Ac), rtol=0, atol=1e-15)
    again = Scenario.from_toml(sc.to_toml())
    assert again == sc and Scenario.from_json(sc.to_json()) == sc
    assert "Ac=[[0.0,1.0],[0.0,-0.5]]" in sc.describe_fleet()


def test_the_fleet_shares_one_slot_length() -> None:
    with pytest.raises(InvalidInputError, match=r"`dt` must agree: systems\[0\].dt = 0.05, systems\[1\].dt = 0.1"):
        Scenario.from_toml(FLEET.replace("dt = 0.05\ndiscretization", "dt = 0.1\ndiscretization"))


# --- bad models --------------------------------------------------------------------------------

GOOD = {"Ac": [[0.0, 1.0], [0.0, 0.0]], "Bc": [[0.0], [1.0]], "dt": 0.1}


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"Ac": [[0.0, 1.0]]}, r"`Ac` must be square, got shape \(1, 2\)"),
        ({"Ac": [[0.0, 1.0], [0.0]]}, "`Ac` must be a rectangular matrix"),
        ({"Bc": [[0.0], [1.0], [2.0]]}, r"`Bc` must have as many rows as `Ac` \(D = 2\), got shape \(3, 1\)"),
        ({"dt": None}, "needs `dt`, the slot length"),
        ({"dt": 0.0}, r"invalid `dt`: Input should be greater than 0"),
        ({"Ac": [[0.0, 1.0], [0.0, float("nan")]]}, "`Ac` must be finite"),
        ({"Bc": [[float("inf")], [1.0]]}, "`Bc` must be finite"),
        ({"Bc": None}, "give both `Ac` and `Bc`"),
        ({"A": [[1.0, 0.1], [0.0, 1.0]], "B": [[0.0], [0.1]]}, "the discrete `A`, `B` or the continuous"),
        ({"plant": "mountain_car"}, "`Ac`, `Bc` are a linear plant's"),
        ({"discretization": "gbt"}, r"invalid `discretization`: Input should be 'zoh'"),
        ({"Ac": np.eye(5).tolist(), "Bc": np.ones((5, 1)).tolist()}, r"D = 5 states: the core simulates 1 <= D <= 4"),
        ({"Bc": [[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]]}, r"N = 3 inputs: the core simulates 1 <= N <= 2"),
    ],
)
def test_a_bad_continuous_model_is_refused_by_name(change: dict, match: str) -> None:
    spec = {k: v for k, v in {**GOOD, **change}.items() if v is not None}
    with pytest.raises(InvalidInputError, match=match):
        SystemConfig(**spec)


def test_other_bad_fields_name_themselves() -> None:
    with pytest.raises(InvalidInputError, match="`discretization` is for a continuous model"):
        SystemConfig(A=[[1.0]], B=[[1.0]], discretization="zoh")
    with pytest.raises(InvalidInputError, match="`dt` is for a linear plant"):
        SystemConfig(plant="mountain_car", dt=0.1)
    with pytest.raises(InvalidInputError, match=r"D = 5 states"):
        SystemConfig(A=np.eye(5), B=np.ones((5, 1)))
    SystemConfig(A=[[1.0, 0.1], [0.0, 1.0]], B=[[0.0], [0.1]], dt=0.1)  # a discrete model's dt is recorded


@pytest.mark.parametrize(("method", "pole"), [("tustin", 20.0), ("backward_diff", 10.0)])
def test_an_implicit_method_at_its_singular_slot_is_refused(method: str, pole: float) -> None:
    """tustin and backward_diff invert I - a dt Ac: at a pole 1 / (a dt) the sampling does not exist."""
    with pytest.raises(InvalidInputError, match=rf"`discretization` = '{method}' cannot sample `Ac` at `dt` = 0.1"):
        SystemConfig(Ac=[[pole]], Bc=[[1.0]], dt=0.1, discretization=method)
    SystemConfig(Ac=[[pole]], Bc=[[1.0]], dt=0.1)  # zero-order hold samples it


def test_a_slot_too_long_for_the_plant_is_refused() -> None:
    """An inverted pendulum (unstable pole sqrt(10) per second): at dt = 10 one slot multiplies the
    state by e^31.6, beyond the norm limit; at dt = 1000 the sampling overflows. The message gives
    the slot length that would do; just inside it the model is accepted."""
    pendulum = {"Ac": [[0.0, 1.0], [10.0, 0.0]], "Bc": [[0.0], [1.0]]}
    with pytest.raises(InvalidInputError, match=r"`dt` = 10 makes the sampled plant numerically unstable.*below about"):
        SystemConfig(**pendulum, dt=10.0)
    with pytest.raises(InvalidInputError, match=r"`dt` = 1000 .*overflows float64"):
        SystemConfig(**pendulum, dt=1000.0)
    limit = np.log(NORM_LIMIT) / np.sqrt(10.0)
    SystemConfig(**pendulum, dt=0.9 * limit)
    with pytest.raises(InvalidInputError, match="spectral norm"):
        SystemConfig(**pendulum, dt=1.1 * limit)
    with pytest.raises(InvalidInputError, match=r"`A` has the spectral norm 1e\+09"):
        SystemConfig(A=[[1e9, 0.0], [0.0, 1.0]], B=[[0.0], [1.0]])


def test_bad_python_control_models_are_refused_by_name() -> None:
    with pytest.raises(InvalidInputError, match="`dt`: a continuous model needs the slot length"):
        Scenario.from_control(dc_motor())
    with pytest.raises(InvalidInputError, match="transfer function"):
        SystemConfig.from_control(control.tf([1.0], [1.0, 1.0]), DT)
    with pytest.raises(InvalidInputError, match=r"linearize it"):
        SystemConfig.from_control(control.nlsys(lambda t, x, u, p: -x, states=1, inputs=1, outputs=1), DT)
    with pytest.raises(InvalidInputError, match="D = 5 states"):
        SystemConfig.from_control(control.ss(-np.eye(5), np.ones((5, 1)), np.eye(5), np.zeros((5, 1))), DT)
    with pytest.raises(InvalidInputError, match="N = 3 inputs"):
        SystemConfig.from_control(control.ss(-np.eye(2), np.ones((2, 3)), np.eye(2), np.zeros((2, 3))), DT)
    nan = control.ss([[0.0, 1.0], [0.0, np.nan]], [[0.0], [1.0]], np.eye(2), np.zeros((2, 1)))
    with pytest.raises(InvalidInputError, match="`Ac` must be finite"):
        SystemConfig.from_control(nan, DT)
    with pytest.raises(InvalidInputError, match=r"numerically unstable"):
        SystemConfig.from_control(control.ss([[0.0, 1.0], [10.0, 0.0]], [[0.0], [1.0]], np.eye(2), 0), 10.0)
    with pytest.raises(InvalidInputError, match="timebase is unspecified"):
        SystemConfig.from_control(control.ss([[-1.0]], [[1.0]], [[1.0]], 0, dt=None), DT)
    with pytest.raises(InvalidInputError, match="`method`: expected one of zoh"):
        SystemConfig.from_control(dc_motor(), DT, method="gbt")
    for dt in (0.0, -1.0, float("nan"), True, "0.1"):
        with pytest.raises(InvalidInputError, match="`dt`"):
            SystemConfig.from_control(dc_motor(), dt)


# --- without python-control --------------------------------------------------------------------


def test_without_python_control_the_error_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "control", None)  # `import control` now raises ImportError
    for build in (
        lambda: SystemConfig(**GOOD),
        lambda: Scenario.paper(2, system=GOOD),
        lambda: Scenario.from_toml(FLEET),
        lambda: Scenario.from_control(object(), DT),
    ):
        with pytest.raises(MissingExtraError, match=r"`control` extra .*pip install 'tailwncs\[control\]'"):
            build()
    Scenario.paper(2, system={"A": [[1.0, 0.1], [0.0, 1.0]], "B": [[0.0], [0.1]]})  # discrete models need nothing


def test_import_tailwncs_needs_no_python_control() -> None:
    """python-control is imported only where a model needs it: not by ``import tailwncs`` nor by a
    scenario of discrete plants, and the package imports with it unavailable."""
    lazy = "import sys, tailwncs; tailwncs.Scenario.paper(2); assert 'control' not in sys.modules, 'imported'"
    blocked = "import sys; sys.modules['control'] = None; import tailwncs; tailwncs.Scenario.paper(2)"
    for code in (lazy, blocked):
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr


def test_sweep_stores_written_before_the_continuous_fields_keep_their_hash() -> None:
    """A discrete plant's scenario hashes as before ``Ac``, ``Bc``, ``dt``, ``discretization``, the
    cart-pole's and pendulum's parameters, ``path_loss_db``, ``fading_rho`` and ``loss_aware``
    existed (its store resumes); a continuous
    model's fields, and a path loss, a fading correlation or loss-aware pricing that is not the
    default, are hashed."""
    from tailwncs.experiments.sweep import scenario_hash

    sc = Scenario.paper(3)
    data = sc.model_dump(mode="json")
    for s in data["systems"]:
        for k in ("Ac", "Bc", "dt", "discretization", "path_loss_db"):
            del s[k]
        for k in ("gravity", "masscart", "masspole", "mass", "length", "damping"):
            del s[k]
    del data["fading_rho"], data["loss_aware"]
    assert scenario_hash(sc) == hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]
    assert scenario_hash(Scenario.paper(2, system=GOOD)) != scenario_hash(Scenario.paper(2, system={**GOOD, "dt": 0.2}))
    assert scenario_hash(sc) != scenario_hash(sc.replace(fading_rho=0.5))
    assert scenario_hash(sc) != scenario_hash(sc.replace(loss_aware=True))
    far = sc.replace(systems=[{**sc.systems[0].model_dump(), "path_loss_db": 3.0}] * 3)
    assert scenario_hash(sc) != scenario_hash(far)
