"""The task's evaluation cost, the boundary cost and the bounded reward, on every registered task."""
import itertools

import gymnasium as gym
import numpy as np
import pytest

import envs
from test_env_contract import expected_cost

TASK_NAMES = list(envs.TASKS)


def _corner_states(task, rng, k=200):
    """Random rest states inside the hard-limit box (and a few on its faces)."""
    lim = np.zeros(task.n)
    lim[task.dofs] = task.fall_limit
    lim[lim == 0] = 1.0  # dofs without a limit: any moderate value
    q = rng.uniform(-1, 1, size=(k, task.n)) * lim
    q[: k // 4] = np.sign(q[: k // 4]) * lim  # on the faces and corners
    return q


@pytest.mark.parametrize("name", TASK_NAMES)
def test_no_way_of_failing_is_cheaper_than_staying(name):
    """Holding still anywhere inside the hard limit (u = B^+ g(q), the torque that holds the
    state) costs at most the boundary cost a fall is charged per remaining step, so that no fall is
    cheaper than holding still. Checked on random rest states, independent of the task's own grid."""
    env = envs.make(name).unwrapped
    env.reset(seed=3)
    task, rng = env.task, np.random.default_rng(12345)
    boundary = task.boundary_cost()
    worst = 0.0
    for q in _corner_states(task, rng) * 0.999:
        f, fallen = task.assess(q)
        assert not fallen
        u = np.clip(env.ph.actuation.B_pinv @ env.ph.gravity(q), env.plant.u_low, env.plant.u_high)
        c = task.step_cost(e_q=q - task.q_d, e_p=np.zeros(task.n), u=u, constraint=f)
        worst = max(worst, c)
    assert worst <= boundary + 1e-9, (name, worst, boundary)
    assert worst > 0.5 * boundary  # the bound is tight enough to mean something


def test_the_paper_pendulum_falls_no_cheaper_than_holding_near_its_limit():
    """Holding the paper's pendulum just inside |q| = pi/2 needs about m g l = 9.81 N.m: its
    effort alone (w_u u^2 = 9.6 per step) exceeded the old boundary cost of 3.08."""
    env = envs.make("pendulum").unwrapped
    env.reset(seed=0)
    hold = env.ph.gravity(np.array([np.pi / 2 - 1e-3]))  # the static holding torque
    t = env.task
    c = t.step_cost(e_q=np.array([np.pi / 2]), e_p=np.zeros(1), u=hold,
                    constraint=t.constraint(np.array([np.pi / 2])))
    assert c > 9.0 and t.boundary_cost() > c


@pytest.mark.parametrize("reward", ["port", "both", "tolerance", "tolerance_effort", "alive"])
def test_the_evaluation_cost_does_not_depend_on_the_training_reward(reward):
    """Same states and inputs under another training reward: the same info['cost'] per step,
    while the rewards differ."""
    costs, rewards = {}, {}
    for mode in ("state", reward):
        env = envs.make("cartpole", reward=mode, method="dac")
        obs, info = env.reset(seed=7)
        rng = np.random.default_rng(1)
        cs, rs = [], []
        for _ in range(60):
            a = np.clip(info["next_u_lhs"] + rng.normal(0, 3, size=1), -20, 20).astype(np.float32)
            obs, r, term, trunc, info = env.step(a)
            cs.append(info["cost"])
            rs.append(r)
            if term or trunc:
                break
        costs[mode], rewards[mode] = np.array(cs), np.array(rs)
    np.testing.assert_allclose(costs[reward], costs["state"], rtol=1e-12, atol=1e-15)
    assert not np.allclose(rewards[reward], rewards["state"])
    assert np.all(costs["state"] > 0)


def test_cost_is_minus_the_state_reward_until_a_fall_and_charges_the_fall_in_full():
    env = envs.make("pendulum")
    env.reset(seed=1, options={"qpos": [1.4]})
    costs, rets, infos = [], [], []
    for _ in range(100):
        _, r, term, trunc, info = env.step(np.array([15.0], np.float32))  # pushes it over
        infos.append(info)
        costs.append(info["cost"])
        rets.append(r)
        if term or trunc:
            break
    assert term and info["reward_terms"]["fall"] < 0
    task = env.unwrapped.task
    np.testing.assert_allclose(costs[:-1], [expected_cost(task, i) for i in infos[:-1]], rtol=1e-12)
    np.testing.assert_allclose(costs[:-1], -np.array(rets[:-1]), rtol=1e-12)  # W = w here
    remaining = env.unwrapped.max_steps - len(costs)
    # written out for the paper's pendulum (m = l = 1, g = 9.81, target q_d = 0): the training
    # reward charges the state cost at the fall limit for every remaining step; the evaluation
    # cost adds the largest effort that holds the pendulum at rest inside the limit
    w, W, lim = task.w, task.W, task.fall_limit
    f = max(lim - task.soft_limit, 0.0) ** 2
    charge = w.q * lim**2 + w.constraint * f
    q = np.linspace(-lim, lim, 20001)
    u_low, u_high = env.unwrapped.plant.u_low[0], env.unwrapped.plant.u_high[0]
    hold = np.max(np.clip(9.81 * np.sin(q), u_low, u_high) ** 2)
    boundary = W.q * lim**2 + W.constraint * f + W.u * hold
    last = expected_cost(task, info)  # the fall step's own cost, before the charge
    assert info["reward_terms"]["fall"] == pytest.approx(-charge * remaining, rel=1e-9)
    assert costs[-1] == pytest.approx(last + boundary * remaining, rel=1e-6)
    assert boundary - charge == pytest.approx(0.1 * 9.81**2, rel=1e-6)  # the holding effort


def test_tolerance_reward_is_bounded_one_at_the_target_and_tenth_at_the_margin():
    env = envs.make("chain3-reach", reward="tolerance",  # plain tolerance, no effort term
                    reward_weights=[1.0, 0.1, 0.0, 1.0]).unwrapped
    env.reset(seed=0)
    t, n = env.task, env.n
    zero = np.zeros(n)
    at = t.reward_terms(e_q=zero, e_p=zero, u=zero, q=t.q_d, e_pi=zero, constraint=0.0)
    assert at == {"tolerance": pytest.approx(1.0)}
    e = np.full(n, np.sqrt(t.tolerance_margin / (t.w.q * n)))  # state cost == margin
    m = t.reward_terms(e_q=e, e_p=zero, u=zero, q=t.q_d + e, e_pi=zero, constraint=0.0)
    assert m["tolerance"] == pytest.approx(0.1, rel=1e-6)
    far = t.reward_terms(e_q=10 * e, e_p=zero, u=zero, q=t.q_d, e_pi=zero, constraint=0.0)
    assert 0.0 <= far["tolerance"] < 1e-6


def test_a_fall_under_the_tolerance_reward_earns_nothing_but_costs_the_boundary():
    env = envs.make("arm2-reach", fall_limit=0.9, reward="tolerance")
    env.reset(seed=0, options={"qpos": [0.85, 0.0]})
    for _ in range(200):
        _, r, term, trunc, info = env.step(np.array([10.0, 10.0], np.float32))
        if term:
            break
    assert term
    assert info["reward_terms"].get("fall", 0.0) == 0.0 and 0.0 <= r <= 1.0
    assert info["cost"] > env.unwrapped.task.boundary_cost() * 100


@pytest.mark.parametrize("bad,match", [
    ({"reward_weights": [float("nan"), 1, 1, 1]}, "reward weight q"),
    ({"reward_weights": [1, -1, 1, 1]}, "reward weight p"),
    ({"reward": "bounded"}, "accepted: .*tolerance"),
    ({"tolerance_margin": 0.0}, "tolerance_margin"),
    ({"fall_limit": [1.0, 2.0]}, "fall_limit"),
    ({"fall_limit": -1.0}, "fall_limit must be > 0"),
    ({"fall_limit": float("nan")}, "fall_limit must be > 0"),
])
def test_bad_task_keywords_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        gym.make("dacph/Pendulum-v1", **bad)


def test_the_cart_pole_fall_limit_takes_one_value_per_limited_dof():
    assert gym.make("dacph/CartPole-v1", fall_limit=[1.5, 0.5]).unwrapped.task.fall_limit.tolist() == [1.5, 0.5]
    with pytest.raises(ValueError, match="fall_limit needs one value or 2"):
        gym.make("dacph/CartPole-v1", fall_limit=[1.5, 0.5, 0.1])


def test_the_alive_reward_is_one_minus_the_evaluation_cost_until_a_fall():
    """Under reward=alive (training weights = the cost's) each step's reward is 1 - info['cost']
    while the system stands, so its return orders full-length episodes as the cost does; a
    fall ends the episode and charges nothing (the bonus stops), while the cost charges it."""
    env = envs.make("cartpole", reward="alive")
    env.reset(seed=3, options={"qpos": [0.0, 0.6]})
    costs, rets, infos = [], [], []
    for _ in range(200):
        _, r, term, trunc, info = env.step(np.array([-20.0], np.float32))  # tips the pole over
        infos.append(info)
        costs.append(info["cost"])
        rets.append(r)
        if term or trunc:
            break
    assert term and len(costs) > 2
    task = env.unwrapped.task
    np.testing.assert_allclose(costs[:-1], [expected_cost(task, i) for i in infos[:-1]], rtol=1e-12)
    np.testing.assert_allclose(1.0 - np.array(costs[:-1]), rets[:-1], rtol=1e-12)
    assert "fall" not in info["reward_terms"] or info["reward_terms"]["fall"] == 0.0
    assert costs[-1] > 100 * (1.0 - rets[-1])  # the boundary cost of the remaining steps


def test_tolerance_effort_charges_effort_in_full_outside_the_bounded_state_part():
    """The plain tolerance reward caps a step's loss at 1, so the largest input costs it no more
    than a moderate one far from the target; tolerance_effort charges w_u |u|^2 unbounded."""
    t = envs.make("cartpole", reward="tolerance_effort").unwrapped.task
    z, far = np.zeros(2), np.array([0.0, 0.7])
    def r(task, u):
        return sum(task.reward_terms(e_q=far, e_p=z, u=np.array([u]), q=far, e_pi=z).values())
    assert r(t, 20.0) == pytest.approx(r(t, 0.0) - t.w.u * 400.0)
    plain = envs.make("cartpole", reward="tolerance").unwrapped.task
    assert r(plain, 20.0) == pytest.approx(r(plain, 5.0), abs=1e-6)  # both about 0


@pytest.mark.parametrize("sigmoid", ["reciprocal", "linear"])
def test_a_tolerance_with_a_slope_at_zero_charges_a_small_offset_more(sigmoid):
    """The gaussian tolerance is flat at zero cost: a 4 cm cart offset loses 3 % of the reward;
    a sigmoid with a slope there loses several times more; every shape is 0.1 at the margin."""
    gauss = envs.make("cartpole", reward="tolerance").unwrapped.task
    other = envs.make("cartpole", reward="tolerance", tolerance_sigmoid=sigmoid).unwrapped.task
    z = np.zeros(2)
    def tol(task, e):
        return task.reward_terms(e_q=e, e_p=z, u=np.zeros(1), q=e, e_pi=z)["tolerance"]
    off = np.array([0.04, 0.0])
    assert 1 - tol(other, off) > 3 * (1 - tol(gauss, off))
    edge = np.array([np.sqrt(gauss.tolerance_margin), 0.0])
    assert tol(other, edge) == pytest.approx(0.1) and tol(gauss, edge) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="unknown tolerance_sigmoid 'box'; accepted"):
        envs.make("cartpole", reward="tolerance", tolerance_sigmoid="box")


