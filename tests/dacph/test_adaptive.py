"""The inertial regressor against RNEA, and the adaptation law converging on a real MuJoCo plant
whose bodies are heavier than the model's (H2 Case II)."""
import numpy as np
import pinocchio as pin
import pytest

from dacph import Friction, MechanicalPH
from dacph.adaptive import InertialRegressor, ScaleEstimator
from envs.models import model_path
from envs.plant import MujocoPlant


@pytest.mark.parametrize("system, n_links", [("pendulum", None), ("arm2", None), ("chain", 5),
                                             ("cartpole", None)])
def test_the_regressor_times_the_parameters_is_rnea(system, n_links):
    ph = MechanicalPH.from_mjcf(model_path(system, n_links=n_links))
    reg = InertialRegressor(ph)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, v, a = rng.normal(scale=2.0, size=(3, ph.n))
        tau = ph.inverse_dynamics(q, v, a)
        assert np.abs(reg(q, v, a) @ reg.pi - tau).max() <= 1e-9 * max(1.0, np.abs(tau).max())
    # a model whose bodies really are 1.5x heavier (Pinocchio inertias rebuilt): its RNEA is
    # the nominal regressor times 1.5 pi
    heavy = pin.Model(ph.model)
    for j in range(1, heavy.njoints):
        I = heavy.inertias[j]
        heavy.inertias[j] = pin.Inertia(1.5 * I.mass, I.lever, 1.5 * I.inertia)
    tau_heavy = pin.rnea(heavy, heavy.createData(), q, v, a)
    assert np.abs(reg(q, v, a) @ (1.5 * reg.pi) - tau_heavy).max() <= 1e-9 * np.abs(tau_heavy).max()


def _identify(system: str, Ts: float, seconds: float):
    path = model_path(system)
    ph = MechanicalPH.from_mjcf(path)
    plant = MujocoPlant(path, control_period=Ts, friction=Friction(viscous=0.1))
    plant.model.body_mass[1:] *= 1.5  # the plant's bodies: 1.5x the model's mass and inertia
    plant.model.body_inertia[1:] *= 1.5
    est = ScaleEstimator(ph)
    plant.reset(np.zeros(ph.n), np.zeros(ph.n))
    amp, t = 0.8 * plant.u_high, 0.0
    for _ in range(int(round(seconds / Ts))):
        u = amp * (0.5 * np.sin(2 * np.pi * 0.3 * t) + 0.3 * np.sin(2 * np.pi * 1.1 * t + 1)
                   + 0.2 * np.sin(2 * np.pi * 2.3 * t + 2))
        delivered = plant.apply(u)
        est.update(plant.qpos_view, plant.qvel_view, plant.qacc_view, delivered, Ts)
        assert plant.advance()
        t += Ts
    return est


@pytest.mark.parametrize("system, Ts", [("pendulum", 0.05), ("arm2", 0.01)])
def test_the_adaptation_converges_within_ten_seconds_of_excitation(system, Ts):
    est = _identify(system, Ts, 10.0)
    truth = np.concatenate([np.full(est.bodies, 1.5), np.full(est.n, 0.1)])
    assert np.linalg.norm(est.theta - truth) / np.linalg.norm(truth) <= 0.05
    assert np.allclose(est.scales, 1.5, rtol=0.01)


def test_without_excitation_nothing_is_learned_and_bad_gains_are_refused():
    ph = MechanicalPH.from_mjcf(model_path("pendulum"))
    est = ScaleEstimator(ph)
    for _ in range(100):  # at rest at the bottom: Phi = 0, the estimate cannot move
        est.update(np.array([np.pi]), np.zeros(1), np.zeros(1), np.zeros(1), 0.05)
    assert np.allclose(est.theta, [1.0, 0.0], atol=1e-9)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="gain"):
            ScaleEstimator(ph, gain=bad)
