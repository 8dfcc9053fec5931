"""Training of the tail-based and classic policies with stable-baselines3 (Algorithm 1, step 1).

An epoch is ``episodes_per_epoch`` episodes of ``horizon`` steps (one PPO rollout); the mean raw
discounted return of each epoch's episodes is logged to CSV for the convergence figure (Fig. 1).
"""

from __future__ import annotations

import csv
import json
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidInputError
from ..policy import to_json
from ..scenario import SystemConfig
from .env import OBJECTIVES, TailControlVecEnv
from .export import export_sb3

ALGOS = ("ppo", "sac")
POLICIES = ("linear", "mlp")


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
) -> TrainResult:
    """Train a policy on the ``objective`` cost (an MLP actor has ``hidden`` tanh layers: small, since
    the simulator evaluates it for every system every slot) and write ``{objective}.json`` (plain weights),
    ``{objective}_returns.csv``, the SB3 model zip and the command that produced them to ``out``.
    ``aoi_period`` > 1 trains under stale information (see ``TailControlVecEnv``)."""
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
    for name, v in (("epochs", epochs), ("episodes_per_epoch", episodes_per_epoch), ("n_envs", n_envs)):
        if v < 1:
            raise InvalidInputError(f"invalid `{name}`: expected >= 1, got {v}")
    if episodes_per_epoch % n_envs:
        raise InvalidInputError(f"invalid `n_envs`: expected a divisor of episodes_per_epoch={episodes_per_epoch}")
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    horizon = 50
    base = TailControlVecEnv(
        n_envs=n_envs,
        seed=seed,
        system=system,
        objective=objective,
        horizon=horizon,
        aoi_period=aoi_period,
        stale_observation=stale_observation,
    )
    # Rewards span orders of magnitude on an unstable plant: normalize them for the learner only;
    # observations stay raw so the exported actor acts on true states.
    env = VecNormalize(base, norm_obs=False, norm_reward=True, gamma=0.9)
    steps_per_epoch = episodes_per_epoch * horizon
    if algo == "ppo":
        pi = [] if policy == "linear" else list(hidden)
        model = PPO(
            "MlpPolicy",
            env,
            n_steps=steps_per_epoch // n_envs,
            batch_size=500,
            n_epochs=5,
            gamma=0.9,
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
            gamma=0.9,
            seed=seed,
            verbose=0,
            learning_starts=1000,
            train_freq=50,
            gradient_steps=50,
            policy_kwargs={"net_arch": {"pi": pi, "qf": [64, 64]}},
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / f"{objective}_returns.csv"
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
    with progress_bar(f"train {objective} ({algo}, {policy})", total=epochs) as bar:
        cb = EpochLog(bar if progress else (lambda n=1: None))
        model.learn(total_timesteps=total, callback=cb)
    spec = export_sb3(model)
    meta = {
        "objective": objective,
        "algo": algo,
        "policy": policy,
        "epochs": epochs,
        "episodes_per_epoch": episodes_per_epoch,
        "seed": seed,
        "hidden": list(hidden) if policy == "mlp" else [],
        "final_mean_discounted_return": returns[-1] if returns else None,
        "command": command or "tailwncs " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
    }
    policy_path = out / f"{objective}.json"
    policy_path.write_text(to_json(spec, meta))
    model.save(out / f"{objective}_{algo}_{policy}.zip")
    (out / f"{objective}_command.txt").write_text(meta["command"] + "\n")
    (out / f"{objective}_meta.json").write_text(json.dumps(meta, indent=1))
    return TrainResult(policy_path, log_path, np.array(returns), spec)
