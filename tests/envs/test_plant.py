"""The plant layer: its stepping is MuJoCo's own, and divergence is caught however it shows."""
import mujoco
import numpy as np
import pytest

import dacph
from assets import Arm2, CartPole, Pendulum
from envs.plant import MujocoPlant

INTEGRATORS = ("RK4", "Euler", "implicit", "implicitfast")


def _with_integrator(path, integrator, tmp_path):
    text = path.read_text().replace('integrator="RK4"', f'integrator="{integrator}"')
    out = tmp_path / f"{path.stem}_{integrator}.xml"
    out.write_text(text)
    return out


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("path", [Pendulum.path, CartPole.path, Arm2.path])
def test_plant_steps_bitwise_as_mj_step(path, integrator, tmp_path):
    """apply() runs mj_step's forward pass and advance() integrates from it: the trajectory is
    exactly that of mj_step(nstep=substeps) with the same inputs, friction included."""
    xml = _with_integrator(path, integrator, tmp_path)
    friction = dacph.Friction(viscous=0.2, coulomb=0.1)
    plant = MujocoPlant(xml, control_period=0.01, friction=friction)
    m = mujoco.MjModel.from_xml_path(str(xml))
    m.dof_damping[:], m.dof_frictionloss[:] = 0.2, 0.1
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    q0 = rng.uniform(-0.3, 0.3, m.nq)
    plant.reset(q0, np.zeros(m.nv))
    d.qpos[:] = q0
    for _ in range(30):
        u = rng.uniform(plant.u_low, plant.u_high)
        plant.apply(u)
        assert plant.advance()
        d.ctrl[:] = u
        mujoco.mj_step(m, d, nstep=plant.substeps)
        np.testing.assert_array_equal(plant.q, d.qpos)
        np.testing.assert_array_equal(plant.qdot, d.qvel)
    assert plant.time == pytest.approx(d.time)


def test_advance_without_apply_still_steps_the_period():
    plant = MujocoPlant(Pendulum.path, control_period=0.05, friction=dacph.Friction())
    plant.reset(np.array([0.2]), np.zeros(1))
    assert plant.advance() and plant.time == pytest.approx(0.05)


@pytest.mark.parametrize("qpos,qvel", [([np.nan], [0.0]), ([0.1], [np.inf]), ([0.1], [2e3])])
def test_divergence_is_detected(qpos, qvel):
    """A NaN/inf state makes MuJoCo reset the data (time does not advance by the period); a
    finite but absurd speed is over MAX_SPEED. Both count as diverged."""
    plant = MujocoPlant(Pendulum.path, control_period=0.05, friction=dacph.Friction())
    plant.reset(np.array(qpos), np.array(qvel))
    plant.apply(np.zeros(1))
    assert not plant.advance()
