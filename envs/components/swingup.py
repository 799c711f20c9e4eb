"""The swing-up: the energy-shaping law's switch state and dm_control's swing-up reward.

With lhs='energy' (dacph.swingup.EnergyShapingLHS) each row is pumping or balancing; the mode
lives here, per row, and advances with the law's hysteresis on every measured state (episodes
start pumping), and the row's LHS law for the period is the mode's (``state.laws``). On the
swing-up tasks (task='swingup') info ``dmc_reward`` is dm_control's swing-up reward of the
step, in [0, 1], on the same state as the cost. Built from the configuration alone (no
keywords of its own); info ``swingup_mode``: 0 pumping, 1 balancing.
"""
from __future__ import annotations

import numpy as np

from dacph.swingup import PUMP, EnergyShapingLHS

from .base import Component


class Swingup(Component):
    STEP_INFO = ("dmc_reward",)

    def __init__(self, law: EnergyShapingLHS | None, dmc):
        self.law, self.dmc = law, dmc

    @classmethod
    def build(cls, cfg):
        law = cfg.lhs if isinstance(cfg.lhs, EnergyShapingLHS) else None
        dmc = getattr(cfg.task, "dmc_reward_batch", None)
        if law is None and dmc is None:
            return None
        return cls(law, dmc)

    def bind(self, loop):
        loop.state.features["swingup"] = {"mode": np.zeros(loop.N, np.int64)}
        if self.law is not None:
            loop.state.laws = [self.law.pump] * loop.N
            loop.shared_law = loop.N == 1
        self.u_unit = 1.0 / np.abs(loop.ph.actuation.u_high)

    def reset(self, loop, i, rng):
        loop.state.features["swingup"]["mode"][i] = PUMP

    def measure(self, loop, m, fresh):
        if self.law is None:
            return
        f, laws = loop.state.features["swingup"], loop.state.laws
        mode = f["mode"].copy()
        mode[fresh] = self.law.next_mode(mode[fresh], m.qm[fresh], m.qdotm[fresh])
        f["mode"] = mode
        by_mode = self.law.laws()
        for i in fresh:
            laws[i] = by_mode[mode[i]]

    def info(self, loop, info):
        if self.law is not None:
            info["swingup_mode"] = loop.state.features["swingup"]["mode"].copy()
        if self.dmc is not None:
            info["dmc_reward"] = self.dmc(info["qpos"], info["qvel"], info["u"] * self.u_unit)
