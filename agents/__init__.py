"""TorchRL agents (SAC) and the non-learning baselines, behind one policy interface.

Nothing here builds an environment: agents receive specs (or an env) from experiments/. The
SAC agent (torch) is imported on first use (``agents.sac``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from agents.baselines import BASELINES, make_baseline
from agents.policy import Policy
from agents.sac.config import SACConfig

if TYPE_CHECKING:
    from agents.sac import CheckpointMismatch, SACAgent

__all__ = ["BASELINES", "CheckpointMismatch", "Policy", "SACAgent", "SACConfig", "make_baseline"]


def __getattr__(name: str) -> Any:
    if name in ("CheckpointMismatch", "SACAgent"):
        import agents.sac  # noqa: PLC0415

        return getattr(agents.sac, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
