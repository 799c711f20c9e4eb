"""Pinocchio's model (dacph) against MuJoCo's, and the pH quantities it derives."""
import subprocess
import sys

import mujoco
import numpy as np
import pytest

import dacph
from assets import Arm2, CartPole, Pendulum
from envs.models import chain_path

MODELS = [("pendulum", Pendulum.path), ("cartpole", CartPole.path), ("arm2", Arm2.path)] + [
    (f"chain{n}", None) for n in range(2, 11)
]


def _path(name, path):
    return path if path is not None else chain_path(int(name[5:]))


@pytest.mark.parametrize("name,path", MODELS, ids=[m[0] for m in MODELS])
def test_mass_matrix_and_bias_match_mujoco(name, path):
    path = _path(name, path)
    ph = dacph.MechanicalPH.from_mjcf(path)
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(20):
        q, qdot = rng.uniform(-np.pi, np.pi, model.nq), rng.uniform(-3, 3, model.nv)
        data.qpos[:], data.qvel[:] = q, qdot
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        worst = max(worst, np.abs(ph.mass_matrix(q) - M).max(),
                    np.abs(ph.bias(q, qdot) - data.qfrc_bias).max())
    assert worst < 1e-9, f"{name}: max |Pinocchio - MuJoCo| = {worst:.2e}"


def test_dH_dq_is_the_gradient_of_H():
    ph = dacph.MechanicalPH.from_mjcf(chain_path(4))
    rng = np.random.default_rng(1)
    q, p = rng.normal(size=4), rng.normal(size=4)
    eps = 1e-6
    fd = [(ph.hamiltonian(q + eps * e, p) - ph.hamiltonian(q - eps * e, p)) / (2 * eps) for e in np.eye(4)]
    np.testing.assert_allclose(ph.dH_dq(q, p), fd, atol=1e-6)
    fd_p = [(ph.hamiltonian(q, p + eps * e) - ph.hamiltonian(q, p - eps * e)) / (2 * eps) for e in np.eye(4)]
    np.testing.assert_allclose(ph.dH_dp(q, p), fd_p, atol=1e-6)  # dH/dp = qdot, from H alone


@pytest.mark.parametrize("name,path", MODELS, ids=[m[0] for m in MODELS])
def test_input_matrix_matches_mujocos_actuator_moments(name, path):
    """B (parsed from the MJCF's actuators) against the generalized force MuJoCo applies for a
    unit control of each actuator (qfrc_actuator, gear and transmission included)."""
    path = _path(name, path)
    ph = dacph.MechanicalPH.from_mjcf(path)
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    B, c = np.zeros((model.nv, model.nu)), 1e-3  # a control inside every ctrlrange (it clamps)
    for j in range(model.nu):
        data.ctrl[:] = 0.0
        data.ctrl[j] = c
        mujoco.mj_forward(model, data)
        B[:, j] = data.qfrc_actuator / c
    np.testing.assert_allclose(ph.B, B, rtol=1e-9, atol=1e-12)
    assert ph.B.shape == (ph.n, model.nu) and np.abs(B).sum() > 0


def test_pendulum_matches_the_paper_model():
    ph = dacph.MechanicalPH.from_mjcf(Pendulum.path)
    q, p = np.array([0.3]), np.array([0.7])
    m, l, g = 1.0, 1.0, 9.81
    assert ph.hamiltonian(q, p) == pytest.approx(p[0] ** 2 / (2 * m * l**2) + m * g * l * np.cos(q[0]), rel=1e-7)
    assert ph.dH_dq(q, p)[0] == pytest.approx(-m * g * l * np.sin(q[0]), rel=1e-7)
    assert ph.mass_matrix(q)[0, 0] == pytest.approx(m * l**2, rel=1e-7)


def test_malformed_mjcf_is_named(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ValueError, match="malformed MJCF"):
        dacph.MechanicalPH.from_mjcf(bad)
    with pytest.raises(FileNotFoundError, match="not found"):
        dacph.MechanicalPH.from_mjcf(tmp_path / "missing.xml")


def test_import_dacph_pulls_in_neither_mujoco_nor_torch():
    code = "import sys, dacph; print('mujoco' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
