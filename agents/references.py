"""Classical references: a PD with gravity compensation and an LQR, tuned per task.

They are non-learning controllers on the ``method="dac"`` environment (the action is the
physical input u) and, like the oracle, **privileged**: they are built from the environment's
own model (``env.unwrapped.loop``: the Pinocchio model, the plant's true friction, the control
period, the task's cost weights) and read the true state from ``info`` (``x`` = (q, p),
``x_d`` = (q_d, p_d)). Both take batches (a vector env's info, arrays with a leading N axis).

- ``pd``: on a fully actuated system u = B^+ (g(q) - kp e_q - kd e_p), gravity compensated by
  the Pinocchio model, scalar gains kp (per rad or m) and kd (per second, on the momentum
  error e_p = p - p_d). On an underactuated one (the cart-pole, no gravity to compensate on
  the pole with the cart's force) u = -(kp K_q e_q + kd K_v e_qdot): the position and velocity
  columns of the LQR gain below (its sign pattern and proportions) scaled by kp and kd.
- ``lqr``: the discrete-time LQR (zero-order hold at the control period) of the dynamics
  linearized at the target with the plant's true viscous friction and gear error (Coulomb
  friction is not differentiable at rest and is left out), under the cost
  q_scale W_q |e_q|^2 + p_scale W_p |e_p|^2 + W_u |u|^2 (the task's evaluation weights W with
  two tuned scales); u = u_eq(q_d) - K (e_q, e_qdot), with u_eq the input that holds q_d
  against gravity through the true gear. A moving reference is followed with its gravity
  feed-forward, the gain linearized at each episode's first reference and again whenever the
  reference has moved more than ``RELINEARIZE`` from the point of the last linearization.

The gains (``kp``, ``kd`` or ``q_scale``, ``p_scale``) are tuned per task
(``experiments.references``) and committed as data.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin
from scipy.linalg import expm, solve_discrete_are

__all__ = ["REFERENCES", "LQRPolicy", "PDPolicy", "RELINEARIZE", "lqr_gain", "make_reference"]

#: a moving reference's LQR is relinearized once the reference is this far (rad or m, max
#: over coordinates) from the point of the last linearization
RELINEARIZE = 0.05

#: reference name -> its gain names
REFERENCES: dict[str, tuple[str, str]] = {"pd": ("kp", "kd"), "lqr": ("q_scale", "p_scale")}


def _loop(env: Any):
    loop = getattr(getattr(env, "unwrapped", env), "loop", None)
    if loop is None:
        raise ValueError(f"a reference controller needs a dacph environment (DACEnv or "
                         f"DACVectorEnv), got {type(env).__name__}")
    if loop.cfg.method != "dac":
        raise ValueError(f"a reference controller drives the method='dac' environment (action "
                         f"u), got method={loop.cfg.method!r}")
    return loop


class _Plant:
    """What the references know of the true plant: model, friction, limits, cost weights."""

    def __init__(self, env: Any):
        loop = _loop(env)
        cfg = loop.cfg
        self.ph = cfg.ph
        self.n = cfg.n
        self.B = self.ph.B
        friction = cfg.base_friction
        self.gain = 1.0 + friction.gear_error
        self.viscous = np.asarray(friction.per_dof("viscous", self.n), float)
        self.Ts = float(cfg.control_period)
        self.W = loop.task.W
        self.low = np.asarray(cfg.a_low, float)
        self.high = np.asarray(cfg.a_high, float)
        self.fully_actuated = self.B.shape[1] == self.n and np.linalg.matrix_rank(self.B) == self.n
        self.B_true_pinv = np.linalg.pinv(self.gain * self.B)

    def hold_input(self, q: np.ndarray) -> np.ndarray:
        """The input that holds q against gravity through the true gear ((nu,), least squares)."""
        return self.B_true_pinv @ self.ph.gravity(q)

    def linearization(self, q_eq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of x = (q - q_eq, qdot) under u - u_eq, continuous time, at rest at q_eq."""
        n, ph = self.n, self.ph
        M = ph.mass_matrix(q_eq)
        Minv = np.linalg.inv(M)
        dg = pin.computeGeneralizedGravityDerivatives(ph.model, ph.data, np.asarray(q_eq, float))
        Z, I = np.zeros((n, n)), np.eye(n)
        A = np.block([[Z, I], [-Minv @ np.asarray(dg), -Minv @ np.diag(self.viscous)]])
        Bc = np.vstack([np.zeros((n, self.B.shape[1])), Minv @ (self.gain * self.B)])
        return A, Bc


