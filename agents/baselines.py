"""Non-learning baselines behind the same policy interface as the learned agents.

Both read the action the environment computed for them at the state it just returned
(``info["next_u_lhs"]``, ``info["next_u_oracle"]``), so the model-based laws stay in envs/dacph and
the agent layer needs no model. They are meant for the ``method="dac"`` environment, whose action
is the physical input u.

- ``lhs``:    u = B^+ Pi_c, the model-based law with friction ignored (docs/design.md#methods).
- ``oracle``: u = u* = B^+ (Pi_c - tau_f), the law with the plant's true friction
  (docs/design.md#rhs-oracle).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from agents.policy import Policy

__all__ = ["BASELINES", "InfoKeyPolicy", "make_baseline"]


class InfoKeyPolicy:
    """A policy that returns ``info[key]``: the action a model-based law would take now.

    Takes batches (``batched``): from a vector env's info, ``info[key]`` is [N, act_dim]."""

    batched = True

    def __init__(self, name: str, key: str) -> None:
        self.name = name
        self.key = key

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        if self.key not in info:
            raise KeyError(f"baseline {self.name!r} needs info[{self.key!r}] from the environment; "
                           f"info has {sorted(info)}")
        a = np.asarray(info[self.key], dtype=np.float32)
        return a if a.ndim == 2 else a.reshape(-1)

    def __repr__(self) -> str:
        return f"InfoKeyPolicy(name={self.name!r}, key={self.key!r})"


#: baseline name -> the info key holding its next action
BASELINES: dict[str, str] = {"lhs": "next_u_lhs", "oracle": "next_u_oracle"}


def make_baseline(name: str) -> Policy:
    """The baseline policy called ``name`` (one of ``BASELINES``)."""
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; known baselines: {sorted(BASELINES)}")
    return InfoKeyPolicy(name, BASELINES[name])
