"""Reinforcement learning of the tail-based policy (Algorithm 1, step 1) and of the uplink
scheduler (issue 20): gymnasium envs, stable-baselines3 training, export to the Rust core. Needs
the ``rl`` extra for training.

Registered with gymnasium: ``gym.make("tailwncs/TailControl-v0")`` (:class:`TailControlEnv`,
one plant, the policy's training env) and ``gym.make("tailwncs/Scheduling-v0")``
(:class:`SchedulingEnv`, one WNCS whose scheduler is the agent); keyword arguments of ``gym.make``
go to their constructors. The vector environments :class:`TailControlVecEnv` and
:class:`SchedulingVecEnv` are stable-baselines3 ``VecEnv``s (``reset`` returns the observations
alone, ``step`` four values), not gymnasium ``VectorEnv``s, so they are built by their
constructors (or :func:`make_vec_env`), not through ``gym.make_vec``; ``gym.make_vec`` on either
id gives gymnasium's own ``SyncVectorEnv`` of the single envs, one core call per env and step.
"""

from __future__ import annotations

import gymnasium as gym

from .env import OBJECTIVES, TailControlEnv, TailControlVecEnv, make_vec_env
from .scheduling import SchedulingEnv, SchedulingVecEnv

ENV_ID = "tailwncs/TailControl-v0"
SCHEDULING_ENV_ID = "tailwncs/Scheduling-v0"
for _id, _entry in (
    (ENV_ID, "tailwncs.rl.env:TailControlEnv"),
    (SCHEDULING_ENV_ID, "tailwncs.rl.scheduling:SchedulingEnv"),
):
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry)

__all__ = [
    "ENV_ID",
    "OBJECTIVES",
    "SCHEDULING_ENV_ID",
    "SchedulingEnv",
    "SchedulingVecEnv",
    "TailControlEnv",
    "TailControlVecEnv",
    "make_vec_env",
]
