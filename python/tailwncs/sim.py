"""``tailwncs.simulate``: the whole WNCS loop in the Rust core, one call per simulation.

The Python side only assembles the scenario into arrays (once), and summarizes the results.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from . import _tailcore
from ._convert import describe, f64, to_wire
from .errors import InvalidInputError, PlantMismatchWarning, UnknownComponentError
from .names import AGE_BINS, MEMORY_LIMIT_BYTES, PLANT_SLOT_LIMIT, PREDICTORS, SCHEDULERS, SHADOW_LIMIT
from .policy import (
    NAMED_POLICIES,
    ROLE_FIELDS,
    ROLE_POLICIES,
    PolicySpec,
    concrete_role,
    from_dict,
    load_policy_shared,
    lqr_policy,
    shipped_policy_path,
    trained_plant,
    zero_policy,
)
from .scenario import Scenario, SystemConfig

METRICS = ("total_cost", "comm_cost", "stability_cost", "control_cost", "aoi", "power")


@dataclass(frozen=True)
class Method:
    """A combination of scheduler, predictor and policy (a Table I variant or any other)."""

    #: A scheduler name, or ``{"kind": "learned", "path": ...}`` (a scorer JSON of
    #: ``tailwncs train-scheduler``; "learned" alone is the shipped one).
    scheduler: str | Mapping[str, Any]
    predictor: str
    policy: str | PolicySpec
    name: str = ""

    def __post_init__(self) -> None:
        if isinstance(self.scheduler, Mapping):
            learned_scheduler_net(self.scheduler)  # validates the dict and the file
        for key in ("predictor", "name") if isinstance(self.scheduler, Mapping) else ("scheduler", "predictor", "name"):
            if not isinstance(getattr(self, key), str):
                raise InvalidInputError(f"invalid `{key}`: expected a str, got {describe(getattr(self, key))}")
        if not isinstance(self.policy, (str, Mapping)):
            raise InvalidInputError(
                f"invalid `policy`: expected a policy name, a policy .json path or a policy dict, "
                f"got {describe(self.policy)}"
            )
        if isinstance(self.scheduler, str) and self.scheduler not in SCHEDULERS:
            raise UnknownComponentError(
                f"invalid `scheduler`: expected one of {', '.join(SCHEDULERS)}, got {self.scheduler!r}"
            )
        if self.predictor not in PREDICTORS:
            raise UnknownComponentError(
                f"invalid `predictor`: expected one of {', '.join(PREDICTORS)}, got {self.predictor!r}"
            )
        if isinstance(self.policy, str) and self.policy not in NAMED_POLICIES and not self.policy.endswith(".json"):
            raise UnknownComponentError(
                f"invalid `policy`: expected one of {', '.join(NAMED_POLICIES)} or a policy .json path, "
                f"got {self.policy!r}"
            )

    @property
    def label(self) -> str:
        if self.name:
            return self.name
        pol = self.policy if isinstance(self.policy, str) else self.policy.get("kind", "custom")
        return f"{self.scheduler_kind}+{self.predictor}+{pol}"

    @property
    def scheduler_kind(self) -> str:
        """The scheduler's name (``learned`` for a scorer dict)."""
        return self.scheduler if isinstance(self.scheduler, str) else "learned"


# Table I of the paper.
METHODS: dict[str, Method] = {
    "V1": Method("round_robin", "none", "tail", "V1"),
    "V2": Method("round_robin", "arima", "tail", "V2"),
    "V3": Method("round_robin", "arima", "classic", "V3"),
    "V4": Method("control_aware", "gpr", "classic", "V4"),
    "Full": Method("control_aware", "gpr", "tail", "Full"),
}
# Beyond the paper: action-aware prediction (the GP corrects the model rollout), the model
# predictor with round robin, and with it the age-aware policy trained on what that controller
# sees (issue 18).
EXTRA_METHODS: dict[str, Method] = {
    "Full+": Method("control_aware", "gpr_residual", "tail", "Full+"),
    "V1+K": Method("round_robin", "kalman", "tail", "V1+K"),
    "V1+A": Method("round_robin", "kalman", "aware", "V1+A"),
    # The co-design re-chosen for robustness (issue 30): the opportunistic rule (the Whittle index
    # times this slot's channel power gain) with the plant's own map as predictor and the
    # load-gated policy role (the age-blind tail policy on a fleet of load M / C <= 5, the
    # age-aware one beyond), the design of least worst ratio to the per-point best over the
    # shipped family's 12 training fleets and the paper's setting at M = 3, 6, 12, 21, on seed 1
    # (8 runs per point), among every scheduler x {none, kalman, ekf} x {tail, aware, gated} and
    # the gate's load 0-8: 1.082x there (fleet d1_1, M = 14, C = 1). With the age-aware policy at
    # every load it was 1.122x (the paper's M = 3, where ages stay within three slots). Issue 19's
    # voi + kalman + aware, chosen on the mountain car and fleet3 alone, costs 4e6x the best on a
    # held-out fleet (the linearized rollout leaves the plant at long ages).
    "CoDesign": Method("opportunistic", "ekf", "gated", "CoDesign"),
}
METHODS.update(EXTRA_METHODS)


#: The keys of a method dict: required, and optional.
METHOD_KEYS = ("scheduler", "predictor", "policy")
METHOD_OPTIONAL_KEYS = ("name",)


