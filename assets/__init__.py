"""MJCF models of the benchmark systems, and the names code uses to address them.

Every MJCF name used in code lives here, one constants class per model, so a renamed joint
breaks in one place. The n-link chain is generated in code (``envs.models.chain_xml``).
"""
from __future__ import annotations

from pathlib import Path

ASSET_DIR = Path(__file__).resolve().parent


class Pendulum:
    """``pendulum.xml``: the paper's inverted pendulum (Sec. 4)."""

    path = ASSET_DIR / "pendulum.xml"
    joint = "hinge"
    body = "pole"
    actuator = "torque"
    mass = 1.0  # kg
    length = 1.0  # m
    damping = 0.1  # N.m.s


class CartPole:
    """``cartpole.xml``: cart on a slider, pole on a hinge, force on the cart."""

    path = ASSET_DIR / "cartpole.xml"
    slider = "slider"
    hinge = "hinge"
    bodies = ("cart", "pole")
    actuator = "force"


class Arm2:
    """``arm2.xml``: planar 2-link arm in the vertical x-z plane."""

    path = ASSET_DIR / "arm2.xml"
    joints = ("joint1", "joint2")
    bodies = ("link1", "link2")
    actuators = ("tau1", "tau2")
    tip_site = "tip"


def asset_path(name: str) -> Path:
    """Path of a built-in MJCF by model name (``pendulum``, ``cartpole``, ``arm2``)."""
    paths = {"pendulum": Pendulum.path, "cartpole": CartPole.path, "arm2": Arm2.path}
    if name not in paths:
        raise ValueError(f"unknown model {name!r}; built-in models: {sorted(paths)}")
    return paths[name]
