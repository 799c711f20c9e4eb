"""Energy conservation along MuJoCo's trajectory, and the measured port (docs/design.md#port)."""
import mujoco
import numpy as np
import pytest

import dacph
from assets import Arm2, Pendulum
from envs.plant import MujocoPlant


@pytest.mark.parametrize("path,q0", [(Pendulum.path, [0.5]), (Arm2.path, [0.4, -0.8])])
def test_energy_is_conserved_frictionless(path, q0):
    """Frictionless, zero input, RK4 at 1 ms for 10 s: relative drift of H below 1e-6."""
    ph = dacph.MechanicalPH.from_mjcf(path)
    model = mujoco.MjModel.from_xml_path(str(path))
    model.dof_damping[:] = 0.0
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and model.opt.timestep == 0.001
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    H = []
    for _ in range(100):
        mujoco.mj_step(model, data, nstep=100)
        H.append(ph.hamiltonian(data.qpos, ph.momentum(data.qpos, data.qvel)))
    H0 = ph.hamiltonian(np.asarray(q0), np.zeros(len(q0)))
    drift = np.max(np.abs(np.array(H) - H0)) / abs(H0)
    assert data.time == pytest.approx(10.0)
    assert drift < 1e-6, f"relative energy drift {drift:.2e}"


def _port(path, friction, u):
    ph = dacph.MechanicalPH.from_mjcf(path)
    plant = MujocoPlant(path, control_period=0.05, friction=friction)
    rng = np.random.default_rng(2)
    plant.reset(rng.uniform(-1, 1, plant.nq), rng.uniform(-2, 2, plant.nv))
    applied = plant.apply(np.asarray(u, float))
    return ph, plant, applied, ph.measured_port(plant.q, plant.qdot, plant.qddot)


@pytest.mark.parametrize("path,u", [(Pendulum.path, [3.0]), (Arm2.path, [5.0, -2.0])])
def test_measured_port_is_the_input_without_friction(path, u):
    """Instantaneous port by RNEA on MuJoCo's (q, qdot, qddot): exact up to round-off."""
    ph, plant, applied, pi = _port(path, dacph.Friction(), u)
    np.testing.assert_allclose(pi, ph.B @ applied, atol=1e-9)


@pytest.mark.parametrize("path,u", [(Pendulum.path, [3.0]), (Arm2.path, [5.0, -2.0])])
def test_measured_port_with_viscous_damping(path, u):
    c = 0.3
    ph, plant, applied, pi = _port(path, dacph.Friction(viscous=c), u)
    np.testing.assert_allclose(pi, ph.B @ applied - c * plant.qdot, atol=1e-9)


def test_measured_port_carries_the_coulomb_force():
    """Coulomb friction is MuJoCo's frictionloss constraint: the port sees a force opposing
    motion whose size is bounded by the friction level (soft constraint, not exactly f_c)."""
    fc = 0.5
    ph, plant, applied, pi = _port(Pendulum.path, dacph.Friction(coulomb=fc), [3.0])
    tau_f = pi - ph.B @ applied
    assert np.sign(tau_f[0]) == -np.sign(plant.qdot[0])
    assert abs(tau_f[0]) <= fc + 1e-9
