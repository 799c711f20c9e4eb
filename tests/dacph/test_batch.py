"""Batched forms (rows of states) agree with the per-state model, laws and oracle."""
import numpy as np
import pytest

import dacph
from assets import Arm2, CartPole, Pendulum
from envs.models import chain_path

PATHS = [Pendulum.path, CartPole.path, Arm2.path, chain_path(4)]
N = 7


def _states(ph, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1.5, 1.5, (N, ph.n)), rng.uniform(-2, 2, (N, ph.n)),
            rng.uniform(-3, 3, (N, ph.n)))


def _mujoco_potential(path, Q):
    """V(q) from MuJoCo: minus the gravity's work, sum of m_i g . x_i over the bodies' centres
    of mass (an independent computation: MuJoCo's kinematics, not Pinocchio's)."""
    import mujoco  # noqa: PLC0415

    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    out = []
    for q in Q:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        out.append(-float(np.sum(model.body_mass[:, None] * data.xipos * model.opt.gravity)))
    return np.array(out)


@pytest.mark.parametrize("path", PATHS, ids=lambda p: p.stem)
def test_model_batches_are_the_per_row_model(path):
    ph = dacph.MechanicalPH.from_mjcf(path)
    Q, V, A = _states(ph)
    np.testing.assert_array_equal(ph.rnea_batch(Q, V, A), [ph.inverse_dynamics(*r) for r in zip(Q, V, A)])
    np.testing.assert_array_equal(ph.momentum_batch(Q, V), [ph.momentum(q, v) for q, v in zip(Q, V)])
    np.testing.assert_allclose(ph.momentum_batch(Q, V), [ph.mass_matrix(q) @ v for q, v in zip(Q, V)],
                               atol=1e-12)
    np.testing.assert_allclose(ph.gravity_batch(Q), [ph.gravity(q) for q in Q], atol=1e-12)
    np.testing.assert_allclose(ph.potential_batch(Q), _mujoco_potential(path, Q), atol=1e-9)
    P = ph.momentum_batch(Q, V)
    np.testing.assert_allclose(ph.dH_dq_batch(Q, V), [ph.dH_dq(q, p, v) for q, p, v in zip(Q, P, V)],
                               atol=1e-12)
    one = ph.rnea_batch(Q[:1], V[:1], A[:1])
    assert one.shape == (1, ph.n)  # a batch of one keeps its row axis


def _ref_rows(ref):
    return [dacph.Reference(q, qd, qdd) for q, qd, qdd in zip(ref.q, ref.qdot, ref.qddot)]


LAWS = [(Pendulum.path, "momentum"), (Arm2.path, "momentum"), (Arm2.path, "computed_torque"),
        (chain_path(4), "computed_torque"), (CartPole.path, "lqr")]


@pytest.mark.parametrize("path,law,moving", [(p, law, moving) for p, law in LAWS for moving in (False, True)
                                             if not (law == "lqr" and moving)])  # LQR: set points
def test_pi_c_batch_is_pi_c_per_row(path, law, moving):
    ph = dacph.MechanicalPH.from_mjcf(path)
    n = ph.n
    if law == "momentum":
        lhs = dacph.MomentumLHS(ph, -4.0, -4.0, K_I=np.kron(dacph.PAPER_K_I, np.eye(n)))
    elif law == "computed_torque":
        lhs = dacph.ComputedTorqueLHS(ph, -16.0, -8.0)
    else:
        lhs = dacph.LQRLHS(ph, np.eye(2 * n), 0.1)
    Q, V, Z = *_states(ph)[:2], np.random.default_rng(1).normal(size=(N, 2 * n))
    P = ph.momentum_batch(Q, V)
    rng = np.random.default_rng(2)
    if moving:
        ref = dacph.Reference(*(rng.uniform(-1, 1, (N, n)) for _ in range(3)))
    else:
        ref = dacph.Reference(rng.uniform(-1, 1, (N, n)), np.zeros((N, n)), np.zeros((N, n)))
    expected = []
    for q, p, v, z, r in zip(Q, P, V, Z, _ref_rows(ref)):
        lhs.z = z
        expected.append(lhs.pi_c(q, p, r, v))
    np.testing.assert_allclose(lhs.pi_c_batch(Q, P, ref, V, Z), expected, rtol=1e-10, atol=1e-10)


def test_oracle_batch_rows_follow_their_own_friction():
    ph = dacph.MechanicalPH.from_mjcf(Arm2.path)
    frictions = [dacph.Friction(viscous=0.1), dacph.Friction(viscous=(0.3, 0.05), coulomb=0.2),
                 dacph.Friction(bias=0.4, gear_error=-0.2), dacph.Friction()]
    batch = dacph.OracleBatch(ph.actuation, frictions)
    rng = np.random.default_rng(3)
    pi_c, qdot = rng.uniform(-5, 5, (4, 2)), rng.uniform(-3, 3, (4, 2))
    expected = [dacph.OracleMap(ph.actuation, f)(p, v) for f, p, v in zip(frictions, pi_c, qdot)]
    np.testing.assert_allclose(batch(pi_c, qdot), expected, atol=1e-12)
    batch.set_row(3, frictions[1])
    np.testing.assert_allclose(batch(pi_c, qdot)[3], dacph.OracleMap(ph.actuation, frictions[1])(pi_c[3], qdot[3]),
                               atol=1e-12)
