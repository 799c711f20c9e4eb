"""Persistent excitation through the input (the paper's H4): delta_u and the R^PE reward term.

The paper proposes a bounded, persistently exciting delta_u(t) = eps(t) sum_i a_i sin(w_i t +
phi_i) added to the RL input (the safety filter then acts on u_RL + delta_u), and a reward term
R^PE = beta tr(Phi^T Phi) over the LHS regressors of a window [t - tau, t].

* :class:`Excitation` is delta_u: a multisine (``kind="multisine"``: ``components`` tones per
  input, frequencies log-spread over ``band`` with a random offset each episode, so they are
  incommensurate, random phases, a_i = amplitude / components, so |delta_u| <= amplitude) or a
  PRBS (``kind="prbs"``: +-amplitude, a new random sign every clock period 0.44 / band[1] s,
  the PRBS rule for a flat spectrum up to band[1]); ``decay`` (s) is eps(t) = exp(-t / decay),
  None for a constant envelope. Drawn per episode from the env's random generator.
* :class:`PEReward` is R^PE: beta times the window mean of |Phi_k|_F^2, Phi the regressor of
  ``dacph.adaptive.ScaleEstimator`` (body scales and viscous friction) at each step's measured
  state and acceleration. The mean over the window (not the sum) keeps beta's scale
  independent of tau.

Both are training aids: the training protocol applies them to training episodes only, and
evaluation runs without them (``experiments.evaluate.TRAINING_AIDS``).
"""
from __future__ import annotations

from collections import deque

import numpy as np

KINDS = ("multisine", "prbs")
DEFAULTS = {"band": (0.1, 2.0), "components": 5, "decay": None, "kind": "multisine"}


def _positive(name: str, v, *, allow_zero: bool = False) -> float:
    ok = (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
          and (v >= 0 if allow_zero else v > 0))
    if not ok:
        raise ValueError(f"{name} must be a finite number {'>= 0' if allow_zero else '> 0'}, "
                         f"got {v!r}")
    return float(v)


class Excitation:
    """delta_u of every control period (module docstring). ``spec``: an amplitude (input
    units: N.m, N on the cart; a number, or one per input) or a dict with ``amplitude`` and
    optionally ``band`` (lo, hi) Hz, ``components``, ``decay`` s and ``kind``."""

    def __init__(self, spec, *, n_inputs: int, control_period: float):
        d = dict(spec) if isinstance(spec, dict) else {"amplitude": spec}
        unknown = sorted(set(d) - {"amplitude", *DEFAULTS})
        if unknown:
            raise ValueError(f"unknown excitation keys {unknown}; accepted: amplitude, "
                             f"{', '.join(DEFAULTS)}")
        if "amplitude" not in d:
            raise ValueError("excitation needs an amplitude (input units, a number or one per "
                             "input)")
        d = {**DEFAULTS, **d}
        try:
            amp = np.broadcast_to(np.asarray(d["amplitude"], float), (n_inputs,)).copy()
        except (TypeError, ValueError):
            amp = None
        if (amp is None or isinstance(d["amplitude"], bool) or not np.isfinite(amp).all()
                or (amp < 0).any() or not (amp > 0).any()):
            raise ValueError(f"excitation amplitude must be finite numbers >= 0 (not all 0), one "
                             f"or {n_inputs}, got {d['amplitude']!r}")
        band = d["band"]
        if (not isinstance(band, (list, tuple)) or len(band) != 2
                or not all(isinstance(b, (int, float)) and not isinstance(b, bool) and np.isfinite(b)
                           for b in band) or not 0 < band[0] < band[1]):
            raise ValueError(f"excitation band must be (lo, hi) Hz with 0 < lo < hi, got {band!r}")
        nyquist = 0.5 / control_period
        if band[1] > nyquist:
            raise ValueError(f"excitation band's upper edge {band[1]} Hz is above the control "
                             f"rate's Nyquist frequency {nyquist:g} Hz")
        comps = d["components"]
        if isinstance(comps, bool) or not isinstance(comps, int) or not 1 <= comps <= 50:
            raise ValueError(f"excitation components must be a whole number in 1..50, got {comps!r}")
        if d["kind"] not in KINDS:
            raise ValueError(f"unknown excitation kind {d['kind']!r}; accepted: {KINDS}")
        self.decay = None if d["decay"] is None else _positive("excitation decay", d["decay"])
        self.amplitude, self.band, self.components, self.kind = amp, tuple(map(float, band)), comps, d["kind"]
        self.Ts, self.n = float(control_period), n_inputs
        self.clock = max(1, int(round(0.44 / band[1] / control_period)))  # PRBS clock, periods
        self.spec = {"amplitude": amp.tolist(), "band": list(self.band), "components": comps,
                     "decay": self.decay, "kind": self.kind}
        self._freq = self._phase = self._sign = None

    def new_episode(self, rng: np.random.Generator) -> None:
        lo, hi = self.band
        if self.kind == "multisine":  # log-spread tones, each shifted randomly within its slot
            slots = (np.arange(self.components)[None, :] + rng.uniform(0.1, 0.9, (self.n, self.components)))
            self._freq = 2 * np.pi * lo * (hi / lo) ** (slots / self.components)
            self._phase = rng.uniform(0.0, 2 * np.pi, (self.n, self.components))
        else:
            self._rng = rng
            self._sign = rng.choice((-1.0, 1.0), self.n)

    def __call__(self, step: int) -> np.ndarray:
        """delta_u over the period that starts at control step ``step``."""
        t = step * self.Ts
        env = 1.0 if self.decay is None else float(np.exp(-t / self.decay))
        if self.kind == "multisine":
            tones = np.sin(self._freq * t + self._phase).sum(axis=1) / self.components
            return env * self.amplitude * tones
        if step % self.clock == 0 and step > 0:
            self._sign = self._rng.choice((-1.0, 1.0), self.n)
        return env * self.amplitude * self._sign


class PEReward:
    """R^PE = weight x the mean of |Phi_k|_F^2 over the last ``window`` seconds (module
    docstring)."""

    def __init__(self, ph, *, weight, window, control_period: float):
        from dacph.adaptive import ScaleEstimator  # noqa: PLC0415

        self.weight = _positive("pe_weight", weight, allow_zero=True)
        window = 1.0 if window is None else _positive("pe_window", window)
        self.size = max(1, int(round(window / control_period)))
        if self.size > 10_000:
            raise ValueError(f"pe_window must span at most 10,000 control periods, got "
                             f"{window!r} s ({self.size} periods)")
        self.window = window
        self._phi = ScaleEstimator(ph).regressor
        self._energy: deque[float] = deque(maxlen=self.size)

    def reset(self) -> None:
        self._energy.clear()

    def __call__(self, q, qdot, qddot) -> float:
        Phi = self._phi(q, qdot, qddot)
        self._energy.append(float(np.sum(Phi * Phi)))
        return self.weight * float(np.mean(self._energy))
