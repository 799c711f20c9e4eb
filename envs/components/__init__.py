"""The environment's optional features, one component each (the interface: base.py).

``COMPONENTS`` is the registry: the control loop builds each from its keywords and calls the
hooks of those in use in this order (so, within a stage, the draws from a row's generator come
in this order too). A new feature is one file here and one entry below.
"""
from .adaptive import Adaptive
from .certificate import Certificate
from .base import HOOKS, Component
from .delay import Delay
from .energy import ENERGY_KEYS, Energy
from .excitation import Excitation
from .impulse import Impulse
from .mass import MassScale
from .obs_noise import ObsNoise
from .observer import Observer
from .pe_reward import PEReward
from .randomize import RANDOMIZABLE, Randomize
from .schedule import Schedule
from .shield import Shield
from .swingup import Swingup
from .torque_noise import TorqueNoise

COMPONENTS = (Randomize, MassScale, Adaptive, Excitation, PEReward, Schedule, Shield, Delay,
              TorqueNoise, Impulse, ObsNoise, Observer, Swingup, Energy, Certificate)

__all__ = ["COMPONENTS", "ENERGY_KEYS", "HOOKS", "RANDOMIZABLE", "Component"]
