"""Model files for the plants: the built-in MJCF assets and the generated n-link chain.

The chain is built with MuJoCo's ``MjSpec`` and written to a cache file, so Pinocchio (which
only reads files) parses exactly the model MuJoCo simulates.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import mujoco

from assets import asset_path

CHAIN_LINKS = range(2, 11)
LINK_LENGTH = 0.3  # m, every link (fixed, so light tip links do not make the chain stiff)
LINK_MASS = 0.3  # kg, every link
CHAIN_DAMPING = 0.02  # N.m.s, default viscous friction per joint
GRAVITY = 9.81


#: the smallest actuator range of a chain joint (N.m). Twice the holding torque alone gave the
#: tip 0.88 N.m, where an input error of 0.5 N.m (57 % of its range) cost the oracle 43x on
#: chain3 under every LHS design tried; with 3 N.m, 1.02x (the LQR design of the chain tasks)
CHAIN_MIN_TORQUE = 3.0


def chain_torque_limit(i: int, n_links: int) -> float:
    """Actuator range of joint i (N.m): twice the static torque that holds the links above it
    horizontal, so every reachable target is attainable with margin, and at least
    CHAIN_MIN_TORQUE."""
    links_above = n_links - i
    return max(2.0 * GRAVITY * LINK_MASS * LINK_LENGTH * links_above**2 / 2.0, CHAIN_MIN_TORQUE)


def chain_joint(i: int) -> str:
    return f"joint{i + 1}"


def chain_body(i: int) -> str:
    return f"link{i + 1}"


def chain_actuator(i: int) -> str:
    return f"tau{i + 1}"


def chain_spec(n_links: int) -> mujoco.MjSpec:
    """Planar n-link chain in the vertical x-z plane, pointing up at q = 0.

    Uniform links of length LINK_LENGTH and mass LINK_MASS, hinges about y with viscous
    damping CHAIN_DAMPING, one torque motor per joint (range chain_torque_limit), explicit
    inertials.
    """
    if n_links not in CHAIN_LINKS:
        raise ValueError(f"n_links must be an integer in 2..10, got {n_links!r}")
    spec = mujoco.MjSpec()
    spec.modelname = f"chain{n_links}"
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    length, mass = LINK_LENGTH, LINK_MASS
    inertia = mass * length**2 / 12.0
    parent, pos = spec.worldbody, [0.0, 0.0, 0.0]
    spec.worldbody.add_geom(name="base", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.04, 0, 0],
                            contype=0, conaffinity=0, rgba=[0.4, 0.4, 0.4, 1])
    for i in range(n_links):
        body = parent.add_body(name=chain_body(i), pos=pos)
        body.explicitinertial = True
        body.mass, body.ipos, body.inertia = mass, [0, 0, length / 2], [inertia, inertia, 1e-6]
        body.add_joint(name=chain_joint(i), type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
                       damping=CHAIN_DAMPING)
        body.add_geom(name=chain_body(i), type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      fromto=[0, 0, 0, 0, 0, length], size=[0.02, 0, 0], mass=0, contype=0,
                      conaffinity=0, rgba=[0.2 + 0.6 * i / n_links, 0.4, 0.8 - 0.6 * i / n_links, 1])
        act = spec.add_actuator(name=chain_actuator(i), target=chain_joint(i),
                                trntype=mujoco.mjtTrn.mjTRN_JOINT,
                                ctrlrange=[-chain_torque_limit(i, n_links), chain_torque_limit(i, n_links)])
        act.set_to_motor()
        parent, pos = body, [0.0, 0.0, length]
    return spec


def chain_path(n_links: int) -> Path:
    """Path of the generated chain's MJCF (written once per process into the temp dir)."""
    spec = chain_spec(n_links)
    spec.compile()
    xml = spec.to_xml()
    folder = Path(tempfile.gettempdir()) / "dacph_models"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"chain{n_links}.xml"
    if not path.exists() or path.read_text() != xml:
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".xml")
        with os.fdopen(fd, "w") as fh:
            fh.write(xml)
        os.replace(tmp, path)
    return path


def model_path(system: str, *, n_links: int | None = None) -> Path:
    """MJCF path for a system name: pendulum, cartpole, arm2 or chain (needs n_links)."""
    if system == "chain":
        return chain_path(n_links if n_links is not None else 2)
    return asset_path(system)
