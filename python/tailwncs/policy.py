"""Control policies as plain data the Rust core evaluates: zero, linear (u = -K x), MLP, and the
linear-Gaussian policy of the authors' scripts (sampled every slot).

``tail`` and ``classic`` are the RL policies shipped in ``tailwncs/data/policies`` as JSON weights
(trained with stable-baselines3 by ``tailwncs train``; no torch needed to load them).
``tail_stale21`` is a tail policy trained under stale information (state received every 21 steps,
the model rollout observed in between; ``tailwncs train --aoi-period 21``). ``authors_tail`` is
the authors' published eNAC tail policy (the weights their notebook logs) and
``authors_classic`` its classic-cost counterpart rebuilt with ``tailwncs train-gaussian``. ``lqr``
is the DARE gain of each system's (A, B, Q, Y).

``ROLE_POLICIES`` says which of them a method's ``tail``, ``classic`` and ``aware`` run on each
plant by default. Trained on the nonlinear mountain car (each file's ``meta`` records plant, observation,
predictor, age process and command): ``tail_mc`` and ``classic_mc`` (Algorithm 1 on the exact
state; the paper setting's policies), ``tail_rr`` (the state a round-robin controller with the
Kalman predictor has, M drawn per episode) and ``tail_age`` (the same information, observing also
ln beta and ln(1 + tr Sigma): the age-aware policy of the ``V1+A`` preset). In a method, ``tail``,
``classic`` and ``aware`` name the scenario's ``tail_policy``, ``classic_policy`` and ``aware_policy``,
or when those are None the policy of ``ROLE_POLICIES`` for each system's plant.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import _tailcore, kernels
from ._convert import describe, f64, located, to_wire
from .errors import InvalidInputError, TailwncsError, UnknownComponentError
from .names import OBSERVATION_NAMES

PolicySpec = dict[str, Any]
NAMED_POLICIES = (
    "tail",
    "classic",
    "tail_stale21",
    "tail_mc",
    "classic_mc",
    "tail_rr",
    "tail_age",
    "aware",
    "gated",
    "authors_tail",
    "authors_classic",
    "lqr",
    "zero",
)
#: The shipped policy of each role a method names (``tail``, ``classic``, ``aware``) for each
#: plant it was trained on: what a scenario's ``*_policy`` field left at None runs on a system
#: of that plant. No age-aware policy was trained on the linear plant (``aware`` there has to be
#: named).
ROLE_POLICIES: dict[str, dict[str, str]] = {
    "tail": {"mountain_car": "tail_mc", "linear": "tail"},
    "classic": {"mountain_car": "classic_mc", "linear": "classic"},
    "aware": {"mountain_car": "tail_age"},
}
#: The load-gated role (docs/model.md, "The load-gated policy role"): the role ``tail`` on a fleet
#: of load M / C at most ``Scenario.gate_load``, the role ``aware`` on a heavier one.
GATED = "gated"
#: ``Scenario.gate_load``'s default: chosen on seed 1 among 0-8 for the robust co-design, the
#: least worst ratio to the per-point best over the shipped family's training fleets and the
#: paper's points (ties to the lower median; docs/model.md).
GATE_LOAD = 5.0


def gated_role(num_systems: int, channels: int, gate_load: float = GATE_LOAD) -> str:
    """The role the ``gated`` policy plays on M = ``num_systems`` systems sharing C = ``channels``
    sub-channels: ``tail`` while M <= ``gate_load`` C (a fair schedule keeps every age within about
    M / C slots, where the age-blind policy acts best), ``aware`` beyond."""
    return "tail" if num_systems <= gate_load * channels else "aware"


def concrete_role(policy: Any, num_systems: int, channels: int, gate_load: float = GATE_LOAD) -> Any:
    """``policy`` with the ``gated`` role replaced by the role it plays at (M, C) (:func:`gated_role`)."""
    return gated_role(num_systems, channels, gate_load) if policy == GATED else policy


#: The scenario field of each role.
ROLE_FIELDS = {"tail": "tail_policy", "classic": "classic_policy", "aware": "aware_policy"}

#: What a policy may observe (``observation.rs``), with the count of its extra inputs after the D
#: state entries.
OBSERVATIONS = {name: extra for extra, name in enumerate(OBSERVATION_NAMES)}
#: Floor of the linear-Gaussian policy's standard deviation (``policy.rs``, MushroomRL's ``eps``).
GAUSSIAN_STD_EPS: float = _tailcore.GAUSSIAN_STD_EPS


def zero_policy() -> PolicySpec:
    return {"kind": "zero"}


def linear_policy(K: Any) -> PolicySpec:
    """u = -K x with K of shape (N, D)."""
    k = np.atleast_2d(f64(K, "K"))
    if k.ndim != 2:
        raise InvalidInputError(f"invalid `K`: expected a matrix (N, D), got shape {k.shape}")
    if not np.all(np.isfinite(k)):
        raise InvalidInputError("invalid `K`: expected finite values")
    return {"kind": "linear", "K": k}


def lqr_policy(A: Any, B: Any, Q: Any, Y: Any) -> PolicySpec:
    """The classic LQR law u = -K x, K from the DARE with (Q, Y)."""
    return linear_policy(kernels.lqr_gain(A, B, Q, Y))


def gaussian_policy(mean: Any, std: Any) -> PolicySpec:
    """u ~ N(W_mu x, diag(|W_sigma x| + 1e-6)^2) with W_mu = ``mean`` and W_sigma = ``std`` of shape
    (N, D): MushroomRL's ``StateStdGaussianPolicy`` with linear approximators and no bias."""
    mu = np.atleast_2d(f64(mean, "mean"))
    sd = np.atleast_2d(f64(std, "std"))
    if mu.shape != sd.shape or mu.ndim != 2:
        raise InvalidInputError(f"invalid `std`: expected the shape of `mean` {mu.shape}, got {sd.shape}")
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(sd))):
        raise InvalidInputError("invalid `mean`/`std`: expected finite values")
    return {"kind": "gaussian", "mean": mu, "std": sd}


