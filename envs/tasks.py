"""Tasks: initial states, targets, reward terms and termination (dm_control's Task layer).

A task sees only the state (q, qdot, p), the references and the inputs; it never touches MuJoCo
or the controller. Rewards have one shape for every system (DESIGN 4):
    r = -w_q |e_q|^2 - w_p |e_p|^2 - w_u |u|^2 - w_c f(q)  [- w_pi |Pi - Pi_c|^2]
with f the soft-constraint penalty (|q| - limit)^2 outside the soft zone.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from dacph import Reference

REWARD_MODES = ("state", "port", "both")
FALL_MODES = ("terminate", "none")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms. Paper pendulum: (q, p, u, constraint) = (1, 0.1, 0.1, 1)."""

    q: float = 1.0
    p: float = 0.1
    u: float = 0.1
    constraint: float = 1.0
    port: float = 1.0

    @classmethod
    def coerce(cls, value) -> "RewardWeights":
        if value is None or isinstance(value, cls):
            return value or cls()
        if isinstance(value, dict):
            return cls(**value)
        vals = tuple(float(v) for v in value)
        if len(vals) not in (4, 5):
            raise ValueError(f"reward_weights needs 4 or 5 numbers (q, p, u, constraint[, port]), got {value!r}")
        return cls(*vals)


