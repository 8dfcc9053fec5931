"""The learned scheduler's policy (issue 20; docs/model.md, decision 25): a per-system
scorer shared by every row of the observation, so the policy is permutation-equivariant and serves
any M <= M_max.

Observation (M_max, 10): rows [f0..f5, valid, c0..c2] (padding rows all zero), c0..c2 the
system's class descriptors; action Discrete(M_max + 1), a < M_max a system, M_max = "nobody". A
scorer takes the 6 features, or with ``features = 9`` the features and the class descriptors.
``ScorerPolicy`` is the SB3 actor-critic PPO trains; ``export_scorer`` writes its scorer as the
plain-weight ``{"kind": "scorer", ...}`` spec the Rust core evaluates and ``scorer_decisions`` is
that spec's greedy decision in numpy (no torch needed).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._convert import scorer_inputs as _spec_inputs
from ..errors import InvalidInputError

FEATURES = 6  # f0..f5 (docs/model.md, decision 25); column 6 is the valid flag
#: What the scorer observes, as a trained scheduler's ``meta`` records it.
SCORER_OBSERVATION = (
    "6 features per system: ln(1 + AoI), eligibility, p_hat, ln(1 + tr(Q Psi)), ln(1 + x_hat^T Q x_hat), "
    "asinh(value of information)"
)
CLASS_FEATURES = 3  # c0..c2, columns 7..9 (docs/model.md, "Learned scheduling")
#: What a scorer with the class descriptors observes after the features.
CLASS_OBSERVATION = "3 class descriptors per system: asinh(100 ln rho(A)), asinh(1000 tr(Q W)), log10(channel gain)"
ROW = FEATURES + 1 + CLASS_FEATURES
ELIGIBLE, VALID = 1, FEATURES  # the columns that mask a row
INPUTS = (FEATURES, FEATURES + CLASS_FEATURES)  # what a scorer may take


def scorer_inputs(obs: Any, features: int) -> Any:
    """A scorer's inputs from observation rows (..., ROW): the 6 features, or with
    ``features = 9`` the features and then the class descriptors (numpy or torch)."""
    if features == FEATURES:
        return obs[..., :FEATURES]
    cat = np.concatenate if isinstance(obs, np.ndarray) else th.cat
    return cat([obs[..., :FEATURES], obs[..., FEATURES + 1 :]], -1)


MASKED_LOGIT = -1e9  # logit of an ineligible or padding row: probability 0 in float32
ACTIVATIONS = ("tanh", "relu")


def _check_obs(obs: Any) -> np.ndarray:
    o = np.asarray(obs, dtype=np.float64)
    if o.ndim != 3 or o.shape[2] != ROW:
        raise InvalidInputError(f"invalid `obs`: expected shape (B, M_max, {ROW}), got {o.shape}")
    return o


def _check_spec(spec: Any) -> tuple[list[tuple[np.ndarray, np.ndarray]], str, float]:
    if not isinstance(spec, dict) or spec.get("kind") != "scorer":
        raise InvalidInputError("invalid `spec`: expected a scorer spec dict with kind 'scorer'")
    n_in = _spec_inputs(spec)
    if n_in not in INPUTS:
        raise InvalidInputError(f"invalid `spec`: expected features in {INPUTS}, got {spec.get('features')!r}")
    act = spec.get("activation", "tanh")
    if act not in ACTIVATIONS:
        raise InvalidInputError(f"invalid `activation`: expected one of {', '.join(ACTIVATIONS)}, got {act!r}")
    layers = []
    fan_in = n_in
    for i, layer in enumerate(spec.get("layers") or []):
        w = np.asarray(layer["weight"], dtype=np.float64)
        b = np.asarray(layer["bias"], dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != fan_in or b.shape != (w.shape[0],):
            raise InvalidInputError(
                f"invalid `layers[{i}]`: expected weight (out, {fan_in}) and bias (out,), got {w.shape} and {b.shape}"
            )
        layers.append((w, b))
        fan_in = w.shape[0]
    if not layers or fan_in != 1:
        raise InvalidInputError("invalid `layers`: expected at least one layer and a last layer with 1 output")
    return layers, act, float(spec["nobody"])


def scorer_scores(spec: dict[str, Any], features: np.ndarray) -> np.ndarray:
    """score = MLP(features) in float64 (docs/model.md, decision 25: hidden layers with the spec's
    activation, a linear last layer with one output); ``features`` (..., F) -> scores (...), F the
    spec's ``features`` (6, or 9 with the class descriptors)."""
    layers, act, _ = _check_spec(spec)
    h = np.asarray(features, dtype=np.float64)
    n_in = _spec_inputs(spec)
    if h.shape[-1] != n_in:
        raise InvalidInputError(f"invalid `features`: expected a last axis of {n_in}, got shape {h.shape}")
    for i, (w, b) in enumerate(layers):
        h = h @ w.T + b
        if i < len(layers) - 1:
            h = np.tanh(h) if act == "tanh" else np.maximum(h, 0.0)
    return h[..., 0]


