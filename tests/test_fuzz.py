"""Fuzz tests (issue 11, item 6): hostile but fair arguments to every kernel, to ``Scenario`` fields,
to method and policy dicts and ``simulate``'s arguments, and to the loaders. Each call must give a
:class:`tailwncs.TailwncsError` (never :class:`tailwncs.InternalError`, the panic guard) or a valid
result: never another exception type, a panic, an abort or a hang.

Each fuzz target runs in a child process under a 4 GiB address-space cap (``RLIMIT_AS``) and a
timeout, so that an abort or a runaway allocation fails the test instead of killing pytest; the
child runs hypothesis with a fixed seed (``derandomize=True``) and a bounded number of examples,
and a failure reports hypothesis' falsifying example from the child's stderr.
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import tailwncs
from tailwncs import InternalError, Scenario, TailwncsError
from tailwncs import kernels as K
from tailwncs.policy import from_json, load_policy
from tailwncs.sim import METHODS, PREDICTORS, SCHEDULERS, Result

#: Address-space cap of a child: far above what any valid example needs, far below the machine.
ADDRESS_CAP = 4 * 2**30
#: Wall-clock cap of a child; a hang fails the test.
CHILD_TIMEOUT = 240

# --- the contract ------------------------------------------------------------------------------------


def _valid_value(v: Any) -> bool:
    if isinstance(v, (bool, int, float, np.floating, np.integer)):
        return True
    if isinstance(v, np.ndarray):
        return v.dtype.kind in "fiub"
    if isinstance(v, (tuple, list)):
        return all(_valid_value(x) for x in v)
    return False


def check(call: Callable[[], Any], valid: Callable[[Any], bool] = _valid_value) -> Any:
    """Calls ``call``: a TailwncsError other than InternalError passes, a result must be ``valid``;
    anything else (another exception type, a panic surfacing as a BaseException) fails with its
    type and message, for hypothesis to shrink and report."""
    try:
        out = call()
    except InternalError as exc:
        raise AssertionError(f"InternalError (a panic in the core): {exc}") from exc
    except TailwncsError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg, f"{type(exc).__name__} without a one-line message: {msg!r}"
        return None
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as exc:  # the point: nothing else may escape
        raise AssertionError(f"untyped {type(exc).__module__}.{type(exc).__name__}: {exc}") from exc
    assert valid(out), f"invalid result {out!r:.200}"
    return out


# --- strategies ----------------------------------------------------------------------------------------


def mostly(good: st.SearchStrategy[Any], other: st.SearchStrategy[Any], tenths: int = 2) -> st.SearchStrategy[Any]:
    """``other`` in about ``tenths`` of ten draws, else ``good`` (``st.one_of`` would weigh its
    branches equally, and merges repeated or nested ones)."""
    return st.integers(0, 9).flatmap(lambda i: other if i < tenths else good)


NICE = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
EXTREME = st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e300, -1e300, 1.7e308, math.nan, math.inf, -math.inf])
FLOATS = mostly(NICE, st.one_of(EXTREME, st.floats(allow_nan=True, allow_infinity=True)), 4)
POSITIVE = st.one_of(st.floats(0.01, 10.0), FLOATS)
HOSTILE: st.SearchStrategy[Any] = st.one_of(
    st.booleans(),
    st.text(max_size=4),
    st.sampled_from(["3", "1e3", "nan", " 1", "0x10"]),
    st.binary(max_size=4),
    st.complex_numbers(max_magnitude=10),
    st.none(),
    st.integers(-(2**70), 2**70),
    st.lists(st.one_of(NICE, st.booleans(), st.text(max_size=2)), max_size=4),
    st.just([[1.0], [1.0, 2.0]]),
    st.dictionaries(st.text(max_size=3), NICE, max_size=2),
    st.just(np.ones(3, dtype=complex)),
    st.just(np.array(["1", "2"])),
    st.just(np.zeros((2, 2), dtype=bool)),
    st.just(np.array([1.0, None], dtype=object)),
    st.just(np.zeros((0,))),
    st.just(np.zeros((2, 0))),
).map(lambda v: v)  # mapped: one branch where it appears in another one_of (not flattened into it)


def arrays(shape: tuple[int, ...], elements: st.SearchStrategy[float] = FLOATS) -> st.SearchStrategy[np.ndarray]:
    n = math.prod(shape)
    return st.lists(elements, min_size=n, max_size=n).map(lambda v: np.array(v, dtype=np.float64).reshape(shape))


@st.composite
def good_array(draw: st.DrawFn, shape: tuple[int, ...], elements: st.SearchStrategy[float] = NICE) -> Any:
    """An array of ``shape``, as float64, a nested list, Fortran-ordered, float32 or rounded to ints."""
    a = draw(arrays(shape, elements))
    form = draw(st.integers(0, 5))
    if form == 1:
        return a.tolist()
    if form == 2 and a.ndim >= 2:
        return np.asfortranarray(a)
    if form == 3:
        with np.errstate(over="ignore"):
            return a.astype(np.float32)
    if form == 4 and np.all(np.isfinite(a)):
        return np.round(a).astype(np.int64)
    return a


@st.composite
def bad_array(draw: st.DrawFn, shape: tuple[int, ...]) -> Any:
    """Extreme values, another shape, or a hostile value."""
    kind = draw(st.integers(0, 2))
    if kind == 0:
        return draw(arrays(shape, FLOATS))
    if kind == 1:
        other = tuple(draw(st.lists(st.integers(0, 4), min_size=0, max_size=3)))
        return draw(arrays(other, FLOATS))
    return draw(HOSTILE)


def arg(shape: tuple[int, ...], elements: st.SearchStrategy[float] = NICE) -> st.SearchStrategy[Any]:
    """Mostly an array of ``shape``; sometimes anything else."""
    good = good_array(shape, elements)
    return mostly(good, bad_array(shape))


@st.composite
def spd(draw: st.DrawFn, d: int) -> np.ndarray:
    m = draw(arrays((d, d), NICE))
    return m @ m.T + 0.1 * np.eye(d)


def matrix_arg(d: int) -> st.SearchStrategy[Any]:
    """A symmetric positive definite matrix, often (the kernels' covariance arguments)."""
    return st.one_of(spd(d), arg((d, d)))


class Slot:
    """One argument: a plausible strategy and a bad one."""

    def __init__(self, good: st.SearchStrategy[Any], bad: st.SearchStrategy[Any] | None = None) -> None:
        self.good, self.bad = good, bad if bad is not None else st.one_of(EXTREME, st.floats(), HOSTILE)


def A(shape: tuple[int, ...], elements: st.SearchStrategy[float] = NICE) -> Slot:
    return Slot(good_array(shape, elements), bad_array(shape))


def S(elements: st.SearchStrategy[float] = NICE) -> Slot:
    return Slot(mostly(elements, st.integers(1, 3)))


def COV(d: int) -> Slot:
    return Slot(spd(d), st.one_of(arrays((d, d), FLOATS), bad_array((d, d))))


def NAME(*names: str) -> Slot:
    return Slot(st.sampled_from(names), st.one_of(st.sampled_from(["x", "", names[0].upper()]), HOSTILE))


POS = st.floats(0.05, 10.0)
UNIT = st.floats(0.0, 1.0)
DIMS = st.integers(1, 3)


@st.composite
def kernel_call(draw: st.DrawFn) -> tuple[str, Callable[[], Any]]:
    """One kernel with plausible arguments (consistent dimensions), none to two of them replaced by
    bad ones (extreme values, other shapes, other types)."""
    d, n, r, m = draw(DIMS), draw(DIMS), draw(st.integers(1, 4)), draw(st.integers(1, 8))
    b = 3  # a batch
    name = draw(st.sampled_from(sorted(K.__all__)))
    batch = draw(st.booleans())
    slots: list[Slot]
    if name == "mmse":
        slots = [A((b, r, d) if batch else (r, d)), COV(d), S(POS), S(POS)]
    elif name == "periodic_kernel":
        slots = [A((m,)), A((draw(st.integers(0, 8)),)), S(POS), S(POS), S(POS)]
    elif name == "gpr_predict":
        t = (b, m) if batch else (m,)
        ts = Slot(arrays(t, st.floats(0, 20)).map(lambda a: np.sort(a) + np.arange(a.shape[-1])), bad_array(t))
        slots = [ts, A((*t, d)), A((b,)) if batch else S(), S(POS), S(POS), S(POS), S(POS)]
    elif name in ("gpr_log_marginal_likelihood", "gpr_log_marginal_likelihood_grad"):
        slots = [A((m,)), A((m,)), S(POS), S(POS), S(POS), S(POS)]
    elif name == "gpr_fit_ml":
        bounds = Slot(st.tuples(st.floats(1e-3, 1.0), st.floats(1.0, 1e3)), HOSTILE)
        starts = A((draw(st.integers(0, 3)), 2), UNIT)
        slots = [A((m,)), A((m,)), NAME("rbf", "periodic"), S(POS), S(POS), S(POS), S(POS), bounds, bounds, starts]
    elif name in ("dare", "lqr_gain"):
        slots = [A((d, d)), A((d, n)), COV(d), COV(n)]
    elif name == "dlyap":
        slots = [A((d, d), st.floats(-0.5 / d, 0.5 / d)), COV(d)]
    elif name == "fit_gain":
        slots = [A((m + d, d)), A((m + d, n))]
    elif name == "upsilon_gamma":
        x = A((b, d) if batch else (d,))
        slots = [A((d, d)), A((d, n)), A((n, d)), COV(d), x, COV(d), COV(d), COV(d), S(st.floats(0.01, 1.0))]
    elif name == "g_l":
        slots = [S(), S()]
    elif name in ("arima_fit", "arima_forecast"):
        bad_order = st.one_of(st.tuples(*(st.integers(-1, 10**6),) * 3), HOSTILE)
        order = Slot(st.tuples(*(st.integers(0, 2),) * 3), bad_order)
        p = draw(st.integers(0, 3))
        slots = [A((draw(st.integers(8, 40)),)), order, Slot(st.none(), A((p,)).good)]
    elif name in ("dbm_to_mw", "mw_to_dbm", "db_to_linear"):
        slots = [S(st.floats(-300, 300)) if name == "db_to_linear" or not batch else A((m,))]
    elif name == "channel_from_normals":
        kind = draw(st.sampled_from(["complex", "real"]))
        slots = [NAME(kind), A(((2 if kind == "complex" else 1) * d * d,)), A((d, d))]
    elif name == "snr":
        slots = [S(POS), S(POS), S(POS), S(POS)]
    elif name == "transmit_power":
        slots = [NAME("fixed", "inversion"), S(POS), S(POS), S(POS), S(POS), S(POS), S(POS)]
    elif name == "round_robin":
        slots = [Slot(st.integers(0, 50), st.one_of(st.integers(-(2**70), 2**70), HOSTILE)) for _ in range(2)]
    elif name == "control_aware_step":
        eligible = Slot(st.lists(st.booleans(), min_size=m, max_size=m), HOSTILE)
        slots = [A((m, 3), POS), A((m,), POS), A((m,), UNIT), eligible, A((m,), UNIT), S(POS), S(POS), S(POS)]
        slots.append(S(st.floats(1.0, 1e3)))
    elif name == "voi_value":
        horizon = Slot(st.integers(1, 20), st.one_of(st.integers(-(2**70), 2**70), HOSTILE))
        slots = [A((d, d)), A((d, n)), A((n, d)), COV(d), COV(n), COV(d), A((d,), UNIT), A((d,))]
        slots += [COV(d), COV(d), horizon]
    else:  # pragma: no cover - a kernel added without a strategy
        raise AssertionError(f"no strategy for kernels.{name}")
    nbad = min(len(slots), draw(st.sampled_from([0, 0, 1, 1, 2])))
    bad = draw(st.lists(st.integers(0, len(slots) - 1), min_size=nbad, max_size=nbad, unique=True))
    args = [draw(slot.bad if i in bad else slot.good) for i, slot in enumerate(slots)]
    fn = getattr(K, name)
    return name, lambda: fn(*args)


# --- Scenario fields, method and policy dicts, simulate's arguments ---------------------------------------

SCENARIO_FIELDS = sorted(set(Scenario.model_fields) - {"systems"})
SYSTEM_FIELDS = sorted(tailwncs.SystemConfig.model_fields)
CHOICES = {
    "plant": ["linear", "mountain_car", "cart_pole", "pendulum"],
    "tail": ["any", "position", "directional"],
    "channel": ["complex", "real"],
    "power": ["fixed", "inversion"],
    "gpr_kernel": ["periodic", "rbf"],
    "gpr_data": ["receptions", "series"],
    "gpr_hyper": ["fixed", "per-slot"],
    "gpr_target": ["state", "residual"],
    "arima_data": ["series", "as_published"],
    "receiver": ["mmse", "as_published"],
    "last_system_bound": [False, True],
    "loss_aware": [False, True],
    "tail_policy": ["tail", "classic", "lqr", "zero", "authors_tail", "tail_stale21", "tail_mc", "tail_age"],
    "classic_policy": ["tail", "classic", "lqr", "zero", "authors_classic", "classic_mc"],
    "aware_policy": ["tail_age", "tail_rr", "tail", "lqr", "zero"],
}


def good_field(name: str, default: Any) -> st.SearchStrategy[Any]:
    """A plausible value of a field: its own type, near its default."""
    if name in CHOICES:
        return st.sampled_from(CHOICES[name])
    if name in ("A", "W", "Q", "omega", "S"):
        return st.one_of(spd(2), good_array((2, 2))) if name != "A" else good_array((2, 2), st.floats(-1.2, 1.2))
    if name == "B":
        return good_array((2, 1))
    if name == "Y":
        return st.one_of(st.just([[1.0]]), spd(1))
    if name in ("eta", "x0"):
        return good_array((2,), st.floats(0, 2) if name == "eta" else NICE)
    if name == "arima_order":
        return st.tuples(*(st.integers(0, 2),) * 3)
    if name.endswith("_bounds"):
        return st.tuples(st.floats(1e-4, 1.0), st.floats(1.0, 1e4))
    if name in ("p_dbm", "p_max_dbm", "gamma0_db"):
        return st.floats(-20.0, 40.0)
    if name == "channels":
        return st.integers(1, 4)
    if name == "fading_rho":
        return st.one_of(st.just(0.0), st.floats(0.0, 0.999))
    if name == "path_loss_db":
        return st.floats(-10.0, 200.0)  # up to every packet lost
    if default is None:  # an optional number (dpp_aoi_budget)
        return st.one_of(st.none(), st.floats(0.5, 30.0), st.integers(1, 30))
    if isinstance(default, int):
        return st.integers(max(0, default - 3), default + 3)
    return st.one_of(st.just(default), st.floats(0.5, 2.0).map(lambda f: default * f), st.integers(1, 3))


def bad_field(name: str, default: Any) -> st.SearchStrategy[Any]:
    """A value out of a field's domain or of another type."""
    if isinstance(default, str):
        return st.one_of(st.sampled_from(["bogus", "", "TAIL", "x.json"]), HOSTILE)
    if isinstance(default, tuple) or name in ("A", "B", "W", "Q", "Y", "omega", "S", "eta", "x0"):
        shape = (
            (1, 1)
            if name == "Y"
            else (2, 1)
            if name == "B"
            else (2,)
            if default is None and name in ("eta", "x0")
            else (2, 2)
        )
        return st.one_of(bad_array(shape), st.tuples(*(st.integers(-1, 10**5),) * 3), st.tuples(FLOATS, FLOATS))
    if isinstance(default, int):
        return st.one_of(st.integers(-(2**70), 2**70), st.sampled_from([-1, 0, 10**9]), FLOATS, HOSTILE)
    return st.one_of(FLOATS, st.floats(-1e5, 1e5), st.sampled_from([-3001.0, 3000.0, 4000.0, 1e5]), HOSTILE)


@st.composite
def corrupted(draw: st.DrawFn, good: dict[Any, st.SearchStrategy[Any]], bad: dict[Any, st.SearchStrategy[Any]]) -> dict:
    """The ``good`` values, with none to two of them replaced by their ``bad`` ones."""
    keys = list(good)
    nbad = min(len(keys), draw(st.sampled_from([0, 0, 0, 1, 1, 2])))
    wrong = set(draw(st.lists(st.sampled_from(keys), min_size=nbad, max_size=nbad, unique=True))) if keys else set()
    return {k: draw(bad[k] if k in wrong else good[k]) for k in keys}


@st.composite
def scenario_kwargs(draw: st.DrawFn) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    m = draw(mostly(st.integers(1, 3), st.one_of(HOSTILE, st.sampled_from([0, -1, 10_001]))))
    names = draw(st.lists(st.sampled_from(SCENARIO_FIELDS), max_size=4, unique=True))
    defaults = {n: Scenario.model_fields[n].default for n in names}
    fields = draw(
        corrupted({n: good_field(n, v) for n, v in defaults.items()}, {n: bad_field(n, v) for n, v in defaults.items()})
    )
    names = draw(st.lists(st.sampled_from(SYSTEM_FIELDS), max_size=3, unique=True))
    if "A" in names or "B" in names:
        names = sorted({*names, "A", "B"})
    defaults = {n: tailwncs.SystemConfig.model_fields[n].default for n in names}
    system = draw(
        corrupted({n: good_field(n, v) for n, v in defaults.items()}, {n: bad_field(n, v) for n, v in defaults.items()})
    )
    return m, fields, system


POLICY_KIND = st.sampled_from(["zero", "linear", "gaussian", "mlp"])


@st.composite
def policy_dict(draw: st.DrawFn) -> Any:
    """A policy spec for D = 2, N = 1, none to two of its parts corrupted."""
    kind = draw(POLICY_KIND)
    good: dict[Any, st.SearchStrategy[Any]] = {"kind": st.just(kind)}
    bad: dict[Any, st.SearchStrategy[Any]] = {"kind": st.one_of(st.sampled_from(["ddpg", "", "LINEAR"]), HOSTILE)}
    if kind == "linear":
        good["K"], bad["K"] = good_array((1, 2)), bad_array((1, 2))
    if kind == "gaussian":
        for key in ("mean", "std"):
            good[key], bad[key] = good_array((1, 2)), bad_array((1, 2))
    if kind == "mlp":
        widths = [2, *draw(st.lists(st.integers(1, 4), max_size=2)), 1]
        layers = st.tuples(
            *(
                st.fixed_dictionaries({"weight": good_array((o, i)), "bias": good_array((o,))})
                for i, o in zip(widths, widths[1:], strict=False)
            )
        ).map(list)
        bad_layers = st.one_of(
            st.lists(st.fixed_dictionaries({"weight": bad_array((1, 2)), "bias": bad_array((1,))}), max_size=2),
            st.lists(
                st.dictionaries(st.sampled_from(["weight", "bias", "w"]), good_array((1, 2)), max_size=3), max_size=2
            ),
            HOSTILE,
        )
        good["layers"], bad["layers"] = layers, bad_layers
        for key, g, b in (
            ("activation", st.sampled_from(["tanh", "relu", "identity"]), st.one_of(st.just("sigmoid"), HOSTILE)),
            ("squash", st.booleans(), HOSTILE),
            ("out_scale", good_array((1,)), bad_array((1,))),
            ("out_offset", good_array((1,)), bad_array((1,))),
        ):
            if draw(st.booleans()):
                good[key], bad[key] = g, b
    if draw(st.integers(0, 9)) == 5:
        extra = draw(st.one_of(st.text(max_size=3), st.integers()))
        good[extra] = bad[extra] = st.just(1)
    return draw(corrupted(good, bad))


@st.composite
def method_arg(draw: st.DrawFn) -> Any:
    kind = draw(st.integers(0, 4))
    if kind == 0:
        return draw(mostly(st.sampled_from(sorted(METHODS)), HOSTILE, 3))
    good = {
        "scheduler": st.sampled_from(SCHEDULERS),
        "predictor": st.sampled_from(PREDICTORS),
        "policy": st.one_of(st.sampled_from(["tail", "classic", "lqr", "zero", "authors_tail"]), policy_dict()),
    }
    bad = {k: st.one_of(st.sampled_from(["bogus", "x.json"]), HOSTILE) for k in good}
    if draw(st.booleans()):
        good["name"], bad["name"] = st.text(max_size=4), HOSTILE
    out: dict[Any, Any] = draw(corrupted(good, bad))
    if draw(st.integers(0, 6)) == 3:  # a key missing or extra
        key = draw(st.sampled_from(["scheduler", "predictor", "policy", "name", "extra", 3]))
        if key in out:
            del out[key]
        else:
            out[key] = "x"
    return out


@st.composite
def simulate_kwargs(draw: st.DrawFn) -> dict[str, Any]:
    """simulate's arguments: small sizes, or far beyond the limits (refused at once), never
    large-but-valid (slow); none to two of them corrupted."""
    good = {
        "runs": st.integers(1, 3),
        "horizon": st.integers(1, 12),
        "seed": st.integers(0, 2**64 - 1),
        "trajectories": st.one_of(st.booleans(), st.lists(st.integers(0, 2), max_size=2, unique=True)),
        "threads": st.integers(0, 2),
        "run_offset": st.integers(0, 3),
        "injected": st.sampled_from([None, None, "correct"]),
    }
    huge = st.sampled_from([-1, 0, 2**40, 2**62, 2**64])
    bad = {
        "runs": st.one_of(huge, HOSTILE),
        "horizon": st.one_of(huge, HOSTILE),
        "seed": st.one_of(st.sampled_from([-1, 2**64, 2**70]), HOSTILE),
        "trajectories": st.one_of(st.lists(st.integers(-2, 8), max_size=3), HOSTILE),
        "threads": st.one_of(st.sampled_from([-1, 10**6, 2**64]), HOSTILE),
        "run_offset": st.one_of(st.sampled_from([-1, 2**63, 2**64]), HOSTILE),
        "injected": st.one_of(st.just({}), st.just("wrong shape"), HOSTILE),
    }
    kw = draw(corrupted(good, bad))
    off = kw["run_offset"]
    if type(off) is int and 0 < off < 2**62 and isinstance(kw["trajectories"], list):
        # valid run indices lie in run_offset .. run_offset + runs - 1
        kw["trajectories"] = [t + off if type(t) is int else t for t in kw["trajectories"]]
    return kw


def _valid_result(res: Any, m: int | None = None) -> bool:
    if not isinstance(res, Result):
        return False
    arrays_ = (res.stability_cost, res.control_cost, res.comm_cost, res.aoi, res.power)
    return all(a.shape == (res.runs, res.num_systems) for a in arrays_) and (m is None or res.num_systems == m)


def _simulate(scenario: Scenario, method: Any, kw: dict[str, Any]) -> Any:
    inj = kw.get("injected")
    if isinstance(inj, str):  # "correct" draws, or draws of the wrong shape, for small sizes
        from tailwncs.reference.sim import make_injected

        runs, horizon = kw["runs"], kw["horizon"]
        if not (type(runs) is int and type(horizon) is int and 0 < runs * horizon <= 100):
            return None
        draws = make_injected(scenario, runs, horizon, 0)
        if inj != "correct":
            draws["plant"] = draws["plant"][:, :, :, :1]
        kw = dict(kw, injected=draws)
    return tailwncs.simulate(scenario, method, **kw)


# --- the fuzz targets (run in the child process) --------------------------------------------------------

SETTINGS = settings(
    derandomize=True,
    deadline=None,
    database=None,
    print_blob=False,
    suppress_health_check=list(HealthCheck),
)


def fuzz_kernels(max_examples: int) -> None:
    @settings(SETTINGS, max_examples=max_examples)
    @given(kernel_call())
    def run(case: tuple[str, Callable[[], Any]]) -> None:
        check(case[1])

    run()


def fuzz_scenario(max_examples: int) -> None:
    @settings(SETTINGS, max_examples=max_examples)
    @given(scenario_kwargs(), st.sampled_from(["V1", "V2", "V4", "Full", "Full+", "V1+K", "V1+A"]), st.integers(1, 8))
    def run(case: tuple[Any, dict, dict], method: str, horizon: int) -> None:
        m, fields, system = case
        sc = check(lambda: Scenario.paper(m, system=system, **fields), lambda v: isinstance(v, Scenario))
        if sc is None:
            return
        back = check(lambda: Scenario.from_toml(sc.to_toml()), lambda v: isinstance(v, Scenario))
        assert back == sc, "the TOML round trip changed the scenario"
        if sc.num_systems <= 3:
            check(lambda: tailwncs.simulate(sc, method, runs=1, horizon=horizon, seed=0), _valid_result)

    run()


def fuzz_simulate(max_examples: int) -> None:
    scenarios = [
        Scenario.paper(2, plant="linear"),
        Scenario.paper(2, system={"plant": "mountain_car"}),
        Scenario.authors(2),
    ]

    @settings(SETTINGS, max_examples=max_examples)
    @given(st.sampled_from(scenarios), method_arg(), simulate_kwargs())
    def run(scenario: Scenario, method: Any, kw: dict[str, Any]) -> None:
        check(lambda: _simulate(scenario, method, kw), lambda v: v is None or _valid_result(v, m=2))

    run()


def fuzz_policies(max_examples: int) -> None:
    import json
    import tempfile

    tmp = Path(tempfile.mkdtemp())

    @settings(SETTINGS, max_examples=max_examples)
    @given(policy_dict(), st.integers(0, 3), st.binary(max_size=40))
    def run(spec: Any, how: int, noise: bytes) -> None:
        def to_text(v: Any) -> Any:
            if isinstance(v, np.ndarray):
                return to_text(v.tolist())
            if isinstance(v, dict):
                return {str(k): to_text(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [to_text(x) for x in v]
            if isinstance(v, (bytes, complex)):
                return repr(v)
            return v

        text = json.dumps(to_text(spec))
        if how == 1:
            text = text[: len(text) // 2]  # truncated
        path = tmp / "p.json"
        path.write_bytes(noise if how == 2 else text.encode())
        check(lambda: load_policy(path), lambda v: isinstance(v, dict) and "kind" in v)
        check(lambda: from_json(text), lambda v: isinstance(v, dict) and "kind" in v)

    run()


def fuzz_toml(max_examples: int) -> None:
    import tempfile

    tmp = Path(tempfile.mkdtemp())
    lines = st.sampled_from(
        [
            "num_systems = 2",
            "num_systems = 2.0",
            "v = 3",
            'v = "3"',
            "v = true",
            "zeta = 1979-05-27",
            "gamma0_db = 4000",
            "arima_order = [1.7, 0, 1]",
            "arima_order = [1, 0]",
            "gpr_amp_bounds = [1, 'x']",
            "[system]",
            "[[systems]]",
            "alpha = 0.004",
            "A = [[1, 0], [0, 1]]",
            "B = [[1], [true]]",
            "x0 = [1, 2, 3]",
            "plant = 'mountain_car'",
            "system = 3",
            "= 3",
            "[scenario]",
        ]
    )

    @settings(SETTINGS, max_examples=max_examples)
    @given(st.lists(lines, max_size=6), st.binary(max_size=30), st.booleans())
    def run(text_lines: list[str], noise: bytes, binary: bool) -> None:
        path = tmp / "s.toml"
        path.write_bytes(noise if binary else "\n".join(text_lines).encode())
        check(lambda: Scenario.from_toml(path), lambda v: isinstance(v, Scenario))

    run()


def fuzz_selftest(max_examples: int) -> None:
    """A target that must fail: an untyped exception (proves the harness reports failures)."""

    @settings(SETTINGS, max_examples=max_examples)
    @given(st.integers(0, 10))
    def run(i: int) -> None:
        check(lambda: K.round_robin(i, 3) if i < 7 else {}["not a TailwncsError"])

    run()


#: Each target and its number of examples (about 30 s for all on 2 idle cores).
TARGETS = {
    "kernels": (fuzz_kernels, 3000),
    "scenario": (fuzz_scenario, 1000),
    "simulate": (fuzz_simulate, 800),
    "policies": (fuzz_policies, 1000),
    "toml": (fuzz_toml, 600),
    "selftest": (fuzz_selftest, 20),
}

CHILD = f"""
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({ADDRESS_CAP}, {ADDRESS_CAP}))
sys.path.insert(0, {str(Path(__file__).parent)!r})
import warnings
import test_fuzz
warnings.simplefilter("error")  # a warning (ComplexWarning, RuntimeWarning) is a failure too
# ... but the one tailwncs gives on purpose: a named policy trained on another plant runs, warned.
from tailwncs.errors import PlantMismatchWarning
warnings.simplefilter("ignore", PlantMismatchWarning)
target, n = sys.argv[1], int(sys.argv[2])
if target == "abort":
    import os
    os.abort()
if target == "allocate":
    import numpy as np
    np.ones((1 << 30,))  # 8 GiB: over the cap, a MemoryError in the child, not a dead pytest
test_fuzz.TARGETS[target][0](n)
print("ok", target, n)
"""


def run_child(target: str, max_examples: int) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", CHILD, target, str(max_examples)],
        capture_output=True,
        text=True,
        timeout=CHILD_TIMEOUT,
        cwd=Path(__file__).parent,
    )


# --- the tests --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("target", [t for t in TARGETS if t != "selftest"])
def test_fuzz(target: str) -> None:
    _, n = TARGETS[target]
    r = run_child(target, n)
    assert r.returncode == 0, (
        f"fuzz target {target!r} failed (exit status {r.returncode}; a negative status is a signal, "
        f"-6 an abort):\n{r.stderr[-6000:]}"
    )
    assert f"ok {target} {n}" in r.stdout


def test_the_harness_reports_failures() -> None:
    r = run_child("selftest", TARGETS["selftest"][1])
    assert r.returncode == 1
    assert "untyped builtins.KeyError" in r.stderr, r.stderr[-3000:]
    assert "Failing test case" in r.stderr or "Falsifying example" in r.stderr, r.stderr[-3000:]
    r = run_child("abort", 0)
    assert r.returncode == -6  # SIGABRT, reported, and pytest lives on
    r = run_child("allocate", 0)
    assert r.returncode == 1 and "MemoryError" in r.stderr, r.stderr[-3000:]
