"""Tasks: initial states, targets, the evaluation cost, reward terms and termination
(dm_control's Task layer).

A task sees only the state (q, qdot, p), the references and the inputs; it never touches MuJoCo
or the controller. Every task has one **evaluation cost** per step, fixed by the task whatever
reward a method trains on (docs/design.md#registry):
    c = W_q |e_q|^2 + W_p |e_p|^2 + W_u |u|^2 + W_c f(q)
with f the soft-constraint penalty (|q| - limit)^2 outside the soft zone and W the task's cost
weights (the pendulum: the paper's). A fall past the hard limit ends the episode and charges the
boundary cost for every remaining step. The boundary cost bounds the per-step cost of staying:
the state cost at the corner of the hard-limit box plus the largest effort that holds the system
at rest inside it, so no way of failing is ever cheaper than holding still.

The training reward is a method setting with the same shape, on weights w (default W):
    state:     r = -(w_q |e_q|^2 + w_p |e_p|^2 + w_u |u|^2 + w_c f(q)), a fall charged as above
    port:      r = -w_pi |Pi - Pi_c|^2 (a fall charged as above)
    both:      the sum of the two
    tolerance: r = 0.1 ** (c_w / c_margin) in (0, 1], c_w the state cost on w: a bounded reward
               in the manner of dm_control's ``rewards.tolerance`` (gaussian sigmoid, value 0.1
               at the margin); a fall earns nothing for the remaining steps, so it needs no charge.
    alive:     r = 1 - c_w, c_w the state cost on w (effort included, unbounded): the cost itself
               plus a bonus of 1 per step alive (Gymnasium's MuJoCo tasks' healthy reward). Among
               episodes that run their full length its return orders policies exactly as the
               discounted evaluation cost does; a fall ends the bonus, so it needs no charge.
    tolerance_effort: the tolerance of the state cost without its effort term, minus the effort
               w_u |u|^2 unbounded. The bounded reward caps a step's loss at 1, so a saturated
               input costs it no more than a gentle one; here effort is charged in full, as the
               evaluation cost charges it.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, replace

import numpy as np
from dm_control.utils import rewards as dm_rewards

from dacph import Reference

REWARD_MODES = ("state", "port", "both", "tolerance", "tolerance_effort", "alive")
#: dm_control's tolerance shapes; gaussian is flat at zero cost, reciprocal and linear are not
TOLERANCE_SIGMOIDS = ("gaussian", "reciprocal", "linear", "long_tail", "hyperbolic", "cosine",
                      "quadratic", "tanh_squared")
#: the reward modes with a fall charge of zero: a fall earns nothing more (tolerance) or ends
#: the alive bonus (alive)
NO_FALL_CHARGE_MODES = ("tolerance", "tolerance_effort", "alive")
#: terminate: a fall past the hard limit ends the episode; none: it does not; restart (training
#: episodes only): a fall ends the episode as terminate does, and the training loop resets the
#: plant to a new initial state and goes on until the episode's length in env steps is used
FALL_MODES = ("terminate", "none", "restart")
ENDS_AT_FALL = ("terminate", "restart")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms. Paper pendulum: (q, p, u, constraint) = (1, 0.1, 0.1, 1)."""

    q: float = 1.0
    p: float = 0.1
    u: float = 0.1
    constraint: float = 1.0
    port: float = 1.0

    def __post_init__(self):
        for name in ("q", "p", "u", "constraint", "port"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"reward weight {name} must be a finite number >= 0, got {v!r}")

    @classmethod
    def coerce(cls, value, default: "RewardWeights | None" = None) -> "RewardWeights":
        if value is None:
            return default or cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            unknown = sorted(set(value) - {"q", "p", "u", "constraint", "port"})
            if unknown:
                raise ValueError(f"unknown reward weights {unknown}; accepted: q, p, u, constraint, port")
            return cls(**{k: float(v) for k, v in value.items()})
        try:
            vals = tuple(float(v) for v in value)
        except (TypeError, ValueError):
            vals = ()
        if len(vals) not in (4, 5):
            raise ValueError(f"reward_weights needs 4 or 5 numbers (q, p, u, constraint[, port]), got {value!r}")
        return cls(*vals)

    def as_list(self) -> list[float]:
        return [self.q, self.p, self.u, self.constraint]