@pytest.mark.parametrize("reward", ["state", "port", "both", "tolerance", "tolerance_effort", "alive"])
@pytest.mark.parametrize("name", ["pendulum-hard", "cartpole", "arm2-track", "chain3-reach"])
def test_the_step_score_is_the_per_row_reward_cost_and_limits(name, reward):
    """Task.score_batch (the control loop's one product of squares) against the per-row
    formulas (reward_terms, step_cost, assess), on rows inside, on and beyond the limits."""
    env = envs.make(name, reward=reward).unwrapped
    task, nu = env.task, env.action_space.shape[0]
    rng = np.random.default_rng(7)
    N, n = 64, task.n
    lim = np.ones(n)
    lim[task.dofs] = task.fall_limit
    Q = rng.uniform(-1.3, 1.3, size=(N, n)) * lim
    Q[0, task.dofs] = task.fall_limit  # exactly at the limit: not fallen (|q| > limit falls)
    e_q, e_p, e_pi = (rng.normal(size=(N, n)) for _ in range(3))
    u = rng.normal(size=(N, nu))
    terms, reward_sum, cost, f, fallen = task.score_batch(Q, e_q=e_q, e_p=e_p, u=u, e_pi=e_pi)
    assert (f > 0).any() and (f == 0).any()  # rows beyond the soft limit and inside it
    for i in range(N):
        f_i, fallen_i = task.assess(Q[i])
        want = task.reward_terms(e_q=e_q[i], e_p=e_p[i], u=u[i], q=Q[i], e_pi=e_pi[i])
        assert set(terms) == set(want)
        for k, v in want.items():
            assert terms[k][i] == pytest.approx(v, rel=1e-12, abs=1e-12), k
        assert reward_sum[i] == pytest.approx(sum(want.values()), rel=1e-12, abs=1e-12)
        assert f[i] == pytest.approx(f_i, rel=1e-12, abs=1e-15) and fallen[i] == fallen_i
        assert cost[i] == pytest.approx(task.step_cost(e_q=e_q[i], e_p=e_p[i], u=u[i],
                                                       constraint=f_i), rel=1e-12)


