"""The stability certificate (certificate=True): the LHS design's Lyapunov function along a
rollout, and the evaluation's share of periods in which it did not increase."""
import numpy as np
import pytest

import envs
from agents import make_baseline
from dacph.lhs import lyapunov_matrix
from experiments import evaluate as ev


def _shares(task, method, n=3):
    rolls = ev.evaluate(ev.make_env(task, method, {"certificate": True}), make_baseline(method),
                        ev.eval_seeds(n))
    return [(r.metrics["lyapunov_decrease_share"], r.metrics["lyapunov_max_increase"])
            for r in rolls]


def test_the_paper_pendulums_design_decreases_its_lyapunov_function_every_period():
    """On the paper's pendulum the momentum law's V = x^T P x falls in every period; on
    pendulum-hard, whose gear error defeats the design's gravity compensation, the lhs's V
    rises (it falls over) while the oracle's, which realizes the design's Pi_c, mostly falls."""
    assert all(share == 1.0 and top < 0 for share, top in _shares("pendulum", "lhs"))
    hard_lhs, hard_oracle = _shares("pendulum-hard", "lhs"), _shares("pendulum-hard", "oracle")
    assert all(share < 0.1 and top > 0 for share, top in hard_lhs)
    assert all(share > 0.5 for share, _ in hard_oracle)


def test_each_law_states_the_function_of_its_design():
    env = envs.make("pendulum", certificate=True).unwrapped
    law = env.lhs
    P = lyapunov_matrix(law.K_s)
    np.testing.assert_allclose(law.K_s.T @ P + P @ law.K_s, -np.eye(2), atol=1e-12)
    _, info = env.reset(seed=0)
    x = info["x"] - info["x_d"]
    assert info["lyapunov"] == pytest.approx(x @ P @ x) and np.isnan(info["lyapunov_change"])
    _, _, _, _, step = env.step(info["next_u_lhs"])
    x1 = step["x"] - step["x_d"]
    assert step["lyapunov_change"] == pytest.approx(x1 @ P @ x1 - x @ P @ x)
    pump = envs.make("pendulum-swingup", certificate=True)
    _, info = pump.reset(seed=0)
    E = 0.5 * info["x"][1] ** 2 + 9.81 * np.cos(info["x"][0]) - 9.81
    assert info["lyapunov"] == pytest.approx(0.5 * E ** 2, rel=1e-6)  # the pump's (E - E*)^2 / 2


def test_certificate_is_a_flag():
    with pytest.raises(ValueError, match="certificate must be True or False .* got 1"):
        envs.make("pendulum", certificate=1)
