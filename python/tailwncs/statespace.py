"""Plants from state-space models: python-control ``StateSpace`` objects and continuous
(``Ac``, ``Bc``) with a slot length ``dt``, discretized once into the (A, B) the core steps.

A continuous model dx/dt = Ac x + Bc u is sampled at the slot length by ``control.c2d`` (zero-order
hold by default: exact for the action the controller holds over a slot,
A = e^{Ac dt}, B = int_0^dt e^{Ac s} ds Bc, computed from the exponential of the augmented matrix
[[Ac, Bc], [0, 0]] dt by ``scipy.signal.cont2discrete``). python-control is the optional extra
``control``: it is imported inside the functions that need it, so ``import tailwncs`` works
without it, and without it they raise a :class:`~tailwncs._args.MissingExtraError` naming the
extra. docs/own_plant.md describes the fields and what each part of the simulator assumes.
"""

from __future__ import annotations

import functools
import math
from types import ModuleType
from typing import Any

import numpy as np

from ._args import EXTRAS, MissingExtraError
from ._convert import describe
from .errors import InvalidInputError
from .names import LIMITS

#: The methods of ``control.c2d`` a continuous model may be sampled with (``SystemConfig``'s
#: ``discretization``). ``zoh`` (the default) and ``euler`` keep the continuous state as the
#: discrete one; ``tustin``, ``backward_diff``, ``foh`` and ``impulse`` return a model in a
#: transformed state (python-control's C_d != C), which the simulator then steps and the sensor
#: sends. ``gbt`` is left out: it needs a weight alpha no field carries.
DISCRETIZATIONS: tuple[str, ...] = ("zoh", "euler", "tustin", "backward_diff", "foh", "impulse")

#: Largest spectral norm ||A||_2 of a discrete plant. A controlled slot x' = A x + B u cancels
#: terms of size ||A|| |x| down to a state of size |x|, losing log10 ||A|| of float64's ~16
#: significant digits; beyond 1e8 more than half of them go in every slot (and one open-loop slot
#: carries a state of 0.01 past the default divergence bound 1e6), so such a model is refused.
NORM_LIMIT = 1e8


def import_control() -> ModuleType:
    """The python-control module, or a MissingExtraError saying which extra to install."""
    try:
        import control
    except ImportError:
        extra = EXTRAS["control"]
        raise MissingExtraError(
            f"python-control models need the `{extra}` extra (python-control is not installed); "
            f"install it with: pip install 'tailwncs[{extra}]'"
        ) from None
    return control


def discretize(Ac: np.ndarray, Bc: np.ndarray, dt: float, method: str = "zoh") -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of ``control.c2d(ss(Ac, Bc, I, 0), dt, method)``: the continuous plant sampled at the
    slot length ``dt``. The shapes and values are checked by the caller (``SystemConfig``)."""
    import_control()  # before the cache, so that a missing extra is reported on every call
    a, b = _c2d(_key(Ac), _key(Bc), float(dt), method)
    return np.array(a, dtype=float), np.array(b, dtype=float)


def _key(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(x) for x in row) for row in np.asarray(m, dtype=float))


@functools.lru_cache(maxsize=512)
def _c2d(
    ac: tuple[tuple[float, ...], ...], bc: tuple[tuple[float, ...], ...], dt: float, method: str
) -> tuple[tuple[tuple[float, ...], ...], tuple[tuple[float, ...], ...]]:
    # Cached: a scenario asks its systems' matrices many times (validation, dimensions, the
    # core's input) and a fleet repeats one plant; the key is the exact values.
    control = import_control()
    A, B = np.array(ac), np.array(bc)
    d, n = B.shape
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported by the caller's check
            sysd = control.c2d(control.ss(A, B, np.eye(d), np.zeros((d, n))), dt, method=method)
    except np.linalg.LinAlgError:
        # The implicit methods invert I - a dt Ac (a = 1/2 for tustin, 1 for backward_diff): singular
        # when Ac has the eigenvalue 1 / (a dt).
        raise ValueError(
            f"`discretization` = {method!r} cannot sample `Ac` at `dt` = {dt:g}: I - a dt Ac is singular "
            "(Ac has an eigenvalue 1 / (a dt)); take another `dt` or method"
        ) from None
    return _key(sysd.A), _key(sysd.B)


def check_dims(d: int, n: int, what: str) -> None:
    """The core's limits on the state and action dimensions (``tailwncs.names.LIMITS``)."""
    dmax, nmax = LIMITS["state_dim"], LIMITS["action_dim"]
    if not 1 <= d <= dmax:
        raise ValueError(f"{what} has D = {d} states: the core simulates 1 <= D <= {dmax} (LIMITS['state_dim'])")
    if not 1 <= n <= nmax:
        raise ValueError(f"{what} has N = {n} inputs: the core simulates 1 <= N <= {nmax} (LIMITS['action_dim'])")


