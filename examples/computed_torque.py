"""A model-based controller written against the public contract alone (docs/your-method.md):
the LHS law plus a friction and gear estimate it fits itself, online, from what it measures.

Score it on every task (from the repository's root):

    dacph score --method examples/computed_torque.py:make --tasks all --out runs/score-ct

At each step the controller knows the joint velocities before and after the last period
(``info["qvel"]``), the input the actuators applied (``info["u"]``) and the nominal rigid-body
model (``task.model_path``, read with Pinocchio). The generalized force the actuated joints
actually delivered over the period is the model's inverse dynamics at the measured mean
acceleration, ``tau = RNEA(q, qdot, dqdot / Ts)``; on each actuated joint it fits, by
recursive least squares,

    tau = k u - b qdot - c tanh(qdot / 0.05)

(k: the actuator's true gain, 1 + the gear error; b: viscous; c: Coulomb friction), and then
commands what makes the delivered force the LHS design's: ``u = (u_lhs + b qdot + c tanh(qdot /
0.05)) / k``. Each evaluation episode starts from the nominal guess (k = 1, b = c = 0): the
controller learns nothing between episodes, and it is deterministic. It never reads the
oracle's input or the plant's friction (the public contract withholds them).
"""
from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

#: the velocity scale of the smooth Coulomb term (rad/s; m/s on the cart)
V_COULOMB = 0.05
#: the RLS forgetting factor per step, and the steps before the estimate is used
FORGET = 0.995
WARMUP = 10


class FrictionCompensation:
    """u = (u_lhs + b qdot + c tanh(qdot / V)) / k, with (k, b, c) per actuated joint fitted
    online by recursive least squares; one estimate per row of a batch."""

    batched = True

    def __init__(self, task) -> None:
        self.name = "computed_torque"
        self.Ts = float(task.control_period)
        self.model = pin.buildModelFromMJCF(task.model_path)
        self.data = self.model.createData()
        mj = mujoco.MjModel.from_xml_path(task.model_path)
        # the dof each input drives (the cart-pole's one motor drives the cart)
        self.act_dofs = np.array([mj.jnt_dofadr[j] for j in mj.actuator_trnid[:, 0]])
        self.low, self.high = task.action_space.low, task.action_space.high
        self.rows = 0

    def _reset_rows(self, idx: np.ndarray, n_in: int) -> None:
        self.theta[idx] = np.array([1.0, 0.0, 0.0])
        self.P[idx] = np.eye(3) * 100.0
        self.seen[idx] = 0
        self.prev_qvel[idx] = np.nan

    def act(self, obs, info):
        single = np.ndim(obs) == 1
        q = np.atleast_2d(np.asarray(info["qpos"], float))
        qdot = np.atleast_2d(np.asarray(info["qvel"], float))
        u_lhs = np.atleast_2d(np.asarray(info["next_u_lhs"], float))
        t = np.atleast_1d(np.asarray(info["time"], float))
        N, m = u_lhs.shape
        if N != self.rows:  # a new batch: one estimate per row
            self.rows = N
            self.theta = np.zeros((N, m, 3))
            self.P = np.zeros((N, m, 3, 3))
            self.seen = np.zeros(N, int)
            self.prev_qvel = np.full(qdot.shape, np.nan)
            self.prev_q = np.zeros(q.shape)
            self._reset_rows(np.arange(N), m)
        self._reset_rows(np.flatnonzero(t == 0.0), m)  # an episode starts
        fitted = np.isfinite(self.prev_qvel).all(axis=1)
        if "u" in info and fitted.any():
            u = np.atleast_2d(np.asarray(info["u"], float))
            self._update(np.flatnonzero(fitted), q, qdot, u)
        # the command for the next period from the estimate at the current velocity
        v = qdot[:, self.act_dofs]
        k, b, c = (self.theta[..., j] for j in range(3))
        use = (self.seen >= WARMUP)[:, None]
        k = np.where(use, np.clip(k, 0.3, 3.0), 1.0)
        comp = np.where(use, b * v + c * np.tanh(v / V_COULOMB), 0.0)
        a = np.clip((u_lhs + comp) / k, self.low, self.high)
        self.prev_q, self.prev_qvel = q.copy(), qdot.copy()
        return a[0].astype(np.float32) if single else a.astype(np.float32)

    def _update(self, rows: np.ndarray, q1, v1, u) -> None:
        """One RLS step of each of ``rows`` from the period that took (prev_q, prev_qvel) to
        (q1, v1) under u: the inverse dynamics row by row (Pinocchio), the RLS update of every
        row and actuated joint at once."""
        q0, v0 = self.prev_q[rows], self.prev_qvel[rows]
        qm, vm = (q0 + q1[rows]) / 2, (v0 + v1[rows]) / 2
        acc = (v1[rows] - v0) / self.Ts
        tau = np.array([pin.rnea(self.model, self.data, qm[k], vm[k], acc[k])[self.act_dofs]
                        for k in range(len(rows))])
        va = vm[:, self.act_dofs]
        x = np.stack([u[rows], -va, -np.tanh(va / V_COULOMB)], axis=-1)  # [rows, m, 3]
        P, th = self.P[rows], self.theta[rows]
        Px = np.einsum("rmij,rmj->rmi", P, x)
        g = Px / (FORGET + np.einsum("rmi,rmi->rm", x, Px))[..., None]
        th = th + g * (tau - np.einsum("rmi,rmi->rm", x, th))[..., None]
        xP = np.einsum("rmi,rmij->rmj", x, P)
        self.P[rows] = (P - g[..., :, None] * xP[..., None, :]) / FORGET
        self.theta[rows] = th
        self.seen[rows] += 1


def make(task) -> FrictionCompensation:
    """The factory ``dacph score`` calls once per task."""
    return FrictionCompensation(task)