def resolve_method(method: str | Method | dict[str, Any]) -> Method:
    """A preset name (V1..V4, Full, ...), ``"scheduler+predictor+policy"`` (an unnamed
    :class:`Method`'s label, e.g. ``"voi+kalman+aware"``; a scorer ``.json`` file as the scheduler
    is the learned rule with that scorer), a :class:`Method`, or a dict of its
    fields (``scheduler``, ``predictor``, ``policy`` and optionally ``name``; a missing or unknown
    key is an error)."""
    if isinstance(method, Method):
        return method
    if isinstance(method, Mapping):
        missing = [k for k in METHOD_KEYS if k not in method]
        extra = sorted(str(k) for k in method if k not in METHOD_KEYS + METHOD_OPTIONAL_KEYS)
        if missing or extra:
            problems = ([f"missing {missing}"] if missing else []) + ([f"unknown {extra}"] if extra else [])
            raise InvalidInputError(
                f"invalid `method`: expected a dict with the keys {list(METHOD_KEYS)} (and optionally "
                f"'name'), got {' and '.join(problems)}"
            )
        assert {f.name for f in fields(Method)} == set(METHOD_KEYS + METHOD_OPTIONAL_KEYS)
        return Method(**{str(k): v for k, v in method.items()})
    if isinstance(method, str) and method in METHODS:
        return METHODS[method]
    if isinstance(method, str) and method.endswith(".json") and Path(method).is_file():
        # A method file (`tailwncs design`'s recommended.json): the dict of its fields.
        try:
            data = json.loads(Path(method).read_text())
        except (OSError, ValueError) as exc:
            raise InvalidInputError(f"invalid `method`: cannot read the method file {method!r} ({exc})") from None
        if not isinstance(data, Mapping):
            raise InvalidInputError(f"invalid `method`: expected a JSON object in {method!r}, got {describe(data)}")
        return resolve_method(data)
    if isinstance(method, str) and method.count("+") >= 2:
        # The label of an unnamed Method: how a sweep names a design that is no preset. The policy
        # comes last and keeps any further "+" (a .json path may hold one).
        scheduler, predictor, policy = method.split("+", 2)
        if scheduler.endswith(".json"):
            # A scorer file of `tailwncs train-scheduler` in the scheduler's place: the learned rule with it.
            return Method({"kind": "learned", "path": scheduler}, predictor, policy)
        return Method(scheduler, predictor, policy)
    raise UnknownComponentError(
        f"invalid `method`: expected one of {', '.join(METHODS)}, 'scheduler+predictor+policy' or a Method, "
        f"got {describe(method)}"
    )


#: The shipped learned scheduler (``tailwncs train-scheduler``).
SHIPPED_SCHEDULER = "scheduler"


def learned_scheduler_net(scheduler: str | Mapping[str, Any]) -> dict[str, Any]:
    """The scorer network of a ``learned`` scheduler: the shipped one for ``"learned"``, else
    ``{"kind": "learned", "path": <scorer .json>}`` or ``{"kind": "learned", "net": <scorer dict>}``."""
    if isinstance(scheduler, str):
        if scheduler != "learned":
            raise InvalidInputError(f"invalid `scheduler`: {scheduler!r} has no scorer network")
        spec: Any = {"path": str(shipped_policy_path(SHIPPED_SCHEDULER))}
    else:
        spec = dict(scheduler)
        if spec.get("kind") != "learned" or len([k for k in ("path", "net") if k in spec]) != 1:
            raise InvalidInputError(
                "invalid `scheduler`: expected a name or a dict {'kind': 'learned', 'path': <scorer .json>} "
                f"(or 'net': <scorer dict>), got {describe(scheduler)}"
            )
    if "net" in spec:
        net = spec["net"]
    else:
        path = Path(spec["path"])
        try:
            net = json.loads(path.read_text())
        except OSError as exc:
            raise InvalidInputError(
                f"invalid `scheduler.path`: cannot read scorer file {str(path)!r} ({exc.strerror or exc})"
            ) from None
        except json.JSONDecodeError as exc:
            raise InvalidInputError(f"invalid `scheduler.path`: {str(path)!r} is not JSON ({exc})") from None
    if not isinstance(net, Mapping) or net.get("kind") != "scorer" or not isinstance(net.get("layers"), list):
        raise InvalidInputError(
            f"invalid `scheduler`: expected a scorer network {{'kind': 'scorer', 'layers': [...], ...}}, "
            f"got {describe(net)}"
        )
    out = {
        "kind": "scorer",
        "activation": str(net.get("activation", "tanh")),
        "nobody": float(net.get("nobody", 0.0)),
        "layers": [],
    }
    for i, layer in enumerate(net["layers"]):
        try:
            w = np.asarray(layer["weight"], dtype=np.float64)
            b = np.asarray(layer["bias"], dtype=np.float64)
        except (KeyError, TypeError, ValueError):
            raise InvalidInputError(
                f"invalid `scheduler.layers[{i}]`: expected {{'weight': (out, in), 'bias': (out,)}}"
            ) from None
        out["layers"].append({"weight": np.atleast_2d(w), "bias": np.atleast_1d(b)})
    return out


def role_policy_names(scenario: Scenario, policy: str) -> tuple[list[str], list[bool]]:
    """Each system's policy name for a method's ``policy``, and for each whether it was named
    (rather than chosen for the plant). ``tail`` / ``classic`` / ``aware`` name the system's own
    policy of that role (``SystemConfig.policies``: a fleet's per-class policies, e.g. those
    ``tailwncs train --config`` trains), else the scenario's ``tail_policy`` / ``classic_policy``
    / ``aware_policy``, else the
    shipped policy of the role trained on the system's plant
    (:data:`tailwncs.policy.ROLE_POLICIES`; an :class:`InvalidInputError` naming the field when
    none was trained on it); ``gated`` is the role it plays on the scenario's load
    (:func:`tailwncs.policy.gated_role`). Any other name is every system's."""
    policy = scenario_role(scenario, policy)
    if policy not in ROLE_FIELDS:
        return [policy] * scenario.num_systems, [True] * scenario.num_systems
    field = ROLE_FIELDS[policy]
    table = ROLE_POLICIES[policy]
    names: list[str] = []
    named: list[bool] = []
    for m, s in enumerate(scenario.systems):
        name, was_named = _role_policy(scenario, s, policy)
        if name is None:
            trained = ", ".join(f"{name!r} ({plant})" for plant, name in table.items())
            raise InvalidInputError(
                f"invalid `{field}`: expected a policy name for the {s.plant} plant of system {m}, on which no "
                f"shipped {policy!r} policy was trained; name one, for the fleet or in the system (shipped: "
                f"{trained}; `tailwncs train --config` trains one per class; a policy trained on another plant "
                "runs with a warning)"
            )
        names.append(name)
        named.append(was_named)
    return names, named


