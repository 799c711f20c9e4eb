"""The plant layer: its stepping is MuJoCo's own, and divergence is caught however it shows."""
import mujoco
import numpy as np
import pytest

import dacph
from assets import Arm2, CartPole, Pendulum
from envs.plant import MujocoPlant, PlantBatch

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


@pytest.mark.parametrize("qpos,qvel", [([np.nan], [0.0]), ([0.1], [np.inf]), ([0.1], [2e3]),
                                       ([3e10], [0.0])])
@pytest.mark.parametrize("control_period", [0.05, 0.001])  # 0.001: one substep, no inner mj_step
def test_divergence_is_detected(qpos, qvel, control_period):
    """A NaN/inf state makes MuJoCo warn and reset the data; a finite but absurd speed or
    position is over MAX_SPEED or MAX_QPOS. All count as diverged, in the plant and the batch."""
    plant = MujocoPlant(Pendulum.path, control_period=control_period, friction=dacph.Friction())
    plant.reset(np.array(qpos), np.array(qvel))
    plant.apply(np.zeros(1))
    assert not plant.advance()
    twins = [MujocoPlant(Pendulum.path, control_period=control_period, friction=dacph.Friction())
             for _ in range(2)]
    twins[0].reset(np.array([0.1]), np.zeros(1))
    twins[1].reset(np.array(qpos), np.array(qvel))
    batch = PlantBatch(twins)
    _, _, ok = batch.step(np.zeros((2, 1)))
    assert ok.tolist() == [True, False]
