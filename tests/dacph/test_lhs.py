"""LHS laws: the paper's pendulum formula, closed-loop decay rates, integrator, gain checks."""
import numpy as np
import pytest
from scipy.linalg import expm, logm

import dacph
from assets import CartPole, Pendulum
from envs.env import DACEnv


@pytest.fixture(scope="module")
def pendulum():
    return dacph.MechanicalPH.from_mjcf(Pendulum.path)


def test_pi_c_is_the_papers_formula(pendulum):
    k21, k2 = dacph.PAPER_GAINS
    lhs = dacph.MomentumLHS(pendulum, k21, k2)
    rng = np.random.default_rng(0)
    for q, p in rng.uniform(-1, 1, size=(10, 2)):
        expected = -1.0 * 9.81 * 1.0 * np.sin(q) + k21 * q + k2 * p
        assert lhs.pi_c([q], [p], dacph.Reference.hold([0.0]))[0] == pytest.approx(expected, abs=1e-6)


def _oracle_rollout(gains, control_period, seconds=10.0, q0=0.215, **kw):
    env = DACEnv("pendulum", gains=gains, control_period=control_period, episode_seconds=seconds, **kw)
    _, info = env.reset(seed=0, options={"qpos": [q0], "qvel": [0.0]})
    xs = [info["x"]]
    for _ in range(env.max_steps):
        _, _, term, trunc, info = env.step(info["next_u_oracle"])
        xs.append(info["x"])
        if term or trunc:
            break
    return np.array(xs), env.control_period


def _identified_eigenvalues(xs, Ts):
    """Least-squares fit of x_{k+1} = A_d x_k, mapped to continuous time: eig(logm(A_d)) / Ts."""
    A_d = np.linalg.lstsq(xs[:-1], xs[1:], rcond=None)[0].T
    return np.sort(np.linalg.eigvals(logm(A_d)).real / Ts)


@pytest.mark.parametrize("gains,eig", [((-0.5, -1.5), (-1.0, -0.5)), ((-2.0, -5.0), (-4.5616, -0.4384))])
def test_oracle_closed_loop_decays_at_the_eigenvalues_of_K_s(gains, eig):
    """At a 1 ms control period the oracle makes the loop xdot = K_s x: the identified
    eigenvalues match K_s's to 1 % and the trajectory follows expm(K_s t) x0."""
    xs, Ts = _oracle_rollout(gains, 0.001, seconds=4.0)
    np.testing.assert_allclose(_identified_eigenvalues(xs, Ts), eig, rtol=1e-2)
    K_s = np.array([[0.0, 1.0], [gains[0], gains[1]]])
    A = expm(K_s * Ts)  # exact one-period transition of the continuous loop
    predicted = [xs[0]]
    for _ in range(len(xs) - 1):
        predicted.append(A @ predicted[-1])
    predicted = np.array(predicted)
    assert np.abs(xs - predicted).max() < 2e-3


def test_zero_order_hold_at_the_papers_period_changes_the_decay():
    """At Ts = 0.05 s the same law still regulates, but q(10 s) differs visibly from the
    continuous closed loop's +2.9e-3 rad (from q0 = 0.215 rad)."""
    xs, Ts = _oracle_rollout(dacph.PAPER_GAINS, 0.05)
    continuous = 0.215 * (2 * np.exp(-5.0) - np.exp(-10.0))
    assert abs(xs[-1, 0]) < 0.01
    assert abs(xs[-1, 0] - continuous) > 1e-3


def _final_error(integrator, bias=0.1):
    env = DACEnv("pendulum", integrator=integrator, episode_seconds=30.0,
                 friction={"viscous": 0.0, "bias": bias})
    _, info = env.reset(seed=0, options={"qpos": [0.3], "qvel": [0.0]})
    for _ in range(env.max_steps):  # u = B^+ Pi_c: the bias is unknown to this input
        _, _, term, trunc, info = env.step(info["next_u_lhs"])
        if term or trunc:
            break
    return abs(info["e_q"][0])


def test_integrator_removes_the_steady_state_error_of_a_constant_bias():
    without, with_ki = _final_error(False), _final_error(True)
    assert without == pytest.approx(0.1 / 0.5, rel=0.05)  # e_q = -bias / k21
    assert with_ki < 1e-3


