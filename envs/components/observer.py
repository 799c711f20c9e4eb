"""observe='q': the controller measures q only, and a momentum observer (dacph.observer) per row
estimates p from it and the input the controller commanded, for the LHS, the policy's
observation and the oracle; info has the estimate's errors p_error and q_error."""
from __future__ import annotations

import numpy as np

from ..config import refuse_unless
from .base import Component


class Observer(Component):
    KEYWORDS = ("observe", "observer_pole")
    wants_u_known = True

    def __init__(self, pole):
        self.pole = pole

    @classmethod
    def build(cls, cfg, observe=None, observer_pole=None):
        if observe not in (None, "state", "q"):
            raise ValueError(f"unknown observe {observe!r}; accepted: 'state' (q and qdot "
                             f"measured, the default) or 'q' (q only, p from an observer)")
        refuse_unless(observe == "q", "observe='q'", observer_pole=observer_pole)
        if observe != "q":
            return None
        out = cls(observer_pole)
        out._observer(cfg.ph, cfg.control_period)  # checks the pole
        return out

    def _observer(self, ph, Ts):
        from dacph.observer import DEFAULT_POLE, MomentumObserver  # noqa: PLC0415

        return MomentumObserver(ph, Ts, pole=DEFAULT_POLE if self.pole is None else self.pole)

    def bind(self, loop):
        z = np.zeros((loop.N, loop.cfg.n))
        loop.state.features["observer"] = {
            "observers": [self._observer(loop.ph, loop.Ts) for _ in range(loop.N)],
            "q": z, "p": z.copy(), "qdot": z.copy()}

    def measure(self, loop, m, fresh):
        f, S, ph = loop.state.features["observer"], loop.state, loop.ph
        Q, P, QD = f["q"].copy(), f["p"].copy(), f["qdot"].copy()
        for i in fresh:
            obs = f["observers"][i]
            Q[i], P[i] = obs.reset(m.qm[i]) if S.steps[i] == 0 else obs.update(m.qm[i], S.u_known[i])
            QD[i] = ph.velocity(Q[i], P[i])
        f["q"], f["p"], f["qdot"] = Q, P, QD
        m.qm, m.pm, m.qdotm = Q, P, QD

    def info(self, loop, info):
        now = loop.state.now
        info["p_error"], info["q_error"] = now.pm - now.p, now.qm - now.q
