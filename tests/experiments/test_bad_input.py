"""Bad input of many kinds, through every CLI verb and the API: the tally of refusals.

Each CLI case must end with exit status 2 and a message on stderr that names the offending
flag, key or value; no traceback; and nothing written under the case's ``--out``. The cases
are counted by ``test_the_tally_covers_sixty_kinds``.
"""
from __future__ import annotations

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest

import envs
from agents import SACConfig
from experiments import rundirs as rd
from experiments.cli import main
from experiments.protocols.train import TrainConfig

TINY = ["--episodes", "2", "--curve-eval-episodes", "1", "--eval-episodes", "1",
        "--record-episodes", "0", "--no-progress", "--sac.hidden-sizes", "8", "8",
        "--sac.batch-size", "8", "--sac.init-random-frames", "5", "--sac.utd-ratio", "0.2",
        "--sac.min-updates-per-episode", "20"]


def T(*args):
    """A tiny train command into OUT with ``args`` last (so they are the ones that count)."""
    return ["train", "--out", "OUT", *TINY, *args]


#: (argv, what the message must name); OUT, RUN, FILE, BROKEN, LOTS, UNFINISHED are filled in
CLI_CASES = [
    # train: task, method, numbers of every kind
    (T("--task", "moon"), "moon"),
    (T("--method", "ppo"), "ppo"),
    (T("--seed", "-1"), "--seed"),
    (T("--seed", "nan"), "--seed"),
    (T("--seed", "4294967296"), "seed"),
    (T("--episodes", "0"), "episodes"),
    (T("--episodes", "-5"), "episodes"),
    (T("--episodes", "1.5"), "--episodes"),
    (T("--curve-eval-episodes", "-1"), "curve-eval-episodes"),
    (T("--checkpoint-every", "-1"), "checkpoint-every"),
    (T("--eval-episodes", "0"), "eval-episodes"),
    (T("--seeds", "3-1"), "3-1"),
    (T("--seeds", "abc"), "abc"),
    # train: environment keywords
    (T("--env", "gainz=3"), "gainz"),
    (T("--env", "fall"), "fall"),
    (T("--env", "method=e2e"), "--method"),
    (T("--env", "reward_weights=[NaN,1,1,1]"), "nan"),
    (T("--env", "reward_weights=[1,-1,1,1]"), "reward weight"),
    (T("--env", "gains=[nan,1]"), "gains"),
    (T("--env", "gains=inf"), "gains"),
    (T("--env", "gains=fast"), "'fast'"),
    (T("--task", "cartpole", "--env", "gains=lqr"), "gains='lqr'"),
    (T("--select", "first"), "--select"),
    (T("--eval-every", "0"), "--eval-every 0"),
    (T("--env", "gains=[1,2]"), "unstable gains"),
    (T("--env", "control_period=0"), "control_period"),
    (T("--env", "control_period=-0.01"), "control_period"),
    (T("--env", "episode_seconds=nan"), "episode_seconds"),
    (T("--env", "fall=explode"), "explode"),
    (T("--env", "reward=sparse"), "sparse"),
    (T("--env", "friction_scale=-1"), "friction_scale"),
    (T("--env", "friction_scale=true"), "friction_scale"),
    (T("--env", "friction_scale=\"x\""), "friction_scale"),
    (T("--env", 'friction={"coulomb": -1}'), "coulomb"),
    (T("--env", 'friction={"wat": 1}'), "wat"),
    (T("--env", "tolerance_margin=0"), "tolerance_margin"),
    (T("--env", "tolerance_sigmoid=square"), "square"),
    (T("--method", "residual", "--env", "residual_scale=0"), "residual_scale"),
    (T("--method", "dac", "--env", "residual_scale=0.5"), "residual_scale"),
    (T("--env", "n_links=3"), "n_links"),
    (T("--env", "task=track"), "task"),
    (T("--task", "cartpole", "--env", "lhs=computed_torque"), "lhs"),
    (T("--env", "lhs=pid"), "pid"),
    (T("--env", "obs_noise=-0.1"), "obs_noise"),
    (T("--env", "torque_noise=nan"), "torque_noise"),
    (T("--env", "delay=-1"), "delay"),
    (T("--env", "delay=1.5"), "delay"),
    (T("--env", "delay=101"), "delay"),
    (T("--env", "impulse=[1]"), "impulse"),
    (T("--env", "target_range=0.5"), "target_range"),
    (T("--env", "shield=magic"), "magic"),
    (T("--env", "shield_limit=-1"), "shield_limit"),
    (T("--env", "fall_limit=[1,2]"), "fall_limit"),
    # train: names, folders, SAC
    (T("--name", "../x"), "../x"),
    (T("--name", ""), "--name"),
    (["train", "--out", "FILE", *TINY], "FILE"),
    (T("--sac.gamma", "1.5"), "gamma"),
    (T("--sac.gamma", "nan"), "gamma"),
    (T("--sac.batch-size", "0"), "batch_size"),
    (T("--sac.actor-lr", "-1"), "actor_lr"),
    (T("--sac.hidden-sizes", "0"), "hidden_sizes"),
    (T("--sac.tau", "2"), "tau"),
    (T("--sac.utd-ratio", "-1"), "utd_ratio"),
    (T("--sac.activation", "sigmoid"), "--sac.activation"),
    # train --resume: missing, broken and corrupted run directories
    (["train", "--resume", "/nonexistent/run"], "/nonexistent/run"),
    (["train", "--resume", "BROKEN"], "config.json"),
    (["train", "--resume", "LOTS"], "lots"),
    (["train", "--resume", "RUN", "--seed", "3"], "give it alone"),
    (["train", "--resume", "RUN"], "already finished"),
    # eval
    (["eval", "/nonexistent/run"], "/nonexistent/run"),
    (["eval", "OUT"], "does not exist"),
    (["eval", "UNFINISHED"], "has not finished"),
    (["eval", "RUN", "--episodes", "0"], "episodes"),
    (["eval", "RUN", "--record", "-3"], "--record must be a whole number >= 0"),
    (["bench-profile", "--episodes", "0"], "--episodes must be a whole number >= 1"),
    (["bench-profile", "--method", "lhs"], "profiles a learned method, got 'lhs'"),
    (["bench-profile", "--tasks", "nope"], "unknown task 'nope'"),
    (["eval", "RUN", "--friction-scale", "nan"], "friction_scale"),
    (["eval", "RUN", "--gains", "nan", "1"], "gains"),
    (["eval", "RUN", "--env", "n_links=3"], "n_links"),
    (["eval", "RUN", "--env", "wat=1"], "wat"),
    (["eval", "RUN", "--env", "delay=-2"], "delay"),
    (["eval", "RUN", "--env", "friction_scale=2", "--friction-scale", "2"], "given twice"),
    (["eval", "RUN", "--out", "FILE"], "FILE"),
    (["eval", "RUN", "--env", "excitation=1"], "training only"),
    (["eval", "RUN", "--env", "gain_schedule=[[-1,-2],[-2,-5]]"], "gain_schedule"),
    (T("--env", "excitation={\"amplitude\": 1, \"kind\": \"chirp\"}"), "chirp"),
    (T("--env", "pe_window=1"), "pe_window"),
    (T("--env", "observe=qdot"), "qdot"),
    # compare and suite
    (["compare", "--seeds", "0", "--out", "OUT"], "seeds"),
    (["compare", "--task", "moon", "--out", "OUT"], "moon"),
    (["compare", "--methods", "dac", "ppo", "--out", "OUT"], "ppo"),
    (["compare", "--episodes", "0", "--out", "OUT"], "episodes"),
    (["compare", "--workers", "0", "--out", "OUT"], "workers"),
    (["compare", "--bootstrap-reps", "0", "--out", "OUT"], "bootstrap-reps"),
    (["compare", "--record", "-1", "--out", "OUT"], "record"),
    (["compare", "--eval-episodes", "0", "--out", "OUT"], "eval-episodes"),
    (["compare", "--first-seed", "-1", "--out", "OUT"], "first-seed"),
    (["compare", "--env", "wat=1", "--out", "OUT"], "wat"),
    (["compare", "--backend", "slurm", "--out", "OUT"], "--backend"),
    (["compare", "--out", "FILE"], "FILE"),
    (["suite", "--tasks", "moon", "--out", "OUT"], "moon"),
    (["suite", "--seeds", "0", "--out", "OUT"], "seeds"),
    (["suite", "--methods", "ppo", "--out", "OUT"], "ppo"),
    (["suite", "--methods", "dac", "--out", "OUT"], "oracle"),
    (["suite", "--first-seed", "-3", "--out", "OUT"], "first-seed"),
    # generalize and hypotheses
    (["generalize", "--out", "OUT"], "--runs"),
    (["generalize", "--runs", "/nonexistent/x", "--out", "OUT"], "/nonexistent/x"),
    (["generalize", "--quick", "--runs", "RUN", "--out", "OUT"], "not both"),
    (["generalize", "--quick", "--conditions", "wat", "--out", "OUT"], "wat"),
    (["generalize", "--quick", "--threshold", "0", "--out", "OUT"], "threshold"),
    (["generalize", "--quick", "--threshold", "nan", "--out", "OUT"], "threshold"),
    (["generalize", "--quick", "--task", "moon", "--out", "OUT"], "moon"),
    (["generalize", "--quick", "--bootstrap-reps", "5", "--out", "OUT"], "bootstrap-reps"),
    (["hypotheses", "--experiments", "wat", "--out", "OUT"], "wat"),
    (["hypotheses", "--tasks", "moon", "--out", "OUT"], "moon"),
    (["hypotheses", "--seeds", "0", "--out", "OUT"], "seeds"),
    (["hypotheses", "--workers", "-2", "--out", "OUT"], "workers"),
    # paper
    (["paper", "--gains", "nan", "1", "--out", "OUT"], "--gains"),
    (["paper", "--gains", "1", "1", "--out", "OUT"], "unstable"),
    (["paper", "--gains-alt", "0", "0", "--out", "OUT"], "--gains-alt"),
    (["paper", "--episodes", "0", "--out", "OUT"], "episodes"),
    (["paper", "--window", "0", "--out", "OUT"], "window"),
    (["paper", "--rollouts", "0", "--out", "OUT"], "rollouts"),
    (["paper", "--rollout-seconds", "-1", "--out", "OUT"], "rollout-seconds"),
    (["paper", "--integrator-rollout", "10", "--out", "OUT"], "integrator-rollout"),
    (["paper", "--env", "gains=[-1,-2]", "--out", "OUT"], "--gains"),
    (["paper", "--policy-run", "/nonexistent/run", "--out", "OUT"], "/nonexistent/run"),
    (["paper", "--out", "FILE"], "FILE"),
    # benchmarks, viewer, demo
    (["bench-sac", "--steps", "0"], "steps"),
    (["bench-sac", "--sizes", "0"], "sizes"),
    (["bench-shield", "--episodes", "0"], "episodes"),
    (["view", "/nonexistent.rrd"], "/nonexistent.rrd"),
    (["view", "FILE"], "not a rerun recording"),
    (["view", "RUN", "--web", "--port", "0"], "port"),
    (["view", "RUN", "--port", "9000"], "--web"),
    (["demo", "--seed", "-1"], "seed"),
    (["fly"], "fly"),
]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny lhs run, and an unfinished copy of it (summary.json removed)."""
    root = tmp_path_factory.mktemp("runs")
    assert main(["train", "--method", "lhs", "--out", str(root), "--name", "r", *TINY]) == 0
    unfinished = root / "unfinished"
    shutil.copytree(root / "r", unfinished)
    (unfinished / rd.SUMMARY).unlink()
    return root / "r", unfinished


def _fill(argv, tmp_path, finished):
    run, unfinished = finished
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / rd.CONFIG).write_text("{not json")
    lots = tmp_path / "lots"
    lots.mkdir()
    cfg = json.loads((run / rd.CONFIG).read_text())
    (lots / rd.CONFIG).write_text(json.dumps({**cfg, "episodes": "lots"}))
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    subs = {"OUT": tmp_path / "out", "RUN": run, "FILE": a_file, "BROKEN": broken, "LOTS": lots,
            "UNFINISHED": unfinished}
    return [str(subs.get(a, a)) for a in argv], subs


def _norm(text: str) -> str:
    return " ".join(text.lower().replace("_", "-").split())


@pytest.mark.parametrize("argv, names", CLI_CASES, ids=[" ".join(c[0][-2:]) for c in CLI_CASES])
def test_bad_cli_input_is_one_clear_error_and_writes_nothing(argv, names, tmp_path, finished,
                                                             capsys):
    argv, subs = _fill(argv, tmp_path, finished)
    before = sorted(p.name for p in finished[0].rglob("*"))
    try:
        code = main(argv)
    except SystemExit as e:  # tyro's parse errors (a wrong type) exit 2 with their own box
        code = e.code
    err = capsys.readouterr().err
    assert code == 2, (argv, err)
    assert "Traceback" not in err
    needle = str(subs.get(names, names))
    assert _norm(needle) in _norm(err), (needle, err)
    out = subs["OUT"]
    assert not out.exists() or not any(out.iterdir()), f"{argv} wrote {list(out.rglob('*'))}"
    assert sorted(p.name for p in finished[0].rglob("*")) == before, "the finished run changed"


def test_the_tally_covers_sixty_kinds():
    verbs = {argv[0] for argv, _ in CLI_CASES}
    assert len(CLI_CASES) + len(API_CASES) >= 60
    assert {"train", "eval", "compare", "suite", "generalize", "hypotheses", "paper",
            "bench-sac", "bench-shield", "view", "demo"} <= verbs


# ---------------------------------------------------------------------------- the API
def _step(env_id, action, **kw):
    env = gym.make(env_id, **kw)
    env.reset(seed=0)
    env.step(action)


API_CASES = [
    (lambda: envs.make("moon"), "moon"),
    (lambda: gym.make("dacph/Pendulum-v1", method="ppo"), "ppo"),
    (lambda: gym.make("dacph/Pendulum-v1").reset(seed=0, options={"qpos": [np.nan]}), "qpos"),
    (lambda: gym.make("dacph/Pendulum-v1").reset(seed=0, options={"qpos": [0, 0]}), "qpos"),
    (lambda: gym.make("dacph/Pendulum-v1").reset(seed=0, options={"wat": 1}), "wat"),
    (lambda: _step("dacph/Pendulum-v1", np.array([np.nan], np.float32)), "action"),
    (lambda: _step("dacph/Arm2-v1", np.zeros(3, np.float32)), "shape"),
    (lambda: SACConfig(gamma=float("nan")), "gamma"),
    (lambda: SACConfig.from_dict({"hidden": [8]}), "hidden"),
    (lambda: TrainConfig.from_dict({"epsiodes": 3}), "epsiodes"),
    (lambda: TrainConfig(seed=True).validate(), "seed"),
    (lambda: TrainConfig(episodes=2.5).validate(), "episodes"),
    (lambda: gym.make("dacph/Pendulum-v1", delay=True), "delay"),
    (lambda: gym.make("dacph/Arm2-v1", target_range=(1.0, 0.5)), "target_range"),
]


@pytest.mark.parametrize("call, names", API_CASES, ids=[c[1] for c in API_CASES])
def test_bad_api_input_raises_a_value_error_that_names_it(call, names):
    with pytest.raises(ValueError) as e:
        call()
    assert names.lower() in str(e.value).lower(), str(e.value)
