"""The control loop of N rows: one batched step for the single env (N = 1) and the vector env.

Per control period Ts (zero-order hold), with the stages of envs/components/base.py between:
  1. the action becomes the command u (``residual``: u = B^+ Pi_c + du), then input shaping,
     the filter and the input disturbances;
  2. the plants apply it (actuator lag, saturation) and MuJoCo's forward dynamics give qddot;
     the measured port is Pi_p = RNEA(q, qdot, qddot) = B u + tau_f at the start of the period
     (the instantaneous port, not the period average);
  3. MuJoCo integrates Ts; the LHS integrator advances; the controller measures the new state,
     the design gives Pi_c and the inputs B^+ Pi_c and u* there; reward, cost and ends follow.
The LHS never reads the plant's friction; only the oracle u* (reported in info) does. Pi_c,
the port, the momentum, the oracle, the reward and the info are computed once for all rows
(batched Pinocchio RNEA, numpy on (N, n) arrays); the physics runs plant by plant.
Everything a step carries is :class:`State`; components keep their per-row state in
``state.features[name]``.

The step is numpy on small arrays (one row in the single env), so its cost is the count of
numpy calls: stages that no component has are skipped, the score of a step is one product
(``Task.score_batch``), and products use ``ndarray.dot`` (on arrays this small the ``@``
operator costs about twice as much; docs/performance.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dacph import OracleBatch, Reference, lhs_input

from .components import COMPONENTS, HOOKS
from .config import EnvConfig
from .plant import PlantBatch
from .tasks import ENDS_AT_FALL

#: the per-period quantities (rows of (N, ...) arrays), kept from the last finite state on a
#: diverged row
_PERIOD = ("q", "qdot", "p", "qm", "qdotm", "pm", "p_d", "x_d", "e_q", "e_p", "e_qm", "e_pm",
           "pi_c", "u_lhs", "u_star")


@dataclass(slots=True)
class Period:
    """The quantities of the current control period: the true state, what the controller
    measures (m), the reference (``x_d`` = (q_d, p_d), a fresh array) and the errors, the
    design's Pi_c and the inputs at it."""

    q: np.ndarray
    qdot: np.ndarray
    p: np.ndarray
    qm: np.ndarray
    qdotm: np.ndarray
    pm: np.ndarray
    ref: Reference = None
    p_d: np.ndarray = None
    x_d: np.ndarray = None
    e_q: np.ndarray = None
    e_p: np.ndarray = None
    e_qm: np.ndarray = None
    e_pm: np.ndarray = None
    pi_c: np.ndarray = None
    u_lhs: np.ndarray = None
    u_star: np.ndarray = None


@dataclass
class State:
    """Everything the loop carries from one step to the next, for N rows."""

    now: Period | None
    z: np.ndarray                 # the LHS integrator, (N, 2n)
    steps: np.ndarray             # control periods since the episode's start, (N,)
    rngs: list                    # one numpy Generator per row
    frictions: list               # each row's friction this episode
    laws: list                    # each row's LHS law this period
    u_known: np.ndarray           # the command the controller knows it applied, (N, nu)
    obs: np.ndarray               # the last observation, (N, obs_dim)
    features: dict = field(default_factory=dict)  # the components' per-row state


def split_keywords(kwargs: dict) -> tuple[dict, dict]:
    """(core keywords, {component: its keywords}) of an env's keywords."""
    owned = {k: c for c in COMPONENTS for k in c.KEYWORDS}
    core = {k: v for k, v in kwargs.items() if k not in owned}
    return core, {c: {k: kwargs.get(k) for k in c.KEYWORDS} for c in COMPONENTS}


