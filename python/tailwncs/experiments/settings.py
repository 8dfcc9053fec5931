"""The two settings the reproduction compares, and the factors that separate them.

``paper``: the paper as written (the defaults of docs/model.md) on the nonlinear mountain car of Section V.
``authors``: the authors' published simulation scripts (:meth:`tailwncs.Scenario.authors`).
``linearized``: the paper as written on the linearized plant of eq. (31) (an appendix).

Each :data:`FACTORS` entry names the scenario and per-system fields one difference between the
two settings touches; :func:`scenario_for` builds a setting with any set of factors switched to
the other setting's values (the one-factor ablation of ``tailwncs ablate``).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from typing import Any

from ..errors import InvalidInputError
from ..names import NAMES
from ..scenario import AUTHORS_FIELDS, AUTHORS_SYSTEM, Scenario, SystemConfig

SETTINGS = ("paper", "authors", "linearized")
SETTING_TITLE = {
    "paper": "paper as written (nonlinear mountain car)",
    "authors": "authors' published scripts",
    "linearized": "paper as written on the linearized plant (eq. 31)",
}


@dataclass(frozen=True)
class Factor:
    """One difference between the paper as written and the authors' scripts, or (``values``) a
    choice of this package that either setting can switch to the given field values."""

    label: str
    fields: tuple[str, ...] = ()
    system: tuple[str, ...] = ()
    values: tuple[tuple[str, Any], ...] = ()
    system_values: tuple[tuple[str, Any], ...] = ()


FACTORS: dict[str, Factor] = {
    "gravity": Factor("plant gravity alpha: 0.0025 -> 2.5e-5 (alpha T)", system=("alpha",)),
    "plant_noise": Factor("plant noise W: 0.02 I -> 0", system=("noise_var",)),
    "receiver_noise": Factor("receiver noise N0: 1 -> 0.02", fields=("n0",)),
    "power": Factor("transmit power: fixed 28.2 dBm -> channel inversion", fields=("power",)),
    "warmup": Factor("fully observed warm-up slots: 0 -> 5", fields=("warmup_slots",)),
    "action_scale": Factor(
        "applied action: clip(a, +-10) -> 0.01 clip(a, +-1000)", fields=("action_scale", "u_min", "u_max")
    ),
    "policy": Factor(
        "policy: SB3 PPO 16x16 MLP (deterministic) -> authors' eNAC linear-Gaussian (sampled)",
        fields=("tail_policy", "classic_policy"),
    ),
    "gpr_model": Factor(
        "GPR model: periodic kernel, fixed ML hyperparameters -> constant x RBF refit by ML (9 restarts)",
        fields=(
            "gpr_kernel",
            "gpr_hyper",
            "gpr_restarts",
            "gpr_h",
            "gpr_l",
            "gpr_noise",
            "gpr_amp_bounds",
            "gpr_l_bounds",
        ),
    ),
    "gpr_data": Factor(
        "GPR data: last 10 receptions -> last 5 entries of the own per-slot series, newest left out",
        fields=("gpr_data", "gpr_window", "gpr_lag"),
    ),
    "tail_indicator": Factor("tail indicator: any |x_d| > 0.1 -> directional (their cal_cost)", system=("tail",)),
    "linearized_policy": Factor(
        "RL policies trained on the linearized plant (eq. 31) instead of the setting's",
        values=(("tail_policy", "tail"), ("classic_policy", "classic")),
    ),
    # The published scripts' bugs (docs/model.md decision 26), switched on one at a time.
    "published_arima": Factor(
        "ARIMA data as published: zero-padded whole row, then the stale-dimension reversed window",
        values=(("arima_data", "as_published"),),
    ),
    "published_receiver": Factor(
        "receiver as published: H^T for the conjugate transpose, real noise of std N0/2",
        values=(("receiver", "as_published"),),
    ),
    "last_system_bound": Factor(
        "every system given the last system's stability bound and gain (Proposed.py)",
        values=(("last_system_bound", True),),
    ),
    "sine_coefficient": Factor(
        "plant sine coefficient b: 3 -> 4 (Proposed.py's main loop)", system_values=(("b", 4.0),)
    ),
}
#: The factors that are bugs of the published scripts, not choices of either setting.
BUG_FACTORS = ("published_arima", "published_receiver", "last_system_bound", "sine_coefficient")

PAPER_SYSTEM: dict[str, Any] = {"plant": "mountain_car"}
#: The paper setting is ``Scenario.paper(M)`` itself: it runs the RL policies trained on the plant
#: it controls, the nonlinear mountain car (``tail_mc``, ``classic_mc``: the policy fields left at
#: None resolve per plant); ``linearized_policy`` names the eq. (31) ones instead.
PAPER_FIELDS: dict[str, Any] = {}


def _factor(name: str) -> Factor:
    if not isinstance(name, str) or name not in FACTORS:
        raise InvalidInputError(f"invalid `switched`: expected factors among {', '.join(FACTORS)}, got {name!r}")
    return FACTORS[name]


def _defaults() -> tuple[dict[str, Any], dict[str, Any]]:
    fields = {k: f.default for k, f in Scenario.model_fields.items() if k in AUTHORS_FIELDS}
    system = {k: f.default for k, f in SystemConfig.model_fields.items() if k in AUTHORS_SYSTEM}
    system.update(PAPER_SYSTEM)
    fields.update(PAPER_FIELDS)
    return fields, system


def _switch(f: Factor, other: tuple[dict[str, Any], dict[str, Any]], fields: dict, system: dict) -> None:
    """Applies factor ``f``: the other setting's values of its fields, or its own ``values``."""
    fields.update({k: other[0][k] for k in f.fields})
    system.update({k: other[1][k] for k in f.system})
    fields.update(dict(f.values))
    system.update(dict(f.system_values))


