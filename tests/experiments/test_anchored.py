"""The anchored score (experiments/anchored.py), recomputed from the committed rows."""
from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.anchored import anchored_score, anchors, floor_of, gap_to_optimum, score_rows
from experiments.optimum import load_optimum
from experiments.references import load_baselines


def test_formula_and_its_refusals():
    assert anchored_score(10.0, 10.0, 2.0) == 0.0
    assert anchored_score(2.0, 10.0, 2.0) == 1.0
    assert anchored_score(6.0, 10.0, 2.0) == pytest.approx(0.5)
    assert anchored_score(14.0, 10.0, 2.0) == pytest.approx(-0.5)
    for floor, opt in ((2.0, 2.0), (2.0, 3.0), (1.0, 0.995), (math.nan, 1.0), (5.0, -1.0)):
        with pytest.raises(ValueError, match="floor above the optimum"):
            anchored_score(1.0, floor, opt)


def test_floor_is_lhs_unless_zero_input_is_cheaper():
    mk = lambda lhs, zero: {"evaluation": {"mean": {"lhs": lhs, "zero": zero}}}  # noqa: E731
    assert floor_of(mk(3.0, 5.0)) == ("lhs", 3.0)
    assert floor_of(mk(6.0, 5.0)) == ("zero", 5.0)


@pytest.mark.parametrize("task", ["pendulum", "arm2-reach"])
def test_anchors_from_the_committed_rows(task):
    base, rows = load_baselines(task), load_optimum(task)
    a = anchors(task)
    costs = base["evaluation"]["cost"]
    floor = min(np.mean(costs["lhs"]), np.mean(costs["zero"]))
    assert a.floor == pytest.approx(floor, rel=1e-12)
    assert a.optimum == pytest.approx(np.mean([r["cost"] for r in rows]), rel=1e-12)
    assert a.score(a.floor) == 0.0 and a.score(a.optimum) == pytest.approx(1.0)
    # every reference's score and gap from its per-state rows
    scored = score_rows([{"task": task, "eval_cost": float(np.mean(costs[m]))}
                         for m in ("lhs", "oracle", "pd", "lqr")])
    for m, r in zip(("lhs", "oracle", "pd", "lqr"), scored):
        c = np.mean(costs[m])
        assert r["anchored_score"] == pytest.approx((floor - c) / (floor - a.optimum))
        assert r["gap_to_optimum"] == pytest.approx(gap_to_optimum(c, a.optimum))
        assert r["gap_to_optimum"] >= 0  # the optimum is at most every reference's cost
    assert math.isnan(score_rows([{"task": "no-such-task", "eval_cost": 1.0}])[0]["anchored_score"])


def test_rows_on_other_states_or_designs_are_not_scored():
    a = anchors("pendulum")
    same, other = score_rows([{"task": "pendulum", "eval_cost": a.floor, "oracle_cost": a.oracle},
                              {"task": "pendulum", "eval_cost": a.floor,
                               "oracle_cost": a.oracle * 1.01}])
    assert same["anchored_score"] == 0.0
    assert math.isnan(other["anchored_score"]) and math.isnan(other["gap_to_optimum"])


def test_the_committed_files_go_by_the_registrys_version_of_each_task():
    import envs
    from experiments.references import baselines_path, task_version

    for name, spec in envs.TASKS.items():
        assert task_version(name) == f"v{spec.version}"
        assert baselines_path(name).name == f"{spec.id}.json"
    assert load_baselines("pendulum")["version"] == task_version("pendulum")