class Task(ABC):
    """Base task: regulate to a fixed target, soft box constraint |q_i| <= soft_limit.

    cost_weights: W of the evaluation cost (fixed per task); weights: w of the training reward
    (None: W). fall_limit: |q_i| beyond it ends the episode when fall == "terminate"; the
    episode's cost (and the state reward) then also pays the boundary cost for every remaining
    step. tolerance_margin: the state cost per step at which the tolerance reward is 0.1.
    """

    #: the target moves between or within episodes (the arms): dac and residual observe it
    TARGET_VARIES = False
    #: the dofs whose angle the environment wraps to [-pi, pi) (the swing-up tasks' pole)
    wrapped: np.ndarray | None = None

    def __init__(self, n: int, *, reward: str, weights, cost_weights: RewardWeights, soft_limit,
                 fall_limit, fall: str, tolerance_margin: float,
                 tolerance_sigmoid: str = "gaussian", limited_dofs=None):
        if reward not in REWARD_MODES:
            raise ValueError(f"unknown reward {reward!r}; accepted: {REWARD_MODES}")
        if fall not in FALL_MODES:
            raise ValueError(f"unknown fall handling {fall!r}; accepted: {FALL_MODES}")
        if not (np.isfinite(tolerance_margin) and tolerance_margin > 0):
            raise ValueError(f"tolerance_margin must be a finite cost > 0, got {tolerance_margin!r}")
        self.n, self.reward_mode, self.fall = n, reward, fall
        self.W = cost_weights
        self.w = RewardWeights.coerce(weights, cost_weights)
        self._w_state = replace(self.w, u=0.0)  # tolerance_effort bounds the state part only
        if tolerance_sigmoid not in TOLERANCE_SIGMOIDS:
            raise ValueError(f"unknown tolerance_sigmoid {tolerance_sigmoid!r}; accepted: "
                             f"{TOLERANCE_SIGMOIDS}")
        self.tolerance_margin = float(tolerance_margin)
        self.tolerance_sigmoid = tolerance_sigmoid
        self.u_hold_sq = 0.0  # largest holding effort |u|^2; the environment sets it
        self.dofs = np.arange(n) if limited_dofs is None else np.asarray(limited_dofs)
        self.soft_limit = np.broadcast_to(np.asarray(soft_limit, float), self.dofs.shape)
        try:
            self.fall_limit = np.broadcast_to(np.asarray(fall_limit, float), self.dofs.shape)
        except ValueError:
            raise ValueError(f"fall_limit needs one value or {self.dofs.size} (one per limited "
                             f"dof), got {fall_limit!r}") from None
        if not np.all(self.fall_limit > 0):  # also refuses nan
            raise ValueError(f"fall_limit must be > 0, got {fall_limit!r}")
        self._all_dofs = np.array_equal(self.dofs, np.arange(n))
        #: score_batch: its reward's terms that are weighted squares, whether e_pi is one of
        #: them, and its matrix per row width
        self._linear_terms = {"tolerance": (), "tolerance_effort": ("effort",),
                              "port": ("port",), "both": _STATE_TERMS + ("port",)
                              }.get(reward, _STATE_TERMS)
        self._port = reward in ("port", "both")
        self._scores: dict[int, np.ndarray] = {}
        self._row_limits: dict[tuple, tuple] = {}  # score_batch's limits by batch shape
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
        fallen = self.fall in ENDS_AT_FALL and bool((a > self.fall_limit).any())
        return float(excess @ excess), fallen

    def set_holding_effort(self, u_sq: float) -> None:
        """The largest |u|^2 that holds the system at rest inside the hard limit (the
        environment computes it from the model's gravity; the boundary cost charges it)."""
        if not (np.isfinite(u_sq) and u_sq >= 0):
            raise ValueError(f"holding effort must be finite and >= 0, got {u_sq!r}")
        self.u_hold_sq = float(u_sq)

    def box_states(self, rng: np.random.Generator, k: int = 2048) -> np.ndarray:
        """Rest configurations that span the hard-limit box (k random ones, its corners where
        there are few, and every single dof at +-pi/2 and at its limit); unlimited dofs at 0."""
        lim = np.zeros(self.n)
        lim[self.dofs] = self.fall_limit
        Q = rng.uniform(-1.0, 1.0, size=(k, self.n)) * lim
        extra = [np.zeros(self.n)]
        for i in self.dofs:
            for v in (np.pi / 2, lim[i]):
                for sgn in (-1.0, 1.0):
                    q = np.zeros(self.n)
                    q[i] = sgn * min(v, lim[i])
                    extra.append(q)
        if len(self.dofs) <= 6:
            signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * len(self.dofs))).reshape(len(self.dofs), -1).T
            corners = np.zeros((len(signs), self.n))
            corners[:, self.dofs] = signs * lim[self.dofs]
            extra += list(corners)
        return np.vstack([Q, np.array(extra)])

    def boundary_cost(self, weights: RewardWeights | None = None, *,
                      holding: bool = True) -> float:
        """Per-step cost charged after a fall (default: on the evaluation weights W).

        What staying costs at worst: every limited dof at its fall limit, on the side away from
        its target (the largest |e_q|), with the soft-constraint penalty there, plus the largest
        effort that holds the system at rest inside the limit (``set_holding_effort``). So a fall
        is never cheaper than holding still anywhere inside the hard limit. ``holding=False``
        leaves the effort out (the training reward's charge, see :meth:`fall_charge`)."""
        w = self.W if weights is None else weights
        q = np.zeros(self.n)
        q[self.dofs] = np.where(self.q_d[self.dofs] > 0, -1.0, 1.0) * self.fall_limit
        e_q = q - self.q_d
        effort = w.u * self.u_hold_sq if holding else 0.0
        return w.q * float(e_q @ e_q) + w.constraint * self.constraint(q) + effort

    def fall_charge(self) -> float:
        """Per remaining step, what the training reward charges after a fall: nothing for the
        bounded tolerance reward (a fall simply earns nothing more); for the state and port
        rewards the state cost at the limit on the training weights, without the holding
        effort. Measured on the paper's pendulum (make bench, 3 seeds, quick SAC): with the
        holding effort in the charge (12.7 per step instead of 3.08) DAC learned to hold the
        pendulum 0.4-0.6 rad off target in 2 of 3 seeds (cost 7.7x and 17x the oracle), with
        the largest input's effort (25.6) in 3 of 3. The evaluation cost charges the full
        :meth:`boundary_cost`, so no policy scores better by falling."""
        if self.reward_mode in NO_FALL_CHARGE_MODES:
            return 0.0
        return self.boundary_cost(self.w, holding=False)

    # --- evaluation cost -------------------------------------------------------------------
    def step_cost(self, *, e_q, e_p, u, constraint: float) -> float:
        """The task's evaluation cost of one step (the W-weighted state cost)."""
        return _state_cost(self.W, e_q, e_p, u, constraint)

    # --- reward ----------------------------------------------------------------------------
    def reward_terms(self, *, e_q, e_p, u, q, e_pi, constraint: float | None = None
                     ) -> dict[str, float]:
        """The reward's terms (they sum to the reward); ``constraint`` is f(q) if known."""
        w, terms = self.w, {}
        f = self.constraint(q) if constraint is None else constraint
        if self.reward_mode == "tolerance":
            return {"tolerance": float(self._tolerance(_state_cost(w, e_q, e_p, u, f)))}
        if self.reward_mode == "tolerance_effort":
            return {"tolerance": float(self._tolerance(_state_cost(self._w_state, e_q, e_p, u, f))),
                    "effort": -w.u * float(u @ u)}
        if self.reward_mode == "alive":
            terms["alive"] = 1.0
        if self.reward_mode != "port":
            terms["position"] = -w.q * float(e_q @ e_q)
            terms["momentum"] = -w.p * float(e_p @ e_p)
            terms["effort"] = -w.u * float(u @ u)
            terms["constraint"] = -w.constraint * f
        if self.reward_mode in ("port", "both"):
            terms["port"] = -w.port * float(e_pi @ e_pi)
        return terms

    def score_batch(self, Q, *, e_q, e_p, u, e_pi) -> tuple[dict, np.ndarray, np.ndarray,
                                                              np.ndarray, np.ndarray]:
        """One step of every row scored from one product of its squares: (reward terms, their
        sum, the evaluation cost, f(q), fallen). Row by row :meth:`reward_terms`,
        :meth:`step_cost` and :meth:`assess` to rounding (tests/envs/test_task_costs.py); the
        terms, cost and f are columns of one new array."""
        a = np.abs(Q if self._all_dofs else Q[:, self.dofs])
        limits = self._row_limits.get(a.shape)
        if limits is None:  # the limits as arrays of a's shape: a broadcast costs a clip's time
            limits = self._row_limits[a.shape] = tuple(
                np.broadcast_to(x, a.shape).copy() for x in (self.fall_limit, self.soft_limit, 0.0))
        fall_limit, soft_limit, zero = limits
        fallen = (np.logical_or.reduce(a > fall_limit, axis=1) if self.fall in ENDS_AT_FALL
                  else np.zeros(len(Q), bool))
        excess = np.maximum(a - soft_limit, zero)
        X = np.concatenate((e_q, e_p, u, excess, e_pi) if self._port else (e_q, e_p, u, excess),
                           axis=1)
        G = self._scores.get(X.shape[1])
        if G is None:
            G = self._scores[X.shape[1]] = self._score_matrix(e_q.shape[1], u.shape[1],
                                                              excess.shape[1])
        M = (X * X).dot(G)  # columns: the terms (linear modes), cost, f, reward or tolerance cost
        names, k = self._linear_terms, len(self._linear_terms)
        columns = M.T
        terms = dict(zip(names, columns))
        cost, f, last = columns[k], columns[k + 1], columns[k + 2]
        if self.reward_mode in ("tolerance", "tolerance_effort"):
            tolerance = self._tolerance(last)
            reward = tolerance + terms["effort"] if terms else tolerance
            return {"tolerance": tolerance, **terms}, reward, cost, f, fallen
        if self.reward_mode == "alive":
            terms = {"alive": np.ones(len(Q)), **terms}
            last = last + 1.0
        return terms, last, cost, f, fallen

    def _score_matrix(self, n: int, nu: int, d: int) -> np.ndarray:
        """:meth:`score_batch`'s weights on the squares of (e_q, e_p, u, the excess over the
        soft limit[, e_pi]): one column per linear reward term, then the cost, f(q), and the
        reward (linear modes) or the state cost that the tolerance bounds."""
        w, W, cols = self.w, self.W, []
        blocks = (n, n, nu, d) + ((n,) if self._port else ())

        def column(*weights):
            return np.concatenate([np.full(size, float(c)) for size, c in zip(blocks, weights)])
        for name in self._linear_terms:
            c = {"position": (-w.q, 0, 0, 0, 0), "momentum": (0, -w.p, 0, 0, 0),
                 "effort": (0, 0, -w.u, 0, 0), "constraint": (0, 0, 0, -w.constraint, 0),
                 "port": (0, 0, 0, 0, -w.port)}[name]
            cols.append(column(*c))
        cols += [column(W.q, W.p, W.u, W.constraint, 0), column(0, 0, 0, 1, 0)]
        if self.reward_mode in ("tolerance", "tolerance_effort"):
            ws = self.w if self.reward_mode == "tolerance" else self._w_state
            cols.append(column(ws.q, ws.p, ws.u, ws.constraint, 0))
        else:
            cols.append(np.sum(cols[:len(self._linear_terms)], axis=0))
        return np.stack(cols, axis=1)

    def _tolerance(self, cost):
        """dm_control's tolerance of sqrt(cost) with margin sqrt(tolerance_margin) and the
        task's sigmoid: 1 at zero cost, 0.1 at the margin. The gaussian is quadratic in the
        error near zero (a small offset costs almost nothing); reciprocal and linear have a
        slope there."""
        return dm_rewards.tolerance(np.sqrt(cost), bounds=(0.0, 0.0),
                                    margin=np.sqrt(self.tolerance_margin),
                                    sigmoid=self.tolerance_sigmoid, value_at_margin=0.1)


