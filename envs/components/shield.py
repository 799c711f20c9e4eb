"""shield='cbf': a CBF-QP safety filter (dacph.shield, proxsuite) on the input, keeping
|q| <= shield_limit from the measured state; info says whether it intervened, whether the
input box could not meet a barrier, the QP's time and whether the limit was crossed."""
from __future__ import annotations

import numpy as np

from ..config import is_pair, number, refuse_unless
from .base import Component

#: a shield QP's slack above this (rad/s^2) means the input box could not meet a barrier
SHIELD_SLACK_TOL = 1e-3
#: the shield's defaults: HOCBF class-K gains (a1, a2) in 1/s and the margin in rad/s^2
#: (zero hard violations over 50 episodes of uniformly random inputs on the pendulum and arm2)
SHIELD_GAINS, SHIELD_MARGIN = (2.0, 2.0), 0.5
_KEYS = ("shield_intervened", "shield_infeasible", "shield_solve_time_s", "shield_violation")


class Shield(Component):
    KEYWORDS = ("shield", "shield_limit", "shield_gains", "shield_margin")
    STEP_INFO = _KEYS

    def __init__(self, limit, a1, a2, margin, cfg):
        self.kw = dict(limit=limit, a1=a1, a2=a2, margin=margin)
        self.ph, self.u_low, self.u_high = cfg.ph, cfg.u_low, cfg.u_high

    @classmethod
    def build(cls, cfg, shield=None, shield_limit=None, shield_gains=None, shield_margin=None):
        refuse_unless(shield is not None, "shield='cbf'", shield_limit=shield_limit,
                      shield_gains=shield_gains, shield_margin=shield_margin)
        if shield is None:
            return None
        if shield != "cbf":
            raise ValueError(f"unknown shield {shield!r}; accepted: 'cbf' (or None)")
        if cfg.system == "cartpole":
            raise ValueError("shield='cbf' needs a fully actuated system (pendulum, arm2, "
                             "chain); the cart-pole's pole has no input of its own")
        gains = SHIELD_GAINS if shield_gains is None else shield_gains
        if not is_pair(gains):
            raise ValueError(f"shield_gains must be a pair (a1, a2) of numbers > 0, got {gains!r}")
        limit = cfg.task.soft_limit if shield_limit is None else shield_limit
        try:
            limit = np.asarray(limit, float)
        except (TypeError, ValueError):
            raise ValueError(f"shield_limit must be rad, a scalar or one per joint, got "
                             f"{limit!r}") from None
        if limit.ndim and limit.shape != (cfg.n,):
            raise ValueError(f"shield_limit must be a scalar or {cfg.n} numbers, got {limit!r}")
        out = cls(limit, number("shield_gains[0]", gains[0]), number("shield_gains[1]", gains[1]),
                  number("shield_margin", SHIELD_MARGIN if shield_margin is None else shield_margin,
                         positive=False), cfg)
        out._shield()  # checks the limit
        return out

    def _shield(self):
        from dacph.shield import CBFShield  # noqa: PLC0415 (proxsuite only when shielding)

        return CBFShield(self.ph, u_low=self.u_low, u_high=self.u_high, **self.kw)

    def bind(self, loop):
        N = loop.N
        loop.state.features["shield"] = {"filters": [self._shield() for _ in range(N)],
                                         **{k: np.zeros(N, bool) for k in _KEYS[:2]},
                                         "shield_solve_time_s": np.zeros(N)}

    def filter(self, loop, u, rows):
        f, m = loop.state.features["shield"], loop.state.now
        u = np.array(u, float)
        for k in _KEYS[:3]:
            f[k] = np.zeros_like(f[k])
        for i in rows:
            r = f["filters"][i].filter(m.qm[i], m.qdotm[i], u[i])
            u[i] = r.u
            f["shield_intervened"][i], f["shield_infeasible"][i] = r.intervened, r.slack > SHIELD_SLACK_TOL
            f["shield_solve_time_s"][i] = r.solve_time_s
        return u

    def info(self, loop, info):
        f = loop.state.features["shield"]
        s = f["filters"][0]
        info.update({k: f[k] for k in _KEYS[:3]})
        info["shield_violation"] = (np.abs(info["qpos"][:, s.dofs]) > s.limit).any(axis=1)
