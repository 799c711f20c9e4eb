"""``dacph attraction`` on small grids: the batched verdict per state equals single-env
episodes judged by hand, the files agree with each other, and bad input is refused before
anything is written."""
from __future__ import annotations

import json
import re

import gymnasium as gym
import numpy as np
import pytest

from agents import make_baseline
from experiments import evaluate as ev
from experiments.attraction import HOLD_S, grid_spec, grid_states, reached
from experiments.cli import main as cli_main
from experiments.files import read_csv


def _by_hand(env_id, kwargs, policy, q, qd, pole):
    """One single-env episode from (q, qd): ran to its end and the pole within 0.2 rad of
    upright at every step of the last second."""
    env = gym.make(env_id, **kwargs)
    obs, info = env.reset(seed=ev.eval_seeds(1)[0], options={"qpos": q, "qvel": qd})
    errs, done, term = [], False, False
    while not done:
        obs, _, term, trunc, info = env.step(policy.act(obs, info))
        errs.append(abs(float(np.asarray(info["e_q"])[pole])))
        done = term or trunc
    hold = int(round(HOLD_S / env.unwrapped.control_period))
    return (not term) and len(errs) == env.unwrapped.max_steps and max(errs[-hold:]) < 0.2


def test_the_batched_verdict_is_the_single_envs_state_by_state():
    task = "pendulum-swingup"
    spec = grid_spec(task)
    assert spec["angle"] == (-np.pi, np.pi) and spec["pole"] == 0
    _, _, Q, QD = grid_states(task, 3)
    assert Q.shape == (9, 1) and sorted(set(QD[:, 0])) == [-6.0, 0.0, 6.0]
    kw = {**ev.resolved_env_kwargs(task, "lhs"), "episode_seconds": 3.0}
    env_id = ev.task_table()[task].env_id
    policy = make_baseline("lhs")
    got = reached(env_id, kw, policy, Q, QD, pole=0)
    want = [_by_hand(env_id, kw, policy, q, qd, 0) for q, qd in zip(Q, QD)]
    assert got.tolist() == want
    assert 0 < sum(want) < len(want)  # 3 s: some states are up by then, some are not


def test_attraction_writes_each_policys_share_of_its_grid(tmp_path):
    out = tmp_path / "att"
    assert cli_main(["attraction", "--task", "pendulum", "--points", "3", "--out", str(out)]) == 0
    spec = grid_spec("pendulum")
    assert spec["angle"] == (-np.pi / 2, np.pi / 2) and spec["velocity"] == (-3.0, 3.0)
    table = {r["policy"]: r for r in read_csv(out / "attraction.csv")}
    grid = read_csv(out / "grid.csv")
    assert set(table) == {"lhs", "oracle"} and len(grid) == 2 * 9
    for label, row in table.items():
        mine = [r["reached"] == "True" for r in grid if r["policy"] == label]
        assert int(row["reached"]) == sum(mine) and float(row["share"]) == pytest.approx(
            sum(mine) / 9)
        at_rest = next(r for r in grid if r["policy"] == label and float(r["angle"]) == 0.0
                       and float(r["velocity"]) == 0.0)
        assert at_rest["reached"] == "True"  # upright at rest stays up
        outward = [r for r in grid if r["policy"] == label and abs(float(r["angle"])) > 1.5
                   and float(r["angle"]) * float(r["velocity"]) > 0]
        assert len(outward) == 2 and all(r["reached"] == "False" for r in outward)  # it falls
    s = json.loads((out / "summary.json").read_text())
    assert s["grid"]["points"] == 3 and s["reached"] == {"upright_band_rad": 0.2, "hold_s": 1.0}
    assert (out / "figures" / "attraction.png").stat().st_size > 10_000


@pytest.mark.parametrize("argv, match", [
    (["--task", "arm2-reach"], "applies to the pendulum and cart-pole tasks, got 'arm2-reach'"),
    (["--methods", "dac"], r"--methods takes the baselines \('lhs', 'oracle'\), got \['dac'\]"),
    (["--points", "1"], r"--points must be a whole number in \[2, 101\], got 1"),
    (["--task", "pendulm"], "unknown task"),
])
def test_bad_input_is_refused_before_anything_is_written(tmp_path, capsys, argv, match):
    out = tmp_path / "a"
    assert cli_main(["attraction", "--out", str(out), *argv]) == 2
    assert re.search(match, capsys.readouterr().err)
    assert not out.exists()
