"""Conversion of Python inputs into the float64 arrays and scalars the extension takes."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import errors


def f64(x: ArrayLike, name: str) -> NDArray[np.float64]:
    """A float64 array view of ``x`` (no copy when it already is one, whatever its strides)."""
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise errors.InvalidInputError(f"invalid `{name}`: expected a numeric array, got {type(x).__name__}") from exc


def scalar(x: ArrayLike, name: str) -> float:
    """A Python float from a real scalar, naming ``name`` in the error."""
    a = f64(x, name)
    if a.ndim != 0 and a.size != 1:
        raise errors.InvalidInputError(f"invalid `{name}`: expected a scalar, got shape {a.shape}")
    return float(a.reshape(()))
