"""dacph score: outside methods on the suite's protocol, under the public contract."""
import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import envs
from experiments import evaluate as ev
from experiments import leaderboard as lb
from experiments import methods as mt
from experiments import rundirs as rd
from experiments.cli import main
from experiments.files import read_csv
from experiments.score import ScoreConfig, plan, score_job

OUTSIDE = Path(__file__).parent / "methods" / "outside.py"


#: evaluation states of the runs below that check a run's numbers, not the 50-state default
#: (test_one_tasks_failure_leaves_the_others_and_exits_1 scores on all 50 through the command
#: line); their costs are checked state by state against leaderboard/states/
EVAL = 4
#: validation states of the learner that offers intermediate policies (not the protocol's 10):
#: of its three candidates, the lhs law it offers is the best on any of them (the zero input
#: falls)
VALIDATION = 2


def spec(factory: str) -> str:
    return f"{OUTSIDE}:{factory}"


def _committed(task_id: str, method: str, n: int = EVAL) -> list[float]:
    """The committed per-state costs of ``method`` (lhs or oracle) on the first ``n``
    evaluation states of ``task_id``."""
    states = lb.reference_states(task_id)
    seeds = list(states)[:n]
    assert seeds == ev.eval_seeds(n)
    return [states[s][method] for s in seeds]


def _costs(cfg, run: Path) -> tuple[list[float], list[float]]:
    """The per-state costs of a run's eval.csv: (the method's, the oracle reference's)."""
    own, oracle = ev.split_eval_rows(cfg.method, read_csv(run / rd.EVAL))
    return [float(r["cost"]) for r in own], [float(r["cost"]) for r in oracle]


def _one(factory: str, task: str, out: Path, **changes):
    """Plan ``factory`` on ``task`` and run its first run in this process."""
    runs, refused = plan(ScoreConfig(method=spec(factory), tasks=(task,), out=out))
    assert not refused, refused
    run = dataclasses.replace(runs[0], **changes)
    path, reused, _ = score_job(run.to_dict())
    return run, Path(path)


def test_a_controller_that_follows_the_lhs_law_scores_as_lhs(tmp_path):
    """Its rows are the committed lhs reference's, state by state (on the first evaluation
    states), and `dacph eval` of its run gives them again."""
    cfg, run = _one("make", "pendulum-hard", tmp_path, eval_episodes=EVAL)
    s = rd.read_json(run / rd.SUMMARY)
    assert s["kind"] == "controller" and s["select"] == "controller"
    assert s["eval_seeds"] == ev.eval_seeds(EVAL)
    lhs, oracle = _committed("pendulum-hard-v1", "lhs"), _committed("pendulum-hard-v1", "oracle")
    own, ref = _costs(cfg, run)
    assert own == pytest.approx(lhs, rel=1e-9) and ref == pytest.approx(oracle, rel=1e-9)
    assert s["eval_cost_mean"] == pytest.approx(np.mean(lhs), rel=1e-9)
    assert s["oracle_cost_mean"] == pytest.approx(np.mean(oracle), rel=1e-9)
    assert s["actions_clipped"]["rows"] == 0
    assert main(["eval", str(run)]) == 0
    again = rd.read_json(run / "evals" / "default" / rd.SUMMARY)
    assert again["eval_cost_mean"] == s["eval_cost_mean"]
    assert (run / "evals" / "default" / rd.EVAL).read_text() == (run / rd.EVAL).read_text()
    # a finished run is reused
    assert score_job(cfg.to_dict())[1] is True


def test_a_policy_that_reads_the_oracle_fails_naming_the_key(tmp_path):
    _, run = _one("cheat", "pendulum", tmp_path)
    err = rd.read_json(run / rd.FAILED)["error"]
    assert "method outside.cheat on task pendulum: act raised KeyError" in err
    assert "info['next_u_oracle'] is withheld from outside methods: it is privileged" in err
    assert sorted(p.name for p in run.iterdir()) == [rd.CONFIG, rd.FAILED]  # nothing half-written


