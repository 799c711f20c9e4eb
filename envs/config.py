"""One environment's configuration: its keywords validated and the parts every row shares.

:class:`EnvConfig` checks the core keywords (system, method, the LHS design, reward, timing,
friction, the arms' task) and builds what does not change from row to row: the Pinocchio model,
the task, the LHS law, the input range and the action and observation spaces. The optional
features are components (envs/components), each of which validates its own keywords against
this configuration. Plants are made per row (:meth:`EnvConfig.make_plant`): each has its own
friction.
"""
from __future__ import annotations

import math

import numpy as np

from dacph import (PAPER_GAINS, PAPER_K_I, ComputedTorqueLHS, Friction, LQRLHS, MechanicalPH,
                   MomentumLHS)
from dacph.lhs import momentum_lqr_gains
from dacph.swingup import EnergyPump, EnergyShapingLHS

from .models import CHAIN_DAMPING, model_path
from .plant import MujocoPlant
from .tasks import ArmTask, CartPoleSwingupTask, CartPoleTask, PendulumSwingupTask, PendulumTask

METHODS = ("dac", "e2e", "residual")
#: the cart-pole LQR's weight on the integral of the cart's position error (integrator=True)
CARTPOLE_INTEGRAL_WEIGHT = 10.0
#: the residual's range du in +-RESIDUAL_SCALE x the input's half range (keyword residual_scale)
RESIDUAL_SCALE = 1.0
LHS_LAWS = ("momentum", "computed_torque", "energy")
#: the pendulum's and the cart-pole's tasks (keyword task); the arms': tasks.ArmTask.MODES
SWING_TASKS = ("balance", "swingup")
#: the energy-shaping swing-up law's design per system (lhs="energy", dacph.swingup): the
#: pumping gain k_E and its limit (pendulum: Pi_c within +-10 N.m; cart-pole: the cart's
#: acceleration within +-10 m/s^2), the cart's (k_x, k_v), and the switch to the balancing law
#: (enter within enter_angle rad of upright with |E - E*| < enter_energy x (E* - E_hanging),
#: leave past exit_angle). Measured from hanging (offsets within +-0.2 rad), the oracle: the
#: pendulum up in 3.5 s at most (with enter 0.5 rad the hard variant's oracle stalled at the
#: 0.42 rad where its 4 N.m delivered torque holds gravity); the cart-pole with k_E 1,000 up in
#: 3.4 s with the cart within 1.3 m (k_E 300: never up in 10 s; k_x, k_v = 1, 2: the cart to
#: 1.8 m)
SWINGUP_DESIGN = {
    "pendulum": dict(k_E=0.5, limit=10.0, enter_angle=0.3, exit_angle=0.8, enter_energy=0.1),
    "cartpole": dict(k_E=1000.0, limit=10.0, cart_gains=(2.0, 3.0), enter_angle=0.3,
                     exit_angle=0.6, enter_energy=0.2),
}
#: the balancing law's gains of the energy-shaping law on the pendulum: critically damped,
#: eigenvalues -2, -2 (the paper's (-0.5, -1.5) settle in about 8 s)
ENERGY_BALANCE_GAINS = (-4.0, -4.0)
SYSTEMS = ("pendulum", "cartpole", "arm2", "chain")

#: per-system defaults: (lhs law, control period s, episode length s). The pendulum is the
#: paper's (Ts 0.05 s, 10 s). The arms need a shorter period: at 50 ms the zero-order hold
#: destabilizes the light distal links under either law (measured), so they run at 10 ms with
#: the computed-torque law (the momentum law with scalar gains saturates on chains).
DEFAULT_TIMING = {"pendulum": ("momentum", 0.05, 10.0), "cartpole": ("momentum", 0.02, 10.0),
                  "arm2": ("computed_torque", 0.01, 5.0), "chain": ("computed_torque", 0.01, 5.0)}
#: generic gains of each fully actuated law, used when a system runs a law other than its default
_LAW_GAINS = {"momentum": (-4.0, -4.0), "computed_torque": (-16.0, -8.0)}
_DEFAULT_FRICTION = {"pendulum": Friction(viscous=0.1), "cartpole": Friction(viscous=(0.1, 0.01)),
                     "arm2": Friction(viscous=0.1), "chain": Friction(viscous=CHAIN_DAMPING)}
