"""Adapters: the same environments in TorchRL and as dm_env environments."""
from __future__ import annotations

import dm_env
import gymnasium as gym
import numpy as np
from dm_env import specs


def to_torchrl(env: gym.Env, **kwargs):
    """Wrap a Gymnasium env for TorchRL (``GymWrapper``); kwargs go to the wrapper."""
    from torchrl.envs import GymWrapper

    return GymWrapper(env, **kwargs)


class DmEnvAdapter(dm_env.Environment):
    """dm_env view of a Gymnasium env: TimeStep with discount 0 on termination, 1 on truncation.

    The last step's ``info`` is kept in ``self.info`` (dm_env has no place for it).
    """

    def __init__(self, env: gym.Env, *, seed: int | None = None):
        self.env, self._seed, self.info = env, seed, {}
        self._done = True

    def reset(self) -> dm_env.TimeStep:
        obs, self.info = self.env.reset(seed=self._seed)
        self._seed, self._done = None, False
        return dm_env.restart(obs)

    def step(self, action) -> dm_env.TimeStep:
        if self._done:
            return self.reset()
        obs, reward, terminated, truncated, self.info = self.env.step(action)
        self._done = terminated or truncated
        if terminated:
            return dm_env.termination(np.float32(reward), obs)
        if truncated:
            return dm_env.truncation(np.float32(reward), obs)
        return dm_env.transition(np.float32(reward), obs)

    def observation_spec(self):
        space = self.env.observation_space
        return specs.Array(space.shape, space.dtype, name="observation")

    def action_spec(self):
        space = self.env.action_space
        return specs.BoundedArray(space.shape, space.dtype, space.low, space.high, name="action")

    def reward_spec(self):
        return specs.Array((), np.float32, name="reward")