@pytest.mark.parametrize("factory, expected", [
    ("wrong_shape", "act returned an action of shape (2,); expected shape (1,) (refused)"),
    ("nan_action", "act returned a non-finite action"),
    ("greedy", "the learner stepped past its budget of 45 episodes and 9000 env steps"),
])
def test_bad_actions_and_budgets_are_refused_with_method_and_task(tmp_path, factory, expected):
    _, run = _one(factory, "pendulum", tmp_path)
    err = rd.read_json(run / rd.FAILED)["error"]
    assert err.startswith("method outside") and "pendulum" in err and expected in err, err
    assert not (run / rd.SUMMARY).exists()


def test_actions_outside_the_space_are_clipped_and_counted(tmp_path):
    _, run = _one("too_large", "pendulum", tmp_path, eval_episodes=EVAL)
    s = rd.read_json(run / rd.SUMMARY)
    assert s["actions_clipped"]["rows"] == s["actions_clipped"]["of"] > 0
    # clipped to the motor's limit: the input applied is the action space's bound
    assert s["eval_control_energy_mean"] > 0 and np.isfinite(s["eval_cost_mean"])


def test_a_learner_trains_on_the_training_design_and_is_selected_on_validation(tmp_path):
    cfg, run = _one("offers", "arm2-reach", tmp_path, episodes=2,
                    env_steps=2 * mt.task_info("arm2-reach").episode_steps, eval_episodes=EVAL,
                    validation_episodes=VALIDATION)
    s = rd.read_json(run / rd.SUMMARY)
    # the one episode ran its full length: the arms' training episodes do not end at a fall
    assert s["episodes"] == 1 and s["env_steps"] == envs.make("arm2-reach").unwrapped.max_steps
    assert s["select"] == "best" and s["candidates"] == 3 and s["selected_episode"] == 1
    # the selected policy is the lhs law: its costs are the committed lhs costs of these states
    assert _costs(cfg, run)[0] == pytest.approx(_committed("arm2-reach-v1", "lhs"), rel=1e-9)
    assert s["cost_ratio"] == pytest.approx(np.sum(_committed("arm2-reach-v1", "lhs")) / np.sum(
        _committed("arm2-reach-v1", "oracle")), rel=1e-9)
    assert s["last_policy"]["cost_ratio"] > 5  # the zero input falls
    metrics = (run / rd.METRICS).read_text().splitlines()
    assert metrics[0].startswith("episode,env_steps,return,cost,length")
    assert (run / "figures" / "learning_curve.png").stat().st_size > 0


def test_the_training_env_is_public_and_hides_the_plant():
    counter = {"episodes": 0, "env_steps": 0, "rows": []}
    env = mt.training_env_factory("pendulum-hard", 15, mt.Budget(1, 10), method="m",
                                  counter=counter)()
    obs, info = env.reset()
    assert "next_u_oracle" not in info and "u_oracle" not in info and "e_pi" not in info
    assert env.spec is None and env.unwrapped is env
    assert not any("friction" in k for k in vars(env))
    with pytest.raises(KeyError, match=r"info\['u_oracle'\] is withheld"):
        info["u_oracle"]


