"""The public contract: what an outside method (``dacph score``) sees of a task.

An outside policy runs on the ``dac`` environment semantics: its action is the physical input
u (N.m on the joints, N on the cart), inside the action space; its observation is what the
``dac`` method observes, the flat array (q, p, Pi_c), with (q_d, p_d) before Pi_c where the
task's target moves. Its ``info`` holds only the keys of ``PUBLIC_INFO``, which a real
controller could know: the measured state, the target, the LHS model's terms and the task's
cost. Everything the plant's unknown right-hand side makes (the oracle's input u* and the port
output Pi and its error, which carry the true friction) is removed (``PRIVILEGED``): reading one
raises a KeyError that names it. The built-in ``lhs`` and ``oracle`` read the full info through
their own path (``agents.baselines``), never through this one.

``PublicInfo`` is that view of one info (a single env's, or a vector env's batch);
``PublicEnv`` is a Gymnasium env whose ``reset`` and ``step`` return it, built around a task's
environment that it keeps to itself (the plant and its friction are not among its attributes).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

#: the info keys an outside method sees, with what they are
PUBLIC_INFO: dict[str, str] = {
    "x": "(q, p): the measured state (rad, kg.m^2/s; m and kg.m/s on the cart)",
    "x_d": "(q_d, p_d): the target",
    "e_q": "q - q_d (rad; m on the cart)",
    "qpos": "q (rad; m)", "qvel": "qdot (rad/s; m/s)",
    "pi_c": "Pi_c of the step just taken: the LHS design's desired port output (N.m)",
    "next_pi_c": "Pi_c at the state just returned (what the next action should realize)",
    "next_u_lhs": "u = B^+ Pi_c at the state just returned: the LHS law with friction ignored",
    "u": "the input the actuators applied at the step just taken (after saturation)",
    "cost": "the task's evaluation cost of the step just taken (the score sums it)",
    "reward_terms": "the training reward's terms of the step just taken",
    "H": "the stored energy at the state just returned (J), from the model",
    "time": "s since the episode's start",
    "constraint_violation": "how far q is past the soft limits", "soft_violation": "q past them",
    "diverged": "the simulation diverged (the episode ends)",
    "stale_state": "the state was not simulated (after a divergence)",
}
#: the info keys removed for an outside method, with why
PRIVILEGED: dict[str, str] = {
    "next_u_oracle": "the oracle's next input u* = B^+ (Pi_c - tau_f), from the true friction",
    "u_oracle": "the oracle's input u* at the step just taken, from the true friction",
    "pi": "the port output Pi measured through the plant's true acceleration (it carries the "
          "RHS)",
    "e_pi": "Pi - Pi_c, the RHS's effect on the port",
    "unattainable_e_pi": "the unactuated part of Pi - Pi_c (from the RHS)",
}


def _why(key: str) -> str:
    if key in PRIVILEGED:
        return f"it is privileged: {PRIVILEGED[key]}"
    return "it is not part of the public contract (envs.public.PUBLIC_INFO)"


class PublicInfo(dict):
    """``info`` with only the ``PUBLIC_INFO`` keys (a dict: a wrapper may add its own);
    reading a withheld key raises a KeyError naming it and why it is withheld."""

    def __init__(self, info: Mapping[str, Any]) -> None:
        super().__init__((k, v) for k, v in info.items() if k in PUBLIC_INFO)

    def __missing__(self, key: str) -> Any:
        raise KeyError(f"info[{key!r}] is withheld from outside methods: {_why(key)}; an "
                       f"outside method sees {', '.join(self)} (docs/your-method.md)")


class PublicEnv(gym.Env):
    """``env`` whose ``reset`` and ``step`` return a ``PublicInfo``, with ``env``'s spaces,
    and metadata; the wrapped environment itself is not reachable from it."""

    def __init__(self, env: gym.Env) -> None:
        self.__hidden = env
        self.action_space = env.action_space
        self.observation_space = env.observation_space
        self.metadata = env.metadata
        self.render_mode = None
        self.spec = None  # the wrapped env's spec holds the design's keywords, friction included
        self.task_id = getattr(env.spec, "id", None)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.__hidden.reset(seed=seed, options=options)
        return obs, PublicInfo(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.__hidden.step(action)
        return obs, reward, terminated, truncated, PublicInfo(info)

    def close(self) -> None:
        self.__hidden.close()

    def __repr__(self) -> str:
        return f"PublicEnv({self.task_id})"
