"""Soft Actor-Critic on TorchRL parts: the RHS learner of DAC and the agent of the E2E and
residual baselines (DESIGN 3.4, 3.5)."""
from agents.sac.agent import CheckpointMismatch, SACAgent
from agents.sac.config import SACConfig

__all__ = ["CheckpointMismatch", "SACAgent", "SACConfig"]