@pytest.mark.parametrize("name", ["pendulum", "cartpole", "arm2-reach", "chain3-reach"])
def test_box_states_span_the_hard_limit_box(name):
    """The rest states the holding effort is taken over: inside the box, with every corner of
    the limited dofs and each of them alone at +-pi/2 and at +-its limit."""
    task = envs.make(name).unwrapped.task
    Q = task.box_states(np.random.default_rng(0), k=64)
    lim = np.zeros(task.n)
    lim[task.dofs] = task.fall_limit
    assert Q.shape[1] == task.n and len(Q) > 64
    assert np.all(np.abs(Q) <= lim + 1e-12)  # unlimited dofs at 0
    rows = {tuple(np.round(q, 12)) for q in Q}
    for signs in itertools.product((-1.0, 1.0), repeat=len(task.dofs)):
        corner = np.zeros(task.n)
        corner[task.dofs] = np.array(signs) * task.fall_limit
        assert tuple(np.round(corner, 12)) in rows
    for i in task.dofs:
        for v in (min(np.pi / 2, lim[i]), lim[i]):
            for sgn in (-1.0, 1.0):
                q = np.zeros(task.n)
                q[i] = sgn * v
                assert tuple(np.round(q, 12)) in rows


def test_overrides_merge_a_friction_dict_field_by_field_and_replace_the_rest():
    from envs.registry import merge_overrides

    base = {"friction": {"viscous": 0.1, "coulomb": 0.5}, "randomize": {"viscous": [0, 1]},
            "gains": [1.0, 2.0]}
    got = merge_overrides(base, {"friction": {"coulomb": 0.2}, "randomize": {"lag": [0, 1]},
                                 "gains": [3.0, 4.0]})
    assert got == {"friction": {"viscous": 0.1, "coulomb": 0.2}, "randomize": {"lag": [0, 1]},
                   "gains": [3.0, 4.0]}
    assert base["friction"] == {"viscous": 0.1, "coulomb": 0.5}  # the base is not changed
    assert merge_overrides({"friction": "none"}, {"friction": {"coulomb": 0.2}}) == {
        "friction": {"coulomb": 0.2}}
    assert merge_overrides(base, None) == base


def test_the_target_is_read_only():
    """The loop holds the target without copies: writing into it in place is refused."""
    task = envs.make("arm2-reach").unwrapped.task
    task.set_target(np.array([0.3, -0.2]))
    with pytest.raises(ValueError, match="read-only"):
        task.q_d[0] = 1.0