def _role_policy(scenario: Scenario, system: SystemConfig, role: str) -> tuple[str | None, bool]:
    """The policy name a system runs for ``role`` (:func:`role_policy_names`' order) and whether it
    was named; None when it names none and no shipped one was trained on its plant."""
    own = (system.policies or {}).get(role)
    fleet_wide = getattr(scenario, ROLE_FIELDS[role])
    if own is not None or fleet_wide is not None:
        return (own if own is not None else fleet_wide), True
    return ROLE_POLICIES[role].get(system.plant), False


def scenario_role(scenario: Scenario, policy: Any) -> Any:
    """``policy``, with the ``gated`` role replaced by the role it plays on ``scenario``'s load
    (:func:`tailwncs.policy.gated_role` at its M, C and ``gate_load``)."""
    return concrete_role(policy, scenario.num_systems, scenario.channels, scenario.gate_load)


def has_role_policy(scenario: Scenario, role: str) -> bool:
    """Whether every system of ``scenario`` has a policy for ``role`` (named, or shipped for its
    plant), so that a method of that role runs on it."""
    role = scenario_role(scenario, role)
    return all(_role_policy(scenario, s, role)[0] is not None for s in scenario.systems)


def _policies(scenario: Scenario, policy: str | PolicySpec) -> tuple[list[PolicySpec], list[int]]:
    """Policy specs and each system's index into them (:func:`role_policy_names`). A named policy
    whose metadata says it was trained on another plant than a system's runs with a
    :class:`PlantMismatchWarning`."""
    m = scenario.num_systems
    if isinstance(policy, Mapping):
        return [from_dict(policy, "the method's policy dict")], [0] * m
    names, named = role_policy_names(scenario, policy)
    specs: list[PolicySpec] = []
    index: list[int] = []
    cache: dict[Any, int] = {}
    warned: set[tuple[str, str]] = set()
    for s, name, was_named in zip(scenario.systems, names, named, strict=True):
        # lqr is each system's own gain; any other policy is shared by the systems that name it.
        key: Any = ("lqr", id(s)) if name == "lqr" else name
        if key not in cache:
            cache[key] = len(specs)
            if name == "zero":
                specs.append(zero_policy())
            elif name == "lqr":
                A, B, _, Q, Y, _, _ = s.matrices()
                specs.append(lqr_policy(A, B, Q, Y))
            else:
                specs.append(load_policy_shared(name))
        spec = specs[cache[key]]
        trained = trained_plant(spec)
        if was_named and trained is not None and trained != s.plant and (name, s.plant) not in warned:
            warned.add((name, s.plant))
            warnings.warn(
                f"policy {name!r} was trained on the {trained} plant and runs on a {s.plant} system "
                "because it was named; the policies trained on each plant are tailwncs.policy.ROLE_POLICIES",
                PlantMismatchWarning,
                stacklevel=4,
            )
        index.append(cache[key])
    return specs, index


def _psd_factor(W: np.ndarray) -> np.ndarray:
    """L with L L^T = W for a positive semidefinite W (Cholesky, else the symmetric square root)."""
    try:
        return np.linalg.cholesky(W)
    except np.linalg.LinAlgError:
        lam, vec = np.linalg.eigh(W)
        return vec @ np.diag(np.sqrt(np.clip(lam, 0.0, None)))