class ControlLoop:
    """N rows of one configuration (module docstring): ``reset_rows`` and ``step``."""

    def __init__(self, system: str, num_rows: int, **kwargs):
        core, owned = split_keywords(kwargs)
        try:
            self.cfg = cfg = EnvConfig(system, **core)
        except TypeError as e:  # an unknown keyword
            raise TypeError(f"{e}; accepted keywords: see envs.KEYWORDS") from None
        self.components = [c for c in (k.build(cfg, **kw) for k, kw in owned.items()) if c]
        self.N, self.ph, self.task, self.Ts = num_rows, cfg.ph, cfg.task, cfg.control_period
        self._hooks = {h: [getattr(c, h) for c in self.components if h in c.hooks()] for h in HOOKS}
        plants = [cfg.make_plant() for _ in range(num_rows)]
        for plant in plants:
            for hook in self._hooks["plant"]:
                hook(plant)
        self.plants = PlantBatch(plants)
        N, n, nu = num_rows, cfg.n, plants[0].nu
        self.oracle = OracleBatch(cfg.ph.actuation, [cfg.base_friction] * N)
        self.obs_dim = cfg.obs_dim + sum(c.obs_dims for c in self.components)
        self.step_info = frozenset(k for c in self.components for k in c.STEP_INFO)
        self.state = State(None, np.zeros((N, 2 * n)), np.zeros(N, np.int64), [None] * N,
                           [cfg.base_friction] * N, [cfg.lhs] * N, np.zeros((N, nu)),
                           np.zeros((N, self.obs_dim), np.float32))
        self.shared_law = True  # every row runs state.laws[0] (a component may say otherwise)
        self.lhs_models = [cfg.ph] * N  # the model each row's LHS law runs on
        self._wants_u_known = any(c.wants_u_known for c in self.components)
        self._residual = cfg.method == "residual"
        self._plain_actions = cfg.action_is_ctrlrange and not self._residual
        #: a component acts on the command (else the policy's command goes to the plants as is)
        self._shaping = self._wants_u_known or any(
            self._hooks[h] for h in ("action", "command", "filter", "disturb"))
        self.unactuated = np.setdiff1d(np.arange(n), cfg.actuated)
        self._wrapped = self.task.wrapped
        self._falls = self.task.fall in ENDS_AT_FALL  # else score_batch's fallen is all False
        self._all, self._ones = np.arange(N), np.ones(N, np.int64)
        self._halves = np.full(n, 0.5)  # the kinetic energy qdot . p / 2 as one product
        # the per-row constants of a step as (N,) / (N, nu) arrays: numpy compares an array
        # with a Python number, or broadcasts a (nu,) range, at about twice the cost
        self._max_steps, self._Ts_rows = np.full(N, cfg.max_steps), np.full(N, self.Ts)
        self._no_rows = np.zeros(N)
        act = cfg.ph.actuation
        self._u_range = (np.tile(act.u_low, (N, 1)).astype(float),
                         np.tile(act.u_high, (N, 1)).astype(float))
        # the set points' x_d = (q_target, 0), made once: q_target is a view of its first columns
        self._x_d_hold = np.zeros((N, 2 * n))
        self.q_target, self.phase = self._x_d_hold[:, :n], np.zeros((N, n))
        self.boundary, self.charge = np.zeros(N), np.zeros(N)  # per-step cost and charge of a fall
        self._zeros = np.zeros((N, n))
        self._zeros.setflags(write=False)
        self._hold = Reference(self.q_target, self._zeros, self._zeros)
        for c in self.components:
            c.bind(self)

    # --- an episode's start -----------------------------------------------------------------
    def reset_rows(self, rows, options: list | None = None) -> tuple[np.ndarray, dict]:
        """Start a new episode in ``rows`` from their generators (``state.rngs``): friction,
        targets and initial state drawn as the task says, or ``options[j]`` ({"qpos", "qvel"})
        for rows[j]. Returns every row's observation and the reset info (zeros elsewhere)."""
        S, task, cfg = self.state, self.task, self.cfg
        for j, i in enumerate(rows):
            rng = S.rngs[i]
            friction = cfg.base_friction
            for hook in self._hooks["episode"]:
                friction = hook(self, i, rng, friction)
            plant = self.plants.plants[i]
            if friction is not plant.friction:
                plant.set_friction(friction)
            S.frictions[i] = friction
            self.oracle.set_row(i, friction)
            task.new_episode(rng)
            qpos, qvel = task.initial_state(rng)
            opts = (options[j] if options else None) or {}
            plant.reset(self._option(opts, "qpos", qpos), self._option(opts, "qvel", qvel))
            self.plants.sync_row(i)
            self.q_target[i], self.phase[i] = task.q_d, getattr(task, "phase", 0.0)
            self.boundary[i], self.charge[i] = task.boundary_cost(), task.fall_charge()
            S.z[i], S.steps[i], S.u_known[i] = 0.0, 0, 0.0
            for hook in self._hooks["reset"]:
                hook(self, i, rng)
        rows = np.asarray(rows, int)
        S.now = now = self._period(rows)
        obs = self._observation(now)
        S.obs[rows] = obs[rows]
        N, mask = self.N, np.isin(self._all, rows)
        u, zero = np.zeros(S.u_known.shape), np.zeros((N, cfg.n))
        _, _, _, violation, _ = task.score_batch(now.q, e_q=now.e_q, e_p=now.e_p, u=u, e_pi=zero)
        info = self._info(now, u=u, pi=zero, e_pi=zero.copy(), terms={}, violation=violation,
                          cost=np.zeros(N), diverged=np.zeros(N, bool), pi_c=now.pi_c.copy(),
                          u_star=now.u_star.copy())
        if not mask.all():
            for k, v in info.items():
                if k != "reward_terms":
                    info[k] = _masked(mask, v)
        return S.obs.copy(), info

    def _option(self, options: dict, key: str, default: np.ndarray) -> np.ndarray:
        """reset's ``qpos`` / ``qvel``: n finite numbers, or a ValueError naming the option."""
        if key not in options:
            return default
        try:
            v = np.asarray(options[key], float)
        except (TypeError, ValueError):
            v = None
        n = self.cfg.n
        if v is None or v.size != n or not np.isfinite(v).all():
            raise ValueError(f"reset option {key} must be {n} finite number(s) (one per joint of "
                             f"the {self.cfg.system}), got {options[key]!r}")
        return v.reshape(n)

    # --- one control period ------------------------------------------------------------------
    def step(self, a: np.ndarray, rows=None):
        """One period of ``rows`` (all by default) under actions ``a`` (N, the action's size):
        (obs, reward, terminated, truncated, info) of every row; info["reward_terms"] has the
        "fall" and "diverged" terms only when some row fell or diverged. Rows left out keep
        their state; their outputs are not meaningful (the vector env overwrites them)."""
        S, cfg, hooks = self.state, self.cfg, self._hooks
        prev, idx = S.now, self._all if rows is None else rows
        if self._shaping:
            u_cmd = self._command(prev, a, idx)
        elif self._residual:
            u_cmd = self._residual_command(prev, a)
        else:
            u_cmd = a
        plants = self.plants
        u, qacc, ok = plants.step(u_cmd, rows)
        pi = self.ph.rnea_batch(prev.q, prev.qdot, qacc)
        for hook in hooks["after_plant"]:
            hook(self, qacc, idx)
        e_pi = pi - prev.pi_c
        if cfg.integrating:  # the integrator runs on the measured errors
            dz = np.concatenate((prev.e_qm, prev.e_pm), axis=1)
            if rows is not None:
                dz[np.setdiff1d(self._all, rows)] = 0.0
            S.z = S.z + self.Ts * dz
        for hook in hooks["after_period"]:
            hook(self, idx)
        if rows is None:
            S.steps = S.steps + self._ones  # a new array: cheaper than numpy's in-place add
        else:
            S.steps[rows] += 1
        if plants.all_ok:
            S.now = now = self._period(idx, design=True)
            return self._outcome(prev, now, u, pi, e_pi, ok, True)
        diverged = ~ok
        S.now = now = self._period(idx[ok[idx]], design=True)
        for key in _PERIOD:  # keep the last finite state of a diverged row
            setattr(now, key, np.where(diverged[:, None], getattr(prev, key), getattr(now, key)))
        now.ref = Reference(*(np.where(diverged[:, None], r0, r) for r, r0 in zip(
            (now.ref.q, now.ref.qdot, now.ref.qddot), (prev.ref.q, prev.ref.qdot, prev.ref.qddot))))
        return self._outcome(prev, now, u, pi, e_pi, ok, False)

    def _residual_command(self, prev: Period, a: np.ndarray) -> np.ndarray:
        """The residual method's command: the LHS input plus the action, clipped to its range."""
        cfg = self.cfg
        return prev.u_lhs + np.minimum(np.maximum(a, cfg.a_low), cfg.a_high)

    def _command(self, prev: Period, a: np.ndarray, idx) -> np.ndarray:
        """The command to the plants: the components' action, input shaping, filter and
        disturbance stages around the policy's command (skipped when no component has one)."""
        S, hooks = self.state, self._hooks
        for hook in hooks["action"]:
            a = hook(self, a)
        u_cmd = self._residual_command(prev, a) if self._residual else a
        for stage in ("command", "filter"):
            for hook in hooks[stage]:
                u_cmd = hook(self, u_cmd, idx)
        if self._wants_u_known:
            u_known = np.minimum(np.maximum(u_cmd, self.plants.u_low), self.plants.u_high)
            S.u_known[idx] = u_known[idx]
        for hook in hooks["disturb"]:
            u_cmd = hook(self, u_cmd, idx)
        return u_cmd

    def _outcome(self, prev: Period, now: Period, u, pi, e_pi, ok, all_ok: bool):
        """Reward, cost, ends, observation and info of a step (:meth:`step`); ``all_ok``: no
        row diverged."""
        task, S, N = self.task, self.state, self.N
        terms, reward, cost, violation, fallen = task.score_batch(now.q, e_q=now.e_q, e_p=now.e_p,
                                                                  u=u, e_pi=e_pi)
        if self._hooks["reward"]:
            k = len(terms)
            for hook in self._hooks["reward"]:
                hook(self, terms)
            reward = _sum([reward, *list(terms.values())[k:]])
        if all_ok and not (self._falls and np.count_nonzero(fallen)):  # no row ended early
            # no "fall" and "diverged" terms: the vector env adds zeros, a single env's row has none
            terminated, diverged = fallen, np.zeros(N, bool)
            truncated = S.steps >= self._max_steps
            obs = self._observation(now)
        else:
            terminated, truncated, reward, cost, diverged = self._ends(terms, cost, fallen, ok)
            obs = self._observation(now)
            obs[diverged] = S.obs[diverged]
        S.obs = obs
        info = self._info(now, u=u, pi=pi, e_pi=e_pi, terms=terms, violation=violation,
                          cost=cost, diverged=diverged, pi_c=prev.pi_c, u_star=prev.u_star)
        return obs.copy(), reward, terminated, truncated, info

    def _ends(self, terms: dict, cost, fallen, ok):
        """A step where some row fell or diverged: a fall charges the remaining steps, a
        diverged row pays only its "diverged" term. (terminated, truncated, reward, cost,
        diverged)."""
        S = self.state
        fallen &= ok
        diverged = ~ok
        if diverged.any():
            for term in terms.values():
                term[diverged] = 0.0
        remaining = self.cfg.max_steps - S.steps
        terms["fall"] = np.where(fallen, -self.charge * remaining, 0.0)
        cost = np.where(fallen, cost + self.boundary * remaining, cost)
        terms["diverged"] = np.where(diverged, -self.charge * (remaining + 1), 0.0)
        cost = np.where(diverged, self.boundary * (remaining + 1), cost)
        reward = _sum(terms.values())
        terminated = fallen | diverged
        truncated = (S.steps >= self.cfg.max_steps) & ~terminated
        return terminated, truncated, reward, cost, diverged

    # --- measurement and design ---------------------------------------------------------------
    def _period(self, fresh: np.ndarray, *, design: bool = False) -> Period:
        """Every row's Period from its plant's state: the rows in ``fresh`` measure anew (the
        others keep their measurement), then the design (its hooks first after a step)."""
        ph, S = self.ph, self.state
        Q, QD = self.plants.Q, self.plants.QD  # fresh arrays each period, never written in place
        if self._wrapped is not None:  # the swing-up tasks' pole angle, in [-pi, pi)
            Q = Q.copy()
            Q[:, self._wrapped] = np.mod(Q[:, self._wrapped] + np.pi, 2.0 * np.pi) - np.pi
        P = ph.momentum_batch(Q, QD)
        m = Period(Q, QD, P, Q, QD, P)
        for hook in self._hooks["measure"]:
            hook(self, m, fresh)
        if self.task.tracking:
            m.ref = Reference(*self.task.sinusoid(self.q_target, self.phase,
                                                  (S.steps * self.Ts)[:, None]))
            m.p_d = ph.momentum_batch(m.ref.q, m.ref.qdot)
            m.e_p, m.e_pm = P - m.p_d, m.pm - m.p_d
            m.x_d = np.concatenate((m.ref.q, m.p_d), axis=1)
        else:  # set points: one Reference over q_target (its rows change at resets)
            m.ref, m.p_d, m.e_p, m.e_pm = self._hold, self._zeros, P, m.pm
            m.x_d = self._x_d_hold.copy()
        m.e_q = Q - m.ref.q
        m.e_qm = m.e_q if m.qm is Q else m.qm - m.ref.q
        if design:
            for hook in self._hooks["design"]:
                hook(self, fresh)
        m.pi_c = (S.laws[0].pi_c_batch(m.qm, m.pm, m.ref, m.qdotm, S.z) if self.shared_law
                  else self._pi_c(m))
        m.u_lhs = lhs_input(m.pi_c, ph.actuation, bounds=self._u_range)
        m.u_star = self.oracle(m.pi_c, m.qdotm)
        return m

    def _pi_c(self, m: Period) -> np.ndarray:
        """Pi_c of every row from its own law (one batched call per law in use), when the rows'
        laws differ."""
        laws, z = self.state.laws, self.state.z
        out = np.empty_like(m.qm)
        groups: dict[int, list] = {}
        for i, law in enumerate(laws):
            groups.setdefault(id(law), [law, []])[1].append(i)
        for law, rows in groups.values():
            r = np.array(rows)
            ref = Reference(m.ref.q[r], m.ref.qdot[r], m.ref.qddot[r])
            out[r] = law.pi_c_batch(m.qm[r], m.pm[r], ref, m.qdotm[r], z[r])
        return out

    # --- what a step returns -------------------------------------------------------------------
    def _observation(self, m: Period) -> np.ndarray:
        cfg = self.cfg
        if cfg.method == "e2e":
            parts = (m.qm, m.pm, m.x_d)
            if self.task.tracking:
                parts += (m.ref.qdot, m.ref.qddot)
        else:
            pi_c = m.pi_c if cfg.all_actuated else m.pi_c[:, cfg.actuated]
            parts = (m.qm, m.pm, m.x_d, pi_c) if cfg.obs_target else (m.qm, m.pm, pi_c)
        if self._hooks["obs"]:
            parts += tuple(hook(self) for hook in self._hooks["obs"])
        return np.concatenate(parts, axis=1, dtype=np.float32)

    def as_action(self, u: np.ndarray, m: Period | None = None) -> np.ndarray:
        """Inputs u (inside the actuator's ctrlrange) as actions of the policy."""
        cfg = self.cfg
        if cfg.method == "residual":
            u = u - (m or self.state.now).u_lhs
        elif cfg.action_is_ctrlrange:
            return u.astype(np.float32)
        return np.minimum(np.maximum(u, cfg.a_low), cfg.a_high).astype(np.float32)

    def _info(self, m: Period, *, u, pi, e_pi, terms, violation, cost, diverged, pi_c, u_star):
        N = self.N
        if self._plain_actions:  # the inputs are the actions
            u_lhs, u_oracle = m.u_lhs.astype(np.float32), m.u_star.astype(np.float32)
        else:
            u_lhs, u_oracle = self.as_action(m.u_lhs, m), self.as_action(m.u_star, m)
        info = {
            "x": np.concatenate((m.q, m.p), axis=1), "x_d": m.x_d,
            "e_q": m.e_q, "pi": pi, "u": u, "reward_terms": terms,
            "H": (m.qdot * m.p).dot(self._halves) + self.ph.potential_batch(m.q),
            "constraint_violation": violation, "soft_violation": violation > self._no_rows,
            "diverged": diverged, "qpos": m.q, "qvel": m.qdot,
            "time": self.state.steps * self._Ts_rows, "next_pi_c": m.pi_c.copy(),
            "next_u_lhs": u_lhs, "next_u_oracle": u_oracle,
            "unattainable_e_pi": (np.where(diverged, 0.0, np.linalg.norm(e_pi[:, self.unactuated], axis=1))
                                  if self.unactuated.size else np.zeros(N)),
            "pi_c": pi_c, "e_pi": e_pi, "u_oracle": u_star, "stale_state": diverged, "cost": cost,
        }
        for hook in self._hooks["info"]:
            hook(self, info)
        return info


