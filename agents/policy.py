"""The one policy interface every method is evaluated through.

A policy maps what the environment returned last (observation and info) to the next action, in
the action semantics of the environment it is given (dac/e2e: u in N.m; residual: du in N.m).
Learned agents ignore ``info``; the model-based baselines read their action from it.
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