def build_config(
    scenario: Scenario,
    method: str | Method | dict[str, Any],
    runs: int,
    horizon: int,
    seed: int,
    trajectories: bool | Sequence[int] = False,
    threads: int = 0,
    injected: dict[str, np.ndarray] | None = None,
    run_offset: int = 0,
    shadow_predictors: Sequence[str] = (),
) -> dict[str, Any]:
    """The simulation's configuration, grouped as the core's ``tailcore::config::SimConfig`` is
    (the one typed boundary: the core deserializes exactly this mapping, field by field, and the
    numpy reference simulator reads it too): ``d``, ``n``, ``systems`` (one mapping per system:
    plant, matrices, tail, x0, policy index), ``channel``, ``scheduler``, ``predictor``,
    ``control``, ``comm`` and ``run``. Beside them ``label`` (the method's name) and ``injected``
    (the pre-drawn numbers, or None) are not part of the core's mapping."""
    if not isinstance(scenario, Scenario):
        raise InvalidInputError(f"invalid `scenario`: expected a tailwncs.Scenario, got {type(scenario).__name__}")
    meth = resolve_method(method)
    for name, v, lo in (("runs", runs, 1), ("horizon", horizon, 1), ("seed", seed, 0), ("threads", threads, 0)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
            raise InvalidInputError(f"invalid `{name}`: expected an integer >= {lo}, got {describe(v)}")
    mats = [s.matrices() for s in scenario.systems]
    d, n = mats[0][1].shape
    if (trajectories is True or trajectories is np.True_) and runs > 2**20:
        _check_every_run_recorded(runs, horizon, scenario.num_systems, d, n, scenario.channels)
    traj = _trajectory_runs(trajectories, runs, run_offset)
    shadows = _shadow_names(shadow_predictors)
    if "gpr_residual" in shadows and (scenario.gpr_hyper != "fixed" or scenario.gpr_data != "receptions"):
        raise InvalidInputError(
            "invalid `shadow_predictors`: 'gpr_residual' needs gpr_hyper = 'fixed' and gpr_data = 'receptions' "
            f"(the residuals are per reception), got {scenario.gpr_hyper!r} and {scenario.gpr_data!r}"
        )
    specs, index = _policies(scenario, meth.policy)
    p_max = 10 ** (scenario.p_max_dbm / 10)
    d_i = np.eye(d)
    systems = [
        {
            "plant": s.plant_wire(),
            "a": A,
            "b": B,
            "w": W,
            "w_factor": _psd_factor(W),
            "q": Q,
            "y": Y,
            "eta": eta,
            "tail": s.tail,
            "x0": x0,
            "policy": int(index[i]),
            "gain": 10 ** (-s.path_loss_db / 10),
        }
        for i, (s, (A, B, W, Q, Y, eta, x0)) in enumerate(zip(scenario.systems, mats, strict=True))
    ]
    # The scenario's gpr_target 'residual' makes the method's GP the residual GP.
    residual = meth.predictor == "gpr_residual" or (meth.predictor == "gpr" and scenario.gpr_target == "residual")
    order = tuple(int(v) for v in scenario.arima_order)
    cfg: dict[str, Any] = {
        "d": d,
        "n": n,
        "systems": systems,
        "channel": {
            "kind": scenario.channel,
            "channels": scenario.channels,
            "power": {"kind": scenario.power, "p_mw": 10 ** (scenario.p_dbm / 10)},
            "p_max_mw": p_max,
            "n0": scenario.n0,
            "bandwidth": scenario.bandwidth,
            "gamma0": 10 ** (scenario.gamma0_db / 10),
            "omega_obs": np.asarray(scenario.omega, dtype=float) if scenario.omega is not None else d_i,
            "s_prior": np.asarray(scenario.S, dtype=float) if scenario.S is not None else d_i,
            "receiver": scenario.receiver,
            "fading_rho": float(scenario.fading_rho),
        },
        "scheduler": {
            "kind": meth.scheduler_kind,
            "scorer": learned_scheduler_net(meth.scheduler) if meth.scheduler_kind == "learned" else None,
            "v": scenario.v,
            "zeta": scenario.zeta,
            "voi_horizon": scenario.voi_horizon,
            "dpp_aoi_budget": float(scenario.dpp_aoi_budget or scenario.num_systems),
            "dpp_power_budget": scenario.dpp_power_budget,
            "last_system_bound": bool(scenario.last_system_bound),
            "loss_aware": bool(scenario.loss_aware),
        },
        "predictor": {
            "kind": "gpr_residual" if residual else meth.predictor,
            "gpr": {
                "kernel": scenario.gpr_kernel,
                "hyper": {"h": scenario.gpr_h, "l": scenario.gpr_l, "s": scenario.gpr_s, "noise": scenario.gpr_noise},
                "data": scenario.gpr_data,
                "window": scenario.gpr_window,
                "lag": scenario.gpr_lag,
                "refit": scenario.gpr_hyper,
                "restarts": scenario.gpr_restarts,
                "bounds": {
                    "amp": [float(v) for v in scenario.gpr_amp_bounds],
                    "l": [float(v) for v in scenario.gpr_l_bounds],
                },
            },
            "arima": {
                "order": {"p": order[0], "d": order[1], "q": order[2]},
                "window": scenario.arima_window,
                "data": scenario.arima_data,
            },
            "shadows": list(shadows),
        },
        "control": {
            "policies": specs,
            "u_min": scenario.u_min,
            "u_max": scenario.u_max,
            "action_scale": scenario.action_scale,
            "gain_window": scenario.gain_window,
        },
        "comm": {"psi_beta": scenario.psi_beta, "psi_p": scenario.psi_p},
        "run": {
            "horizon": int(horizon),
            "runs": int(runs),
            "run_offset": int(run_offset),
            "seed": int(seed),
            "threads": int(threads),
            "warmup_slots": scenario.warmup_slots,
            "divergence_bound": scenario.divergence_bound,
            "trajectory_runs": traj,
        },
        "label": meth.label,
        "injected": None,
    }
    cfg["injected"] = _check_injected(injected, cfg)
    return cfg


def _policy_wire(spec: Mapping[str, Any]) -> dict[str, Any]:
    """A policy spec as the core's ``Policy`` reads it (``meta`` is Python's own)."""
    return {k: v for k, v in spec.items() if k != "meta"}


def core_input(cfg: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, np.ndarray] | None]:
    """The core's mapping of a config of :func:`build_config` and its injected draws."""
    core = {k: v for k, v in cfg.items() if k not in ("label", "injected")}
    control = core["control"]
    core["control"] = {**control, "policies": [_policy_wire(p) for p in control["policies"]]}
    return to_wire(core), cfg.get("injected")


def with_runs(cfg: Mapping[str, Any], runs: int, run_offset: int) -> dict[str, Any]:
    """The config of runs ``run_offset .. run_offset + runs - 1`` of the same simulation."""
    return {**cfg, "run": {**cfg["run"], "runs": int(runs), "run_offset": int(run_offset)}}


def _check_every_run_recorded(runs: int, horizon: int, m: int, d: int, n: int, c: int = 1) -> None:
    """``trajectories=True`` with more than 2^20 runs: the core's own checks of config.rs
    ``check_resources`` (same order, sizes and messages), made here because the list of ``runs``
    indices the core takes would otherwise be built first (2^40 runs: terabytes)."""
    from .errors import ResourceLimitError

    slots = runs * m * horizon
    if slots > PLANT_SLOT_LIMIT:
        raise ResourceLimitError(
            f"invalid `horizon`: needs runs x systems x horizon = {slots} plant-slots, "
            f"above the limit of {PLANT_SLOT_LIMIT} plant-slots"
        )
    outputs = runs * (5 * m + 2 * AGE_BINS + 8) * 8
    traj = runs * horizon * (m * (2 * d + n + 2) * 8 + 9 * c)
    if outputs + traj > MEMORY_LIMIT_BYTES:
        raise ResourceLimitError(
            f"invalid `{'trajectories' if traj > outputs else 'runs'}`: needs {(outputs + traj) / 2**30:.3f} GiB "
            f"for outputs and trajectories, above the limit of {MEMORY_LIMIT_BYTES / 2**30:.3f} GiB"
        )


