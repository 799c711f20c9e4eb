"""experiments/evaluate.py's metrics and tables, on hand-made inputs."""
import math

import numpy as np
import pytest

from experiments import evaluate as ev


def test_swingup_metrics_time_the_last_entry_into_the_upright_band():
    Ts, band = 0.01, ev.UPRIGHT_BAND
    pole = np.array([3.0, 1.0, 0.5 * band, 2 * band, 0.9 * band, 0.1 * band, 0.0])
    e_q = np.column_stack([np.zeros_like(pole), pole])  # the pole is the last dof
    dmc = np.array([0.0, 0.1, 0.9, 0.5, 0.95, 1.0, 1.0])
    m = ev.swingup_metrics(dmc, e_q, Ts)
    assert m["dmc_score"] == pytest.approx(1000 * dmc.mean())
    # in the band from step 4 on (it left it at step 3): up from the end of period 5
    assert m["upright_end"] is True and m["upright_s"] == pytest.approx(5 * Ts)
    assert ev.swingup_metrics(dmc, -e_q, Ts)["upright_s"] == pytest.approx(5 * Ts)  # |e_q|
    down = ev.swingup_metrics(dmc[:4], e_q[:4], Ts)
    assert down["upright_end"] is False and math.isnan(down["upright_s"])
    always = ev.swingup_metrics(dmc[4:], e_q[4:], Ts)
    assert always["upright_s"] == pytest.approx(Ts)


def test_split_eval_rows_takes_the_halves_by_place():
    mine = [{"policy": "dac", "seed": s} for s in (1, 2)]
    ref = [{"policy": "oracle", "seed": s} for s in (1, 2)]
    assert ev.split_eval_rows("dac", mine + ref) == (mine, ref)
    own = [{"policy": "oracle", "seed": s} for s in (1, 2)]
    assert ev.split_eval_rows("oracle", own + ref) == (own, ref)  # labels alike: by place
    for bad in (mine + ref[:1], ref + mine, mine + ref[::-1], mine + ref + ref[:1]):
        with pytest.raises(ValueError, match="is not dac's episodes followed by the oracle's"):
            ev.split_eval_rows("dac", bad)


def test_learning_table_has_a_row_a_run_and_counts_the_settled():
    runs = [{"task": "pendulum", "method": "dac", "seed": 15, "episodes_to_threshold": 3,
             "settled_episode": 4, "relapses": 0, "max_ratio_after_threshold": 1.05,
             "cost_ratio": 0.38, "train_steps_per_s": 91.2, "train_time_s": 310.0,
             "eval_episodes": 50},
            {"task": "pendulum", "method": "e2e", "seed": 15, "episodes_to_threshold": None,
             "settled_episode": None, "relapses": None, "max_ratio_after_threshold": None,
             "cost_ratio": 2.5, "train_steps_per_s": 88.0, "train_time_s": 330.0}]
    lines = ev.learning_table(runs).splitlines()
    assert lines[0].split() == ["task", "method", "seed", "first<=1.1x", "settled", "relapses",
                                "max", "after", "final", "steps/s", "train", "s"]
    assert set(lines[1]) == {"-"} and len(lines[1]) == len(lines[0])
    assert lines[2].split() == ["pendulum", "dac", "15", "3", "4", "0", "1.05", "0.38", "91", "310"]
    assert lines[3].split() == ["pendulum", "e2e", "15", "-", "-", "-", "-", "2.50", "88", "330"]
    assert lines[4].startswith("1/2 runs settled within 1.1x of the oracle's evaluation cost by "
                               "episode 15") and "on 50 states" in lines[4]


def test_evaluate_runs_every_state_alone_when_each_keeps_its_trace():
    """keep_traces = every seed: each episode runs on the env itself with its trajectory, and
    no vector env is built (none would have a row left)."""
    env = ev.make_env("pendulum", "oracle")
    from agents import make_baseline  # noqa: PLC0415

    seeds = ev.eval_seeds(2)
    rolls = ev.evaluate(env, make_baseline("oracle"), seeds, keep_traces=2)
    assert [r.seed for r in rolls] == seeds and all(r.qpos is not None for r in rolls)
    batched = ev.evaluate(env, make_baseline("oracle"), seeds)
    assert [r.metrics["cost"] for r in batched] == pytest.approx([r.metrics["cost"] for r in rolls],
                                                                 rel=1e-12)
    assert all(r.qpos is None for r in batched)
