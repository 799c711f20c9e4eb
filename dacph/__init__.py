"""dacph: the DAC-pH controller library (numpy + Pinocchio only; never MuJoCo or torch).

Port-Hamiltonian model of a mechanical system, the measured port, LHS control laws and the
oracle RHS map. It takes q, qdot, qddot from anywhere, so it runs on a real robot as well.
"""
from .lhs import (PAPER_GAINS, PAPER_GAINS_FAST, PAPER_K_I, ComputedTorqueLHS, LQRLHS, MomentumLHS,
                  Reference)
from .model import Actuation, MechanicalPH
from .rhs import Friction, OracleBatch, OracleMap, lhs_input, oracle_input

__all__ = [
    "Actuation", "ComputedTorqueLHS", "Friction", "LQRLHS", "MechanicalPH", "MomentumLHS", "OracleBatch", "OracleMap",
    "PAPER_GAINS", "PAPER_GAINS_FAST", "PAPER_K_I", "Reference", "lhs_input", "oracle_input",
]