def _sum(arrays):
    """The sum of (N,) arrays, in order (the first one not added to a zero)."""
    it = iter(arrays)
    total = next(it)
    for x in it:
        total = total + x
    return total


def _masked(mask: np.ndarray, v):
    """``v`` (N, ...) with the rows outside ``mask`` zeroed; a dict of such arrays entry by
    entry (an info group such as ``energy``)."""
    if isinstance(v, dict):
        return {k: _masked(mask, x) for k, x in v.items()}
    return np.where(mask.reshape((len(mask),) + (1,) * (v.ndim - 1)), v, 0).astype(v.dtype)


def row_info(info: dict, i: int, *, kind: str, fell: bool = False, step_info=()) -> dict:
    """Row i of a batched info as the single env's info: per-row scalars as Python numbers
    (``cost`` a numpy float64), array rows as arrays, and only the reward terms that apply;
    ``kind``: reset | step | diverged (a reset and a diverged step carry no ``step_info``);
    ``fell``: the step ended in a fall (its ``fall`` term applies)."""
    key = (kind, step_info, tuple(info))
    plan = _PLANS.get(key)
    if plan is None:
        if len(_PLANS) > 1024:
            _PLANS.clear()
        plan = _PLANS[key] = _plan(info, kind, frozenset(step_info))
    rows, items, terms, groups = plan
    out = {}
    for k in rows:
        out[k] = info[k][i]
    for k in items:
        out[k] = info[k].item(i)
    if terms:
        v = info["reward_terms"]
        if kind == "diverged":
            out["reward_terms"] = {"diverged": v["diverged"].item(i)}
        else:
            out["reward_terms"] = row_terms = {t: x.item(i) for t, x in v.items()}
            row_terms.pop("diverged", None)
            if not fell:
                row_terms.pop("fall", None)
    for k in groups:  # info groups of per-row scalars (``energy``)
        out[k] = {t: x.item(i) for t, x in info[k].items()}
    if kind == "diverged":
        out["unattainable_e_pi"] = 0.0
    return out


#: row_info's plans by (kind, step_info, the info's keys): an info's layout is fixed by its
#: keys (each key is always the same kind of entry)
_PLANS: dict = {}


def _plan(info: dict, kind: str, step_info: frozenset) -> tuple:
    """How :func:`row_info` takes a ``kind`` row: (the keys whose row is an array, the keys
    whose row is a number, whether the reward terms are there, the keys of info groups), the
    keys a ``kind`` row leaves out skipped."""
    skip = {"reset": step_info | {"e_pi", "stale_state"}, "step": {"stale_state"}}.get(kind, step_info)
    rows, items, groups = [], [], []
    for k, v in info.items():
        if k in skip or k == "reward_terms":
            continue
        if isinstance(v, dict):
            groups.append(k)
        elif v.ndim == 1 and k != "cost":  # cost stays a numpy float64
            items.append(k)
        else:
            rows.append(k)
    return tuple(rows), tuple(items), "reward_terms" in info, tuple(groups)
