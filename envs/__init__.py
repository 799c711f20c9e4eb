"""MuJoCo plants, tasks and Gymnasium environments of the DAC-pH benchmark.

``import envs`` registers the ids below; ``TASKS`` (envs/registry.py) maps the benchmark's task
names to an id and the keywords of the task's design.
``gymnasium.make(id)`` gives one environment, ``gymnasium.make_vec(id, num_envs)`` a
:class:`DACVectorEnv` that steps num_envs of them as one batch.
"""
from __future__ import annotations

import gymnasium as gym

from .components import RANDOMIZABLE
from .config import LHS_LAWS, METHODS, SYSTEMS
from .env import DACEnv
from .registry import TASKS, TaskSpec
from .registry import get as get_task
from .vector import DACVectorEnv

#: keywords every id accepts, with a short description (``dacph list`` prints these)
KEYWORDS = {
    "method": f"one of {METHODS}",
    "gains": "(k21, k22) momentum law, (kp, kd) computed torque, (Q diag, R) cart-pole LQR",
    "lhs": f"one of {LHS_LAWS}: momentum and computed_torque on the fully actuated systems, "
           "energy (swing-up: energy pumping, then the balancing law of gains) on the pendulum "
           "and the cart-pole",
    "integrator": "False | True (the paper's K_I; the cart-pole: its LQR with the integral of the cart's position) | K_I matrix",
    "reward": "state | port | both | tolerance (bounded, in (0, 1]) | tolerance_effort "
              "(the state part bounded, minus w_u |u|^2) | alive (1 - the state cost)",
    "reward_weights": "(w_q, w_p, w_u, w_constraint[, w_port])",
    "control_period": "s, multiple of the 1 ms MuJoCo step (pendulum 0.05, cart-pole 0.02, arms 0.01)",
    "episode_seconds": "s (pendulum and cart-pole 10, arms 5)",
    "fall": "terminate | none | restart (what a fall past the hard limit does; restart: training "
            "episodes go on from a new initial state)",
    "fall_limit": "the hard limit, rad (cart-pole: [cart m, pole rad])",
    "tolerance_margin": "state cost per step at which the tolerance reward is 0.1",
    "residual_scale": "method residual only: du within +- this fraction of the input's half range (default 1)",
    "tolerance_sigmoid": "shape of the tolerance (dm_control's): gaussian | reciprocal | linear | ...",
    "friction": "dict with viscous, coulomb, armature, gear_error, actuator_lag, torque_limit",
    "friction_scale": "multiplier on viscous and Coulomb friction (default 1)",
    "randomize": f"{{field: (low, high)}} per episode, fields {RANDOMIZABLE}: friction fields "
                 "uniform; gain_speed the LHS design made s times as fast, s log-uniform; "
                 "integrator a probability p in [0, 1] of the design's integrator on (info "
                 "lhs_design)",
    "shield": "None | cbf: a CBF-QP safety filter (proxsuite) on the input, keeping |q| <= shield_limit",
    "shield_limit": "rad, a scalar or one per joint (default: the task's soft limit); shield='cbf' only",
    "shield_gains": "(a1, a2) of the high-order CBF, 1/s (default (2, 2)); shield='cbf' only",
    "shield_margin": "rad/s^2 of braking reserve for what the nominal model misses (default 0.5)",
    "obs_noise": "std of Gaussian measurement noise on (q, qdot): one number or a pair; the "
                 "controller (LHS, policy, oracle, shield) sees the noisy state, the cost the true one",
    "torque_noise": "std of Gaussian noise added to the commanded input (N.m; N on the cart)",
    "delay": "control periods between a command and its application (whole number, default 0)",
    "impulse": "(magnitude, interval s): a push of +-magnitude on every joint for one control "
               "period every interval seconds",
    "target_range": "arms: r (targets uniform in +-r rad) or (lo, hi) (|q_d| in [lo, hi], "
                    "random sign; default pi/4)",
    "observe": "state (q and qdot measured, default) | q (q only: a momentum observer, "
               "dacph.observer, estimates p for the LHS, the policy and the oracle; info p_error)",
    "observer_pole": "per-sample pole of the observer's error map in [0, 1) (default 0.2); "
                     "observe='q' only",
    "excitation": "H4's delta_u added to the input (before the shield): an amplitude (input "
                  "units), or {amplitude, band: [lo, hi] Hz, components, decay: s, kind: "
                  "multisine | prbs}; training episodes only (evaluation runs without it)",
    "pe_weight": "beta of the R^PE reward term: beta x the window mean of |Phi|_F^2, Phi the "
                 "adaptive LHS's regressor; training episodes only",
    "pe_window": "s, the R^PE window tau (default 1); with pe_weight only",
    "mass_scale": "the plant's bodies x this (mass and inertia; one number or one per body) "
                  "against the controller's model: H2 Case II's unknown inertial parameters",
    "adaptive": "True: the LHS's model follows a Lyapunov estimate of the body scales "
                "(dacph.adaptive.ScaleEstimator), info theta_hat; momentum and computed torque",
    "adaptation_gain": "Gamma of the adaptive LHS (1/s, default 20); adaptive=True only",
    "gain_schedule": "pi_K: a list of 2-8 gain pairs; dac and residual get one more action "
                     "that picks the next period's design (episodes start on the first)",
    "switch_penalty": "reward charged per change of design (default 0.1); gain_schedule only",
    "energy": "True: the energy ledger, info energy = {H, supplied, dissipated, external, "
              "residual} in J from the episode's start (the plant steps substep by substep)",
    "certificate": "True: the LHS design's Lyapunov function along the rollout, info lyapunov and "
                   "lyapunov_change (V at the period's end minus at its start, same law)",
    "task": "arms: reach | track; pendulum and cart-pole: balance | swingup (from hanging, "
            "the pole's angle wrapped, info dmc_reward)",
    "n_links": "ArmN: 2..10",
}


def _register() -> None:
    specs = {
        "dacph/Pendulum-v1": {"system": "pendulum"},
        "dacph/CartPole-v1": {"system": "cartpole"},
        "dacph/Arm2-v1": {"system": "arm2"},
        "dacph/ArmN-v1": {"system": "chain", "n_links": 3},
        "dacph/PendulumSwingup-v1": {"system": "pendulum", "task": "swingup", "lhs": "energy"},
        "dacph/CartPoleSwingup-v1": {"system": "cartpole", "task": "swingup", "lhs": "energy"},
    }
    for env_id, kwargs in specs.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point="envs.env:DACEnv", kwargs=kwargs,
                         vector_entry_point="envs.vector:DACVectorEnv", disable_env_checker=True)


_register()


def make(name: str, /, **kwargs) -> gym.Env:
    """``gymnasium.make`` of the task ``name`` (its design's keywords, ``kwargs`` on top),
    listing the known tasks on a wrong name."""
    spec = get_task(name)
    return gym.make(spec.env_id, **spec.env_kwargs(kwargs))


def make_vec(name: str, /, num_envs: int, **kwargs) -> DACVectorEnv:
    """``gymnasium.make_vec`` of the task ``name``: ``num_envs`` envs stepped as one batch."""
    spec = get_task(name)
    return gym.make_vec(spec.env_id, num_envs=num_envs, **spec.env_kwargs(kwargs))


__all__ = ["DACEnv", "DACVectorEnv", "KEYWORDS", "METHODS", "SYSTEMS", "TASKS", "TaskSpec",
           "get_task", "make", "make_vec"]
