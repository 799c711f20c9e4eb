"""Training, checkpoints, exact resume and evaluation on the pendulum with tiny budgets."""
from __future__ import annotations

import json
import shutil
import re
import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agents import SACConfig
from experiments import rundirs as rd
from experiments.checkpoints import atomic_torch_save, list_checkpoints
from experiments.files import read_csv, write_csv, write_json
from experiments.protocols.evaluate import evaluate_run
from experiments.protocols.train import (KILL_AFTER_CHECKPOINT, TIME_COLUMNS, TrainConfig, resume,
                                         train)
from experiments.provenance import _SOURCE_DIRS, run_state, source_hash
from experiments.workers import RunTally

TINY_SAC = SACConfig(hidden_sizes=(16, 16), batch_size=16, init_random_frames=10, utd_ratio=0.5,
                     min_updates_per_episode=5)
ROOT = Path(__file__).resolve().parents[2]
#: metrics columns that are wall-clock measurements, not results
CLOCK_COLUMNS = ("wall_time_s", *TIME_COLUMNS)


#: the tiny runs' episodes: 2 s (40 pendulum steps, not the task's 10 s). A fresh DAC's and
#: E2E's training episodes end at a fall before that (a residual's second one runs the 40
#: steps); the evaluation episodes of the policies that do not fall (the baselines', the
#: oracle reference's) are the shorter ones
SHORT = ("episode_seconds=2",)


def tiny(tmp: Path, method: str = "dac", **kw) -> TrainConfig:
    base = dict(task="pendulum", method=method, seed=0, episodes=4, out=tmp, name=f"{method}",
                env=SHORT, sac=TINY_SAC, curve_eval_episodes=1, eval_episodes=2,
                checkpoint_every=2, record_episodes=0, progress=False)
    return TrainConfig(**{**base, **kw})