@pytest.mark.parametrize("method, expected", [
    ("nomodule_xyz:make", "method nomodule_xyz:make: no module 'nomodule_xyz'"),
    (f"{OUTSIDE}:absent", "has no 'absent'; it defines"),
    ("no/such/file.py:make", "no file no/such/file.py"),
    ("examples", "is not MODULE:FACTORY or FILE.py:FACTORY"),
    (f"{OUTSIDE}:make --seeds 3", "--seeds and --first-seed apply to a learner"),
])
def test_a_method_that_cannot_be_loaded_is_refused_before_anything_runs(
        tmp_path, capsys, method, expected):
    assert main(["score", "--method", *method.split(), "--tasks", "pendulum", "--out",
                 str(tmp_path / "o")]) == 2
    assert expected in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_one_tasks_failure_leaves_the_others_and_exits_1(tmp_path, capsys):
    """A factory that raises on the cart-pole: the pendulum is scored and reported beside the
    references, the cart-pole's failure is named, exit status 1."""
    out = tmp_path / "o"
    assert main(["score", "--method", spec("picky"), "--tasks", "pendulum", "cartpole",
                 "--out", str(out), "--workers", "1", "--bootstrap-reps", "50",
                 "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "cartpole: method" in err and "the factory raised RuntimeError: no cart-poles" in err
    board = (out / "leaderboard.md").read_text()
    assert "| pendulum-v1 | 0.96 [0.96, 0.96] | 2.63 [2.62, 2.64] |" in board
    assert "| cartpole-v1 | failed: method" in board
    s = json.loads((out / "summary.json").read_text())
    assert s["scored"] == ["pendulum"] and "cartpole" in s["errors"]
    assert (out / "pendulum" / "report.md").is_file() and (out / "figures" /
                                                           "scores_by_task.png").is_file()
    assert s["p_better"]["pendulum"]["dac"]["point"] == 0.0  # lhs is below every learner
    # the anchored score leads, recomputed from the committed files by hand
    base = json.loads((lb.ROOT / "baselines" / "pendulum-v1.json").read_text())
    mean = {m: float(np.mean(c)) for m, c in base["evaluation"]["cost"].items()}
    floor = min(mean["lhs"], mean["zero"])
    opt = float(np.mean([float(line.split(",")[2]) for line in
                         (lb.ROOT / "optimum" / "pendulum-v1.csv").read_text().splitlines()[1:]]))
    row = next(r for r in csv.DictReader(open(out / "scores.csv")) if r["task"] == "pendulum")
    cost = float(row["eval_cost"])
    assert float(row["anchored_score"]) == pytest.approx((floor - cost) / (floor - opt), abs=1e-12)
    assert float(row["gap_to_optimum"]) == pytest.approx(cost / opt - 1, rel=1e-12)
    assert float(row["rms_u_minus_oracle"]) > 0
    assert board.index("## Anchored score") < board.index("## Normalized score")
    lqr = (floor - mean["lqr"]) / (floor - opt)
    assert s["per_task_anchored"]["pendulum"]["lqr"]["point"] == pytest.approx(lqr, rel=1e-9)
    assert s["per_task_anchored"]["pendulum"][s["method"]]["point"] == pytest.approx(0, abs=1e-12)
    assert "| cartpole-v1 | failed: method" in board.split("## Normalized")[0]
    task_report = (out / "pendulum" / "report.md").read_text()
    assert "Anchored score (0: the floor, lhs 66.85; 1: the known-plant optimum 24.12)" in task_report
    assert "| lqr | 0.999 [0.999, 0.999] | 0.00132 [0.00132, 0.00132] |" in task_report


def test_a_checkpointing_learner_resumes_where_it_was_interrupted(tmp_path, monkeypatch):
    """A learner stopped after its second of three episodes, started again, goes on from its
    checkpoint: the same episodes (reset seeds, costs, env steps) as the run never stopped."""
    steps = mt.task_info("pendulum").episode_steps
    changes = {"episodes": 3, "env_steps": 3 * steps, "eval_episodes": EVAL}
    _, whole = _one("resumable", "pendulum", tmp_path / "whole", **changes)
    stop = tmp_path / "stop"
    stop.write_text("2")
    monkeypatch.setenv("DACPH_TEST_INTERRUPT", str(stop))
    cfg, run = _one("resumable", "pendulum", tmp_path / "cut", **changes)
    assert "learn raised RuntimeError: interrupted" in rd.read_json(run / rd.FAILED)["error"]
    from experiments.score import checkpoint_path
    assert checkpoint_path(cfg).is_file()
    stop.unlink()
    _, run = _one("resumable", "pendulum", tmp_path / "cut", **changes)
    s, w = rd.read_json(run / rd.SUMMARY), rd.read_json(whole / rd.SUMMARY)
    assert s["checkpoints"]["resumed_from"]["episodes"] == 2 and s["checkpoints"]["saved"] == 1
    assert w["checkpoints"] == {"saved": 3, "resumed_from": None}
    assert (s["episodes"], s["env_steps"]) == (w["episodes"], w["env_steps"]) == (3, 3 * steps)
    assert (run / rd.METRICS).read_text() == (whole / rd.METRICS).read_text()
    assert not checkpoint_path(cfg).exists()  # removed once the run is whole


def test_a_checkpoint_during_an_episode_is_refused(tmp_path):
    _, run = _one("saves_mid_episode", "pendulum", tmp_path, episodes=1,
                  env_steps=mt.task_info("pendulum").episode_steps, eval_episodes=EVAL)
    assert "checkpoints.save was called during an episode (after 1 steps)" in rd.read_json(
        run / rd.FAILED)["error"]


def test_the_aggregate_goes_over_the_tasks_every_method_has_and_the_figure_shows_every_method(
        tmp_path):
    """The committed learned rows miss some tasks: the aggregate leaves those tasks out for
    every method (rather than leaving the learned methods out), and the figure still shows the
    learned methods' points on the tasks they have."""
    from experiments import plots, stats  # noqa: PLC0415
    from experiments.score import aggregate_columns  # noqa: PLC0415

    nan = math.nan
    mine = np.array([[1.0, 2.0, 3.0], [1.1, 2.1, 3.1]])
    refs = {"dac": np.array([[2.0, nan, 4.0], [2.2, nan, 4.4]]),
            "lhs": np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]]), "none": np.zeros((0, 3))}
    assert aggregate_columns(mine, refs) == [0, 2]
    assert aggregate_columns(mine, {"dac": np.full((2, 3), nan)}) == [0, 1, 2]  # none in common
    assert aggregate_columns(np.array([[1.0, nan, 2.0]]), {}) == [0, 2]  # a failed task
    per_task = {t: stats.interval_estimates({m: v[:, j] for m, v in {"mine": mine, **refs}.items()
                                             if v.size and np.isfinite(v[:, j]).all()}, reps=20)
                for j, t in enumerate(("a", "b", "c"))}
    assert "dac" not in per_task["b"]
    agg = stats.interval_estimates({"mine": mine[:, [0, 2]], "dac": refs["dac"][:, [0, 2]]},
                                   reps=20)
    path = plots.suite_scores_figure(per_task, agg, tmp_path / "f.png", title="t",
                                     aggregate_label="aggregate (2 of 3)")
    assert path.is_file() and path.stat().st_size > 1000


def test_a_wrapped_pole_angle_is_drawn_with_a_gap_at_plus_minus_pi():
    """The swing-up tasks' pole angle wraps in [-pi, pi): the rollout figures break its line
    where it passes +-pi instead of drawing a vertical line across the panel; an angle that
    does not wrap is drawn as it is."""
    from experiments.plots import _unwrapped_lines  # noqa: PLC0415

    t = np.arange(5.0)
    q = np.array([3.0, 3.1, -3.1, -3.0, -2.9])  # passes +pi between samples 1 and 2
    tt, qq = _unwrapped_lines(t, q)
    assert np.isnan(qq[2]) and np.isnan(tt[2]) and len(qq) == 6
    assert np.array_equal(qq[~np.isnan(qq)], q) and np.array_equal(tt[~np.isnan(tt)], t)
    calm = np.array([0.5, 0.2, -0.3, -2.0, 1.0])  # steps below pi: no gap
    assert np.array_equal(_unwrapped_lines(t, calm)[1], calm)
