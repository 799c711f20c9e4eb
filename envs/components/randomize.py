"""randomize: the plant's friction drawn per episode, each field uniform in its (low, high)."""
from __future__ import annotations

from dataclasses import replace

from .base import Component

RANDOMIZABLE = ("viscous", "coulomb", "armature", "gear_error", "actuator_lag", "bias")


class Randomize(Component):
    KEYWORDS = ("randomize",)

    def __init__(self, ranges: dict):
        self.ranges = sorted(ranges.items())  # drawn in this order, from the row's generator

    @classmethod
    def build(cls, cfg, randomize=None):
        ranges = dict(randomize or {})
        for key, span in ranges.items():
            if key not in RANDOMIZABLE:
                raise ValueError(f"cannot randomize {key!r}; accepted: {RANDOMIZABLE}")
            lo, hi = span
            if not lo <= hi:
                raise ValueError(f"randomize[{key!r}] needs low <= high, got {span!r}")
        cfg.randomize = ranges
        return cls(ranges) if ranges else None

    def episode(self, loop, i, rng, friction):
        for key, (lo, hi) in self.ranges:
            friction = replace(friction, **{key: float(rng.uniform(lo, hi))})
        return friction
