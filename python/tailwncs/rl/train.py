"""Training of the tail-based and classic policies with stable-baselines3 (Algorithm 1, step 1).

An epoch is ``episodes_per_epoch`` episodes of ``horizon`` steps (one PPO rollout); the mean raw
discounted return of each epoch's episodes is logged to CSV for the convergence figure (Fig. 1).
"""

from __future__ import annotations

import csv
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._command import portable_command
from ..errors import InvalidInputError
from ..policy import to_json
from ..scenario import Scenario, SystemConfig
from .env import OBJECTIVES, TailControlVecEnv
from .export import export_sb3

ALGOS = ("ppo", "sac")
POLICIES = ("linear", "mlp")
#: Where a PPO actor starts: SB3's random initialization, or fitted to the plant's LQR gain.
WARM_STARTS = ("none", "lqr")


@dataclass
class TrainResult:
    policy_path: Path
    log_path: Path
    returns: np.ndarray
    spec: dict[str, Any]


def train(
    objective: str = "tail",
    algo: str = "ppo",
    policy: str = "mlp",
    epochs: int = 100,
    episodes_per_epoch: int = 200,
    seed: int = 0,
    out: str | Path = "policies",
    n_envs: int = 8,
    hidden: tuple[int, ...] = (16, 16),
    system: SystemConfig | None = None,
    progress: bool = True,
    command: str | None = None,
    aoi_period: int = 1,
    stale_observation: str = "model",
    horizon: int = 50,
    num_systems: int | tuple[int, int] | None = None,
    predictor: str = "kalman",
    observation: str = "state",
    init_state: Any = None,
    name: str | None = None,
    init_range: float = 3.0,
    scenario: Scenario | None = None,
    gamma: float = 0.9,
    warm_start: str = "none",
) -> TrainResult:
    """Train a policy on the ``objective`` cost (an MLP actor has ``hidden`` tanh layers: small, since
    the simulator evaluates it for every system every slot) and write ``{name}.json`` (plain weights;
    ``name`` defaults to the objective; its ``meta`` records the plant, the information trained on,
    the settings and the command, with ``--out DIR`` for the output directory: ``_command.py``),
    ``{name}_returns.csv`` and the SB3 model ``{name}_{algo}_{policy}.zip`` to ``out``. ``system``
    is the plant (default the linearized mountain car). ``aoi_period`` > 1 trains under stale
    information (see ``TailControlVecEnv``); ``num_systems`` (M or a range drawn per episode) trains
    on what the simulator gives a controller (``information.py``: round robin receptions through
    the ``scenario``'s channel, default the paper's, ``predictor`` between them, the policy input
    of ``observation``), ``horizon`` steps from ``init_state`` or uniform in [-init_range,
    init_range]^D. ``gamma`` is the learner's discount and that of the logged return (the paper's
    0.9 by default: a horizon of ~10 slots; a plant whose slow modes span more slots needs more,
    e.g. 0.99 for the cart-pole at 20 ms). The metadata also carries the training curve
    (``returns``: the mean discounted return of every epoch, as in the CSV).

    ``warm_start="lqr"`` (PPO only) starts the actor at the plant's LQR law instead of SB3's random
    initialization: its mean is fitted by least squares to u = clip(-K x_hat) (K the DARE gain of
    the system's (A, B, Q, Y), x_hat the state part of the observation, as the ``lqr`` policy acts)
    on the observations of episodes run under that law plus exploration noise, and PPO then
    improves on it (``_fit_lqr_actor``). The fit's residual is recorded in the metadata."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    if objective not in OBJECTIVES:
        raise InvalidInputError(f"invalid `objective`: expected one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if algo not in ALGOS:
        raise InvalidInputError(f"invalid `algo`: expected one of {', '.join(ALGOS)}, got {algo!r}")
    if policy not in POLICIES:
        raise InvalidInputError(f"invalid `policy`: expected one of {', '.join(POLICIES)}, got {policy!r}")
    for param, v in (("epochs", epochs), ("episodes_per_epoch", episodes_per_epoch), ("n_envs", n_envs)):
        if v < 1:
            raise InvalidInputError(f"invalid `{param}`: expected >= 1, got {v}")
    if episodes_per_epoch % n_envs:
        raise InvalidInputError(f"invalid `n_envs`: expected a divisor of episodes_per_epoch={episodes_per_epoch}")
    if horizon < 1:
        raise InvalidInputError(f"invalid `horizon`: expected >= 1, got {horizon}")
    if not 0.0 < gamma < 1.0:
        raise InvalidInputError(f"invalid `gamma`: expected 0 < gamma < 1, got {gamma!r}")
    if warm_start not in WARM_STARTS:
        raise InvalidInputError(f"invalid `warm_start`: expected one of {', '.join(WARM_STARTS)}, got {warm_start!r}")
    if warm_start != "none" and (algo != "ppo" or policy != "mlp"):
        raise InvalidInputError(
            f"invalid `warm_start`: {warm_start!r} starts a PPO MLP actor; got algo={algo!r}, policy={policy!r}"
        )
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    name = name or objective
    env_kwargs: dict[str, Any] = {
        "system": system,
        "objective": objective,
        "horizon": horizon,
        "aoi_period": aoi_period,
        "stale_observation": stale_observation,
        "num_systems": num_systems,
        "predictor": predictor,
        "observation": observation,
        "init_state": init_state,
        "init_range": init_range,
        "scenario": scenario,
        "discount": gamma,
    }
    base = TailControlVecEnv(n_envs=n_envs, seed=seed, **env_kwargs)
    # Rewards span orders of magnitude on an unstable plant: normalize them for the learner only;
    # observations stay raw so the exported actor acts on true states.
    env = VecNormalize(base, norm_obs=False, norm_reward=True, gamma=gamma)
    steps_per_epoch = episodes_per_epoch * horizon
    if algo == "ppo":
        pi = [] if policy == "linear" else list(hidden)
        model = PPO(
            "MlpPolicy",
            env,
            n_steps=steps_per_epoch // n_envs,
            batch_size=500,
            n_epochs=5,
            gamma=gamma,
            gae_lambda=0.95,
            learning_rate=1e-3 if policy == "linear" else 3e-4,
            seed=seed,
            verbose=0,
            policy_kwargs={"net_arch": {"pi": pi, "vf": [64, 64]}},
        )
    else:
        pi = [] if policy == "linear" else list(hidden)
        model = SAC(
            "MlpPolicy",
            env,
            gamma=gamma,
            seed=seed,
            verbose=0,
            learning_starts=1000,
            train_freq=50,
            gradient_steps=50,
            policy_kwargs={"net_arch": {"pi": pi, "qf": [64, 64]}},
        )
    warm: dict[str, Any] | None = None
    if warm_start == "lqr":
        warm = _fit_lqr_actor(model, system or SystemConfig(), env_kwargs, n_envs, seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / f"{name}_returns.csv"
    returns: list[float] = []

    class EpochLog(BaseCallback):
        def __init__(self, bar: Any) -> None:
            super().__init__()
            self.bar = bar
            self.fh = log_path.open("w", newline="")
            self.writer = csv.writer(self.fh)
            self.writer.writerow(
                ["epoch", "mean_discounted_return", "std_discounted_return", "mean_return", "episodes"]
            )

        def _log_epoch(self) -> None:
            disc, raw = base.episode_discounted_returns, base.episode_returns
            if len(disc) < episodes_per_epoch:
                return
            d = np.array(disc[:episodes_per_epoch])
            r = np.array(raw[:episodes_per_epoch])
            del disc[:episodes_per_epoch], raw[:episodes_per_epoch]
            returns.append(float(d.mean()))
            self.writer.writerow([len(returns), d.mean(), d.std(), r.mean(), len(d)])
            self.fh.flush()  # an interrupted run keeps every epoch logged so far
            self.bar(1)

        def _on_step(self) -> bool:
            self._log_epoch()
            return True

        def _on_training_end(self) -> None:
            self._log_epoch()
            self.fh.close()

    from ..progress import progress_bar

    total = epochs * steps_per_epoch
    # SB3's default logger makes a fresh SB3-<date> folder in the temp directory per learn()
    # call even when it writes nothing; the returns are logged to `log_path` instead.
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))
    with progress_bar(f"train {name} ({algo}, {policy})", total=epochs) as bar:
        cb = EpochLog(bar if progress else (lambda n=1: None))
        model.learn(total_timesteps=total, callback=cb)
    spec = export_sb3(model)
    if observation != "state":
        spec["observation"] = observation
    sysc = system or SystemConfig()
    if num_systems is not None:
        lo, hi = (num_systems, num_systems) if isinstance(num_systems, int) else tuple(num_systems)
        channel = "the paper's channel" if scenario is None else "the fleet's channel"
        ages = f"round robin over M in [{lo}, {hi}] per episode, {channel}"
        pred = predictor
    elif aoi_period > 1:
        ages = f"a reception every {aoi_period} steps, exact"
        pred = {"model": "kalman (mean, exact receptions)", "last": "none (last reception held)"}[stale_observation]
    else:
        ages, pred = "the exact state every step", "none"
    meta = {
        "plant": sysc.plant,
        "system": sysc.model_dump(mode="json") if hasattr(sysc, "model_dump") else str(sysc),
        "observation": observation,
        "predictor": pred,
        "age_process": ages,
        "horizon": horizon,
        "init_state": None if init_state is None else [float(v) for v in np.ravel(init_state)],
        "init_range": float(init_range),
        "gamma": float(gamma),
        "objective": objective,
        "algo": algo,
        "policy": policy,
        "epochs": epochs,
        "episodes_per_epoch": episodes_per_epoch,
        "seed": seed,
        "warm_start": warm_start if warm is None else {"kind": warm_start, **warm},
        "hidden": list(hidden) if policy == "mlp" else [],
        "final_mean_discounted_return": returns[-1] if returns else None,
        "returns": [float(r) for r in returns],
        "command": command or portable_command(sys.argv[1:]),
    }
    # The policy file is the one record of the run: its weights and, under "meta", this.
    policy_path = out / f"{name}.json"
    policy_path.write_text(to_json(spec, meta))
    model.save(out / f"{name}_{algo}_{policy}.zip")
    return TrainResult(policy_path, log_path, np.array(returns), spec)


#: The warm start's data: episodes per environment run under the LQR law, the exploration noise's
#: standard deviation (SB3's initial actor std, exp(0) = 1, so the fit covers the states PPO's first
#: rollouts visit), and the fit's Adam steps and learning rate.
WARM_EPISODES_PER_ENV = 8
WARM_NOISE_STD = 1.0
WARM_FIT_STEPS = 3000
WARM_FIT_LR = 3e-3
#: The seed offset of the warm start's episodes: another stream than the training episodes'.
WARM_SEED_OFFSET = 7919


def _fit_lqr_actor(
    model: Any, system: SystemConfig, env_kwargs: dict[str, Any], n_envs: int, seed: int
) -> dict[str, Any]:
    """Fit the PPO actor's mean to the LQR law u = clip(-K x_hat, u_min, u_max) (``train``'s
    ``warm_start="lqr"``): run ``WARM_EPISODES_PER_ENV`` episodes per environment of a copy of the
    training environment (its own seed stream) under that law plus N(0, ``WARM_NOISE_STD``^2)
    exploration, then minimise the mean squared action error over the visited observations with
    Adam. Returns the fit's settings and its residual (RMS and largest absolute action error on
    the data, in the action's unit), for the policy's metadata."""
    import torch

    from .. import kernels
    from .env import TailControlVecEnv

    A, B, _, Q, Y, _, _ = system.matrices()
    K = np.asarray(kernels.lqr_gain(A, B, Q, Y), dtype=np.float64)
    env = TailControlVecEnv(n_envs=n_envs, seed=seed + WARM_SEED_OFFSET, **env_kwargs)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    d = K.shape[1]
    rng = np.random.default_rng([seed, WARM_SEED_OFFSET])
    obs = env.reset()
    seen = []
    for _ in range(WARM_EPISODES_PER_ENV * int(env_kwargs["horizon"])):
        seen.append(np.asarray(obs, dtype=np.float64))
        u = np.clip(-(np.asarray(obs, dtype=np.float64)[:, :d] @ K.T), low, high)
        u = u + WARM_NOISE_STD * rng.standard_normal(u.shape)
        obs, _, _, _ = env.step(np.clip(u, low, high).astype(np.float32))
    env.close()
    X = np.concatenate(seen)
    X = X[np.all(np.isfinite(X), axis=1)]
    target = np.clip(-(X[:, :d] @ K.T), low, high)
    policy = model.policy
    net = torch.nn.Sequential(policy.mlp_extractor.policy_net, policy.action_net)
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    opt = torch.optim.Adam(params, lr=WARM_FIT_LR)
    xt = torch.as_tensor(X, dtype=torch.float32)
    yt = torch.as_tensor(target, dtype=torch.float32)
    for _ in range(WARM_FIT_STEPS):
        opt.zero_grad()
        loss = torch.mean((net(xt) - yt) ** 2)
        loss.backward()
        opt.step()
    with torch.no_grad():
        err = (net(xt) - yt).double().numpy()
    return {
        "gain": K.tolist(),
        "samples": int(len(X)),
        "noise_std": WARM_NOISE_STD,
        "fit_steps": WARM_FIT_STEPS,
        "rms_action_error": float(np.sqrt(np.mean(err**2))),
        "max_action_error": float(np.max(np.abs(err))),
    }
