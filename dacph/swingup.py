"""Energy-shaping LHS for swing-up: pump the energy to the upright's, then balance.

:class:`EnergyShapingLHS` holds two laws and the rule that switches between them:

- the **pump** (:class:`EnergyPump`), Astrom-Furuta energy pumping toward the energy E* of the
  upright at rest. Fully actuated (the pendulum): Pi_c = -sat(k_E (H - E*) qdot, pi_max), so
  that dH/dt = qdot . Pi_c = -k_E (H - E*) |qdot|^2 on the conservative model: the energy error
  times the collocated velocity, saturated. Cart-pole (one actuated slide, one passive hinge):
  the pole's energy in the cart's frame E_p = 1/2 M_22 thetadot^2 + V(q) obeys
  dE_p/dt = -M_21 thetadot xddot, so a cart acceleration
  xddot_d = sat(k_E (E_p - E*) M_21 thetadot, a_max) - k_x x - k_v xdot
  pumps it (the last two terms keep the cart near x = 0), and Pi_c = B F is the cart force that
  gives xddot_d on the conservative model (collocated partial feedback linearization by
  Pinocchio's M and nonlinear effects). Pi_c is in range(B) by construction.
- the **balance**: the task's balancing law (the momentum law or the LQR), which regulates to
  the upright.

The switch (:meth:`EnergyShapingLHS.next_mode`) has hysteresis: a row enters the balance when
its wrapped pole angle is within ``enter_angle`` of upright and its energy error within
``enter_energy`` x (E* - E_hanging); it goes back to pumping only when the angle leaves
``exit_angle``. The mode is per row and lives in the control loop's state (the env's swing-up
component, envs/components/swingup.py), not in the law.

Angles are the hinges' q, upright at 0 (V = m g l cos q), wrapped to (-pi, pi].
"""
from __future__ import annotations

import numpy as np

from .lhs import LQRLHS, ComputedTorqueLHS, MomentumLHS, Reference
from .model import MechanicalPH

PUMP, BALANCE = 0, 1


def wrap_angle(q: np.ndarray) -> np.ndarray:
    """Angles in rad wrapped to [-pi, pi)."""
    return np.mod(np.asarray(q, float) + np.pi, 2.0 * np.pi) - np.pi


class EnergyPump:
    """Energy pumping toward E* = V(upright) with the system at rest (module docstring).

    model: the Pinocchio model; pole: the index of the hinge whose energy is pumped; k_E: the
    pumping gain (1/(J.rad/s) x N.m per J for the pendulum; m/s^2 per J.kg.m for the cart);
    limit: the saturation (pi_max in N.m, or a_max in m/s^2 on the cart); cart_gains: (k_x, k_v)
    in 1/s^2 and 1/s (underactuated systems only).
    """

    def __init__(self, model: MechanicalPH, *, pole: int, k_E: float, limit: float,
                 cart_gains=(0.0, 0.0)):
        if not (np.isfinite(k_E) and k_E > 0 and np.isfinite(limit) and limit > 0):
            raise ValueError(f"energy pumping needs a gain k_E > 0 and a limit > 0, got "
                             f"k_E={k_E!r}, limit={limit!r}")
        self.model, self.pole, self.k_E, self.limit = model, pole, float(k_E), float(limit)
        self.n = model.n
        self.actuated = model.actuation.actuated_dofs
        self.fully_actuated = len(self.actuated) == self.n
        if not self.fully_actuated and (self.n != 2 or len(self.actuated) != 1):
            raise ValueError("energy pumping supports fully actuated systems and the cart-pole "
                             f"(one actuated dof of two), got {self.n} dofs, actuated "
                             f"{self.actuated.tolist()}")
        self.cart = None if self.fully_actuated else int(self.actuated[0])
        self.k_x, self.k_v = (float(g) for g in cart_gains)
        self.E_star = model.potential(np.zeros(self.n))
        hanging = np.zeros(self.n)
        hanging[pole] = np.pi
        #: E* - E(hanging at rest): the energy a swing-up must supply (J)
        self.E_span = self.E_star - model.potential(hanging)
        self.z = np.zeros(0)
        self.K_Ip = None

    def energy_error(self, Q, QD) -> np.ndarray:
        """E - E* of every row (N,): the whole H (pendulum) or the pole's energy in the cart's
        frame (cart-pole), J."""
        Q, QD = np.atleast_2d(Q), np.atleast_2d(QD)
        V = self.model.potential_batch(Q)
        if self.fully_actuated:
            kinetic = 0.5 * np.vecdot(QD, self.model.momentum_batch(Q, QD))
        else:
            M22 = np.array([self.model.mass_matrix(q)[self.pole, self.pole] for q in Q])
            kinetic = 0.5 * M22 * QD[:, self.pole] ** 2
        return kinetic + V - self.E_star

    def pi_c_batch(self, Q, P, ref: Reference, QD, Z=None) -> np.ndarray:
        """Pi_c of every row (N, n), N.m or N; ``P``, ``ref`` and ``Z`` are not used (the
        target is the upright's energy)."""
        Q, QD = np.asarray(Q, float), np.asarray(QD, float)
        E = self.energy_error(Q, QD)
        if self.fully_actuated:
            return -np.clip(self.k_E * E[:, None] * QD, -self.limit, self.limit)
        c, p = self.cart, self.pole
        out = np.zeros_like(Q)
        for i, (q, qd, e) in enumerate(zip(Q, QD, E)):
            M = self.model.mass_matrix(q)
            h = self.model.bias(q, qd)  # C qdot + g
            a = (np.clip(self.k_E * e * M[p, c] * qd[p], -self.limit, self.limit)
                 - self.k_x * q[c] - self.k_v * qd[c])
            out[i, c] = ((M[c, c] - M[c, p] * M[p, c] / M[p, p]) * a + h[c]
                         - M[c, p] * h[p] / M[p, p])
        return out

    def lyapunov_batch(self, Q, P, ref: Reference, QD) -> np.ndarray:
        """The pump's Lyapunov function of every row (N,): V = (E - E*)^2 / 2 (J^2), which
        the conservative closed loop does not increase."""
        return 0.5 * self.energy_error(Q, QD) ** 2

    def pi_c(self, q, p, ref: Reference, qdot=None) -> np.ndarray:
        qdot = self.model.velocity(q, p) if qdot is None else qdot
        return self.pi_c_batch(np.asarray(q, float)[None], None, ref, np.asarray(qdot, float)[None])[0]

    def reset(self) -> None:
        pass

    def advance(self, q, p, ref: Reference, dt: float) -> None:
        pass


