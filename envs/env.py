"""The Gymnasium environment: plant + task + the dacph LHS law, for DAC, E2E and residual RL.

Per step (control period Ts, zero-order hold):
  1. the action becomes the command u (``residual``: u = B^+ Pi_c + du), clipped to the range;
  2. the plant applies it (actuator lag, saturation) and MuJoCo's forward dynamics give qddot;
     the measured port is Pi_p = RNEA(q, qdot, qddot) = B u + tau_f at the start of the period
     (the instantaneous port, not the period average);
  3. MuJoCo integrates Ts; the LHS integrator advances; reward and termination on the new state.
The LHS never reads the plant's friction; only the oracle u* (reported in info) does.
"""
from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np

from dacph import (PAPER_GAINS, PAPER_K_I, ComputedTorqueLHS, Friction, LQRLHS, MechanicalPH,
                   MomentumLHS, OracleMap, lhs_input)
from dacph.lhs import momentum_lqr_gains

from .models import CHAIN_DAMPING, model_path
from .plant import MujocoPlant
from .tasks import ArmTask, CartPoleTask, PendulumTask

METHODS = ("dac", "e2e", "residual")
#: the cart-pole LQR's weight on the integral of the cart's position error (integrator=True)
CARTPOLE_INTEGRAL_WEIGHT = 10.0
#: the residual's range du in +-RESIDUAL_SCALE x the input's half range (keyword residual_scale)
RESIDUAL_SCALE = 1.0
LHS_LAWS = ("momentum", "computed_torque")
SYSTEMS = ("pendulum", "cartpole", "arm2", "chain")
RANDOMIZABLE = ("viscous", "coulomb", "armature", "gear_error", "actuator_lag", "bias")

#: per-system defaults: (lhs law, control period s, episode length s). The pendulum is the
#: paper's (Ts 0.05 s, 10 s). The arms need a shorter period: at 50 ms the zero-order hold
#: destabilizes the light distal links under either law (measured), so they run at 10 ms with
#: the computed-torque law (the momentum law with scalar gains saturates on chains).
_DEFAULT_TIMING = {"pendulum": ("momentum", 0.05, 10.0), "cartpole": ("momentum", 0.02, 10.0),
                   "arm2": ("computed_torque", 0.01, 5.0), "chain": ("computed_torque", 0.01, 5.0)}
#: generic gains of each fully actuated law, used when a system runs a law other than its default
_LAW_GAINS = {"momentum": (-4.0, -4.0), "computed_torque": (-16.0, -8.0)}
_DEFAULT_FRICTION = {"pendulum": Friction(viscous=0.1), "cartpole": Friction(viscous=(0.1, 0.01)),
                     "arm2": Friction(viscous=0.1), "chain": Friction(viscous=CHAIN_DAMPING)}
_DEFAULT_GAINS = {"pendulum": PAPER_GAINS, "arm2": (-16.0, -8.0), "chain": (-16.0, -8.0),
                  "cartpole": ((10.0, 50.0, 1.0, 1.0), 0.1)}


#: (model file, limited dofs, hard limit, input range) -> the largest holding effort |u|^2
_HOLDING_EFFORT: dict[tuple, float] = {}


def _friction(system: str, friction) -> Friction:
    base = _DEFAULT_FRICTION[system]
    if friction is None:
        return base
    if isinstance(friction, Friction):
        return friction
    if isinstance(friction, dict):
        merged = {**{k: getattr(base, k) for k in base.__dataclass_fields__}, **friction}
        return Friction.from_dict(merged)
    raise ValueError(f"friction must be a dacph.Friction or a dict, got {type(friction).__name__}")


#: a shield QP's slack above this (rad/s^2) means the input box could not meet a barrier
SHIELD_SLACK_TOL = 1e-3
#: the shield's defaults: HOCBF class-K gains (a1, a2) in 1/s and the margin in rad/s^2
#: (zero hard violations over 50 episodes of uniformly random inputs on the pendulum and arm2)
SHIELD_GAINS, SHIELD_MARGIN = (2.0, 2.0), 0.5


def _number(name: str, value, *, positive: bool = True, optional: bool = False):
    """``value`` as a float: a real number (not a bool), finite, > 0 (or >= 0 unless
    ``positive``); a ValueError naming the keyword otherwise."""
    if optional and value is None:
        return None
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok:
        v = float(value)
        ok = math.isfinite(v) and (v > 0 if positive else v >= 0)
    if not ok:
        raise ValueError(f"{name} must be a finite number {'> 0' if positive else '>= 0'}, got "
                         f"{value!r}")
    return v


def _target_range(value):
    """The arms' ``target_range``: r > 0 (targets uniform in [-r, r] per joint) or a pair
    (lo, hi), 0 <= lo < hi (|q_d| uniform in [lo, hi], random sign: targets outside training's)."""
    if _is_pair(value):
        lo = _number("target_range[0]", value[0], positive=False)
        hi = _number("target_range[1]", value[1])
        if not lo < hi:
            raise ValueError(f"target_range (lo, hi) needs lo < hi, got {value!r}")
        return (lo, hi)
    return _number("target_range", value)


def _is_pair(value) -> bool:
    """A sequence of two items (not a string)."""
    return not isinstance(value, (str, bytes)) and hasattr(value, "__len__") and len(value) == 2


