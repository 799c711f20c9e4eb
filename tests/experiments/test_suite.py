"""``dacph suite`` end to end on every system (pendulum, cart-pole, arm, chain) with tiny budgets,
and its bad-input errors. Real libraries throughout; only the budgets are tiny."""
from __future__ import annotations

import json
import re
import math
from dataclasses import replace
from pathlib import Path

import pytest

from agents import SACConfig
from experiments import rundirs as rd
from experiments.cli import main as cli_main
from experiments.files import read_csv
from experiments.planning import plan_line
from experiments.protocols.suite import SuiteConfig, run_suite
from experiments.provenance import run_state
from experiments.recording import read_recording

TINY_SAC = SACConfig(hidden_sizes=(16, 16), batch_size=16, init_random_frames=5, utd_ratio=1.0,
                     min_updates_per_episode=20)
#: one task per system: pendulum, cart-pole, 2-link arm (tracking), generated chain
TASKS = ("pendulum-hard", "cartpole", "arm2-track", "chain3-reach")
#: final-evaluation states per run (the registry's 50 would spend most of the fixture's time)
EVAL = 4


@pytest.fixture(scope="module")
def suite_out(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("suite")
    run_suite(SuiteConfig(tasks=TASKS, out=out, seeds=1, episodes=2, sac=TINY_SAC,
                          env=("episode_seconds=0.3",), eval_episodes=EVAL, workers=2,
                          progress=False, bootstrap_reps=100))
    return out


def test_suite_writes_a_leaderboard_over_every_task_and_method(suite_out):
    s = json.loads((suite_out / "summary.json").read_text())
    assert s["tasks"] == list(TASKS)
    assert set(s["methods"]) == {"dac", "e2e", "residual", "lhs", "oracle", "pd", "lqr"}
    rows = read_csv(suite_out / "scores.csv")
    assert len(rows) == len(TASKS) * 7
    assert {int(r["seed"]) for r in rows} == {10}  # reported on a fresh seed by default
    for r in rows:
        cost, oracle, score = float(r["eval_cost"]), float(r["oracle_cost"]), float(r["score"])
        assert cost > 0 and oracle > 0
        assert score == pytest.approx(oracle / cost, rel=1e-9)
    # the baselines' costs against a fresh evaluation, one episode after another, on the
    # suite's evaluation states (the suite ran them batched, in its workers)
    from agents import make_baseline  # noqa: PLC0415
    from experiments import evaluate as ev  # noqa: PLC0415
    n = json.loads((suite_out / TASKS[0] / "runs" / f"{TASKS[0]}__lhs" / rd.SUMMARY
                    ).read_text())["eval_episodes"]
    assert n == EVAL  # --eval-episodes reaches every run
    for t in TASKS:
        for m in ("lhs", "oracle"):
            env = ev.make_env(t, m, {"episode_seconds": 0.3})
            fresh = ev.mean_cost(ev.evaluate(env, make_baseline(m), ev.eval_seeds(n), batched=False))
            (row,) = [r for r in rows if r["task"] == t and r["method"] == m]
            assert float(row["eval_cost"]) == pytest.approx(fresh, rel=1e-9), (t, m)
    # every row's costs are its run's eval.csv halves: the run's own episodes, then its
    # oracle reference's (an oracle run labels both "oracle"; its score is one over the other)
    for r in rows:
        name = f"{r['task']}__{r['method']}" + ("" if r["method"] in ("lhs", "oracle", "pd", "lqr")
                                                 else "__10")  # a baseline: one run a task
        evals = read_csv(suite_out / r["task"] / "runs" / name / rd.EVAL)
        own = [float(e["cost"]) for e in evals[:EVAL]]
        ref = [float(e["cost"]) for e in evals[EVAL:]]
        assert len(own) == len(ref) == EVAL and {e["policy"] for e in evals[:EVAL]} == {r["method"]}
        assert float(r["eval_cost"]) == pytest.approx(sum(own) / EVAL, rel=1e-12)
        assert float(r["oracle_cost"]) == pytest.approx(sum(ref) / EVAL, rel=1e-12)
        assert float(r["cost_ratio"]) == pytest.approx(sum(own) / sum(ref), rel=1e-12)
    oracle = [float(r["score"]) for r in rows if r["method"] == "oracle"]
    assert oracle == pytest.approx([1.0] * len(TASKS), rel=1e-9)  # deterministic baselines
    board = (suite_out / "leaderboard.md").read_text()
    assert "partial" not in board.splitlines()[0] and s["pending_tasks"] == []
    for t in TASKS:
        assert f"| {t} | 2 |" in board
    for fig in s["figures"]:
        assert Path(fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_leaderboards_numbers_follow_from_the_scores_rows(suite_out):
    """summary.json's normalized-score IQMs recomputed from scores.csv: per task the mean of
    the middle half of its seeds' scores, over tasks that of every run's (4 tasks x 1 seed:
    the lowest and highest are dropped), and the runs within 1.2x the oracle counted from the
    rows' cost ratios."""
    import reference_stats as ref  # noqa: PLC0415

    rows = read_csv(suite_out / "scores.csv")
    s = json.loads((suite_out / "summary.json").read_text())
    for m in s["methods"]:
        mine = [r for r in rows if r["method"] == m]
        by_task = {t: [float(r["score"]) for r in mine if r["task"] == t] for t in TASKS}
        for t, scores in by_task.items():
            est = s["per_task_iqm"][t][m]
            assert est["point"] == pytest.approx(ref.trimmed_mean(scores), rel=1e-12), (t, m)
            assert est["lo"] == est["hi"] == est["point"]  # one seed: no spread to bootstrap
            within = sum(float(r["cost_ratio"]) <= s["target_ratio"] for r in mine
                         if r["task"] == t)
            assert s["within_target"][f"{t}/{m}"] == within
        every = [x for scores in by_task.values() for x in scores]
        agg = s["aggregate_iqm"][m]
        assert agg["point"] == pytest.approx(ref.trimmed_mean(every), rel=1e-12), m
        assert agg["lo"] <= agg["point"] <= agg["hi"]
    # the IQM of four scores is not their mean: what replacing it would change
    dac = [float(r["score"]) for r in rows if r["method"] == "dac"]
    assert ref.trimmed_mean(dac) != pytest.approx(sum(dac) / len(dac), rel=1e-6)


def test_each_task_has_its_compare_report_and_a_side_by_side_recording(suite_out):
    for t in TASKS:
        folder = suite_out / t
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["task"] == t and summary["episodes"] == 2
        comps = list((folder / rd.ROLLOUTS).glob("comparison_*.rrd"))
        assert len(comps) == 1
        counts = read_recording(comps[0])
        for m in ("dac", "e2e", "residual", "lhs", "oracle"):
            assert any(k.startswith(f"world/{m}/") for k in counts), (t, m)
            assert any(k.startswith(f"signals/{m}/") for k in counts), (t, m)


def test_suite_is_resumable_and_reuses_finished_runs(suite_out, tmp_path):
    """A second suite over one of the tasks, in a copy of the module's suite folder (which the
    other tests read, in whatever order they run), trains nothing."""
    import shutil  # noqa: PLC0415

    suite_out = Path(shutil.copytree(suite_out, tmp_path / "suite"))
    s0 = json.loads((suite_out / "summary.json").read_text())
    run_suite(SuiteConfig(tasks=TASKS[:1], out=suite_out, seeds=1, episodes=2, sac=TINY_SAC,
                          env=("episode_seconds=0.3",), eval_episodes=EVAL, workers=1,
                          progress=False, bootstrap_reps=100))
    task_summary = json.loads((suite_out / TASKS[0] / "summary.json").read_text())
    assert task_summary["runs_reused"] == task_summary["runs"] == 7  # 3 learned + 4 fixed
    s1 = json.loads((suite_out / "summary.json").read_text())
    # the runs' own time is kept through the reuse: this call trained nothing
    assert s1["runs_reused"] == s1["runs"] == 7
    assert s1["run_wall_s_sum"] == task_summary["run_wall_s_sum"] > 0
    assert s0["run_wall_s_sum"] > s1["run_wall_s_sum"]  # four tasks' runs against one's
    board = (suite_out / "leaderboard.md").read_text()
    assert (f"7 of 7 runs finished before it started and were reused). The runs' own training "
            f"loops took {s1['run_wall_s_sum'] / 3600:.2f} h of worker time") in board
    a0 = s0["per_task_iqm"][TASKS[0]]["dac"]["point"]
    a1 = s1["per_task_iqm"][TASKS[0]]["dac"]["point"]
    assert math.isclose(a0, a1, rel_tol=1e-12)


@pytest.mark.parametrize("argv,match", [
    (["suite", "--tasks", "pendulum", "hopper"], "unknown task.*'hopper'.*known tasks: pendulum"),
    (["compare", "--task", "hopper"], "unknown task 'hopper'; known tasks: pendulum"),
    (["train", "--task", "arm2"], "unknown task 'arm2'; known tasks: .*arm2-reach"),
    (["suite", "--methods", "dac", "lhs"], "needs the oracle"),
])
def test_bad_task_names_fail_before_anything_is_written(tmp_path, capsys, argv, match):
    out = tmp_path / "out"
    rc = cli_main(argv + ["--out", str(out)])
    assert rc == 2
    import re  # noqa: PLC0415

    assert re.search(match, capsys.readouterr().err)
    assert not out.exists() or not any(p.is_file() for p in out.rglob("*"))


def test_reports_say_when_training_episodes_differ_from_evaluation(suite_out):
    """The arms train on full-length episodes (fall=none) and are evaluated with falls ending
    the episode; the report says so for them and not for the pendulum."""
    from experiments.protocols.train import TrainConfig, make_training_env
    arm = (suite_out / "arm2-track" / "report.md").read_text()
    pend = (suite_out / "pendulum-hard" / "report.md").read_text()
    assert "Training episodes run with `fall=none`" in arm
    assert "Training episodes run with" not in pend
    env = make_training_env(TrainConfig(task="arm2-track", seed=0))
    assert env.unwrapped.task.fall == "none"
    assert make_training_env(TrainConfig(task="cartpole")).unwrapped.task.fall == "terminate"


def test_compare_reports_name_each_tasks_units_and_limits(suite_out):
    """The cart-pole's input is a force and its state mixes a slide and a hinge; its report
    says N and m, not N.m and rad, and prints no infinite soft limit."""
    cart = (suite_out / "cartpole" / "report.md").read_text()
    pend = (suite_out / "pendulum-hard" / "report.md").read_text()
    assert "u*\\| [N] |" in cart and "steady-state error [m, rad]" in cart  # markdown escapes |
    assert "|slider| <= 2.4 m, |hinge| <= 0.8 rad" in cart and "<= inf" not in cart
    assert "u*\\| [N.m] |" in pend and "|hinge| <= 0.7854 rad" in pend


def test_a_task_is_reported_as_soon_as_its_runs_end_and_a_failed_task_leaves_the_others(tmp_path,
                                                                                         capsys):
    """One worker runs pendulum's two baselines, then cartpole's. When pendulum's first run has
    ended, cartpole's oracle run folder gets a stray file, so that run fails when it starts.
    Pendulum's report and a partial leaderboard naming cartpole as pending must be on disk
    although the suite as a whole fails."""
    import threading  # noqa: PLC0415
    import time  # noqa: PLC0415

    out = tmp_path / "suite"
    first = out / "pendulum" / "runs" / "pendulum__lhs" / rd.SUMMARY
    stray = out / "cartpole" / "runs" / "cartpole__oracle" / "notes.txt"

    def break_cartpole():
        deadline = time.monotonic() + 300
        while not first.exists() and time.monotonic() < deadline:
            time.sleep(0.005)
        stray.parent.mkdir(parents=True, exist_ok=True)
        stray.write_text("not a run")

    spoiler = threading.Thread(target=break_cartpole, daemon=True)
    spoiler.start()
    with pytest.raises(RuntimeError, match=r"(?s)1 of 4 runs failed.*cartpole__oracle: RunDirError"):
        run_suite(SuiteConfig(tasks=("pendulum", "cartpole"), methods=("lhs", "oracle"), out=out,
                              episodes=1, seeds=1, env=("episode_seconds=0.3",), eval_episodes=2,
                              workers=1, record=0, progress=False, bootstrap_reps=50))
    spoiler.join(timeout=5)
    assert (out / "pendulum" / "report.md").is_file()
    assert not (out / "cartpole" / "report.md").exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["tasks"] == ["pendulum"] and s["pending_tasks"] == ["cartpole"]
    board = (out / "leaderboard.md").read_text()
    assert board.startswith("# dacph suite: leaderboard (partial)")
    assert "1 of 2 tasks reported; not in it: cartpole, whose runs had not all ended" in board
    assert [r["task"] for r in read_csv(out / "scores.csv")] == ["pendulum", "pendulum"]
    # cartpole's lhs run ended well and is kept for the next suite, which says so at its start
    assert rd.is_finished(out / "cartpole" / "runs" / "cartpole__lhs")
    stray.unlink()
    capsys.readouterr()
    run_suite(SuiteConfig(tasks=("pendulum", "cartpole"), methods=("lhs", "oracle"), out=out,
                          episodes=1, seeds=1, env=("episode_seconds=0.3",), eval_episodes=2,
                          workers=1, record=0, progress=True, bootstrap_reps=50))
    assert capsys.readouterr().out.splitlines()[0] == (
        "4 runs in 2 tasks: 3 finished (read, not trained again), 1 to train; 1 not timed (no "
        "finished run of their task and method yet)")
    assert "partial" not in (out / "leaderboard.md").read_text().splitlines()[0]


@pytest.mark.parametrize("verb,argv", [
    ("suite", ["--quick", "--tasks", "pendulum", "--seeds", "1"]),
    ("compare", ["--quick", "--seeds", "1"]),
    ("hypotheses", ["--quick", "--seeds", "2"]),
    ("paper", ["--quick"]),
])
def test_a_second_protocol_on_a_folder_in_use_is_refused_before_it_trains(verb, argv, tmp_path,
                                                                          capsys):
    """Two processes writing one output folder would train the runs the first has not reached
    beside it and rewrite its reports (it happened: a second ``dacph suite`` on the full
    suite's folder). While another process holds the folder, every protocol is refused at its
    start, naming the holder, and writes nothing; once the holder is gone the folder is free."""
    import subprocess  # noqa: PLC0415
    import sys  # noqa: PLC0415

    out = tmp_path / "out"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import time; from experiments import rundirs as rd\n"
         f"with rd.folder_lock(rd.Path({str(out)!r}), 'suite'):\n"
         " print('held', flush=True); time.sleep(600)"],
        cwd=Path(__file__).resolve().parents[2], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert cli_main([verb, *argv, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"{out} is being written by another process (pid {holder.pid} on " in err
        assert ": dacph suite)" in err
        assert [p.name for p in out.iterdir()] == [rd.LOCKS]  # nothing but the holder's lock
    finally:
        holder.kill()
        holder.wait(timeout=30)
    with rd.folder_lock(out, verb):  # released with the holder's process
        pass


def test_the_plan_line_times_what_is_left_by_the_finished_runs_of_each_task_and_method(suite_out):
    """A second seed of every run in the fixture's folder: each is timed by its task and
    method's finished seed (training loop and final evaluation, read from the run's files)."""
    cfg = SuiteConfig(tasks=TASKS, out=suite_out, seeds=2, episodes=2, sac=TINY_SAC,
                      env=("episode_seconds=0.3",), eval_episodes=EVAL)
    flat = [c for t in TASKS for c in cfg.compare_config(t).train_configs()]
    states = [run_state(c) for c in flat]
    assert sorted({(c.seed, s) for c, s in zip(flat, states)}) == [(10, "finished"), (11, "new")]
    seconds = 0.0
    for c in flat:  # the learned runs' first seeds time their second (a baseline: one run)
        if c.seed == 10 and c.method not in ("lhs", "oracle", "pd", "lqr"):
            run = suite_out / c.task / "runs" / c.name
            seconds += float(read_csv(run / rd.METRICS)[-1]["wall_time_s"])
            seconds += json.loads((run / rd.SUMMARY).read_text())["eval_time_s"]
    line = plan_line(states, "runs", cfgs=flat, workers=2)
    m = re.fullmatch(r"40 runs: 28 finished \(read, not trained again\), 12 to train; about "
                     r"([\d.]+) (s|min) of worker time for 12 of them at the pace of the finished "
                     r"runs of their task and method \(about ([\d.]+) (s|min) on 2 workers\)", line)
    assert m, line
    unit = {"s": 1, "min": 60}
    total, wall = float(m[1]) * unit[m[2]], float(m[3]) * unit[m[4]]
    assert total == pytest.approx(seconds, abs=0.5 * unit[m[2]]) and seconds > 1
    assert wall == pytest.approx(seconds / 2, abs=0.5 * unit[m[4]])
    # runs whose task and method have no finished run are said to be untimed; with no
    # finished run at all (a new folder) nothing is said
    pend = [c for c in flat if c.task == TASKS[0] and c.seed == 10]
    other = [replace(c, seed=12, name=c.name.replace("__10", "__12"))
             for c in flat if c.task != TASKS[0] and c.seed == 10]
    line = plan_line(["finished"] * 7 + ["new"] * 21, cfgs=pend + other, workers=None)
    assert line == ("28 runs: 7 finished (read, not trained again), 21 to train; 21 not timed "
                    "(no finished run of their task and method yet)")
    assert plan_line(["new"] * 21, cfgs=other, workers=2) == "21 runs: 21 to train"


def test_a_folder_made_for_a_failed_protocol_is_removed_while_still_locked(tmp_path,
                                                                         monkeypatch):
    """A protocol that fails before writing leaves no folder behind. The folder is removed
    while its lock is still held: a second process opening the lock in that instant is refused,
    instead of taking a lock file that is then deleted under it."""
    import fcntl  # noqa: PLC0415
    import shutil  # noqa: PLC0415

    out = tmp_path / "out"
    seen = []

    def rmtree(path, **kw):  # the real removal, after checking the lock from a second file
        with open(out / rd.LOCKS / rd.FOLDER_LOCK) as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                seen.append("free")
            except BlockingIOError:
                seen.append("held")
        real(path, **kw)

    real = shutil.rmtree
    monkeypatch.setattr(rd.shutil, "rmtree", rmtree)
    with pytest.raises(ValueError, match="unreachable"), rd.folder_lock(out, "suite"):
        raise ValueError("cluster unreachable")
    assert seen == ["held"] and not out.exists()