class EnergyShapingLHS:
    """Swing-up: :class:`EnergyPump` far from the upright, ``balance`` near it (module
    docstring). ``pump`` and ``balance`` are the two laws; a row's mode (PUMP or BALANCE) is
    kept by the caller and advanced with :meth:`next_mode`.

    enter_angle, exit_angle: rad, 0 < enter < exit; enter_energy: the share of E_span within
    which the energy must be to enter the balance.
    """

    def __init__(self, pump: EnergyPump, balance, *, enter_angle: float, exit_angle: float,
                 enter_energy: float):
        if not isinstance(balance, (MomentumLHS, ComputedTorqueLHS, LQRLHS)):
            raise ValueError(f"the balancing law must be a momentum, computed-torque or LQR "
                             f"law, got {type(balance).__name__}")
        if not 0 < enter_angle < exit_angle <= np.pi:
            raise ValueError(f"the switch needs 0 < enter_angle < exit_angle <= pi (hysteresis), "
                             f"got {enter_angle!r}, {exit_angle!r}")
        if not enter_energy > 0:
            raise ValueError(f"enter_energy must be > 0, got {enter_energy!r}")
        self.pump, self.balance = pump, balance
        self.model = pump.model
        self.enter_angle, self.exit_angle = float(enter_angle), float(exit_angle)
        self.enter_energy = float(enter_energy)
        self.K_Ip = None  # the balance runs without an integrator (it would wind up in the pump)
        self.z = np.zeros(0)

    def laws(self) -> tuple:
        """(pump, balance): the law of each mode."""
        return self.pump, self.balance

    def next_mode(self, mode: np.ndarray, Q, QD) -> np.ndarray:
        """Every row's mode after measuring (Q, QD) (N, n), with hysteresis (PUMP = 0,
        BALANCE = 1)."""
        angle = np.abs(wrap_angle(np.asarray(Q, float)[:, self.pump.pole]))
        near = (angle < self.enter_angle) & (
            np.abs(self.pump.energy_error(Q, QD)) < self.enter_energy * self.pump.E_span)
        away = angle > self.exit_angle
        return np.where(mode == BALANCE, np.where(away, PUMP, BALANCE),
                        np.where(near, BALANCE, PUMP)).astype(np.int64)

    def pi_c_batch(self, Q, P, ref: Reference, QD, Z=None, mode=None) -> np.ndarray:
        """Pi_c of every row in its mode (``mode``: (N,) PUMP or BALANCE; None: the mode that
        :meth:`next_mode` gives from pumping)."""
        if mode is None:
            mode = self.next_mode(np.zeros(len(Q), np.int64), Q, QD)
        out = self.pump.pi_c_batch(Q, P, ref, QD)
        bal = mode == BALANCE
        if bal.any():
            r = np.flatnonzero(bal)
            sub = Reference(ref.q[r], ref.qdot[r], ref.qddot[r]) if np.ndim(ref.q) == 2 else ref
            out[r] = self.balance.pi_c_batch(Q[r], P[r], sub, QD[r])
        return out

    def pi_c(self, q, p, ref: Reference, qdot=None, mode=None) -> np.ndarray:
        qdot = self.model.velocity(q, p) if qdot is None else np.asarray(qdot, float)
        P = np.asarray(p, float)[None]
        ref1 = Reference(np.atleast_2d(ref.q), np.atleast_2d(ref.qdot), np.atleast_2d(ref.qddot))
        m = None if mode is None else np.array([mode])
        return self.pi_c_batch(np.asarray(q, float)[None], P, ref1, qdot[None], mode=m)[0]

    def reset(self) -> None:
        pass

    def advance(self, q, p, ref: Reference, dt: float) -> None:
        pass