class Task(ABC):
    """Base task: regulate to a fixed target, soft box constraint |q_i| <= soft_limit.

    fall_limit: |q_i| beyond it ends the episode when fall == "terminate"; the step's reward then
    also pays the boundary cost (the state cost at the limit) for every remaining step.
    """

    def __init__(self, n: int, *, reward: str, weights: RewardWeights, soft_limit, fall_limit,
                 fall: str, limited_dofs=None):
        if reward not in REWARD_MODES:
            raise ValueError(f"unknown reward {reward!r}; accepted: {REWARD_MODES}")
        if fall not in FALL_MODES:
            raise ValueError(f"unknown fall handling {fall!r}; accepted: {FALL_MODES}")
        self.n, self.reward_mode, self.w, self.fall = n, reward, weights, fall
        self.dofs = np.arange(n) if limited_dofs is None else np.asarray(limited_dofs)
        self.soft_limit = np.broadcast_to(np.asarray(soft_limit, float), self.dofs.shape)
        self.fall_limit = np.broadcast_to(np.asarray(fall_limit, float), self.dofs.shape)
        self._all_dofs = np.array_equal(self.dofs, np.arange(n))
        self.set_target(np.zeros(n))
        self.tracking = False

    # --- episode -------------------------------------------------------------------------
    @abstractmethod
    def initial_state(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw (qpos, qvel) of a new episode from the environment's generator."""

    def new_episode(self, rng: np.random.Generator) -> None:
        """Draw this episode's targets (fixed target by default)."""

    def set_target(self, q_d: np.ndarray) -> None:
        """Hold q_d from now on (read-only; the set-point reference is built once, here)."""
        self.q_d = np.array(q_d, float)
        self.q_d.setflags(write=False)
        self._hold = Reference.hold(self.q_d)

    def reference(self, t: float) -> Reference:
        return self._hold

    # --- constraint and termination ------------------------------------------------------
    def constraint(self, q: np.ndarray) -> float:
        """f(q) = sum (|q_i| - limit_i)^2 over the limited dofs outside the soft zone."""
        return self.assess(q)[0]

    def fallen(self, q: np.ndarray) -> bool:
        return self.assess(q)[1]

    def assess(self, q: np.ndarray) -> tuple[float, bool]:
        """(f(q), fallen) in one pass: the soft-constraint penalty and whether the episode ends."""
        a = np.abs(q if self._all_dofs else q[self.dofs])
        excess = np.maximum(a - self.soft_limit, 0.0)
        fallen = self.fall == "terminate" and bool((a > self.fall_limit).any())
        return float(excess @ excess), fallen

    def assess_batch(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`assess` of every row of Q (N, n): f(q) (N,) and fallen (N,) bool."""
        a = np.abs(Q if self._all_dofs else Q[:, self.dofs])
        excess = np.maximum(a - self.soft_limit, 0.0)
        fallen = ((a > self.fall_limit).any(axis=1) if self.fall == "terminate"
                  else np.zeros(len(Q), bool))
        return np.einsum("ij,ij->i", excess, excess), fallen

    def boundary_cost(self) -> float:
        """Per-step state cost at the fall limit (e_q = limit, e_p = 0, u = 0)."""
        q = np.zeros(self.n)
        q[self.dofs] = self.fall_limit
        e_q = q - self.q_d
        return self.w.q * float(e_q @ e_q) + self.w.constraint * self.constraint(q)

    # --- reward ----------------------------------------------------------------------------
    def reward_terms(self, *, e_q, e_p, u, q, e_pi, constraint: float | None = None
                     ) -> dict[str, float]:
        """The reward's terms (they sum to the reward); ``constraint`` is f(q) if known."""
        w, terms = self.w, {}
        if self.reward_mode != "port":
            terms["position"] = -w.q * float(e_q @ e_q)
            terms["momentum"] = -w.p * float(e_p @ e_p)
            terms["effort"] = -w.u * float(u @ u)
            terms["constraint"] = -w.constraint * (self.constraint(q) if constraint is None
                                                   else constraint)
        if self.reward_mode != "state":
            terms["port"] = -w.port * float(e_pi @ e_pi)
        return terms

    def reward_terms_batch(self, *, e_q, e_p, u, e_pi, constraint) -> dict[str, np.ndarray]:
        """:meth:`reward_terms` of every row: (N, ...) arrays in, a dict of (N,) arrays out;
        ``constraint`` is f(q) of every row."""
        w, terms = self.w, {}
        rowdot = lambda x: np.einsum("ij,ij->i", x, x)  # noqa: E731
        if self.reward_mode != "port":
            terms["position"] = -w.q * rowdot(e_q)
            terms["momentum"] = -w.p * rowdot(e_p)
            terms["effort"] = -w.u * rowdot(u)
            terms["constraint"] = -w.constraint * constraint
        if self.reward_mode != "state":
            terms["port"] = -w.port * rowdot(e_pi)
        return terms


class PendulumTask(Task):
    """The paper's task: regulate the inverted pendulum to x = 0 from q0 ~ U[-pi/4, pi/4], p0 = 0,
    soft constraint |q| <= pi/4."""

    def __init__(self, *, reward="state", weights=None, init_range=np.pi / 4, soft_limit=np.pi / 4,
                 fall_limit=np.pi / 2, fall="terminate"):
        super().__init__(1, reward=reward, weights=RewardWeights.coerce(weights),
                         soft_limit=soft_limit, fall_limit=fall_limit, fall=fall)
        self.init_range = init_range

    def initial_state(self, rng):
        return rng.uniform(-self.init_range, self.init_range, size=1), np.zeros(1)


class CartPoleTask(Task):
    """Balance the pole upright with the cart near 0, starting near upright.

    Soft constraint on the cart position (|x| <= 1 m); the episode ends when the pole falls past
    fall_limit (rad) or the cart leaves |x| > 2.4 m.
    """

    def __init__(self, *, reward="state", weights=None, init_range=(0.2, 0.15), soft_limit=1.0,
                 fall_limit=(2.4, 0.8), fall="terminate"):
        w = RewardWeights.coerce(weights if weights is not None else (1.0, 0.1, 0.01, 1.0))
        super().__init__(2, reward=reward, weights=w, soft_limit=(soft_limit, np.inf),
                         fall_limit=fall_limit, fall=fall)
        self.init_range = np.asarray(init_range, float)

    def initial_state(self, rng):
        return rng.uniform(-self.init_range, self.init_range), np.zeros(2)

    def boundary_cost(self):
        # The pole's fall limit, cart at rest at the origin: a fallen pole, not a lost cart.
        q = np.array([0.0, self.fall_limit[1]])
        return self.w.q * float(q @ q)


class ArmTask(Task):
    """Planar n-link arm: reach-and-hold random joint targets (``reach``) or track smooth
    sinusoidal joint references (``track``). Soft joint limits |q_i| <= pi/2."""

    MODES = ("reach", "track")

    def __init__(self, n: int, *, task="reach", reward="state", weights=None, init_range=np.pi / 4,
                 target_range=np.pi / 4, soft_limit=np.pi / 2, fall_limit=np.pi, fall="none",
                 track_amplitude=0.3, track_frequency=0.25):
        if task not in self.MODES:
            raise ValueError(f"unknown arm task {task!r}; accepted: {self.MODES}")
        w = RewardWeights.coerce(weights if weights is not None else (1.0, 0.1, 0.01, 1.0))
        super().__init__(n, reward=reward, weights=w, soft_limit=soft_limit, fall_limit=fall_limit,
                         fall=fall)
        self.mode, self.tracking = task, task == "track"
        self.init_range, self.target_range = init_range, target_range
        self.amplitude, self.omega = track_amplitude, 2 * np.pi * track_frequency
        self.phase = np.zeros(n)

    def initial_state(self, rng):
        return rng.uniform(-self.init_range, self.init_range, size=self.n), np.zeros(self.n)

    def new_episode(self, rng):
        self.set_target(rng.uniform(-self.target_range, self.target_range, size=self.n))
        self.phase = rng.uniform(0, 2 * np.pi, size=self.n)

    def reference(self, t):
        if not self.tracking:
            return self._hold
        return Reference(*self.sinusoid(self.q_d, self.phase, t))

    def sinusoid(self, q_d, phase, t):
        """(q, qdot, qddot) of the tracking reference about q_d with ``phase`` at time t (s);
        arrays broadcast, so rows of a batch work too."""
        a, w, s = self.amplitude, self.omega, self.omega * t + phase
        return q_d + a * np.sin(s), a * w * np.cos(s), -a * w**2 * np.sin(s)
