"""The launcher every training protocol starts its runs with (plan, lock, plan line, run, report),
seen from the command line: a refused plan and failed runs are each one line on stderr with
their own exit status, never a traceback; and the pool the evaluation grids run on ends its
workers when interrupted."""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import psutil
import pytest

from experiments import rundirs as rd
from experiments.checkpoints import list_checkpoints
from experiments.cli import main as cli_main
from experiments.pool import executor
from experiments.provenance import source_hash

#: a compare of the two baselines, one seed, one short episode each
TINY = ["--task", "pendulum", "--methods", "lhs", "oracle", "--seeds", "1", "--episodes", "1",
        "--env", "episode_seconds=0.3", "--eval-episodes", "2", "--record", "0",
        "--workers", "1", "--bootstrap-reps", "50"]


@pytest.fixture(scope="module")
def compared(tmp_path_factory) -> Path:
    """A finished tiny compare (each test changes a copy of it: ``finished``)."""
    out = tmp_path_factory.mktemp("launch") / "cmp"
    assert cli_main(["compare", *TINY, "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture()
def finished(tmp_path, compared) -> tuple[Path, list[str]]:
    """A copy of the finished tiny compare and the command line that made it there."""
    out = Path(shutil.copytree(compared, tmp_path / "cmp"))
    return out, ["compare", *TINY, "--out", str(out)]


def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.strip()]


def test_runs_made_by_other_code_are_refused_before_anything_runs(finished, capsys):
    """Every run of the folder was made by other code (another source hash in its
    provenance.json): the compare is refused at its plan, before any worker starts, with one
    line naming a run, the difference and --reuse-stale, exit status 2 (refused input); with
    --reuse-stale the runs are read as they are."""
    out, argv = finished
    runs = sorted(p for p in (out / "runs").iterdir() if p.name != rd.LOCKS)
    assert len(runs) == 2
    for run in runs:
        prov = json.loads((run / rd.PROVENANCE).read_text())
        prov["source_hash"] = "0123456789abcdef"
        (run / rd.PROVENANCE).write_text(json.dumps(prov))
    summaries = {r: (r / rd.SUMMARY).stat().st_mtime_ns for r in runs}
    report = (out / rd.REPORT).stat().st_mtime_ns

    assert cli_main(argv) == 2  # with the progress bar on: nothing else reaches stderr
    captured = capsys.readouterr()
    lines = _error_lines(captured.err)
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("dacph: error: ") and "Traceback" not in captured.err
    assert "was made by other code or under another task design" in lines[0]
    assert f"source_hash: run '0123456789abcdef' vs now '{source_hash()}'" in lines[0]
    assert "--reuse-stale" in lines[0]
    assert captured.out == ""  # refused before the plan line
    assert {r: (r / rd.SUMMARY).stat().st_mtime_ns for r in runs} == summaries
    assert (out / rd.REPORT).stat().st_mtime_ns == report

    assert cli_main([*argv, "--reuse-stale", "--no-progress"]) == 0
    assert {r: (r / rd.SUMMARY).stat().st_mtime_ns for r in runs} == summaries  # read, not rerun


def test_runs_that_fail_while_running_exit_1_with_one_line(finished, capsys):
    """A run interrupted with nothing left to resume from (every checkpoint corrupt) passes the
    plan and fails in its worker: the compare ends with exit status 1 and one line naming the
    run and its error; the other run is kept."""
    out, argv = finished
    run = out / "runs" / "pendulum__lhs"
    other = out / "runs" / "pendulum__oracle"
    (run / rd.SUMMARY).unlink()
    ckpts = list_checkpoints(run)
    assert ckpts
    for _, path in ckpts:
        path.write_bytes(b"not a checkpoint")
    kept = (other / rd.SUMMARY).stat().st_mtime_ns

    assert cli_main([*argv, "--no-progress"]) == 1
    captured = capsys.readouterr()
    lines = _error_lines(captured.err)
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    assert lines[0].startswith("dacph: error: 1 of 2 runs failed (the others are finished and "
                               "will be reused): pendulum__lhs: RunDirError: checkpoint ")
    assert "is corrupt or unreadable" in lines[0]
    assert (other / rd.SUMMARY).stat().st_mtime_ns == kept


def test_an_interrupted_pool_ends_its_workers_at_once():
    """generalize evaluates its grids on ``pool.executor``: interrupted (Ctrl-C) while its
    workers are busy, the block terminates them at once instead of waiting for their jobs."""
    me = psutil.Process()
    before = {p.pid for p in me.children(recursive=True)}
    workers: list[psutil.Process] = []
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with executor("process", None, 2) as submit:
            for _ in range(2):
                submit(time.sleep, 600)
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and len(workers) < 2:
                time.sleep(0.05)
                # the workers are forked by the forkserver (experiments.pool.worker_context)
                servers = {p.pid for p in me.children()
                           if "forkserver" in " ".join(p.cmdline())}
                workers = [p for p in me.children(recursive=True)
                           if p.ppid() in servers and p.pid not in before]
            raise KeyboardInterrupt
    assert len(workers) == 2, workers
    gone, alive = psutil.wait_procs(workers, timeout=30)
    assert not alive, f"workers still running: {[p.pid for p in alive]}"
    assert time.monotonic() - t0 < 150
