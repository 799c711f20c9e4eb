"""energy: the energy ledger of every row, info ``energy`` = {H, supplied, dissipated,
external, residual} in J, each from the episode's start.

H is the Hamiltonian of the Pinocchio model (info ``H``); supplied is the work of the actuator
forces the plant really applies (MuJoCo's qfrc_actuator, after the gear error, the lag and the
saturation, so it differs from the commanded u's); dissipated is the energy the plant's
friction takes out (viscous damping and frictionloss, from MuJoCo's joint forces); external
the work of the forces applied from outside (the friction's bias, the impulse pushes). The
plant accumulates them over its physics substeps (envs.plant.EnergyLedger) and
residual = H(t) - H(0) - supplied - external + dissipated
is what the ledger leaves unexplained: the integrator's energy error, the quadrature of the
dissipation, and anything the Pinocchio model does not hold (armature, the mass error of
mass_scale). With the ledger on a plant steps substep by substep (the same trajectory, bit
for bit, and slower).
"""
from __future__ import annotations

import numpy as np

from ..config import switch
from ..plant import EnergyLedger
from .base import Component

#: the ledger's entries, in info["energy"]
ENERGY_KEYS = ("H", "supplied", "dissipated", "external", "residual")


class Energy(Component):
    KEYWORDS = ("energy",)

    @classmethod
    def build(cls, cfg, energy=None):
        return cls() if switch("energy", energy, "the energy ledger, info energy") else None

    def plant(self, plant):
        plant.ledger = EnergyLedger()

    def bind(self, loop):
        loop.state.features["energy"] = {"H0": np.zeros(loop.N)}

    def reset(self, loop, i, rng):
        loop.plants.plants[i].ledger.reset()

    def info(self, loop, info):
        H, H0 = info["H"], loop.state.features["energy"]["H0"]
        ledgers = [p.ledger for p in loop.plants.plants]
        for i, led in enumerate(ledgers):
            if led.fresh:  # the episode's first state: H(0)
                H0[i], led.fresh = H[i], False
        supplied = np.array([led.supplied for led in ledgers])
        dissipated = np.array([led.dissipated for led in ledgers])
        external = np.array([led.external for led in ledgers])
        info["energy"] = {"H": H.copy(), "supplied": supplied, "dissipated": dissipated,
                          "external": external,
                          "residual": H - H0 - supplied - external + dissipated}
