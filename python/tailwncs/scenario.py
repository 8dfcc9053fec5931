"""Scenario: every parameter of a WNCS simulation, validated, with the paper's defaults.

``Scenario.paper(num_systems=M, **overrides)`` gives the setting of Section V as the paper writes
it: M nonlinear mountain cars sharing one Rayleigh-fading uplink, controlled by the policies
trained on that plant; ``Scenario.paper(M, plant="linear")`` the linearized plant of eq. (31)
with its own policies. Each system may have its own plant (heterogeneous fleets). Scenarios load
from and save to TOML and JSON.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tomli_w
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, Strict, ValidationError, model_validator

from . import statespace
from ._args import MissingExtraError
from ._convert import DB_LIMIT, ORDER_MAX, describe, located
from .errors import InvalidInputError, ResourceLimitError, TailwncsError, UnknownComponentError
from .names import NAMES
from .policy import GATE_LOAD

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


# --- strict input types ---------------------------------------------------------------------------
# Pydantic's lax mode reads True as 1.0, "3" as 3.0 and 10.0 as the integer 10; these validators
# accept exactly Python / numpy integers and floats (integers also where reals are expected) and
# refuse booleans, strings, bytes, complex numbers and everything else, naming the expected type.


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _real(v: Any) -> float:
    if not _is_real(v):
        raise ValueError(f"expected a real number (int or float), got {describe(v)}")
    try:
        return float(v)
    except OverflowError:
        raise ValueError(f"expected a real number within the float range, got {describe(v)}") from None


def _integer(v: Any) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"expected an integer, got {describe(v)}")
    return int(v)


def _rows(v: Any, ndim: int) -> Any:
    """A numpy array (of real dtype) as nested lists; sequences pass through to the item checks."""
    if isinstance(v, np.ndarray):
        if v.dtype.kind not in "iuf":
            raise ValueError(f"expected real numbers, got an array of dtype {v.dtype}")
        if v.ndim != ndim:
            raise ValueError(f"expected a {ndim}-dimensional array, got shape {v.shape}")
        return v.tolist()
    if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, Sequence):
        raise ValueError(
            f"expected a {'matrix (a list of rows)' if ndim == 2 else 'list'} of real numbers, got {describe(v)}"
        )
    return v


def _vector(v: Any) -> list[float]:
    v = _rows(v, 1)
    for j, x in enumerate(v):
        if not _is_real(x):
            raise ValueError(f"expected a list of real numbers, got entry [{j}] = {describe(x)}")
    return [_real(x) for x in v]


def _matrix(v: Any) -> list[list[float]]:
    v = _rows(v, 2)
    out = []
    for i, row in enumerate(v):
        if isinstance(row, np.ndarray):
            row = row.tolist()
        if isinstance(row, (str, bytes, Mapping)) or not isinstance(row, Sequence):
            raise ValueError(f"expected a matrix (a list of rows) of real numbers, got row [{i}] = {describe(row)}")
        for j, x in enumerate(row):
            if not _is_real(x):
                raise ValueError(f"expected a matrix of real numbers, got entry [{i}][{j}] = {describe(x)}")
        out.append([_real(x) for x in row])
    return out


def _tuple_input(v: Any) -> Any:
    if isinstance(v, np.ndarray) and v.ndim == 1:
        return tuple(v.tolist())
    if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, Sequence):
        raise ValueError(f"expected a list of values, got {describe(v)}")
    return tuple(v)


def _db(v: float) -> float:
    if not (math.isfinite(v) and abs(v) <= DB_LIMIT):
        raise ValueError(
            f"expected a dB value whose linear value is finite and nonzero (|x| <= {DB_LIMIT:g}), got {v:g}"
        )
    return v


#: A real number: an int or a float, never a bool or a string.
Real = Annotated[float, BeforeValidator(_real)]
#: An integer: never a bool, a float (even 2.0) or a string.
Int = Annotated[int, BeforeValidator(_integer)]
#: A dB (or dBm) value whose power of ten is a finite, normal float.
Db = Annotated[float, BeforeValidator(lambda v: _db(_real(v)))]
Matrix = Annotated[list[list[float]], BeforeValidator(_matrix)]
Vector = Annotated[list[float], BeforeValidator(_vector)]
Name = Annotated[str, Strict()]
_Order = Annotated[Int, Field(ge=0, le=ORDER_MAX)]

# GPR hyperparameters chosen by maximizing the log marginal likelihood on pilot trajectories:
# see python/tailwncs/data/gpr_defaults.toml for the values' provenance.
GPR_DEFAULTS = {"h": 0.8544, "l": 0.3066, "s": 59.12, "noise": 0.01807}

#: Largest fleet accepted (a documented cap): a scenario holds one validated SystemConfig per
#: system, and the scheduler's per-slot work is linear in M.
MAX_SYSTEMS = 10_000


def mountain_car_linearization(alpha: float = 0.0025, b: float = 3.0) -> tuple[Matrix, Matrix]:
    """A, B of eq. (31): the mountain car linearized at [pi/(2b), 0]."""
    return [[1.0 + alpha * b, 1.0], [alpha * b, 1.0]], [[1.0], [1.0]]


#: Each nonlinear plant's parameters (SystemConfig fields) and their defaults: the cart-pole is
#: gymnasium's ``CartPole-v1`` (``length`` is half the pole's length, as there; ``dt`` its
#: ``tau``), the pendulum takes ``Pendulum-v1``'s g, m, l and dt (its own dynamics are a point
#: mass, not that rod: docs/own_plant.md). The core's ``CartPole::default`` /
#: ``Pendulum::default`` are the same numbers.
PLANT_PARAMS: dict[str, dict[str, float]] = {
    "cart_pole": {"gravity": 9.8, "masscart": 1.0, "masspole": 0.1, "length": 0.5, "dt": 0.02},
    "pendulum": {"gravity": 10.0, "mass": 1.0, "length": 1.0, "damping": 0.0, "dt": 0.05},
}
#: The default initial state of each nonlinear plant of :data:`PLANT_PARAMS` (the linear plant's
#: and the mountain car's is [-1.5, 0, ...]): the pole or pendulum 0.1 rad from upright, inside
#: the region where the linearization's LQR catches it under the default action box.
PLANT_X0: dict[str, list[float]] = {"cart_pole": [0.0, 0.0, 0.1, 0.0], "pendulum": [0.1, 0.0]}


def cart_pole_linearization(
    gravity: float = 9.8, masscart: float = 1.0, masspole: float = 0.1, length: float = 0.5, dt: float = 0.02
) -> tuple[Matrix, Matrix]:
    """A, B of the cart-pole's explicit Euler step (``tailcore::config::CartPole``, gymnasium's
    ``CartPole-v1``) linearized exactly at the upright x = 0, u = 0. With M = m_c + m_p and
    h = 4/3 - m_p / M the accelerations' derivatives there are dthetaacc/dtheta = g / (l h),
    dthetaacc/du = -1 / (M l h), dxacc/dtheta = -m_p g / (M h), dxacc/du = (1 + m_p / (M h)) / M
    (the angular-velocity derivatives carry theta_dot and vanish), so A = I + dt J, B = dt b."""
    total = masspole + masscart
    h = 4.0 / 3.0 - masspole / total
    A = [
        [1.0, dt, 0.0, 0.0],
        [0.0, 1.0, -dt * masspole * gravity / (total * h), 0.0],
        [0.0, 0.0, 1.0, dt],
        [0.0, 0.0, dt * gravity / (length * h), 1.0],
    ]
    B = [[0.0], [dt * (1.0 + masspole / (total * h)) / total], [0.0], [-dt / (total * length * h)]]
    return A, B


def pendulum_linearization(
    gravity: float = 10.0, mass: float = 1.0, length: float = 1.0, damping: float = 0.0, dt: float = 0.05
) -> tuple[Matrix, Matrix]:
    """A, B of the pendulum's explicit Euler step at the upright: theta'' = (g / l) sin(theta) -
    damping theta' + u / (m l^2) gives A = [[1, dt], [dt g / l, 1 - dt damping]], B = [0, dt / (m l^2)]."""
    return [[1.0, dt], [dt * gravity / length, 1.0 - dt * damping]], [[0.0], [dt / (mass * length * length)]]