def mlp_policy(
    layers: list[tuple[Any, Any]],
    activation: str = "tanh",
    squash: bool = False,
    out_scale: Any = None,
    out_offset: Any = None,
    observation: str = "state",
) -> PolicySpec:
    """An MLP actor: hidden layers with ``activation``, a linear output, optional tanh squash,
    then ``out_offset + out_scale * y`` (SB3 SAC maps tanh outputs to the action box this way).

    ``observation`` is what its first layer takes (docs/model.md "Age-aware observations"):
    ``"state"`` (D inputs), ``"state+age"`` (the state, then ln beta) or ``"state+age+cov"`` (then
    also ln(1 + tr Sigma) of the state's covariance)."""
    if not isinstance(observation, str) or observation not in OBSERVATIONS:
        raise UnknownComponentError(
            f"invalid `observation`: expected one of {', '.join(map(repr, OBSERVATIONS))}, got {describe(observation)}"
        )
    if not isinstance(activation, str) or activation not in ("tanh", "relu", "identity"):
        raise UnknownComponentError(
            f"invalid `activation`: expected one of 'tanh', 'relu', 'identity', got {activation!r}"
        )
    if not isinstance(squash, (bool, np.bool_)):
        raise InvalidInputError(f"invalid `squash`: expected a bool, got {describe(squash)}")
    if isinstance(layers, (str, bytes, Mapping)) or not isinstance(layers, Sequence) or not layers:
        raise InvalidInputError(
            f"invalid `layers`: expected a non-empty list of (weight, bias) pairs, got {describe(layers)}"
        )
    ls = []
    for i, layer in enumerate(layers):
        if isinstance(layer, (str, bytes, Mapping)) or not isinstance(layer, Sequence) or len(layer) != 2:
            raise InvalidInputError(f"invalid `layers[{i}]`: expected a (weight, bias) pair, got {describe(layer)}")
        w = np.atleast_2d(f64(layer[0], f"layers[{i}].weight"))
        b = np.atleast_1d(f64(layer[1], f"layers[{i}].bias"))
        if w.ndim != 2 or b.ndim != 1:
            raise InvalidInputError(
                f"invalid `layers[{i}]`: expected a weight matrix and a bias vector, got shapes {w.shape}, {b.shape}"
            )
        if b.shape != (w.shape[0],):
            raise InvalidInputError(f"invalid `layers[{i}].bias`: expected shape ({w.shape[0]},), got {b.shape}")
        if ls and w.shape[1] != ls[-1]["weight"].shape[0]:
            raise InvalidInputError(
                f"invalid `layers[{i}].weight`: expected {ls[-1]['weight'].shape[0]} columns (the previous "
                f"layer's outputs), got shape {w.shape}"
            )
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise InvalidInputError(f"invalid `layers[{i}]`: expected finite values")
        ls.append({"weight": w, "bias": b})
    n = ls[-1]["weight"].shape[0]
    out = {}
    for name, v, default in (("out_scale", out_scale, 1.0), ("out_offset", out_offset, 0.0)):
        a = np.full(n, default) if v is None else np.atleast_1d(f64(v, name))
        if a.shape != (n,):
            raise InvalidInputError(f"invalid `{name}`: expected shape ({n},) (one per output), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InvalidInputError(f"invalid `{name}`: expected finite values")
        out[name] = a
    spec = {"kind": "mlp", "layers": ls, "activation": activation, "squash": bool(squash), **out}
    if observation != "state":  # the key is absent for state-only policies, as before
        spec["observation"] = observation
    return spec


def to_json(spec: PolicySpec, meta: dict[str, Any] | None = None) -> str:
    """Plain-weights JSON of a policy (what ``tailwncs train`` ships)."""

    def conv(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            return v.tolist()
        if isinstance(v, list):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        return v

    out = conv(spec)
    if meta:
        out["meta"] = meta
    return json.dumps(out, indent=1)


#: The fields of each policy kind: (required, optional); ``meta`` is optional for every kind.
POLICY_FIELDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "zero": ((), ()),
    "linear": (("K",), ()),
    "gaussian": (("mean", "std"), ()),
    "mlp": (("layers",), ("activation", "squash", "out_scale", "out_offset", "observation")),
}


def from_dict(data: Mapping[str, Any], source: str = "policy") -> PolicySpec:
    """A validated policy spec from a dict of plain data (the JSON of :func:`to_json`, or a spec
    built by the functions above): every error is an :class:`InvalidInputError` naming the field
    and ``source``."""
    if not isinstance(data, Mapping):
        raise InvalidInputError(f"invalid `policy` in {source}: expected an object with a `kind`, got {describe(data)}")
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in POLICY_FIELDS:
        raise UnknownComponentError(
            f"invalid `kind` in {source}: expected one of {', '.join(map(repr, POLICY_FIELDS))}, got {describe(kind)}"
        )
    required, optional = POLICY_FIELDS[kind]
    missing = [k for k in required if k not in data]
    if missing:
        raise InvalidInputError(f"invalid `{missing[0]}` in {source}: expected a value for a {kind!r} policy, got none")
    extra = sorted(str(k) for k in set(data) - {"kind", "meta", *required, *optional})
    if extra:
        raise InvalidInputError(
            f"invalid `{extra[0]}` in {source}: expected only the fields {['kind', *required, *optional, 'meta']} "
            f"of a {kind!r} policy, got {extra}"
        )
    try:
        if kind == "zero":
            spec = zero_policy()
        elif kind == "linear":
            spec = linear_policy(data["K"])
        elif kind == "gaussian":
            spec = gaussian_policy(data["mean"], data["std"])
        else:
            layers = data["layers"]
            if isinstance(layers, (str, bytes, Mapping)) or not isinstance(layers, Sequence):
                raise InvalidInputError(f"invalid `layers`: expected a list of layers, got {describe(layers)}")
            pairs = []
            for i, layer in enumerate(layers):
                if not isinstance(layer, Mapping) or set(layer) != {"weight", "bias"}:
                    raise InvalidInputError(
                        f"invalid `layers[{i}]`: expected an object with `weight` and `bias`, got {describe(layer)}"
                    )
                pairs.append((layer["weight"], layer["bias"]))
            spec = mlp_policy(
                pairs,
                data.get("activation", "tanh"),
                data.get("squash", False),
                data.get("out_scale"),
                data.get("out_offset"),
                data.get("observation", "state"),
            )
    except TailwncsError as exc:
        raise located(exc, source) from None
    if "meta" in data:
        spec["meta"] = data["meta"]
    return spec


def from_json(text: str | bytes, source: str = "policy JSON") -> PolicySpec:
    """Inverse of :func:`to_json` (``meta`` is kept under ``spec['meta']``); every error is an
    :class:`InvalidInputError` naming ``source`` and the field."""
    try:
        data = json.loads(text)
    except UnicodeDecodeError as exc:
        raise InvalidInputError(
            f"invalid `policy`: {source} is not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"invalid `policy`: {source} is not valid JSON ({exc})") from None
    except RecursionError:
        raise InvalidInputError(f"invalid `policy`: {source} is nested too deeply") from None
    return from_dict(data, source)


def shipped_policy_path(name: str) -> Path:
    return Path(str(resources.files("tailwncs") / "data" / "policies" / f"{name}.json"))


def load_policy(name_or_path: str | Path) -> PolicySpec:
    """A shipped policy by name (``tail``, ``classic``) or a policy JSON file by path."""
    return copy.deepcopy(load_policy_shared(name_or_path))


def load_policy_shared(name_or_path: str | Path) -> PolicySpec:
    """:func:`load_policy` without the copy: the cached spec itself, for callers that only read it
    (the simulator converts it to arrays)."""
    if not isinstance(name_or_path, (str, Path)):
        raise InvalidInputError(
            f"invalid `policy`: expected a policy name or a JSON path, got {describe(name_or_path)}"
        )
    p = Path(name_or_path)
    if not p.suffix:
        p = shipped_policy_path(str(name_or_path))
    if not p.is_file():
        raise InvalidInputError(f"invalid `policy`: no policy file at {p} (train one with `tailwncs train`)")
    try:
        stat = p.stat()
        raw = p.read_bytes()
    except OSError as exc:
        raise InvalidInputError(
            f"invalid `policy`: cannot read policy file {str(p)!r} ({exc.strerror or exc})"
        ) from None
    # Parsing and validating a policy costs about a millisecond, which a sweep of short simulations
    # pays on every call: keep the parsed spec per file content (a copy is handed out, so callers
    # may mutate theirs).
    key = (str(p.resolve()), stat.st_mtime_ns, stat.st_size, hash(raw))
    spec = _LOADED.get(key)
    if spec is None:
        spec = from_json(raw, f"policy file {str(p)!r}")
        if len(_LOADED) >= 64:
            _LOADED.clear()
        _LOADED[key] = spec
    return spec


#: Parsed policy files, keyed by (path, mtime, size, content hash); see :func:`load_policy_shared`.
_LOADED: dict[tuple[str, int, int, int], PolicySpec] = {}


def trained_plant(spec: PolicySpec) -> str | None:
    """The plant a policy was trained on, read from its ``meta["plant"]`` (``linear``,
    ``mountain_car``, ``cart_pole``, ``pendulum``; the authors' RL mountain car is a
    ``mountain_car``), or None when its meta does not say (a policy built in code, the ``lqr`` and ``zero`` laws)."""
    text = (spec.get("meta") or {}).get("plant")
    if not isinstance(text, str):
        return None
    # Shipped metas say "linear (the linearized mountain car ...)" or "mountain_car" or "the
    # authors' RL mountain car (...)": the first word decides, then the words "mountain car".
    head = text.strip().split(" ", 1)[0]
    if head in ("linear", "mountain_car", "cart_pole", "pendulum"):
        return head
    return "mountain_car" if "mountain car" in text or "mountain_car" in text else None


def policy_input(observation: str, x: Any, beta: Any = 1.0, cov_trace: Any = 0.0) -> np.ndarray:
    """The input a policy observing ``observation`` takes (``observation.rs``): the states ``x``
    (B, D) or (D,), then ln(beta) (the AoI, 1 when fresh) and ln(1 + tr Sigma) as it asks."""
    if observation not in OBSERVATIONS:
        raise UnknownComponentError(
            f"invalid `observation`: expected one of {', '.join(map(repr, OBSERVATIONS))}, got {describe(observation)}"
        )
    xa = np.asarray(x, dtype=np.float64)
    single = xa.ndim == 1
    xa = np.atleast_2d(xa)
    cols = [xa]
    if OBSERVATIONS[observation] >= 1:
        b = np.broadcast_to(np.asarray(beta, dtype=np.float64), xa.shape[:1])
        cols.append(np.log(np.maximum(b, 1.0))[:, None])
    if OBSERVATIONS[observation] >= 2:
        c = np.broadcast_to(np.asarray(cov_trace, dtype=np.float64), xa.shape[:1])
        cols.append(np.log1p(np.maximum(c, 0.0))[:, None])
    out = np.concatenate(cols, axis=1)
    return out[0] if single else out


def actions(spec: PolicySpec, x: Any, u_min: float = -10.0, u_max: float = 10.0) -> np.ndarray:
    """The Rust core's actions of ``spec`` at inputs ``x`` (B, D + extra) or (D + extra,), clipped to
    [u_min, u_max] (a Gaussian policy's mean action). For a state-only policy the input is the
    state; otherwise build it with :func:`policy_input`."""
    from . import _tailcore

    xa = np.asarray(x, dtype=np.float64)
    single = xa.ndim == 1
    xa = np.atleast_2d(xa)
    n = _action_dim(spec)
    out = _tailcore.policy_actions(_core_spec(spec), xa, n, float(u_min), float(u_max))
    return out[0] if single else out


def offline_gain(spec: PolicySpec, d: int, u_min: float = -10.0, u_max: float = 10.0) -> np.ndarray:
    """The policy's offline linear fit Phi (N, D), u ~ -Phi x, as the simulator uses it."""
    from . import _tailcore

    return _tailcore.policy_offline_gain(_core_spec(spec), int(d), _action_dim(spec), float(u_min), float(u_max))


def _action_dim(spec: PolicySpec) -> int:
    if spec["kind"] == "linear":
        return int(np.atleast_2d(spec["K"]).shape[0])
    if spec["kind"] == "mlp":
        return int(np.atleast_2d(spec["layers"][-1]["weight"]).shape[0])
    if spec["kind"] == "gaussian":
        return int(np.atleast_2d(spec["mean"]).shape[0])
    return 1


def _core_spec(spec: PolicySpec) -> PolicySpec:
    """The spec as the core's ``Policy`` deserializes it (plain lists; ``meta`` is Python's own)."""
    return to_wire({k: v for k, v in spec.items() if k != "meta"})
