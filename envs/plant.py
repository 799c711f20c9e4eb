"""MuJoCo plant: model loading, the plant's (unknown-to-the-controller) friction, substeps.

The plant is the only place that touches MuJoCo's model and data. It knows nothing of tasks,
rewards or controllers (dm_control's Physics layer).
"""
from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from dacph import Friction

#: |qvel| above this (rad/s or m/s) counts as a diverged simulation.
MAX_SPEED = 1e3
#: |qpos| above this counts as diverged too (MuJoCo's own bad-value bound, mjMAXVAL)
MAX_QPOS = 1e10

#: the integrator step that mj_step runs after its forward pass, per mjtIntegrator; any other
#: integrator falls back to a full mj_step (one forward pass more per control period)
_INTEGRATORS = {
    int(mujoco.mjtIntegrator.mjINT_EULER): mujoco.mj_Euler,
    int(mujoco.mjtIntegrator.mjINT_RK4): lambda m, d: mujoco.mj_RungeKutta(m, d, 4),
    int(mujoco.mjtIntegrator.mjINT_IMPLICIT): mujoco.mj_implicit,
    int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST): mujoco.mj_implicit,
}


class EnergyLedger:
    """The energy a plant exchanges, accumulated over MuJoCo's substeps since :meth:`reset`.

    Per substep of length h, from the forces of the forward pass at its start and the motion
    it integrates (dq = q(t + h) - q(t); only hinge and slide joints, nq == nv):
    supplied += qfrc_actuator . dq (the actuator forces the plant really applies, after the
    gear error, the lag and the saturation: exact while they are constant over the substep, as
    under the zero-order hold), external += qfrc_applied . dq (the friction's bias, the impulse
    pushes), dissipated += h/2 (b v(t)^2 + b v(t + h)^2) (viscous, b = dof_damping, the
    trapezoid rule) - qfrc_constraint . dq (frictionloss, MuJoCo's soft Coulomb friction, and
    any other constraint). J.
    """

    def __init__(self):
        self.reset()
        self._buffers: tuple[np.ndarray, ...] | None = None

    def reset(self) -> None:
        self.supplied = self.external = self.dissipated = 0.0
        #: the episode has just started (its first info sets H(0))
        self.fresh = True

    def substeps(self, m, d, n: int, integrate, forwarded: bool) -> None:
        """Run ``n`` substeps of mj_step (bitwise its trajectory), accumulating the ledger;
        ``forwarded``: the first substep's forward pass has run (MujocoPlant.apply). Each
        substep's state and forces go into buffers of n rows, the sums are taken once."""
        nv = m.nv
        if self._buffers is None or self._buffers[0].shape != (n, nv):
            self._buffers = tuple(np.empty((n, nv)) for _ in range(7))
        q0, v0, q1, v1, fa, fp, fc = self._buffers
        qpos, qvel = d.qpos, d.qvel
        f_act, f_app, f_con = d.qfrc_actuator, d.qfrc_applied, d.qfrc_constraint  # views
        check_pos, check_vel, forward, check_acc = (mujoco.mj_checkPos, mujoco.mj_checkVel,
                                                    mujoco.mj_forward, mujoco.mj_checkAcc)
        step = mujoco.mj_step if integrate is None else integrate  # mj_step: no step of its own
        for k in range(n):
            if k or not forwarded:
                check_pos(m, d)
                check_vel(m, d)
                forward(m, d)
                check_acc(m, d)
            q0[k], v0[k], fa[k], fp[k], fc[k] = qpos, qvel, f_act, f_app, f_con
            step(m, d)
            q1[k], v1[k] = qpos, qvel
        dq = q1 - q0
        viscous = ((v0 * v0 + v1 * v1) @ m.dof_damping).sum()
        self.supplied += float(np.vdot(fa, dq))
        self.external += float(np.vdot(fp, dq))
        self.dissipated += float(0.5 * m.opt.timestep * viscous - np.vdot(fc, dq))


