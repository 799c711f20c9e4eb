"""obs_noise: Gaussian measurement noise on q and qdot (one standard deviation, or a pair),
drawn from the row's generator at every new state; the controller (the LHS, the policy, the
oracle, the shield) sees the noisy state, the cost and the port the true one."""
from __future__ import annotations

import numpy as np

from ..config import is_pair, number
from .base import Component


class ObsNoise(Component):
    KEYWORDS = ("obs_noise",)

    def __init__(self, s_q: float, s_v: float):
        self.s_q, self.s_v = s_q, s_v

    @classmethod
    def build(cls, cfg, obs_noise=None):
        cfg.obs_noise = None
        if obs_noise is None:
            return None
        pair = obs_noise if is_pair(obs_noise) else (obs_noise, obs_noise)
        cfg.obs_noise = (number("obs_noise[0] (std of q)", pair[0], positive=False),
                         number("obs_noise[1] (std of qdot)", pair[1], positive=False))
        return cls(*cfg.obs_noise)

    def bind(self, loop):
        z = np.zeros((loop.N, loop.cfg.n))
        loop.state.features["obs_noise"] = {"q": z, "qdot": z.copy()}

    def measure(self, loop, m, fresh):
        f, rngs, n = loop.state.features["obs_noise"], loop.state.rngs, loop.cfg.n
        Qm, QDm = f["q"].copy(), f["qdot"].copy()  # rows not measured anew keep theirs
        for i in fresh:
            Qm[i] = m.q[i] + rngs[i].normal(0.0, self.s_q, n)
            QDm[i] = m.qdot[i] + rngs[i].normal(0.0, self.s_v, n)
        f["q"], f["qdot"] = Qm, QDm
        m.qm, m.qdotm, m.pm = Qm, QDm, loop.ph.momentum_batch(Qm, QDm)
