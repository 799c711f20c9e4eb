"""randomize: the plant's friction, and the LHS design, drawn per episode.

Friction fields (``FRICTION_FIELDS``): each uniform in its (low, high), drawn in the fields'
sorted order from the row's generator. The design (``DESIGN_FIELDS``), drawn after them:

- ``gain_speed``: (low, high), 0 < low <= high: the design made this many times as fast
  (``EnvConfig.design``: (K21, K22) -> (s^2 K21, s K22); the cart-pole's LQR R / s^4), s
  log-uniform in [low, high];
- ``integrator``: p in [0, 1], the probability that the episode's design has the integrator
  on (the design's own, or the paper's K_I where it has none; scaled with the speed).

The drawn design reaches the policy only as it reaches it otherwise: through Pi_c (and the
lhs and oracle references follow it, as they follow the design in use). Info ``lhs_design``:
the episode's ``gain_speed`` (when drawn) and ``integrator`` (1.0 on, 0.0 off); the
evaluation's episode metrics carry them as ``lhs_design_gain_speed`` and
``lhs_design_integrator`` (eval.csv). The
design is drawn on the momentum, computed-torque and cart-pole LQR laws, for the methods that
run on the LHS (dac, residual), and not with the gain schedule or the adaptive LHS (each picks
the law of a row itself).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .base import Component

FRICTION_FIELDS = ("viscous", "coulomb", "armature", "gear_error", "actuator_lag", "bias")
DESIGN_FIELDS = ("gain_speed", "integrator")
RANDOMIZABLE = FRICTION_FIELDS + DESIGN_FIELDS


def _finite(x) -> bool:
    return (isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
            and math.isfinite(float(x)))


class Randomize(Component):
    KEYWORDS = ("randomize",)

    def __init__(self, ranges: dict, speed, p_integrator):
        self.ranges = sorted(ranges.items())  # drawn in this order, from the row's generator
        self.speed, self.p_integrator = speed, p_integrator  # the design's (None: not drawn)
        self.draws_design = speed is not None or p_integrator is not None

    @classmethod
    def build(cls, cfg, randomize=None):
        given = dict(randomize or {})
        for key, span in given.items():
            if key not in RANDOMIZABLE:
                raise ValueError(f"cannot randomize {key!r}; accepted: {RANDOMIZABLE}")
            if key == "integrator":
                continue
            lo, hi = span
            if not lo <= hi:
                raise ValueError(f"randomize[{key!r}] needs low <= high, got {span!r}")
        ranges = {k: v for k, v in given.items() if k in FRICTION_FIELDS}
        speed, p = given.get("gain_speed"), given.get("integrator")
        if speed is not None:
            lo, hi = speed
            if not (_finite(lo) and _finite(hi) and 0 < lo):
                raise ValueError(f"randomize['gain_speed'] needs finite numbers 0 < low <= high "
                                 f"(the design's speed factor), got {speed!r}")
            speed = (float(lo), float(hi))
        if p is not None and not (_finite(p) and 0 <= p <= 1):
            raise ValueError(f"randomize['integrator'] must be a probability in [0, 1] (of the "
                             f"integrator on in an episode), got {p!r}")
        comp = cls(ranges, speed, None if p is None else float(p))
        if comp.draws_design:
            comp._check_design(cfg, given)
        cfg.randomize = given
        return comp if given else None

    def _check_design(self, cfg, given) -> None:
        """Refuse a design draw where it does not apply; build the extreme designs so that a
        range the law refuses fails here (one line naming the range)."""
        if cfg.method not in ("dac", "residual"):
            raise ValueError(f"randomize {sorted(set(given) & set(DESIGN_FIELDS))} draws the LHS "
                             f"design: it applies to methods dac and residual (their input "
                             f"follows Pi_c), got method {cfg.method!r}")
        if cfg.lhs_kind == "energy":
            raise ValueError("randomize's design fields (gain_speed, integrator) apply to the "
                             "momentum, computed-torque and cart-pole LQR laws, not the "
                             "energy-shaping swing-up law")
        if self.p_integrator and cfg.system != "cartpole" and cfg.lhs_kind != "momentum":
            raise ValueError(f"randomize['integrator'] applies to the momentum law and the "
                             f"cart-pole's LQR (the laws with an integrator), got "
                             f"lhs={cfg.lhs_kind!r}; give integrator 0 or leave it out")
        speeds = self.speed or (1.0, 1.0)
        p = self.p_integrator
        ons = [cfg.integrating] if p is None else [False] * (p < 1) + [True] * (p > 0)
        for s in sorted(set(speeds)):
            for on in ons:
                try:
                    cfg.design(s, on)
                except ValueError as e:
                    raise ValueError(f"randomize {given!r}: the design at gain_speed {s:g}, "
                                     f"integrator {'on' if on else 'off'}: {e}") from None
        if self.p_integrator:
            cfg.integrating = True  # the integrator state runs wherever a row's design uses it

    def bind(self, loop):
        if not self.draws_design:
            return
        clash = [type(c).__name__ for c in loop.components
                 if type(c).__name__ in ("Schedule", "Adaptive")]
        if clash:
            raise ValueError("randomize's design fields (gain_speed, integrator) do not apply "
                             "with gain_schedule or adaptive (each picks a row's law itself)")
        loop.shared_law = loop.N == 1
        N = loop.N
        self._speed = np.ones(N)
        self._integrator = np.full(N, float(loop.cfg.integrating))
        self._base_on = bool(getattr(loop.cfg.lhs, "K_Ip", None) is not None)

    def episode(self, loop, i, rng, friction):
        for key, (lo, hi) in self.ranges:
            friction = replace(friction, **{key: float(rng.uniform(lo, hi))})
        if self.draws_design:
            s = (1.0 if self.speed is None else
                 float(np.exp(rng.uniform(np.log(self.speed[0]), np.log(self.speed[1])))))
            on = self._base_on if self.p_integrator is None else bool(
                rng.uniform() < self.p_integrator)
            self._speed[i], self._integrator[i] = s, float(on)
            loop.state.laws[i] = loop.cfg.design(s, on)
        return friction

    def info(self, loop, info):
        if self.draws_design:
            info["lhs_design"] = {k: v.copy() for k, v in (
                ("gain_speed", self._speed), ("integrator", self._integrator))
                if self.speed is not None or k == "integrator"}