def _shadow_names(names: Any) -> tuple[str, ...]:
    """The shadow predictors: a sequence of distinct names among :data:`PREDICTORS`."""
    if isinstance(names, (str, bytes)) or not isinstance(names, Sequence):
        raise InvalidInputError(
            f"invalid `shadow_predictors`: expected a sequence of predictor names, got {describe(names)}"
        )
    out = tuple(names)
    for v in out:
        if not isinstance(v, str) or v not in PREDICTORS:
            raise InvalidInputError(
                f"invalid `shadow_predictors`: expected names among {', '.join(PREDICTORS)}, got {describe(v)}"
            )
    if len(set(out)) != len(out):
        raise InvalidInputError(f"invalid `shadow_predictors`: expected distinct names, got {list(out)!r}")
    if len(out) > SHADOW_LIMIT:
        raise InvalidInputError(f"invalid `shadow_predictors`: expected at most {SHADOW_LIMIT}, got {len(out)}")
    return out


def _trajectory_runs(trajectories: Any, runs: int, run_offset: int) -> list[int]:
    """The run indices to record: every run for True, none for False (or None), else the given
    indices, each in ``run_offset .. run_offset + runs - 1``."""
    if trajectories is True or trajectories is np.True_:
        return list(range(run_offset, run_offset + runs))
    if trajectories is None or trajectories is False or trajectories is np.False_:
        return []
    expected = f"True, False or a sequence of run indices in {run_offset}..{run_offset + runs - 1}"
    if isinstance(trajectories, np.ndarray):
        if trajectories.ndim != 1 or (trajectories.size and trajectories.dtype.kind not in "iu"):
            raise InvalidInputError(
                f"invalid `trajectories`: expected {expected}, got an array of dtype {trajectories.dtype} "
                f"and shape {trajectories.shape}"
            )
        trajectories = trajectories.tolist()
    if isinstance(trajectories, (str, bytes, Mapping)) or not isinstance(trajectories, (Sequence, set, frozenset)):
        raise InvalidInputError(f"invalid `trajectories`: expected {expected}, got {describe(trajectories)}")
    out = set()
    for i in trajectories:
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
            raise InvalidInputError(f"invalid `trajectories`: expected {expected}, got an entry {describe(i)}")
        if not run_offset <= i < run_offset + runs:
            raise InvalidInputError(f"invalid `trajectories`: expected {expected}, got run {int(i)}")
        out.add(int(i))
    return sorted(out)


def injected_shapes(cfg: Mapping[str, Any]) -> dict[str, tuple[int, ...]]:
    """The shape of each array of ``injected`` (``tailwncs.reference.sim.make_injected``, draws.rs
    ``Injected``) for a config of :func:`build_config`."""
    run, ch, gpr = cfg["run"], cfg["channel"], cfg["predictor"]["gpr"]
    r, k, m, d, n = run["runs"], run["horizon"], len(cfg["systems"]), cfg["d"], cfg["n"]
    c = int(ch["channels"])
    nh, rows = (2 * d * d, 2 * d) if ch["kind"] == "complex" else (d * d, d)
    nh *= c
    nr = d * int(gpr["restarts"]) * 2 if gpr["refit"] == "per-slot" else 0
    return {
        "plant": (r, k, m, d),
        "channel": (r, k, m, nh),
        "receiver": (r, k, m, rows),
        "uniform": (r, k) if c == 1 else (r, k, c),
        "policy": (r, k, m, n),
        "restarts": (r, k, m, nr),
    }


