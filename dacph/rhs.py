"""The right-hand side: friction/actuation descriptions and the oracle RHS map
(docs/design.md#rhs-oracle).

The LHS never reads a :class:`Friction`: it describes the plant the controller does not know.
Only the oracle (the known-friction reference) and the simulator use it.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from functools import lru_cache

import numpy as np

from .model import Actuation


def _check_nonnegative(name: str, value) -> None:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"friction.{name} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True)
class Friction:
    """Non-conservative effects of the plant, per dof (a scalar applies to every dof).

    viscous:      c in tau_f = -c qdot (N.m.s/rad or N.s/m)
    coulomb:      Coulomb friction magnitude (MJCF frictionloss), N.m or N
    armature:     rotor inertia added to the diagonal of M, kg.m^2 (unknown to the LHS)
    gear_error:   relative actuator gain error: applied force = (1 + gear_error) B u
    actuator_lag: first-order lag time constant of the actuator, s (0 = none)
    torque_limit: symmetric saturation of u, N.m or N (None = the MJCF ctrlrange)
    bias:         constant unmodelled generalized force per dof, N.m or N (a load, a spring
                  preload): the disturbance the paper's integrator removes
    """

    viscous: float | tuple[float, ...] = 0.0
    coulomb: float | tuple[float, ...] = 0.0
    armature: float | tuple[float, ...] = 0.0
    gear_error: float = 0.0
    actuator_lag: float = 0.0
    torque_limit: float | None = None
    bias: float | tuple[float, ...] = 0.0

    def __post_init__(self):
        for name in ("viscous", "coulomb", "armature", "bias"):  # per-dof fields: hashable tuples
            value = getattr(self, name)
            if np.ndim(value):
                object.__setattr__(self, name, tuple(float(v) for v in np.ravel(value)))
        for name in ("viscous", "coulomb", "armature", "actuator_lag"):
            _check_nonnegative(name, getattr(self, name))
        if not np.isfinite(self.gear_error) or self.gear_error <= -1.0:
            raise ValueError(f"friction.gear_error must be > -1, got {self.gear_error!r}")
        if self.torque_limit is not None and not self.torque_limit > 0:
            raise ValueError(f"friction.torque_limit must be > 0 or None, got {self.torque_limit!r}")

    @classmethod
    def from_dict(cls, values: dict) -> "Friction":
        """Build from a plain dict, naming unknown keys in the error."""
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown friction keys {sorted(unknown)}; accepted: {sorted(known)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

    def scaled(self, scale: float) -> "Friction":
        """Viscous and Coulomb friction multiplied by ``scale`` (out-of-distribution evaluation)."""
        if not np.isfinite(scale) or scale < 0:
            raise ValueError(f"friction_scale must be finite and >= 0, got {scale!r}")
        mul = lambda v: tuple(np.asarray(v, float).ravel() * scale) if np.ndim(v) else v * scale
        return replace(self, viscous=mul(self.viscous), coulomb=mul(self.coulomb))

    def per_dof(self, name: str, n: int) -> np.ndarray:
        """A field broadcast to length n, read-only (ValueError on a wrong length).

        Cached per (friction, field, n): the oracle calls this at every control step.
        """
        return _per_dof(self, name, n)

    def force(self, qdot: np.ndarray) -> np.ndarray:
        """tau_f(qdot) = -c qdot - f_c sign(qdot) + bias: the non-input part of the measured port."""
        qdot = np.asarray(qdot, float)
        n = qdot.size
        return (-self.per_dof("viscous", n) * qdot - self.per_dof("coulomb", n) * np.sign(qdot)
                + self.per_dof("bias", n))


@lru_cache(maxsize=256)
def _per_dof(friction: Friction, name: str, n: int) -> np.ndarray:
    arr = np.asarray(getattr(friction, name), dtype=float).ravel()
    if arr.size == 1:
        arr = np.full(n, arr.item())
    elif arr.size != n:
        raise ValueError(f"friction.{name} has {arr.size} values for {n} dofs")
    arr.setflags(write=False)
    return arr


def _input_range(actuation: Actuation, friction: Friction) -> tuple[np.ndarray, np.ndarray]:
    """The input range the plant delivers: the actuators' ctrlrange, narrowed to the friction's
    ``torque_limit`` (the plant clips to the same)."""
    limit = np.inf if friction.torque_limit is None else friction.torque_limit
    return np.maximum(actuation.u_low, -limit), np.minimum(actuation.u_high, limit)


class OracleMap:
    """The oracle RHS map u*(Pi_c, qdot) for one actuation and one friction, resolved once.

    u* = B^+ (Pi_c - tau_f(qdot)) / (1 + gear_error), clipped to the input range the plant
    delivers (the ctrlrange narrowed to ``torque_limit``).
    Pendulum: tau* = Pi_c,2 + c qdot (paper Sec. 4). Armature and actuator lag are not
    compensated (they need qddot and the actuator state); the oracle is exact for viscous
    friction, bias and gear errors. **Coulomb friction is not exact**: the oracle models it as
    f_c sign(qdot) at the start of the period, while MuJoCo's frictionloss is a soft constraint
    that holds a joint near rest with less than f_c and lets the velocity change sign inside a
    period. Measured under the oracle on the 10 fixed evaluation states (``fall=none``), the
    port error RMS |Pi - Pi_c|: pendulum 0.0055, 0.0099 and 0.011 N.m at Coulomb 0.1, 0.3 and 1
    N.m (largest step 0.15 N.m; zero on steps with |qdot| > 0.05 rad/s); arm2-reach 0.20 and
    0.72 N.m at Coulomb 0.3 and 1 N.m (largest 1.8 N.m; 0.87 N.m on steps with both joints
    below 0.05 rad/s, 0.51 N.m on the others). The oracle is then a reference, not the exact
    inverse of the plant's RHS. Build one per (actuation, friction) and call it at every
    control step: the per-dof arrays and the scaled B^+ are computed here, not per call.
    """

    def __init__(self, actuation: Actuation, friction: Friction):
        n = actuation.B.shape[0]
        self.friction = friction
        self._c = friction.per_dof("viscous", n)
        self._fc = friction.per_dof("coulomb", n)
        self._bias = friction.per_dof("bias", n)
        self._coulomb, self._biased = bool(self._fc.any()), bool(self._bias.any())
        self._G = actuation.B_pinv / (1.0 + friction.gear_error)
        self._lo, self._hi = _input_range(actuation, friction)

    def __call__(self, pi_c: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        qdot = np.asarray(qdot, float)
        rhs = np.asarray(pi_c, float) + self._c * qdot  # Pi_c - tau_f(qdot)
        if self._biased:
            rhs -= self._bias
        if self._coulomb:
            rhs += self._fc * np.sign(qdot)
        return np.minimum(np.maximum(self._G @ rhs, self._lo), self._hi)


class OracleBatch:
    """:class:`OracleMap` for N rows at once, each row with its own friction (set per episode
    with :meth:`set_row`). Equal to the per-row map to rounding."""

    def __init__(self, actuation: Actuation, frictions):
        n, N = actuation.B.shape[0], len(frictions)
        self._Bt = actuation.B_pinv.T
        self._actuation = actuation
        self._lo = np.tile(actuation.u_low, (N, 1)).astype(float)
        self._hi = np.tile(actuation.u_high, (N, 1)).astype(float)
        self._c, self._fc, self._bias = np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, n))
        self._gain = np.ones((N, 1))
        for i, friction in enumerate(frictions):
            self.set_row(i, friction)

    def set_row(self, i: int, friction: Friction) -> None:
        n = self._c.shape[1]
        self._c[i] = friction.per_dof("viscous", n)
        self._fc[i] = friction.per_dof("coulomb", n)
        self._bias[i] = friction.per_dof("bias", n)
        self._gain[i] = 1.0 + friction.gear_error
        self._lo[i], self._hi[i] = _input_range(self._actuation, friction)
        self._coulomb, self._biased = bool(self._fc.any()), bool(self._bias.any())
        self._geared = bool((self._gain != 1.0).any())

    def __call__(self, pi_c: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        rhs = pi_c + self._c * qdot
        if self._biased:
            rhs -= self._bias
        if self._coulomb:
            rhs += self._fc * np.sign(qdot)
        u = rhs.dot(self._Bt)
        if self._geared:
            u /= self._gain
        return np.minimum(np.maximum(u, self._lo), self._hi)


def oracle_input(pi_c: np.ndarray, qdot: np.ndarray, actuation: Actuation, friction: Friction) -> np.ndarray:
    """u* = B^+ (Pi_c - tau_f(qdot)) / (1 + gear_error), clipped (see :class:`OracleMap`, the
    form to use inside a control loop)."""
    return OracleMap(actuation, friction)(pi_c, qdot)


def lhs_input(pi_c: np.ndarray, actuation: Actuation, *, bounds=None) -> np.ndarray:
    """u = B^+ Pi_c, clipped: the model-based law with the friction ignored. ``pi_c`` is one
    port force (nv,) or a batch of them as rows (N, nv); ``bounds``: the input range as
    (low, high) arrays of u's shape (a control loop's, made once: numpy broadcasts the (nu,)
    range at about the cost of the clip itself)."""
    pi_c = np.asarray(pi_c, float)
    u = actuation.B_pinv.dot(pi_c) if pi_c.ndim == 1 else pi_c.dot(actuation.B_pinv.T)
    low, high = (actuation.u_low, actuation.u_high) if bounds is None else bounds
    return np.minimum(np.maximum(u, low), high)
