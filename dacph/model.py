"""Port-Hamiltonian model of a mechanical system, computed by Pinocchio from an MJCF file.

Coordinates (docs/design.md#coordinates): q (rad or m), generalized velocity qdot, momentum
p = M(q) qdot (kg.m^2/s for hinges, kg.m/s for slides), state x = (q, p), Hamiltonian
H(q, p) = 1/2 p^T M(q)^-1 p + V(q) in J. Only hinge and slide joints (nq == nv) are supported.

This module never imports MuJoCo: the MJCF's <actuator> block is read with the standard XML
parser to build the input matrix B, so the same model works on a real robot.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class Actuation:
    """Input map of the MJCF's motors: generalized force B u, with u in [u_low, u_high]."""

    names: tuple[str, ...]
    B: np.ndarray  # (nv, nu)
    u_low: np.ndarray  # (nu,) N.m or N
    u_high: np.ndarray  # (nu,)
    B_pinv: np.ndarray = field(init=False, repr=False)  # (nu, nv) pseudo-inverse B^+, derived
    actuated_dofs: np.ndarray = field(init=False, repr=False)  # dofs a motor drives, derived

    def __post_init__(self):
        # Derived once: B^+ is used at every control step.
        object.__setattr__(self, "B_pinv", np.linalg.pinv(self.B))
        object.__setattr__(self, "actuated_dofs", np.flatnonzero(np.abs(self.B).sum(axis=1) > 0))


def _parse_actuation(xml_path: Path, joint_index: dict[str, int]) -> Actuation:
    try:
        root = ET.parse(xml_path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"malformed MJCF {xml_path}: {exc}") from exc
    motors = [el for block in root.iter("actuator") for el in block if el.tag in ("motor", "general")]
    names, cols, lows, highs = [], [], [], []
    for i, el in enumerate(motors):
        joint = el.get("joint")
        if joint not in joint_index:
            raise ValueError(
                f"{xml_path}: actuator {el.get('name', i)!r} drives joint {joint!r}; "
                f"only joint actuators on {sorted(joint_index)} are supported"
            )
        gear = float((el.get("gear") or "1").split()[0])
        col = np.zeros(len(joint_index))
        col[joint_index[joint]] = gear
        lo, hi = (float(v) for v in (el.get("ctrlrange") or "-inf inf").split())
        names.append(el.get("name", f"actuator{i}"))
        cols.append(col)
        lows.append(lo)
        highs.append(hi)
    if not cols:
        raise ValueError(f"{xml_path}: no <motor> actuators found; DAC needs at least one input")
    return Actuation(tuple(names), np.stack(cols, axis=1), np.array(lows), np.array(highs))