def _check_injected(injected: Any, cfg: Mapping[str, Any]) -> dict[str, np.ndarray] | None:
    """``injected`` as C-ordered float64 arrays of the expected shapes, or None."""
    if injected is None:
        return None
    shapes = injected_shapes(cfg)
    if not isinstance(injected, Mapping):
        raise InvalidInputError(
            f"invalid `injected`: expected a dict with the keys {list(shapes)} of float arrays, "
            f"got {describe(injected)}"
        )
    missing = [k for k in shapes if k not in injected]
    extra = sorted(str(k) for k in injected if k not in shapes)
    if missing or extra:
        problems = ([f"missing {missing}"] if missing else []) + ([f"unknown {extra}"] if extra else [])
        raise InvalidInputError(f"invalid `injected`: expected the keys {list(shapes)}, got {' and '.join(problems)}")
    out = {}
    for key, shape in shapes.items():
        a = f64(injected[key], f"injected.{key}")
        if a.shape != shape:
            raise InvalidInputError(f"invalid `injected.{key}`: expected shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InvalidInputError(f"invalid `injected.{key}`: expected finite values")
        out[key] = np.ascontiguousarray(a)
    return out


@dataclass
class Result:
    """Per-run, per-system outcomes of a simulation (arrays of shape (runs, M); NaN for a run
    that diverged), with the runs' divergence reports and any recorded trajectories."""

    method: str
    num_systems: int
    horizon: int
    seed: int
    stability_cost: np.ndarray
    control_cost: np.ndarray
    comm_cost: np.ndarray
    aoi: np.ndarray
    power: np.ndarray
    diverged_slot: np.ndarray
    diverged_system: np.ndarray
    z_fallbacks: np.ndarray
    gain_fallbacks: np.ndarray
    transmissions: np.ndarray
    successes: np.ndarray
    #: Per run: slots in which the scheduler chose differently from max-age (any scheduler).
    ca_differs: np.ndarray
    #: Per run and age a = 1..AGE_BINS (30; the last bin: 30 and older): sum of ||x_hat - x||^2 over the
    #: (slot, system) pairs predicted with AoI beta(k-1) = a, and their count.
    pred_err_sq: np.ndarray
    pred_err_n: np.ndarray
    trajectories: dict[int, dict[str, np.ndarray]] = field(default_factory=dict)
    #: The shadow predictors (``simulate(..., shadow_predictors=...)``): each predicts every slot
    #: from the loop's receptions and applied actions without acting; per run, shadow and age, the
    #: same sums as ``pred_err_sq`` / ``pred_err_n``.
    shadow_predictors: tuple[str, ...] = ()
    shadow_err_sq: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, AGE_BINS)))
    shadow_err_n: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, AGE_BINS), dtype=np.int64))
    #: The scenario simulated (:func:`simulate` sets it; a result file carries it).
    scenario: Scenario | None = None
    #: What the method is made of (:func:`method_components`): ``name``, ``scheduler``,
    #: ``predictor``, ``policy`` as the method gives them, and ``policy_runs``, the policy that
    #: ``policy`` names in the scenario.
    components: dict[str, Any] = field(default_factory=dict)

    @property
    def runs(self) -> int:
        return int(self.stability_cost.shape[0])

    @property
    def total_cost(self) -> np.ndarray:
        """Per-run objective (11a): system average of communication + stability + control cost."""
        return (self.comm_cost + self.stability_cost + self.control_cost).mean(axis=1)

    @property
    def diverged(self) -> np.ndarray:
        return self.diverged_slot >= 0

    def prediction_rmse(self) -> tuple[np.ndarray, np.ndarray]:
        """RMSE of the prediction ||x_hat - x|| by age 1..30 over the non-diverged runs, and its
        95% CI across runs (NaN where no prediction had that age)."""
        return _rmse_by_age(self.pred_err_sq[~self.diverged], self.pred_err_n[~self.diverged])

    def shadow_rmse(self, predictor: str) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`prediction_rmse` of a shadow predictor: its error on this loop's data."""
        if predictor not in self.shadow_predictors:
            raise InvalidInputError(
                f"invalid `predictor`: expected one of the shadow predictors {list(self.shadow_predictors)!r}, "
                f"got {describe(predictor)}"
            )
        i = self.shadow_predictors.index(predictor)
        ok = ~self.diverged
        return _rmse_by_age(self.shadow_err_sq[ok, i], self.shadow_err_n[ok, i])

    def per_run(self, metric: str) -> np.ndarray:
        """Per-run value of a metric, averaged over the M systems."""
        if metric == "total_cost":
            return self.total_cost
        if metric not in METRICS:
            raise InvalidInputError(f"invalid `metric`: expected one of {', '.join(METRICS)}, got {metric!r}")
        return getattr(self, metric).mean(axis=1)

    def summary(self) -> dict[str, Any]:
        """Mean and 95% confidence interval (normal approximation, 1.96 s / sqrt(n)) over the runs
        that did not diverge, of the metrics of docs/model.md "Costs" (eq. 7, 8, 11a); diverged runs
        are counted, not averaged."""
        ok = ~self.diverged
        n_ok = int(ok.sum())
        out: dict[str, Any] = {"method": self.method, "num_systems": self.num_systems, "runs": self.runs}
        out["diverged_runs"] = int(self.runs - n_ok)
        for m in METRICS:
            v = self.per_run(m)[ok]
            mean = float(v.mean()) if n_ok else math.nan
            ci = float(1.96 * v.std(ddof=1) / math.sqrt(n_ok)) if n_ok > 1 else math.nan
            out[m] = mean
            out[f"{m}_ci95"] = ci
        return out

    def header(self) -> str:
        """One line saying what the result is: the method and its scheduler, predictor and policy
        (the one it ran), M and the fleet's plant classes, the channels C, the seed, the runs and
        the horizon K (the components and the fleet when the result knows its scenario)."""
        parts = [self.method]
        c = self.components
        if c:
            parts.append(
                f"scheduler={_scheduler_text(c['scheduler'])} predictor={c['predictor']} policy={c['policy_runs']}"
            )
        sc = self.scenario
        parts.append(f"M={self.num_systems} ({sc.describe_fleet()})" if sc is not None else f"M={self.num_systems}")
        if sc is not None:
            parts.append(f"C={sc.channels}")
        parts += [f"seed={self.seed}", f"runs={self.runs}", f"K={self.horizon}"]
        return "  ".join(parts)

    def to_table(self) -> dict[str, np.ndarray]:
        """Long table, one row per (run, system), for Parquet: the per-system outcomes, then the
        per-run ones repeated on each of the run's M rows (the prediction errors by age, and each
        shadow predictor's, as rows of ``AGE_BINS`` entries: 2-D arrays)."""
        r, m = self.stability_cost.shape
        runs = np.repeat(np.arange(r), m)
        out = {
            "method": np.array([self.method] * (r * m)),
            "run": runs,
            "system": np.tile(np.arange(m), r),
            "stability_cost": self.stability_cost.ravel(),
            "control_cost": self.control_cost.ravel(),
            "comm_cost": self.comm_cost.ravel(),
            "aoi": self.aoi.ravel(),
            "power": self.power.ravel(),
        }
        for key in PER_RUN_FIELDS:
            out[key] = np.repeat(getattr(self, key), m, axis=0)
        for i, name in enumerate(self.shadow_predictors):
            out[f"shadow_err_sq_{name}"] = np.repeat(self.shadow_err_sq[:, i], m, axis=0)
            out[f"shadow_err_n_{name}"] = np.repeat(self.shadow_err_n[:, i], m, axis=0)
        return out

    def to_parquet(self, path: str | Path, command: str | None = None) -> None:
        """Writes :meth:`to_table` to the Parquet file ``path`` with, in its key-value metadata:
        ``scenario`` (:meth:`Scenario.to_json`), ``method`` and ``components`` (JSON), ``horizon``,
        ``seed``, ``shadow_predictors`` (JSON), ``tailwncs_version`` and ``command`` (default the
        ``tailwncs.simulate`` call that gives the result back from its scenario).
        :func:`load_result` reads it back; the recorded trajectories are not written."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        from ._tailcore import __version__

        columns = {}
        for key, v in self.to_table().items():
            # Rows of AGE_BINS entries as fixed-size lists: one value per row for pandas and DuckDB.
            columns[key] = pa.FixedSizeListArray.from_arrays(v.ravel(), v.shape[1]) if v.ndim == 2 else v
        meta = {
            "method": self.method,
            "horizon": str(self.horizon),
            "seed": str(self.seed),
            "shadow_predictors": json.dumps(list(self.shadow_predictors)),
            "components": json.dumps(_plain(self.components)),
            "tailwncs_version": __version__,
            "command": command if command is not None else self._python_command(),
        }
        if self.scenario is not None:
            meta["scenario"] = self.scenario.to_json()
        pq.write_table(pa.table(columns).replace_schema_metadata(meta), str(path))

    def _python_command(self) -> str:
        """The Python call of this simulation, the scenario being the file's own."""
        method: Any = self.method
        given = {k: self.components[k] for k in METHOD_KEYS} if self.components else None
        preset = METHODS.get(self.method)
        if given is not None and (preset is None or given != {k: getattr(preset, k) for k in METHOD_KEYS}):
            method = given
        call = f"tailwncs.simulate(scenario, {_plain(method)!r}, runs={self.runs}, horizon={self.horizon}"
        call += f", seed={self.seed}"
        if self.shadow_predictors:
            call += f", shadow_predictors={list(self.shadow_predictors)!r}"
        return call + ")  # scenario = tailwncs.load_result(path)[1]"

    @staticmethod
    def concat(parts: list[Result]) -> Result:
        """Joins the results of consecutive run chunks of one simulation."""
        first = parts[0]
        cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in (*PER_SYSTEM_FIELDS, *PER_RUN_FIELDS)}
        traj: dict[int, dict[str, np.ndarray]] = {}
        for p in parts:
            traj.update(p.trajectories)
        shadow = {k: np.concatenate([getattr(p, k) for p in parts]) for k in ("shadow_err_sq", "shadow_err_n")}
        return Result(
            first.method,
            first.num_systems,
            first.horizon,
            first.seed,
            **cat,
            trajectories=traj,
            shadow_predictors=first.shadow_predictors,
            **shadow,
            scenario=first.scenario,
            components=first.components,
        )


