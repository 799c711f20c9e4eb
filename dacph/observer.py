"""A momentum observer for the LHS when only q is measured (the paper's H2 Case III).

The controller samples q every control period Ts and holds its input u over the period. The
observer is a continuous-discrete predictor-corrector on the port-Hamiltonian model the LHS
already has (numpy + Pinocchio only):

* **predict** over one period with the conservative dynamics, the held input and the
  estimated unknown force d, q' = dH/dp = M(q)^-1 p and p' = -dH/dq + B u + d, by RK4 substeps;
* **correct** with the innovation e = q_measured - q_predicted:
  q_hat = q_pred + k_q e, p_hat = p_pred + M(q_measured) k_v e and d_hat += M(q_measured) k_a e.

d stands for everything the LHS model leaves out (the RHS: friction, gear error, actuator lag,
torque noise), estimated as a force that is constant over a period: without it
(``disturbance=False``) an unknown force biases the momentum estimate (measured at the default pole: 72 %
of the momentum's range on pendulum-hard, Coulomb 0.5 N.m and gear -20 %, against 0.5 % with
it).
Once the model's own forces are predicted, what is left per joint is the sampled chain of
integrators (q, qdot[, d as an acceleration]); the gains put every pole of its error map at
``pole`` (:func:`observer_gains`). At the default 0.2 an initial error decays by about 0.2^k
after k samples (times a polynomial in k). Measured after 1 s under each task's own friction,
with the oracle input (max |p_hat - p| over the momentum's range): pendulum 0.008 %, arm2-reach
0.1 %, pendulum-hard 0.5 %, arm2-hard 2.7 %, cartpole 0.004 %. A faster pole amplifies
measurement noise more: set a slower one (``observer_pole``) with ``obs_noise``.
"""
from __future__ import annotations

import numpy as np

from .model import MechanicalPH

#: default pole of the observer's error map (per sample)
DEFAULT_POLE = 0.2


def observer_gains(Ts: float, pole: float, order: int) -> np.ndarray:
    """Gains (k_q, k_v[, k_a]) that put every pole of the sampled chain of ``order`` integrators
    (position, velocity[, the unknown force as an acceleration]) at ``pole``, for the
    predictor-corrector x+ = x- + K (y - C x-), x- = A x+_previous: Ackermann's formula on
    (A, C A), since the error map is (I - K C) A (its eigenvalues are those of A - K C A)."""
    A = np.eye(order)
    for i in range(order):
        for j in range(i + 1, order):
            A[i, j] = Ts ** (j - i) / np.prod(np.arange(1, j - i + 1))
    H = A[:1]  # C A, with C = [1, 0, ...]
    O = np.vstack([H @ np.linalg.matrix_power(A, i) for i in range(order)])
    phi = np.linalg.matrix_power(A - pole * np.eye(order), order)
    return phi @ np.linalg.solve(O, np.eye(order)[:, -1])


class MomentumObserver:
    """Estimates (q, p) from sampled q and the held input u of each period.

    ``reset(q0)`` starts at q_hat = q0 and p_hat = 0 (the momentum is not measured);
    ``update(q_measured, u_held)`` advances one period and returns (q_hat, p_hat).
    """

    def __init__(self, ph: MechanicalPH, control_period: float, *, pole: float = DEFAULT_POLE,
                 disturbance: bool = True, substeps: int = 4):
        if not (isinstance(pole, (int, float)) and not isinstance(pole, bool)
                and 0.0 <= pole < 1.0):
            raise ValueError(f"observer_pole must be a number in [0, 1) (the per-sample pole "
                             f"of the estimation error), got {pole!r}")
        if not (control_period > 0 and np.isfinite(control_period)):
            raise ValueError(f"control_period must be a finite number > 0, got {control_period!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"substeps must be a whole number >= 1, got {substeps!r}")
        self.ph, self.Ts, self.pole, self.substeps = ph, float(control_period), float(pole), substeps
        self.disturbance = bool(disturbance)
        self.gains = observer_gains(self.Ts, pole, 3 if self.disturbance else 2)
        self.q_hat = np.zeros(ph.n)
        self.p_hat = np.zeros(ph.n)
        self.d_hat = np.zeros(ph.n)

    def reset(self, q0: np.ndarray, p0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        self.q_hat = np.array(q0, float)
        self.p_hat = np.zeros(self.ph.n) if p0 is None else np.array(p0, float)
        self.d_hat = np.zeros(self.ph.n)
        return self.q_hat.copy(), self.p_hat.copy()

    def _f(self, q: np.ndarray, p: np.ndarray, Bu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ph = self.ph
        return ph.velocity(q, p), Bu - ph.dH_dq(q, p)

    def predict(self, u_held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, p) one period ahead of the estimate under the conservative model and u."""
        Bu = self.ph.B @ np.asarray(u_held, float) + self.d_hat
        q, p, h = self.q_hat, self.p_hat, self.Ts / self.substeps
        for _ in range(self.substeps):
            k1q, k1p = self._f(q, p, Bu)
            k2q, k2p = self._f(q + 0.5 * h * k1q, p + 0.5 * h * k1p, Bu)
            k3q, k3p = self._f(q + 0.5 * h * k2q, p + 0.5 * h * k2p, Bu)
            k4q, k4p = self._f(q + h * k3q, p + h * k3p, Bu)
            q = q + h / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
            p = p + h / 6.0 * (k1p + 2 * k2p + 2 * k3p + k4p)
        return q, p

    def update(self, q_measured: np.ndarray, u_held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One period: predict under ``u_held`` (the input held since the last sample), then
        correct with the new sample ``q_measured``. Returns copies of (q_hat, p_hat)."""
        q_meas = np.asarray(q_measured, float)
        q_pred, p_pred = self.predict(u_held)
        e = q_meas - q_pred
        k = self.gains
        M = self.ph.mass_matrix(q_meas)
        self.q_hat = q_pred + k[0] * e
        self.p_hat = p_pred + M @ (k[1] * e)
        if self.disturbance:
            self.d_hat = self.d_hat + M @ (k[2] * e)
        if not (np.isfinite(self.q_hat).all() and np.isfinite(self.p_hat).all()):
            raise FloatingPointError("the momentum observer diverged (non-finite estimate)")
        return self.q_hat.copy(), self.p_hat.copy()
