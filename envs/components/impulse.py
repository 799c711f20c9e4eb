"""impulse (magnitude, interval s): a push of +-magnitude on every joint, its signs drawn from
the row's generator, for one control period every interval seconds."""
from __future__ import annotations

from ..config import is_pair, number
from .base import Component


class Impulse(Component):
    KEYWORDS = ("impulse",)

    def __init__(self, magnitude: float, every: int):
        self.magnitude, self.every = magnitude, every

    @classmethod
    def build(cls, cfg, impulse=None):
        cfg.impulse = None
        if impulse is None:
            return None
        if not is_pair(impulse):
            raise ValueError(f"impulse must be a pair (magnitude, interval s): a push of "
                             f"+-magnitude on every joint for one control period every "
                             f"interval seconds, got {impulse!r}")
        mag = number("impulse[0] (magnitude)", impulse[0])
        every = number("impulse[1] (interval s)", impulse[1])
        steps = int(round(every / cfg.control_period))
        if steps < 1:
            raise ValueError(f"impulse interval must be at least one control period "
                             f"({cfg.control_period} s), got {every!r}")
        cfg.impulse = (mag, steps)
        return cls(mag, steps)

    def bind(self, loop):
        loop.state.features["impulse"] = []  # the rows pushed during this period

    def disturb(self, loop, u, rows):
        S, n, pushed = loop.state, loop.cfg.n, []
        for i in rows:
            if S.steps[i] % self.every == self.every - 1:
                loop.plants.plants[i].push(self.magnitude * S.rngs[i].choice((-1.0, 1.0), size=n))
                pushed.append(i)
        S.features["impulse"] = pushed
        return u

    def after_period(self, loop, rows):  # a push lasts one period
        for i in loop.state.features["impulse"]:
            loop.plants.plants[i].push(None)
