"""tailwncs: fast communication-and-control co-design for wireless networked control systems.

``tailwncs.kernels`` are the Rust core's kernels, ``tailwncs.reference`` their numpy reference.
"""

from __future__ import annotations

from . import errors, kernels
from ._tailcore import __version__
from .errors import (
    InternalError,
    InvalidInputError,
    NoStabilizingSolutionError,
    NotPositiveDefiniteError,
    NotSchurStableError,
    NumericalError,
    PlantMismatchWarning,
    ResourceLimitError,
    SingularMatrixError,
    TailwncsError,
    UnknownComponentError,
)
from .scenario import Scenario, SystemConfig
from .sim import METHODS, Method, Result, load_result, simulate


def simd_paths() -> dict[str, str]:
    """The SIMD build each multi-build kernel of the core runs (``rng``, ``mlp``, ``voi``, ``arima_lanes``)
    and what ``TAILWNCS_SIMD`` requested (``auto`` when unset).

    Every build gives the same bits; ``TAILWNCS_SIMD=portable|avx2|avx512`` forces one, read once
    per process, so that one machine can check every path. Raises ``InvalidInputError`` naming the
    variable for an unknown value or a path this CPU cannot run.
    """
    from . import _tailcore

    return dict(_tailcore.simd_paths())


# A bad TAILWNCS_SIMD fails here, at import, rather than silently running another path.
simd_paths()


def sweep(spec, out, executor: str = "local", address: str | None = None, progress: bool = True):  # noqa: ANN001, ANN201
    """Run or resume a parameter sweep (a TOML path, a dict or a SweepSpec) into the Parquet store
    ``out`` on the ``local`` or ``ray`` executor; returns the rows as a pyarrow Table. See
    :mod:`tailwncs.experiments.sweep`."""
    from .experiments.sweep import sweep as _sweep

    return _sweep(spec, out, executor=executor, address=address, progress=progress)


__all__ = [
    "METHODS",
    "Method",
    "Result",
    "Scenario",
    "SystemConfig",
    "load_result",
    "simd_paths",
    "simulate",
    "sweep",
    "InternalError",
    "InvalidInputError",
    "NoStabilizingSolutionError",
    "NotPositiveDefiniteError",
    "NotSchurStableError",
    "NumericalError",
    "PlantMismatchWarning",
    "ResourceLimitError",
    "SingularMatrixError",
    "TailwncsError",
    "UnknownComponentError",
    "__version__",
    "errors",
    "kernels",
]
