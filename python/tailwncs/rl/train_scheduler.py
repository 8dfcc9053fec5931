"""Training of the learned scheduler (issue 20; docs/model.md, decision 25): PPO with the
permutation-equivariant ``ScorerPolicy`` on ``SchedulingVecEnv`` (one WNCS per env, one slot per
step, reward -(1/M) sum_m stage cost, eq. 7), exported to the plain-weight scorer spec.

Writes, like ``rl/train.py``: ``{name}.json`` (the scorer spec with the run's ``meta``:
hyperparameters, versions, timing breakdown and the command, with ``--out DIR`` for the output
directory), ``{name}_returns.csv`` (per rollout: env steps, mean undiscounted return of the
episodes finished in it, wall seconds) and the SB3 model ``{name}_ppo.zip``.
"""

from __future__ import annotations

import csv
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._command import portable_command
from ..errors import InvalidInputError
from ..experiments.leaderboard import plot_learning_curve
from ..policy import to_json
from .scheduler_policy import CLASS_FEATURES, CLASS_OBSERVATION, FEATURES, SCORER_OBSERVATION, export_scorer

__all__ = ["PPO_DEFAULTS", "SchedulerTrainResult", "plot_learning_curve", "train_scheduler"]

DEFAULT_NUM_SYSTEMS = (3, 6, 9, 12, 15, 18, 21)
#: The most fleets a family-trained run draws for its pool (one per episode up to it).
FAMILY_POOL = 4096
#: What a family-trained run draws a fleet for: every episode, or every environment (for the run).
FLEET_PER = ("episode", "environment")

#: PPO defaults sized for 2 cores and a <= 15 minute run: 28 envs x 128 steps = 3584 samples per
#: rollout, 7 minibatches x 5 epochs per update.
PPO_DEFAULTS: dict[str, Any] = {
    "n_steps": 128,
    "batch_size": 512,
    "n_epochs": 5,
    "learning_rate": 3e-4,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "ent_coef": 0.01,
    "clip_range": 0.2,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
    "normalize_advantage": True,
}


@dataclass
class SchedulerTrainResult:
    weights_path: Path
    log_path: Path
    returns: np.ndarray
    spec: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)


def _num_systems(num_systems: int | Sequence[int]) -> tuple[int, ...]:
    ms = (num_systems,) if isinstance(num_systems, (int, np.integer)) else tuple(num_systems)
    if not ms or any(isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1 for m in ms):
        raise InvalidInputError(f"invalid `num_systems`: expected positive integers, got {num_systems!r}")
    return tuple(int(m) for m in ms)


def _plain(v: Any) -> Any:
    """A JSON value for the meta (schedules, classes: their repr)."""
    if isinstance(v, (bool, int, float, str, type(None))):
        return v
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    return repr(v)


