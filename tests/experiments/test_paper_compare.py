"""End-to-end smoke tests of ``dacph paper`` and ``dacph compare`` with tiny budgets.

Real libraries throughout (MuJoCo, TorchRL SAC, Rerun, rliable, matplotlib); only the budgets
are tiny: 2 training episodes of 1 s, 2 evaluation states, a 16x16 SAC.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from agents import SACConfig
from experiments import rundirs as rd
from experiments import stats
from experiments.files import read_csv
from experiments.protocols.compare import CompareConfig, run_compare
from experiments.protocols.paper import PaperConfig, run_paper, settling_time
from experiments.protocols.train import train
from experiments.recording import read_recording

TINY_SAC = SACConfig(hidden_sizes=(16, 16), batch_size=16, init_random_frames=10, utd_ratio=1.0,
                     min_updates_per_episode=50)
SHORT = ("episode_seconds=1",)
NUM = r"[-+]?\d+\.\d+(?:e[-+]?\d+)?"


def _finite_numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(NUM, text)]


def _table_row(report: str, label: str) -> str:
    cell = label.replace("|", "\\|")  # report tables escape '|' inside cells
    rows = [line for line in report.splitlines() if line.startswith(f"| {cell} |")]
    assert rows, f"report.md has no table row {label!r}"
    return rows[0]


def _assert_pngs(folder: Path, names: list[str]) -> None:
    for name in names:
        p = folder / name
        assert p.is_file() and p.stat().st_size > 5_000, f"missing or empty figure {p}"
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _assert_recordings(paths: list[Path]) -> None:
    assert paths
    for p in paths:
        counts = read_recording(p)
        assert any(k.startswith("world/") for k in counts), f"{p} has no robot entities"
        assert any(k.startswith("signals/") for k in counts), f"{p} has no signals"


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("paper")
    run_paper(PaperConfig(out=out, episodes=2, rollouts=2, record=1, env=SHORT, sac=TINY_SAC,
                          window=2, progress=False))
    return out


def test_paper_writes_every_promised_file(paper_out: Path):
    assert (paper_out / "report.md").is_file()
    _assert_pngs(paper_out / "figures", ["a_rollouts_no_integrator.png", "b_rollouts_integrator.png",
                                         "c_gains.png", "d_integrator_effect.png",
                                         "e_moving_reward.png"])
    rrds = sorted((paper_out / "rollouts").glob("*.rrd"))
    names = {p.name.split("_seed")[0] for p in rrds}
    assert {"a_no_integrator_00", "b_integrator_00", "c_gains_alt_00"} <= names
    _assert_recordings([p for p in rrds if "training_curve" not in p.name])
    assert "training/return" in read_recording(paper_out / "rollouts" / "training_curve.rrd")
    rows = read_csv(paper_out / "rollouts.csv")
    assert {r["experiment"] for r in rows} == {"a_no_integrator", "b_integrator", "c_gains_alt"}
    assert len(rows) == 3 * 2
    # the training run is a finished run directory
    run = paper_out / "runs" / "pendulum__dac__0"
    assert rd.is_finished(run)


def test_paper_report_states_the_papers_numbers(paper_out: Path):
    report = (paper_out / "report.md").read_text()
    for heading in ("## Closed-loop eigenvalues", "## Results per experiment",
                    "## The paper's claims against our numbers", "## Setup"):
        assert heading in report
    # K_s eigenvalues of the two gain sets, as the paper states them
    eig1 = _table_row(report, "K_s, (k21, k2) = (-0.5, -1.5)")
    eig2 = _table_row(report, "K_s, (k21, k2) = (-2.0, -5.0)")
    # the "ours" cell (the second column), computed from the gains; the third is the paper's text
    assert eig1.split("|")[2].strip() == "-0.5000, -1.0000"
    assert eig2.split("|")[2].strip() == "-0.4384, -4.5616"
    for label in ("steady-state error [rad]", "Pi_c,2 at the end [N.m]", "tau at the end [N.m]",
                  "RMS |tau - tau*| [N.m]"):  # always computed: three numbers
        row = _table_row(report, label)
        assert len(_finite_numbers(row.split("|", 2)[2])) == 3, row
    for label in ("x1 settling time (5 %) [s]", "x2 peak time [s]"):  # n/a where never reached
        cells = [c.strip() for c in _table_row(report, label).split("|")[2:-1]]
        assert len(cells) == 3 and all(c == "n/a" or re.fullmatch(NUM, c) for c in cells), cells
    m = re.search(rf"Pi_c,2 at the end shifts by ({NUM}) N.m", report)
    assert m and math.isfinite(float(m.group(1)))
    assert "fall=terminate" in report and "Reward: `state`" in report
    # every claim of the paper's table gets a verdict cell that a comparison decided
    claims = report.split("## The paper's claims against our numbers", 1)[1].split("\n## ", 1)[0]
    rows = [r for r in claims.splitlines() if r.startswith("| ") and "---" not in r][1:]
    verdicts = [r.rstrip(" |").rsplit("|", 1)[1].strip() for r in rows]
    assert rows and all(v.startswith(("agrees", "**differs**", "partly", "n/a"))
                        for v in verdicts), verdicts
    assert any(not v.startswith("n/a") for v in verdicts), verdicts
    # fewer episodes than the paper's budget is said, not hidden
    assert "fewer than the paper's 45" in report

    s = json.loads((paper_out / "summary.json").read_text())
    A, B = s["experiments"]["a_no_integrator"], s["experiments"]["b_integrator"]
    for key in ("steady_state_error", "pi_c_end", "tau_end", "rms_u_minus_oracle", "cost"):
        assert math.isfinite(A[key]) and math.isfinite(B[key]), key
    assert A["eig_integrator"] is None and len(B["eig_integrator"]) == 4
    assert math.isfinite(s["integrator"]["pi_c_shift_mean"])
    assert s["training"]["episodes"] == 2


@pytest.fixture(scope="module")
def compare_cfg(tmp_path_factory) -> CompareConfig:
    return CompareConfig(out=tmp_path_factory.mktemp("compare"), seeds=1, episodes=2,
                         eval_episodes=2, env=SHORT, sac=TINY_SAC, workers=2, progress=False)


@pytest.fixture(scope="module")
def compare_out(compare_cfg: CompareConfig) -> Path:
    # an interrupted run (1 of 2 episodes) already in the output folder: compare resumes it
    first = compare_cfg.train_configs()[0]
    train(first, stop_after=1)
    assert not rd.is_finished(Path(first.out) / first.name)
    run_compare(compare_cfg)
    return Path(compare_cfg.out)


def test_compare_writes_every_promised_file(compare_out: Path, compare_cfg: CompareConfig):
    assert (compare_out / "report.md").is_file()
    _assert_pngs(compare_out / "figures", ["learning_curves_eval_cost.png",
                                           "learning_curves_train_return.png",
                                           "final_metrics_iqm.png", "final_rollouts.png"])
    rrds = sorted((compare_out / "rollouts").glob("*.rrd"))
    per_method = [p for p in rrds if not p.name.startswith("comparison_")]
    assert {p.name.split("_seed")[0] for p in per_method} == set(compare_cfg.methods)
    side = [p for p in rrds if p.name.startswith("comparison_pendulum_seed")]
    assert len(side) == 1
    counts = read_recording(side[0])
    assert all(any(k.startswith(f"world/{m}/") for k in counts) for m in compare_cfg.methods)
    _assert_recordings(rrds)
    results = read_csv(compare_out / "results.csv")
    assert sorted(r["method"] for r in results) == sorted(compare_cfg.methods)
    for c in compare_cfg.train_configs():
        assert rd.is_finished(Path(c.out) / c.name)
    # the interrupted run was resumed, not reused
    first = compare_cfg.train_configs()[0]
    row = next(r for r in results if r["method"] == first.method)
    assert row["reused"] == "False"
    assert read_csv(compare_out / "curves.csv")


def test_compare_report_has_the_iqm_table(compare_out: Path, compare_cfg: CompareConfig):
    report = (compare_out / "report.md").read_text()
    assert "## Final policies: IQM [95 % CI] over seeds" in report
    for m in compare_cfg.methods:
        row = _table_row(report, m)
        vals = _finite_numbers(row) + [float(x) for x in re.findall(r"\| (\d+) \[", row)]
        assert len(vals) >= 4 and all(math.isfinite(v) for v in vals), row
    assert "fall=terminate" in report and "Training reward: `state`" in report
    assert "is a lower bound" not in report
    s = json.loads((compare_out / "summary.json").read_text())
    for key in ("eval_cost", "cost_ratio", "rms_u_minus_oracle", "steady_state_error",
                "episodes_to_threshold_censored"):
        for m in compare_cfg.methods:
            est = s["iqm"][key][m]
            assert est["point"] is not None and math.isfinite(est["point"]), (key, m)
    # the oracle run (batched) against its reference run episode by episode: a ratio of 1
    assert s["iqm"]["cost_ratio"]["oracle"]["point"] == pytest.approx(1.0)


def test_each_results_row_comes_from_its_own_runs_rows(compare_out: Path,
                                                       compare_cfg: CompareConfig):
    """results.csv's costs are the means of the run's own eval.csv rows (the first half) and of
    its oracle reference's (the second half): for the oracle run, whose halves are both
    labelled "oracle", too, and for every other method the rows its label picks."""
    for r in read_csv(compare_out / "results.csv"):
        evals = read_csv(Path(r["run"]) / rd.EVAL)
        n = len(evals) // 2
        assert n == compare_cfg.eval_episodes
        own = [float(e["cost"]) for e in evals[:n]]
        ref = [float(e["cost"]) for e in evals[n:]]
        if r["method"] != "oracle":  # by label: what the results of these methods always were
            assert own == [float(e["cost"]) for e in evals if e["policy"] == r["method"]]
            assert ref == [float(e["cost"]) for e in evals if e["policy"] == "oracle"]
        assert float(r["eval_cost"]) == pytest.approx(np.mean(own), rel=1e-12)
        assert float(r["oracle_cost"]) == pytest.approx(np.mean(ref), rel=1e-12)
        assert float(r["cost_ratio"]) == pytest.approx(np.mean(own) / np.mean(ref), rel=1e-12)
        # and the run's own summary, written by train from its rollouts, says the same
        summ = json.loads((Path(r["run"]) / rd.SUMMARY).read_text())
        assert float(r["cost_ratio"]) == pytest.approx(summ["cost_ratio"], rel=1e-12)
    # summary.json's IQMs are those of the rows (the mean of the middle half of the seeds)
    import reference_stats as ref  # noqa: PLC0415

    rows = read_csv(compare_out / "results.csv")
    iqm = json.loads((compare_out / "summary.json").read_text())["iqm"]
    for key in ("eval_cost", "cost_ratio", "rms_u_minus_oracle", "steady_state_error",
                "episodes_to_threshold_censored"):
        for m in compare_cfg.methods:
            vals = [float(r[key]) for r in rows if r["method"] == m]
            assert iqm[key][m]["point"] == pytest.approx(ref.trimmed_mean(vals), rel=1e-12)


def test_the_oracles_ratio_is_its_own_rows_against_its_reference(compare_out: Path,
                                                                  tmp_path: Path):
    """The oracle run's eval.csv with its own episodes' costs doubled (its reference rows as
    they were): its cost ratio is 2, not the 1 that pooling the two "oracle" halves on both
    sides of the ratio gives whatever the rows hold."""
    import shutil  # noqa: PLC0415

    from experiments.files import write_csv  # noqa: PLC0415
    from experiments.protocols.compare import run_result  # noqa: PLC0415
    from experiments.protocols.train import TrainConfig  # noqa: PLC0415

    (src,) = [Path(r["run"]) for r in read_csv(compare_out / "results.csv")
              if r["method"] == "oracle"]
    run = tmp_path / src.name
    shutil.copytree(src, run)
    evals = read_csv(run / rd.EVAL)
    n = len(evals) // 2
    write_csv(run / rd.EVAL, [dict(e, cost=repr(2 * float(e["cost"]))) if i < n else e
                              for i, e in enumerate(evals)])
    cfg = TrainConfig.from_dict(rd.read_config(run))
    got = run_result(run, cfg)
    ref = np.mean([float(e["cost"]) for e in evals[n:]])
    assert got["oracle_cost"] == pytest.approx(ref, rel=1e-12)
    assert got["eval_cost"] == pytest.approx(2 * np.mean([float(e["cost"]) for e in evals[:n]]),
                                             rel=1e-12)
    assert got["cost_ratio"] == pytest.approx(2.0, rel=1e-9)
    # rows that are not a run's episodes followed by the oracle's on the same states are refused
    write_csv(run / rd.EVAL, evals[:n] + evals[n + 1:])
    with pytest.raises(ValueError, match="not oracle's episodes followed by the oracle's"):
        run_result(run, cfg)


def test_compare_continues_from_finished_runs(compare_out: Path, compare_cfg: CompareConfig):
    run_compare(compare_cfg)
    s = json.loads((compare_out / "summary.json").read_text())
    assert s["runs_reused"] == s["runs"] == len(compare_cfg.methods)


def test_compare_refuses_a_run_of_another_configuration(compare_out: Path,
                                                        compare_cfg: CompareConfig):
    from dataclasses import replace

    with pytest.raises(rd.RunDirError, match="another configuration"):
        run_compare(replace(compare_cfg, episodes=3, methods=("lhs",)))


def test_stats_iqm_and_bands():
    rng = np.random.default_rng(0)
    scores = {"a": rng.normal(0, 1, 8), "b": rng.normal(5, 1, 8)}
    est = stats.interval_estimates(scores, reps=300)
    for e in est.values():
        assert e.lo <= e.point <= e.hi
    assert est["a"].hi < est["b"].lo
    assert stats.interval_estimates({"c": np.array([np.nan, np.nan])})["c"].fmt() == "n/a"
    m, lo, hi = stats.moving_average_band(np.arange(30.0), 20)
    assert np.all(lo <= m) and np.all(m <= hi) and stats.monotonic_fraction(m) == 1.0
    t = np.linspace(0, 10, 201)
    assert settling_time(t, np.exp(-t)) == pytest.approx(3.0, abs=0.1)


def test_the_bootstrap_intervals_depend_on_their_seed_alone():
    """rliable's stratified bootstrap draws from numpy's global generator, not the random_state
    it is given: the same scores gave other CIs after anything else had used that generator.
    Now the intervals are the same whatever ran before, and the global generator is left as
    it was."""
    x, y = np.array([9, 5, 12, 7, 11.0]), np.array([8, 6, 9, 10, 7.0])
    got = []
    for before in (1, 2, 3):
        np.random.seed(before)
        state = np.random.get_state()[1].copy()
        got.append((stats.interval_estimates({"a": x, "b": y}, reps=500),
                    stats.probability_of_improvement(-x, -y, reps=500)))
        assert np.array_equal(np.random.get_state()[1], state)  # restored
    assert got[0] == got[1] == got[2]
    assert stats.interval_estimates({"b": y}, reps=500, seed=1) != \
        stats.interval_estimates({"b": y}, reps=500, seed=2)
    # an arm's interval is its scores' alone, wherever it stands in the call (one report's two
    # tables gave one arm two upper bounds when the seed was offset by the arm's place)
    assert got[0][0]["b"] == stats.interval_estimates({"b": y}, reps=500)["b"] == \
        stats.interval_estimates({"c": x, "d": x, "b": y}, reps=500)["b"]


def test_a_terminated_compare_takes_its_workers_with_it(tmp_path):
    """SIGTERM to a compare (``kill PID``) ends its worker processes too; the interrupted runs
    stay resumable (no worker goes on training as an orphan)."""
    import signal
    import subprocess
    import sys
    import time

    import psutil

    cmd = [sys.executable, "-m", "experiments.cli", "compare", "--task", "pendulum",
           "--methods", "dac", "e2e", "--seeds", "1", "--episodes", "2000", "--workers", "2",
           "--env", "episode_seconds=0.5",
           "--out", str(tmp_path / "cmp"), "--no-progress", "--sac.hidden-sizes", "16", "16"]
    proc = subprocess.Popen(cmd, cwd=Path(__file__).resolve().parents[2],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + 120
    runs = tmp_path / "cmp" / "runs"
    # wait until both runs are training (each has written its first metrics row)
    while time.monotonic() < deadline and len(list(runs.glob("*/metrics.csv"))) < 2:
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        time.sleep(0.5)
    # the pool's workers are forked by the compare's forkserver (experiments.pool.worker_context)
    children = parent.children(recursive=True)
    server = [c for c in children if c.ppid() == proc.pid and "forkserver" in " ".join(c.cmdline())]
    workers = [c for c in children if c.ppid() in {s.pid for s in server}]
    assert len(server) == 1 and len(workers) == 2, [(c.ppid(), c.cmdline()) for c in children]
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) != 0
    gone, alive = psutil.wait_procs(workers + server, timeout=30)
    assert not alive, f"orphaned workers: {[p.pid for p in alive]}"
    assert not any(rd.is_finished(r) for r in runs.iterdir())
