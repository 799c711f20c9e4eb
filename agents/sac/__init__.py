"""Soft Actor-Critic on TorchRL parts: the RHS learner of DAC and the agent of the E2E and
residual baselines (docs/design.md#rhs-oracle, docs/design.md#methods).

``SACConfig`` is plain Python; the agent (torch, TorchRL) is imported on first use, so that
reading a configuration (the CLI's parsing, ``dacph list``) does not load torch.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from agents.sac.config import SACConfig

if TYPE_CHECKING:
    from agents.sac.agent import CheckpointMismatch, SACAgent

__all__ = ["CheckpointMismatch", "SACAgent", "SACConfig"]
_LAZY = {"CheckpointMismatch": "agents.sac.agent", "SACAgent": "agents.sac.agent"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