_STATE_TERMS = ("position", "momentum", "effort", "constraint")


def _state_cost(w: RewardWeights, e_q, e_p, u, constraint: float) -> float:
    """w_q |e_q|^2 + w_p |e_p|^2 + w_u |u|^2 + w_c f(q): the evaluation cost on W, and the
    state cost the tolerance reward bounds on the training weights w."""
    return (w.q * float(e_q @ e_q) + w.p * float(e_p @ e_p) + w.u * float(u @ u)
            + w.constraint * constraint)


class PendulumTask(Task):
    """The paper's task: regulate the inverted pendulum to x = 0 from q0 ~ U[-pi/4, pi/4], p0 = 0,
    soft constraint |q| <= pi/4. Its evaluation cost is the paper's state cost."""

    COST = RewardWeights(1.0, 0.1, 0.1, 1.0)

    def __init__(self, *, reward="state", weights=None, init_range=np.pi / 4, soft_limit=np.pi / 4,
                 fall_limit=np.pi / 2, fall="terminate", tolerance_margin=(np.pi / 4) ** 2,
                 tolerance_sigmoid="gaussian"):
        super().__init__(1, reward=reward, weights=weights, cost_weights=self.COST,
                         soft_limit=soft_limit, fall_limit=fall_limit, fall=fall,
                         tolerance_margin=tolerance_margin, tolerance_sigmoid=tolerance_sigmoid)
        self.init_range = init_range

    def initial_state(self, rng):
        return rng.uniform(-self.init_range, self.init_range, size=1), np.zeros(1)


