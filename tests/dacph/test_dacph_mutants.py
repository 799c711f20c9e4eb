"""dacph where the mutation run (docs/mutation.md) found it unchecked: the refusals of the
observer and the shield, the law's own integrator state (MomentumLHS, LQRLHS ``advance``),
and the adaptive estimator on a chain of three bodies."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dacph
import envs  # noqa: F401
from assets import CartPole, Pendulum
from dacph.lhs import Reference
from dacph.observer import MomentumObserver
from dacph.shield import CBFShield


@pytest.fixture(scope="module")
def pendulum():
    return dacph.MechanicalPH.from_mjcf(Pendulum.path)


def test_the_observer_and_the_shield_name_the_bad_value(pendulum):
    for bad in (0.0, -0.05, float("nan")):
        with pytest.raises(ValueError, match=rf"control_period must be a finite number > 0, "
                                             rf"got {bad!r}"):
            MomentumObserver(pendulum, bad)
    for name in ("a1", "a2", "rho"):
        with pytest.raises(ValueError, match=rf"shield {name} must be a finite number > 0, got -1.0"):
            CBFShield(pendulum, 1.0, **{name: -1.0})


def test_the_momentum_law_integrates_its_errors(pendulum):
    lhs = dacph.MomentumLHS(pendulum, *dacph.PAPER_GAINS, K_I=dacph.PAPER_K_I)
    ref = Reference(np.array([0.5]), np.zeros(1), np.zeros(1))
    z0 = lhs.z.copy()
    lhs.advance(np.array([0.2]), np.array([0.7]), ref, 0.05)
    # zdot = (e_q, e_p) = (q - q_d, p - 0) at a set point
    np.testing.assert_allclose(lhs.z, z0 + 0.05 * np.array([0.2 - 0.5, 0.7]), rtol=1e-12)


def test_the_lqr_law_integrates_its_errors():
    ph = dacph.MechanicalPH.from_mjcf(CartPole.path)
    lhs = dacph.LQRLHS(ph, np.diag([10, 50, 1, 1]), 0.1, integral=[10.0, 0.0])
    ref = Reference(np.zeros(2), np.zeros(2), np.zeros(2))
    assert lhs.z.shape == (4,)  # (z_q, z_p) of both dofs
    q, p = np.array([0.1, -0.2]), np.array([0.3, 0.05])
    lhs.advance(q, p, ref, 0.02)
    np.testing.assert_allclose(lhs.z, 0.02 * np.r_[q, p], rtol=1e-12)


def test_the_adaptive_law_runs_on_a_chain_of_three_bodies():
    env = gym.make("dacph/ArmN-v1", n_links=3, adaptive=True, mass_scale=[1.2, 0.9, 1.1],
                   episode_seconds=0.1)
    _, info = env.reset(seed=0)
    for _ in range(3):
        _, _, _, _, info = env.step(np.zeros(3, np.float32))
    assert np.isfinite(info["pi_c"]).all()


def test_the_oracle_of_an_underactuated_plant_with_friction_per_dof():
    """u* = B^+ (Pi_c + c qdot + f_c sign(qdot) - bias) on the cart-pole (2 dofs, 1 input),
    each dof its own friction, written out here."""
    from dacph.rhs import Friction, OracleMap

    act = dacph.MechanicalPH.from_mjcf(CartPole.path).actuation
    fr = Friction(viscous=(0.3, 0.1), coulomb=(0.2, 0.05), bias=(0.4, 0.0))
    pi_c, qdot = np.array([1.5, 0.0]), np.array([-0.7, 2.0])
    rhs = pi_c + np.array([0.3, 0.1]) * qdot + np.array([0.2, 0.05]) * np.sign(qdot) - [0.4, 0.0]
    want = np.clip(np.linalg.pinv(act.B) @ rhs, act.u_low, act.u_high)
    np.testing.assert_allclose(OracleMap(act, fr)(pi_c, qdot), want, rtol=1e-12)
