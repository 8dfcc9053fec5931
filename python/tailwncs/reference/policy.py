"""Control policies, numpy reference of ``crates/tailcore/src/policy.rs`` (docs/model.md "Control").

A policy is described by a dict (the same content the Rust core's ``Policy`` holds):

- ``{"kind": "zero"}``: u = 0. The action dimension N is ``spec["n"]`` if given, else the number
  of rows of ``spec["K"]`` if given, else 1.
- ``{"kind": "linear", "K": (N, D)}``: u = -K x.
- ``{"kind": "mlp", "layers": [(W (out, in), b (out,)), ...], "activation": "tanh" | "relu" |
  "identity", "squash": False, "out_scale": (N,), "out_offset": (N,)}``: hidden layers with the
  activation, a linear output layer, then optionally tanh squashing and the affine map
  ``out_offset + out_scale * v`` to the action box (SAC's convention). Defaults: ``tanh``, no
  squash, scale 1, offset 0. An optional ``"observation"`` (``"state"``, ``"state+age"``,
  ``"state+age+cov"``) makes the first layer take D + 0, 1 or 2 inputs (:mod:`.observation`).
- ``{"kind": "gaussian", "mean": W_mu (N, D), "std": W_sigma (N, D)}``: u ~ N(W_mu x,
  diag(|W_sigma x| + 1e-6)^2), drawn as ``W_mu x + (|W_sigma x| + 1e-6) z`` from standard normals z
  (:func:`sample_action`); its deterministic output is the mean.

Every action is finally clipped to ``[u_min, u_max]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import UnknownComponentError
from ._linalg import mm, solve
from .channel import array_nd, check_finite, invalid
from .observation import extra_inputs

Array = NDArray[np.float64]

__all__ = ["is_stochastic", "offline_gain", "policy_action", "raw_action", "sample_action", "validate_policy"]

#: Floor of the Gaussian policy's standard deviation (MushroomRL's ``eps``).
GAUSSIAN_STD_EPS = 1e-6

_ACTIVATIONS = {
    "tanh": np.tanh,
    "relu": lambda s: np.maximum(s, 0.0),
    "identity": lambda s: s,
}

#: Grid of the offline fit: {-3, -2.4, ..., 3} in every state dimension.
GRID = -3.0 + 0.6 * np.arange(11)


def _kind(spec: Mapping[str, Any]) -> str:
    kind = str(spec.get("kind", ""))
    if kind not in ("zero", "linear", "mlp", "gaussian"):
        raise UnknownComponentError(
            f"invalid `policy`: expected one of 'zero', 'linear', 'mlp', 'gaussian', got \"{kind}\""
        )
    return kind


def _zero_dim(spec: Mapping[str, Any]) -> int:
    if "n" in spec:
        return int(spec["n"])
    if spec.get("K") is not None:
        return int(np.atleast_2d(np.asarray(spec["K"], dtype=np.float64)).shape[0])
    return 1


def _layers(spec: Mapping[str, Any]) -> list[tuple[Array, Array]]:
    layers = spec.get("layers") or []
    out = []
    for i, layer in enumerate(layers):
        # A layer is a (W, b) pair or, as tailwncs.policy.mlp_policy builds it, {"weight", "bias"}.
        w, b = (layer["weight"], layer["bias"]) if isinstance(layer, Mapping) else layer
        name = f"mlp.layers[{i}]"
        W = np.asarray(w, dtype=np.float64)
        bias = np.asarray(b, dtype=np.float64).ravel()
        if W.ndim != 2:
            raise invalid(name, "a 2-dimensional weight (out, in)", f"shape {W.shape}")
        out.append((W, bias))
    return out


def validate_policy(spec: Mapping[str, Any], d: int, n: int) -> None:
    """Checks that ``spec`` maps D states to N actions (``Policy::validate`` in policy.rs)."""
    kind = _kind(spec)
    if kind == "linear":
        K = np.asarray(spec["K"], dtype=np.float64)
        if K.size != n * d or (K.ndim == 2 and K.shape != (n, d)):
            raise invalid("K", f"shape ({n}, {d})", f"shape {K.shape}")
        check_finite("K", K)
    elif kind == "gaussian":
        for name in ("mean", "std"):
            W = np.asarray(spec[name], dtype=np.float64)
            if W.size != n * d or (W.ndim == 2 and W.shape != (n, d)):
                raise invalid(name, f"shape ({n}, {d})", f"shape {W.shape}")
            check_finite(name, W)
    elif kind == "mlp":
        layers = _layers(spec)
        if not layers:
            raise invalid("mlp.layers", "at least one layer", "none")
        width = d + extra_inputs(spec)
        for i, (W, b) in enumerate(layers):
            name = f"mlp.layers[{i}]"
            n_out, n_in = W.shape
            if n_in != width or b.size != n_out:
                raise invalid(
                    name,
                    f"weight ({n_out}, {width}) and bias ({n_out})",
                    f"weight of shape {W.shape}, bias of {b.size}",
                )
            check_finite(name, np.concatenate([W.ravel(), b]))
            width = n_out
        scale = np.asarray(spec.get("out_scale", np.ones(width)), dtype=np.float64).ravel()
        offset = np.asarray(spec.get("out_offset", np.zeros(width)), dtype=np.float64).ravel()
        if width != n or scale.size != n or offset.size != n:
            raise invalid("mlp", f"{n} outputs (the action dimension)", width)
        if str(spec.get("activation", "tanh")) not in _ACTIVATIONS:
            raise UnknownComponentError(
                f"invalid `mlp.activation`: expected one of 'tanh', 'relu', 'identity', got \"{spec['activation']}\""
            )


def _mlp_forward(spec: Mapping[str, Any], x: Array) -> Array:
    layers = _layers(spec)
    act = _ACTIVATIONS[str(spec.get("activation", "tanh"))]
    h = x
    for i, (W, b) in enumerate(layers):
        h = mm(W, h) + b
        if i < len(layers) - 1:  # the output layer is linear
            h = act(h)
    if spec.get("squash", False):
        h = np.tanh(h)
    n = h.size
    scale = np.asarray(spec.get("out_scale", np.ones(n)), dtype=np.float64).ravel()
    offset = np.asarray(spec.get("out_offset", np.zeros(n)), dtype=np.float64).ravel()
    return offset + scale * h


def raw_action(spec: Mapping[str, Any], x: ArrayLike) -> Array:
    """Unclipped policy output for state ``x`` (D,)."""
    xa = array_nd(x, "x", 1)
    kind = _kind(spec)
    if kind == "zero":
        return np.zeros(_zero_dim(spec))
    if kind == "linear":
        K = np.asarray(spec["K"], dtype=np.float64).reshape(-1, xa.size)
        return -mm(K, xa)
    if kind == "gaussian":
        return mm(np.asarray(spec["mean"], dtype=np.float64).reshape(-1, xa.size), xa)
    return _mlp_forward(spec, xa)


def _action_dim(spec: Mapping[str, Any], d: int) -> int:
    kind = _kind(spec)
    if kind == "zero":
        return _zero_dim(spec)
    if kind == "linear":
        return int(np.asarray(spec["K"], dtype=np.float64).size // max(d, 1))
    if kind == "gaussian":
        return int(np.asarray(spec["mean"], dtype=np.float64).size // max(d, 1))
    return int(_layers(spec)[-1][0].shape[0]) if _layers(spec) else 0


def policy_action(spec: Mapping[str, Any], x: ArrayLike, u_min: float = -10.0, u_max: float = 10.0) -> Array:
    """Policy output for input ``x`` (D + extra,) clipped to ``[u_min, u_max]`` (``Policy::action``)."""
    xa = array_nd(x, "x", 1)
    d = xa.size - (extra_inputs(spec) if _kind(spec) == "mlp" else 0)
    validate_policy(spec, d, _action_dim(spec, d))
    return np.clip(raw_action(spec, xa), u_min, u_max)


def is_stochastic(spec: Mapping[str, Any]) -> bool:
    return _kind(spec) == "gaussian"


def sample_action(
    spec: Mapping[str, Any], x: ArrayLike, z: ArrayLike, u_min: float = -10.0, u_max: float = 10.0
) -> Array:
    """The action for standard normals ``z`` (N,), clipped (``Policy::sample``): a Gaussian policy's
    ``W_mu x + (|W_sigma x| + 1e-6) z``; any other policy ignores ``z``."""
    xa = array_nd(x, "x", 1)
    if not is_stochastic(spec):
        return policy_action(spec, xa, u_min, u_max)
    validate_policy(spec, xa.size, _action_dim(spec, xa.size))
    sd = np.abs(mm(np.asarray(spec["std"], dtype=np.float64).reshape(-1, xa.size), xa)) + GAUSSIAN_STD_EPS
    return np.clip(raw_action(spec, xa) + sd * np.asarray(z, dtype=np.float64), u_min, u_max)


def offline_gain(spec: Mapping[str, Any], d: int, n: int, u_min: float = -10.0, u_max: float = 10.0) -> Array:
    """The policy's offline linear fit Phi (N, D) with ``u ~ -Phi x`` (``Policy::offline_gain``).

    Exact for the zero (Phi = 0), linear (Phi = K) and Gaussian (Phi = -W_mu) policies; for an MLP,
    least squares over the clipped actions on the grid {-3, -2.4, ..., 3}^D through the normal equations
    ``(X^T X) Phi^T = -X^T U``, and Phi = 0 if X^T X is not positive definite.
    """
    validate_policy(spec, d, n)
    kind = _kind(spec)
    if kind == "zero":
        return np.zeros((n, d))
    if kind == "linear":
        return np.asarray(spec["K"], dtype=np.float64).reshape(n, d).copy()
    if kind == "gaussian":
        return -np.asarray(spec["mean"], dtype=np.float64).reshape(n, d)
    # Grid point idx has x_i = GRID[(idx // 11^i) % 11]: the first coordinate varies fastest.
    X = np.array([[GRID[(idx // 11**i) % 11] for i in range(d)] for idx in range(11**d)]).reshape(-1, d)
    # The features beyond the state at their fresh values (0: a state received now, exactly).
    fresh = np.zeros(extra_inputs(spec))
    U = np.array([policy_action(spec, np.concatenate([x, fresh]), u_min, u_max) for x in X]).reshape(-1, n)
    xtx, xtu = mm(X.T, X), mm(X.T, U)
    try:
        np.linalg.cholesky(xtx)
    except np.linalg.LinAlgError:
        return np.zeros((n, d))
    phi = -solve(xtx, xtu).T
    return phi if np.all(np.isfinite(phi)) else np.zeros((n, d))