#: The per-run fields of a :class:`Result` (arrays of shape (runs,) or (runs, AGE_BINS)).
PER_RUN_FIELDS = (
    "diverged_slot",
    "diverged_system",
    "z_fallbacks",
    "gain_fallbacks",
    "transmissions",
    "successes",
    "ca_differs",
    "pred_err_sq",
    "pred_err_n",
)
#: The per-(run, system) fields of a :class:`Result` (arrays of shape (runs, M)).
PER_SYSTEM_FIELDS = ("stability_cost", "control_cost", "comm_cost", "aoi", "power")


def _plain(v: Any) -> Any:
    """``v`` as JSON-ready data (arrays as nested lists, tuples as lists)."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def _scheduler_text(scheduler: Any) -> str:
    """A scheduler of :func:`method_components` in words: its name, or ``learned`` and its file."""
    if isinstance(scheduler, str):
        return scheduler
    return f"learned({scheduler['path']})" if "path" in scheduler else "learned(net)"


def scenario_policy(scenario: Scenario, policy: str | PolicySpec) -> str:
    """The policy a method's ``policy`` runs in ``scenario`` (:func:`role_policy_names`): one
    name, or the distinct names of a fleet joined by ``", "``; a policy dict is ``custom
    <kind>``; a role with no policy for a plant reads ``none trained on <plant>``."""
    if isinstance(policy, Mapping):
        return f"custom {policy.get('kind', '')}".rstrip()
    policy = scenario_role(scenario, policy)
    try:
        names, _ = role_policy_names(scenario, policy)
    except InvalidInputError:
        missing = sorted({s.plant for s in scenario.systems} - set(ROLE_POLICIES[policy]))
        return f"none trained on {', '.join(missing)}"
    return ", ".join(dict.fromkeys(names))


def method_components(scenario: Scenario, method: str | Method | dict[str, Any]) -> dict[str, Any]:
    """What a method is made of, as a result records it: ``name`` (its label), ``scheduler``,
    ``predictor`` and ``policy`` as it gives them, and ``policy_runs``, the policy it runs in
    ``scenario`` (:func:`scenario_policy`)."""
    meth = resolve_method(method)
    return {
        "name": meth.label,
        "scheduler": meth.scheduler if isinstance(meth.scheduler, str) else _plain(dict(meth.scheduler)),
        "predictor": meth.predictor,
        "policy": meth.policy if isinstance(meth.policy, str) else _plain(dict(meth.policy)),
        "policy_runs": scenario_policy(scenario, meth.policy),
    }


def load_result(path: str | Path) -> tuple[Result, Scenario]:
    """The :class:`Result` and the :class:`Scenario` of a Parquet file of
    :meth:`Result.to_parquet`: every array as written (the trajectories are not in the file),
    the method's components, and the scenario equal to the one simulated. Every error is an
    :class:`InvalidInputError` naming ``path``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    where = f"{str(path)!r}"
    try:
        table = pq.read_table(str(path))
    except (OSError, pa.ArrowInvalid) as exc:
        raise InvalidInputError(f"invalid `path`: cannot read the Parquet file {where} ({exc})") from None
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    if "scenario" not in meta:
        raise InvalidInputError(
            f"invalid `path`: {where} is not a result file of Result.to_parquet (no `scenario` in its metadata)"
        )
    scenario = Scenario.from_json(meta["scenario"])
    m = scenario.num_systems
    # Rows in (run, system) order, whatever order a tool that rewrote the file left them in.
    order = np.lexsort((table.column("system").to_numpy(), table.column("run").to_numpy()))
    r = table.num_rows // m
    if table.num_rows != r * m or r == 0:
        raise InvalidInputError(f"invalid `path`: {where} has {table.num_rows} rows, not runs x M = runs x {m}")

    def column(name: str) -> np.ndarray:
        col = table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(col.type):
            return col.flatten().to_numpy().reshape(len(col), col.type.list_size)[order]
        return col.to_numpy()[order]

    shadows = tuple(json.loads(meta.get("shadow_predictors", "[]")))
    arrays: dict[str, Any] = {k: column(k).reshape(r, m) for k in PER_SYSTEM_FIELDS}
    arrays.update({k: column(k)[::m] for k in PER_RUN_FIELDS})
    if shadows:
        arrays["shadow_err_sq"] = np.stack([column(f"shadow_err_sq_{p}")[::m] for p in shadows], axis=1)
        arrays["shadow_err_n"] = np.stack([column(f"shadow_err_n_{p}")[::m] for p in shadows], axis=1)
    else:
        arrays["shadow_err_sq"] = np.zeros((r, 0, AGE_BINS))
        arrays["shadow_err_n"] = np.zeros((r, 0, AGE_BINS), dtype=np.int64)
    res = Result(
        method=meta["method"],
        num_systems=m,
        horizon=int(meta["horizon"]),
        seed=int(meta["seed"]),
        shadow_predictors=shadows,
        scenario=scenario,
        components=json.loads(meta.get("components", "{}")),
        **arrays,
    )
    return res, scenario