def check_step(A: np.ndarray, B: np.ndarray, Ac: np.ndarray | None, dt: float | None) -> None:
    """Refuse a discrete plant whose slot the float64 arithmetic cannot carry: a non-finite entry
    (the sampling of a continuous model overflowed) or ||A||_2 > :data:`NORM_LIMIT`. For a sampled
    continuous model the message names ``dt`` and the slot length that would do."""
    finite = bool(np.all(np.isfinite(A)) and np.all(np.isfinite(B)))
    norm = float(np.linalg.norm(A, 2)) if finite else math.inf
    if norm <= NORM_LIMIT:
        return
    if Ac is None or dt is None:
        raise ValueError(
            f"`A` has the spectral norm {norm:.3g} > {NORM_LIMIT:g}: one slot's step x' = A x + B u "
            "would lose more than half of float64's digits (rescale the states or shorten the slot)"
        )
    growth = float(np.max(np.linalg.eigvals(Ac).real))
    hint = ""
    if growth > 0:
        # rho(A) = e^{max Re lambda(Ac) dt} for zero-order hold: the slot at which it reaches the limit.
        hint = (
            f"; its fastest unstable pole, Re lambda = {growth:.4g}, grows by e^({growth * dt:.4g}) per slot: "
            f"take dt below about ln({NORM_LIMIT:g}) / {growth:.4g} = {math.log(NORM_LIMIT) / growth:.3g}"
        )
    what = (
        "its sampling overflows float64 (A has non-finite entries)"
        if not finite
        else f"its A has the spectral norm {norm:.3g} > {NORM_LIMIT:g}, so one slot's step x' = A x + B u "
        "would lose more than half of float64's digits"
    )
    raise ValueError(f"`dt` = {dt:g} makes the sampled plant numerically unstable: {what}{hint}")


def from_statespace(sys: Any, dt: float | None, method: str) -> dict[str, Any]:
    """SystemConfig fields of a python-control ``StateSpace``: a continuous model's (``Ac``,
    ``Bc``, ``dt``, ``discretization``), a discrete one's (``A``, ``B``, ``dt``: its own sampling
    time, or ``dt`` when the model's is unspecified). C and D are not used: the uplink carries the
    whole state (docs/own_plant.md)."""
    control = import_control()
    if not isinstance(sys, control.StateSpace):
        if isinstance(sys, control.TransferFunction):
            hint = (
                ": a transfer function's states are a realization's choice; convert it with control.ss and "
                "check that its states are the ones the sensors measure"
            )
        elif isinstance(sys, control.NonlinearIOSystem):
            hint = ": linearize it at an operating point first (sys.linearize(xeq, ueq))"
        else:
            hint = ""
        raise InvalidInputError(f"invalid `sys`: expected a control.StateSpace, got {describe(sys)}{hint}")
    if method not in DISCRETIZATIONS:
        raise InvalidInputError(
            f"invalid `method`: expected one of {', '.join(DISCRETIZATIONS)} (control.c2d's), got {describe(method)}"
        )
    if dt is not None and (isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating))):
        raise InvalidInputError(f"invalid `dt`: expected the slot length (a real number > 0), got {describe(dt)}")
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise InvalidInputError(f"invalid `dt`: expected the slot length (a real number > 0), got {dt!r}")
    A, B = np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float)
    try:
        check_dims(A.shape[0], B.shape[1], "the model")
    except ValueError as exc:
        raise InvalidInputError(f"invalid `sys`: {exc}") from None
    if sys.dt is None:
        raise InvalidInputError(
            "invalid `sys`: its timebase is unspecified (dt = None); give a continuous model (dt = 0) "
            "or a discrete one (dt = its sampling time)"
        )
    if control.isctime(sys, strict=True):
        if dt is None:
            raise InvalidInputError(
                "invalid `dt`: a continuous model needs the slot length `dt` (in its time unit) to be sampled at"
            )
        return {"plant": "linear", "Ac": A, "Bc": B, "dt": float(dt), "discretization": method}
    own = None if sys.dt is True else float(sys.dt)  # dt = True: discrete, sampling time unspecified
    if own is not None and dt is not None and not math.isclose(own, dt, rel_tol=1e-12):
        raise InvalidInputError(
            f"invalid `dt`: the model is discrete with its own sampling time {own:g}, got dt = {dt:g} "
            "(resampling is not done here: give the continuous model)"
        )
    if method != "zoh":
        raise InvalidInputError(f"invalid `method`: the model is already discrete, got method = {method!r}")
    return {"plant": "linear", "A": A, "B": B, "dt": own if own is not None else dt}