def scorer_decisions(spec: dict[str, Any], obs: np.ndarray) -> np.ndarray:
    """The scorer's greedy single-channel action for each observation (B, M_max, 10) -> (B,):
    the best eligible valid row (ties to the lowest index) if its score > nobody (strict; NaN is
    never chosen), else M_max ("nobody") (docs/model.md, decision 25, with C = 1). This is
    ``ScorerPolicy.predict(obs, deterministic=True)`` up to float32 rounding (and exact ties, where
    the torch argmax of [scores, nobody] picks the system)."""
    o = _check_obs(obs)
    _, _, nobody = _check_spec(spec)
    scores = scorer_scores(spec, scorer_inputs(o, _spec_inputs(spec)))
    ok = (o[..., VALID] != 0) & (o[..., ELIGIBLE] != 0) & ~np.isnan(scores)
    masked = np.where(ok, scores, -np.inf)
    best = np.argmax(masked, axis=1)  # the first maximum: ties go to the lowest index
    top = masked[np.arange(len(o)), best]
    return np.where(top > nobody, best, o.shape[1]).astype(np.int64)


def export_scorer(model_or_policy: Any) -> dict[str, Any]:
    """The scorer of a trained ``ScorerPolicy`` (or an SB3 model holding one) as the plain-weight
    spec (float64 lists): {"kind": "scorer", "features": 6 or 9, "activation", "layers", "nobody"}."""
    import torch.nn as nn

    policy = getattr(model_or_policy, "policy", model_or_policy)
    if not (hasattr(policy, "scorer") and hasattr(policy, "nobody")):
        raise InvalidInputError(f"cannot export a {type(policy).__name__}: expected a ScorerPolicy")
    layers = [
        {
            "weight": mod.weight.detach().cpu().double().numpy().tolist(),
            "bias": mod.bias.detach().cpu().double().numpy().tolist(),
        }
        for mod in policy.scorer
        if isinstance(mod, nn.Linear)
    ]
    return {
        "kind": "scorer",
        "features": policy.features,
        "activation": policy.activation,
        "layers": layers,
        "nobody": float(policy.nobody.detach().cpu().double().item()),
    }


try:
    import torch as th
    from gymnasium import spaces
    from stable_baselines3.common.distributions import CategoricalDistribution, Distribution
    from stable_baselines3.common.policies import ActorCriticPolicy
    from torch import nn
except ImportError:  # the rl extra is not installed: only the numpy half above is available
    ActorCriticPolicy = None


