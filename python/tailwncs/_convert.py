"""Conversion of Python inputs into the float64 arrays, scalars and integers the extension takes.

Strict on purpose: booleans, strings, bytes, complex numbers and object arrays are refused where
real numbers are expected (numpy would silently read ``True`` as 1.0, ``"3"`` as 3.0 and drop the
imaginary part of a complex value); integers are accepted wherever reals are.
"""

from __future__ import annotations

import numbers
import re
from collections.abc import Mapping, Sequence
from typing import Any, NoReturn

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import errors

#: dtype kinds read as real numbers: signed and unsigned integers and floats.
_REAL_KINDS = "iuf"
_KIND_NAMES = {
    "b": "booleans",
    "c": "complex values",
    "O": "Python objects",
    "U": "strings",
    "S": "bytes",
    "M": "datetimes",
    "m": "timedeltas",
    "V": "raw records",
}

#: Largest |dB| (or |dBm|) accepted: 10^(3000/10) = 1e300 leaves headroom below the float64 limit
#: (1.8e308) for the products of the channel and the receiver, and 1e-300 is still a normal float.
DB_LIMIT = 3000.0
#: Largest ARIMA order entry accepted (the fit's Jacobian has n x (1 + p + q) entries).
ORDER_MAX = 10_000


def describe(x: Any) -> str:
    """A short description of ``x`` for an error message: its repr (cut) and type."""
    text = " ".join(repr(x).split())  # one line, whatever the repr
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(x).__name__})"


