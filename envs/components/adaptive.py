"""adaptive: the LHS runs on a model of its own whose body scales follow the Lyapunov estimate
of dacph.adaptive.ScaleEstimator, updated every period from the measured q, qdot, qddot and the
input the controller commanded; every episode starts from the nominal model."""
from __future__ import annotations

import numpy as np

from dacph import MechanicalPH

from ..config import number, refuse_unless, switch
from .base import Component


class Adaptive(Component):
    KEYWORDS = ("adaptive", "adaptation_gain")
    wants_u_known = True

    def __init__(self, gain: float):
        self.gain = gain

    @classmethod
    def build(cls, cfg, adaptive=None, adaptation_gain=None):
        adaptive = switch("adaptive", adaptive)
        refuse_unless(adaptive, "adaptive=True", adaptation_gain=adaptation_gain)
        if not adaptive:
            return None
        if cfg.lhs_kind == "energy":
            raise ValueError("adaptive applies to the momentum and computed-torque LHS laws, "
                             "not the energy-shaping swing-up law")
        if cfg.system == "cartpole":
            raise ValueError("adaptive applies to the momentum and computed-torque LHS laws; "
                             "the cart-pole's LQR is designed once on the nominal model")
        return cls(20.0 if adaptation_gain is None else number("adaptation_gain", adaptation_gain))

    def bind(self, loop):
        from dacph.adaptive import ScaleEstimator  # noqa: PLC0415

        cfg, S = loop.cfg, loop.state
        loop.lhs_models = [MechanicalPH.from_mjcf(cfg.model_path) for _ in range(loop.N)]
        est = [ScaleEstimator(ph, gain=self.gain) for ph in loop.lhs_models]
        S.features["adaptive"] = {"estimators": est, "theta0": est[0].theta.copy()}
        S.laws = [cfg.make_law(cfg.gains, integrator=cfg.integrator, ph=ph, record=False)
                  for ph in loop.lhs_models]
        loop.shared_law = loop.N == 1

    def reset(self, loop, i, rng):
        f = loop.state.features["adaptive"]
        f["estimators"][i].theta = f["theta0"].copy()
        loop.lhs_models[i].set_body_scales(f["estimators"][i].scales)

    def after_plant(self, loop, qacc, rows):
        S = loop.state
        m, est = S.now, S.features["adaptive"]["estimators"]
        for i in rows:  # adapt each row's model on this period's balance
            est[i].update(m.qm[i], m.qdotm[i], qacc[i], S.u_known[i], loop.Ts)
            loop.lhs_models[i].set_body_scales(np.maximum(est[i].scales, 0.05))

    def info(self, loop, info):
        info["theta_hat"] = np.array([e.scales for e in loop.state.features["adaptive"]["estimators"]])
