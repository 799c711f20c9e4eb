"""Seed-batched training (experiments/protocols/batch.py) against each seed trained alone."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from agents import SACConfig
from experiments import rundirs as rd
from experiments.checkpoints import list_checkpoints
from experiments.files import read_csv
from experiments.protocols.batch import seed_groups, train_batch
from experiments.protocols.compare import CompareConfig
from experiments.protocols.train import TIME_COLUMNS, TrainConfig, resume, train

TINY_SAC = SACConfig(hidden_sizes=(16, 16), batch_size=16, init_random_frames=10, utd_ratio=0.5,
                     min_updates_per_episode=5)
SEEDS = (0, 1, 2)
#: episodes of 2 s (40 pendulum steps, not the task's 10 s): the seeds' training episodes end
#: at a fall before that; the evaluation episodes of the policies that do not fall (the lhs
#: baseline's, the oracle reference's) are the shorter ones
SHORT = ("episode_seconds=2",)
CLOCK = {"wall_time_s", *TIME_COLUMNS}


def tiny(out: Path, seed: int, **kw) -> TrainConfig:
    base = dict(task="pendulum", method="dac", seed=seed, episodes=4, out=out, name=f"s{seed}",
                env=SHORT, sac=TINY_SAC, curve_eval_episodes=1, eval_episodes=2,
                checkpoint_every=2, record_episodes=0, progress=False)
    return TrainConfig(**{**base, **kw})


def same_rows(a: list[dict], b: list[dict], rel: float = 1e-4) -> list[str]:
    """Where two metrics.csv's rows differ: integers and flags exactly, floats beyond
    ``rel`` (the clock's columns left out)."""
    out = []
    assert len(a) == len(b), (len(a), len(b))
    for ra, rb in zip(a, b):
        for k in ra:
            if k in CLOCK or ra[k] == rb[k]:
                continue
            try:
                x, y = float(ra[k]), float(rb[k])
            except ValueError:
                out.append(f"episode {ra['episode']} {k}: {ra[k]!r} vs {rb[k]!r}")
                continue
            if "." not in ra[k] or not math.isclose(x, y, rel_tol=rel, abs_tol=1e-9):
                out.append(f"episode {ra['episode']} {k}: {ra[k]} vs {rb[k]}")
    return out


@pytest.fixture(scope="module")
def alone(tmp_path_factory) -> Path:
    """Each seed trained alone (the sequential reference)."""
    out = tmp_path_factory.mktemp("alone")
    for s in SEEDS:
        train(tiny(out, s))
    return out


def test_a_seed_in_a_batch_is_the_seed_trained_alone(tmp_path, alone):
    """Three pendulum seeds (whose episodes end at different steps, at falls) trained as one
    batch: each run directory is the run the seed makes alone, every episode's length, update
    count and falls exactly, returns, losses and costs to float rounding."""
    runs = train_batch([tiny(tmp_path, s) for s in SEEDS])
    assert runs == [tmp_path / f"s{s}" for s in SEEDS]
    lengths = set()
    for s, run in zip(SEEDS, runs):
        assert rd.is_finished(run)
        mine, ref = read_csv(run / rd.METRICS), read_csv(alone / f"s{s}" / rd.METRICS)
        assert same_rows(mine, ref) == []
        lengths.add(tuple(r["length"] for r in mine))
        assert [e for e, _ in list_checkpoints(run)] == [2, 4]
        costs = [(float(a["cost"]), float(b["cost"])) for a, b in zip(
            read_csv(run / rd.EVAL), read_csv(alone / f"s{s}" / rd.EVAL))]
        assert all(math.isclose(a, b, rel_tol=1e-4) for a, b in costs)
        summary = rd.read_json(run / rd.SUMMARY)
        assert summary["seed"] == s and summary["episodes"] == 4
        assert set(summary["profile_s"]) >= {"action", "env_step", "update", "validation"}
    assert len(lengths) > 1  # the seeds' episodes did end at different steps


def test_one_seed_of_a_batch_resumes_alone_and_the_rest_resume_as_a_batch(tmp_path, alone):
    """A batch stopped after 2 episodes: seed 1 resumes alone (``dacph resume``), seeds 0 and
    2 as a batch; each finishes as the seed trained alone; a finished batch is reused."""
    cfgs = [tiny(tmp_path, s) for s in SEEDS]
    runs = train_batch(cfgs, stop_after=2)
    assert not any(rd.is_finished(r) for r in runs)
    assert all(len(read_csv(r / rd.METRICS)) == 2 for r in runs)
    resume(runs[1])
    train_batch([cfgs[0], cfgs[2]])
    for s, run in zip(SEEDS, runs):
        assert rd.is_finished(run)
        assert same_rows(read_csv(run / rd.METRICS),
                         read_csv(alone / f"s{s}" / rd.METRICS)) == []
    stamp = [(r / rd.SUMMARY).stat().st_mtime_ns for r in runs]
    assert train_batch(cfgs) == runs  # all finished: read, not trained again
    assert [(r / rd.SUMMARY).stat().st_mtime_ns for r in runs] == stamp


def test_a_batch_refuses_runs_it_cannot_train_together(tmp_path):
    with pytest.raises(ValueError, match="one configuration but for seed and name"):
        train_batch([tiny(tmp_path, 0), tiny(tmp_path, 1, episodes=3)])
    with pytest.raises(ValueError, match="learned method"):
        train_batch([tiny(tmp_path, 0, method="lhs"), tiny(tmp_path, 1, method="lhs")])
    with pytest.raises(ValueError, match="distinct seeds"):
        train_batch([tiny(tmp_path, 0), tiny(tmp_path, 0, name="other")])
    assert not any(tmp_path.iterdir())  # nothing written


def test_seed_groups_give_every_worker_a_batch():
    """Batches of S = ceil(learned runs / workers) seeds of one method at most, as even as
    they go, some cut in two where that shortens the longest worker's share (a batch of S
    seeds costing 1 + S); every config in one group; a baseline (one run per task) alone."""
    cfgs = CompareConfig(task="pendulum", quick=True, seeds=5).train_configs()
    methods = [c.method for c in cfgs]
    fixed = ("lhs", "oracle", "pd", "lqr")  # deterministic: one run per task
    assert [methods.count(m) for m in fixed] == [1, 1, 1, 1]
    for workers, sizes in ((1, [5, 5, 5]), (2, [5, 5, 3, 2]), (4, [3, 3, 2, 2, 2, 2, 1]),
                           (8, [2] * 6 + [1] * 3), (15, [1] * 15)):
        groups = seed_groups(cfgs, workers)
        assert sorted(i for g in groups for i in g) == list(range(len(cfgs)))
        assert all(len({cfgs[i].method for i in g}) == 1 for g in groups)
        learned = [g for g in groups if cfgs[g[0]].method not in fixed]
        assert sorted((len(g) for g in learned), reverse=True) == sizes, workers
        assert len(groups) - len(learned) == len(fixed)


def test_three_methods_of_three_seeds_on_two_workers_share_them_evenly():
    """The quick compare's 9 learned runs on 2 cores: batches of 3, 3, 2 and 1 seeds (shares of
    3 + 2 and 3 + 1 seeds, with a batch's fixed part), not 3, 3 and 3 (one worker 3 + 3, the
    other 3 and then idle)."""
    cfgs = CompareConfig(task="pendulum", quick=True).train_configs()
    learned = [g for g in seed_groups(cfgs, 2) if cfgs[g[0]].method in ("dac", "e2e", "residual")]
    assert sorted(len(g) for g in learned) == [1, 2, 3, 3]
    assert sorted(cfgs[i].seed for g in learned if cfgs[g[0]].method == "dac" for i in g) == [0, 1, 2]


def test_compare_batches_its_seeds_and_reports_the_same_numbers_as_sequential(tmp_path, capsys):
    """A tiny compare, batched (``seed_batch``, the default) and sequential: the same result
    table, row for row, to float rounding; the baselines are one run each, standing for every
    seed. The plan's line counts the batches that train, none when every run is finished."""
    base = CompareConfig(task="pendulum", quick=True, seeds=2, episodes=2, methods=("dac", "lhs"),
                         env=SHORT, sac=replace(TINY_SAC), eval_episodes=2, record=0,
                         bootstrap_reps=20, workers=1, progress=False)
    from experiments.protocols.compare import run_compare  # noqa: PLC0415

    capsys.readouterr()
    batched = run_compare(replace(base, out=tmp_path / "b", seed_batch=True, progress=True))
    assert "3 runs: 3 to train; 3 runs in 2 jobs (seeds of one task and method train as one " \
        "batch)" in capsys.readouterr().out
    run_compare(replace(base, out=tmp_path / "b", seed_batch=True, progress=True))
    out = capsys.readouterr().out
    assert "3 runs: 3 finished (read, not trained again)" in out and "jobs" not in out
    sequential = run_compare(replace(base, out=tmp_path / "s", seed_batch=False))
    rows = [read_csv(p.parent / "results.csv") for p in (batched, sequential)]
    assert [(r["method"], r["seed"]) for r in rows[0]] == [
        ("dac", "0"), ("dac", "1"), ("lhs", "0"), ("lhs", "1")]
    for a, b in zip(*rows):
        for k in ("eval_cost", "cost_ratio", "rms_u_minus_oracle", "env_steps", "falls"):
            assert math.isclose(float(a[k]), float(b[k]), rel_tol=1e-4), (k, a[k], b[k])
    assert sorted(p.name for p in (tmp_path / "b" / "runs").iterdir()
                  if p.is_dir() and not p.name.startswith(".")) == [
        "pendulum__dac__0", "pendulum__dac__1", "pendulum__lhs"]
    assert rd.read_json(tmp_path / "b" / "summary.json")["seed_batches"] is True
    assert rd.read_json(tmp_path / "s" / "summary.json")["seed_batches"] is False
