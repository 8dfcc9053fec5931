"""Reinforcement learning of the tail-based policy (Algorithm 1, step 1): gymnasium envs,
stable-baselines3 training, export to the Rust core. Needs the ``rl`` extra for training."""

from __future__ import annotations

import gymnasium as gym

from .env import OBJECTIVES, TailControlEnv, TailControlVecEnv, make_vec_env

ENV_ID = "tailwncs/TailControl-v0"
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="tailwncs.rl.env:TailControlEnv")

__all__ = ["ENV_ID", "OBJECTIVES", "TailControlEnv", "TailControlVecEnv", "make_vec_env"]
