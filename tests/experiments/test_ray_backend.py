"""``--backend ray`` of compare, suite, hypotheses and generalize, on a real local Ray (2 CPUs):
the same results as the process pool, a killed worker's run retried and resumed from its
checkpoint, and the bad-input errors (before any run starts or any file is written). Only the
budgets are tiny."""
from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import ray

from agents import SACConfig
from experiments import rundirs as rd
from experiments.checkpoints import checkpoint_path
from experiments.cli import main as cli_main
from experiments.files import read_csv
from experiments.pool import run_all
from experiments.protocols.compare import CompareConfig, run_compare
from experiments.protocols.generalize import RANDOMIZED, GeneralizeConfig, run_generalize
from experiments.protocols.train import TIME_COLUMNS, TrainConfig, train_job

TINY_SAC = SACConfig(hidden_sizes=(16, 16), batch_size=16, init_random_frames=5, utd_ratio=1.0,
                     min_updates_per_episode=20)
#: fields that say where and how long, not what was computed
WALL_CLOCK = {"wall_time_s", "run_wall_s_sum", "train_wall_s", "wall_s", "train_time_s",
              "eval_time_s", "train_steps_per_s", "backend", "address", "ran_on", "files", "run",
              "profile_s", *TIME_COLUMNS}


def _results(obj, path=""):
    """Every computed (non wall-clock) leaf of a summary, keyed by its path."""
    if isinstance(obj, dict):
        return {k2: v2 for k, v in obj.items() if k not in WALL_CLOCK
                for k2, v2 in _results(v, f"{path}/{k}").items()}
    if isinstance(obj, list):
        return {k2: v2 for i, v in enumerate(obj) for k2, v2 in _results(v, f"{path}[{i}]").items()}
    return {path: obj}


def _compare(out: Path, backend: str) -> CompareConfig:
    return CompareConfig(out=out, methods=("dac", "oracle"), seeds=2, episodes=2,
                         env=("episode_seconds=0.5",), sac=TINY_SAC, eval_episodes=2, record=0,
                         bootstrap_reps=100, workers=2, backend=backend, progress=False)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------------------- a cluster
