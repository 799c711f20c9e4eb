"""The known-plant optimum (experiments/optimum.py): recomputed states, the model it optimizes."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from agents import make_baseline
from experiments import evaluate as ev
from experiments import optimum as op
from experiments.references import load_baselines, make_tuned


def test_box_qp_is_the_brute_force_minimum():
    rng = np.random.default_rng(0)
    for _ in range(20):
        L = rng.normal(size=(3, 3))
        H, g = L @ L.T + 0.1 * np.eye(3), rng.normal(size=3) * 3
        lo, hi = -np.ones(3) * 0.5, np.ones(3) * 0.7
        x, _ = op._box_qp(H, g, lo, hi, np.zeros(3))
        f = lambda z: 0.5 * z @ H @ z + g @ z  # noqa: E731
        grid = np.linspace(0, 1, 41)
        # every point of the 41^3 grid over the box, one a row, and f at each, as one array
        Z = lo + (hi - lo) * np.array(list(itertools.product(grid, repeat=3)))
        best = (0.5 * np.einsum("ni,ij,nj->n", Z, H, Z) + Z @ g).min()
        assert f(x) <= best + 1e-9
        assert np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12)


@pytest.mark.parametrize("task", ["pendulum-hard", "arm2-track", "pendulum-swingup",
                                  "cartpole-swingup-hard"])
def test_the_model_is_the_env(task):
    """The optimizer's plant, reference and cost reproduce the env's episode of the oracle
    (on the swing-up tasks, the cost of the wrapped pole angle)."""
    seed = ev.eval_seeds(2)[1]
    env = ev.make_env(task, "oracle")
    roll = ev.run_episode(env, make_baseline("oracle"), seed=seed, keep_trace=True)
    U = np.array([np.asarray(i["u"], float) for i in roll.infos])
    prob = op._Problem(task, seed)
    Q, V, Ua = prob.simulate(U)
    measured = np.array([i["qpos"] for i in roll.infos])
    np.testing.assert_array_equal(prob.measured(Q)[:len(U)], measured)
    assert prob.stage_costs(Q, V, Ua).sum() == pytest.approx(roll.metrics["cost"], rel=1e-12)
    assert op.replay_cost(task, seed, U) == pytest.approx(roll.metrics["cost"], rel=1e-12)


@pytest.mark.parametrize("task,index", [("pendulum", 1), ("arm2-reach", 3),
                                        ("pendulum-swingup", 29)])
def test_committed_states_recompute(task, index):
    row = next(r for r in op.load_optimum(task) if r["index"] == index)
    got = op.optimize_state(task, index)
    assert got["seed"] == row["seed"]
    assert got["cost"] == pytest.approx(row["cost"], rel=1e-6)


@pytest.mark.parametrize("task", ["pendulum", "arm2-reach", "pendulum-swingup"])
def test_optimum_is_at_most_every_reference_on_every_state(task):
    rows, base = op.load_optimum(task), load_baselines(task)
    assert [r["seed"] for r in rows] == base["evaluation"]["seeds"]
    for name in ("lhs", "oracle", "pd", "lqr"):
        assert all(r["cost"] <= c for r, c in zip(rows, base["evaluation"]["cost"][name]))
    assert "commit=" in rows[0]["provenance"] and "solver.max_iterations" in rows[0]["provenance"]


def test_the_cartpole_optimum_is_reached_from_the_lhs_too():
    """The committed cartpole optimum starts from pd; from lhs's inputs (cost 1.5x higher) iLQR
    reaches the same cost, so it is not an artefact of the warm start."""
    row = next(r for r in op.load_optimum("cartpole") if r["index"] == 1)
    got = op.every_start("cartpole", 1, starts=("lhs",))["lhs"]
    assert got["start_cost"] > 1.4 * row["cost"]
    assert got["cost"] == pytest.approx(row["cost"], rel=1e-6)


def test_every_start_refuses_an_unknown_start():
    with pytest.raises(ValueError, match="starts must be some of"):
        op.every_start("cartpole", 1, starts=("sac",))
    with pytest.raises(ValueError, match="lqr-far"):  # the far starts exist on swing-ups only
        op.every_start("cartpole", 1, starts=("lqr-far",))


def test_a_far_start_swings_the_pole_up_the_other_way_round():
    """On pendulum-swingup's evaluation state 29 (hanging at q = 2.97, the upright at 0 and
    2 pi) the tuned LQR turns the pole down to 0; aimed at the far copy it turns it up past pi to
    2 pi, and there it balances: the unwrapped angle ends 2 pi away, the wrapped one upright."""
    task, seed = "pendulum-swingup", ev.eval_seeds(ev.EVAL_EPISODES)[29]
    ends = {}
    for name in ("lqr", "lqr-far"):
        env = ev.make_env(task, "oracle")
        inner = make_tuned(task, "lqr", env)
        policy = inner if name == "lqr" else op._FarSide(inner, env.unwrapped.loop.task.wrapped)
        roll = ev.run_episode(env, policy, seed=seed, keep_trace=True)
        q = np.unwrap(np.array([i["qpos"][0] for i in roll.infos]))
        assert abs(q[-1] - q[0]) < 2 * np.pi and np.cos(q[-1]) > np.cos(0.2)  # up at the end
        ends[name] = q[-1] - q[0]
    assert ends["lqr"] < -2.5 and ends["lqr-far"] > 2.5  # 2.97 down to 0; 2.97 up to 2 pi


def test_the_far_side_runs_where_the_cheapest_start_is_pd_or_lqr_on_a_swing_up():
    """The committed pendulum-swingup optimum took the far side on the states where it is
    cheaper, and every row is at most the warm start it names; the other swing-ups' cheapest
    start is the energy-shaping oracle, and they take no far start."""
    rows = op.load_optimum("pendulum-swingup")
    assert any(r["warm_start"] in op.FAR_STARTS for r in rows)
    assert all(r["cost"] <= float(r["warm_start_cost"]) for r in rows)
    for task in ("pendulum-swingup-hard", "cartpole-swingup", "cartpole-swingup-hard"):
        assert {r["warm_start"] for r in op.load_optimum(task)} == {"oracle"}


def test_coulomb_friction_takes_the_wider_difference_step():
    """On cartpole-hard (frictionloss on the cart), from the oracle's inputs on evaluation state
    1, three iterations with the Coulomb step (1e-2) lower the cost; with the smooth plants'
    1e-6 they barely move it (its differences see only the regime at the nominal)."""
    task, seed = "cartpole-hard", ev.eval_seeds(2)[1]
    prob = op._Problem(task, seed)
    assert (prob.model.dof_frictionloss > 0).any()
    env = ev.make_env(task, "oracle")
    roll = ev.run_episode(env, make_baseline("oracle"), seed=seed, keep_trace=True)
    U0 = np.array([np.asarray(i["u"], float) for i in roll.infos])
    _, cost, iterations, history = op.ilqr(prob, U0, op.SolverSettings(coulomb_max_iterations=3))
    assert history[0] == pytest.approx(roll.metrics["cost"], rel=1e-12)
    assert iterations == 3 and cost < 0.98 * history[0]
    smooth = op.SolverSettings(coulomb_max_iterations=3, coulomb_fd_eps=1e-6)
    _, cost_smooth, _, _ = op.ilqr(prob, U0, smooth)
    assert cost_smooth > 0.995 * history[0]