class MujocoPlant:
    """A MuJoCo model stepped at a control period with zero-order-hold inputs.

    control_period: Ts in s; must be a multiple of the MJCF timestep (substeps = Ts / dt).
    friction: the plant's friction and actuator effects (docs/design.md#systems); applied to
        the model here.
    """

    def __init__(self, xml_path: str | Path, *, control_period: float, friction: Friction):
        try:
            self.model = mujoco.MjModel.from_xml_path(str(xml_path))
        except ValueError as exc:
            raise ValueError(f"malformed MJCF {xml_path}: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        # views into the data, made once (each attribute access builds a new numpy view)
        self.ctrl_view, self.qacc_view = self.data.ctrl, self.data.qacc
        self.qpos_view, self.qvel_view = self.data.qpos, self.data.qvel
        dt = self.model.opt.timestep
        substeps = control_period / dt
        if not control_period > 0 or abs(substeps - round(substeps)) > 1e-6 or round(substeps) < 1:
            raise ValueError(
                f"control_period must be a positive multiple of the MJCF timestep {dt} s, "
                f"got {control_period!r}"
            )
        self.substeps = int(round(substeps))
        self.control_period = self.substeps * dt
        self._integrate = _INTEGRATORS.get(int(self.model.opt.integrator))
        self._forwarded = False  # mj_forward has run at the current state and input
        # MuJoCo's bad-state warnings (each comes with an automatic reset of the data); the
        # stat objects are views into self.data, read once per control period
        self._bad_state = [self.data.warning[int(w)] for w in (
            mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
            mujoco.mjtWarning.mjWARN_BADQACC)]
        self._warnings0 = 0
        self.nq, self.nv, self.nu = self.model.nq, self.model.nv, self.model.nu
        #: the energy ledger (envs/components/energy.py), None when off: advance then steps
        #: substep by substep to accumulate it
        self.ledger: EnergyLedger | None = None
        self._gear0 = self.model.actuator_gear[:, 0].copy()
        self._lo = self.model.actuator_ctrlrange[:, 0].copy()
        self._hi = self.model.actuator_ctrlrange[:, 1].copy()
        self.set_friction(friction)

    # --- configuration -------------------------------------------------------------------
    def set_friction(self, friction: Friction) -> None:
        """Write viscous, Coulomb, armature and gear error into the MuJoCo model."""
        self.friction = friction
        self._forwarded = False
        self.model.dof_damping[:] = friction.per_dof("viscous", self.nv)
        self.model.dof_frictionloss[:] = friction.per_dof("coulomb", self.nv)
        self.model.dof_armature[:] = friction.per_dof("armature", self.nv)
        self._bias = friction.per_dof("bias", self.nv)
        self.data.qfrc_applied[:] = self._bias
        self.model.actuator_gear[:, 0] = self._gear0 * (1.0 + friction.gear_error)
        limit = np.inf if friction.torque_limit is None else friction.torque_limit
        self.u_low, self.u_high = np.maximum(self._lo, -limit), np.minimum(self._hi, limit)
        self._lag_alpha = (1.0 if friction.actuator_lag == 0
                           else 1.0 - np.exp(-self.control_period / friction.actuator_lag))

    def reset(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        self.data.qfrc_applied[:] = self._bias
        self._u = np.zeros(self.nu)
        mujoco.mj_forward(self.model, self.data)
        self._forwarded = False  # ctrl will change before the first period
        self._warnings0 = self._warning_count()

    def push(self, tau: np.ndarray | None) -> None:
        """An external generalized force ``tau`` (nv) on the plant from now on, on top of the
        friction's bias (``None``: the bias alone again); the env's impulse disturbance."""
        self.data.qfrc_applied[:] = self._bias if tau is None else self._bias + tau
        self._forwarded = False

    # --- stepping --------------------------------------------------------------------------
    def apply(self, u_cmd: np.ndarray) -> np.ndarray:
        """Set the input for the next period and return what the actuator delivers (after lag
        and saturation), with qacc updated for that input at the current state.

        This is the first part of MuJoCo's mj_step (mj_forward, acceleration check);
        :meth:`advance` integrates from it, so the forward pass is not computed twice.
        """
        u = np.minimum(np.maximum(u_cmd, self.u_low), self.u_high)
        if self._lag_alpha != 1.0:
            u = self._u + self._lag_alpha * (u - self._u)
        self._u = u
        m, d = self.model, self.data
        self.ctrl_view[:] = u
        # mj_step's checkPos/checkVel are no-ops here: the previous period's divergence check
        # (or the reset) leaves a finite, bounded state. A bad state set by hand is still
        # caught: by checkAcc (a non-finite qacc resets the data as mj_step would), by the
        # next substep's checks, or by advance's own bounds.
        mujoco.mj_forward(m, d)
        mujoco.mj_checkAcc(m, d)
        self._forwarded = self._integrate is not None
        return u

    def advance(self) -> bool:
        """Integrate one control period; returns False if the simulation diverged.

        The trajectory is bitwise that of ``mj_step(nstep=substeps)``: after :meth:`apply`, the
        first substep runs only the integrator on the forward pass apply computed. Divergence:
        a MuJoCo warning of a bad qpos/qvel/qacc (MuJoCo then resets the data), a non-finite
        state, |qvel| above MAX_SPEED or |qpos| above MAX_QPOS.
        """
        m, d = self.model, self.data
        if self.ledger is not None:
            self.ledger.substeps(m, d, self.substeps, self._integrate, self._forwarded)
        elif self._forwarded:
            self._integrate(m, d)
            if self.substeps > 1:
                mujoco.mj_step(m, d, nstep=self.substeps - 1)
        else:
            mujoco.mj_step(m, d, nstep=self.substeps)
        self._forwarded = False
        v, q = self.qvel_view, self.qpos_view
        warnings = self._warning_count()  # counted since apply (or the last period)
        fresh, self._warnings0 = warnings == self._warnings0, warnings
        return bool(fresh and v.dot(v) < MAX_SPEED ** 2 and q.dot(q) < MAX_QPOS ** 2)  # NaN fails too

    def _warning_count(self) -> int:
        a, b, c = self._bad_state
        return a.number + b.number + c.number

    def _row_views(self):
        """What :class:`PlantBatch` keeps of this plant: model, data and views into the data."""
        return (self.model, self.data, self.ctrl_view, self.qacc_view, self.qpos_view,
                self.qvel_view, self._integrate)

    # --- named accessors -------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        return self.data.qpos.copy()

    @property
    def qdot(self) -> np.ndarray:
        return self.data.qvel.copy()

    @property
    def qddot(self) -> np.ndarray:
        return self.data.qacc.copy()

    @property
    def time(self) -> float:
        return float(self.data.time)

    def joint_qpos(self, name: str) -> float:
        return float(self.data.joint(name).qpos[0])

    def body_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (m) and quaternion (w, x, y, z) of a body."""
        body = self.data.body(name)
        return body.xpos.copy(), body.xquat.copy()


class PlantBatch:
    """N plants of one model stepped by one call, for the vector env.

    Each plant keeps its own MjModel (its own friction) and MjData; a period of plant i is
    exactly ``plant_i.apply(u_i); plant_i.advance()`` (same MuJoCo calls in the same order), but
    clipping and lag run on the whole batch and the per-plant Python is a handful of calls.
    ``Q``, ``QD`` hold the batch's state after :meth:`step`; call :meth:`sync_row` after a plant
    was reset or its friction changed.
    """

    def __init__(self, plants: list[MujocoPlant]):
        self.plants = plants
        N, p0 = len(plants), plants[0]
        self.substeps = p0.substeps
        self.U = np.zeros((N, p0.nu))
        self.u_low, self.u_high = np.zeros((N, p0.nu)), np.zeros((N, p0.nu))
        self.lag = np.ones((N, 1))
        self._rows = [p._row_views() for p in plants]
        self._qpos = [row[4] for row in self._rows]
        self._qvel = [row[5] for row in self._rows]
        # each data's warning counters (views), and which of them are the bad-state ones
        self._warn = [p.data.warning.number for p in plants]
        self._bad = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                                      mujoco.mjtWarning.mjWARN_BADQACC)]
        self._warnings0 = np.zeros(N, np.int64)  # bad-state warning counts after the last period
        self._A = np.zeros((N, p0.nv))  # qacc at the start of the period, rows written in place
        self._A_rows = list(self._A)
        self._ledgers = [p.ledger for p in plants]
        # a batch of one (_step_one): its plant's qpos, qvel and qacc as (1, n) views, made once
        self._row0 = tuple(x[None] for x in (p0.qpos_view, p0.qvel_view, p0.qacc_view))
        self.all_ok = True  # no row diverged in the last step
        for i in range(N):
            self.sync_row(i)

    def _gather(self) -> None:
        """Q, QD: fresh (N, n) copies of every plant's qpos and qvel (never written in place)."""
        self.Q, self.QD = np.array(self._qpos), np.array(self._qvel)

    def _warning_counts(self) -> np.ndarray:
        return np.array(self._warn)[:, self._bad].sum(axis=1)

    def sync_row(self, i: int) -> None:
        """Read plant i's state, input range and lag (after its reset or set_friction)."""
        p = self.plants[i]
        self.U = self.U.copy()  # the last step's applied inputs may be held by its info
        self.U[i] = p._u if hasattr(p, "_u") else 0.0
        self.u_low[i], self.u_high[i] = p.u_low, p.u_high
        self.lag[i] = p._lag_alpha
        self._lagged = bool((self.lag != 1.0).any())
        self._warnings0[i] = p._warning_count()
        self._gather()

    def _step_one(self, u_cmd: np.ndarray):
        """:meth:`step` of a batch of one: the plant's own apply and advance (the same MuJoCo
        calls; a single env's step spends less Python this way)."""
        p, (qpos, qvel, qacc) = self.plants[0], self._row0
        p._warnings0 = self._warnings0.item(0)  # a Python int: advance compares it with one
        u = p.apply(u_cmd[0])
        A = qacc.copy()
        self.all_ok = ok = p.advance()
        self._warnings0[0] = p._warnings0
        self.U = u = u[None]
        self.Q, self.QD = qpos.copy(), qvel.copy()
        return u, A, np.array((ok,))

    def step(self, u_cmd: np.ndarray, rows=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control period of the given rows (all by default).

        Returns (u applied (N, nu), qacc at the start of the period (N, nv; possibly a buffer
        that the next call overwrites, zeros in rows not stepped), ok (N,) bool); rows not
        stepped keep their state and input and report ok. ``Q``, ``QD`` are then the new state, and
        ``all_ok`` whether every row is ok.
        """
        if rows is None and len(self.plants) == 1:
            return self._step_one(u_cmd)
        u = np.minimum(np.maximum(u_cmd, self.u_low), self.u_high)
        if self._lagged:
            u = np.where(self.lag != 1.0, self.U + self.lag * (u - self.U), u)
        A = self._A
        if rows is None:
            selected, inputs, accs = self._rows, u, self._A_rows
        else:  # rows left out keep their previous input
            keep = np.ones(len(u), bool)
            keep[rows] = False
            u[keep] = self.U[keep]
            A[keep] = 0.0
            selected, inputs = [self._rows[i] for i in rows], u[rows]
            accs = [self._A_rows[i] for i in rows]
        self.U = u
        sub = self.substeps
        forward, check_acc, step = mujoco.mj_forward, mujoco.mj_checkAcc, mujoco.mj_step
        rk4, runge_kutta = _INTEGRATORS[int(mujoco.mjtIntegrator.mjINT_RK4)], mujoco.mj_RungeKutta
        # The integrate branches repeat MujocoPlant.advance's inline: a shared helper measured
        # 0.5-1.5 us per plant more, on a 1.10x budget of about 9 us (Arm2).
        ledgers = self._ledgers if rows is None else [self._ledgers[i] for i in rows]
        for (m, d, ctrl, qacc, _, _, integrate), u_i, a_i, ledger in zip(selected, inputs, accs,
                                                                        ledgers):
            ctrl[:] = u_i
            forward(m, d)  # as MujocoPlant.apply, then .advance
            check_acc(m, d)
            a_i[:] = qacc
            if ledger is not None:
                ledger.substeps(m, d, sub, integrate, integrate is not None)
            elif integrate is rk4:  # the lambda's body, one Python frame less
                runge_kutta(m, d, 4)
                if sub > 1:
                    step(m, d, sub - 1)
            elif integrate is not None:
                integrate(m, d)
                if sub > 1:
                    step(m, d, sub - 1)
            else:
                step(m, d, sub)
        self._gather()
        W = self._warning_counts()  # a bad state warns (and MuJoCo resets the data)
        ok, self._warnings0 = W == self._warnings0, W
        Q, QD = self.Q, self.QD
        ok &= np.vecdot(QD, QD) < MAX_SPEED ** 2  # NaN compares False, no warning
        ok &= np.vecdot(Q, Q) < MAX_QPOS ** 2
        self.all_ok = bool(ok.all())
        return u, A, ok