_DEFAULT_GAINS = {"pendulum": PAPER_GAINS, "arm2": (-16.0, -8.0), "chain": (-16.0, -8.0),
                  "cartpole": ((10.0, 50.0, 1.0, 1.0), 0.1)}
#: keywords that apply to some systems only: (the systems, how a message names them)
_APPLIES = {"n_links": (("chain",), "the generated chain (ArmN) only"),
            "target_range": (("arm2", "chain"), "the arms (arm2, chain) only")}
#: (model file, limited dofs, hard limit, input range) -> the largest holding effort |u|^2
_HOLDING_EFFORT: dict[tuple, float] = {}


def number(name: str, value, *, positive: bool = True, optional: bool = False):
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


def switch(name: str, value, what: str = "") -> bool:
    """An on/off keyword: None or False is off, True on; anything else a ValueError naming it
    (``what``: what it switches, for the message)."""
    if value is None or value is False:
        return False
    if value is not True:
        raise ValueError(f"{name} must be True or False{f' ({what})' if what else ''}, got "
                         f"{value!r}")
    return True


def is_pair(value) -> bool:
    """A sequence of two items (not a string)."""
    return not isinstance(value, (str, bytes)) and hasattr(value, "__len__") and len(value) == 2


def refuse_unless(on: bool, condition: str, **given) -> None:
    """A ValueError naming the keywords of ``given`` that are set although ``condition`` (what
    they apply with) does not hold; nothing when ``on``."""
    bad = [k for k, v in given.items() if v is not None]
    if bad and not on:
        raise ValueError(f"{', '.join(bad)} appl{'ies' if len(bad) == 1 else 'y'} with "
                         f"{condition} only")


def scaled_gains(system: str, lhs_law: str, gains, factor: float):
    """The gains of an LHS design made ``factor`` times as fast: for the momentum law and
    computed torque (K21, K22) -> (factor^2 K21, factor K22) (natural frequency x factor, same
    damping ratio); for the cart-pole's LQR (Q, R) -> (Q, R / factor^4) (a cheaper input, a
    faster loop). The energy-shaping law's balancing gains scale the same way."""
    a, b = gains
    if lhs_law == "lqr" or system == "cartpole":
        return (np.asarray(a, float).tolist(), float(np.asarray(b, float)) / factor ** 4)
    return ((np.asarray(a, float) * factor ** 2).tolist(), (np.asarray(b, float) * factor).tolist())


def _target_range(value):
    """The arms' ``target_range``: r > 0 (targets uniform in [-r, r] per joint) or a pair
    (lo, hi), 0 <= lo < hi (|q_d| uniform in [lo, hi], random sign: targets outside training's)."""
    if is_pair(value):
        lo = number("target_range[0]", value[0], positive=False)
        hi = number("target_range[1]", value[1])
        if not lo < hi:
            raise ValueError(f"target_range (lo, hi) needs lo < hi, got {value!r}")
        return (lo, hi)
    return number("target_range", value)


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


