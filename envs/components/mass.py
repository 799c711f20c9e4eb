"""mass_scale: the plant's bodies heavier or lighter than the controller's model (mass and
inertia x the scale; one number or one per body)."""
from __future__ import annotations

import numpy as np

from .base import Component


class MassScale(Component):
    KEYWORDS = ("mass_scale",)

    def __init__(self, scale: np.ndarray):
        self.scale = scale

    @classmethod
    def build(cls, cfg, mass_scale=None):
        cfg.mass_scale = None
        if mass_scale is None:
            return None
        bodies = cfg.plant0.model.nbody - 1
        try:
            scale = np.broadcast_to(np.asarray(mass_scale, float), (bodies,)).copy()
        except (TypeError, ValueError):
            scale = None
        if (scale is None or isinstance(mass_scale, bool) or not np.isfinite(scale).all()
                or (scale <= 0).any()):
            raise ValueError(f"mass_scale must be finite numbers > 0, one or {bodies} (one per "
                             f"body), got {mass_scale!r}")
        cfg.mass_scale = scale
        return cls(scale)

    def plant(self, plant):
        plant.model.body_mass[1:] *= self.scale
        plant.model.body_inertia[1:] *= self.scale[:, None]
