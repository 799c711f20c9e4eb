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


def test_an_episodes_metrics_are_its_infos_own_summaries():
    """One swing-up episode with the energy ledger, kept whole (run_episode): the dm_control
    score, the ledger's final values and the largest residual, recomputed from its infos."""
    from agents import make_baseline  # noqa: PLC0415

    env = ev.make_env("pendulum-swingup", "oracle", {"energy": True, "episode_seconds": 1.0})
    roll = ev.run_episode(env, make_baseline("oracle"), seed=ev.eval_seeds(1)[0], keep_trace=True)
    m, infos = roll.metrics, roll.infos
    assert len(infos) == m["length"] == 20
    assert m["dmc_score"] == pytest.approx(1000 * np.mean([i["dmc_reward"] for i in infos]),
                                           rel=1e-12)
    last = infos[-1]["energy"]
    for key in ("supplied", "dissipated", "external", "residual"):
        assert m[f"energy_{key}"] == last[key], key
    assert m["energy_supplied"] != infos[-2]["energy"]["supplied"]  # it accumulates
    assert m["energy_dissipated"] != infos[-2]["energy"]["dissipated"]
    res = max(abs(i["energy"]["residual"]) for i in infos)
    assert m["energy_residual_max"] == res
    assert m["energy_H_max"] == max(abs(i["energy"]["H"]) for i in infos)
    assert m["diverged"] is False and m["terminated"] is False


def test_a_diverged_episode_is_reported_diverged_not_fallen():
    """The step that diverges ends the episode: its metrics say diverged, and no fall."""
    from experiments.evaluate import episode_metrics  # noqa: PLC0415

    env = ev.make_env("arm2-reach", "dac")
    env.reset(seed=0, options={"qpos": [0.0, 0.0], "qvel": [5e3, -5e3]})
    infos, rewards = [], []
    obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
    infos.append(info)
    rewards.append(r)
    assert term and info["diverged"]
    m = episode_metrics(rewards, infos, terminated=term, control_period=0.01)
    assert m["diverged"] is True and m["terminated"] is True and m["hard_violation"] is False
    # a step before it that did not diverge does not hide the last one's flag
    calm = {**info, "diverged": False}
    m2 = episode_metrics([0.0, r], [calm, info], terminated=True, control_period=0.01)
    assert m2["diverged"] is True


def test_an_unknown_task_is_refused_naming_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown task 'hopper'; known tasks: pendulum, "
                                         r"pendulum-hard, .*chain5-reach"):
        ev.check_task("hopper")
