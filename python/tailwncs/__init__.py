"""tailwncs: fast communication-and-control co-design for wireless networked control systems.

``tailwncs.kernels`` are the Rust core's kernels, ``tailwncs.reference`` their numpy reference.
"""

from __future__ import annotations

from . import errors, kernels
from ._tailcore import __version__
from .errors import (
    InvalidInputError,
    NoStabilizingSolutionError,
    NotPositiveDefiniteError,
    NotSchurStableError,
    NumericalError,
    SingularMatrixError,
    TailwncsError,
    UnknownComponentError,
)
from .scenario import Scenario, SystemConfig
from .sim import METHODS, Method, Result, simulate

__all__ = [
    "METHODS",
    "Method",
    "Result",
    "Scenario",
    "SystemConfig",
    "simulate",
    "InvalidInputError",
    "NoStabilizingSolutionError",
    "NotPositiveDefiniteError",
    "NotSchurStableError",
    "NumericalError",
    "SingularMatrixError",
    "TailwncsError",
    "UnknownComponentError",
    "__version__",
    "errors",
    "kernels",
]
