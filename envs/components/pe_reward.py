"""pe_weight, pe_window: the R^PE reward term, beta x the window mean of |Phi|_F^2 with Phi the
adaptive LHS's regressor on the measured state and the period's qddot (envs.excitation.PEReward);
a training aid, stripped at evaluation."""
from __future__ import annotations

import numpy as np

from ..excitation import PEReward as Term
from .base import Component


class PEReward(Component):
    KEYWORDS = ("pe_weight", "pe_window")

    def __init__(self, weight, window):
        self.weight, self.window = weight, window

    @classmethod
    def build(cls, cfg, pe_weight=None, pe_window=None):
        if pe_weight is None:
            if pe_window is not None:
                raise ValueError("pe_window applies with pe_weight only")
            return None
        Term(cfg.ph, weight=pe_weight, window=pe_window, control_period=cfg.control_period)
        return cls(pe_weight, pe_window)

    def bind(self, loop):
        loop.state.features["pe"] = {
            "terms": [Term(loop.ph, weight=self.weight, window=self.window,
                           control_period=loop.Ts) for _ in range(loop.N)],
            "value": np.zeros(loop.N)}

    def reset(self, loop, i, rng):
        loop.state.features["pe"]["terms"][i].reset()

    def after_plant(self, loop, qacc, rows):
        f, m = loop.state.features["pe"], loop.state.now
        value = np.zeros(loop.N)
        for i in rows:  # on the measured state at the period's start
            value[i] = f["terms"][i](m.qm[i], m.qdotm[i], qacc[i])
        f["value"] = value

    def reward(self, loop, terms):
        terms["pe"] = loop.state.features["pe"]["value"]
