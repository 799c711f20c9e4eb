"""The task registry: every benchmark task by name, with its design (docs/design.md#registry).

A task is a Gymnasium id plus the keywords that make its design: reward shape, fall and limit
handling, timing, friction, initial states and targets. It also owns its training budget and
the reference costs of the two non-learning methods on its fixed evaluation states, so a
reader knows what a score means before running anything. Every method (dac, e2e, residual,
lhs, oracle) runs on the same design; a method's own setting (``reward=port``, for example) is
an extra keyword on top, and the evaluation cost stays the task's (``info["cost"]``).

The ``-hard`` variants add Coulomb friction and an actuator gear error the LHS does not know,
so that ``lhs`` costs at least 1.5x the oracle and learning the RHS map matters. The
``-swingup`` tasks start hanging and run the energy-shaping LHS (dacph.swingup).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

#: the hard limit of the arms' joints (rad): past it an arm is "fallen" (3 pi / 4)
ARM_FALL_LIMIT = 2.356
#: the arms' training episodes run their full length: a fall does not end them (measured on
#: arm2-reach, DAC seed 0, 64x64: with episodes ending at a fall, 45 episodes were 5,900 env
#: steps and DAC stayed at 52-88x the oracle; with full-length episodes, 1.5-2x from episode 28)
_ARM_TRAINING = {"fall": "none"}
#: the bounded reward pendulum-hard trains on (see its TaskSpec.reason)
_BOUNDED = {"reward": "tolerance"}
#: the cart-pole's: the state part bounded, effort charged in full (see the cartpole's reason)
_BOUNDED_STATE = {"reward": "tolerance_effort"}
#: the cart-pole's LHS: its LQR augmented with the integral of the cart's position error (weight
#: 10, envs.config.CARTPOLE_INTEGRAL_WEIGHT). Cost of the oracle plus a constant input error of
#: 0.3 / 1 / 2 N over its own: 1.01 / 1.16 / 1.61x (without the integral 1.30 / 4.36 / 14.4x: a
#: bias leaves a steady cart offset); the oracle's own cost rises from 1.32 to 1.67 (integral
#: weight 1: 1.05 / 1.55 / 3.2x, oracle 1.43; 100: 1.005 / 1.04 / 1.17x, oracle 2.51). White
#: input noise is not rejected: 0.3 N costs 1.36x (1.44x without)
_CART_LHS = {"integrator": True}
#: the arms' LHS (arm2 and the chains): the momentum law with full-matrix gains from the LQR of
#: its linearized loop under the task's own cost weights, and that LQR's integral gain on e_q
#: (envs.DACEnv gains='lqr'). Measured with the oracle plus a constant input error, cost over the
#: oracle's own on arm2-reach: 0.5 N.m on joint 1 / 2 N.m on joint 2 / 1 N.m on both 1.02 / 1.05 /
#: 1.06x (the paper's scalar gains with the integrator: 1.09 / 1.54 / 1.43x; computed torque, Kp 16,
#: Kd 8: 2.2 / 22x); on chain3 0.5 N.m on the base / the tip / 1 N.m on all 1.03 / 1.02 / 1.24x
#: (computed torque 16.8 / 263 / 263x). Its training reward: the bounded state part with the
#: effort charged at a fifth of the cost's weight (holding the arm costs at most about 0.15 per
#: step of it, against up to 1 of the tolerance). Without effort the residual policy learned the
#: reach and then drifted to 2-3x the oracle on effort the reward did not see; at the cost's own
#: weight (0.01) it never held (10x) (arm2-reach, tuning seeds 0, 10 and 11). A joint past the
#: hard limit ends an evaluation episode
_ARMS = {"lhs": "momentum", "gains": "lqr", "integrator": True, "reward": "tolerance_effort",
         "reward_weights": [1.0, 0.1, 0.002, 1.0], "fall": "terminate",
         "fall_limit": ARM_FALL_LIMIT}
#: the residual method's range on the arms: du within +-30 % of the motors' half range. With the
#: full range the residual policy fell: chain3-reach seed 10 47x the oracle (one fall in 10),
#: arm2-reach seeds 10 and 11 10-50x on the validation states; with 30 % (tuned on arm2-reach,
#: seeds 0, 10 and 11 of the earlier design) chain3-reach held from every state, 0.96-1.27x
_ARM_METHODS = {"residual": {"residual_scale": 0.3}}
#: arm2-hard's residual range: its RHS needs more than 30 %. Along the oracle's rollouts (20
#: evaluation states) |u* - u_lhs| on the shoulder is 3.2 / 7.8 / 9.5 / 11.3 N.m (median, 90th,
#: 99th percentile, max), past +-6 N.m (30 % of 20 N.m) on 19 % of the steps, so a residual
#: within 30 % cannot represent the map (seed 10 at 30 %: 1.63x the oracle); +-12 N.m covers it
#: (arm2-reach: at most 1.4 N.m, chain5 0.8 N.m). Chosen from the baselines' rollouts alone
_ARM2_HARD_METHODS = {"residual": {"residual_scale": 0.6}}
#: arm2-hard's SAC, for every learned method: a critic burn-in of 10,000 updates (about 10 of
#: the 45 episodes) before the actor and alpha move. Without it the residual policy, which
#: starts at the LHS law (1.80x the oracle on the validation states), went to 4-7x after its
#: first episode of updates and stayed above 2x on tuning seeds 13 and 14 (2.24x and 1.79x on
#: the 50 evaluation states); with it 0.86x and 1.01x. Tuned on those two seeds alone; the
#: published results (docs/results.md) are on fresh seeds 15-19, and DAC and E2E under the
#: same setting
_ARM2_HARD_SAC = {"actor_warmup": 10_000}
#: the 2-link arm's motors (N.m): the oracle needs at most 8.5 N.m on the first 10 evaluation
#: states; on the 50 it reaches the limit on arm2-reach and arm2-track (and falls from state
#: 10024 of arm2-track, the shoulder saturated), so these motors are due for resizing
_ARM2_LIMIT = 10.0


@dataclass(frozen=True)
class TaskSpec:
    """One benchmark task.

    name: the CLI name (``--task``); env_id: the Gymnasium id; kwargs: the design's keywords;
    episodes: the training budget (episodes); description: one line; reason: why the design
    is what it is (reports print it); reference: the evaluation cost of ``lhs`` and ``oracle``
    on the task's fixed evaluation states (``experiments.evaluate.EVAL_EPISODES`` of them;
    reproduced by a test); tags: for filtering;
    training: keywords of the training episodes only, on top of kwargs (evaluation runs on
    kwargs alone), e.g. ``fall="none"`` so that a training episode runs its full length;
    methods: a method's own keywords, by method name;
    sac: the task's own SAC settings (``agents.SACConfig`` field -> value), the same for every
    learned method: ``experiments.evaluate.task_sac`` puts them on the fields a run leaves at
    ``SACConfig()``'s defaults;
    version: the task's version (``id`` is ``name-vN``): a change of its dynamics, cost,
    evaluation states, budget or SAC settings makes a new one (docs/versions.md; a test
    compares each task's fingerprint with ``envs/task_versions.json``).
    """

    name: str
    env_id: str
    kwargs: dict[str, Any]
    episodes: int
    description: str
    reason: str
    reference: dict[str, float] = field(default_factory=dict)
    tags: tuple[str, ...] = ()
    training: dict[str, Any] = field(default_factory=dict)
    methods: dict[str, dict[str, Any]] = field(default_factory=dict)
    sac: dict[str, Any] = field(default_factory=dict)
    version: int = 1

    @property
    def id(self) -> str:
        """The versioned task id, ``name-vN`` (docs/versions.md: what makes a new version)."""
        return f"{self.name}-v{self.version}"

    def env_kwargs(self, overrides: dict[str, Any] | None = None, *,
                   training: bool = False) -> dict[str, Any]:
        """The design's keywords (with the training-only ones if ``training``) and a method's
        or user's overrides on top. A ``friction`` dict is merged field by field onto the
        design's (``friction={"coulomb": 0.3}`` on arm2-reach keeps its 10 N.m torque limit).
        The method named by ``overrides["method"]`` gets its own keywords (``methods``) too."""
        own = self.methods.get((overrides or {}).get("method"), {})
        return merge_overrides({**self.kwargs, **own, **(self.training if training else {})},
                               overrides)


def merge_overrides(base: dict[str, Any], overrides: dict[str, Any] | None) -> dict[str, Any]:
    """``base`` with ``overrides`` on top, a ``friction`` dict merged field by field onto
    ``base``'s friction dict (the other keywords replaced)."""
    out = dict(base)
    for key, value in (overrides or {}).items():
        if key == "friction" and isinstance(value, dict) and isinstance(out.get(key), dict):
            value = {**out[key], **value}
        out[key] = value
    return out


_PENDULUM_HARD = {"friction": {"viscous": 0.1, "coulomb": 0.5, "gear_error": -0.2}}
_CARTPOLE_HARD = {"friction": {"viscous": [0.1, 0.01], "coulomb": [1.0, 0.0], "gear_error": -0.3}}
#: the integrator rejects the constant part of an RHS error: Coulomb 0.5 N.m and -20 % gear left
#: lhs at 1.3x the oracle. The gear error is what the LHS's loop feels; the motors are sized so
#: that they deliver arm2-reach's 10 N.m after it (20 N.m at -50 %). Measured on the 50
#: evaluation states, lhs / oracle and falls (lhs, oracle): 1 N.m and -30 % on 10 N.m motors
#: 1.45x, falls 14 and 8 (the oracle fell: its input saturated at the 7 N.m delivered); on 15 N.m
#: 1.31x, none; Coulomb 2 N.m 1.17x; actuator lag 0.05 s 1.23x; viscous 0.5 1.28x; -40 % on 15 /
#: 17 N.m 1.68x (lhs falls once) / 1.49x; -50 % on 20 N.m 1.87x, none
_ARM2_HARD = {"friction": {"viscous": 0.1, "coulomb": 1.0, "gear_error": -0.5,
                           "torque_limit": 2 * _ARM2_LIMIT}}
_ARM2_SIZED = {"friction": {"torque_limit": _ARM2_LIMIT}}
#: the swing-up tasks' design: from hanging, the energy-shaping LHS (dacph.swingup)
_SWINGUP = {"task": "swingup", "lhs": "energy"}
#: the hard swing-up pendulum: pendulum-hard's Coulomb friction and gear error, and a torque
#: limit of 5 N.m (4 N.m delivered after the gear error) below the 9.81 N.m that holds the pole
#: horizontal, so it must pump; measured from hanging on 5 evaluation states, lhs never up in
#: 10 s (the balance falls: its gravity compensation is short by the gear error), the oracle up
#: in 4.2 s at most
_PENDULUM_SWINGUP_HARD = {"friction": {**_PENDULUM_HARD["friction"], "torque_limit": 5.0}}

_SPECS = [
    TaskSpec("pendulum", "dacph/Pendulum-v1", {}, 45,
             "the paper's inverted pendulum (Sec. 4): regulate to upright",
             "the paper's parameters, reward, Ts 0.05 s and 45 episodes; a fall past pi/2 ends "
             "the episode and is charged the boundary cost",
             tags=("paper", "pendulum")),
    TaskSpec("pendulum-hard", "dacph/Pendulum-v1", {**_BOUNDED, **_PENDULUM_HARD}, 45,
             "the paper's pendulum with Coulomb friction 0.5 N.m and a -20 % gear error",
             "an RHS the LHS does not know that makes lhs fall (10x the oracle); bounded "
             "tolerance reward, 0.1 at the cost of the largest initial error (with the paper's "
             "state reward DAC stayed at 5-11x the oracle over 45 episodes, with this one "
             "0.5-1.6x from episode 30, seed 0)",
             tags=("hard", "pendulum")),
    TaskSpec("cartpole", "dacph/CartPole-v1", {**_BOUNDED_STATE, **_CART_LHS}, 45,
             "underactuated cart-pole: balance upright, cart near 0 (LQR LHS with the integral "
             "of the cart's position error)",
             "the LQR with an integral of the cart's position: the oracle plus a constant 1 N "
             "input error costs 1.16x its cost, 4.4x without (a steady cart offset); tolerance "
             "of the state part (0.1 at a state cost of 0.1 per step) minus the effort "
             "w_u |u|^2 unbounded: with effort inside the bounded reward a saturated first input "
             "cost no more than a gentle one and DAC plateaued at 2.9-3.1x the oracle, with "
             "effort outside at 1.3-1.5x (default SAC, seed 0); with the state reward SAC never "
             "balanced in 40 episodes; the cart leaving |x| > 2.4 m or the pole past 0.8 rad "
             "ends the episode",
             tags=("cartpole", "underactuated")),
    TaskSpec("cartpole-hard", "dacph/CartPole-v1", {**_BOUNDED_STATE, **_CARTPOLE_HARD}, 45,
             "the cart-pole with 1 N Coulomb friction on the cart and a -30 % gear error",
             "as cartpole, with an RHS that makes lhs cost at least 1.5x the oracle, and the "
             "plain LQR: the cart's integral would reject the RHS's constant part, which this "
             "variant leaves to learning (with it lhs is 1.67x, without 1.81x)",
             tags=("cartpole", "underactuated", "hard")),
    TaskSpec("pendulum-swingup", "dacph/PendulumSwingup-v1", _SWINGUP, 45,
             "swing the paper's pendulum up from hanging and balance it (dm_control's "
             "pendulum.swingup; energy-shaping LHS)",
             "energy pumping toward the upright's energy, then the momentum law within 0.3 rad "
             "of upright (hysteresis: back to pumping past 0.8 rad); starts hanging within "
             "+-0.2 rad, the cost on the wrapped angle to upright; the lhs is up (within 0.2 "
             "rad to the end) within 4.2 s from every one of the 50 evaluation states; no fall, "
             "the pole may turn over; 45 episodes (DAC seed 0: 0.77x the oracle on the "
             "validation states after 8)",
             tags=("swingup", "pendulum"), version=2),
    TaskSpec("pendulum-swingup-hard", "dacph/PendulumSwingup-v1",
             {**_SWINGUP, **_PENDULUM_SWINGUP_HARD}, 45,
             "pendulum-swingup with Coulomb friction 0.5 N.m, a -20 % gear error and a 5 N.m "
             "torque limit, below the static hold torque (it must pump)",
             "an RHS the LHS does not know: the balance, short of gravity by the gear error, "
             "never holds the upright under lhs (up on none of the 50 evaluation states, 2.18x "
             "the oracle); the oracle is up on all within 4.6 s",
             tags=("swingup", "pendulum", "hard")),
    TaskSpec("cartpole-swingup", "dacph/CartPoleSwingup-v1", _SWINGUP, 45,
             "swing the cart-pole's pole up from hanging and balance it with the cart near 0 "
             "(dm_control's cartpole.swingup; energy-shaping LHS)",
             "pole energy pumping through the cart's acceleration (collocated partial feedback "
             "linearization) with the cart pulled to 0, then the cart-pole's LQR within 0.3 rad "
             "(back to pumping past 0.6 rad); starts hanging within +-0.2 rad; the cart leaving "
             "|x| > 2.4 m ends the episode; the lhs is up within 3.5 s from every one of the 50 "
             "evaluation states",
             tags=("swingup", "cartpole", "underactuated")),
    TaskSpec("cartpole-swingup-hard", "dacph/CartPoleSwingup-v1",
             {**_SWINGUP, **_CARTPOLE_HARD}, 45,
             "cartpole-swingup with cartpole-hard's 1 N Coulomb friction on the cart and -30 % "
             "gear error",
             "an RHS the LHS does not know: the pumping and the balance deliver 70 % of the "
             "force and lose 1 N to Coulomb friction (lhs up at the end on 39 of the 50 "
             "evaluation states, 2.07x the oracle, which is up on all within 4.3 s)",
             tags=("swingup", "cartpole", "underactuated", "hard")),
    TaskSpec("arm2-reach", "dacph/Arm2-v1", {**_ARMS, **_ARM2_SIZED}, 45,
             "planar 2-link arm: reach and hold random joint targets (momentum LHS with LQR gains "
             "and an integrator, 10 N.m motors)",
             "the momentum law with full-matrix gains from the LQR of its linearized loop under "
             "the task's cost weights, and its integral gain on e_q: with the oracle plus 0.5 N.m "
             "on joint 1 / 2 N.m on joint 2 / 1 N.m on both, 1.02 / 1.05 / 1.06x its cost (the "
             "paper's scalar gains with the integrator: 1.09 / 1.54 / 1.43x; computed torque, Kp "
             "16, Kd 8: 2.2 / 22x); 10 N.m motors (the oracle needs at most 8.5 N.m; +-30 N.m of "
             "exploration spun the arm); tolerance of the state part (0.1 at a state cost of "
             "0.125 n per step) minus the effort at a fifth of the cost's weight (without effort "
             "the residual drifted to 2-3x the oracle, at the cost's weight it never held); a "
             "joint past 3 pi / 4 ends an evaluation episode",
             tags=("arm",), training=_ARM_TRAINING, methods=_ARM_METHODS),
    TaskSpec("arm2-track", "dacph/Arm2-v1",
             {**_ARMS, **_ARM2_SIZED, "task": "track"}, 45,
             "planar 2-link arm: track smooth sinusoidal joint references",
             "as arm2-reach, with a moving reference", tags=("arm", "tracking"),
             training=_ARM_TRAINING, methods=_ARM_METHODS),
    TaskSpec("arm2-hard", "dacph/Arm2-v1", {**_ARMS, **_ARM2_HARD}, 45,
             "arm2-reach with Coulomb friction 1 N.m per joint and a -50 % gear error (20 N.m "
             "motors that deliver 10 N.m)",
             "as arm2-reach, with an RHS that makes lhs cost at least 1.5x the oracle (1.87x): "
             "the gear error halves what the LHS commands, and the motors are sized so that the "
             "oracle never saturates (with -30 % on 10 N.m motors it fell from 8 of the 50 "
             "evaluation states); the critics train 10,000 updates before the actor moves "
             "(without it the residual policy left the LHS law for 4-7x the oracle)",
             tags=("arm", "hard"), training=_ARM_TRAINING, methods=_ARM2_HARD_METHODS,
             sac=_ARM2_HARD_SAC),
    TaskSpec("chain3-reach", "dacph/ArmN-v1", {**_ARMS, "n_links": 3}, 45,
             "generated planar 3-link chain: reach and hold random joint targets (momentum LHS "
             "with LQR gains and an integrator)",
             "arm2-reach's design: with the oracle plus 0.5 N.m on the base / the tip joint / "
             "1 N.m on all, 1.03 / 1.02 / 1.24x its cost (computed torque Kp 16, Kd 8: 16.8 / "
             "263 / 263x, falls); the scalar momentum gains made chain5's oracle fall; every "
             "motor at least 3 N.m (the tip's was 0.88)", tags=("arm", "chain"),
             training=_ARM_TRAINING, methods=_ARM_METHODS),
    TaskSpec("chain5-reach", "dacph/ArmN-v1", {**_ARMS, "n_links": 5}, 45,
             "generated planar 5-link chain: reach and hold random joint targets",
             "as chain3-reach (the oracle plus 0.5 N.m on the base / the tip: 1.01 / 1.02x; 1 N.m "
             "on all: 9.3x, one fall of ten; computed torque: 3.5 / 94 / 93x)",
             tags=("arm", "chain"), training=_ARM_TRAINING, methods=_ARM_METHODS),
]

#: measured: the mean evaluation cost of lhs and oracle on each task's 50 evaluation states
#: (tests/envs/test_registry.py reproduces them; rerun it after changing a design)
_REFERENCE = {
    "pendulum": {"lhs": 66.8474781, "oracle": 64.1983139},
    "pendulum-hard": {"lhs": 1173.643669, "oracle": 134.8464914},
    "cartpole": {"lhs": 3.892904071, "oracle": 3.889780903},
    "cartpole-hard": {"lhs": 21.93639286, "oracle": 13.26135584},
    "pendulum-swingup": {"lhs": 427.9053386, "oracle": 417.2764058},
    "pendulum-swingup-hard": {"lhs": 1314.908113, "oracle": 603.6837716},
    "cartpole-swingup": {"lhs": 728.4958102, "oracle": 654.4892565},
    "cartpole-swingup-hard": {"lhs": 1562.333491, "oracle": 753.027617},
    "arm2-reach": {"lhs": 146.0490213, "oracle": 147.0934975},
    "arm2-track": {"lhs": 294.0665422, "oracle": 300.4286639},
    "arm2-hard": {"lhs": 1003.7085, "oracle": 535.6981022},
    "chain3-reach": {"lhs": 35.86988984, "oracle": 35.93305188},
    "chain5-reach": {"lhs": 702.6716147, "oracle": 703.512718},
}

#: task name -> TaskSpec
TASKS: dict[str, TaskSpec] = {s.name: replace(s, reference=_REFERENCE[s.name]) for s in _SPECS}


def get(name: str) -> TaskSpec:
    """The task ``name``: a bare name (``pendulum``: its latest version) or a versioned id
    (``pendulum-v1``); a ValueError listing the known tasks otherwise, or naming the commit
    that last produced a retired version's results (``envs.versions.RETIRED``)."""
    from envs.versions import resolve  # noqa: PLC0415

    return TASKS[resolve(name, TASKS)]
