"""The interface every environment feature implements, for N rows at once.

A component owns some keywords (``KEYWORDS``). :meth:`Component.build` validates them against
the core configuration (envs/config.py) and returns the component, or None when the feature is
off. The control loop (envs/loop.py) calls each hook a component defines at its named stage,
in the order of ``envs.components.COMPONENTS``; a hook left undefined costs nothing.

Stages of one control period, in order (``rows``: the rows being stepped, an int array):
  action(L, a) -> a                 strip the feature's own action columns
  command(L, u, rows) -> u          input shaping on the policy's command
  filter(L, u, rows) -> u           a safety filter
  disturb(L, u, rows) -> u          input disturbances, after what the controller knows it sent
  after_plant(L, qacc, rows)        MuJoCo's qacc of the period is known (adaptation, R^PE)
  after_period(L, rows)             the period is integrated
  measure(L, m, fresh)              what the controller measures; ``m`` is the loop's Measured
  design(L, ok)                     the LHS design of the next period, rows that stepped ok
  reward(L, terms)                  reward terms of every row, added to ``terms``
  info(L, info)                     info entries of every row
and at an episode's start: plant(plant) once per new plant, episode(L, i, rng, friction) ->
friction before the task's draws, reset(L, i, rng) after the plant's reset. ``obs(L)`` gives
extra observation columns (``obs_dims`` of them); ``action_dims`` extra action columns with
``action_low``/``action_high``. ``STEP_INFO`` are the info keys that a step has and a reset
(or a diverged step) has not; ``wants_u_known``: the loop keeps ``L.u_known``, the command
clipped to the input range after the filter and before the disturbances.
Per-row state lives in the component, in arrays or lists with one entry per row (``bind``).
"""
from __future__ import annotations

from abc import ABC, abstractmethod

#: every hook a component may define (the loop collects those it does)
HOOKS = ("plant", "episode", "reset", "action", "command", "filter", "disturb", "after_plant",
         "after_period", "measure", "design", "reward", "info", "obs")


class Component(ABC):
    """Base of the environment's features (module docstring)."""

    KEYWORDS: tuple[str, ...] = ()
    STEP_INFO: tuple[str, ...] = ()
    obs_dims = 0
    action_dims = 0
    wants_u_known = False

    @classmethod
    @abstractmethod
    def build(cls, cfg, **kw) -> "Component | None":
        """The component for keywords ``kw`` (each of ``KEYWORDS``, None when not given), or
        None when the feature is off; a ValueError naming the keyword for bad values."""

    def bind(self, loop) -> None:
        """Allocate the per-row state for ``loop.N`` rows (called once by the loop)."""

    @classmethod
    def hooks(cls) -> tuple[str, ...]:
        return tuple(h for h in HOOKS if getattr(cls, h, None) is not getattr(Component, h, None))