class CartPoleTask(Task):
    """Balance the pole upright with the cart near 0, starting near upright.

    Soft constraint on the cart position (|x| <= 1 m); the episode ends when the cart leaves
    |x| > 2.4 m or the pole falls past 0.8 rad (fall_limit = (cart m, pole rad)).
    """

    COST = RewardWeights(1.0, 0.1, 0.01, 1.0)

    def __init__(self, *, reward="state", weights=None, init_range=(0.2, 0.15), soft_limit=1.0,
                 fall_limit=(2.4, 0.8), fall="terminate", tolerance_margin=0.1,
                 tolerance_sigmoid="gaussian"):
        super().__init__(2, reward=reward, weights=weights, cost_weights=self.COST,
                         soft_limit=(soft_limit, np.inf), fall_limit=fall_limit, fall=fall,
                         tolerance_margin=tolerance_margin, tolerance_sigmoid=tolerance_sigmoid)
        self.init_range = np.asarray(init_range, float)

    def initial_state(self, rng):
        return rng.uniform(-self.init_range, self.init_range), np.zeros(2)


class ArmTask(Task):
    """Planar n-link arm: reach-and-hold random joint targets (``reach``) or track smooth
    sinusoidal joint references (``track``). Soft joint limits |q_i| <= pi/2."""

    MODES = ("reach", "track")
    TARGET_VARIES = True

    COST = RewardWeights(1.0, 0.1, 0.01, 1.0)

    def __init__(self, n: int, *, task="reach", reward="state", weights=None, init_range=np.pi / 4,
                 target_range=np.pi / 4, soft_limit=np.pi / 2, fall_limit=np.pi, fall="none",
                 track_amplitude=0.3, track_frequency=0.25, tolerance_margin=None,
                 tolerance_sigmoid="gaussian"):
        if task not in self.MODES:
            raise ValueError(f"unknown arm task {task!r}; accepted: {self.MODES}")
        super().__init__(n, reward=reward, weights=weights, cost_weights=self.COST,
                         soft_limit=soft_limit, fall_limit=fall_limit, fall=fall,
                         tolerance_margin=(0.125 * n if tolerance_margin is None
                                           else tolerance_margin),
                         tolerance_sigmoid=tolerance_sigmoid)
        self.mode, self.tracking = task, task == "track"
        self.init_range, self.target_range = init_range, target_range
        self.amplitude, self.omega = track_amplitude, 2 * np.pi * track_frequency
        self.phase = np.zeros(n)

    def initial_state(self, rng):
        return rng.uniform(-self.init_range, self.init_range, size=self.n), np.zeros(self.n)

    def new_episode(self, rng):
        r = self.target_range
        if isinstance(r, tuple):  # (lo, hi): |q_d| in [lo, hi] with a random sign per joint
            self.set_target(rng.uniform(r[0], r[1], size=self.n)
                            * rng.choice((-1.0, 1.0), size=self.n))
        else:
            self.set_target(rng.uniform(-r, r, size=self.n))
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


