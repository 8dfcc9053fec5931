"""Export of stable-baselines3 actors to plain weights the Rust core evaluates (no torch needed
to load them): PPO/A2C Gaussian actors (deterministic action = mean) and SAC/TD3-style squashed
actors."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InvalidInputError
from ..policy import PolicySpec, mlp_policy

_ACT = {"Tanh": "tanh", "ReLU": "relu", "Identity": "identity"}


def _linear_layers(modules: Any) -> tuple[list[tuple[np.ndarray, np.ndarray]], str]:
    import torch.nn as nn

    layers, acts = [], set()
    for mod in modules:
        if isinstance(mod, nn.Linear):
            layers.append((mod.weight.detach().cpu().double().numpy(), mod.bias.detach().cpu().double().numpy()))
        elif type(mod).__name__ in _ACT:
            acts.add(_ACT[type(mod).__name__])
        elif isinstance(mod, nn.Flatten):
            continue
        else:
            raise InvalidInputError(f"cannot export layer {type(mod).__name__}: only Linear + Tanh/ReLU MLPs")
    if len(acts) > 1:
        raise InvalidInputError(f"cannot export mixed activations {sorted(acts)}")
    return layers, (acts.pop() if acts else "identity")


def export_sb3(model: Any) -> PolicySpec:
    """The deterministic actor of an SB3 model as a policy spec (``kind = "mlp"``); its Rust
    evaluation equals ``model.predict(obs, deterministic=True)`` (clipped to the action box)."""
    policy = model.policy
    low = np.asarray(model.action_space.low, dtype=np.float64)
    high = np.asarray(model.action_space.high, dtype=np.float64)
    if hasattr(policy, "action_net") and hasattr(policy, "mlp_extractor"):  # PPO, A2C
        if getattr(policy, "squash_output", False):
            raise InvalidInputError("cannot export a squashed Gaussian actor (use_sde with squash_output)")
        hidden, act = _linear_layers(policy.mlp_extractor.policy_net)
        out, _ = _linear_layers([policy.action_net])
        return mlp_policy(hidden + out, act, squash=False)
    if hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # SAC, TD3
        actor = policy.actor
        hidden, act = _linear_layers(actor.latent_pi if hasattr(actor, "latent_pi") else actor.mu[:-1])
        mu = actor.mu if not hasattr(actor, "latent_pi") else [actor.mu]
        out, _ = _linear_layers(mu if hasattr(actor, "latent_pi") else [actor.mu[-2]])
        return mlp_policy(hidden + out, act, squash=True, out_scale=(high - low) / 2, out_offset=(high + low) / 2)
    raise InvalidInputError(f"cannot export a {type(model).__name__} policy")