if ActorCriticPolicy is not None:

    def _mlp(sizes: list[int], act: type[nn.Module], last_act: bool) -> nn.Sequential:
        mods: list[nn.Module] = []
        for i in range(len(sizes) - 1):
            mods.append(nn.Linear(sizes[i], sizes[i + 1]))
            if i < len(sizes) - 2 or last_act:
                mods.append(act())
        return nn.Sequential(*mods)

    class ScorerPolicy(ActorCriticPolicy):  # type: ignore[misc, valid-type]
        """Permutation-equivariant actor-critic for the single-channel scheduler.

        Actor: logits = [scorer(inputs of row m) for every row, nobody] (the inputs: the 6
        features, or with ``features = 9`` also the class descriptors, ``scorer_inputs``), rows with valid == 0 or
        eligible == 0 set to -1e9 (nobody is never masked); ``scorer`` is one MLP shared by all
        rows (``hidden`` layers with ``activation``, 1 output), ``nobody`` a learnable scalar
        (init 0). Critic: a per-row tanh embedding (``value_hidden`` layers, default ``hidden``)
        mean-pooled over the valid rows, concatenated with the fraction of valid rows that are
        eligible, then a linear layer. Both are invariant to the row order and to padding, so one
        policy serves every M <= M_max. The SB3 feature extractor / mlp_extractor are unused.
        """

        def __init__(
            self,
            observation_space: spaces.Space,
            action_space: spaces.Space,
            lr_schedule: Any,
            hidden: tuple[int, ...] | list[int] = (32, 32),
            activation: str = "tanh",
            value_hidden: tuple[int, ...] | list[int] | None = None,
            features: int = FEATURES,
            **kwargs: Any,
        ) -> None:
            if not (
                isinstance(observation_space, spaces.Box)
                and len(observation_space.shape) == 2
                and observation_space.shape[1] == ROW
            ):
                raise InvalidInputError(
                    f"invalid `observation_space`: expected a Box of shape (M_max, {ROW}), got {observation_space}"
                )
            m_max = observation_space.shape[0]
            if not (isinstance(action_space, spaces.Discrete) and int(action_space.n) == m_max + 1):
                raise InvalidInputError(f"invalid `action_space`: expected Discrete({m_max + 1}), got {action_space}")
            if activation not in ACTIVATIONS:
                raise InvalidInputError(
                    f"invalid `activation`: expected one of {', '.join(ACTIVATIONS)}, got {activation!r}"
                )
            if features not in INPUTS:
                raise InvalidInputError(f"invalid `features`: expected one of {INPUTS}, got {features!r}")
            sizes = [int(h) for h in hidden]
            vsizes = sizes if value_hidden is None else [int(h) for h in value_hidden]
            if any(h < 1 for h in (*sizes, *vsizes)):
                raise InvalidInputError(f"invalid `hidden`: expected positive layer sizes, got {hidden!r}")
            # Read by _build, which ActorCriticPolicy.__init__ calls.
            self.hidden, self.value_hidden, self.activation, self.m_max = sizes, vsizes, activation, m_max
            self.features = int(features)
            kwargs.pop("net_arch", None)
            kwargs.pop("activation_fn", None)
            if kwargs.get("use_sde"):
                raise InvalidInputError("invalid `use_sde`: a categorical scheduler has no gSDE")
            super().__init__(
                observation_space,
                action_space,
                lr_schedule,
                net_arch=[],
                activation_fn=nn.Tanh if activation == "tanh" else nn.ReLU,
                **kwargs,
            )

        def _build(self, lr_schedule: Any) -> None:
            """The scorer, nobody and critic (replacing SB3's mlp_extractor/action_net/value_net),
            orthogonal init with SB3's gains (sqrt 2 hidden, 0.01 for the scorer's output so the
            initial policy is near uniform, 1 for the value head) and the optimizer."""
            act = nn.Tanh if self.activation == "tanh" else nn.ReLU
            self.scorer = _mlp([self.features, *self.hidden, 1], act, last_act=False)
            self.nobody = nn.Parameter(th.zeros(()))
            self.value_embed = _mlp([self.features, *self.value_hidden], nn.Tanh, last_act=True)
            embed_dim = self.value_hidden[-1] if self.value_hidden else self.features
            self.value_head = nn.Linear(embed_dim + 1, 1)
            if self.ortho_init:
                linears = [m for m in self.scorer if isinstance(m, nn.Linear)]
                for m in linears[:-1]:
                    self.init_weights(m, gain=np.sqrt(2))
                self.init_weights(linears[-1], gain=0.01)
                self.value_embed.apply(lambda m: self.init_weights(m, gain=np.sqrt(2)))
                self.init_weights(self.value_head, gain=1.0)
            self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

        def _get_constructor_parameters(self) -> dict[str, Any]:
            data = super()._get_constructor_parameters()
            data.update(
                hidden=list(self.hidden),
                activation=self.activation,
                value_hidden=list(self.value_hidden),
                features=self.features,
            )
            return data

        # -- the networks --------------------------------------------------------------------
        def scores(self, obs: th.Tensor) -> th.Tensor:
            """Unmasked scores (B, M_max) of every row."""
            return self.scorer(scorer_inputs(obs, self.features)).squeeze(-1)

        def action_logits(self, obs: th.Tensor) -> th.Tensor:
            """[masked scores, nobody] (B, M_max + 1)."""
            obs = obs.float()
            ok = (obs[..., VALID] != 0) & (obs[..., ELIGIBLE] != 0)
            s = th.where(ok, self.scores(obs), th.full_like(obs[..., 0], MASKED_LOGIT))
            return th.cat([s, self.nobody.expand(s.shape[0], 1)], dim=1)

        def _values(self, obs: th.Tensor) -> th.Tensor:
            obs = obs.float()
            valid = (obs[..., VALID] != 0).float()
            n = valid.sum(dim=1, keepdim=True).clamp(min=1.0)
            emb = self.value_embed(scorer_inputs(obs, self.features))
            pooled = (emb * valid.unsqueeze(-1)).sum(dim=1) / n
            frac = (valid * (obs[..., ELIGIBLE] != 0).float()).sum(dim=1, keepdim=True) / n
            return self.value_head(th.cat([pooled, frac], dim=1))

        def _distribution(self, obs: th.Tensor) -> Distribution:
            assert isinstance(self.action_dist, CategoricalDistribution)
            return self.action_dist.proba_distribution(action_logits=self.action_logits(obs))

        # -- the SB3 contract (ActorCriticPolicy's versions route through mlp_extractor) -----
        def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
            """Action (B,), value (B, 1), log prob (B,) -- collect_rollouts."""
            distribution = self._distribution(obs)
            actions = distribution.get_actions(deterministic=deterministic)
            log_prob = distribution.log_prob(actions)
            return actions.reshape((-1, *self.action_space.shape)), self._values(obs), log_prob

        def evaluate_actions(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
            """Value (B, 1), log prob (B,), entropy (B,) -- PPO.train."""
            distribution = self._distribution(obs)
            return self._values(obs), distribution.log_prob(actions), distribution.entropy()

        def get_distribution(self, obs: th.Tensor) -> Distribution:
            """The masked categorical; ActorCriticPolicy._predict (predict) takes its mode or a sample."""
            return self._distribution(obs)

        def predict_values(self, obs: th.Tensor) -> th.Tensor:
            """Value (B, 1) -- bootstrap at truncation and after each rollout."""
            return self._values(obs)

else:  # pragma: no cover

    class ScorerPolicy:  # type: ignore[no-redef]
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            raise ImportError("ScorerPolicy needs stable-baselines3: pip install 'tailwncs[rl]'")
