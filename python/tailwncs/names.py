"""The core's names and limits, read once from the extension: the one source of every list of
component names, command-line choice, grid and error message on the Python side.

The Rust core keeps each kind's names in one table (``tailcore::config::names``) and each limit
in one constant (``tailcore::config::limits``); nothing here types them again. Adding a scheduler
or a predictor to the core adds it here, to the command line's choices and to the leaderboard.
"""

from __future__ import annotations

from types import MappingProxyType

from . import _tailcore

#: Every table of names, by kind: ``scheduler``, ``predictor``, ``plant``, ``tail``, ``channel``,
#: ``power``, ``receiver``, ``arima_data``, ``gpr_data``, ``gpr_hyper``, ``gpr_kernel``,
#: ``gpr_target``, ``observation``, ``activation``, ``policy_kind``, ``training_predictor`` (the
#: predictors the training environments run).
NAMES: MappingProxyType[str, tuple[str, ...]] = MappingProxyType(
    {kind: tuple(values) for kind, values in _tailcore.names()}
)

#: Every limit of one call, by name: ``channels`` (sub-channels C), ``voi_horizon`` (H),
#: ``shadow_predictors``, ``age_bins`` (of the prediction-error accumulator), ``memory_bytes``
#: (outputs and trajectories), ``plant_slots`` (runs x M x K), ``threads``, ``state_dim`` (D),
#: ``action_dim`` (N).
LIMITS: MappingProxyType[str, int] = MappingProxyType(dict(_tailcore.limits()))

#: The schedulers a simulation may be given (scheduler/ in the core, one file each).
SCHEDULERS: tuple[str, ...] = NAMES["scheduler"]
#: The predictors: the core's kinds, and the residual GP as ``gpr_residual``.
PREDICTORS: tuple[str, ...] = NAMES["predictor"]
#: The predictors the training environments run between receptions (``tailwncs.rl.information``,
#: the core's ``information.rs``: these four, not ARIMA); ``tailwncs train --predictor``'s choices.
TRAINING_PREDICTORS: tuple[str, ...] = NAMES["training_predictor"]
#: What a policy observes after the state, in the order of its extra inputs (0, 1, 2).
OBSERVATION_NAMES: tuple[str, ...] = NAMES["observation"]

#: Age bins (AoI 1..AGE_BINS, the last holding every older age) of the prediction error.
AGE_BINS: int = LIMITS["age_bins"]
#: Plant-slots (runs x M x K) one call may simulate.
PLANT_SLOT_LIMIT: int = LIMITS["plant_slots"]
#: Memory the outputs and recorded trajectories of one call may take, in bytes.
MEMORY_LIMIT_BYTES: int = LIMITS["memory_bytes"]
#: Most shadow predictors of one call.
SHADOW_LIMIT: int = LIMITS["shadow_predictors"]


def names() -> dict[str, tuple[str, ...]]:
    """Every table of names of the core, by kind (a copy)."""
    return dict(NAMES)


def limits() -> dict[str, int]:
    """Every limit of the core, by name (a copy)."""
    return dict(LIMITS)