def lqr_gain(plant: _Plant, q_eq: np.ndarray, q_scale: float, p_scale: float) -> np.ndarray:
    """K (nu, 2n) of the zero-order-hold discrete LQR at q_eq (module docstring)."""
    n = plant.n
    A, Bc = plant.linearization(q_eq)
    nu = Bc.shape[1]
    E = expm(np.block([[A, Bc], [np.zeros((nu, 2 * n + nu))]]) * plant.Ts)
    Ad, Bd = E[:2 * n, :2 * n], E[:2 * n, 2 * n:]
    M = plant.ph.mass_matrix(q_eq)
    Qx = np.block([[q_scale * plant.W.q * np.eye(n), np.zeros((n, n))],
                   [np.zeros((n, n)), p_scale * plant.W.p * M @ M]])
    R = plant.W.u * np.eye(nu)
    P = solve_discrete_are(Ad, Bd, Qx, R)
    return np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)


def _rows(info: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, bool]:
    x, x_d = np.asarray(info["x"], float), np.asarray(info["x_d"], float)
    single = x.ndim == 1
    return np.atleast_2d(x), np.atleast_2d(x_d), single


class _Reference:
    batched = True
    kind = ""

    def __init__(self, env: Any, gains: dict[str, float]):
        names = REFERENCES[self.kind]
        unknown = sorted(set(gains) - set(names))
        missing = [k for k in names if k not in gains]
        if unknown or missing:
            raise ValueError(f"{self.kind} takes the gains {names}, got {sorted(gains)}")
        for k in names:
            v = gains[k]
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{self.kind} gain {k} must be a finite number > 0, got {v!r}")
        self.name = self.kind
        self.gains = {k: float(gains[k]) for k in names}
        self.plant = _Plant(env)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        x, x_d, single = _rows(info)
        u = np.clip(self._input(x, x_d, info["time"]), self.plant.low, self.plant.high).astype(np.float32)
        return u[0] if single else u

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.gains})"


class PDPolicy(_Reference):
    """``pd`` (module docstring)."""

    kind = "pd"

    def __init__(self, env: Any, gains: dict[str, float]):
        super().__init__(env, gains)
        pl = self.plant
        if not pl.fully_actuated:
            K = lqr_gain(pl, np.zeros(pl.n), 1.0, 1.0)
            self._K = np.hstack([self.gains["kp"] * K[:, :pl.n], self.gains["kd"] * K[:, pl.n:]])

    def _input(self, x: np.ndarray, x_d: np.ndarray, t) -> np.ndarray:
        pl, n = self.plant, self.plant.n
        q, p, q_d, p_d = x[:, :n], x[:, n:], x_d[:, :n], x_d[:, n:]
        if pl.fully_actuated:
            force = (pl.ph.gravity_batch(q) - self.gains["kp"] * (q - q_d)
                     - self.gains["kd"] * (p - p_d))
            return force @ pl.ph.actuation.B_pinv.T
        qdot = np.array([pl.ph.velocity(qi, pi) for qi, pi in zip(q, p)])
        qdot_d = np.array([pl.ph.velocity(qi, pi) for qi, pi in zip(q_d, p_d)])
        return -np.hstack([q - q_d, qdot - qdot_d]) @ self._K.T


class LQRPolicy(_Reference):
    """``lqr`` (module docstring)."""

    kind = "lqr"

    def __init__(self, env: Any, gains: dict[str, float]):
        super().__init__(env, gains)
        self._points: list[np.ndarray | None] = []
        self._K: list[np.ndarray | None] = []
        self._u_eq: list[np.ndarray | None] = []

    def _gain(self, i: int, q_d: np.ndarray, start: bool) -> tuple[np.ndarray, np.ndarray]:
        while len(self._points) <= i:
            self._points.append(None)
            self._K.append(None)
            self._u_eq.append(None)
        point = self._points[i]
        if start or point is None or np.max(np.abs(q_d - point)) > RELINEARIZE:
            pl = self.plant
            self._points[i] = q_d.copy()
            self._K[i] = lqr_gain(pl, q_d, self.gains["q_scale"], self.gains["p_scale"])
            self._u_eq[i] = pl.hold_input(q_d)
        return self._K[i], self._u_eq[i]

    def _input(self, x: np.ndarray, x_d: np.ndarray, t) -> np.ndarray:
        pl, n = self.plant, self.plant.n
        out = np.empty((len(x), pl.B.shape[1]))
        start = np.atleast_1d(np.asarray(t, float)) == 0.0
        for i in range(len(x)):
            q, p, q_d, p_d = x[i, :n], x[i, n:], x_d[i, :n], x_d[i, n:]
            K, u_eq = self._gain(i, q_d, bool(start[i]))
            u_ff = pl.hold_input(q_d) if pl.fully_actuated else u_eq
            e = np.concatenate([q - q_d, pl.ph.velocity(q, p) - pl.ph.velocity(q_d, p_d)])
            out[i] = u_ff - K @ e
        return out


def make_reference(name: str, env: Any, gains: dict[str, float]):
    """The reference controller ``name`` (``pd`` or ``lqr``) for ``env`` with ``gains``."""
    if name not in REFERENCES:
        raise ValueError(f"unknown reference controller {name!r}; known: {sorted(REFERENCES)}")
    return (PDPolicy if name == "pd" else LQRPolicy)(env, gains)