def _finite(name: str, a: np.ndarray) -> None:
    if not np.all(np.isfinite(a)):
        raise ValueError(f"`{name}` must be finite")


def _array(name: str, v: Any) -> np.ndarray:
    try:
        return np.asarray(v, dtype=float)
    except ValueError:
        raise ValueError(f"`{name}` must be a rectangular matrix/vector of numbers") from None


def _psd(name: str, a: np.ndarray) -> None:
    if not np.allclose(a, a.T, rtol=1e-10, atol=1e-12):
        raise ValueError(f"`{name}` must be symmetric")
    lam = np.linalg.eigvalsh(a)
    if lam.min() < -1e-12 * max(1.0, float(np.abs(lam).max())):
        raise ValueError(f"`{name}` must be positive semidefinite (smallest eigenvalue {lam.min():.3g})")


def jakes_rho(doppler_hz: float, slot_s: float) -> float:
    """Jakes' slot-to-slot correlation of a fading coefficient, rho = J0(2 pi f_d T), for a
    maximum Doppler shift ``doppler_hz`` and a slot of ``slot_s`` seconds (Jakes, "Microwave
    Mobile Communications", 1974; the first-order Gauss-Markov channel of ``fading_rho``).

    J0(x) = (1/pi) int_0^pi cos(x sin t) dt, by the trapezoid rule on 256 points: the integrand
    is smooth and pi-periodic, so the rule converges geometrically (to round-off for x < 100).
    Refused when rho would be negative (f_d T beyond J0's first zero, 0.383): then the fading
    decorrelates within a slot and ``fading_rho = 0`` is the model."""
    for name, v in (("doppler_hz", doppler_hz), ("slot_s", slot_s)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InvalidInputError(f"invalid `{name}`: expected a finite number >= 0, got {v!r}")
    x = 2.0 * math.pi * float(doppler_hz) * float(slot_s)
    if x > 100.0:
        raise InvalidInputError(f"invalid `doppler_hz`: 2 pi f_d T = {x:g} decorrelates the fading within a slot")
    t = np.pi * np.arange(256) / 256
    rho = float(np.mean(np.cos(x * np.sin(t))))
    if rho < 0:
        raise InvalidInputError(
            f"invalid `doppler_hz`: J0(2 pi f_d T) = {rho:.3f} < 0 (f_d T = {x / (2 * math.pi):.3f} beyond J0's "
            "first zero): use fading_rho = 0"
        )
    return rho if rho < 1.0 else 1.0 - 2.0**-52  # f_d T = 0: static, the closest rho below 1


class SystemConfig(BaseModel):
    """One plant of the fleet with its cost weights. ``A``, ``B`` are the model the controller and
    scheduler use; for ``mountain_car`` they must be its linearization (the default).

    A linear plant may instead be given in continuous time, dx/dt = Ac x + Bc u, by ``Ac``, ``Bc``
    and the slot length ``dt``: (A, B) are then ``control.c2d`` of it with ``discretization``
    (zero-order hold by default; needs the ``control`` extra), computed once per distinct model.
    :meth:`from_control` builds one from a python-control ``StateSpace``; docs/own_plant.md
    describes the fields."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    plant: Literal["linear", "mountain_car", "cart_pole", "pendulum"] = "linear"
    alpha: Real = 0.0025
    b: Real = 3.0
    #: The cart-pole's and the pendulum's parameters (:data:`PLANT_PARAMS`; None: the plant's
    #: default, given on another plant: an error): gravity, the cart's and the pole's masses,
    #: the pole's half-length (the cart-pole) or the pendulum's length, the pendulum's mass and
    #: viscous damping. Their slot length is ``dt``.
    gravity: Annotated[Real, Field(allow_inf_nan=False)] | None = None
    masscart: Annotated[Real, Field(gt=0, allow_inf_nan=False)] | None = None
    masspole: Annotated[Real, Field(gt=0, allow_inf_nan=False)] | None = None
    mass: Annotated[Real, Field(gt=0, allow_inf_nan=False)] | None = None
    length: Annotated[Real, Field(gt=0, allow_inf_nan=False)] | None = None
    damping: Annotated[Real, Field(ge=0, allow_inf_nan=False)] | None = None
    A: Matrix | None = None
    B: Matrix | None = None
    W: Matrix | None = None
    noise_var: Annotated[Real, Field(ge=0, allow_inf_nan=False)] = 0.02
    Q: Matrix | None = None
    Y: Matrix | None = None
    eta: Vector | None = None
    #: Tail indicator f of the stability cost: ``any`` |x_d| > eta_d (eq. 8, docs/model.md "Costs"), ``position``
    #: |x_0| > eta_0 (the authors' RL reward), ``directional`` (the authors' ``cal_cost``: f = 0
    #: only when |x_0| <= eta_0 and the velocity lies in the band of width eta_1 pointing back
    #: toward the origin).
    tail: Literal["any", "position", "directional"] = "any"
    x0: Vector | None = None
    #: A continuous-time linear plant dx/dt = Ac x + Bc u (instead of ``A``, ``B``), sampled at
    #: ``dt`` with ``discretization``.
    Ac: Matrix | None = None
    Bc: Matrix | None = None
    #: The slot length (in the model's time unit): required with ``Ac``, ``Bc``; with ``A``, ``B``
    #: the sampling time they were computed at (recorded only); the cart-pole's and the
    #: pendulum's Euler step (seconds; None: 0.02 and 0.05). Every system giving one (or stepping
    #: by one) must give the same: the fleet shares the uplink's slots.
    dt: Annotated[Real, Field(gt=0, allow_inf_nan=False)] | None = None
    #: A method of ``control.c2d`` (``statespace.DISCRETIZATIONS``); ``zoh`` when ``Ac`` is given
    #: without one.
    discretization: Literal["zoh", "euler", "tustin", "backward_diff", "foh", "impulse"] | None = None
    #: Mean path loss of the system's uplink in dB (its sensor's distance from the base station):
    #: the fading's mean power gain is 10^(-path_loss_db / 10) (0: the paper's channel;
    #: docs/model.md, "Channel"). Under fixed power a loss below gamma_0 is a lost packet.
    path_loss_db: Db = 0.0
    #: This system's own policy for the roles a method names, ``{role: policy}`` with role ``tail``,
    #: ``classic`` or ``aware`` and a shipped name or JSON path (in a TOML ``policies = {aware =
    #: "p.json"}``). A role not given runs the scenario's ``<role>_policy``, else the shipped
    #: policy of the role trained on the plant. ``tailwncs train --config`` writes a fleet with one
    #: per class.
    policies: dict[Literal["tail", "classic", "aware"], Name] | None = None

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            _raise_missing_extra(exc)
            raise InvalidInputError(_describe(exc, "system")) from None

    @classmethod
    def from_control(cls, sys: Any, dt: float | None = None, *, method: str = "zoh", **fields: Any) -> SystemConfig:
        """The system of a python-control ``StateSpace`` (needs the ``control`` extra).

        A continuous model (``sys.dt == 0``) is kept as ``Ac``, ``Bc`` and sampled at the slot
        length ``dt`` with ``control.c2d``'s ``method`` (zero-order hold by default); a discrete
        one gives ``A``, ``B`` and its own sampling time as ``dt`` (a different ``dt`` is an
        error). The model's C and D are not used: the uplink carries the whole state, and the
        stability cost weighs it by ``Q`` (``Q = C^T C`` weighs the outputs). ``fields`` are the
        other SystemConfig fields (``W`` or ``noise_var``, ``Q``, ``Y``, ``eta``, ``x0``,
        ``tail``), defaulted as for any linear plant."""
        if "discretization" in fields:
            raise InvalidInputError("invalid `discretization`: name control.c2d's method as `method` here")
        taken = sorted(set(fields) & {"plant", "A", "B", "Ac", "Bc", "alpha", "b"})
        if taken:
            raise InvalidInputError(
                f"invalid `{taken[0]}`: expected it from the model `sys`, got it given too (fields: {taken})"
            )
        return cls(**statespace.from_statespace(sys, dt, method), **fields)

    @model_validator(mode="before")
    @classmethod
    def _default_discretization(cls, data: Any) -> Any:
        # A continuous model without a method is zero-order held: written out, so that a system
        # read back from its own dump (or given "zoh" explicitly) is the same system.
        if isinstance(data, Mapping) and data.get("Ac") is not None and data.get("discretization") is None:
            data = {**data, "discretization": "zoh"}
        return data

    @model_validator(mode="after")
    def _check(self) -> SystemConfig:
        self._check_continuous()
        A, B = self.matrices()[:2]
        d, n = B.shape
        if A.shape != (d, d):
            raise ValueError(f"`A` must be square with as many rows as `B`: got A {A.shape}, B {B.shape}")
        if self.plant == "mountain_car" and (d, n) != (2, 1):
            raise ValueError(f"the mountain car has D = 2, N = 1: got A {A.shape}, B {B.shape}")
        if self.plant == "mountain_car" and self.dt is not None:
            raise ValueError("`dt` is for a linear plant: the mountain car is a map of one slot, without a time unit")
        want = {"cart_pole": (4, 1), "pendulum": (2, 1)}.get(self.plant)
        if want is not None and (d, n) != want:
            raise ValueError(f"the {self.plant} has D = {want[0]}, N = {want[1]}: got A {A.shape}, B {B.shape}")
        own = PLANT_PARAMS.get(self.plant, {})
        for name in ("gravity", "masscart", "masspole", "mass", "length", "damping"):
            if getattr(self, name) is not None and name not in own:
                users = " and the ".join(p for p, params in PLANT_PARAMS.items() if name in params)
                raise ValueError(f"`{name}` is a parameter of the {users}, not of plant = {self.plant!r}")
        statespace.check_dims(d, n, "the plant")
        _, _, W, Q, Y, eta, x0 = self.matrices()
        for name, m, shape in (("W", W, (d, d)), ("Q", Q, (d, d)), ("Y", Y, (n, n))):
            if m.shape != shape:
                raise ValueError(f"`{name}` must have shape {shape}, got {m.shape}")
            _finite(name, m)
            _psd(name, m)
        if np.linalg.eigvalsh(Y).min() <= 0:
            raise ValueError("`Y` must be positive definite (Y > 0)")
        for name, v in (("eta", eta), ("x0", x0)):
            if v.shape != (d,):
                raise ValueError(f"`{name}` must have {d} entries, got {v.shape}")
            _finite(name, v)
        if np.any(eta < 0):
            raise ValueError("`eta` must be >= 0")
        if self.tail == "directional" and d != 2:
            raise ValueError(f"`tail` = 'directional' needs D = 2 (position, velocity), got D = {d}")
        if self.Ac is None:
            _finite("A", A)
            _finite("B", B)
        statespace.check_step(A, B, _array("Ac", self.Ac) if self.Ac is not None else None, self.dt)
        return self

    def _check_continuous(self) -> None:
        """The continuous model's fields: all of (``Ac``, ``Bc``, ``dt``), on a linear plant
        without ``A``, ``B``; shapes and values checked before they are sampled."""
        if self.Ac is None and self.Bc is None:
            if self.discretization is not None:
                raise ValueError("`discretization` is for a continuous model: give `Ac`, `Bc` and `dt` with it")
            return
        if self.Ac is None or self.Bc is None:
            raise ValueError("give both `Ac` and `Bc` (a continuous model), or neither")
        if self.A is not None or self.B is not None:
            raise ValueError("give the discrete `A`, `B` or the continuous `Ac`, `Bc` with `dt`, not both")
        if self.plant != "linear":
            raise ValueError(f"`Ac`, `Bc` are a linear plant's, got plant = {self.plant!r}")
        if self.dt is None:
            raise ValueError("a continuous model (`Ac`, `Bc`) needs `dt`, the slot length it is sampled at")
        Ac, Bc = _array("Ac", self.Ac), _array("Bc", self.Bc)
        if Ac.ndim != 2 or Bc.ndim != 2:
            raise ValueError(f"`Ac` and `Bc` must be matrices, got shapes {Ac.shape}, {Bc.shape}")
        if Ac.shape[0] != Ac.shape[1]:
            raise ValueError(f"`Ac` must be square, got shape {Ac.shape}")
        if Bc.shape[0] != Ac.shape[0]:
            raise ValueError(f"`Bc` must have as many rows as `Ac` (D = {Ac.shape[0]}), got shape {Bc.shape}")
        statespace.check_dims(Ac.shape[0], Bc.shape[1], "the plant")
        _finite("Ac", Ac)
        _finite("Bc", Bc)

    def matrices(self) -> tuple[np.ndarray, ...]:
        """(A, B, W, Q, Y, eta, x0) as arrays, defaults filled in; a continuous model's (A, B) are
        its sampling at ``dt`` (:func:`tailwncs.statespace.discretize`)."""
        if self.Ac is not None and self.Bc is not None and self.dt is not None:
            a0, b0 = statespace.discretize(
                _array("Ac", self.Ac), _array("Bc", self.Bc), self.dt, self.discretization or "zoh"
            )
        elif self.A is None and self.B is None:
            if self.plant == "cart_pole":
                a0, b0 = cart_pole_linearization(**self.plant_params())
            elif self.plant == "pendulum":
                a0, b0 = pendulum_linearization(**self.plant_params())
            else:
                a0, b0 = mountain_car_linearization(self.alpha, self.b)
        else:
            if self.A is None or self.B is None:
                raise ValueError("give both `A` and `B`, or neither (the plant's linearization)")
            a0, b0 = self.A, self.B
        A = _array("A", a0)
        B = _array("B", b0)
        if A.ndim != 2 or B.ndim != 2:
            raise ValueError(f"`A` and `B` must be matrices, got shapes {A.shape}, {B.shape}")
        d, n = B.shape
        W = _array("W", self.W) if self.W is not None else self.noise_var * np.eye(d)
        Q = _array("Q", self.Q) if self.Q is not None else np.eye(d)
        Y = _array("Y", self.Y) if self.Y is not None else np.eye(n)
        eta = _array("eta", self.eta) if self.eta is not None else np.full(d, 0.1)
        if self.x0 is not None:
            x0 = _array("x0", self.x0)
        elif self.plant in PLANT_X0 and d == len(PLANT_X0[self.plant]):
            x0 = np.array(PLANT_X0[self.plant])
        else:
            x0 = np.array([-1.5] + [0.0] * (d - 1))
        return A, B, W, Q, Y, eta, x0

    def plant_params(self) -> dict[str, float]:
        """The cart-pole's or the pendulum's parameters, defaults filled in (:data:`PLANT_PARAMS`;
        empty for the other plants)."""
        return {
            name: float(getattr(self, name) if getattr(self, name) is not None else default)
            for name, default in PLANT_PARAMS.get(self.plant, {}).items()
        }

    @property
    def step_dt(self) -> float | None:
        """The slot length this system fixes: its ``dt``, or the default Euler step of a cart-pole
        or pendulum (None for the other plants without one)."""
        return self.plant_params().get("dt", self.dt)

    def plant_wire(self) -> dict[str, Any]:
        """The plant as the core reads it (``tailcore::config::PlantWire``): ``model`` and its
        parameters (``alpha``, ``b`` for the linear plant and the mountain car, as always)."""
        if self.plant in PLANT_PARAMS:
            return {"model": self.plant, **self.plant_params()}
        return {"model": self.plant, "alpha": float(self.alpha), "b": float(self.b)}


class Scenario(BaseModel):
    """Every parameter of a simulation. Powers in dBm, gamma_0 in dB (converted once, in the core's
    units, by :func:`tailwncs.simulate`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    systems: list[SystemConfig] = Field(min_length=1, max_length=MAX_SYSTEMS)
    channel: Literal["complex", "real"] = "complex"
    #: Orthogonal sub-channels C of the uplink, each with its own fading per system: up to C
    #: distinct systems transmit per slot (1: the paper's single channel).
    channels: Annotated[Int, Field(ge=1, le=64)] = 1
    power: Literal["fixed", "inversion"] = "fixed"
    p_dbm: Db = 28.2
    p_max_dbm: Db = 30.0
    n0: Annotated[Real, Field(gt=0, allow_inf_nan=False)] = 1.0
    bandwidth: Annotated[Real, Field(gt=0, allow_inf_nan=False)] = 1.0
    gamma0_db: Db = 20.0
    omega: Matrix | None = None
    S: Matrix | None = None
    v: Annotated[Real, Field(gt=0, allow_inf_nan=False)] = 1000.0
    zeta: Annotated[Real, Field(gt=0, le=1)] = 0.1
    #: Look-ahead H (slots) of the value of information priced by the ``voi`` and ``dpp``
    #: schedulers (20: chosen on seed 1 with CoDesign; shorter look-aheads starve the steep loops
    #: of a heterogeneous fleet at M = 21, docs/model.md decision 21).
    voi_horizon: Annotated[Int, Field(ge=1, le=1000)] = 20
    #: ``dpp``'s time-average AoI budget per system (None: M, the number of systems) and its
    #: time-average power budget: the normalized power p/P_max summed over the systems that
    #: transmit, per slot (0.5: half of the uplink's full-power slots; 1 per channel never binds).
    dpp_aoi_budget: Annotated[Real, Field(gt=0, allow_inf_nan=False)] | None = None
    dpp_power_budget: Annotated[Real, Field(gt=0, allow_inf_nan=False)] = 0.5
    psi_beta: Annotated[Real, Field(ge=0, allow_inf_nan=False)] = 1.0
    psi_p: Annotated[Real, Field(ge=0, allow_inf_nan=False)] = 1.0
    gpr_h: Annotated[Real, Field(gt=0, allow_inf_nan=False)] = GPR_DEFAULTS["h"]
    gpr_l: Annotated[Real, Field(gt=0, allow_inf_nan=False)] = GPR_DEFAULTS["l"]
    gpr_s: Annotated[Real, Field(gt=0, allow_inf_nan=False)] = GPR_DEFAULTS["s"]
    gpr_noise: Annotated[Real, Field(ge=0, allow_inf_nan=False)] = GPR_DEFAULTS["noise"]
    gpr_window: Annotated[Int, Field(ge=1)] = 10
    #: ``periodic`` (eq. 16) or ``rbf`` (scikit-learn's ConstantKernel(h^2) * RBF(l)).
    gpr_kernel: Literal["periodic", "rbf"] = "periodic"
    #: Training data: the last ``gpr_window`` receptions, or the last entries of the controller's
    #: per-slot series of used states (receptions, else its own predictions), leaving out the
    #: newest ``gpr_lag``.
    gpr_data: Literal["receptions", "series"] = "receptions"
    gpr_lag: Annotated[Int, Field(ge=0)] = 0
    #: ``fixed`` hyperparameters, or (h, l) refit by bounded maximum likelihood each time the
    #: training window changes (every slot on the series), from (gpr_h, gpr_l) and
    #: ``gpr_restarts`` random starts drawn from the run's stream.
    gpr_hyper: Literal["fixed", "per-slot"] = "fixed"
    gpr_restarts: Annotated[Int, Field(ge=0, le=100)] = 9
    #: ``state``: the GP models the state (the paper); ``residual``: it models the per-step
    #: residuals of the controller's model rollout with the applied actions (beyond the paper;
    #: predictor ``gpr_residual`` selects it per method).
    gpr_target: Literal["state", "residual"] = "state"
    gpr_amp_bounds: Annotated[tuple[Real, Real], BeforeValidator(_tuple_input)] = (1e-5, 1e5)
    gpr_l_bounds: Annotated[tuple[Real, Real], BeforeValidator(_tuple_input)] = (1e-2, 1e2)
    arima_order: Annotated[tuple[_Order, _Order, _Order], BeforeValidator(_tuple_input)] = (1, 0, 1)
    arima_window: Annotated[Int, Field(ge=1)] = 50
    #: ARIMA training data: the last ``arima_window`` entries of the controller's own per-slot
    #: series, or ``as_published``, the data of the authors' ``RRARIMATail.py`` (before slot 55
    #: the whole zero-padded row of K + 1 entries, then the last dimension's 50 entries newest
    #: first, the unfilled current slot first; docs/model.md decision 26).
    arima_data: Literal["series", "as_published"] = "series"
    #: The state estimate of a reception: the ``mmse`` receiver of eq. (4)-(5), or
    #: ``as_published``, the scripts' (H^T for the conjugate transpose, real receiver noise of
    #: standard deviation N0/2; docs/model.md decision 26).
    receiver: Literal["mmse", "as_published"] = "mmse"
    #: Correlation rho of every fading coefficient from slot to slot, in [0, 1): a first-order
    #: Gauss-Markov channel h(k+1) = rho h(k) + sqrt(1 - rho^2) w(k) (0: i.i.d. block fading, the
    #: paper's; :func:`jakes_rho` gives Jakes' rho = J0(2 pi f_d T); docs/model.md, "Channel").
    fading_rho: Annotated[Real, Field(ge=0, lt=1)] = 0.0
    #: ``whittle``, ``voi`` and ``dpp`` price each system's success probability, the chance that
    #: its channel reaches gamma_0 in a slot at its path loss (closed form; docs/model.md decision
    #: 30): the Whittle index for a channel known before scheduling, and the value of
    #: information over the expected wait for the next reachable slot.
    loss_aware: Annotated[bool, Strict()] = False
    #: Every system's stability bound G_l (and, for the schedulers that price a reception, its
    #: gain) is the last system's, as in ``Proposed.py`` and ``LQR.py`` (docs/model.md decision 26).
    last_system_bound: Annotated[bool, Strict()] = False
    gain_window: Annotated[Int, Field(ge=1)] = 20
    u_min: Real = -10.0
    u_max: Real = 10.0
    #: The applied action is ``action_scale * clip(policy output, u_min, u_max)``.
    action_scale: Annotated[Real, Field(gt=0, allow_inf_nan=False)] = 1.0
    #: Leading slots in which every controller knows its exact state and nobody transmits (the
    #: authors' "training samples"); the scheduler's queues start after them.
    warmup_slots: Annotated[Int, Field(ge=0)] = 0
    #: Policies used where a method names ``tail`` / ``classic`` / ``aware`` (the age-aware policy
    #: of ``V1+A``): a shipped name or a JSON path, or None (the default): for each system the
    #: shipped policy of that role trained on its plant (``tailwncs.policy.ROLE_POLICIES``). A
    #: policy named here that was trained on another plant runs with a ``PlantMismatchWarning``.
    tail_policy: Name | None = None
    classic_policy: Name | None = None
    aware_policy: Name | None = None
    #: The load at which the ``gated`` policy role turns from the role ``tail`` to ``aware``: it runs
    #: ``tail`` while num_systems <= gate_load * channels (docs/model.md, "The load-gated policy role").
    gate_load: Annotated[Real, Field(ge=0, allow_inf_nan=False)] = GATE_LOAD
    divergence_bound: Annotated[Real, Field(gt=0)] = 1e6

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            _raise_missing_extra(exc)
            raise InvalidInputError(_describe(exc)) from None

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        dims = {s.matrices()[1].shape for s in self.systems}
        if len(dims) != 1:
            raise ValueError(f"all systems must share the state and action dimensions, got (D, N) in {sorted(dims)}")
        given = [(i, s.step_dt) for i, s in enumerate(self.systems) if s.step_dt is not None]
        other = next(((i, dt) for i, dt in given if dt != given[0][1]), None)
        if other is not None:
            raise ValueError(
                "the systems share the uplink's slots, so their `dt` must agree: "
                f"systems[{given[0][0]}].dt = {given[0][1]:g}, systems[{other[0]}].dt = {other[1]:g}"
            )
        if self.power == "fixed" and self.p_dbm > self.p_max_dbm:
            raise ValueError(f"`p_dbm` must satisfy 0 < p <= P_max = {self.p_max_dbm} dBm, got {self.p_dbm}")
        if not self.u_min <= self.u_max:  # also rejects NaN
            raise ValueError(f"`u_min` must be <= `u_max`, got {self.u_min} > {self.u_max}")
        d = self.state_dim
        for name, m in (("omega", self.omega), ("S", self.S)):
            if m is not None:
                a = _array(name, m)
                if a.shape != (d, d):
                    raise ValueError(f"`{name}` must have shape ({d}, {d}), got {a.shape}")
                _finite(name, a)
        for name, (lo, hi) in (("gpr_amp_bounds", self.gpr_amp_bounds), ("gpr_l_bounds", self.gpr_l_bounds)):
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise ValueError(f"`{name}` must be finite bounds 0 < lo <= hi, got ({lo}, {hi})")
        if self.gpr_target == "residual" and (self.gpr_hyper != "fixed" or self.gpr_data != "receptions"):
            raise ValueError("`gpr_target` = 'residual' needs gpr_hyper = 'fixed' and gpr_data = 'receptions'")
        if self.gpr_hyper == "per-slot" and self.gpr_window > 32:
            raise ValueError(f"`gpr_window` must be <= 32 with gpr_hyper = 'per-slot', got {self.gpr_window}")
        if self.S is not None:
            _psd("S", np.asarray(self.S, dtype=float))
            if np.linalg.eigvalsh(np.asarray(self.S, dtype=float)).min() <= 0:
                raise ValueError("`S` must be positive definite")
        return self

    @property
    def num_systems(self) -> int:
        return len(self.systems)

    @property
    def state_dim(self) -> int:
        return self.systems[0].matrices()[1].shape[0]

    @property
    def action_dim(self) -> int:
        return self.systems[0].matrices()[1].shape[1]

    @property
    def dt(self) -> float | None:
        """The slot length, in the models' time unit: the ``dt`` the systems that give one (or, a
        cart-pole or pendulum, step by one) share (None when none does)."""
        return next((s.step_dt for s in self.systems if s.step_dt is not None), None)

    @classmethod
    def from_control(
        cls,
        sys: Any,
        dt: float | None = None,
        num_systems: int | None = None,
        *,
        method: str = "zoh",
        **fields: Any,
    ) -> Scenario:
        """M = ``num_systems`` (default 6) identical plants from a python-control ``StateSpace``
        sharing the paper's uplink (needs the ``control`` extra; :meth:`SystemConfig.from_control`
        says how the model is read: a continuous one is sampled at the slot length ``dt`` with
        ``control.c2d``'s ``method``, a discrete one keeps its own sampling time).

        ``fields`` are SystemConfig fields (``W`` or ``noise_var``, ``Q``, ``Y``, ``eta``, ``x0``,
        ``tail``), which go to the system, and Scenario fields (``u_max``, ``channels``, ...), which
        go to :meth:`paper` (the two sets of names are disjoint). The shipped policies were trained
        on the mountain car: a method's policy on such a plant is ``lqr`` or one trained on it."""
        system = {k: fields.pop(k) for k in list(fields) if k in SystemConfig.model_fields}
        if "system" in fields or "systems" in fields:
            raise InvalidInputError(
                "invalid `system`: expected the model `sys` and SystemConfig fields as keywords, got "
                f"`{'system' if 'system' in fields else 'systems'}` too"
            )
        return cls.paper(
            num_systems=num_systems, system=SystemConfig.from_control(sys, dt, method=method, **system), **fields
        )

    @classmethod
    def paper(cls, num_systems: int | None = None, plant: str | None = None, **overrides: Any) -> Scenario:
        """The paper's Section V setting as written, with M = ``num_systems`` (default 6)
        identical systems: the nonlinear mountain car (``plant="mountain_car"``, the default) or
        the linearized plant of eq. (31) (``plant="linear"``), each controlled by the shipped
        policies trained on its plant (the ``*_policy`` fields' default).

        ``overrides`` replace any field; ``system`` (a dict or SystemConfig) replaces the per-system
        defaults of every system, ``systems`` gives the whole (possibly heterogeneous) fleet. A
        system given as a dict without a ``plant`` (a scenario file's table) gets ``plant``, or
        when ``plant`` is not given the mountain car unless the dict gives its own ``A`` / ``B``
        (then it is linear); a SystemConfig keeps its own. Giving ``systems`` together with
        ``system``, or with a ``num_systems`` other than its length, or ``plant`` and a system
        naming another plant, is an :class:`InvalidInputError` (one of them would be ignored).
        """
        if num_systems is not None:
            _check_num_systems(num_systems)
        if plant is not None and plant not in PLANTS:
            raise UnknownComponentError(f"invalid `plant`: expected one of {', '.join(PLANTS)}, got {describe(plant)}")
        default_plant = plant if plant is not None else PAPER_PLANT
        system = overrides.pop("system", None)
        if "systems" in overrides:
            fleet = overrides["systems"]
            conflicts = []
            if system is not None:
                conflicts.append("with `system`")
            if num_systems is not None and isinstance(fleet, Sequence) and len(fleet) != int(num_systems):
                conflicts.append(f"with `num_systems` = {num_systems} (the fleet has {len(fleet)})")
            if conflicts:
                raise InvalidInputError(
                    "invalid `systems`: expected the whole fleet alone (`system` and `num_systems` would be "
                    f"ignored), got it {' and '.join(conflicts)}"
                )
            if isinstance(fleet, Sequence) and not isinstance(fleet, (str, bytes)):
                overrides["systems"] = [
                    _with_plant(s, default_plant, plant, f"systems[{i}]") if isinstance(s, Mapping) else s
                    for i, s in enumerate(fleet)
                ]
            return cls.build(**overrides)
        if system is not None and not isinstance(system, (SystemConfig, Mapping)):
            raise InvalidInputError(
                f"invalid `system`: expected a dict of SystemConfig fields or a SystemConfig, got {describe(system)}"
            )
        if isinstance(system, Mapping) and not all(isinstance(k, str) for k in system):
            raise InvalidInputError(f"invalid `system`: expected field names (str) as keys, got {list(system)!r}")
        if isinstance(system, SystemConfig):
            if plant is not None and system.plant != plant:
                raise InvalidInputError(
                    f"invalid `plant`: {plant!r} contradicts the given system's plant {system.plant!r}"
                )
            sys_cfg = system
        else:
            sys_cfg = SystemConfig(**_with_plant(system or {}, default_plant, plant, "system"))
        overrides["systems"] = [sys_cfg] * (6 if num_systems is None else int(num_systems))
        return cls.build(**overrides)

    @classmethod
    def authors(cls, num_systems: int | None = None, as_published: bool | str = False, **overrides: Any) -> Scenario:
        """The setting of the authors' published simulation scripts (which differs from the
        paper's text; ``docs/model.md`` lists every difference): nonlinear mountain cars with gravity
        alpha T = 2.5e-5 and no plant noise, receiver noise sigma^2 = 0.02, channel-inversion power,
        5 fully observed warm-up slots, applied action 0.01 x clip(a, +-1000) of the authors'
        sampled linear-Gaussian policy, a constant x RBF GPR refit by maximum likelihood every
        slot (9 restarts) on the last 5 entries of the controller's own per-slot series with the
        newest left out, and the directional tail indicator of their ``cal_cost``.

        Their scripts' bugs are off unless ``as_published``: ``True`` switches on the bugs every
        script shares (:data:`PUBLISHED_FIELDS`: the ARIMA data, the receiver and the last
        system's bound, each active only in the component that has it); a variant name (``"V1"``
        .. ``"V4"``, ``"Full"``) also sets what differs between the scripts
        (:data:`PUBLISHED_SCRIPT`: ``Proposed.py`` and ``LQR.py`` step their plants with sin(4 x),
        ``RR.py`` and the ARIMA scripts have no warm-up). ``overrides`` apply last.
        docs/model.md decision 26 lists each bug.
        """
        base: dict[str, Any] = dict(AUTHORS_FIELDS)
        extra_system: dict[str, Any] = {}
        if as_published is not False:
            if as_published is not True and (not isinstance(as_published, str) or as_published not in PUBLISHED_SCRIPT):
                raise InvalidInputError(
                    "invalid `as_published`: expected False, True or a variant among "
                    f"{', '.join(PUBLISHED_SCRIPT)}, got {describe(as_published)}"
                )
            base.update(PUBLISHED_FIELDS)
            if as_published is not True:
                script = PUBLISHED_SCRIPT[as_published]
                base.update(PUBLISHED_SCRIPT_FIELDS[script][0])
                extra_system = dict(PUBLISHED_SCRIPT_FIELDS[script][1])
        base.update(overrides)
        if "systems" in base:  # the fleet is given: paper() refuses a `system` or another M with it
            return cls.paper(num_systems=num_systems, **base)
        system = dict(AUTHORS_SYSTEM)
        system.update(extra_system)
        given = base.pop("system", None)
        if isinstance(given, SystemConfig):
            given = given.model_dump(exclude_none=True)
        if given is not None and not isinstance(given, Mapping):
            raise InvalidInputError(
                f"invalid `system`: expected a dict of SystemConfig fields or a SystemConfig, got {describe(given)}"
            )
        system.update(given or {})
        return cls.paper(num_systems=num_systems, system=system, **base)

    @classmethod
    def build(cls, **fields: Any) -> Scenario:
        """Validated construction raising :class:`InvalidInputError` naming the bad parameter."""
        try:
            return cls(**fields)
        except ValidationError as exc:
            _raise_missing_extra(exc)
            raise InvalidInputError(_describe(exc)) from None

    def replace(self, **fields: Any) -> Scenario:
        """A copy with ``fields`` replaced, validated."""
        data = self.model_dump()
        data.update(fields)
        return Scenario.build(**data)

    def to_json(self) -> str:
        """JSON text of every field of the scenario (the whole fleet, one object per system), as a
        result file's metadata carries it; :meth:`from_json` reads it back to an equal scenario."""
        # Python's json writes inf and nan (a divergence bound may be inf), which from_json reads.
        return json.dumps(self.model_dump(), separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str | bytes) -> Scenario:
        """The scenario of :meth:`to_json`'s text; every error is an :class:`InvalidInputError`
        naming the field (``scenario`` when the text is not a JSON object)."""
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InvalidInputError(f"invalid `scenario`: expected JSON text of a scenario ({exc})") from None
        if not isinstance(data, dict):
            raise InvalidInputError(f"invalid `scenario`: expected a JSON object, got {describe(data)}")
        return cls.build(**data)

    def fleet_classes(self) -> list[tuple[int, SystemConfig]]:
        """The fleet's distinct systems (its classes) in order of first appearance, each with its
        count."""
        classes: dict[str, list[Any]] = {}
        for s in self.systems:
            classes.setdefault(s.model_dump_json(), [0, s])[0] += 1
        return [(n, s) for n, s in classes.values()]

    def describe_fleet(self) -> str:
        """The fleet in words: each class as ``count x plant``, then in parentheses the fields in
        which it differs from that plant's defaults (``6 x mountain_car``, ``7 x mountain_car(alpha=0.005,
        noise_var=0.04) + ...``)."""
        return " + ".join(f"{n} x {_describe_system(s)}" for n, s in self.fleet_classes())

    def to_toml(self, path: str | Path | None = None) -> str:
        """TOML text of the scenario (written to ``path`` if given)."""
        data = self.model_dump(exclude_none=True)
        for key in ("arima_order", "gpr_amp_bounds", "gpr_l_bounds"):
            data[key] = list(getattr(self, key))
        text = tomli_w.dumps(data)
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_toml(cls, source: str | Path) -> Scenario:
        """Load a scenario from a TOML file path (a ``Path``, or a ``str`` that does not look like
        TOML text) or TOML text. A file may give ``num_systems`` and a ``[system]`` table instead of
        the full ``[[systems]]`` list. Every error is an :class:`InvalidInputError` naming the
        file (``config`` when it cannot be read) and the field."""
        if isinstance(source, Path):
            p: Path | None = source
        elif isinstance(source, str):
            text = source.lstrip()
            p = None if text.startswith(("[", "#")) or "=" in text or "\n" in text else Path(source)
        else:
            raise InvalidInputError(f"invalid `config`: expected a TOML file path or TOML text, got {describe(source)}")
        where = f"scenario file {str(p)!r}" if p is not None else "scenario TOML text"
        try:
            data = tomllib.loads(p.read_bytes().decode("utf-8") if p is not None else source)
        except OSError as exc:
            raise InvalidInputError(f"invalid `config`: cannot read {where} ({exc.strerror or exc})") from None
        except UnicodeDecodeError as exc:
            raise InvalidInputError(
                f"invalid `config`: {where} is not UTF-8 text ({exc.reason} at byte {exc.start})"
            ) from None
        except tomllib.TOMLDecodeError as exc:
            raise InvalidInputError(f"invalid `config`: {where} is not valid TOML ({exc})") from None
        try:
            return cls.paper(**data)
        except TailwncsError as exc:
            raise located(exc, where) from None


#: The plant of :meth:`Scenario.paper`'s systems unless told otherwise: the paper's Section V
#: simulates Moore's nonlinear mountain car (eq. 31 is its linearization).
PAPER_PLANT = "mountain_car"
#: The plants a system may have (the core's names).
PLANTS: tuple[str, ...] = NAMES["plant"]


def _with_plant(system: Mapping[str, Any], default: str, given: str | None, where: str) -> dict[str, Any]:
    """A system dict with ``plant`` filled in: ``given`` (the caller's explicit ``plant``, which
    must not contradict one the dict names), else ``default`` unless the dict gives its own ``A``
    or ``B`` (or continuous ``Ac``, ``Bc``: a plant given by its matrices is linear, SystemConfig's
    default)."""
    out = dict(system)
    if given is not None and "plant" in out and out["plant"] != given:
        raise InvalidInputError(f"invalid `plant`: {given!r} contradicts `{where}.plant` = {out['plant']!r}")
    if given is not None:
        out.setdefault("plant", given)
    elif not {"A", "B", "Ac", "Bc"} & set(out):
        out.setdefault("plant", default)
    return out


#: Scenario fields of :meth:`Scenario.authors` (the published scripts), beside the paper's.
AUTHORS_FIELDS: dict[str, Any] = {
    "n0": 0.02,
    "power": "inversion",
    "warmup_slots": 5,
    "action_scale": 0.01,
    "u_min": -1000.0,
    "u_max": 1000.0,
    "tail_policy": "authors_tail",
    "classic_policy": "authors_classic",
    "gpr_kernel": "rbf",
    "gpr_hyper": "per-slot",
    "gpr_restarts": 9,
    "gpr_h": 1.0,
    "gpr_l": 1.0,
    "gpr_noise": 1e-10,
    "gpr_amp_bounds": (1e-5, 1e5),
    "gpr_l_bounds": (1e-2, 1e2),
    "gpr_data": "series",
    "gpr_window": 5,
    "gpr_lag": 1,
}
#: The bugs every published script shares (``Scenario.authors(M, as_published=True)``).
PUBLISHED_FIELDS: dict[str, Any] = {
    "arima_data": "as_published",
    "receiver": "as_published",
    "last_system_bound": True,
}
#: The script of each variant (repository rasikavijithasena/TailBasedControl).
PUBLISHED_SCRIPT: dict[str, str] = {
    "V1": "RR.py",
    "V2": "RRARIMATail.py",
    "V3": "RRARIMALQR.py",
    "V4": "LQR.py",
    "Full": "Proposed.py",
}
#: (scenario fields, per-system fields) in which the scripts differ from one another: the warm-up
#: of ``Proposed.py`` / ``LQR.py`` leaves its loop variable ``k`` = 4 in the sine of the main loop;
#: ``RR.py`` and the ARIMA scripts simulate from slot 0 without warm-up.
PUBLISHED_SCRIPT_FIELDS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "RR.py": ({"warmup_slots": 0}, {}),
    "RRARIMATail.py": ({"warmup_slots": 0}, {}),
    "RRARIMALQR.py": ({"warmup_slots": 0}, {}),
    "LQR.py": ({}, {"b": 4.0}),
    "Proposed.py": ({}, {"b": 4.0}),
}
#: Per-system fields of :meth:`Scenario.authors`.
AUTHORS_SYSTEM: dict[str, Any] = {
    "plant": "mountain_car",
    "alpha": 2.5e-5,
    "b": 3.0,
    "noise_var": 0.0,
    "tail": "directional",
}


#: The array fields of a SystemConfig, by their index in :meth:`SystemConfig.matrices`.
_MATRIX_INDEX = {"A": 0, "B": 1, "W": 2, "Q": 3, "Y": 4, "eta": 5, "x0": 6}


def _describe_system(system: SystemConfig) -> str:
    """``plant`` and, in parentheses, the fields that differ from ``SystemConfig(plant=plant)``'s
    (an array given equal to its default counts as the default)."""
    base = SystemConfig(plant=system.plant)
    mats, base_mats = system.matrices(), base.matrices()
    diffs = []
    for name in SystemConfig.model_fields:
        value = getattr(system, name)
        if name == "plant" or value is None or value == getattr(base, name):
            continue
        if name in _MATRIX_INDEX:
            i = _MATRIX_INDEX[name]
            if mats[i].shape == base_mats[i].shape and np.array_equal(mats[i], base_mats[i]):
                continue
            diffs.append(f"{name}={json.dumps(value, separators=(',', ':'))}")
        elif isinstance(value, list):  # the continuous model's matrices
            diffs.append(f"{name}={json.dumps(value, separators=(',', ':'))}")
        else:
            diffs.append(f"{name}={value:g}" if isinstance(value, float) else f"{name}={value}")
    return f"{system.plant}({', '.join(diffs)})" if diffs else system.plant


def _raise_missing_extra(exc: ValidationError) -> None:
    """Re-raise a missing optional dependency met while validating (a continuous model without
    python-control) as itself, located at its field, rather than as one more invalid value."""
    for err in exc.errors():
        cause = (err.get("ctx") or {}).get("error")
        if isinstance(cause, MissingExtraError):
            loc = ".".join(str(x) for x in err["loc"])
            raise MissingExtraError(f"invalid `{loc}`: {cause}" if loc else str(cause)) from None


def _describe(exc: ValidationError, root: str = "scenario") -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err["loc"]) or root
        msg = err["msg"].removeprefix("Value error, ")
        got = err.get("input")
        got_s = "" if isinstance(got, dict) or ", got " in msg else f", got {_short(got)}"
        parts.append(f"invalid `{loc}`: {msg}{got_s}")
    return "; ".join(parts)


def _short(x: Any) -> str:
    text = " ".join(repr(x).split())
    return text if len(text) <= 60 else text[:57] + "..."


def _check_num_systems(m: Any) -> int:
    if isinstance(m, (bool, np.bool_)) or not isinstance(m, (int, np.integer)) or m < 1:
        raise InvalidInputError(f"invalid `num_systems`: expected an integer M >= 1, got {describe(m)}")
    if m > MAX_SYSTEMS:
        raise ResourceLimitError(f"invalid `num_systems`: expected at most {MAX_SYSTEMS} systems, got {m}")
    return int(m)
