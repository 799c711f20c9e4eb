"""N benchmark environments stepped as one batch: ``gymnasium.make_vec("dacph/Arm2-v1", 64)``.

The control loop of envs/loop.py with N rows, behind Gymnasium's VectorEnv API. Row i's episodes
are the single env's (:class:`~envs.env.DACEnv`, the same loop with one row) step for step, under
every keyword; each row draws from its own generator, seeded with seed + i.

Autoreset is gymnasium's default (``AutoresetMode.NEXT_STEP``): the step after an episode
ends resets that row and returns its first observation, with reward 0, no termination, and the
action ignored. ``autoreset_mode=AutoresetMode.DISABLED`` leaves resets to the caller,
``reset(options={"reset_mask": mask})``: the mode TorchRL's ``GymWrapper`` wants. In it a row
whose episode ended stays as it ended until it is reset: later steps leave it unsimulated (its
action ignored) and give its last observation, reward 0, cost 0 and no termination or
truncation (its other info entries are not meaningful); batched evaluation
(experiments/evaluate.py) runs episodes that end at different steps this way.

``info`` is a dict of arrays with a leading num_envs axis (``reward_terms`` a dict of
(num_envs,) arrays that sum to the reward, with ``fall`` and ``diverged`` always present, zero
where they did not happen); every key is set for every row at every step, so there are no
``_key`` masks.
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .env import spaces
from .loop import ControlLoop


class DACVectorEnv(VectorEnv):
    """``num_envs`` rows of one configuration with one batched step (module docstring).

    num_envs: how many (>= 1); every other keyword is the single env's. ``reset(seed=s)`` seeds
    row i with s + i (a list gives one seed each)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED)

    def __init__(self, system: str = "pendulum", num_envs: int = 8, *,
                 autoreset_mode=AutoresetMode.NEXT_STEP, **kwargs):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        try:
            autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            autoreset_mode = None
        if autoreset_mode not in self.AUTORESET_MODES:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in self.AUTORESET_MODES]} "
                             "(DISABLED: reset(options={'reset_mask': mask}) resets the masked rows)")
        self.autoreset_mode = autoreset_mode
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self.num_envs = N = int(num_envs)
        self.loop = ControlLoop(system, N, **kwargs)
        self.single_observation_space, self.single_action_space = spaces(self.loop)
        self.observation_space = batch_space(self.single_observation_space, N)
        self.action_space = batch_space(self.single_action_space, N)
        cfg = self.loop.cfg
        self.ph, self.task, self.method, self.n = cfg.ph, cfg.task, cfg.method, cfg.n
        self.Ts, self.max_steps, self.plants = cfg.control_period, cfg.max_steps, self.loop.plants
        self._needs_reset = np.zeros(N, bool)
        self._ended = np.zeros(N, bool)  # DISABLED mode: ended, not reset yet (left unstepped)
        self._started = False

    steps = property(lambda self: self.loop.state.steps)  # each row's periods this episode

    def reset(self, *, seed=None, options: dict | None = None):
        """Reset every row, or only those in ``options["reset_mask"]`` (a bool array; the
        others keep their state and observation, and their info rows are zeros). Other options
        (``qpos``, ``qvel``) are per row when they have a leading num_envs axis."""
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        N, rngs = self.num_envs, self.loop.state.rngs
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(N, bool)), bool).reshape(-1)
        if mask.shape != (N,):
            raise ValueError(f"reset_mask must have {N} entries (one per sub-environment), got {mask.size}")
        unknown = set(options) - {"qpos", "qvel"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; accepted: ['qpos', 'qvel']")
        if seed is None:
            seeds = [None] * N
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(N)]
        else:
            seeds = list(seed)
            if len(seeds) != N:
                raise ValueError(f"reset needs {N} seeds (one per sub-environment), got {len(seeds)}")
        rows = np.flatnonzero(mask)
        for i in rows:
            if seeds[i] is not None or rngs[i] is None:
                rngs[i] = seeding.np_random(seeds[i])[0]
        obs, info = self.loop.reset_rows(rows, [self._row_options(options, i) for i in rows])
        del info["stale_state"]
        info["reward_terms"], info["reset_mask"] = {}, mask
        self._needs_reset[rows] = self._ended[rows] = False
        self._started = True
        return obs, info

    def _row_options(self, options, i):
        out = {}
        for key, value in options.items():
            arr = np.asarray(value, float)
            out[key] = arr[i] if arr.ndim == 2 and len(arr) == self.num_envs else arr
        return out

    def step(self, actions):
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step() on a DACVectorEnv")
        a = np.asarray(actions, dtype=float)
        if a.shape != self.action_space.shape:
            try:
                a = a.reshape(self.action_space.shape)
            except ValueError:
                raise ValueError(f"actions must have shape {self.action_space.shape}, got {a.shape}") from None
        if not math.isfinite(a.sum()) and not np.isfinite(a).all():  # the sum is the cheap test
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
            raise ValueError(f"actions must be finite; sub-environments {bad.tolist()} got "
                             f"{a[bad].tolist()}; accepted: floats in [{self.single_action_space.low}, "
                             f"{self.single_action_space.high}]")
        resetting = np.flatnonzero(self._needs_reset)
        reset_info = self.loop.reset_rows(resetting)[1] if len(resetting) else None
        skipped = self._needs_reset | self._ended
        rows = np.flatnonzero(~skipped) if skipped.any() else None
        obs, reward, terminated, truncated, info = self.loop.step(a, rows)
        terms = info["reward_terms"]
        if "fall" not in terms:  # a step where no row fell or diverged
            terms["fall"], terms["diverged"] = np.zeros(self.num_envs), np.zeros(self.num_envs)
        if reset_info is not None:  # rows reset at this step
            for key, value in info.items():
                if key == "reward_terms":
                    continue
                group = value if isinstance(value, dict) else {None: value}  # ``energy``
                for sub, v in group.items():
                    src = reset_info.get(key) if sub is None else reset_info.get(key, {}).get(sub)
                    v[resetting] = src[resetting] if src is not None else 0
        idle = np.flatnonzero(skipped)
        if len(idle):  # ended rows left as they ended (DISABLED mode), reset rows as reset
            reward[idle], terminated[idle], truncated[idle] = 0.0, False, False
            for term in info["reward_terms"].values():
                term[idle] = 0.0
            ended = np.flatnonzero(self._ended)
            info["cost"][ended] = 0.0
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._needs_reset = terminated | truncated
        else:
            self._ended |= terminated | truncated
        return obs, reward, terminated, truncated, info
