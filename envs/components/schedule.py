"""gain_schedule (pi_K): the action gains one component that picks the next period's LHS design
from a list of gain pairs (the pick's range [-1, 1] cut into equal bins), the observation the
active design (in [-1, 1]), and the reward a ``switch`` term of -switch_penalty per change of
design. Episodes start on the first design; the lhs and oracle references run on it fixed."""
from __future__ import annotations

import numpy as np

from ..config import number, refuse_unless
from .base import Component


class Schedule(Component):
    KEYWORDS = ("gain_schedule", "switch_penalty")
    obs_dims = action_dims = 1
    action_doc = "then the gain schedule's pick in [-1, 1]"
    action_low, action_high = np.array([-1.0]), np.array([1.0])

    def __init__(self, designs: list, penalty: float):
        self.designs, self.penalty = designs, penalty

    @classmethod
    def build(cls, cfg, gain_schedule=None, switch_penalty=None):
        refuse_unless(gain_schedule is not None, "gain_schedule", switch_penalty=switch_penalty)
        if gain_schedule is None:
            return None
        if cfg.method not in ("dac", "residual"):
            raise ValueError(f"gain_schedule applies to methods dac and residual (their input "
                             f"follows Pi_c), got method {cfg.method!r}")
        if cfg.system == "cartpole" or cfg.lhs_kind == "energy":
            raise ValueError("gain_schedule applies to the momentum and computed-torque laws, "
                             "not the cart-pole's LQR or the energy-shaping swing-up law")
        if cfg.given_gains is not None:
            raise ValueError("give the designs in gain_schedule (its first is the starting one), "
                             "not gains as well")
        if cfg.integrator not in (False, None, "off"):
            raise ValueError("gain_schedule runs without the integrator (each design would need "
                             "its own integrator state)")
        if not isinstance(gain_schedule, (list, tuple)) or not 2 <= len(gain_schedule) <= 8:
            raise ValueError(f"gain_schedule must be a list of 2 to 8 gain pairs, got "
                             f"{gain_schedule!r}")
        for i, g in enumerate(gain_schedule):  # each design checked as gains are
            try:
                cfg.make_law(g, record=False)
            except ValueError as e:
                raise ValueError(f"gain_schedule[{i}]: {e}") from None
        cfg.lhs, cfg.gains = cfg.make_law(gain_schedule[0]), tuple(gain_schedule[0])
        return cls([tuple(g) for g in gain_schedule],
                   number("switch_penalty", 0.1 if switch_penalty is None else switch_penalty,
                          positive=False))

    def bind(self, loop):
        N, tables = loop.N, {}
        for ph in loop.lhs_models:  # one list of laws per LHS model (per row when adaptive)
            if id(ph) not in tables:
                tables[id(ph)] = [loop.cfg.make_law(g, ph=ph, record=False) for g in self.designs]
        loop.state.features["schedule"] = {
            "laws": [tables[id(ph)] for ph in loop.lhs_models], "active": np.zeros(N, np.int64),
            "pick": np.zeros(N, np.int64), "switched": np.zeros(N, bool)}
        loop.shared_law = N == 1

    def reset(self, loop, i, rng):
        f = loop.state.features["schedule"]
        f["active"][i] = 0
        loop.state.laws[i] = f["laws"][i][0]

    def pick(self, a_k) -> np.ndarray:
        """The designs that the schedule's action components ``a_k`` in [-1, 1] pick."""
        d = len(self.designs)
        pick = np.floor((np.clip(np.asarray(a_k, float), -1.0, 1.0) + 1.0) / 2.0 * d)
        return np.clip(pick, 0, d - 1).astype(np.int64)

    def action(self, loop, a):
        loop.state.features["schedule"]["pick"] = self.pick(a[:, -1])
        return a[:, :-1]

    def design(self, loop, ok):
        f = loop.state.features["schedule"]
        f["switched"] = np.zeros(loop.N, bool)
        for i in ok:  # the next period's Pi_c comes from the picked design
            pick = f["pick"][i]
            f["switched"][i], f["active"][i] = pick != f["active"][i], pick
            loop.state.laws[i] = f["laws"][i][pick]

    def reward(self, loop, terms):
        terms["switch"] = -self.penalty * loop.state.features["schedule"]["switched"].astype(float)

    def obs(self, loop):
        return (2.0 * loop.state.features["schedule"]["active"] / (len(self.designs) - 1) - 1.0)[:, None]

    def info(self, loop, info):
        info["gain_design"] = loop.state.features["schedule"]["active"].copy()