class EnvConfig:
    """The validated core keywords of one environment (see ``envs.KEYWORDS``) and the parts
    that every row shares: ``ph``, ``task``, ``lhs`` and its ``gains``, the input range
    ``u_low``/``u_high``, the action bounds ``a_low``/``a_high`` and the observation size."""

    def __init__(self, system: str = "pendulum", *, method: str = "dac", n_links=None, task=None,
                 gains=None, lhs=None, integrator=False, reward: str = "state",
                 reward_weights=None, control_period=None, episode_seconds=None, fall=None,
                 fall_limit=None, tolerance_margin=None, tolerance_sigmoid=None, friction=None,
                 friction_scale: float = 1.0, residual_scale=None, target_range=None):
        if system not in SYSTEMS:
            raise ValueError(f"unknown system {system!r}; accepted: {SYSTEMS}")
        given = dict(n_links=n_links, target_range=target_range)
        bad = [k for k, v in given.items() if v is not None and system not in _APPLIES[k][0]]
        if bad:
            raise ValueError(f"{', '.join(f'{k}={given[k]!r}' for k in bad)} does not apply "
                             f"to the {system}: "
                             + "; ".join(f"{k} applies to {_APPLIES[k][1]}" for k in bad))
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; accepted: {METHODS}")
        law0, period0, seconds0 = DEFAULT_TIMING[system]
        self.lhs_kind = law0 if lhs is None else lhs
        if self.lhs_kind not in LHS_LAWS:
            raise ValueError(f"unknown lhs law {lhs!r}; accepted: {LHS_LAWS}")
        if system == "cartpole" and lhs not in (None, "energy"):
            raise ValueError(f"lhs={lhs!r} does not apply to the cartpole: its LHS is its LQR "
                             "(set its weights with gains=(Q, R)) or lhs='energy' (swing-up)")
        if self.lhs_kind == "energy" and system not in SWINGUP_DESIGN:
            raise ValueError(f"lhs='energy' (swing-up) applies to {tuple(SWINGUP_DESIGN)} only, "
                             f"got the {system}")
        self.system, self.method, self.given_gains = system, method, gains
        self.model_path = model_path(system, n_links=n_links)
        self.ph = MechanicalPH.from_mjcf(self.model_path)
        self.n = n = self.ph.n
        self.friction_scale = number("friction_scale", friction_scale, positive=False)
        self.base_friction = _friction(system, friction).scaled(self.friction_scale)
        period = period0 if control_period is None else number("control_period", control_period)
        self.plant0 = MujocoPlant(self.model_path, control_period=period, friction=self.base_friction)
        self.control_period = Ts = self.plant0.control_period
        seconds = seconds0 if episode_seconds is None else number("episode_seconds", episode_seconds)
        self.max_steps = int(round(seconds / Ts))
        if self.max_steps < 1:
            raise ValueError(f"episode_seconds must be at least one control period ({Ts:g} s), "
                             f"got {episode_seconds!r}")
        self.task = self._task(task, reward, reward_weights, fall, fall_limit, tolerance_margin,
                               tolerance_sigmoid, target_range)
        self.lhs = self.make_law(gains, integrator=integrator)
        self.integrating = getattr(self.lhs, "K_Ip", None) is not None
        act = self.ph.actuation
        self.actuated = act.actuated_dofs
        self.all_actuated = len(self.actuated) == n
        self.u_low, self.u_high = self.plant0.u_low, self.plant0.u_high
        if residual_scale is not None and method != "residual":
            raise ValueError(f"residual_scale applies to method 'residual' only, got method "
                             f"{method!r}")
        self.residual_scale = RESIDUAL_SCALE if residual_scale is None else residual_scale
        if (isinstance(self.residual_scale, bool) or not (
                isinstance(self.residual_scale, (int, float)) and 0 < self.residual_scale <= 1)):
            raise ValueError(f"residual_scale must be a number in (0, 1], got {residual_scale!r}")
        lo, hi = self.u_low.astype(np.float32), self.u_high.astype(np.float32)
        if method == "residual":
            hi = (hi - lo) / 2 * float(self.residual_scale)
            lo = -hi
        self.a_low, self.a_high = lo.astype(float), hi.astype(float)
        self.action_is_ctrlrange = bool(np.array_equal(self.a_low, act.u_low.astype(np.float32))
                                        and np.array_equal(self.a_high, act.u_high.astype(np.float32)))
        #: dac and residual also observe the target x_d where it varies (the arms' random targets
        #: and references): their reward depends on e = x - x_d, which (x, Pi_c) carries only
        #: through the inverse of the LHS law
        self.obs_target = method != "e2e" and self.task.TARGET_VARIES
        self.obs_dim = 2 * n + (len(self.actuated) + (2 * n if self.obs_target else 0)
                                if method != "e2e" else 2 * n * (2 if self.task.tracking else 1))

    def _task(self, task, reward, weights, fall, fall_limit, margin, sigmoid, target_range):
        kw = dict(reward=reward, weights=weights)
        for key, value in (("fall", fall), ("fall_limit", fall_limit),
                           ("tolerance_margin", number("tolerance_margin", margin, optional=True)),
                           ("tolerance_sigmoid", sigmoid)):
            if value is not None:
                kw[key] = value
        if self.system != "cartpole" and fall_limit is not None and np.ndim(fall_limit) != 0:
            raise ValueError(f"fall_limit must be one angle in rad on the {self.system}, got "
                             f"{fall_limit!r}")
        if self.system in ("pendulum", "cartpole"):
            if task not in (None, *SWING_TASKS):
                raise ValueError(f"unknown {self.system} task {task!r}; accepted: {SWING_TASKS}")
            swingup = task == "swingup"
            out = ((PendulumSwingupTask if swingup else PendulumTask) if self.system == "pendulum"
                   else (CartPoleSwingupTask if swingup else CartPoleTask))(**kw)
        else:
            if target_range is not None:
                kw["target_range"] = _target_range(target_range)
            out = ArmTask(self.n, task="reach" if task is None else task, **kw)
        out.set_holding_effort(self._holding_effort(out))
        return out

    def _holding_effort(self, task) -> float:
        """max |u|^2 over rest states spanning the hard-limit box, u = B^+ g(q) clipped to the
        actuator range (what holding still there takes; 0 on unactuated directions). A function
        of the model file, the box and the range only, so computed once per process for each."""
        p = self.plant0
        key = (str(self.model_path), tuple(task.dofs), tuple(task.fall_limit), tuple(p.u_low),
               tuple(p.u_high))
        if key not in _HOLDING_EFFORT:
            Q = task.box_states(np.random.default_rng(0))
            U = np.clip(self.ph.gravity_batch(Q) @ self.ph.actuation.B_pinv.T, p.u_low, p.u_high)
            _HOLDING_EFFORT[key] = float(np.max(np.vecdot(U, U)))
        return _HOLDING_EFFORT[key]

    def make_plant(self) -> MujocoPlant:
        """A plant of its own for one row (the first call returns the one built to validate)."""
        plant, self.plant0 = self.plant0, None
        if plant is None:
            plant = MujocoPlant(self.model_path, control_period=self.control_period,
                                friction=self.base_friction)
        return plant

    def make_law(self, gains, *, integrator=False, ph: MechanicalPH | None = None,
                 record: bool = True):
        """The LHS law of ``gains`` on ``ph`` (default: the shared model); ``record`` keeps
        the design as this configuration's (``gains``, ``lhs_law``)."""
        system, law, ph = self.system, self.lhs_kind, self.ph if ph is None else ph
        if isinstance(gains, str):
            gains, integrator = self._lqr_gains(gains, integrator, ph)
        if gains is None and law == "energy":  # the balancing law's gains
            gains = _DEFAULT_GAINS[system] if system == "cartpole" else ENERGY_BALANCE_GAINS
        elif gains is None:  # the system's own gains for its default law, else the law's generic ones
            gains = _DEFAULT_GAINS[system] if law == DEFAULT_TIMING[system][0] else _LAW_GAINS[law]
        if record:  #: the LHS design in use (``dacph generalize`` retunes from it)
            self.gains = gains
            self.lhs_law = "lqr" if system == "cartpole" and law != "energy" else law
            self.integrator = integrator  # as resolved (gains='lqr' designs K_I too)
        pair = "(Q diagonal, R) of the LQR" if system == "cartpole" else "(K21, K22) or (Kp, Kd)"
        if not is_pair(gains):
            raise ValueError(f"gains must be a pair {pair}, got {gains!r}")
        try:
            finite = all(np.isfinite(np.asarray(g, float)).all() for g in gains)
        except (TypeError, ValueError):
            finite = False
        if not finite:
            raise ValueError(f"gains must be a pair {pair} of finite numbers (scalars, diagonals "
                             f"or matrices), got {gains!r}")
        off = integrator in (False, None, "off")
        if law == "energy":
            return self._energy_law(ph, gains, off)
        if system == "cartpole":
            if not off and integrator is not True:
                raise ValueError(f"integrator on the cart-pole's LQR must be True or False "
                                 f"(True: the LQR augmented with the integral of the cart's "
                                 f"position error), got {integrator!r}")
            Q, R = gains
            return LQRLHS(ph, np.diag(np.broadcast_to(np.asarray(Q, float), (2 * self.n,))), R,
                          integral=None if off else [CARTPOLE_INTEGRAL_WEIGHT, 0.0])
        if law == "computed_torque":
            if integrator not in (False, None):
                raise ValueError("integrator is only available with lhs='momentum'")
            return ComputedTorqueLHS(ph, *gains)
        if integrator is True or integrator == "paper":
            K_I = np.kron(PAPER_K_I, np.eye(self.n))
        else:
            K_I = None if off else np.asarray(integrator, float)
        return MomentumLHS(ph, *gains, K_I=K_I)

    def design(self, speed: float, integrator: bool, *, ph: MechanicalPH | None = None):
        """The LHS law of this configuration's design made ``speed`` times as fast
        (:func:`scaled_gains`), with its integrator on or off. On: the design's own integrator,
        or the paper's K_I where it has none (the cart-pole: its LQR with the integral of the
        cart's position); the momentum law's K_I scaled with the speed as its gains are (the
        z_q columns x speed^3, the z_p columns x speed^2), so that every eigenvalue of the
        integrator-augmented loop scales by the speed. Not recorded as the configuration's."""
        gains = scaled_gains(self.system, self.lhs_law, self.gains, speed)
        if not integrator:
            return self.make_law(gains, integrator=False, ph=ph, record=False)
        own = self.integrator
        if self.system == "cartpole" or self.lhs_kind != "momentum":
            return self.make_law(gains, integrator=True, ph=ph, record=False)
        n = self.n
        K_I = (np.kron(PAPER_K_I, np.eye(n)) if own in (False, None, "off", True, "paper")
               else np.asarray(own, float))
        K_I = K_I[n:, :] if K_I.shape == (2 * n, 2 * n) else K_I
        K_I = np.hstack([K_I[:, :n] * speed ** 3, K_I[:, n:] * speed ** 2])
        return self.make_law(gains, integrator=K_I.tolist(), ph=ph, record=False)

    def _energy_law(self, ph: MechanicalPH, gains, off: bool) -> EnergyShapingLHS:
        """lhs='energy': energy pumping (``SWINGUP_DESIGN``) and the balancing law of
        ``gains`` (the momentum law's (K21, K22) on the pendulum, the LQR's (Q, R) on the
        cart-pole), which runs without an integrator (it would wind up while pumping)."""
        if not off:
            raise ValueError("integrator does not apply with lhs='energy' (the balancing law "
                             "runs without one)")
        design = dict(SWINGUP_DESIGN[self.system])
        switch = {k: design.pop(k) for k in ("enter_angle", "exit_angle", "enter_energy")}
        if self.system == "cartpole":
            Q, R = gains
            balance = LQRLHS(ph, np.diag(np.broadcast_to(np.asarray(Q, float), (2 * self.n,))), R)
        else:
            balance = MomentumLHS(ph, *gains)
        pole = self.n - 1  # the pendulum's hinge, the cart-pole's pole
        return EnergyShapingLHS(EnergyPump(ph, pole=pole, **design), balance, **switch)

    def _lqr_gains(self, gains, integrator, ph):
        """gains='lqr': the momentum law's (K21, K22) from the discrete LQR of its linearized
        loop under the task's own evaluation-cost weights (``dacph.lhs.momentum_lqr_gains``);
        with integrator=True its K_I from the same design (the integral of e_q weighted 1)."""
        if gains != "lqr":
            raise ValueError(f"gains must be a pair of gains or 'lqr', got {gains!r}")
        if self.system == "cartpole" or self.lhs_kind != "momentum":
            raise ValueError(f"gains='lqr' designs the momentum law's gains (lhs='momentum' on "
                             f"a fully actuated system), got lhs={self.lhs_kind!r} on the "
                             f"{self.system}")
        W = self.task.W
        K21, K22, K_I = momentum_lqr_gains(
            ph, control_period=self.control_period, q_weight=W.q, p_weight=W.p, u_weight=W.u,
            z_weight=1.0 if integrator is True else None)
        return (K21.tolist(), K22.tolist()), (K_I.tolist() if integrator is True else integrator)
