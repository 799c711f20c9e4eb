"""torque_noise: Gaussian noise of this standard deviation added to the commanded input (N.m;
N on the cart), drawn from the row's generator."""
from __future__ import annotations

import numpy as np

from ..config import number
from .base import Component


class TorqueNoise(Component):
    KEYWORDS = ("torque_noise",)

    def __init__(self, sigma: float):
        self.sigma = sigma

    @classmethod
    def build(cls, cfg, torque_noise=None):
        cfg.torque_noise = sigma = number("torque_noise", torque_noise, positive=False, optional=True)
        return cls(sigma) if sigma else None

    def disturb(self, loop, u, rows):
        u, rngs = np.array(u, float), loop.state.rngs
        for i in rows:
            u[i] = u[i] + rngs[i].normal(0.0, self.sigma, u[i].shape)
        return u