def results(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in CLOCK_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted 4-episode DAC run (the resume tests compare against it)."""
    return train(tiny(tmp_path_factory.mktemp("ref")))


@pytest.mark.parametrize("method", ["dac", "e2e", "residual", "lhs", "oracle", "pd", "lqr"])
def test_every_method_writes_a_valid_run_directory(tmp_path, method, reference):
    run = reference if method == "dac" else train(tiny(tmp_path, method, episodes=2,
                                                       record_episodes=1 if method == "e2e" else 0))
    for name in (rd.CONFIG, rd.METRICS, rd.EVAL, rd.SUMMARY, rd.REPORT):
        assert (run / name).is_file(), name
    assert (run / rd.FIGURES / "learning_curve.png").stat().st_size > 1000
    assert list_checkpoints(run)
    cfg = TrainConfig.from_dict(rd.read_config(run))
    rows = read_csv(run / rd.METRICS)
    assert [int(r["episode"]) for r in rows] == list(range(1, cfg.episodes + 1))
    if method in ("lhs", "oracle", "pd", "lqr"):  # no training episode; one curve value at every point
        assert {r.get("return", "") for r in rows} == {""}
        assert {r["env_steps"] for r in rows} == {"0"}
        assert len({r["eval_cost"] for r in rows}) == 1
    else:
        assert all(float(r["return"]) < 0 for r in rows)
    s = json.loads((run / rd.SUMMARY).read_text())
    for key in ("task", "method", "seed", "episodes", "eval_cost_mean", "oracle_cost_mean",
                "cost_ratio"):
        assert key in s, key
    assert (s["task"], s["method"], s["episodes"]) == ("pendulum", method, cfg.episodes)
    evals = read_csv(run / rd.EVAL)
    assert len(evals) == 2 * cfg.eval_episodes  # the policy's episodes and the oracle's
    # the summary's means are those of eval.csv's rows (written per episode, before the summary)
    n = cfg.eval_episodes  # the policy's rows first, then the oracle reference's
    assert [r["policy"] for r in evals] == [method] * n + ["oracle"] * n
    mine, oracle = ([float(r["cost"]) for r in part] for part in (evals[:n], evals[n:]))
    assert s["eval_cost_mean"] == pytest.approx(np.mean(mine), rel=1e-9)
    assert s["oracle_cost_mean"] == pytest.approx(np.mean(oracle), rel=1e-9)
    if method == "oracle":
        assert s["cost_ratio"] == pytest.approx(1.0)
    if method == "e2e":  # one recording asked for: it must exist, with no failure note
        assert len(s["rollouts"]) == 1 and "rollouts_note" not in s, s.get("rollouts_note")
        assert all((run / p).stat().st_size > 1000 for p in s["rollouts"])


def test_resume_after_a_stop_reproduces_the_uninterrupted_rows_bitwise(tmp_path, reference):
    run = train(tiny(tmp_path), stop_after=2)
    assert not rd.is_finished(run)
    assert len(read_csv(run / rd.METRICS)) == 2
    resume(run)
    assert results(read_csv(run / rd.METRICS)) == results(read_csv(reference / rd.METRICS))
    assert read_csv(run / rd.EVAL) == read_csv(reference / rd.EVAL)


def test_resume_after_sigkill_loses_and_duplicates_no_row(tmp_path, reference):
    """Kill the training process (SIGKILL) right after its first checkpoint, then resume."""
    cfg = tiny(tmp_path)
    cmd = [sys.executable, "-m", "experiments.cli", "train", "--task", "pendulum", "--method",
           "dac", "--seed", "0", "--episodes", "4", "--out", str(tmp_path), "--name", "dac",
           "--curve-eval-episodes", "1", "--eval-episodes", "2", "--checkpoint-every", "2",
           "--record-episodes", "0", "--no-progress", "--env", *SHORT,
           "--sac.hidden-sizes", "16", "16", "--sac.batch-size", "16",
           "--sac.init-random-frames", "10", "--sac.utd-ratio", "0.5",
           "--sac.min-updates-per-episode", "5"]
    proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          env={**os.environ, "PYTHONHASHSEED": "0", KILL_AFTER_CHECKPOINT: "2"},
                          timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]
    run = tmp_path / "dac"
    assert [e for e, _ in list_checkpoints(run)] == [2], "killed right after checkpoint 2"
    assert TrainConfig.from_dict(rd.read_config(run)) == cfg
    assert not rd.is_finished(run)
    resume(run)
    assert results(read_csv(run / rd.METRICS)) == results(read_csv(reference / rd.METRICS))


def test_a_run_another_process_holds_is_refused_until_that_process_ends(tmp_path):
    """A second process training the same run would interleave its files with the first's.
    While another process holds the run (rd.run_lock), resume and train_or_reuse refuse it and
    name the holder; once the holder is killed the operating system releases the lock and the
    run resumes to the end."""
    from experiments.protocols.train import train_or_reuse  # noqa: PLC0415

    cfg = tiny(tmp_path, method="lhs", env=("episode_seconds=0.5",))
    run = train(cfg, stop_after=2)
    assert not rd.is_finished(run)
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from experiments import rundirs as rd\n"
         f"with rd.run_lock(rd.Path({str(run)!r})):\n print('held', flush=True); time.sleep(600)"],
        cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        for attempt in (lambda: resume(run), lambda: train_or_reuse(cfg)):
            with pytest.raises(rd.RunDirError, match=rf"{re.escape(str(run))} is being trained by "
                                                     rf"another process \(pid {holder.pid} on "):
                attempt()
        assert not rd.is_finished(run) and [e for e, _ in list_checkpoints(run)] == [2]
    finally:
        holder.kill()
        holder.wait(timeout=30)
    assert train_or_reuse(cfg) == run and rd.is_finished(run)
    # a finished run is read without the lock (a read-only folder could not take it)
    assert train_or_reuse(cfg) == run


def test_a_filesystem_without_locks_trains_unguarded_and_says_so(tmp_path, monkeypatch):
    """Where flock fails (ENOLCK: some network filesystems) the run is trained all the same,
    with a warning that names the lock file; the run then equals one trained with the lock."""
    import errno  # noqa: PLC0415

    real = rd.fcntl.flock

    def no_locks(f, op):
        if op & rd.fcntl.LOCK_EX:
            raise OSError(errno.ENOLCK, "No locks available")
        return real(f, op)

    cfg = tiny(tmp_path / "unlocked", method="lhs", env=("episode_seconds=0.5",))
    monkeypatch.setattr(rd.fcntl, "flock", no_locks)
    with pytest.warns(UserWarning, match=r"cannot lock .*lhs\.lock .*No locks available.* "
                                         r"written without the guard"):
        run = train(cfg)
    monkeypatch.setattr(rd.fcntl, "flock", real)
    assert rd.is_finished(run)
    locked = train(replace(cfg, out=tmp_path / "locked"))
    assert results(read_csv(run / rd.METRICS)) == results(read_csv(locked / rd.METRICS))


def test_evaluation_is_deterministic_and_overrides_go_to_their_own_folder(tmp_path, reference):
    s1, f1 = evaluate_run(reference, out=tmp_path / "a")
    s2, f2 = evaluate_run(reference, out=tmp_path / "b")
    assert read_csv(f1 / rd.EVAL) == read_csv(f2 / rd.EVAL)
    assert s1["eval_cost_mean"] == s2["eval_cost_mean"]
    # the final evaluation of training is the same computation
    assert s1["eval_cost_mean"] == json.loads((reference / rd.SUMMARY).read_text())["eval_cost_mean"]
    s3, f3 = evaluate_run(reference, env_overrides={"friction_scale": 3.0, "integrator": True},
                          episodes=1)
    assert f3 == reference / "evals" / "friction_scale=3__integrator=on__episodes=1"
    assert s3["overrides"] == {"friction_scale": 3.0, "integrator": True}
    assert s3["eval_episodes"] == 1 and (f3 / rd.SUMMARY).is_file()


# ---------------------------------------------------------------------------- bad inputs
def test_unknown_task_or_method_lists_the_known_ones(tmp_path):
    with pytest.raises(ValueError, match="unknown task 'moon'.*pendulum"):
        train(tiny(tmp_path, task="moon"))
    with pytest.raises(ValueError, match="unknown method 'ppo'.*dac.*oracle"):
        train(tiny(tmp_path, method="ppo"))


def test_missing_or_non_run_directories_are_refused(tmp_path):
    with pytest.raises(rd.RunDirError, match="does not exist"):
        resume(tmp_path / "nope")
    with pytest.raises(rd.RunDirError, match="not a run directory"):
        evaluate_run(tmp_path)


def test_resume_of_a_finished_run_is_refused(reference):
    with pytest.raises(rd.RunDirError, match="already finished"):
        resume(reference)


def test_corrupt_checkpoint_is_named(tmp_path):
    run = train(tiny(tmp_path, episodes=2, checkpoint_every=1), stop_after=1)
    (_, ckpt), = list_checkpoints(run)
    ckpt.write_bytes(b"not a checkpoint")
    with pytest.raises(rd.RunDirError, match=f"{ckpt.name} is corrupt"):
        resume(run)


def test_a_truncated_newest_checkpoint_falls_back_to_the_previous_good_one(tmp_path, reference):
    run = train(tiny(tmp_path, checkpoint_every=1, keep_checkpoints=3), stop_after=3)
    (_, c1), (_, c2), (_, c3) = list_checkpoints(run)
    c3.write_bytes(c3.read_bytes()[:1000])  # a session killed mid-write without the rename
    with pytest.warns(RuntimeWarning, match=f"{c3.name} is corrupt.*previous good checkpoint "
                                            f"{c2.name} \\(episode 2\\)"):
        resume(run)
    # episode 3 was trained again from episode 2's state: the run equals the uninterrupted one
    assert results(read_csv(run / rd.METRICS)) == results(read_csv(reference / rd.METRICS))


def test_a_run_written_before_tasks_had_sac_settings_still_resumes(tmp_path, reference):
    """config.json and checkpoints without the ``task_sac`` flag (runs made before it existed):
    resume finds no difference in what the run computes and ends as the uninterrupted run."""
    import torch  # noqa: PLC0415

    run = train(tiny(tmp_path), stop_after=2)
    cfg = json.loads((run / rd.CONFIG).read_text())
    del cfg["task_sac"]
    (run / rd.CONFIG).write_text(json.dumps(cfg))
    for path in (run / rd.CHECKPOINTS).glob("*.pt"):
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        del ckpt["config"]["task_sac"]
        atomic_torch_save(path, ckpt)
    resume(run)
    assert results(read_csv(run / rd.METRICS)) == results(read_csv(reference / rd.METRICS))


def test_mismatched_checkpoint_says_what_differs(tmp_path):
    run = train(tiny(tmp_path, episodes=2, checkpoint_every=1), stop_after=1)
    cfg = json.loads((run / rd.CONFIG).read_text())
    cfg["sac"]["hidden_sizes"] = [32, 32]
    (run / rd.CONFIG).write_text(json.dumps(cfg))
    with pytest.raises(rd.RunDirError, match=r"sac\.hidden_sizes: checkpoint \[16, 16\] vs run \[32, 32\]"):
        resume(run)


def test_a_new_run_never_reuses_a_non_empty_directory(tmp_path):
    (tmp_path / "dac").mkdir()
    (tmp_path / "dac" / "x").write_text("")
    with pytest.raises(rd.RunDirError, match="already exists"):
        train(tiny(tmp_path))


def test_atomic_write_leaves_no_temporary_files(tmp_path):
    write_json(tmp_path / "a.json", {"x": 1})
    write_csv(tmp_path / "a.csv", [{"episode": 1, "v": 0.1}])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "a.json"]
    assert read_csv(tmp_path / "a.csv") == [{"episode": "1", "v": "0.1"}]


def test_csv_floats_read_back_as_numbers_whatever_their_type(tmp_path):
    """numpy 2's repr of np.float64 is 'np.float64(x)': a compare's curves.csv held such
    strings, which no CSV reader takes as a number."""
    x = float(np.float64(2) / 3)
    write_csv(tmp_path / "c.csv", [{"a": np.float64(2) / 3, "b": np.float32(0.5), "c": x}])
    (row,) = read_csv(tmp_path / "c.csv")
    assert float(row["a"]) == x and float(row["b"]) == 0.5 and float(row["c"]) == x


def test_a_run_made_under_another_task_design_or_code_is_not_reused(tmp_path):
    """config.json holds only the user's settings; provenance.json pins what they resolve to
    (the task's design) and the code. A finished run whose provenance differs is refused with
    the difference named, and used only with reuse_stale."""
    from experiments.protocols.train import train_or_reuse
    cfg = tiny(tmp_path, method="lhs", task="arm2-reach", episodes=1)
    run = train(cfg)
    prov = json.loads((run / rd.PROVENANCE).read_text())
    import importlib.metadata  # noqa: PLC0415
    assert prov["package_version"] == importlib.metadata.version("dacph")
    assert prov["training_env"]["reward"] == "tolerance_effort" == prov["evaluation_env"]["reward"]
    assert re.fullmatch(r"[0-9a-f]{16}", prov["source_hash"])
    assert prov["training_env"]["fall"] == "none" and prov["evaluation_env"]["fall"] == "terminate"
    mtime = (run / rd.SUMMARY).stat().st_mtime_ns
    assert train_or_reuse(cfg) == run  # same provenance: reused as it is
    old = {**prov, "training_env": {**prov["training_env"], "fall": "terminate"},
           "source_hash": "0123456789abcdef"}
    write_json(run / rd.PROVENANCE, old)  # as the previous design and code wrote it
    with pytest.raises(rd.RunDirError, match=r"another task design \(source_hash: run "
                       r"'0123456789abcdef' vs now '[0-9a-f]{16}'; training_env.fall: run "
                       r"'terminate' vs now 'none'\).*--reuse-stale"):
        train_or_reuse(cfg)
    assert train_or_reuse(replace(cfg, reuse_stale=True)) == run
    (run / rd.PROVENANCE).unlink()  # a run from before provenance.json existed
    with pytest.raises(rd.RunDirError, match="source_hash: run '<missing>'"):
        train_or_reuse(cfg)
    assert (run / rd.SUMMARY).stat().st_mtime_ns == mtime  # never retrained or touched


@pytest.mark.parametrize("task, reward, training, unit", [
    ("arm2-reach", "tolerance_effort", ", training episodes `fall=none`", "N.m"),
    ("chain3-reach", "tolerance_effort", ", training episodes `fall=none`", "N.m"),
    ("cartpole", "tolerance_effort", "", "N")])
def test_a_runs_report_states_its_tasks_design_and_units(tmp_path, task, reward, training, unit):
    """The report reads the resolved design, not only the user's keywords (never
    'reward: env default (state)' for a registered task whose design sets the reward)."""
    run = train(tiny(tmp_path, method="oracle", task=task, episodes=1))
    text = (run / rd.REPORT).read_text()
    assert (f"training reward `{reward}`, evaluation fall handling `terminate`{training}; "
            in text)
    assert f" {unit}\n" in text.split("RMS |u - u*|")[1].split("- note")[0]


@pytest.mark.parametrize("kw, match", [
    ({"env": ("gainz=3",)}, r"unknown environment keyword gainz; accepted: .*gains"),
    ({"env": ("fall=bogus",)}, r"unknown fall handling 'bogus'"),
    ({"env": ('reward_weights=[NaN, 1, 1, 1]',)}, r"reward weight q must be a finite number"),
    ({"env": ('gains="abc"',)}, r"gains must be a pair"),
    ({"name": "../escape"}, r"--name must be a plain folder name"),
    ({"name": "a/b"}, r"--name must be a plain folder name"),
    ({"name": ".."}, r"--name must be a plain folder name"),
])
def test_bad_input_is_refused_before_anything_is_written(tmp_path, kw, match):
    out = tmp_path / "out"
    with pytest.raises(ValueError, match=match):
        train(tiny(out, **kw))
    assert not out.exists() and sorted(tmp_path.iterdir()) == [], "a refused run wrote files"


def test_the_source_hash_follows_the_source(tmp_path):
    root = Path(rd.__file__).resolve().parents[1]
    for d in _SOURCE_DIRS:
        shutil.copytree(root / d, tmp_path / d, ignore=shutil.ignore_patterns("__pycache__"))
    assert source_hash(tmp_path) == source_hash()  # a copy hashes the same
    model = tmp_path / "dacph" / "model.py"
    model.write_text(model.read_text() + "\n# an edit\n")
    assert source_hash(tmp_path) != source_hash()
    (tmp_path / "dacph" / "notes.txt").write_text("not source")
    edited = source_hash(tmp_path)
    (tmp_path / "dacph" / "notes2.txt").write_text("not source either")
    assert source_hash(tmp_path) == edited  # only *.py and *.xml count


def test_run_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o644


def test_fall_restart_fills_every_training_episode_with_its_full_length(tmp_path):
    """fall=restart: a fall resets the plant inside the training episode, so each episode
    holds max_steps transitions; falls are counted, and evaluation still ends at a fall."""
    steps = 200  # the pendulum: 10 s at 0.05 s
    run = train(tiny(tmp_path, method="dac", episodes=2, env=("fall=restart", "fall_limit=0.3"),
                     sac=replace(TINY_SAC, init_random_frames=400)))  # random actions: falls
    rows = read_csv(run / rd.METRICS)
    assert [int(r["length"]) for r in rows] == [steps, steps]
    assert [int(r["env_steps"]) for r in rows] == [steps, 2 * steps]
    assert all(int(r["falls"]) >= 2 for r in rows), [r["falls"] for r in rows]
    # the same budget under fall=terminate ends each episode at its first fall
    short = train(tiny(tmp_path, method="dac", name="term", episodes=2,
                       env=("fall=terminate", "fall_limit=0.3"),
                       sac=replace(TINY_SAC, init_random_frames=400)))
    short_rows = read_csv(short / rd.METRICS)
    assert all(int(r["length"]) < steps for r in short_rows)
    assert rd.training_falls(short_rows) == 2  # one fall ends each episode


def test_training_falls_reads_the_falls_column_else_terminated_episodes():
    assert rd.training_falls([{"falls": "3"}, {"falls": "0"}, {"falls": "2"}]) == 5
    assert rd.training_falls([{"terminated": "True"}, {"terminated": "False"},
                              {"terminated": "True", "falls": ""}]) == 2


def test_the_same_seed_gives_bitwise_equal_results_on_cpu(tmp_path, reference):
    """Two fresh runs of one config (the module's reference and a new one) write the same
    metrics.csv and summary.json, wall-clock fields aside; another seed differs."""
    clock = {"train_time_s", "eval_time_s", "train_steps_per_s", "wall_time_s", "profile_s"}
    again = train(tiny(tmp_path))
    assert results(read_csv(again / rd.METRICS)) == results(read_csv(reference / rd.METRICS))

    def summary(run):
        return {k: v for k, v in rd.read_json(run / rd.SUMMARY).items() if k not in clock}

    assert summary(again) == summary(reference)
    other = train(tiny(tmp_path, name="other", seed=1))
    assert summary(other)["eval_cost_mean"] != summary(reference)["eval_cost_mean"]


def test_a_run_that_fails_later_is_marked_failed_and_never_blocks_a_corrected_rerun(
        tmp_path, monkeypatch):
    from experiments import evaluate as ev
    from experiments.protocols.train import train_or_reuse

    cfg = TrainConfig(method="dac", episodes=3, seed=0, out=tmp_path, name="r", env=SHORT,
                      sac=TINY_SAC, eval_every=1, curve_eval_episodes=1, eval_episodes=1,
                      record_episodes=0, checkpoint_every=1, progress=False)
    real, calls = ev.evaluate, []

    def failing(*a, **k):  # the project's own evaluation fails at the second curve point
        calls.append(1)
        if len(calls) == 3:  # 1: the oracle's curve reference, 2: episode 1, 3: episode 2
            raise RuntimeError("disk on fire")
        return real(*a, **k)

    monkeypatch.setattr(ev, "evaluate", failing)
    with pytest.raises(RuntimeError, match="disk on fire"):
        train(cfg)
    monkeypatch.setattr(ev, "evaluate", real)
    run = tmp_path / "r"
    failed = json.loads((run / rd.FAILED).read_text())
    assert "disk on fire" in failed["error"] and failed["last_checkpoint_episode"] == 1
    assert not rd.is_finished(run)
    # the same config resumes the failed run (a transient failure) and clears the mark
    assert train_or_reuse(cfg) == run and rd.is_finished(run) and not (run / rd.FAILED).exists()
    # a corrected rerun with another config replaces a failed run (kept aside), not refused
    monkeypatch.setattr(ev, "evaluate", failing)
    calls.clear()
    other = replace(cfg, name="s")
    with pytest.raises(RuntimeError):
        train(other)
    monkeypatch.setattr(ev, "evaluate", real)
    fixed = replace(other, episodes=2)
    with pytest.warns(RuntimeWarning, match="held a failed run"):
        assert run_state(fixed) == "new"
    aside = [p for p in tmp_path.iterdir() if p.name.startswith("s.failed-")]
    assert len(aside) == 1 and (aside[0] / rd.FAILED).is_file()
    assert rd.is_finished(train_or_reuse(fixed))
    # and a plain `dacph train --name` into a failed run's folder starts afresh too
    monkeypatch.setattr(ev, "evaluate", failing)
    calls.clear()
    with pytest.raises(RuntimeError):
        train(replace(cfg, name="t"))
    monkeypatch.setattr(ev, "evaluate", real)
    with pytest.warns(RuntimeWarning, match="held a failed run"):
        assert rd.is_finished(train(replace(cfg, name="t")))


# ---------------------------------------------------------------------------- policy selection
def test_a_selected_last_episode_is_the_last_policy_scored_once(tmp_path, monkeypatch):
    """Where the selected snapshot is the last episode's, the final evaluation scores it once
    and reports it as the last policy too; where it is an earlier one, the last policy is
    scored on the evaluation states first."""
    from experiments import evaluate as ev

    real, policies = ev.evaluate, []

    def counting(env, policy, seeds, *a, **k):
        if list(seeds) == ev.eval_seeds(2) and getattr(policy, "name", "") != "oracle":
            policies.append(policy)
        return real(env, policy, seeds, *a, **k)

    monkeypatch.setattr(ev, "evaluate", counting)
    s = json.loads((train(tiny(tmp_path, episodes=1, name="one")) / rd.SUMMARY).read_text())
    assert s["select"] == "best" and s["selected_episode"] == 1 and len(policies) == 1
    assert s["last_policy"]["cost_ratio"] == s["cost_ratio"]
    assert s["last_policy"]["eval_cost_mean"] == s["eval_cost_mean"]


def test_the_reported_policy_is_the_one_with_the_lowest_validation_cost(tmp_path, reference):
    from experiments import evaluate as ev
    from experiments.protocols.evaluate import load_run_policy

    rows = read_csv(reference / rd.METRICS)
    costs = [(float(r["eval_cost"]), int(r["episode"])) for r in rows]
    best_cost = min(c for c, _ in costs)
    expected = max(e for c, e in costs if c == best_cost)  # the latest of equal ones
    s = json.loads((reference / rd.SUMMARY).read_text())
    assert s["select"] == "best" and s["selected_episode"] == expected
    assert s["validation_seeds"] and not set(s["validation_seeds"]) & set(s["eval_seeds"])
    # the loaded policy is that episode's: it reproduces its validation cost
    cfg = TrainConfig.from_dict(rd.read_config(reference))
    policy, episode = load_run_policy(reference)
    assert episode == expected
    env = ev.make_env(cfg.task, cfg.method, cfg.env_kwargs())
    again = ev.mean_cost(ev.evaluate(env, policy, s["validation_seeds"]))
    assert again == pytest.approx(best_cost, rel=1e-9)
    # the last policy's scores are those of the same training reported with select="last"
    # (selection never changes training)
    last_run = train(tiny(tmp_path, select="last"))
    last = json.loads((last_run / rd.SUMMARY).read_text())
    assert last["select"] == "last" and last["selected_episode"] == cfg.episodes
    assert last["eval_cost_mean"] == pytest.approx(s["last_policy"]["eval_cost_mean"], rel=1e-6)
    assert last["cost_ratio"] == pytest.approx(s["last_policy"]["cost_ratio"], rel=1e-6)
    assert (results(read_csv(last_run / rd.METRICS))
            == results(read_csv(reference / rd.METRICS)))


def test_selecting_without_a_learning_curve_is_refused(tmp_path):
    with pytest.raises(ValueError, match="--select best.*--eval-every 0"):
        tiny(tmp_path, eval_every=0).validate()
    tiny(tmp_path, eval_every=0, select="last").validate()


def test_a_tasks_own_sac_settings_reach_its_runs_and_an_explicit_setting_wins(tmp_path):
    """arm2-hard's critic burn-in (TaskSpec.sac) holds alpha at its initial value through a
    short run; a warmup given explicitly replaces it; --quick's SAC and other tasks keep
    SACConfig()'s; a stored run's SAC is read back as it was written."""
    from envs import TASKS  # noqa: PLC0415
    from experiments.protocols.compare import CompareConfig  # noqa: PLC0415

    warmup = TASKS["arm2-hard"].sac["actor_warmup"]
    short = dict(task="arm2-hard", episodes=2, env=("episode_seconds=0.3",), eval_every=0,
                 select="last")
    alphas = {}
    for label, sac in (("task's", TINY_SAC), ("explicit", replace(TINY_SAC, actor_warmup=1))):
        run = train(tiny(tmp_path, name=label.replace("'", ""), sac=sac, **short))
        cfg = json.loads((run / "config.json").read_text())
        assert cfg["sac"]["actor_warmup"] == (warmup if label == "task's" else 1)
        alphas[label] = [float(r["alpha"]) for r in read_csv(run / "metrics.csv")]
    assert alphas["task's"] == pytest.approx([TINY_SAC.alpha_init] * 2, rel=1e-6)  # they waited
    assert all(abs(a - TINY_SAC.alpha_init) > 1e-4 for a in alphas["explicit"])
    assert tiny(tmp_path).sac == TINY_SAC  # the pendulum has no settings of its own
    quick = CompareConfig(task="arm2-hard", quick=True, out=tmp_path / "q").train_configs()
    assert {c.sac.actor_warmup for c in quick} == {0}
    full = CompareConfig(task="arm2-hard", out=tmp_path / "f").train_configs()
    assert {c.sac.actor_warmup for c in full} == {warmup}
    old = tiny(tmp_path, task="arm2-hard").to_dict()
    old["sac"]["actor_warmup"] = 0
    del old["task_sac"]  # a config.json written before tasks had SAC settings
    assert TrainConfig.from_dict(old).sac.actor_warmup == 0


def test_the_progress_bar_counts_only_the_runs_it_trains(capsys):
    """A finished run read back takes seconds: it leaves the bar's total, so the rate and the
    time left are those of the runs being trained, and the postfix counts the reused ones."""
    from types import SimpleNamespace

    cfgs = [SimpleNamespace(task="pendulum", method="dac", seed=s, name=f"s{s}") for s in range(4)]
    tally = RunTally(cfgs, progress=True, desc="suite")
    for i in (0, 2, 3):
        tally.done(i, f"r{i}", reused=True, wall=0.0)
    tally.done(1, "r1", reused=False, wall=60.0)
    assert (tally.bar.n, tally.bar.total, tally.reused) == (1, 1, 3)
    tally.close()
    last = capsys.readouterr().err.split("\r")[-1]
    assert "1/1" in last and "3 reused" in last
    assert [r["reused"] for r in tally.outcome()] == [True, False, True, True]


def test_a_call_that_reuses_every_run_ends_on_a_full_bar(capsys):
    """With every run read back the bar's total falls to 0, which tqdm draws as no total at
    all ("0run"); closing shows the reused runs as a full bar instead."""
    from types import SimpleNamespace

    cfgs = [SimpleNamespace(task="pendulum", method="dac", seed=s, name=f"s{s}") for s in range(3)]
    tally = RunTally(cfgs, progress=True, desc="suite")
    for i in range(3):
        tally.done(i, f"r{i}", reused=True, wall=0.0)
    tally.close()
    last = capsys.readouterr().err.split("\r")[-1]
    assert "3/3" in last and "all reused" in last and "0run" not in last


def test_the_profile_divides_the_run_time_by_phase(reference):
    """summary.json's profile_s covers every phase; the steps' phases add up to the training
    time the run reports (its clock stops at each episode's end), validation to the evaluation
    time, and metrics.csv carries them per episode."""
    s = rd.read_json(reference / rd.SUMMARY)
    prof = s["profile_s"]
    assert set(prof) == {"setup", "action", "env_step", "update", "validation", "checkpoint",
                         "episode_end", "oracle_reference", "final_evaluation", "reports"}
    assert all(v >= 0 for v in prof.values())
    steps = sum(prof[k] for k in ("action", "env_step", "update"))
    assert steps == pytest.approx(s["train_time_s"], rel=0.1, abs=0.02)
    assert prof["validation"] == pytest.approx(s["eval_time_s"], rel=1e-9)
    rows = read_csv(reference / rd.METRICS)
    assert float(rows[-1]["time_update_s"]) == pytest.approx(prof["update"], rel=1e-9)
    assert s["updates"] == int(rows[-1]["updates"]) > 0