def test_paper_integrator_leaves_one_marginal_mode(pendulum):
    lhs = dacph.MomentumLHS(pendulum, *dacph.PAPER_GAINS, K_I=dacph.PAPER_K_I)
    eig = lhs.eigenvalues_integrator
    assert np.sum(np.abs(eig) < 1e-8) == 1  # z_p - M e_q is conserved
    assert np.all(eig[np.abs(eig) >= 1e-8].real < 0)


@pytest.mark.parametrize("gains", [(1.0, -1.5), (-0.5, 0.5)])
def test_unstable_gains_are_refused_with_the_eigenvalues(pendulum, gains):
    with pytest.raises(ValueError, match=r"unstable gains.*eigenvalues"):
        dacph.MomentumLHS(pendulum, *gains)
    with pytest.raises(ValueError, match="unstable gains"):
        DACEnv("pendulum", gains=gains)


def test_computed_torque_refuses_positive_gains(pendulum):
    with pytest.raises(ValueError, match="unstable gains"):
        dacph.ComputedTorqueLHS(pendulum, 4.0, -2.0)


def test_cartpole_lqr_pi_c_is_attainable_and_stabilizing():
    ph = dacph.MechanicalPH.from_mjcf(CartPole.path)
    lhs = dacph.LQRLHS(ph, np.diag([10, 50, 1, 1]), 0.1)
    assert np.all(lhs.eigenvalues.real < 0)
    pi_c = lhs.pi_c([0.1, 0.05], [0.2, -0.1], dacph.Reference.hold([0.0, 0.0]))
    assert pi_c[1] == 0.0 and pi_c[0] != 0.0  # in range(B): no force on the pole joint


def _cart_offset(integrator, bias=1.0):
    """The cart's position error after 20 s of the LHS input from rest at the target, under a
    constant force bias on the cart the law does not know."""
    env = DACEnv("cartpole", integrator=integrator, episode_seconds=20.0,
                 friction={"bias": [bias, 0.0]})
    _, info = env.reset(seed=0, options={"qpos": [0.0, 0.0], "qvel": [0.0, 0.0]})
    for _ in range(env.max_steps):
        _, _, term, trunc, info = env.step(info["next_u_lhs"])
        assert not term
    return abs(info["e_q"][0])


def test_cartpole_lqr_integral_removes_the_steady_cart_offset_of_a_constant_bias():
    without, with_integral = _cart_offset(False), _cart_offset(True)
    assert without > 0.05  # a 1 N bias holds the cart off its target
    assert with_integral < 1e-3 * without
    ph = dacph.MechanicalPH.from_mjcf(CartPole.path)
    lhs = dacph.LQRLHS(ph, np.diag([10, 50, 1, 1]), 0.1, integral=[10.0, 0.0])
    assert np.all(lhs.eigenvalues_integrator.real < 0) and lhs.eigenvalues_integrator.size == 5
    assert np.all(lhs.K_Ip[1] == 0) and np.all(lhs.K_Ip[:, 2:] == 0)  # a cart force, from z_x
    for bad in ([0.0, 0.0], [-1.0, 0.0], [float("nan"), 1.0]):
        with pytest.raises(ValueError, match="integral must hold 2 non-negative weights"):
            dacph.LQRLHS(ph, np.diag([10, 50, 1, 1]), 0.1, integral=bad)
    with pytest.raises(ValueError, match="integrator on the cart-pole's LQR must be True or False"):
        DACEnv("cartpole", integrator=[[1.0]])


def test_oracle_input_compensates_viscous_friction(pendulum):
    friction = dacph.Friction(viscous=0.1)
    u = dacph.oracle_input(np.array([2.0]), np.array([0.5]), pendulum.actuation, friction)
    assert u[0] == pytest.approx(2.0 + 0.1 * 0.5)  # tau* = Pi_c + c qdot


@pytest.mark.parametrize("bad", [{"viscous": -0.1}, {"coulomb": float("nan")}, {"gear_error": -1.5},
                                 {"torque_limit": 0.0}, {"stiction": 1.0}])