def switch_overrides(setting: str, switched: tuple[str, ...]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(scenario fields, per-system fields) that switch ``switched`` factors of ``setting`` to the
    other setting's values (what a sweep's ``[scenario]`` and ``[system]`` tables hold)."""
    paper_fields, paper_system = _defaults()
    other = (AUTHORS_FIELDS, AUTHORS_SYSTEM) if setting == "paper" else (paper_fields, paper_system)
    fields: dict[str, Any] = {}
    system: dict[str, Any] = {}
    for name in switched:
        _switch(_factor(name), other, fields, system)
    return fields, system


def scenario_for(setting: str, num_systems: int, switched: tuple[str, ...] = (), **overrides: Any) -> Scenario:
    """The scenario of ``setting`` with the factors in ``switched`` taken from the other setting
    (``paper`` <-> ``authors``); ``overrides`` replace scenario fields last."""
    if setting == "linearized":
        if switched:
            raise InvalidInputError("invalid `switched`: expected no factors, the linearized setting has no ablation")
        return Scenario.paper(num_systems=num_systems, plant="linear", **overrides)
    paper_fields, paper_system = _defaults()
    if setting == "paper":
        own, other = (paper_fields, paper_system), (AUTHORS_FIELDS, AUTHORS_SYSTEM)
    elif setting == "authors":
        own, other = (dict(AUTHORS_FIELDS), dict(AUTHORS_SYSTEM)), (paper_fields, paper_system)
    else:
        raise InvalidInputError(f"invalid `setting`: expected one of {', '.join(SETTINGS)}, got {setting!r}")
    fields, system = dict(own[0]), dict(own[1])
    system.setdefault("plant", "mountain_car")
    for name in switched:
        _switch(_factor(name), other, fields, system)
    fields.update(overrides)
    return Scenario.paper(num_systems=num_systems, system=system, **fields)


#: The heterogeneous fleets shipped in ``data/scenarios`` (each a ``[[systems]]`` list of loop classes).
FLEET_FILES = ("fleet3",)
#: The lossy fleet (issue 29, fixed before any run): ``fleet3``'s classes cycled to M systems,
#: system m of M at a path loss of LOSSY_PATH_LOSS_DB * m / (M - 1) dB beyond the paper's channel
#: (evenly spread: sensors up to 2.4 times as far for a path-loss exponent of 4), on a channel
#: whose fading keeps LOSSY_FADING_RHO from slot to slot (Jakes' J0(2 pi f_d T) at f_d T = 0.1).
#: On the paper's fixed 28.2 dBm uplink the farthest sensor reaches gamma_0 in 30% of its slots
#: on one sub-channel (above every class's critical rate, 12-21%), the nearer half in over 99%.
LOSSY_FLEET = "lossy"
LOSSY_PATH_LOSS_DB = 15.0
LOSSY_FADING_RHO = 0.9


def fleet_classes(fleet: str) -> list[dict[str, Any]]:
    """The loop classes of the shipped fleet ``fleet`` (``data/scenarios/<fleet>.toml``)."""
    if fleet not in FLEET_FILES:
        raise InvalidInputError(f"invalid `fleet`: expected one of {', '.join(FLEET_FILES)}, got {fleet!r}")
    path = resources.files("tailwncs") / "data" / "scenarios" / f"{fleet}.toml"
    return [s.model_dump(exclude_none=True) for s in Scenario.from_toml(str(path)).systems]


def fleet_systems(fleet: str, systems: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The systems of a scenario made a fleet: ``fleet`` a plant name keeps ``systems`` with that
    plant (M identical loops; for the paper setting's ``mountain_car``, unchanged), a shipped fleet
    (:data:`FLEET_FILES`) replaces them by its classes cycled to as many systems, ``lossy``
    (:data:`LOSSY_FLEET`) by ``fleet3``'s classes at path losses spread over the systems, and a
    path to a fleet TOML file (``.toml``) by that file's systems cycled to as many."""
    if isinstance(fleet, str) and fleet in NAMES["plant"]:
        return [{**s, "plant": fleet} for s in systems]
    if fleet == LOSSY_FLEET:
        classes, n = fleet_classes("fleet3"), len(systems)
        return [{**classes[i % len(classes)], "path_loss_db": LOSSY_PATH_LOSS_DB * i / max(n - 1, 1)} for i in range(n)]
    if isinstance(fleet, str) and fleet.endswith(".toml") and fleet not in FLEET_FILES:
        # A user's fleet file (`tailwncs design`): its classes cycled to as many systems.
        from pathlib import Path

        file_classes = [s.model_dump(exclude_none=True) for s in Scenario.from_toml(Path(fleet)).systems]
        return [file_classes[i % len(file_classes)] for i in range(len(systems))]
    if not isinstance(fleet, str) or fleet not in FLEET_FILES:
        raise InvalidInputError(
            f"invalid `fleet`: expected a plant ({', '.join(NAMES['plant'])}) or a shipped fleet "
            f"({', '.join((*FLEET_FILES, LOSSY_FLEET))}) or a fleet .toml file, got {fleet!r}"
        )
    classes = fleet_classes(fleet)
    return [classes[i % len(classes)] for i in range(len(systems))]


def fleet_scenario(fleet: str, num_systems: int, **overrides: Any) -> Scenario:
    """The paper setting with M identical mountain cars (``mountain_car``), or the classes of a
    shipped fleet (``fleet3``) cycled to M systems; ``overrides`` replace scenario fields."""
    base = scenario_for("paper", num_systems, **overrides)
    if fleet == "mountain_car":
        return base
    return base.replace(systems=fleet_systems(fleet, [s.model_dump() for s in base.systems]))


def check_experiment_args(runs: int | None, horizon: int, seed: int, executor: str) -> None:
    """The arguments reproduce and ablate share: ``runs`` None (the default) or an integer >= 2
    (confidence intervals need two runs; 0 is not "the default"), ``horizon`` >= 1, ``seed`` >= 0."""
    from .._convert import integer
    from .executors import EXECUTORS

    if runs is not None:
        integer(runs, "runs", minimum=2)
    integer(horizon, "horizon", minimum=1)
    integer(seed, "seed", minimum=0)
    if executor not in EXECUTORS:
        raise InvalidInputError(f"invalid `executor`: expected one of {', '.join(EXECUTORS)}, got {executor!r}")