class MechanicalPH:
    """M(q), V(q), C(q, qdot), H, dH/dq, dH/dp, J and B of a mechanical system.

    Build with :meth:`from_mjcf`. All methods take and return numpy arrays; none keeps state
    between calls except Pinocchio's scratch ``data``.
    """

    def __init__(self, model: pin.Model, actuation: Actuation, *, source: str = ""):
        if model.nq != model.nv:
            raise ValueError(
                f"{source}: nq={model.nq} != nv={model.nv}; only hinge and slide joints are supported"
            )
        self.model = model
        self.data = model.createData()
        self.actuation = actuation
        self.source = source
        self.n = model.nv
        self.joint_names = tuple(model.names[i] for i in range(1, model.njoints))
        self._pool = None  # pinocchio.ModelPools of the batch methods, made on first use
        self._zero_rows: dict[int, np.ndarray] = {}
        self._one_row = None  # each pool's model with a data of its own, for N = 1
        self._weightless = self._weightless_data = None  # the model without gravity (momentum)
        self._nominal_inertias = None  # the loaded bodies' inertias, kept by set_body_scales
        self._zero = np.zeros(self.n)
        self._zero.setflags(write=False)
        # Pinocchio 4 returns the whole symmetric M from crba; earlier releases the upper triangle
        M = pin.crba(model, self.data, np.linspace(0.1, 0.7, self.n))
        self._crba_full = bool(np.allclose(M, M.T)) and (self.n == 1 or bool(np.tril(M, -1).any()))

    @classmethod
    def from_mjcf(cls, path: str | Path) -> "MechanicalPH":
        """Load the conservative model (inertia, gravity) and the input map from an MJCF file."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"MJCF file not found: {path}")
        try:
            model = pin.buildModelFromMJCF(str(path))
        except Exception as exc:  # Pinocchio raises RuntimeError/ValueError with a terse message
            raise ValueError(f"malformed MJCF {path}: Pinocchio could not parse it ({exc})") from exc
        joint_index = {model.names[j]: model.joints[j].idx_v for j in range(1, model.njoints)}
        return cls(model, _parse_actuation(path, joint_index), source=str(path))

    # --- conservative terms -------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), symmetric positive definite (nv, nv)."""
        M = pin.crba(self.model, self.data, np.asarray(q, dtype=float))
        if self._crba_full:
            return M.copy()
        U = np.triu(M)  # older Pinocchio releases fill the upper triangle only
        return U + np.triu(U, 1).T

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Generalized gravity g(q) = dV/dq (N.m or N)."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, dtype=float)).copy()

    def coriolis(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Coriolis matrix C(q, qdot) with Mdot = C + C^T (Pinocchio's convention)."""
        return pin.computeCoriolisMatrix(self.model, self.data, np.asarray(q, float), np.asarray(qdot, float)).copy()

    def bias(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """C(q, qdot) qdot + g(q)."""
        return pin.nonLinearEffects(self.model, self.data, np.asarray(q, float), np.asarray(qdot, float)).copy()

    def potential(self, q: np.ndarray) -> float:
        """V(q) in J (zero at the MJCF's reference height)."""
        return float(pin.computePotentialEnergy(self.model, self.data, np.asarray(q, float)))

    # --- port-Hamiltonian quantities -----------------------------------------------------
    def momentum(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """p = M(q) qdot, as one RNEA pass of the model without gravity at (q, 0, qdot): equal
        to ``mass_matrix(q) @ qdot`` to rounding, without forming M, and bitwise the rows of
        :meth:`momentum_batch`."""
        if self._weightless_data is None:
            self._weightless_data = self._weightless_model().createData()
        return pin.rnea(self._weightless, self._weightless_data, np.asarray(q, float), self._zero,
                        np.asarray(qdot, float)).copy()

    def set_body_scales(self, scales) -> None:
        """Scale every body's inertial parameters (mass, first moment, rotational inertia) by
        ``scales`` (one per body) against the model as loaded, in place: the adaptive LHS's
        model follows its estimate (``dacph.adaptive.ScaleEstimator``)."""
        if self._nominal_inertias is None:
            self._nominal_inertias = [pin.Inertia(self.model.inertias[b])
                                      for b in range(1, self.model.njoints)]
        scales = np.asarray(scales, float)
        if scales.shape != (len(self._nominal_inertias),) or not np.isfinite(scales).all() \
                or (scales <= 0).any():
            raise ValueError(f"body scales must be {len(self._nominal_inertias)} finite numbers "
                             f"> 0, got {scales!r}")
        for b, (inertia, s) in enumerate(zip(self._nominal_inertias, scales), start=1):
            self.model.inertias[b] = pin.Inertia(inertia.mass * s, inertia.lever,
                                                 inertia.inertia * s)
        self._weightless = self._weightless_data = None  # rebuilt from the scaled model
        self._pool = self._one_row = None  # they hold the old models

    def _weightless_model(self) -> pin.Model:
        """A copy of the model without gravity, made once: its RNEA at (q, 0, qdot) is M qdot."""
        if self._weightless is None:
            self._weightless = pin.Model(self.model)
            self._weightless.gravity = pin.Motion.Zero()
        return self._weightless

    def velocity(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """qdot = dH/dp = M(q)^-1 p."""
        return np.linalg.solve(self.mass_matrix(q), np.asarray(p, float))

    dH_dp = velocity

    def hamiltonian(self, q: np.ndarray, p: np.ndarray) -> float:
        """H(q, p) = 1/2 p^T M^-1 p + V(q) in J."""
        return 0.5 * float(np.asarray(p) @ self.velocity(q, p)) + self.potential(q)

    def dH_dq(self, q: np.ndarray, p: np.ndarray, qdot: np.ndarray | None = None) -> np.ndarray:
        """dH/dq at fixed p: g(q) - C(q, qdot)^T qdot with qdot = M^-1 p
        (docs/design.md#coordinates).

        Pass ``qdot`` when it is already known (it must equal M^-1 p) to skip the solve.
        """
        qdot = self.velocity(q, p) if qdot is None else np.asarray(qdot, float)
        return self.gravity(q) - self.coriolis(q, qdot).T @ qdot

    def grad_H(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(dH/dq, dH/dp) stacked, length 2 n."""
        return np.concatenate([self.dH_dq(q, p), self.velocity(q, p)])

    @property
    def J(self) -> np.ndarray:
        """Canonical interconnection [[0, I], [-I, 0]] (2n, 2n)."""
        n = self.n
        return np.block([[np.zeros((n, n)), np.eye(n)], [-np.eye(n), np.zeros((n, n))]])

    @property
    def B(self) -> np.ndarray:
        """Input matrix (nv, nu); the port-Hamiltonian g is [[0], [B]]."""
        return self.actuation.B

    def state(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """x = (q, p)."""
        return np.concatenate([np.asarray(q, float), self.momentum(q, qdot)])

    def inverse_dynamics(self, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray) -> np.ndarray:
        """M(q) qddot + C(q, qdot) qdot + g(q), by RNEA."""
        return pin.rnea(self.model, self.data, np.asarray(q, float), np.asarray(qdot, float),
                        np.asarray(qddot, float)).copy()

    # --- batches: rows are states (N, n); one Pinocchio call for the whole batch ----------
    def rnea_batch(self, Q: np.ndarray, V: np.ndarray, A: np.ndarray) -> np.ndarray:
        """RNEA of every row, (N, n) -> (N, n): bitwise :meth:`inverse_dynamics` per row.

        One ``pinocchio.rneaInParallel`` call on one thread (the vector env's hot path).
        """
        return self._rnea_pool(0, Q, V, A)

    def _pools(self):
        """ModelPools of the batch methods: the model, and a copy without gravity (for M qdot)."""
        if self._pool is None:
            self._pool = (pin.ModelPool(self.model, 1), pin.ModelPool(self._weightless_model(), 1))
            # pin.ModelPool copies the model it is given; the pools' RNEA must be bitwise the
            # per-row one (tests/dacph check it)
        return self._pool

    def _rnea_pool(self, k: int, Q, V, A) -> np.ndarray:
        """RNEA of every row on pool k's model (0: the model, 1: without gravity)."""
        Q = np.asarray(Q, float)
        if len(Q) == 1:  # one row: the pool's model by itself, bitwise the same and cheaper
            one = self._one_row
            if one is None:
                one = self._one_row = [(m, m.createData()) for m in
                                       (pool.getModel(0) for pool in self._pools())]
            model, data = one[k]
            # pin.rnea returns a new array of its own: a view of it as the row is safe
            return pin.rnea(model, data, Q[0], np.asarray(V[0], float), np.asarray(A[0], float))[None]
        out = pin.rneaInParallel(1, self._pools()[k], Q.T, np.asarray(V, float).T,
                                 np.asarray(A, float).T)
        return out.reshape(self.n, len(Q)).T

    def _zeros(self, N: int) -> np.ndarray:
        """A read-only (N, n) zero array, made once per N."""
        z = self._zero_rows.get(N)
        if z is None:
            z = self._zero_rows[N] = np.zeros((N, self.n))
            z.setflags(write=False)
        return z

    def gravity_batch(self, Q: np.ndarray) -> np.ndarray:
        """g(q) of every row (N, n)."""
        zero = self._zeros(len(Q))
        return self.rnea_batch(Q, zero, zero)

    def momentum_batch(self, Q: np.ndarray, V: np.ndarray) -> np.ndarray:
        """p = M(q) qdot of every row: one RNEA pass of the model without gravity at
        (q, 0, qdot); equal to :meth:`momentum` to rounding (about 1e-15), without forming M."""
        return self._rnea_pool(1, Q, self._zeros(len(Q)), V)

    def potential_batch(self, Q: np.ndarray) -> np.ndarray:
        """V(q) of every row (N,) in J."""
        Q = np.asarray(Q, float)
        if len(Q) == 1:
            return np.array([pin.computePotentialEnergy(self.model, self.data, Q[0])])
        return np.fromiter(map(partial(pin.computePotentialEnergy, self.model, self.data), Q),
                           float, count=len(Q))

    def dH_dq_batch(self, Q: np.ndarray, V: np.ndarray) -> np.ndarray:
        """dH/dq = g(q) - C(q, qdot)^T qdot of every row (C per row; g batched)."""
        m, d = self.model, self.data
        Q, V = np.asarray(Q, float), np.asarray(V, float)
        if len(Q) == 1:  # one row: its product as the batch's row, no list to convert
            q, v = Q[0], V[0]
            return self.gravity_batch(Q) - pin.computeCoriolisMatrix(m, d, q, v).T.dot(v)[None]
        CTv = np.array([pin.computeCoriolisMatrix(m, d, q, v).T.dot(v) for q, v in zip(Q, V)])
        return self.gravity_batch(Q) - CTv

    def measured_port(self, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray) -> np.ndarray:
        """Pi_p = pdot + dH/dq = M qddot + C qdot + g, by RNEA (docs/design.md#port).

        With the true non-conservative forces this is B u + tau_f: what the RHS delivered.
        """
        return self.inverse_dynamics(q, qdot, qddot)