#: keywords that apply to some systems only: (the systems, how a message names them)
_APPLIES = {"n_links": (("chain",), "the generated chain (ArmN) only"),
            "task": (("arm2", "chain"), "the arms (arm2, chain) only"),
            "target_range": (("arm2", "chain"), "the arms (arm2, chain) only"),
            "lhs": (("pendulum", "arm2", "chain"),
                    "the fully actuated systems only; the cart-pole's LHS is its LQR (set its "
                    "weights with gains=(Q, R))")}


def _refuse_inapplicable(system: str, **given) -> None:
    """Keywords that mean nothing on ``system`` are refused with a ValueError that names them,
    never ignored."""
    bad = [k for k, v in given.items() if v is not None and system not in _APPLIES[k][0]]
    if bad:
        raise ValueError(f"{', '.join(f'{k}={given[k]!r}' for k in bad)} does not apply to the "
                         f"{system}: " + "; ".join(f"{k} applies to {_APPLIES[k][1]}" for k in bad))


class DACEnv(gym.Env):
    """DAC-pH benchmark environment (see the module docstring for the step semantics).

    Keywords (all typed, all validated):
      system: pendulum | cartpole | arm2 | chain (n_links 2..10)
      method: dac (obs (x, Pi_c actuated), action u) | e2e (obs (x, x_d[, xdot_d]), action u)
              | residual (obs as dac, action du, u = B^+ Pi_c + du)
      gains: (K21, K22) for the momentum law or (Kp, Kd) for computed torque (scalars, diagonals
             or matrices); cart-pole: (Q diagonal, R) of the LQR. Unstable gains raise ValueError.
             'lqr' (momentum law): full matrices from the discrete LQR of the linearized loop
             under the task's evaluation-cost weights (``dacph.lhs.momentum_lqr_gains``).
      lhs: momentum (the paper's) | computed_torque (fully actuated systems)
      integrator: False | True (the paper's K_I, kron'ed to n dofs; with gains='lqr' the same
             LQR's integral gain on e_q; on the cart-pole its LQR augmented with the integral
             of the cart's position error) | an explicit K_I matrix
      reward: state (the paper's) | port (-w |Pi - Pi_c|^2) | both | tolerance (bounded, in
              (0, 1]) | tolerance_effort (the state part bounded, minus w_u |u|^2) | alive (1 - the state
              cost); reward_weights (q, p, u, c[, port])
      control_period (s), episode_seconds (s), fall: terminate | none, fall_limit (rad; the
             cart-pole: (cart m, pole rad)), tolerance_margin (the state cost at which the
             tolerance reward is 0.1), tolerance_sigmoid (its shape, dm_control's: gaussian,
             reciprocal, linear, ...)
      info["cost"]: the step's evaluation cost (the task's own, whatever the reward; a fall adds
             the boundary cost of every remaining step)
      friction: dacph.Friction or dict of its fields (merged onto the system's default)
      friction_scale: multiplies viscous and Coulomb friction (out-of-distribution evaluation)
      residual_scale: method residual only, du within +- this fraction of the half range
      randomize: {field: (low, high)} for fields in RANDOMIZABLE, drawn per episode
      task (arms): reach | track; target_range (arms): r or (lo, hi), see envs.KEYWORDS
      obs_noise, torque_noise, delay, impulse: evaluation disturbances (envs.KEYWORDS); the
             controller sees the noisy measurement, the cost and the port the true state. The
             vector env runs them too, each row drawing from its own generator as this env does.
      observe, excitation, pe_weight, mass_scale, adaptive, gain_schedule, shield: the
             single env only; ``single_env_features`` names those in use.
    """

    metadata = {"render_modes": []}

    def __init__(self, system: str = "pendulum", *, method: str = "dac", n_links: int | None = None,
                 task: str | None = None, gains=None, lhs: str | None = None, integrator=False,
                 reward: str = "state", reward_weights=None, control_period: float | None = None,
                 episode_seconds: float | None = None, fall: str | None = None,
                 fall_limit=None, tolerance_margin: float | None = None,
                 tolerance_sigmoid: str | None = None, friction=None,
                 friction_scale: float = 1.0, randomize: dict | None = None,
                 residual_scale: float | None = None, shield: str | None = None,
                 shield_limit=None, shield_gains=None, shield_margin: float | None = None,
                 obs_noise=None, torque_noise=None, delay: int | None = None, impulse=None,
                 target_range=None, observe: str | None = None, observer_pole: float | None = None,
                 excitation=None, pe_weight: float | None = None, pe_window: float | None = None,
                 mass_scale=None, adaptive: bool = False, adaptation_gain: float | None = None,
                 gain_schedule=None, switch_penalty: float | None = None):
        if system not in SYSTEMS:
            raise ValueError(f"unknown system {system!r}; accepted: {SYSTEMS}")
        _refuse_inapplicable(system, n_links=n_links, task=task, lhs=lhs,
                             target_range=target_range)
        task = "reach" if task is None else task
        law0, period0, seconds0 = _DEFAULT_TIMING[system]
        lhs = law0 if lhs is None else lhs
        control_period = period0 if control_period is None else _number("control_period", control_period)
        episode_seconds = seconds0 if episode_seconds is None else _number("episode_seconds", episode_seconds)
        friction_scale = _number("friction_scale", friction_scale, positive=False)
        tolerance_margin = _number("tolerance_margin", tolerance_margin, optional=True)
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; accepted: {METHODS}")
        if lhs not in LHS_LAWS:
            raise ValueError(f"unknown lhs law {lhs!r}; accepted: {LHS_LAWS}")
        if not episode_seconds > 0:
            raise ValueError(f"episode_seconds must be > 0, got {episode_seconds!r}")
        self.system, self.method = system, method
        path = self._model_path = model_path(system, n_links=n_links)
        self.ph = MechanicalPH.from_mjcf(path)
        n = self.n = self.ph.n
        self.base_friction = _friction(system, friction).scaled(float(friction_scale))
        self.friction_scale = float(friction_scale)
        self.randomize = dict(randomize or {})
        for key, rng_ in self.randomize.items():
            if key not in RANDOMIZABLE:
                raise ValueError(f"cannot randomize {key!r}; accepted: {RANDOMIZABLE}")
            lo, hi = rng_
            if not lo <= hi:
                raise ValueError(f"randomize[{key!r}] needs low <= high, got {rng_!r}")
        self.plant = MujocoPlant(path, control_period=control_period, friction=self.base_friction)
        self.mj_model = self.plant.model
        self.control_period = self.plant.control_period
        self.max_steps = int(round(episode_seconds / self.control_period))

        kw = dict(reward=reward, weights=reward_weights)
        for key, value in (("fall", fall), ("fall_limit", fall_limit),
                           ("tolerance_margin", tolerance_margin),
                           ("tolerance_sigmoid", tolerance_sigmoid)):
            if value is not None:
                kw[key] = value
        if system != "cartpole" and fall_limit is not None and np.ndim(fall_limit) != 0:
            raise ValueError(f"fall_limit must be one angle in rad on the {system}, got {fall_limit!r}")
        if system == "pendulum":
            self.task = PendulumTask(**kw)
        elif system == "cartpole":
            self.task = CartPoleTask(**kw)
        else:
            if target_range is not None:
                kw["target_range"] = _target_range(target_range)
            self.task = ArmTask(n, task=task, **kw)
        self.task.set_holding_effort(self._holding_effort())
        self._make_mismatch(mass_scale, adaptive, adaptation_gain)
        self.lhs = self._make_lhs(system, gains, lhs, integrator, ph=self._lhs_ph)
        self._make_schedule(gain_schedule, switch_penalty, gains=gains, law=lhs,
                            integrator=integrator)
        self.shield = self._make_shield(shield, shield_limit, shield_gains, shield_margin)
        self.actuated = self.ph.actuation.actuated_dofs
        self.B_pinv = self.ph.actuation.B_pinv
        self.unactuated = np.setdiff1d(np.arange(n), self.actuated)

        lo, hi = self.plant.u_low.astype(np.float32), self.plant.u_high.astype(np.float32)
        if residual_scale is not None and method != "residual":
            raise ValueError(f"residual_scale applies to method 'residual' only, got method "
                             f"{method!r}")
        self.residual_scale = RESIDUAL_SCALE if residual_scale is None else residual_scale
        if (isinstance(self.residual_scale, bool)
                or not (isinstance(self.residual_scale, (int, float)) and 0 < self.residual_scale <= 1)):
            raise ValueError(f"residual_scale must be a number in (0, 1], got {residual_scale!r}")
        if method == "residual":
            half = (hi - lo) / 2 * float(self.residual_scale)
            self.action_space = gym.spaces.Box(-half, half, dtype=np.float32)
        else:
            self.action_space = gym.spaces.Box(lo, hi, dtype=np.float32)
        #: dac and residual also observe the target x_d where it varies (the arms' random targets
        #: and references): their reward depends on e = x - x_d, which (x, Pi_c) carries only
        #: through the inverse of the LHS law
        self._obs_target = method != "e2e" and self.task.TARGET_VARIES
        obs_dim = 2 * n + (len(self.actuated) + (2 * n if self._obs_target else 0)
                           if method != "e2e" else 2 * n * (2 if self.task.tracking else 1))
        if self._laws is not None:  # the active design, in [-1, 1]
            obs_dim += 1
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        # the step's hot path reads these instead of the spaces (float64 bounds, flags); they
        # are the input's part of the action (without a gain schedule's pick)
        self._a_shape = self.action_space.shape
        self._a_low = self.action_space.low.astype(float)
        self._a_high = self.action_space.high.astype(float)
        if self._laws is not None:  # one more action: the pick of the next period's design
            self.action_space = gym.spaces.Box(
                np.append(self.action_space.low, -1.0).astype(np.float32),
                np.append(self.action_space.high, 1.0).astype(np.float32), dtype=np.float32)
        self._all_actuated = len(self.actuated) == n
        act = self.ph.actuation
        self._action_is_ctrlrange = bool(np.array_equal(self._a_low, act.u_low.astype(np.float32))
                                         and np.array_equal(self._a_high, act.u_high.astype(np.float32)))
        self._oracle = OracleMap(self.ph.actuation, self.base_friction)
        self._integrating = getattr(self.lhs, "K_Ip", None) is not None
        self._zeros_n = np.zeros(n)
        self._zeros_n.setflags(write=False)
        self._make_disturbances(obs_noise, torque_noise, delay, impulse)
        self._make_observer(observe, observer_pole)
        self._make_excitation(excitation, pe_weight, pe_window)

    # --- construction helpers -------------------------------------------------------------
    def _holding_effort(self) -> float:
        """max |u|^2 over rest states spanning the hard-limit box, u = B^+ g(q) clipped to the
        actuator range (what holding still there takes; 0 on unactuated directions).

        A function of the model file, the box and the range only, so it is computed once per
        process for each of them (a vector env's sub-envs share it)."""
        key = (str(self._model_path), tuple(self.task.dofs), tuple(self.task.fall_limit),
               tuple(self.plant.u_low), tuple(self.plant.u_high))
        if key not in _HOLDING_EFFORT:
            Q = self.task.box_states(np.random.default_rng(0))
            U = np.clip(self.ph.gravity_batch(Q) @ self.ph.actuation.B_pinv.T,
                        self.plant.u_low, self.plant.u_high)
            _HOLDING_EFFORT[key] = float(np.max(np.einsum("ij,ij->i", U, U)))
        return _HOLDING_EFFORT[key]

    def _make_disturbances(self, obs_noise, torque_noise, delay, impulse) -> None:
        """The evaluation disturbances (RealAIGym's robustness conditions), each validated:
        measurement noise on q and qdot, torque noise, a command delay and impulse pushes."""
        self.obs_noise = None
        if obs_noise is not None:
            pair = obs_noise if _is_pair(obs_noise) else (obs_noise, obs_noise)
            self.obs_noise = (_number("obs_noise[0] (std of q)", pair[0], positive=False),
                              _number("obs_noise[1] (std of qdot)", pair[1], positive=False))
        self.torque_noise = _number("torque_noise", torque_noise, positive=False, optional=True)
        if delay is None:
            delay = 0
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or not 0 <= delay <= 100:
            raise ValueError(f"delay must be a whole number of control periods in 0..100, got "
                             f"{delay!r}")
        self.delay = int(delay)
        self.impulse = None
        if impulse is not None:
            if not _is_pair(impulse):
                raise ValueError(f"impulse must be a pair (magnitude, interval s): a push of "
                                 f"+-magnitude on every joint for one control period every "
                                 f"interval seconds, got {impulse!r}")
            mag = _number("impulse[0] (magnitude)", impulse[0])
            every = _number("impulse[1] (interval s)", impulse[1])
            steps = int(round(every / self.control_period))
            if steps < 1:
                raise ValueError(f"impulse interval must be at least one control period "
                                 f"({self.control_period} s), got {every!r}")
            self.impulse = (mag, steps)
        #: any disturbance in use (the step's input goes through _disturb_input)
        self.disturbed = (self.obs_noise is not None or self.torque_noise is not None
                          or self.delay > 0 or self.impulse is not None)
        self._commands: list[np.ndarray] = []

    def _make_observer(self, observe, pole) -> None:
        """observe='q' (H2 Case III): the controller measures q only, and a momentum observer
        (dacph.observer) estimates p for the LHS, the policy's observation and the oracle."""
        if observe not in (None, "state", "q"):
            raise ValueError(f"unknown observe {observe!r}; accepted: 'state' (q and qdot "
                             f"measured, the default) or 'q' (q only, p from an observer)")
        self.observer = None
        if observe != "q":
            if pole is not None:
                raise ValueError("observer_pole applies with observe='q' only")
            return
        from dacph.observer import DEFAULT_POLE, MomentumObserver  # noqa: PLC0415
        self.observer = MomentumObserver(self.ph, self.control_period,
                                         pole=DEFAULT_POLE if pole is None else pole)
        self._u_held = np.zeros(self.plant.nu)

    def _make_excitation(self, excitation, pe_weight, pe_window) -> None:
        """H4's persistent excitation: delta_u added to the input (before the shield) and the
        R^PE reward term (envs.excitation); training aids, stripped at evaluation."""
        from envs.excitation import Excitation, PEReward  # noqa: PLC0415

        self.excitation = self.pe_reward = None
        if excitation is not None:
            self.excitation = Excitation(excitation, n_inputs=self.plant.nu,
                                         control_period=self.control_period)
        if pe_weight is not None:
            self.pe_reward = PEReward(self.ph, weight=pe_weight, window=pe_window,
                                      control_period=self.control_period)
        elif pe_window is not None:
            raise ValueError("pe_window applies with pe_weight only")

    def _make_shield(self, shield, limit, gains, margin):
        """The CBF-QP safety filter (dacph.shield) or None; its keywords are refused without it."""
        if shield is None:
            given = [k for k, v in (("shield_limit", limit), ("shield_gains", gains),
                                    ("shield_margin", margin)) if v is not None]
            if given:
                raise ValueError(f"{', '.join(given)} appl{'ies' if len(given) == 1 else 'y'} "
                                 f"with shield='cbf' only")
            return None
        gains = SHIELD_GAINS if gains is None else gains
        margin = SHIELD_MARGIN if margin is None else margin
        if shield != "cbf":
            raise ValueError(f"unknown shield {shield!r}; accepted: 'cbf' (or None)")
        if self.system == "cartpole":
            raise ValueError("shield='cbf' needs a fully actuated system (pendulum, arm2, "
                             "chain); the cart-pole's pole has no input of its own")
        if not _is_pair(gains):
            raise ValueError(f"shield_gains must be a pair (a1, a2) of numbers > 0, got {gains!r}")
        limit = self.task.soft_limit if limit is None else limit  # default: the soft limit
        try:
            limit = np.asarray(limit, float)
        except (TypeError, ValueError):
            raise ValueError(f"shield_limit must be rad, a scalar or one per joint, got "
                             f"{limit!r}") from None
        if limit.ndim and limit.shape != (self.n,):
            raise ValueError(f"shield_limit must be a scalar or {self.n} numbers, got {limit!r}")
        from dacph.shield import CBFShield  # noqa: PLC0415 (proxsuite only when shielding)
        return CBFShield(self.ph, limit, a1=_number("shield_gains[0]", gains[0]),
                         a2=_number("shield_gains[1]", gains[1]),
                         margin=_number("shield_margin", margin, positive=False),
                         u_low=self.plant.u_low, u_high=self.plant.u_high)

    def _make_schedule(self, schedule, penalty, *, gains, law, integrator) -> None:
        """Gain scheduling pi_K (#13): the agent's action gains one component that picks the
        next period's LHS design from ``schedule`` (a list of gain pairs, each checked Hurwitz
        like ``gains``; the pick's range [-1, 1] is cut into equal bins), and the reward a
        ``switch`` term of -switch_penalty (default 0.1) per change of design. Episodes start
        on the first design; the lhs and oracle references run on it fixed."""
        self._laws = None
        if schedule is None:
            if penalty is not None:
                raise ValueError("switch_penalty applies with gain_schedule only")
            return
        if self.method not in ("dac", "residual"):
            raise ValueError(f"gain_schedule applies to methods dac and residual (their input "
                             f"follows Pi_c), got method {self.method!r}")
        if self.system == "cartpole":
            raise ValueError("gain_schedule applies to the momentum and computed-torque laws, "
                             "not the cart-pole's LQR")
        if gains is not None:
            raise ValueError("give the designs in gain_schedule (its first is the starting one), "
                             "not gains as well")
        if integrator not in (False, None, "off"):
            raise ValueError("gain_schedule runs without the integrator (each design would need "
                             "its own integrator state)")
        if not isinstance(schedule, (list, tuple)) or not 2 <= len(schedule) <= 8:
            raise ValueError(f"gain_schedule must be a list of 2 to 8 gain pairs, got {schedule!r}")
        laws = []
        for i, g in enumerate(schedule):
            try:
                laws.append(self._make_lhs(self.system, g, law, False, ph=self._lhs_ph))
            except ValueError as e:
                raise ValueError(f"gain_schedule[{i}]: {e}") from None
        self._laws, self._designs = laws, [tuple(g) for g in schedule]
        self.switch_penalty = _number("switch_penalty", 0.1 if penalty is None else penalty,
                                      positive=False)
        self.lhs, self.gains, self._active = laws[0], self._designs[0], 0

    @property
    def single_env_features(self) -> list[str]:
        """The keywords in use that only the single env runs: the vector env refuses them, and
        evaluation under them runs one episode after another."""
        on = {"shield='cbf'": self.shield is not None, "observe='q'": self.observer is not None,
              "excitation": self.excitation is not None, "pe_weight": self.pe_reward is not None,
              "mass_scale": self.mass_scale is not None, "adaptive=True": self.adapter is not None,
              "gain_schedule": self._laws is not None}
        return [k for k, v in on.items() if v]

    def _pick(self, a_k: float) -> int:
        """The design that the schedule's action component ``a_k`` in [-1, 1] picks."""
        d = len(self._laws)
        return int(min(d - 1, max(0, np.floor((min(max(a_k, -1.0), 1.0) + 1.0) / 2.0 * d))))

    def _make_mismatch(self, mass_scale, adaptive, gain) -> None:
        """H2 Case II: ``mass_scale`` makes the plant's bodies heavier or lighter than the
        controller's model (mass and inertia x the scale; one number or one per body), and
        ``adaptive`` gives the LHS a model of its own whose body scales follow the Lyapunov
        estimate of dacph.adaptive.ScaleEstimator, updated every period from the measured q,
        qdot, qddot and the input the controller commanded."""
        self._lhs_ph, self.adapter, self.mass_scale = self.ph, None, None
        if mass_scale is not None:
            bodies = self.plant.model.nbody - 1
            try:
                scale = np.broadcast_to(np.asarray(mass_scale, float), (bodies,)).copy()
            except (TypeError, ValueError):
                scale = None
            if (scale is None or isinstance(mass_scale, bool) or not np.isfinite(scale).all()
                    or (scale <= 0).any()):
                raise ValueError(f"mass_scale must be finite numbers > 0, one or {bodies} (one "
                                 f"per body), got {mass_scale!r}")
            self.plant.model.body_mass[1:] *= scale
            self.plant.model.body_inertia[1:] *= scale[:, None]
            self.mass_scale = scale
        if not isinstance(adaptive, bool):
            raise ValueError(f"adaptive must be True or False, got {adaptive!r}")
        if not adaptive:
            if gain is not None:
                raise ValueError("adaptation_gain applies with adaptive=True only")
            return
        if self.system == "cartpole":
            raise ValueError("adaptive applies to the momentum and computed-torque LHS laws; "
                             "the cart-pole's LQR is designed once on the nominal model")
        from dacph.adaptive import ScaleEstimator  # noqa: PLC0415
        self._lhs_ph = MechanicalPH.from_mjcf(self._model_path)  # the LHS's own model
        self.adapter = ScaleEstimator(self._lhs_ph, gain=20.0 if gain is None
                                      else _number("adaptation_gain", gain))
        self._theta0 = self.adapter.theta.copy()

    def _make_lhs(self, system, gains, law, integrator, *, ph=None):
        ph = self.ph if ph is None else ph
        if isinstance(gains, str):
            gains, integrator = self._lqr_gains(system, gains, law, integrator, ph)
        if gains is None:  # the system's own gains for its default law, else the law's generic ones
            gains = _DEFAULT_GAINS[system] if law == _DEFAULT_TIMING[system][0] else _LAW_GAINS[law]
        #: the LHS design in use (``dacph generalize`` retunes from it)
        self.gains, self.lhs_law = gains, "lqr" if system == "cartpole" else law
        pair = "(Q diagonal, R) of the LQR" if system == "cartpole" else "(K21, K22) or (Kp, Kd)"
        if not _is_pair(gains):
            raise ValueError(f"gains must be a pair {pair}, got {gains!r}")
        try:
            finite = all(np.isfinite(np.asarray(g, float)).all() for g in gains)
        except (TypeError, ValueError):
            finite = False
        if not finite:
            raise ValueError(f"gains must be a pair {pair} of finite numbers (scalars, diagonals "
                             f"or matrices), got {gains!r}")
        if system == "cartpole":
            Q, R = gains
            if integrator in (False, None, "off"):
                integral = None
            elif integrator is True:  # the integral of the cart's position error
                integral = [CARTPOLE_INTEGRAL_WEIGHT, 0.0]
            else:
                raise ValueError(f"integrator on the cart-pole's LQR must be True or False "
                                 f"(True: the LQR augmented with the integral of the cart's "
                                 f"position error), got {integrator!r}")
            return LQRLHS(ph, np.diag(np.broadcast_to(np.asarray(Q, float), (2 * self.n,))), R,
                          integral=integral)
        if law == "computed_torque":
            if integrator not in (False, None):
                raise ValueError("integrator is only available with lhs='momentum'")
            return ComputedTorqueLHS(ph, *gains)
        if integrator is True or integrator == "paper":
            K_I = np.kron(PAPER_K_I, np.eye(self.n))
        elif integrator in (False, None, "off"):
            K_I = None
        else:
            K_I = np.asarray(integrator, float)
        return MomentumLHS(ph, *gains, K_I=K_I)

    def _lqr_gains(self, system, gains, law, integrator, ph):
        """gains='lqr': the momentum law's (K21, K22) from the discrete LQR of its linearized
        loop under the task's own evaluation-cost weights (``dacph.lhs.momentum_lqr_gains``);
        with integrator=True its K_I from the same design (the integral of e_q weighted 1)."""
        if gains != "lqr":
            raise ValueError(f"gains must be a pair of gains or 'lqr', got {gains!r}")
        if system == "cartpole" or law != "momentum":
            raise ValueError(f"gains='lqr' designs the momentum law's gains (lhs='momentum' on "
                             f"a fully actuated system), got lhs={law!r} on the {system}")
        W = self.task.W
        K21, K22, K_I = momentum_lqr_gains(
            ph, control_period=self.control_period, q_weight=W.q, p_weight=W.p, u_weight=W.u,
            z_weight=1.0 if integrator is True else None)
        return (K21.tolist(), K22.tolist()), (K_I.tolist() if integrator is True else integrator)

    # --- gymnasium API --------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        friction = self.base_friction
        for key, (lo, hi) in sorted(self.randomize.items()):
            friction = replace(friction, **{key: float(rng.uniform(lo, hi))})
        if friction is not self.plant.friction:
            self.plant.set_friction(friction)
        if friction is not self._oracle.friction:
            self._oracle = OracleMap(self.ph.actuation, friction)
        self.friction = friction
        self.task.new_episode(rng)
        qpos, qvel = self.task.initial_state(rng)
        options = options or {}
        unknown = set(options) - {"qpos", "qvel"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; accepted: ['qpos', 'qvel']")
        qpos, qvel = (self._state_option(options, k, v) for k, v in (("qpos", qpos), ("qvel", qvel)))
        self.plant.reset(qpos, qvel)
        if self._laws is not None:  # every episode starts on the first design
            self._active, self.lhs = 0, self._laws[0]
        self.lhs.reset()
        self._commands = [np.zeros(self.plant.nu) for _ in range(self.delay)]  # the delay line
        self.steps = 0
        if self.observer is not None:
            self._u_held = np.zeros(self.plant.nu)
        if self.adapter is not None:  # every episode starts from the nominal model
            self.adapter.theta = self._theta0.copy()
            self._lhs_ph.set_body_scales(self.adapter.scales)
        if self.excitation is not None:
            self.excitation.new_episode(self.np_random)
        if self.pe_reward is not None:
            self.pe_reward.reset()
        self._update_targets()
        info = self._info(u=np.zeros(self.ph.B.shape[1]), pi=np.zeros(self.n), reward_terms={},
                          diverged=False, violation=self.task.constraint(self._q))
        info["cost"] = np.float64(0.0)
        info["pi_c"], info["u_oracle"] = self._pi_c.copy(), self._u_star.copy()
        return self._obs(), info

    def _state_option(self, options: dict, key: str, default: np.ndarray) -> np.ndarray:
        """reset's ``qpos`` / ``qvel``: n finite numbers, or a ValueError naming the option."""
        if key not in options:
            return default
        try:
            v = np.asarray(options[key], float)
        except (TypeError, ValueError):
            v = None
        if v is None or v.size != self.n or not np.isfinite(v).all():
            raise ValueError(f"reset option {key} must be {self.n} finite number(s) (one per "
                             f"joint of the {self.system}), got {options[key]!r}")
        return v.reshape(self.n)

    def step(self, action):
        # The hot path: arrays made here are new and never written again, so each step's info
        # holds them without copies; no array is shared between two infos (gymnasium's rule).
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"action must be an array of numbers, got {action!r}") from None
        pick = None
        if self._laws is not None:  # the last component picks the next period's design
            if a.size != self.action_space.shape[0] or not np.isfinite(a).all():
                raise ValueError(f"action must hold {self.action_space.shape[0]} finite numbers "
                                 f"(the input, then the gain schedule's pick in [-1, 1]), got "
                                 f"{action!r}")
            a = a.reshape(-1)
            pick, a = self._pick(float(a[-1])), a[:-1]
        if a.shape != self._a_shape:
            if a.size != self.action_space.shape[0]:
                raise ValueError(f"action must hold {self.action_space.shape[0]} number(s), got "
                                 f"shape {a.shape}; accepted: a float array in "
                                 f"[{self.action_space.low}, {self.action_space.high}]")
            a = a.reshape(self._a_shape)
        if not math.isfinite(a @ a) and not np.isfinite(a).all():  # a @ a is the cheap test
            raise ValueError(f"action must be finite, got {a}; accepted: a float array in "
                             f"[{self.action_space.low}, {self.action_space.high}]")
        if self.method == "residual":
            u_cmd = self._u_lhs + np.minimum(np.maximum(a, self._a_low), self._a_high)
        else:  # the action space is the plant's range: the plant's own clip is the only one
            u_cmd = a
        delta_u = None
        if self.excitation is not None:  # the paper's delta_u on the RL input (H4)
            delta_u = self.excitation(self.steps)
            u_cmd = u_cmd + delta_u
        # what the controller measures (the true state unless obs_noise is set)
        q, qdot, p, ref = self._qm, self._qdotm, self._pm, self._ref
        pi_c, u_star = self._pi_c, self._u_star
        shielded = None
        if self.shield is not None:
            shielded = self.shield.filter(q, qdot, u_cmd)
            u_cmd = shielded.u
        pushed = False
        u_known = None  # what the controller knows it applies: its own command, clipped
        if self.observer is not None or self.adapter is not None:
            u_known = np.minimum(np.maximum(u_cmd, self.plant.u_low), self.plant.u_high)
            self._u_held = u_known
        if self.disturbed:
            u_cmd, pushed = self._disturb_input(u_cmd)
        u = self.plant.apply(u_cmd)
        pi = self.ph.measured_port(self._q, self._qdot, self.plant.qacc_view)  # the true port
        r_pe = (None if self.pe_reward is None  # R^PE on the measured state, this period's qddot
                else self.pe_reward(q, qdot, self.plant.qacc_view))
        if self.adapter is not None:  # adapt the LHS's model on this period's balance
            self.adapter.update(q, qdot, self.plant.qacc_view, u_known, self.control_period)
            self._lhs_ph.set_body_scales(np.maximum(self.adapter.scales, 0.05))
        e_pi = pi - pi_c
        if self._integrating:
            self.lhs.advance(q, p, ref, self.control_period)
        ok = self.plant.advance()
        if pushed:
            self.plant.push(None)
        self.steps += 1
        remaining = self.max_steps - self.steps
        task = self.task
        if not ok:  # diverged: end the episode, keep the last finite observation
            obs_before = self._obs()
            terms = {"diverged": -task.fall_charge() * (remaining + 1)}
            info = self._info(u=u, pi=pi, reward_terms=terms, diverged=True, stale=True,
                              violation=task.constraint(self._q))
            info.update(pi_c=pi_c, e_pi=e_pi, u_oracle=u_star,
                        cost=np.float64(task.boundary_cost() * (remaining + 1)))
            return obs_before, float(sum(terms.values())), True, False, info
        switched = False
        if pick is not None:  # the next period's Pi_c comes from the picked design
            switched, self._active = pick != self._active, pick
            self.lhs = self._laws[pick]
        self._update_targets()
        violation, terminated = task.assess(self._q)
        terms = task.reward_terms(e_q=self._e_q, e_p=self._e_p, u=u, q=self._q, e_pi=e_pi,
                                  constraint=violation)
        if r_pe is not None:
            terms["pe"] = r_pe
        if pick is not None:
            terms["switch"] = -self.switch_penalty * float(switched)
        cost = task.step_cost(e_q=self._e_q, e_p=self._e_p, u=u, constraint=violation)
        if terminated:
            terms["fall"] = -task.fall_charge() * remaining
            cost += task.boundary_cost() * remaining
        reward = float(sum(terms.values()))
        info = self._info(u=u, pi=pi, reward_terms=terms, diverged=False, violation=violation)
        if shielded is not None:
            info["shield_intervened"] = shielded.intervened
            info["shield_infeasible"] = shielded.slack > SHIELD_SLACK_TOL
            info["shield_solve_time_s"] = shielded.solve_time_s
            info["shield_violation"] = bool((np.abs(self._q[self.shield.dofs])
                                             > self.shield.limit).any())
        if delta_u is not None:
            info["excitation"] = delta_u
        info["cost"] = np.float64(cost)  # a numpy scalar: TorchRL's info reader needs a dtype
        info["pi_c"], info["e_pi"], info["u_oracle"] = pi_c, e_pi, u_star
        if not self._all_actuated:
            info["unattainable_e_pi"] = float(np.linalg.norm(e_pi[self.unactuated]))
        return self._obs(), reward, terminated, self.steps >= self.max_steps and not terminated, info

    # --- internals --------------------------------------------------------------------------
    def _disturb_input(self, u_cmd: np.ndarray) -> tuple[np.ndarray, bool]:
        """The command after the delay line and torque noise, and whether an impulse pushes
        the plant during this period (``plant.push``; the step lifts it after the period)."""
        if self.delay:
            self._commands.append(u_cmd)
            u_cmd = self._commands.pop(0)
        if self.torque_noise:
            u_cmd = u_cmd + self.np_random.normal(0.0, self.torque_noise, u_cmd.shape)
        if self.impulse is not None:
            mag, every = self.impulse
            if self.steps % every == every - 1:
                self.plant.push(mag * self.np_random.choice((-1.0, 1.0), size=self.n))
                return u_cmd, True
        return u_cmd, False

    def _update_targets(self) -> None:
        """Read the new state, the reference, Pi_c and the baseline inputs at it (Pi_c, the
        inputs and the observation from the measured state, the cost from the true one)."""
        plant = self.plant
        self._q, self._qdot = q, qdot = plant.qpos_view.copy(), plant.qvel_view.copy()
        self._p = p = self.ph.momentum(q, qdot)
        if self.obs_noise is not None:
            rng, (s_q, s_v) = self.np_random, self.obs_noise
            self._qm = qm = q + rng.normal(0.0, s_q, self.n)
            self._qdotm = qdotm = qdot + rng.normal(0.0, s_v, self.n)
            self._pm = pm = self.ph.momentum(qm, qdotm)
        else:
            self._qm, self._qdotm, self._pm = qm, qdotm, pm = q, qdot, p
        if self.observer is not None:  # q only: p (and qdot) from the momentum observer
            obs = self.observer
            qm, pm = obs.reset(qm) if self.steps == 0 else obs.update(qm, self._u_held)
            self._qm, self._pm = qm, pm
            self._qdotm = qdotm = self.ph.velocity(qm, pm)
        self._ref = ref = self.task.reference(self.steps * self.control_period)
        if ref.moving:
            self._p_d = self.ph.momentum(ref.q, ref.qdot)
            self._e_p = p - self._p_d
        else:  # a set point: p_d = 0 (read-only zeros), e_p = p
            self._p_d, self._e_p = self._zeros_n, p
        self._x_d = np.concatenate((ref.q, self._p_d))
        self._e_q = q - ref.q
        self._pi_c = pi_c = self.lhs.pi_c(qm, pm, ref, qdotm)
        self._u_lhs = lhs_input(pi_c, self.ph.actuation)
        self._u_star = self._oracle(pi_c, qdotm)

    def _obs(self) -> np.ndarray:
        if self.method == "e2e":
            parts = (self._qm, self._pm, self._x_d)
            if self.task.tracking:
                parts += (self._ref.qdot, self._ref.qddot)
            return np.concatenate(parts, dtype=np.float32)
        pi_c = self._pi_c if self._all_actuated else self._pi_c[self.actuated]
        parts = ((self._qm, self._pm, self._x_d, pi_c) if self._obs_target
                 else (self._qm, self._pm, pi_c))
        if self._laws is not None:
            parts += (np.array([2.0 * self._active / (len(self._laws) - 1) - 1.0]),)
        return np.concatenate(parts, dtype=np.float32)

    def _as_action(self, u: np.ndarray) -> np.ndarray:
        """An input u (already inside the actuator's ctrlrange) as this env's action."""
        if self.method == "residual":
            u = u - self._u_lhs
        elif self._action_is_ctrlrange:
            return u.astype(np.float32)
        return np.minimum(np.maximum(u, self._a_low), self._a_high).astype(np.float32)

    def _info(self, *, u, pi, reward_terms, diverged, violation, stale=False) -> dict:
        info = {
            "x": np.concatenate((self._q, self._p)), "x_d": self._x_d, "e_q": self._e_q,
            "pi": pi, "u": u, "reward_terms": reward_terms,
            "H": 0.5 * float(self._qdot @ self._p) + self.ph.potential(self._q),
            "constraint_violation": violation, "soft_violation": violation > 0, "diverged": diverged,
            "qpos": self._q, "qvel": self._qdot,
            "time": self.steps * self.control_period,
            "next_pi_c": self._pi_c.copy(),  # this step's pi_c is the next step's info["pi_c"]
            "next_u_lhs": self._as_action(self._u_lhs), "next_u_oracle": self._as_action(self._u_star),
            "unattainable_e_pi": 0.0,
        }
        if stale:
            info["stale_state"] = True
        if self.observer is not None:  # the observer's error against the true state
            info["p_error"] = self._pm - self._p
            info["q_error"] = self._qm - self._q
        if self.adapter is not None:
            info["theta_hat"] = self.adapter.scales.copy()
        if self._laws is not None:
            info["gain_design"] = self._active
        return info