def test_with_an_address_it_joins_a_running_cluster_and_leaves_it_running(tmp_path):
    """``ray start --head`` (a one-node cluster), then a run through ``--address``: it runs
    there, and the driver disconnects without stopping it. (First in this file: the local Rays
    of the tests below must start their own Ray, not join the cluster this one leaves noted in
    Ray's temporary folder.)"""
    port = _free_port()
    # the head without token authentication: a driver given an address sends Ray's token only
    # when RAY_AUTH_MODE=token was set before it imported Ray (README), which a test cannot
    # arrange for the process it runs in; its workers at this process's niceness (ray start's
    # default of 15 left the run waiting on the other xdist worker for over a minute)
    head = subprocess.Popen([str(Path(sys.executable).parent / "ray"), "start", "--head",
                             f"--port={port}", "--num-cpus=1", "--include-dashboard=false",
                             "--disable-usage-stats", "--block"],
                            env=os.environ | {"RAY_AUTH_MODE": "disabled",
                                              "RAY_worker_niceness": "0"},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline and head.poll() is None, "no Ray head"
                time.sleep(0.2)
        cfg = TrainConfig(task="pendulum", method="lhs", episodes=1, out=tmp_path, name="lhs",
                          env=("episode_seconds=0.5",), curve_eval_episodes=1, eval_episodes=1,
                          record_episodes=0, progress=False)
        done = run_all([cfg], train_job, workers=None, progress=False, backend="ray",
                       address=f"127.0.0.1:{port}")
        assert done[0]["run"] == tmp_path / "lhs" and rd.is_finished(tmp_path / "lhs")
        assert not ray.is_initialized()  # disconnected
        assert head.poll() is None  # the cluster still runs
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
    finally:
        head.terminate()  # --block: SIGTERM stops the head's Ray processes
        head.wait(timeout=60)


# ---------------------------------------------------------------------------- local Ray
@pytest.fixture(scope="module")
def process_compare(tmp_path_factory) -> Path:
    """The tiny compare on the process pool: what the Ray backend's compare must equal, and the
    runs generalize evaluates (only read there: generalize writes to its own folder)."""
    out = tmp_path_factory.mktemp("compare") / "process"
    run_compare(_compare(out, "process"))
    return out


def test_same_seeds_give_the_same_summary_on_either_backend(tmp_path, process_compare):
    run_compare(_compare(tmp_path / "ray", "ray"))
    by = {b: json.loads((folder / "summary.json").read_text())
          for b, folder in (("process", process_compare), ("ray", tmp_path / "ray"))}
    assert not ray.is_initialized()  # the local Ray it started is shut down
    assert by["ray"]["ran_on"] == "a local Ray, 2 CPUs"
    assert by["process"]["ran_on"] == "2 worker processes"
    a, b = _results(by["process"]), _results(by["ray"])
    assert len(a) > 50 and "/iqm/cost_ratio/dac/point" in a
    assert a == b  # bit for bit: every IQM, CI bound, count and protocol field
    rows = {k: [{c: v for c, v in r.items() if c not in WALL_CLOCK}
                for r in read_csv(folder / "results.csv")]
            for k, folder in (("process", process_compare), ("ray", tmp_path / "ray"))}
    assert rows["process"] == rows["ray"] and len(rows["ray"]) == 4


#: a driver, 3 steps nicer than pytest: it prints its niceness and its local Ray worker's
NICE_DRIVER = """
import json, os
from experiments.ray_backend import connected
with connected(None, 1) as ray:
    worker = ray.get(ray.remote(lambda: os.nice(0)).remote())  # a lambda travels by value
print(json.dumps([os.nice(0), worker, ray.is_initialized()]))
"""


def test_a_local_rays_workers_run_at_the_drivers_niceness():
    """Ray's workers default to niceness 15, which starves a run beside any other work; the
    local Ray the backend starts runs them at the driver's own, as the process pool does. The
    driver is a child made nicer than this process, so that a setting Ray adds to the niceness
    it inherits shows as well as Ray's default."""
    done = subprocess.run([sys.executable, "-c", NICE_DRIVER], preexec_fn=lambda: os.nice(3),
                          capture_output=True, text=True, timeout=300, check=True)
    driver, worker, initialized = json.loads(done.stdout.splitlines()[-1])
    assert driver == min(os.nice(0) + 3, 19)
    assert worker == driver and not initialized


# ---------------------------------------------------------------------------- kill and retry
def _ray_task_pids(name: str) -> list[int]:
    """Pids of the Ray workers running the task named ``name`` (title ``ray::NAME``)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                title = (d / "cmdline").read_bytes().split(b"\0")[0]
            except OSError:
                continue
            if title == f"ray::{name}".encode():
                pids.append(int(d.name))
    return pids


def _alive(pid: int) -> bool:
    try:
        return (Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]) not in "ZX"
    except OSError:
        return False


# ---------------------------------------------------------------------------- one local Ray
@pytest.fixture(scope="class")
def local_ray():
    """The backend's own local Ray of 2 CPUs (``connected(None, 2)``), running in this process
    for the tests of one class."""
    from experiments.ray_backend import connected  # noqa: PLC0415

    with connected(None, 2) as ray_:
        yield ray_
    assert not ray.is_initialized()


class TestOnOneLocalRay:
    """Tests whose runs go to a Ray already running in this process (``local_ray``, started
    once for the class): ``--backend ray`` uses it as it is, its workers warm from one test to
    the next. Starting and stopping a local Ray is the business of the tests above."""

    def test_generalize_on_ray_gives_the_process_pools_grids(self, tmp_path, process_compare,
                                                               local_ray):
        """generalize trains its randomized runs and evaluates its grids on Ray with --backend
        ray (one task per grid): the same rows as on the process pool, from the same runs."""
        rows = {}
        for backend in ("process", "ray"):
            run_generalize(GeneralizeConfig(runs=process_compare, out=tmp_path / f"gen-{backend}",
                                            conditions=("gains_fast", "delay_1"), workers=2,
                                            backend=backend, progress=False, bootstrap_reps=50))
            rows[backend] = read_csv(tmp_path / f"gen-{backend}" / "results.csv")
            assert len(list((tmp_path / f"gen-{backend}" / "evals").glob("*.json"))) == 6
        assert ray.is_initialized()  # the Ray it found running is left as it was
        assert rows["process"] == rows["ray"] and {r["method"] for r in rows["ray"]} == {
            "dac", RANDOMIZED, "lhs", "oracle"}

    def test_score_on_ray_gives_the_process_pools_runs(self, tmp_path, local_ray):
        """dacph score --backend ray: the same runs (eval.csv byte for byte) and the same
        scores.csv as on the process pool, one Ray task a run (on arm2-reach, whose 50
        evaluation episodes with the energy ledger cost 0.6x the pendulum's)."""
        from experiments.score import ScoreConfig, run_score  # noqa: PLC0415

        method = f"{Path(__file__).parent / 'methods' / 'outside.py'}:make"
        out = {}
        for backend in ("process", "ray"):
            out[backend] = tmp_path / backend
            run_score(ScoreConfig(method=method, tasks=("arm2-reach",), out=out[backend],
                                  backend=backend, workers=2, progress=False, bootstrap_reps=50))
        name = f"arm2-reach/runs/arm2-reach__outside/{rd.EVAL}"
        assert (out["ray"] / name).read_bytes() == (out["process"] / name).read_bytes()
        assert read_csv(out["ray"] / "scores.csv") == read_csv(out["process"] / "scores.csv")
        assert ray.is_initialized()

    def test_a_killed_worker_is_retried_and_resumes_and_failures_are_reported_at_the_end(
            self, tmp_path, local_ray):
        """SIGKILL the worker of one run after its first checkpoint; Ray runs the task again, the
        job resumes the run directory, and the run ends with the rows of an uninterrupted twin. A
        third run that raises (its place holds a stray file) is reported after the others ended."""
        base = dict(task="pendulum", method="dac", seed=3, episodes=3, out=tmp_path, sac=TINY_SAC,
                    checkpoint_every=1, keep_checkpoints=10, curve_eval_episodes=2, eval_episodes=2,
                    record_episodes=0, progress=False)
        victim, twin = TrainConfig(name="victim", **base), TrainConfig(name="twin", **base)
        broken = TrainConfig(name="broken", **(base | dict(method="lhs")))
        (tmp_path / "broken").mkdir()
        (tmp_path / "broken" / "notes.txt").write_text("not a run")
        run = tmp_path / "victim"
        first = checkpoint_path(run, 1)
        seen: dict = {}

        def kill_after_first_checkpoint():
            deadline = time.monotonic() + 600  # a loaded machine starts Ray slowly
            while time.monotonic() < deadline and not first.exists():
                time.sleep(0.005)
            pids = _ray_task_pids("victim")
            seen.update(pids=pids, ckpt=first.stat(), finished=rd.is_finished(run),
                        rows=len(read_csv(run / rd.METRICS)))
            for pid in pids:
                os.kill(pid, signal.SIGKILL)

        killer = threading.Thread(target=kill_after_first_checkpoint, daemon=True)
        killer.start()
        with pytest.raises(RuntimeError) as failed:
            run_all([victim, twin, broken], train_job, workers=2, progress=False, backend="ray")
        killer.join(timeout=5)
        msg = str(failed.value)
        assert msg.startswith("1 of 3 runs failed") and "broken: RunDirError" in msg
        assert "victim" not in msg and "twin" not in msg

        assert len(seen["pids"]) == 1, "the victim's Ray worker was not found"
        assert not _alive(seen["pids"][0])
        assert not seen["finished"] and seen["rows"] < 3  # killed mid-run
        assert rd.is_finished(run) and rd.is_finished(tmp_path / "twin")  # kept on disk
        # resumed, not restarted: episode 1's checkpoint is the killed worker's file, untouched
        after = first.stat()
        assert (after.st_ino, after.st_mtime_ns) == (seen["ckpt"].st_ino, seen["ckpt"].st_mtime_ns)
        # and the resumed run equals its uninterrupted twin (wall-clock columns aside)
        rows = {n: [{k: v for k, v in r.items() if k not in WALL_CLOCK}
                    for r in read_csv(tmp_path / n / rd.METRICS)] for n in ("victim", "twin")}
        assert rows["victim"] == rows["twin"] and len(rows["victim"]) == 3
        summary = {n: _results(rd.read_json(tmp_path / n / rd.SUMMARY)) for n in ("victim", "twin")}
        assert summary["victim"] == summary["twin"]


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("verb", ["compare", "suite", "hypotheses", "generalize"])
def test_an_unknown_backend_is_refused_by_the_command_line(verb, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli_main([verb, "--backend", "dask", "--out", str(tmp_path / "out")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "dask" in err and "process" in err and "ray" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv,match", [
    (["--address", "127.0.0.1:6379"], r"--address 127.0.0.1:6379 joins a Ray cluster and needs "
                                      r"--backend ray"),
    (["--backend", "ray", "--address", "headnode"], r"--address 'headnode' is not HOST:PORT"),
    (["--backend", "ray", "--address", "127.0.0.1:{port}"],
     r"cannot reach a Ray cluster at --address 127.0.0.1:\d+ .*`ray start --head`"),
])
@pytest.mark.parametrize("verb", ["compare", "suite", "hypotheses", "generalize"])
def test_bad_backend_input_is_refused_before_anything_is_written(verb, argv, match, tmp_path,
                                                                 capsys):
    out = tmp_path / "out"
    argv = [a.format(port=_free_port()) for a in argv]
    t0 = time.perf_counter()
    assert cli_main([verb, *argv, "--quick", "--out", str(out)]) == 2
    assert time.perf_counter() - t0 < 10
    assert re.search(match, capsys.readouterr().err)
    assert not out.exists()
    assert not ray.is_initialized()


def test_ray_not_installed_names_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError, as uninstalled
    out = tmp_path / "out"
    assert cli_main(["compare", "--backend", "ray", "--quick", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "needs Ray, which is not installed" in err and ".[ray]" in err
    assert not out.exists()
