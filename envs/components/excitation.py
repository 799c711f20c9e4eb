"""excitation: the persistent excitation delta_u added to the policy's input, before the shield
(envs.excitation.Excitation: a multisine or PRBS per row); a training aid, stripped at
evaluation. info["excitation"] is the period's delta_u."""
from __future__ import annotations

import numpy as np

from ..excitation import Excitation as Signal
from .base import Component


class Excitation(Component):
    KEYWORDS = ("excitation",)
    STEP_INFO = ("excitation",)

    def __init__(self, spec, cfg):
        self.spec, self.nu, self.Ts = spec, cfg.ph.actuation.B.shape[1], cfg.control_period

    @classmethod
    def build(cls, cfg, excitation=None):
        if excitation is None:
            return None
        Signal(excitation, n_inputs=cfg.ph.actuation.B.shape[1], control_period=cfg.control_period)
        return cls(excitation, cfg)

    def bind(self, loop):
        loop.state.features["excitation"] = {
            "signals": [Signal(self.spec, n_inputs=self.nu, control_period=self.Ts)
                        for _ in range(loop.N)],
            "delta": np.zeros((loop.N, self.nu))}

    def reset(self, loop, i, rng):
        loop.state.features["excitation"]["signals"][i].new_episode(rng)

    def command(self, loop, u, rows):
        f, steps = loop.state.features["excitation"], loop.state.steps
        delta = np.zeros((loop.N, self.nu))
        for i in rows:
            delta[i] = f["signals"][i](int(steps[i]))
        f["delta"] = delta
        return u + delta

    def info(self, loop, info):
        info["excitation"] = loop.state.features["excitation"]["delta"]
