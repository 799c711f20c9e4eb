"""A control-barrier-function safety filter (the paper's H3): hard joint limits |q_i| <= q_max.

The barrier h = q_max - q_i (and q_max + q_i) has relative degree two, so the filter uses the
high-order CBF of Xiao and Belta (2019): with psi_1 = dh/dt + a1 h, it requires
dpsi_1/dt + a2 psi_1 >= 0, i.e. for the upper barrier

    qddot_i <= a1 a2 (q_max - q_i) - (a1 + a2) qdot_i - margin,

with qddot = M(q)^-1 (B u - C(q, qdot) qdot - g(q)) from the *nominal* model (Pinocchio, no
friction: the filter does not know the RHS either; ``margin`` in rad/s^2 absorbs what it
misses and the zero-order hold between control steps). The input is the closest one to the
policy's that satisfies every barrier and the input box:

    min_u |u - u_pol|^2 + rho s^2   s.t.   A u - s <= b,  s >= 0,  u_low <= u <= u_high,

solved by proxsuite's dense ProxQP. The slack s (weight ``rho``) keeps the QP feasible when the
input box cannot satisfy a barrier (the state is then past the point where braking suffices);
that case is counted as infeasible.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import proxsuite

from .model import MechanicalPH


@dataclass(frozen=True)
class ShieldResult:
    u: np.ndarray          # the filtered input
    intervened: bool       # |u - u_pol| > 1e-6
    slack: float           # > 0: the barriers could not all be met inside the input box
    solve_time_s: float    # the QP's wall time


class CBFShield:
    """HOCBF-QP filter on the inputs of ``model`` keeping |q_i| <= limit_i on ``dofs``.

    limit: rad, a scalar or one per limited dof; a1, a2: class-K gains (1/s); margin:
    rad/s^2 subtracted from every barrier's allowed acceleration; rho: slack weight.
    """

    def __init__(self, model: MechanicalPH, limit, *, dofs=None, a1: float = 2.0,
                 a2: float = 2.0, margin: float = 0.5, rho: float = 1e6,
                 u_low=None, u_high=None):
        self.model = model
        act = model.actuation
        self.dofs = np.arange(model.n) if dofs is None else np.asarray(dofs)
        self.limit = np.broadcast_to(np.asarray(limit, float), self.dofs.shape).copy()
        for name, v in (("a1", a1), ("a2", a2), ("rho", rho)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"shield {name} must be a finite number > 0, got {v!r}")
        if not (np.isfinite(margin) and margin >= 0):
            raise ValueError(f"shield margin must be a finite number >= 0, got {margin!r}")
        if not (np.isfinite(self.limit).all() and (self.limit > 0).all()):
            raise ValueError(f"shield_limit must be finite and > 0 (rad), got {limit!r}")
        self.a1, self.a2, self.margin, self.rho = float(a1), float(a2), float(margin), float(rho)
        self.u_low = np.asarray(act.u_low if u_low is None else u_low, float)
        self.u_high = np.asarray(act.u_high if u_high is None else u_high, float)
        self.m = act.B.shape[1]
        # variables x = (u, s): the Hessian of |u - u_pol|^2 + rho s^2
        self._H = np.diag(np.r_[np.full(self.m, 2.0), 2.0 * self.rho])
        self._qp = None  # built at the first call that needs it, then updated in place

    def constraints(self, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) of the barriers on u: A u <= b, two rows per limited dof (upper, lower)."""
        Minv = np.linalg.inv(self.model.mass_matrix(q))
        G = Minv @ self.model.actuation.B                    # qddot = G u - d
        d = Minv @ self.model.bias(q, qdot)
        qi, vi = q[self.dofs], qdot[self.dofs]
        k1, k0 = self.a1 + self.a2, self.a1 * self.a2
        upper = k0 * (self.limit - qi) - k1 * vi - self.margin   # qddot_i <= upper
        lower = -k0 * (self.limit + qi) - k1 * vi + self.margin  # qddot_i >= lower
        Gi, di = G[self.dofs], d[self.dofs]
        A = np.vstack([Gi, -Gi])
        b = np.r_[upper + di, -(lower + di)]
        return A, b

    def filter(self, q: np.ndarray, qdot: np.ndarray, u_pol: np.ndarray) -> ShieldResult:
        """The input closest to ``u_pol`` that keeps every barrier (see the module docstring)."""
        t0 = time.perf_counter()
        u_pol = np.clip(np.asarray(u_pol, float), self.u_low, self.u_high)
        A, b = self.constraints(np.asarray(q, float), np.asarray(qdot, float))
        if np.all(A @ u_pol <= b):  # already safe: no QP needed
            return ShieldResult(u_pol, False, 0.0, time.perf_counter() - t0)
        k, m = A.shape[0], self.m
        # rows: the barriers A u - s <= b, then the box u_low <= u <= u_high and s >= 0
        C = np.zeros((k + m + 1, m + 1))
        C[:k, :m], C[:k, m] = A, -1.0
        C[k:, :] = np.eye(m + 1)
        lower = np.r_[np.full(k, -1e20), self.u_low, 0.0]
        upper = np.r_[b, self.u_high, 1e20]
        g = np.r_[-2.0 * u_pol, 0.0]
        if self._qp is None:
            self._qp = proxsuite.proxqp.dense.QP(m + 1, 0, k + m + 1)
            self._qp.settings.eps_abs = 1e-9
            self._qp.init(self._H, g, None, None, C, lower, upper)
        else:
            self._qp.update(g=g, C=C, l=lower, u=upper)
        self._qp.solve()
        x = np.asarray(self._qp.results.x)
        u = np.clip(x[:self.m], self.u_low, self.u_high)
        slack = max(float(x[self.m]), 0.0)
        return ShieldResult(u, bool(np.abs(u - u_pol).max() > 1e-6), slack,
                            time.perf_counter() - t0)