#: dm_control's swing-up rewards: the pendulum's pole within 8 degrees of upright (suite
#: pendulum.swingup), the cart-pole's smooth product of upright, centered, small control and
#: small velocity (suite cartpole.swingup)
DMC_PENDULUM_COSINE = float(np.cos(np.deg2rad(8.0)))


class SwingupTask:
    """What the swing-up tasks add to their balancing task: episodes start hanging (the pole
    at pi plus a small random offset, at rest), the pole's angle is wrapped to [-pi, pi) so
    that the evaluation cost is on the upright target from either side, and dm_control's
    swing-up reward of a step (:meth:`dmc_reward_batch`, in [0, 1]) is reported beside the
    cost. ``pole``: the wrapped hinge; ``hanging_offset``: the offset's range (rad)."""

    TASK = "swingup"

    def _swingup(self, pole: int, hanging_offset: float):
        if not (np.isfinite(hanging_offset) and 0 <= hanging_offset < np.pi):
            raise ValueError(f"hanging_offset must be in [0, pi) rad, got {hanging_offset!r}")
        self.pole, self.hanging_offset = pole, float(hanging_offset)
        #: the dofs whose angle the environment wraps to [-pi, pi) before anything reads it
        self.wrapped = np.array([pole])

    def initial_state(self, rng):
        q = np.zeros(self.n)
        q[self.pole] = np.pi + rng.uniform(-self.hanging_offset, self.hanging_offset)
        return q, np.zeros(self.n)


