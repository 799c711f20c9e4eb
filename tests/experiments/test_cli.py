"""The ``dacph`` command line: --help on every verb, list, train/eval round trip, clear errors."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from experiments import rundirs as rd
from experiments.cli import VERBS, main, merge_repeated, parse_seeds

TINY = ["--episodes", "2", "--curve-eval-episodes", "1", "--eval-episodes", "1",
        "--record-episodes", "0", "--no-progress", "--sac.hidden-sizes", "8", "8",
        "--sac.batch-size", "8", "--sac.init-random-frames", "5", "--sac.utd-ratio", "0.2",
        "--sac.min-updates-per-episode", "20"]
#: episodes of 2 s (40 pendulum steps, not the task's 10 s), for the runs whose checks are of
#: the command line, not of the task's length
SHORT = ["--env", "episode_seconds=2"]


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_every_verb_has_help(verb, capsys):
    with pytest.raises(SystemExit) as e:
        main([verb, "--help"])
    assert e.value.code == 0
    assert "usage: dacph " + verb in capsys.readouterr().out


def test_list_names_tasks_methods_and_keywords(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    import envs  # noqa: PLC0415

    lines = out.splitlines()
    for name, spec in envs.TASKS.items():  # each task's row: budget and reference costs
        row = next(line for line in lines if line.split()[:1] == [name])
        cells = row.split()
        assert int(cells[1]) == spec.episodes
        assert float(cells[5]) == pytest.approx(spec.reference["lhs"], rel=1e-3)
        assert float(cells[6]) == pytest.approx(spec.reference["oracle"], rel=1e-3)
    from experiments.evaluate import ALL_METHODS  # noqa: PLC0415
    start = lines.index("methods (--method):")
    listed = [line.split()[0] for line in lines[start + 1:start + 1 + len(ALL_METHODS)]]
    assert listed == list(ALL_METHODS)  # one line per method, in order
    keywords = {line.split()[0] for line in lines[start:] if line.startswith("  ")}
    assert set(envs.KEYWORDS) - {"method"} <= keywords  # method is --method


HEAVY = ("torch", "torchrl", "tensordict", "matplotlib", "rliable")


def test_parsing_listing_and_refusing_load_no_torch_matplotlib_or_rliable(tmp_path):
    """`dacph --help`, `dacph list` and a refused flag answer in about a second: torch,
    TorchRL, matplotlib and rliable load where a run, a figure or a statistic starts. A fresh
    interpreter, since this one has them loaded; the runs of the other tests use the same
    functions, so a missing import on first use fails there."""
    code = (
        "import sys\n"
        "from experiments import rundirs as rd\n"
        "from experiments.cli import main\n"
        "out = sys.argv[1]\n"
        "codes = [main(['list']), main(['train', '--task', 'nope', '--out', out])]\n"
        "try:\n"
        "    main(['suite', '--help'])\n"
        "except SystemExit as e:\n"
        "    codes.append(e.code)\n"
        f"print('loaded:', codes, sorted(m for m in {HEAVY!r} if m in sys.modules), "
        "rd.Path(out).exists())\n")
    lines = subprocess.run([sys.executable, "-c", code, str(tmp_path / "runs")],
                           capture_output=True, text=True, check=True).stdout.splitlines()
    # and nothing written for the unknown task
    assert [line for line in lines if line.startswith("loaded: ")] == ["loaded: [0, 2, 0] [] False"]


def test_train_then_eval_from_the_command_line(tmp_path, capsys):
    assert main(["train", "--method", "lhs", "--out", str(tmp_path), "--name", "r", *TINY,
                 *SHORT]) == 0
    run = tmp_path / "r"
    assert rd.is_finished(run)
    capsys.readouterr()  # train prints a cost ratio too: the line below must be eval's
    assert main(["eval", str(run), "--friction-scale", "2", "--gains", "-2", "-5",
                 "--integrator", "off", "--episodes", "1"]) == 0
    folder = run / "evals" / "friction_scale=2__gains=-2,-5__integrator=off__episodes=1"
    s = json.loads((folder / rd.SUMMARY).read_text())
    assert s["overrides"] == {"gains": [-2.0, -5.0], "integrator": False, "friction_scale": 2.0}
    assert (folder / rd.EVAL).is_file()
    assert f"cost ratio {s['cost_ratio']:.3f} -> {folder}" in capsys.readouterr().out
    # --env sets any other keyword at evaluation: Coulomb friction raises the lhs run's cost
    # and the oracle's at that condition (the oracle knows it), and it gets its own folder
    assert main(["eval", str(run), "--env", 'friction={"coulomb": 0.3}', "--episodes", "1"]) == 0
    coul = json.loads((run / "evals" / "friction=coulomb:0.3__episodes=1" / rd.SUMMARY).read_text())
    assert main(["eval", str(run), "--episodes", "1"]) == 0
    plain = json.loads((run / "evals" / "episodes=1" / rd.SUMMARY).read_text())
    assert coul["env_kwargs"]["friction"] == {"coulomb": 0.3}
    assert coul["eval_cost_mean"] > plain["eval_cost_mean"]
    assert coul["oracle_cost_mean"] != plain["oracle_cost_mean"]
    capsys.readouterr()
    for argv, message in (([ "--env", "n_links=3"], "evaluation cannot change n_links"),
                          (["--env", "friction_scale=2", "--friction-scale", "2"], "given twice"),
                          (["--env", "wat=1"], "unknown environment keyword wat")):
        assert main(["eval", str(run), *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith("dacph: error: ") and message in err, err
    # resuming a finished run is an error with a hint, not a traceback
    assert main(["train", "--resume", str(run)]) == 2
    assert "already finished" in capsys.readouterr().err


def test_train_with_several_seeds_prints_the_table(tmp_path, capsys):
    assert main(["train", "--method", "oracle", "--seeds", "0-1", "--out", str(tmp_path), *TINY,
                 *SHORT]) == 0
    out = capsys.readouterr().out
    seeds = sorted(int(line.split()[2]) for line in out.splitlines()
                   if line.split()[1:2] == ["oracle"] and line.split()[0] == "pendulum")
    assert seeds == [0, 1]  # one table row per seed
    assert len([p for p in tmp_path.iterdir() if p.name != rd.LOCKS]) == 2


def test_parse_seeds():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("1-2,7") == [1, 2, 7]
    with pytest.raises(ValueError, match="seed list"):
        parse_seeds("a-b")


def test_repeated_env_flags_accumulate(tmp_path):
    assert merge_repeated(["train", "--env", "a=1", "--seed", "2", "--env", "b=2", "c=3"]) == [
        "train", "--env", "a=1", "b=2", "c=3", "--seed", "2"]
    assert merge_repeated(["eval", "run", "--episodes", "1"]) == ["eval", "run", "--episodes", "1"]
    # end to end: both keywords reach the run (the second flag alone would drop lhs=momentum,
    # and the integrator is refused without it)
    assert main(["train", "--task", "arm2-reach", "--method", "lhs", "--out", str(tmp_path),
                 "--name", "r", "--env", "lhs=momentum", "--env", "integrator=true", *TINY]) == 0
    assert json.loads((tmp_path / "r" / rd.CONFIG).read_text())["env"] == [
        "lhs=momentum", "integrator=true"]


def test_view_exits_non_zero_when_the_viewer_fails(tmp_path, monkeypatch, capsys):
    """Without a display the native Rerun viewer cannot start; dacph view says so and exits 2,
    not 0."""
    assert main(["train", "--method", "lhs", "--out", str(tmp_path), "--name", "r", *TINY,
                 *SHORT, "--record-episodes", "1"]) == 0
    rrd = sorted((tmp_path / "r" / rd.ROLLOUTS).glob("*.rrd"))[0]
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    capsys.readouterr()
    assert main(["view", str(rrd)]) == 2
    assert "the Rerun viewer exited with status" in capsys.readouterr().err


def test_failed_recordings_end_in_an_error_after_the_numbers_are_saved(tmp_path, capsys):
    """A run whose recordings cannot be written still finishes (numbers, report) and the
    command then exits 2 naming the failure; the report says so too."""
    from experiments.protocols.train import TrainConfig, train  # noqa: PLC0415

    cfg = TrainConfig(method="lhs", episodes=2, out=tmp_path, name="r", env=tuple(SHORT[1:]),
                      curve_eval_episodes=1, eval_episodes=1, record_episodes=1, progress=False)
    run = train(cfg, stop_after=1)
    import shutil  # noqa: PLC0415

    shutil.rmtree(run / rd.ROLLOUTS, ignore_errors=True)
    (run / rd.ROLLOUTS).write_text("a file where the recordings' folder goes")
    assert main(["train", "--resume", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dacph: error: recordings failed") and str(run) in err
    assert rd.is_finished(run)
    s = json.loads((run / rd.SUMMARY).read_text())
    assert s["rollouts"] == [] and "rollouts_note" in s
    assert "recordings failed" in (run / rd.REPORT).read_text()
