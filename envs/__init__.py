"""MuJoCo plants, tasks and Gymnasium environments of the DAC-pH benchmark.

``import envs`` registers the ids below; ``TASKS`` maps CLI task names to them.
``gymnasium.make(id)`` gives one environment, ``gymnasium.make_vec(id, num_envs)`` a
:class:`DACVectorEnv` that steps num_envs of them as one batch.
"""
from __future__ import annotations

import gymnasium as gym

from .env import DACEnv, LHS_LAWS, METHODS, RANDOMIZABLE, SYSTEMS
from .vector import DACVectorEnv

#: task name -> (gymnasium id, fixed keywords, one-line description)
TASKS = {
    "pendulum": ("dacph/Pendulum-v0", {}, "the paper's inverted pendulum (Sec. 4): regulate to upright"),
    "cartpole": ("dacph/CartPole-v0", {}, "underactuated cart-pole: balance upright, cart near 0 (LQR LHS)"),
    "arm2": ("dacph/Arm2-v0", {}, "planar 2-link arm: reach-and-hold random joint targets (task='track' to track)"),
    "armN": ("dacph/ArmN-v0", {}, "generated planar n-link chain, n_links=2..10"),
}

#: keywords every id accepts, with a short description (``dacph list`` prints these)
KEYWORDS = {
    "method": f"one of {METHODS}",
    "gains": "(k21, k22) momentum law, (kp, kd) computed torque, (Q diag, R) cart-pole LQR",
    "lhs": f"one of {LHS_LAWS} (fully actuated systems)",
    "integrator": "False | True (the paper's K_I) | K_I matrix",
    "reward": "state | port | both",
    "reward_weights": "(w_q, w_p, w_u, w_constraint[, w_port])",
    "control_period": "s, multiple of the 1 ms MuJoCo step (pendulum 0.05, cart-pole 0.02, arms 0.01)",
    "episode_seconds": "s (pendulum and cart-pole 10, arms 5)",
    "fall": "terminate | none (what a fall past the hard limit does)",
    "friction": "dict with viscous, coulomb, armature, gear_error, actuator_lag, torque_limit",
    "friction_scale": "multiplier on viscous and Coulomb friction (default 1)",
    "randomize": f"{{field: (low, high)}} per episode, fields {RANDOMIZABLE}",
    "task": "arms: reach | track",
    "n_links": "ArmN: 2..10",
}


def _register() -> None:
    specs = {
        "dacph/Pendulum-v0": {"system": "pendulum"},
        "dacph/CartPole-v0": {"system": "cartpole"},
        "dacph/Arm2-v0": {"system": "arm2"},
        "dacph/ArmN-v0": {"system": "chain", "n_links": 3},
    }
    for env_id, kwargs in specs.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point="envs.env:DACEnv", kwargs=kwargs,
                         vector_entry_point="envs.vector:DACVectorEnv", disable_env_checker=True)


_register()


def make(name: str, /, **kwargs) -> gym.Env:
    """``gymnasium.make`` by CLI task name, listing the valid names on a wrong one."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; accepted: {sorted(TASKS)}")
    env_id, fixed, _ = TASKS[name]
    return gym.make(env_id, **{**fixed, **kwargs})


def make_vec(name: str, /, num_envs: int, **kwargs) -> DACVectorEnv:
    """``gymnasium.make_vec`` by CLI task name: ``num_envs`` envs stepped as one batch."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; accepted: {sorted(TASKS)}")
    env_id, fixed, _ = TASKS[name]
    return gym.make_vec(env_id, num_envs=num_envs, **{**fixed, **kwargs})


__all__ = ["DACEnv", "DACVectorEnv", "KEYWORDS", "METHODS", "SYSTEMS", "TASKS", "make", "make_vec"]