class PendulumSwingupTask(SwingupTask, PendulumTask):
    """Swing the pendulum up from hanging and balance it upright (dm_control's
    pendulum.swingup): no soft limit and no fall (the pole may turn over; its wrapped angle
    never leaves the hard limit pi), the paper's cost weights on the wrapped angle."""

    def __init__(self, *, hanging_offset=0.2, fall="none", soft_limit=np.inf,
                 fall_limit=np.pi, **kw):
        super().__init__(fall=fall, soft_limit=soft_limit, fall_limit=fall_limit, **kw)
        self._swingup(0, hanging_offset)

    def dmc_reward_batch(self, Q, QD, u_unit) -> np.ndarray:
        """dm_control's pendulum.swingup reward of every row: 1 within 8 degrees of upright."""
        return dm_rewards.tolerance(np.cos(Q[:, 0]), bounds=(DMC_PENDULUM_COSINE, 1.0))


class CartPoleSwingupTask(SwingupTask, CartPoleTask):
    """Swing the cart-pole's pole up from hanging and balance it with the cart near 0
    (dm_control's cartpole.swingup): the cart's soft limit and rail end as on the balancing
    task; the pole may turn over (its wrapped angle never leaves the hard limit pi)."""

    def __init__(self, *, hanging_offset=0.2, fall_limit=(2.4, np.pi), **kw):
        super().__init__(fall_limit=fall_limit, **kw)
        self._swingup(1, hanging_offset)

    def dmc_reward_batch(self, Q, QD, u_unit) -> np.ndarray:
        """dm_control's smooth cartpole.swingup reward of every row: upright x small control
        x small velocity x centered, the control as a share of the motor's range."""
        upright = (np.cos(Q[:, 1]) + 1.0) / 2.0
        centered = (1.0 + dm_rewards.tolerance(Q[:, 0], margin=2.0)) / 2.0
        small_control = (4.0 + dm_rewards.tolerance(u_unit[:, 0], margin=1.0, value_at_margin=0.0,
                                                    sigmoid="quadratic")) / 5.0
        small_velocity = (1.0 + dm_rewards.tolerance(QD[:, 1], margin=5.0)) / 2.0
        return upright * small_control * small_velocity * centered
