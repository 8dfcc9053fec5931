"""What a controller's policy observes: numpy reference of ``crates/tailcore/src/observation.rs``.

The input is the state used, then ln(beta) (``"state+age"``), then ln(1 + tr Sigma)
(``"state+age+cov"``): beta the AoI after the slot's reception, Sigma the MMSE covariance V on a
reception, the predictor's Psi otherwise, 0 in warm-up (docs/model.md "Age-aware observations").
Scalar logarithms go through :mod:`math` (the C library's, as Rust's ``ln``/``ln_1p``), so the
features do not depend on numpy's SIMD path.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import UnknownComponentError
from ._linalg import trace

Array = NDArray[np.float64]

#: The extra inputs after the D state entries.
EXTRA = {"state": 0, "state+age": 1, "state+age+cov": 2}


def observation(spec: Mapping[str, Any]) -> str:
    obs = str(spec.get("observation", "state"))
    if obs not in EXTRA:
        raise UnknownComponentError(
            f"invalid `observation`: expected one of 'state', 'state+age', 'state+age+cov', got \"{obs}\""
        )
    return obs


def extra_inputs(spec: Mapping[str, Any]) -> int:
    return EXTRA[observation(spec)]


def age_feature(beta: float) -> float:
    return math.log(max(float(beta), 1.0))


def cov_feature(cov_trace: float) -> float:
    return math.log1p(max(float(cov_trace), 0.0))


def policy_input(spec: Mapping[str, Any], x: Array, beta: float, cov: Array) -> Array:
    """The policy's input for the state used ``x``, its AoI ``beta`` and its covariance ``cov``."""
    extra = extra_inputs(spec)
    feats = []
    if extra >= 1:
        feats.append(age_feature(beta))
    if extra >= 2:
        feats.append(cov_feature(trace(cov)))
    return np.concatenate([np.asarray(x, dtype=np.float64), np.array(feats)]) if feats else x
