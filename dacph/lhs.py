"""LHS control laws: the port force Pi_c that drives the conservative dynamics to the target.

Every law returns the p-row Pi_c,p (length nv); the q-row of Pi_c is always zero (paper:
k1 = 0, k12 = 1/ml^2, the attainability condition). Laws (docs/design.md#lhs-laws):

- :class:`MomentumLHS`: the paper's law  Pi_c,p = dH/dq + pdot_d + K21 e_q + K22 e_p + K_I,p z,
  zdot = (e_q, e_p).  Pendulum: Pi_c,2 = -mgl sin(x1) + k21 x1 + k2 x2.
- :class:`ComputedTorqueLHS`: Pi_c,p = M(q)(qddot_d + Kp e_q + Kd e_qdot) + C qdot + g,
  globally exponentially stable on the nominal model.
- :class:`LQRLHS`: underactuated systems: Pi_c = B w, w from LQR on the Pinocchio-linearized
  conservative dynamics, so Pi_c lies in range(B) by construction.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .model import MechanicalPH

#: The paper's integrator gain (Sec. 4.3). Its q-row acts on no input; only the p-row is used.
PAPER_K_I = np.array([[-2.0, -1.5], [-1.5, -2.0]])
#: The paper's gains (k21, k2) = (-0.5, -1.5): eigenvalues -0.5 and -1 for m l^2 = 1.
PAPER_GAINS = (-0.5, -1.5)
#: The paper's second gain set (-2, -5): eigenvalues -0.4384 and -4.5616.
PAPER_GAINS_FAST = (-2.0, -5.0)


@dataclass(frozen=True)
class Reference:
    """Target trajectory sample: q_d (rad or m), qdot_d, qddot_d."""

    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    #: False for a set point (qdot_d = qddot_d = 0): the laws then skip the feed-forward terms
    moving: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "moving", bool(np.any(self.qdot) or np.any(self.qddot)))

    @classmethod
    def hold(cls, q_d) -> "Reference":
        q_d = np.asarray(q_d, float)
        return cls(q_d, np.zeros_like(q_d), np.zeros_like(q_d))


def _as_matrix(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return arr * np.eye(n)
    if arr.ndim == 1 and arr.size == n:
        return np.diag(arr)
    if arr.shape == (n, n):
        return arr
    raise ValueError(f"{name} must be a scalar, a length-{n} diagonal or an {n}x{n} matrix; got shape {arr.shape}")


def _require_hurwitz(A: np.ndarray, what: str, *, marginal: int = 0) -> np.ndarray:
    """Raise ValueError unless A is Hurwitz; ``marginal`` eigenvalues at exactly 0 are allowed."""
    eig = np.linalg.eigvals(A)
    order = np.argsort(-eig.real)
    eig = eig[order]
    allowed = np.abs(eig[:marginal]) < 1e-8
    bad = eig[marginal:].real >= 0 if allowed.all() else eig.real >= 0
    if bad.any() or not allowed.all():
        raise ValueError(
            f"unstable gains: the closed loop of {what} has eigenvalues "
            f"{np.array2string(eig, precision=4)}; every real part must be < 0 "
            "(use negative-definite gains)"
        )
    return eig


def lyapunov_matrix(K_s: np.ndarray) -> np.ndarray:
    """P > 0 with K_s^T P + P K_s = -I: V(x) = x^T P x decreases along xdot = K_s x (the
    design's closed loop, Hurwitz by construction)."""
    from scipy.linalg import solve_continuous_lyapunov

    P = solve_continuous_lyapunov(K_s.T, -np.eye(len(K_s)))
    return 0.5 * (P + P.T)


class MomentumLHS:
    """The paper's momentum-form LHS law for fully actuated systems.

    Parameters
    ----------
    model: the port-Hamiltonian model (Pinocchio).
    K21, K22: position and momentum gains (scalar, diagonal or matrix), negative definite.
    K_I: integrator gain, either the paper's full (2n, 2n) matrix (only its p-rows act, since
        no input can produce a q-row force) or just the (n, 2n) p-rows; None disables it.
    q_check: configuration at which the linearized closed loop must be Hurwitz (default 0).
    """

    def __init__(self, model: MechanicalPH, K21, K22, K_I=None, *, q_check=None):
        n = model.n
        self.model = model
        self.K21 = _as_matrix(K21, n, "K21")
        self.K22 = _as_matrix(K22, n, "K22")
        q_check = np.zeros(n) if q_check is None else np.asarray(q_check, float)
        Minv = np.linalg.inv(model.mass_matrix(q_check))
        self.K_s = np.block([[np.zeros((n, n)), Minv], [self.K21, self.K22]])
        self.eigenvalues = _require_hurwitz(self.K_s, f"K_s = [[0, M^-1], [K21, K22]] at q = {q_check}")
        self.K_Ip = None
        self._gains = None  # [K21 K22 (K_I,p)]^T, pi_c_batch's one product
        if K_I is not None:
            K_I = np.asarray(K_I, float)
            if K_I.shape == (2 * n, 2 * n):
                K_I = K_I[n:, :]
            if K_I.shape != (n, 2 * n):
                raise ValueError(f"K_I must be ({2*n}, {2*n}) or ({n}, {2*n}); got {K_I.shape}")
            self.K_Ip = K_I
            # Augmented loop in (e_q, e_p, z_q, z_p). z_p integrates p = M qdot, so z_p - M e_q is
            # conserved: n eigenvalues sit at exactly 0 whatever K_I is. They do not move e_q.
            Z = np.zeros((n, n))
            A = np.block([[self.K_s, np.zeros((2 * n, 2 * n))],
                          [np.hstack([np.eye(n), Z]), np.zeros((n, 2 * n))],
                          [np.hstack([Z, np.eye(n)]), np.zeros((n, 2 * n))]])
            A[n:2 * n, 2 * n:] = K_I
            self.eigenvalues_integrator = _require_hurwitz(A, "the integrator-augmented LHS", marginal=n)
        self.z = np.zeros(2 * n)

    def reset(self) -> None:
        """Zero the integrator state z."""
        self.z = np.zeros(2 * self.model.n)

    def errors(self, q, p, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        """e_q = q - q_d, e_p = p - p_d with p_d = M(q_d) qdot_d."""
        if not ref.moving:
            return np.asarray(q, float) - ref.q, np.asarray(p, float)
        p_d = self.model.mass_matrix(ref.q) @ ref.qdot
        return np.asarray(q, float) - ref.q, np.asarray(p, float) - p_d

    def pdot_d(self, ref: Reference) -> np.ndarray:
        """d/dt (M(q_d) qdot_d) = M qddot_d + (C + C^T) qdot_d at (q_d, qdot_d)."""
        if not ref.moving:
            return np.zeros_like(ref.q)
        C = self.model.coriolis(ref.q, ref.qdot)
        return self.model.mass_matrix(ref.q) @ ref.qddot + (C + C.T) @ ref.qdot

    def pi_c(self, q, p, ref: Reference, qdot=None) -> np.ndarray:
        """Pi_c,p (N.m or N) for state (q, p) and reference ``ref`` (qdot = M^-1 p if known)."""
        e_q, e_p = self.errors(q, p, ref)
        out = self.model.dH_dq(q, p, qdot) + self.K21 @ e_q + self.K22 @ e_p
        if ref.moving:
            out = out + self.pdot_d(ref)
        if self.K_Ip is not None:
            out = out + self.K_Ip @ self.z
        return out

    def pi_c_batch(self, Q, P, ref: Reference, QD, Z=None) -> np.ndarray:
        """:meth:`pi_c` of every row (N, n); ``ref`` holds (N, n) arrays, ``Z`` the (N, 2n)
        integrator states. Equal to the per-row law to rounding."""
        if ref.moving:
            E_p = P - self.model.momentum_batch(ref.q, ref.qdot)
        else:
            E_p = P
        # the gains as one product: (e_q, e_p[, z]) @ [K21 K22[ K_I,p]]^T
        if self.K_Ip is None:
            X, K = np.concatenate((Q - ref.q, E_p), axis=1), (self.K21, self.K22)
        else:
            X, K = np.concatenate((Q - ref.q, E_p, Z), axis=1), (self.K21, self.K22, self.K_Ip)
        if self._gains is None or len(self._gains) != X.shape[1]:  # made once (the gains are fixed)
            self._gains = np.hstack(K).T
        out = self.model.dH_dq_batch(Q, QD) + X.dot(self._gains)
        if ref.moving:
            out = out + np.array([self.pdot_d(Reference(*r)) for r in zip(ref.q, ref.qdot, ref.qddot)])
        return out

    def lyapunov_batch(self, Q, P, ref: Reference, QD) -> np.ndarray:
        """The design's Lyapunov function of every row (N,): V = x^T P x, x = (e_q, e_p), P
        from K_s^T P + P K_s = -I (the closed loop the law gives the conservative model about
        q_check; the integrator's state is left out)."""
        if not hasattr(self, "_P_lyap"):
            self._P_lyap = lyapunov_matrix(self.K_s)
        E_p = P - self.model.momentum_batch(ref.q, ref.qdot) if ref.moving else P
        X = np.concatenate([Q - ref.q, E_p], axis=1)
        return np.vecdot(X @ self._P_lyap, X)

    def advance(self, q, p, ref: Reference, dt: float) -> None:
        """Integrate zdot = (e_q, e_p) over dt seconds (forward Euler, zero-order hold)."""
        if self.K_Ip is not None:
            self.z = self.z + dt * np.concatenate(self.errors(q, p, ref))


class ComputedTorqueLHS:
    """Velocity-form law Pi_c,p = M(q)(qddot_d + Kp e_q + Kd e_qdot) + C(q, qdot) qdot + g(q)."""

    def __init__(self, model: MechanicalPH, Kp, Kd):
        n = model.n
        self.model = model
        self.Kp = _as_matrix(Kp, n, "Kp")
        self.Kd = _as_matrix(Kd, n, "Kd")
        self.K_s = np.block([[np.zeros((n, n)), np.eye(n)], [self.Kp, self.Kd]])
        self.eigenvalues = _require_hurwitz(self.K_s, "[[0, I], [Kp, Kd]]")
        self.z = np.zeros(0)

    def reset(self) -> None:
        pass

    def pi_c(self, q, p, ref: Reference, qdot=None) -> np.ndarray:
        qdot = self.model.velocity(q, p) if qdot is None else np.asarray(qdot, float)
        qddot = ref.qddot + self.Kp @ (np.asarray(q) - ref.q) + self.Kd @ (qdot - ref.qdot)
        # M qddot + C qdot + g in one RNEA pass (no mass matrix needed)
        return self.model.inverse_dynamics(q, qdot, qddot)

    def pi_c_batch(self, Q, P, ref: Reference, QD, Z=None) -> np.ndarray:
        """:meth:`pi_c` of every row (N, n), one batched RNEA; ``ref`` holds (N, n) arrays."""
        if ref.moving:
            qddot = ref.qddot + (Q - ref.q).dot(self.Kp.T) + (QD - ref.qdot).dot(self.Kd.T)
        else:  # set points: the same sum without the zero feed-forward terms
            qddot = (Q - ref.q).dot(self.Kp.T) + QD.dot(self.Kd.T)
        return self.model.rnea_batch(Q, QD, qddot)

    def lyapunov_batch(self, Q, P, ref: Reference, QD) -> np.ndarray:
        """The design's Lyapunov function of every row (N,): V = x^T P x, x = (e_q, e_qdot),
        K_s^T P + P K_s = -I (the closed loop is exactly K_s on the nominal model)."""
        if not hasattr(self, "_P_lyap"):
            self._P_lyap = lyapunov_matrix(self.K_s)
        X = np.concatenate([Q - ref.q, QD - ref.qdot], axis=1)
        return np.vecdot(X @ self._P_lyap, X)

    def advance(self, q, p, ref: Reference, dt: float) -> None:
        pass


class LQRLHS:
    """LQR on the conservative dynamics linearized by Pinocchio at the equilibrium q_eq.

    Pi_c = B w, w = w_eq - K (q - q_eq, qdot), so Pi_c is in range(B) (attainable) for any
    state; the port error on unactuated rows (e.g. the pole joint's friction) is unattainable.
    Q: weight on (q, qdot) errors (2n, 2n or diagonal); R: weight on w (nu, nu or diagonal).
    integral: None, or a weight per coordinate of q (n,) on the integral of its error z_q =
    int (q - q_d) dt in an augmented LQR (0: that coordinate is not integrated). The integral
    rejects a constant input error (an RHS the law does not know) that would otherwise leave
    a steady offset. Then ``K_Ip`` (n, 2n) maps z = int (e_q, e_p) dt to its part of Pi_c, as
    the momentum law's integrator does (its e_p columns are zero).
    """

    def __init__(self, model: MechanicalPH, Q, R, *, q_eq=None, integral=None):
        from scipy.linalg import solve_continuous_are

        n, B = model.n, model.B
        nu = B.shape[1]
        self.model = model
        self.q_eq = np.zeros(n) if q_eq is None else np.asarray(q_eq, float)
        g_eq = model.gravity(self.q_eq)
        self.w_eq = np.linalg.lstsq(B, g_eq, rcond=None)[0]
        if not np.allclose(B @ self.w_eq, g_eq, atol=1e-9):
            raise ValueError(f"q_eq = {self.q_eq} is not an equilibrium any input can hold (g = {g_eq})")
        tau_eq = B @ self.w_eq
        pin.computeABADerivatives(model.model, model.data, self.q_eq, np.zeros(n), tau_eq)
        ddq_dq = np.array(model.data.ddq_dq)
        ddq_dv = np.array(model.data.ddq_dv)
        Minv = np.linalg.inv(model.mass_matrix(self.q_eq))
        self.A = np.block([[np.zeros((n, n)), np.eye(n)], [ddq_dq, ddq_dv]])
        self.B_lin = np.vstack([np.zeros((n, nu)), Minv @ B])
        Q = _as_matrix(Q, 2 * n, "Q")
        R = _as_matrix(R, nu, "R")
        self.K_Ip = None
        if integral is None:
            P = solve_continuous_are(self.A, self.B_lin, Q, R)
            self.K = np.linalg.solve(R, self.B_lin.T @ P)
            self._P_lyap = P  # the LQR's value function: its Lyapunov function
        else:
            w_i = np.broadcast_to(np.asarray(integral, float), (n,))
            if not (np.isfinite(w_i).all() and (w_i >= 0).all() and (w_i > 0).any()):
                raise ValueError(f"integral must hold {n} non-negative weights, at least one "
                                 f"positive, got {integral!r}")
            S = np.eye(n)[w_i > 0]  # the integrated coordinates
            m = S.shape[0]
            A = np.block([[self.A, np.zeros((2 * n, m))],
                          [np.hstack([S, np.zeros((m, n))]), np.zeros((m, m))]])
            Bl = np.vstack([self.B_lin, np.zeros((m, nu))])
            Qa = np.block([[Q, np.zeros((2 * n, m))], [np.zeros((m, 2 * n)), np.diag(w_i[w_i > 0])]])
            P = solve_continuous_are(A, Bl, Qa, R)
            K = np.linalg.solve(R, Bl.T @ P)
            self.K, K_z = K[:, :2 * n], K[:, 2 * n:]
            self.eigenvalues_integrator = _require_hurwitz(A - Bl @ K, "the integral-augmented LQR loop")
            self._K_zS = K_z @ S  # (nu, n): w's integral part is -K_zS z_q
            self.K_Ip = np.hstack([-B @ self._K_zS, np.zeros((n, n))])
        self.K_s = self.A - self.B_lin @ self.K
        self.eigenvalues = _require_hurwitz(self.K_s, "the LQR loop A - B K")
        self.z = np.zeros(2 * n)

    def reset(self) -> None:
        """Zero the integral state z."""
        self.z = np.zeros(2 * self.model.n)

    def input(self, q, p, ref: Reference, qdot=None) -> np.ndarray:
        """w (nu,): the actuator command that realizes Pi_c = B w."""
        qdot = self.model.velocity(q, p) if qdot is None else np.asarray(qdot, float)
        e = np.concatenate([np.asarray(q, float) - ref.q, qdot - ref.qdot])
        w = self.w_eq - self.K @ e
        return w if self.K_Ip is None else w - self._K_zS @ self.z[:self.model.n]

    def pi_c(self, q, p, ref: Reference, qdot=None) -> np.ndarray:
        return self.model.B @ self.input(q, p, ref, qdot)

    def pi_c_batch(self, Q, P, ref: Reference, QD, Z=None) -> np.ndarray:
        """:meth:`pi_c` of every row (N, n); ``ref`` holds (N, n) arrays, ``Z`` the (N, 2n)
        integral states."""
        E = np.concatenate([Q - ref.q, QD - ref.qdot], axis=1)
        out = (self.w_eq - E @ self.K.T) @ self.model.B.T
        return out if self.K_Ip is None else out + Z @ self.K_Ip.T

    def lyapunov_batch(self, Q, P, ref: Reference, QD) -> np.ndarray:
        """The design's Lyapunov function of every row (N,): V = e^T P e, e = (q - q_d,
        qdot - qdot_d), P the Riccati solution (the LQR's cost to go on the linearized loop;
        with the integral, the solution of K_s^T P + P K_s = -I of its (q, qdot) loop)."""
        if not hasattr(self, "_P_lyap"):
            self._P_lyap = lyapunov_matrix(self.K_s)
        X = np.concatenate([Q - ref.q, QD - ref.qdot], axis=1)
        return np.vecdot(X @ self._P_lyap, X)

    def advance(self, q, p, ref: Reference, dt: float) -> None:
        """Integrate zdot = (e_q, e_p) over dt seconds (forward Euler; only e_q's integrated
        coordinates act)."""
        if self.K_Ip is not None:
            p_d = self.model.mass_matrix(ref.q) @ ref.qdot if ref.moving else 0.0
            self.z = self.z + dt * np.concatenate([np.asarray(q, float) - ref.q,
                                                   np.asarray(p, float) - p_d])


def momentum_lqr_gains(model: MechanicalPH, *, control_period: float, q_weight: float,
                       p_weight: float, u_weight: float, z_weight: float | None = 1.0,
                       q_eq=None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Gains (K21, K22, K_I) of the momentum law from a discrete-time LQR.

    The momentum law cancels dH/dq, so about q_eq its closed loop is the double integrator
    e_q' = M^-1 e_p, e_p' = Pi (M = M(q_eq)); with the integrator state z_q = int e_q it is
    augmented by z_q' = e_q. The LQR of that loop sampled at ``control_period`` (zero-order
    hold) under the cost q_weight |e_q|^2 + p_weight |e_p|^2 + u_weight |u|^2
    (+ z_weight |z_q|^2) gives Pi = F_e e_q + F_v qdot + F_z z_q, i.e. K21 = F_e,
    K22 = F_v M^-1 and the p-rows of K_I = [F_z, 0] (no integral of e_p: the paper's K_I
    acts on it too, which pulls a chain back toward its initial pose). ``z_weight=None``: no
    integrator (K_I None). The input cost is on u = B^+ Pi.

    Full matrices, so each joint's gains account for the links it carries: scalar gains that
    suit a 2-link arm make a 5-link chain's oracle fall.
    """
    from scipy.linalg import expm, solve_discrete_are

    n = model.n
    q_eq = np.zeros(n) if q_eq is None else np.asarray(q_eq, float)
    M = model.mass_matrix(q_eq)
    Minv = np.linalg.inv(M)
    Z, I = np.zeros((n, n)), np.eye(n)
    A = np.block([[Z, I], [Z, Z]])  # state (e_q, qdot), input Pi: qddot = M^-1 Pi
    Bc = np.vstack([Z, Minv])
    E = expm(np.block([[A, Bc], [np.zeros((n, 3 * n))]]) * control_period)
    Ad, Bd = E[:2 * n, :2 * n], E[:2 * n, 2 * n:]
    Qx = np.block([[q_weight * I, Z], [Z, p_weight * M @ M]])  # |e_p|^2 = |M qdot|^2
    Binv = np.linalg.pinv(model.B)
    R = u_weight * Binv.T @ Binv
    if z_weight is not None:
        Ad = np.block([[Ad, np.zeros((2 * n, n))], [control_period * I, Z, I]])
        Bd = np.vstack([Bd, Z])
        Qx = np.block([[Qx, np.zeros((2 * n, n))], [np.zeros((n, 2 * n)), z_weight * I]])
    P = solve_discrete_are(Ad, Bd, Qx * control_period, R * control_period)
    F = -np.linalg.solve(R * control_period + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    K21, K22 = F[:, :n], F[:, n:2 * n] @ Minv
    K_I = None if z_weight is None else np.hstack([F[:, 2 * n:], Z])
    return K21, K22, K_I