def test_bad_friction_is_named(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        dacph.Friction.from_dict(bad)


def test_oracle_map_is_the_friction_force_inverted():
    """u* = B^+ (Pi_c - tau_f(qdot)) / (1 + gear_error) with tau_f from Friction.force."""
    from assets import Arm2

    ph = dacph.MechanicalPH.from_mjcf(Arm2.path)
    friction = dacph.Friction(viscous=(0.2, 0.1), coulomb=0.3, bias=(0.1, -0.05), gear_error=0.1)
    oracle = dacph.OracleMap(ph.actuation, friction)
    rng = np.random.default_rng(1)
    for _ in range(20):
        pi_c, qdot = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2)
        expected = ph.actuation.B_pinv @ (pi_c - friction.force(qdot)) / 1.1
        np.testing.assert_allclose(oracle(pi_c, qdot), expected, rtol=1e-12, atol=1e-12)
    big = oracle(np.array([1e3, -1e3]), np.zeros(2))  # clipped to the actuator range
    np.testing.assert_array_equal(big, [ph.actuation.u_high[0], ph.actuation.u_low[1]])


def test_computed_torque_is_M_qddot_plus_bias():
    from assets import Arm2

    ph = dacph.MechanicalPH.from_mjcf(Arm2.path)
    lhs = dacph.ComputedTorqueLHS(ph, -16.0, -8.0)
    q, qdot = np.array([0.3, -0.4]), np.array([0.5, 1.0])
    ref = dacph.Reference(np.array([0.1, 0.2]), np.array([0.2, -0.1]), np.array([1.0, 0.5]))
    qddot = ref.qddot - 16 * (q - ref.q) - 8 * (qdot - ref.qdot)
    expected = ph.mass_matrix(q) @ qddot + ph.bias(q, qdot)
    np.testing.assert_allclose(lhs.pi_c(q, ph.momentum(q, qdot), ref, qdot), expected, atol=1e-12)
    np.testing.assert_allclose(lhs.pi_c(q, ph.momentum(q, qdot), ref), expected, atol=1e-12)


def test_momentum_lqr_gains_are_optimal_for_the_sampled_loop():
    """The LQR gains of the chains' LHS: simulate the sampled linear loop they were designed
    for and check that no nearby gain does better on the same quadratic cost."""
    from dacph.lhs import momentum_lqr_gains
    from envs.models import model_path

    ph = dacph.MechanicalPH.from_mjcf(model_path("chain", n_links=3))
    n, Ts = 3, 0.01
    K21, K22, K_I = momentum_lqr_gains(ph, control_period=Ts, q_weight=1.0, p_weight=0.1,
                                       u_weight=0.01, z_weight=1.0)
    assert np.all(K_I[:, n:] == 0)
    M = ph.mass_matrix(np.zeros(n))
    F = np.hstack([K21, K22 @ M, K_I[:, :n]])  # Pi = F (e_q, qdot, z_q)
    # the sampled plant: e_q'' = M^-1 Pi under a zero-order hold, z_q' = e_q (Euler)
    Z, I = np.zeros((n, n)), np.eye(n)
    A = np.block([[Z, I], [Z, Z]])
    E = expm(np.block([[A, np.vstack([Z, np.linalg.inv(M)])], [np.zeros((n, 3 * n))]]) * Ts)
    Ad = np.block([[E[:2 * n, :2 * n], np.zeros((2 * n, n))], [Ts * I, Z, I]])
    Bd = np.vstack([E[:2 * n, 2 * n:], Z])
    assert np.abs(np.linalg.eigvals(Ad + Bd @ F)).max() < 1.0

    rng = np.random.default_rng(0)
    x0s = rng.normal(size=(8, 3 * n)) * np.r_[np.full(n, 0.5), np.full(n, 1.0), np.zeros(n)]

    def cost(G):  # summed over the initial states, 30 s each
        total, X = 0.0, x0s.T.copy()
        for _ in range(3000):
            U, P = G @ X, M @ X[n:2 * n]
            total += (np.sum(X[:n] ** 2) + 0.1 * np.sum(P ** 2) + 0.01 * np.sum(U ** 2)
                      + np.sum(X[2 * n:] ** 2)) * Ts
            X = Ad @ X + Bd @ U
        return total

    best = cost(F)
    for _ in range(4):
        dF = F * rng.normal(scale=0.05, size=F.shape)  # 5 % on each entry
        assert np.abs(np.linalg.eigvals(Ad + Bd @ (F + dF))).max() < 1.0
        assert cost(F + dF) > best
