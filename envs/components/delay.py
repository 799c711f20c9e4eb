"""delay: the command reaches the plant this many control periods after it is sent (a delay
line per row, cleared at each episode's start)."""
from __future__ import annotations

import numpy as np

from .base import Component


class Delay(Component):
    KEYWORDS = ("delay",)

    def __init__(self, periods: int):
        self.periods = periods

    @classmethod
    def build(cls, cfg, delay=None):
        delay = 0 if delay is None else delay
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or not 0 <= delay <= 100:
            raise ValueError(f"delay must be a whole number of control periods in 0..100, got "
                             f"{delay!r}")
        cfg.delay = int(delay)
        return cls(int(delay)) if delay else None

    def bind(self, loop):  # the delay line, oldest first
        loop.state.features["delay"] = np.zeros((self.periods, loop.N, loop.plants.U.shape[1]))

    def reset(self, loop, i, rng):
        loop.state.features["delay"][:, i] = 0.0

    def disturb(self, loop, u, rows):
        line, now = loop.state.features["delay"], np.array(u, float)
        u = now.copy()
        u[rows] = line[0, rows]
        line[:-1, rows] = line[1:, rows]
        line[-1, rows] = now[rows]
        return u