def _versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    from .. import __version__

    return {
        "tailwncs": __version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def train_scheduler(
    num_systems: int | Sequence[int] = DEFAULT_NUM_SYSTEMS,
    n_envs: int = 28,
    horizon: int = 200,
    total_steps: int = 1_000_000,
    seed: int = 0,
    out: str | Path = "policies",
    name: str = "scheduler",
    predictor: str = "kalman",
    policy: str = "aware",
    hidden: tuple[int, ...] = (32, 32),
    progress: bool = True,
    command: str | None = None,
    env: Any = None,
    activation: str = "tanh",
    normalize_reward: bool = True,
    log_cost: bool = True,
    family: Any = None,
    draw_seed: int = 1,
    fleet_per: str = "episode",
    class_features: bool = False,
    **ppo_kwargs: Any,
) -> SchedulerTrainResult:
    """Train the scorer with PPO for ``total_steps`` env steps (slots, summed over envs) on
    ``SchedulingVecEnv(n_envs, seed, num_systems, max(num_systems), predictor, policy, horizon)``
    (env i runs M = num_systems[i % len]) or on a prebuilt, unwrapped SB3 ``VecEnv`` ``env``
    (then ``n_envs``/``num_systems``/``horizon``/``predictor``/``policy`` only go to the meta).
    ``ppo_kwargs`` override ``PPO_DEFAULTS`` (``policy_kwargs`` merge into the scorer's). Rewards
    are normalized for the learner only (``normalize_reward``, SB3 ``VecNormalize``); the logged
    returns are the raw ones. With ``log_cost`` the learner sees -ln(1 + slot cost) instead of
    -(slot cost): a starved mountain car's cost grows to about 1e12 before it leaves the
    divergence bound, and rewards spanning twelve decades swamp PPO's advantage estimates (the
    first rollouts of a random scorer average -1e12 per episode); the log keeps every slot's
    signal and its order.

    With ``family`` (a :class:`tailwncs.family.Family`), every episode runs a fleet of its own,
    drawn from the family with draw seed ``draw_seed`` (its classes, M and fading on one
    sub-channel; the loss-aware success probabilities in the features): episode j of
    environment i runs fleet (i + j n_envs) mod P of a pool of P fleets, P the run's episodes (at
    most :data:`FAMILY_POOL`); with ``fleet_per="environment"``, environment i runs fleet i for
    the whole run. ``num_systems`` is then unused.

    With ``class_features`` the scorer takes each system's three class descriptors after its six
    features (``features = 9``; the observation's columns 7-9), so one network can tell the
    classes of a fleet apart."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecNormalize

    class LogCost(VecEnvWrapper):
        """The learner's reward -ln(1 + slot cost) (``log_cost``)."""

        def reset(self) -> Any:
            return self.venv.reset()

        def step_wait(self) -> Any:
            obs, rew, dones, infos = self.venv.step_wait()
            return obs, -np.log1p(-np.minimum(rew, 0.0)).astype(np.float32), dones, infos

    from .scheduler_policy import ScorerPolicy

    ms = _num_systems(num_systems)
    for param, v in (("n_envs", n_envs), ("horizon", horizon), ("total_steps", total_steps)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InvalidInputError(f"invalid `{param}`: expected an integer >= 1, got {v!r}")
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    fleets = None
    if fleet_per not in FLEET_PER:
        raise InvalidInputError(f"invalid `fleet_per`: expected one of {', '.join(FLEET_PER)}, got {fleet_per!r}")
    per_episode = fleet_per == "episode"
    if env is None and family is not None and per_episode:
        # A fleet per episode: as many as the run has episodes (and a round of environments),
        # at most FAMILY_POOL; episode j of environment i runs fleet (i + j E) mod P.
        episodes = -(-int(total_steps) // int(horizon)) + int(n_envs)
        fleets = family.draw(draw_seed, min(FAMILY_POOL, episodes))
        ms = tuple(sorted({d.num_systems for d in fleets}))
    elif env is None and family is not None:
        fleets = family.draw(draw_seed, n_envs)
        ms = tuple(d.num_systems for d in fleets)
    if env is None:
        from .scheduling import SchedulingVecEnv

        base = SchedulingVecEnv(
            n_envs=n_envs,
            seed=seed,
            num_systems=ms,
            max_systems=max(ms),
            predictor=predictor,
            policy=policy,
            horizon=horizon,
            # One sub-channel, as ScorerPolicy's categorical pick is: at C channels the core
            # takes the C best scores of the same scorer.
            scenario=[d.scenario(loss_aware=True).replace(channels=1) for d in fleets]
            if fleets and not per_episode
            else None,
            pool=[d.scenario(loss_aware=True).replace(channels=1) for d in fleets] if fleets and per_episode else None,
        )
    else:
        base = env
    n_envs = base.num_envs
    params = {**PPO_DEFAULTS, **ppo_kwargs}
    policy_kwargs = {
        "hidden": tuple(hidden),
        "activation": activation,
        "features": FEATURES + CLASS_FEATURES if class_features else FEATURES,
        **(params.pop("policy_kwargs", None) or {}),
    }
    params["batch_size"] = min(int(params["batch_size"]), int(params["n_steps"]) * n_envs)
    learner_env = LogCost(base) if log_cost else base
    train_env = (
        VecNormalize(learner_env, norm_obs=False, norm_reward=True, gamma=params["gamma"])
        if normalize_reward
        else learner_env
    )
    model = PPO(ScorerPolicy, train_env, seed=seed, verbose=0, policy_kwargs=policy_kwargs, **params)
    # SB3's default logger makes a fresh SB3-<date> folder per learn() call (see rl/train.py).
    model.set_logger(Logger(folder=None, output_formats=[]))

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / f"{name}_returns.csv"
    returns: list[float] = []
    # The env's own raw returns when it keeps them (SchedulingVecEnv), else summed here.
    own_returns = not hasattr(base, "episode_returns")

    class Timing(BaseCallback):
        """Wall-time split of learn(): the simulator (``step_wait`` of the unwrapped env), the
        policy forward during collection, the rest of collection, and PPO's ``train()`` (from a
        rollout's end to the next rollout's start). Logs each rollout's finished episodes."""

        def __init__(self, bar: Any) -> None:
            super().__init__()
            self.bar = bar
            self.env_s = self.forward_s = self.rollout_s = self.train_s = 0.0
            self.t_rollout: float | None = None
            self.t_train: float | None = None
            self.t0 = time.perf_counter()
            self.episodes = 0
            self.own: list[float] = []
            self.seen = len(self._returns())
            self._ret = np.zeros(n_envs)
            self.fh = log_path.open("w", newline="")
            self.writer = csv.writer(self.fh)
            self.writer.writerow(["step", "mean_return", "wall_s"])

        def _returns(self) -> list[float]:
            return self.own if own_returns else base.episode_returns

        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()
            step_wait, forward = base.step_wait, self.model.policy.forward

            def timed_step_wait() -> Any:
                t = time.perf_counter()
                res = step_wait()
                self.env_s += time.perf_counter() - t
                if own_returns:
                    self._ret += res[1]
                    for i in np.flatnonzero(res[2]):
                        self.own.append(float(self._ret[i]))
                        self._ret[i] = 0.0
                return res

            def timed_forward(*args: Any, **kwargs: Any) -> Any:
                t = time.perf_counter()
                res = forward(*args, **kwargs)
                self.forward_s += time.perf_counter() - t
                return res

            base.step_wait = timed_step_wait
            self.model.policy.forward = timed_forward

        def _on_rollout_start(self) -> None:
            now = time.perf_counter()
            if self.t_train is not None:
                self.train_s += now - self.t_train
            self.t_rollout = now

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            now = time.perf_counter()
            self.rollout_s += now - self.t_rollout
            self.t_train = now
            finished = self._returns()
            if len(finished) < self.seen:  # the env started a fresh list
                self.seen = 0
            new = finished[self.seen :]
            self.seen = len(finished)
            if new:
                self.episodes += len(new)
                returns.append(float(np.mean(new)))
                self.writer.writerow([self.model.num_timesteps, returns[-1], round(now - self.t0, 3)])
                self.fh.flush()  # an interrupted run keeps every rollout logged so far
            self.bar(int(params["n_steps"]) * n_envs)

        def _on_training_end(self) -> None:
            if self.t_train is not None:
                self.train_s += time.perf_counter() - self.t_train
            self.fh.close()
            del base.step_wait, self.model.policy.forward  # back to the class methods

    from ..progress import progress_bar

    t_start = time.perf_counter()
    if progress:
        with progress_bar(f"train {name} (ppo, scorer)", total=int(total_steps)) as bar:
            cb = Timing(bar)
            model.learn(total_timesteps=int(total_steps), callback=cb)
    else:
        cb = Timing(lambda n=1: None)
        model.learn(total_timesteps=int(total_steps), callback=cb)
    wall = time.perf_counter() - t_start

    spec = export_scorer(model)
    hyper = {k: _plain(v) for k, v in params.items()}
    hyper["policy_kwargs"] = {k: _plain(v) for k, v in policy_kwargs.items()}
    # What the scheduler was trained on, as a policy's meta says it (``tailwncs policies``).
    scenarios = getattr(getattr(base, "_b", None), "scenarios", None)
    plants = sorted({s.plant for sc in scenarios for s in sc.systems}) if scenarios else []
    meta = {
        "algo": "ppo",
        "policy_class": "ScorerPolicy",
        "env": type(base).__name__,
        "plant": ", ".join(plants) if plants else None,
        "observation": SCORER_OBSERVATION + ("; " + CLASS_OBSERVATION if class_features else ""),
        "family": (
            f"{family.describe()}: fleets 0-{len(fleets) - 1} of draw seed {draw_seed}, one per episode "
            f"(episode j of environment i on fleet (i + j {n_envs}) mod {len(fleets)}), each on one sub-channel"
            if fleets and per_episode
            else f"{family.describe()}: fleets 0-{n_envs - 1} of draw seed {draw_seed}, one per environment, "
            "each on one sub-channel"
            if fleets
            else f"M in {list(ms)}, dealt to the {n_envs} environments in turn"
        ),
        "pool": len(fleets) if fleets and per_episode else None,
        "family_ranges": family.ranges() if fleets else None,
        "num_systems": list(ms),
        "max_systems": max(ms),
        "n_envs": n_envs,
        "horizon": horizon,
        "predictor": predictor,
        "policy": policy,
        "seed": seed,
        "hidden": list(hidden),
        "activation": activation,
        "normalize_reward": normalize_reward,
        "log_cost": log_cost,
        "hyperparameters": hyper,
        "total_steps": int(total_steps),
        "num_timesteps": int(model.num_timesteps),
        "episodes": cb.episodes,
        "final_mean_return": returns[-1] if returns else None,
        "timing": {
            "total_wall_s": wall,
            "env_step_s": cb.env_s,
            "policy_forward_s": cb.forward_s,
            "collection_other_s": cb.rollout_s - cb.env_s - cb.forward_s,
            "collection_s": cb.rollout_s,
            "ppo_update_s": cb.train_s,
            "steps_per_s": model.num_timesteps / wall if wall > 0 else None,
        },
        "versions": _versions(),
        "command": command or portable_command(sys.argv[1:]),
    }
    # The weights file is the one record of the run: the scorer and, under "meta", this.
    weights_path = out / f"{name}.json"
    weights_path.write_text(to_json(spec, meta))
    model.save(out / f"{name}_ppo.zip")
    return SchedulerTrainResult(weights_path, log_path, np.array(returns), spec, meta)
