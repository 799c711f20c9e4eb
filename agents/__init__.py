"""TorchRL agents (SAC) and the non-learning baselines, behind one policy interface.

Nothing here builds an environment: agents receive specs (or an env) from experiments/.
"""
from agents.baselines import BASELINES, make_baseline
from agents.policy import Policy
from agents.sac import CheckpointMismatch, SACAgent, SACConfig

__all__ = ["BASELINES", "CheckpointMismatch", "Policy", "SACAgent", "SACConfig", "make_baseline"]
