"""Parameter adaptation for the LHS (the paper's H2 Case II): the inertial-parameter regressor
and a Lyapunov gradient estimator on it (numpy + Pinocchio only).

The rigid-body dynamics are linear in the inertial parameters: M(q) qddot + C(q, qdot) qdot +
g(q) = Y(q, qdot, qddot) pi, with pi the 10 dynamic parameters of every body (m, m c, the
rotational inertia at the joint frame; ``pinocchio.Inertia.toDynamicParameters``) and Y
Pinocchio's ``computeJointTorqueRegressor``. :class:`InertialRegressor` gives Y and the model's
own pi.

Not every entry of pi is identifiable from joint torques (a single pendulum sees only its
inertia about the axis and its first moment along gravity). :class:`ScaleEstimator` therefore
estimates a per-body **scale** theta_b of the nominal parameters (a body whose mass and inertia
are off by a common factor: the pendulum's mass +50 % is theta = 1.5) and the viscous friction
c_i of every joint, from the actuation's balance

    B u = Y(q, qdot, qddot) pi(theta) + c qdot  =  Phi(q, qdot, qddot) [theta; c],

Phi = [Y blockdiag(pi_nominal_b) | diag(qdot)]. Its law is the gradient of the squared
prediction error, theta_hat' = -Gamma Phi^T (Phi theta_hat - B u): with V = 1/2 theta~^T
Gamma^-1 theta~ and a noise-free balance, V' = -|Phi theta~|^2 <= 0, and theta_hat converges to
theta when Phi is persistently exciting. Coulomb friction, armature and gear errors are not in
the model: they bias the estimate.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .model import MechanicalPH


class InertialRegressor:
    """Y(q, qdot, qddot) of a :class:`MechanicalPH` (n x 10 bodies) and its parameters pi."""

    def __init__(self, ph: MechanicalPH) -> None:
        self.ph = ph
        self.model = ph.model
        self.data = ph.model.createData()
        #: the model's dynamic parameters, 10 per body (universe excluded)
        self.pi = np.concatenate([self.model.inertias[j].toDynamicParameters()
                                  for j in range(1, self.model.njoints)])

    def __call__(self, q, qdot, qddot) -> np.ndarray:
        Y = pin.computeJointTorqueRegressor(self.model, self.data, np.asarray(q, float),
                                            np.asarray(qdot, float), np.asarray(qddot, float))
        return np.array(Y, float).reshape(self.model.nv, -1)  # one joint: a row, not a vector


class ScaleEstimator:
    """Per-body inertial scales and per-joint viscous friction by the gradient law (module
    docstring). ``gain``: Gamma (a scalar: Gamma = gain I, 1/s; the normalized explicit step
    is stable for gain x dt < 2); ``theta0``: the initial estimate (default: the nominal model,
    every scale 1 and no friction).

    Measured (tests/dacph/test_adaptive.py): with the plant's bodies 1.5x the model's, viscous
    0.1 and a three-tone input at 80 % of the input range, the scales are within 0.1 % after
    10 s on the pendulum (20 Hz updates) and on arm2 (100 Hz)."""

    def __init__(self, ph: MechanicalPH, *, gain: float = 20.0, theta0=None) -> None:
        if not (np.isfinite(gain) and gain > 0):
            raise ValueError(f"gain must be a finite number > 0, got {gain!r}")
        self.reg = InertialRegressor(ph)
        self.B = ph.actuation.B
        self.n, self.bodies = ph.n, ph.model.njoints - 1
        # blockdiag of the nominal parameters: Y @ P is the regressor of the body scales
        self.P = np.zeros((10 * self.bodies, self.bodies))
        for b in range(self.bodies):
            self.P[10 * b:10 * b + 10, b] = self.reg.pi[10 * b:10 * b + 10]
        self.gain = float(gain)
        k = self.bodies + self.n
        self.theta = (np.concatenate([np.ones(self.bodies), np.zeros(self.n)]) if theta0 is None
                      else np.asarray(theta0, float).reshape(k).copy())

    @property
    def scales(self) -> np.ndarray:
        return self.theta[:self.bodies]

    @property
    def viscous(self) -> np.ndarray:
        return self.theta[self.bodies:]

    def regressor(self, q, qdot, qddot) -> np.ndarray:
        """Phi(q, qdot, qddot), n x (bodies + n)."""
        return np.hstack([self.reg(q, qdot, qddot) @ self.P, np.diag(np.asarray(qdot, float))])

    def update(self, q, qdot, qddot, u, dt: float) -> np.ndarray:
        """One explicit step of theta_hat' = -Gamma Phi^T (Phi theta_hat - B u) over ``dt``
        (normalized by 1 + |Phi|^2, so the step stays stable at any excitation); returns the
        prediction error Phi theta_hat - B u before the step."""
        Phi = self.regressor(q, qdot, qddot)
        err = Phi @ self.theta - self.B @ np.asarray(u, float)
        norm = 1.0 + float(np.sum(Phi * Phi))
        self.theta -= (self.gain * dt / norm) * (Phi.T @ err)
        return err