def f64(x: ArrayLike, name: str) -> NDArray[np.float64]:
    """A float64 array view of ``x`` (no copy when it already is one, whatever its strides).

    Refuses booleans, strings, complex values and anything else numpy would not store as integers
    or floats, with an :class:`~tailwncs.errors.InvalidInputError` naming ``name``."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64:
        return x
    if isinstance(x, (str, bytes)):
        raise errors.InvalidInputError(f"invalid `{name}`: expected a real number or array, got {describe(x)}")
    try:
        a = np.asarray(x)
    except (TypeError, ValueError, OverflowError) as exc:
        raise errors.InvalidInputError(
            f"invalid `{name}`: expected a rectangular array of real numbers, got {type(x).__name__}"
        ) from exc
    if a.dtype.kind not in _REAL_KINDS or (a.dtype.kind == "f" and isinstance(x, (list, tuple)) and _has_bool(x)):
        what = _KIND_NAMES.get(a.dtype.kind, f"dtype {a.dtype}") if a.dtype.kind not in _REAL_KINDS else "booleans"
        raise errors.InvalidInputError(f"invalid `{name}`: expected real numbers (ints or floats), got {what}")
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:  # pragma: no cover - iuf always converts
        raise errors.InvalidInputError(f"invalid `{name}`: expected real numbers, got dtype {a.dtype}") from exc


def _has_bool(x: list | tuple) -> bool:
    """Whether a nested list holds a bool (numpy reads [0.5, True] as floats)."""
    stack: list[Any] = [x]
    while stack:
        for v in stack.pop():
            if isinstance(v, (bool, np.bool_)):
                return True
            if isinstance(v, (list, tuple)):
                stack.append(v)
    return False


def scalar(x: ArrayLike, name: str) -> float:
    """A Python float from a real scalar (or a one-element array), naming ``name`` in the error."""
    if isinstance(x, float):
        return x
    if isinstance(x, numbers.Integral) and not isinstance(x, (bool, np.bool_)):
        try:
            return float(x)
        except OverflowError:
            raise errors.InvalidInputError(
                f"invalid `{name}`: expected a real number within the float range, got {describe(x)}"
            ) from None
    a = f64(x, name)
    if a.ndim != 0 and a.size != 1:
        raise errors.InvalidInputError(f"invalid `{name}`: expected a scalar, got shape {a.shape}")
    return float(a.reshape(()))


def integer(x: Any, name: str, minimum: int | None = None, maximum: int | None = None) -> int:
    """A Python int from an integer (a Python or numpy integer, not a bool and not a float such as
    1.7 or 2.0), within [``minimum``, ``maximum``] where given."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)):
        raise errors.InvalidInputError(f"invalid `{name}`: expected an integer, got {describe(x)}")
    v = int(x)
    if minimum is not None and v < minimum:
        raise errors.InvalidInputError(f"invalid `{name}`: expected an integer >= {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise errors.InvalidInputError(f"invalid `{name}`: expected an integer <= {maximum}, got {v}")
    return v


def _is_sequence(x: Any) -> bool:
    """A list-like of values: a sequence (not a str or bytes) or a 1-D array."""
    if isinstance(x, np.ndarray):
        return x.ndim == 1
    return isinstance(x, Sequence) and not isinstance(x, (str, bytes))


def order3(order: Any, name: str = "order") -> tuple[int, int, int]:
    """An ARIMA order ``(p, d, q)`` of three non-negative integers."""
    if not _is_sequence(order):
        raise errors.InvalidInputError(
            f"invalid `{name}`: expected (p, d, q) of non-negative ints, got {describe(order)}"
        )
    if len(order) != 3:
        raise errors.InvalidInputError(
            f"invalid `{name}`: expected (p, d, q) of non-negative ints, got {len(order)} values {describe(order)}"
        )
    p, d, q = (integer(v, name, maximum=ORDER_MAX) for v in order)
    if min(p, d, q) < 0:
        raise errors.InvalidInputError(f"invalid `{name}`: expected non-negative (p, d, q), got {(p, d, q)}")
    return p, d, q


def pair(x: Any, name: str) -> tuple[float, float]:
    """Two real numbers ``(lo, hi)`` from a sequence of length 2."""
    if not _is_sequence(x) or len(x) != 2:
        raise errors.InvalidInputError(f"invalid `{name}`: expected a pair (lo, hi) of real numbers, got {describe(x)}")
    return scalar(x[0], name), scalar(x[1], name)


def component(x: Any, name: str) -> str:
    """A component name (a str); anything else is an unknown component."""
    if not isinstance(x, str):
        raise errors.UnknownComponentError(f"invalid `{name}`: expected a name (str), got {describe(x)}")
    return x


def boolean_array(x: ArrayLike, name: str) -> NDArray[np.bool_]:
    """A bool array from booleans (or integers 0 / 1); strings, floats and others are refused."""
    if isinstance(x, (str, bytes)):
        raise errors.InvalidInputError(f"invalid `{name}`: expected booleans, got {describe(x)}")
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise errors.InvalidInputError(f"invalid `{name}`: expected a rectangular array of booleans") from exc
    if a.dtype.kind == "b":
        return a
    if a.dtype.kind in "iu" and np.all((a == 0) | (a == 1)):
        return a.astype(bool)
    raise errors.InvalidInputError(f"invalid `{name}`: expected booleans (or 0 / 1), got dtype {a.dtype}")


def check_psd(name: str, a: NDArray[np.float64]) -> None:
    """Refuses a square (or batch of square) finite matrix that is not symmetric positive
    semidefinite: asymmetry beyond 1e-10 of its largest entry (at least 1), or an eigenvalue below
    -1e-10 times its largest eigenvalue modulus (at least 1). Non-square or non-finite input is
    left to the shape and finiteness checks; a batch item is named ``name[i]``. Vectorized over
    the batch (2 x 2 eigenvalues in closed form), since it runs on every batched kernel call; one
    2 x 2 matrix (every unbatched call) takes the same steps on plain floats."""
    if a.ndim not in (2, 3) or a.shape[-1] != a.shape[-2] or a.shape[-1] == 0 or not np.all(np.isfinite(a)):
        return
    if a.shape == (2, 2):
        m00, m01, m10, m11 = (float(v) for v in a.ravel())
        sc = max(1.0, abs(m00), abs(m01), abs(m10), abs(m11))
        if abs(m01 - m10) / sc > 1e-10:
            _refuse_asymmetric(name, a, 0, 1)
        lo, top = _eig2_bounds(m00 / sc, 0.5 * (m01 + m10) / sc, m11 / sc)
        if lo < -1e-10 * max(1.0 / sc, top):
            _refuse_eigenvalue(name, lo * sc)
        return
    items = a.reshape(-1, *a.shape[-2:])
    scale = np.maximum(1.0, np.max(np.abs(items), axis=(1, 2)))
    ms = items / scale[:, None, None]  # entries in [-1, 1]: no overflow below
    asym = np.abs(ms - np.swapaxes(ms, 1, 2))
    bad = np.flatnonzero(np.any(asym > 1e-10, axis=(1, 2)))
    at = (lambda i: f"{name}[{i}]") if a.ndim == 3 else (lambda i: name)
    if bad.size:
        i = int(bad[0])
        r, c = np.unravel_index(int(np.argmax(asym[i])), items[i].shape)
        _refuse_asymmetric(at(i), items[i], int(r), int(c))
    sym = 0.5 * (ms + np.swapaxes(ms, 1, 2))
    if sym.shape[-1] == 2:
        lo, top = _eig2_bounds(sym[:, 0, 0], sym[:, 0, 1], sym[:, 1, 1])
    else:
        lam = np.linalg.eigvalsh(sym)
        lo, top = lam[:, 0], np.max(np.abs(lam), axis=1)
    bad = np.flatnonzero(lo < -1e-10 * np.maximum(1.0 / scale, top))
    if bad.size:
        i = int(bad[0])
        _refuse_eigenvalue(at(i), float(lo[i] * scale[i]))


def _eig2_bounds(m00: Any, m01: Any, m11: Any) -> tuple[Any, Any]:
    """Smallest eigenvalue and largest eigenvalue modulus of the symmetric [[m00, m01], [m01, m11]]
    (floats or arrays alike)."""
    half_tr = 0.5 * (m00 + m11)
    rad = np.hypot(0.5 * (m00 - m11), m01)
    return half_tr - rad, abs(half_tr) + rad


def _refuse_asymmetric(at: str, m: NDArray[np.float64], r: int, c: int) -> NoReturn:
    raise errors.InvalidInputError(
        f"invalid `{at}`: expected a symmetric positive semidefinite matrix, "
        f"got entry ({r},{c}) = {m[r, c]} but ({c},{r}) = {m[c, r]}"
    )


def _refuse_eigenvalue(at: str, lo: float) -> NoReturn:
    raise errors.InvalidInputError(
        f"invalid `{at}`: expected a symmetric positive semidefinite matrix, got smallest eigenvalue {lo:.6g}"
    )


def located(exc: errors.TailwncsError, where: str) -> errors.TailwncsError:
    """``exc`` (same class) with each ``invalid `field`:`` of its message located ``in where``
    (a file or other source), or ``where`` appended when the message names no field."""
    msg, n = re.subn(r"invalid `([^`]*)`:", lambda m: f"invalid `{m.group(1)}` in {where}:", str(exc))
    return type(exc)(msg if n else f"{msg} (in {where})")


_PLAIN = (float, int, str, bool, type(None))


def to_wire(obj: Any) -> Any:
    """``obj`` in the plain types the core's typed boundary (serde through pythonize) reads:
    arrays as nested lists, numpy scalars as Python scalars, tuples as lists."""
    t = type(obj)
    # Exact types first: this walks every field of every system of a configuration.
    if t in _PLAIN:
        return obj
    if t is dict:
        return {k: to_wire(v) for k, v in obj.items()}
    if t is np.ndarray:
        return obj.tolist()
    if t is list or t is tuple:
        return [to_wire(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Mapping):
        return {k: to_wire(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_wire(v) for v in obj]
    return obj


def scorer_inputs(net: Mapping[str, Any]) -> Any:
    """What a learned scheduler's scorer dict takes per system: 6 (the features) or 9 (the
    features, then the class descriptors): its ``features``, or where the dict does not say, its
    first layer's inputs (6 if it has none). Unchecked: the caller checks the value."""
    if "features" in net:
        return net["features"]
    try:
        return int(np.shape(net["layers"][0]["weight"])[1])
    except (KeyError, IndexError, TypeError):
        return 6