def _rmse_by_age(sq: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pooled RMSE per age bin of (runs, bins) sums of squares and counts, and its 95% CI across runs."""
    with np.errstate(invalid="ignore", divide="ignore"):
        rmse = np.sqrt(sq.sum(axis=0) / n.sum(axis=0))
        per_run = np.sqrt(sq / n)
    ci = np.full(rmse.shape, math.nan)
    for a in range(rmse.size):
        v = per_run[:, a][np.isfinite(per_run[:, a])]
        if v.size > 1:
            ci[a] = 1.96 * v.std(ddof=1) / math.sqrt(v.size)
    return rmse, ci


def result_from_raw(raw: dict[str, Any], cfg: dict[str, Any]) -> Result:
    return Result(
        method=cfg["label"],
        num_systems=len(cfg["systems"]),
        horizon=int(cfg["run"]["horizon"]),
        seed=int(cfg["run"]["seed"]),
        stability_cost=raw["stability_cost"],
        control_cost=raw["control_cost"],
        comm_cost=raw["comm_cost"],
        aoi=raw["aoi"],
        power=raw["power"],
        diverged_slot=raw["diverged_slot"],
        diverged_system=raw["diverged_system"],
        z_fallbacks=raw["z_fallbacks"],
        gain_fallbacks=raw["gain_fallbacks"],
        transmissions=raw["transmissions"],
        successes=raw["successes"],
        ca_differs=raw["ca_differs"],
        pred_err_sq=raw["pred_err_sq"],
        pred_err_n=raw["pred_err_n"],
        trajectories={int(k): dict(v) for k, v in raw["trajectories"].items()},
        shadow_predictors=tuple(cfg["predictor"]["shadows"]),
        shadow_err_sq=raw.get("shadow_err_sq", np.zeros((raw["pred_err_sq"].shape[0], 0, AGE_BINS))),
        shadow_err_n=raw.get("shadow_err_n", np.zeros((raw["pred_err_n"].shape[0], 0, AGE_BINS), dtype=np.int64)),
    )


def simulate(
    scenario: Scenario,
    method: str | Method | dict[str, Any] = "Full",
    runs: int = 100,
    horizon: int = 1000,
    seed: int = 0,
    trajectories: bool | Sequence[int] = False,
    *,
    threads: int = 0,
    injected: dict[str, np.ndarray] | None = None,
    progress: bool = False,
    run_offset: int = 0,
    shadow_predictors: Sequence[str] = (),
) -> Result:
    """Simulate ``runs`` independent runs of ``horizon`` slots of the scenario under ``method``.

    A run's result depends on (seed, run index) only; ``run_offset`` is the index of the first run
    (a sweep's chunk of runs ``run_offset .. run_offset + runs - 1``). ``trajectories``: True for every run, or
    the run indices to record. ``injected``: pre-drawn standard normals / uniforms (see
    ``tailwncs.reference.simulate``). ``progress``: show a progress bar (runs are then simulated
    in chunks, with identical results). ``shadow_predictors``: predictors (names of
    :data:`PREDICTORS`) that watch every system's loop without acting, learning from its
    receptions and applied actions (and their own predictions in between), so that their
    prediction errors (:meth:`Result.shadow_rmse`) compare the predictors on equal data.
    """
    if not isinstance(run_offset, (int, np.integer)) or isinstance(run_offset, bool) or run_offset < 0:
        raise InvalidInputError(f"invalid `run_offset`: expected an integer >= 0, got {describe(run_offset)}")
    cfg = build_config(
        scenario, method, runs, horizon, seed, trajectories, threads, injected, int(run_offset), shadow_predictors
    )
    if not progress or injected is not None or runs < 4:
        res = result_from_raw(_call(cfg), cfg)
    else:
        from .progress import progress_bar

        chunk = max(1, runs // 20)
        parts = []
        with progress_bar(f"simulate {cfg['label']} M={scenario.num_systems}", total=runs) as bar:
            for start in range(0, runs, chunk):
                c = with_runs(cfg, min(chunk, runs - start), int(run_offset) + start)
                parts.append(result_from_raw(_call(c), c))
                bar(c["run"]["runs"])
        res = Result.concat(parts)
    res.scenario = scenario
    res.components = method_components(scenario, method)
    return res


def _call(cfg: dict[str, Any]) -> dict[str, Any]:
    return _tailcore.simulate(*core_input(cfg))
