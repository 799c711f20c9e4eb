"""certificate: the LHS design's Lyapunov function along every rollout.

Each law states the function its design makes decrease (``lyapunov_batch``): V = x^T P x with
K_s^T P + P K_s = -I for the momentum law (x = (e_q, e_p)) and computed torque (x = (e_q,
e_qdot)), the Riccati solution of the cart-pole's LQR, and (E - E*)^2 / 2 for the swing-up's
energy pump. Info ``lyapunov`` is V of the law that acted over the period, on the state the
period ended in; ``lyapunov_change`` is V there minus V of the same law at the period's start
(nan on an episode's first state). The function is the design's on the nominal, conservative
model: a rollout where the RHS (friction, gear error) or the input's saturation defeats the
design shows increases.
"""
from __future__ import annotations

import numpy as np

from ..config import switch
from .base import Component


def _values(laws, m, rows) -> np.ndarray:
    """V of ``laws[i]`` at row i of the period ``m``, for i in ``rows`` (one call per law)."""
    out = np.full(len(laws), np.nan)
    groups: dict[int, list] = {}
    for i in rows:
        groups.setdefault(id(laws[i]), [laws[i], []])[1].append(i)
    for law, idx in groups.values():
        r = np.array(idx)
        ref = m.ref
        if np.ndim(ref.q) == 2:
            ref = type(ref)(ref.q[r], ref.qdot[r], ref.qddot[r])
        out[r] = law.lyapunov_batch(m.q[r], m.p[r], ref, m.qdot[r])
    return out


class Certificate(Component):
    KEYWORDS = ("certificate",)

    @classmethod
    def build(cls, cfg, certificate=None):
        on = switch("certificate", certificate,
                    "the LHS design's Lyapunov function along the rollout, info lyapunov")
        return cls() if on else None

    def bind(self, loop):
        loop.state.features["certificate"] = {"acting": list(loop.state.laws),
                                              "start": np.full(loop.N, np.nan),
                                              "fresh": np.ones(loop.N, bool)}

    def reset(self, loop, i, rng):
        loop.state.features["certificate"]["fresh"][i] = True

    def info(self, loop, info):
        f, S = loop.state.features["certificate"], loop.state
        m, N = S.now, loop.N
        rows = np.arange(N)
        after = _values(f["acting"], m, rows)  # the law of the period just run, at its end
        change = np.where(f["fresh"], np.nan, after - f["start"])
        f["acting"] = list(S.laws)  # the next period's laws, from here
        f["start"] = _values(f["acting"], m, rows)
        f["fresh"] = np.zeros(N, bool)
        info["lyapunov"] = np.where(np.isnan(change), f["start"], after)
        info["lyapunov_change"] = change
