"""The Gymnasium environment: plant + task + the dacph LHS law, for DAC, E2E and residual RL.

:class:`DACEnv` is the control loop of envs/loop.py with one row behind Gymnasium's single-env
API (the vector env, envs/vector.py, is the same loop with N rows). Keywords (all typed, all
validated; ``envs.KEYWORDS`` describes each): the core ones of envs/config.py (system, method,
gains, lhs, integrator, reward, timing, falls, friction, the arms' task) and those of the
features in envs/components (disturbances, randomization, the observer, excitation and R^PE,
the shield, mass error and adaptation, the gain schedule).

info["cost"] is the step's evaluation cost (the task's own, whatever the reward; a fall adds the
boundary cost of every remaining step). The LHS never reads the plant's friction; only the
oracle u* (``info["u_oracle"]``, ``info["next_u_oracle"]``) does.
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from .config import LHS_LAWS, METHODS, SYSTEMS  # noqa: F401  (re-exported)
from .loop import ControlLoop, row_info


def spaces(loop: ControlLoop) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """(observation, action) spaces of one row: the input's range (the residual's du range),
    then any component's own action columns."""
    low = np.concatenate([loop.cfg.a_low] + [c.action_low for c in loop.components if c.action_dims])
    high = np.concatenate([loop.cfg.a_high] + [c.action_high for c in loop.components if c.action_dims])
    return (gym.spaces.Box(-np.inf, np.inf, shape=(loop.obs_dim,), dtype=np.float32),
            gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32))


class DACEnv(gym.Env):
    """DAC-pH benchmark environment (module docstring). Attributes of the configuration
    (``ph``, ``task``, ``gains``, ``control_period``, ``max_steps``, ``base_friction``, ...)
    read through; ``plant`` is the row's MuJoCo plant and ``lhs`` the law in use."""

    metadata = {"render_modes": []}

    def __init__(self, system: str = "pendulum", **kwargs):
        self.loop = ControlLoop(system, 1, **kwargs)
        self.observation_space, self.action_space = spaces(self.loop)
        self._n_a = self.action_space.shape[0]

    def __getattr__(self, name):
        if name.startswith("_") or name == "loop":
            raise AttributeError(name)
        return getattr(self.loop.cfg, name)

    plant = property(lambda self: self.loop.plants.plants[0])
    mj_model = property(lambda self: self.loop.plants.plants[0].model)
    lhs = property(lambda self: self.loop.state.laws[0])
    friction = property(lambda self: self.loop.state.frictions[0])
    steps = property(lambda self: int(self.loop.state.steps[0]))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"qpos", "qvel"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; accepted: ['qpos', 'qvel']")
        self.loop.state.rngs[0] = self.np_random
        obs, info = self.loop.reset_rows([0], [options])
        return obs[0], row_info(info, 0, kind="reset", step_info=self.loop.step_info)

    def step(self, action):
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"action must be an array of numbers, got {action!r}") from None
        space = self.action_space
        if a.size != self._n_a:
            parts = "".join(f", {c.action_doc}" for c in self.loop.components if c.action_dims)
            raise ValueError(f"action must hold {self._n_a} number(s) (the input{parts}), got "
                             f"shape {a.shape}; accepted: a float array in [{space.low}, "
                             f"{space.high}]")
        if not math.isfinite(a.dot(a) if a.ndim == 1 else a.sum()) and not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a}; accepted: a float array in "
                             f"[{space.low}, {space.high}]")
        obs, reward, term, trunc, info = self.loop.step(a.reshape(1, self._n_a))
        diverged, term = info["diverged"].item(0), term.item(0)
        return (obs[0], reward.item(0), term, trunc.item(0),
                row_info(info, 0, kind="diverged" if diverged else "step",
                         fell=term and not diverged, step_info=self.loop.step_info))
