"""The one policy interface every method is evaluated through.

A policy maps what the environment returned last (observation and info) to the next action, in
the action semantics of the environment it is given (dac/e2e: u in N.m; residual: du in N.m).
Learned agents ignore ``info``; the model-based baselines read their action from it.

Batches: a policy whose ``act`` also takes a batch, obs [N, obs_dim] with an info whose arrays
have a leading N axis (a vector env's), and returns [N, act_dim], says so with a true ``batched``
attribute (``SACAgent`` and the baselines have one).
:func:`act_batch` calls such a policy once per batch and any other policy once per row.
"""
from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """``act(obs, info) -> action``: deterministic, numpy in, numpy out."""

    name: str

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """Action for the state just returned by ``reset`` or ``step`` (physical units)."""
        ...


def takes_batch(policy: Any) -> bool:
    """Whether ``policy.act`` takes a batch (module docstring): its ``batched`` attribute."""
    return bool(getattr(policy, "batched", False))


def row_info(info: dict[str, Any], i: int) -> dict[str, Any]:
    """Row ``i`` of a batched info: every array's (or nested dict's) entry ``i``."""
    return {k: row_info(v, i) if isinstance(v, dict) else v[i] for k, v in info.items()}


def act_batch(policy: Any, obs: np.ndarray, info: dict[str, Any], *,
              rows: np.ndarray | None = None, fill: np.ndarray | float = 0.0) -> np.ndarray:
    """Actions [N, act_dim] of ``policy`` for the batch ``obs`` [N, obs_dim] and its ``info``.

    A batched policy (:func:`takes_batch`) is called once on the whole batch. Any other is
    called row by row, only on ``rows`` (indices; None: all), the other rows get ``fill``.
    """
    obs = np.asarray(obs)
    if takes_batch(policy):
        a = np.asarray(policy.act(obs, info), np.float32)
        return a.reshape(len(obs), -1)
    rows = range(len(obs)) if rows is None else rows
    out = None
    for i in rows:
        a = np.asarray(policy.act(obs[i], row_info(info, i)), np.float32).reshape(-1)
        if out is None:
            out = np.empty((len(obs), a.size), np.float32)
            out[:] = fill
        out[i] = a
    if out is None:
        raise ValueError("act_batch needs at least one row to call a per-row policy on")
    return out
