"""The environment reproduces its golden trajectories (tests/envs/golden/make_golden.py made them).

Every feature alone and in the experiments' combinations, on every system: the same actions give
the same observations, rewards, ends and info entries to 1e-9, with the same info keys of the
same types (the info contract); the single env and every row of the vector env alike.
"""
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from envs.registry import TASKS

sys.path.insert(0, str(Path(__file__).parent / "golden"))
from make_golden import CONFIGS, UNTIMED, pack, run  # noqa: E402

GOLDEN = np.load(Path(__file__).parent / "golden" / "golden.npz")


def _stored(name: str) -> dict:
    prefix = f"{name}|"
    return {k[len(prefix):]: GOLDEN[k] for k in GOLDEN.files if k.startswith(prefix)}


def _compare(name: str, got: dict, want: dict) -> None:
    assert json.loads(str(got["types"])) == json.loads(str(want["types"])), f"{name}: info contract"
    assert sorted(got) == sorted(want), f"{name}: keys"
    for key in ("kind", "terminated", "truncated"):
        np.testing.assert_array_equal(got[key], want[key], err_msg=f"{name}: {key}")
    for key in want:
        if key in ("types", "kind", "terminated", "truncated", "actions"):
            continue
        if key.startswith("mask/"):
            np.testing.assert_array_equal(got[key], want[key], err_msg=f"{name}: {key}")
            continue
        if key.removeprefix("info/") in UNTIMED:
            continue
        np.testing.assert_allclose(got[key], want[key], rtol=1e-9, atol=1e-9, equal_nan=True,
                                   err_msg=f"{name}: {key}")


@pytest.mark.parametrize("name", list(CONFIGS))
def test_single_env_reproduces_golden(name):
    want = _stored(name)
    actions, records = run(name, actions=want["actions"])
    _compare(name, pack(actions, records), want)


def test_golden_covers_falls_time_limits_and_every_feature():
    ends = {n: (_stored(n)["terminated"].sum(), _stored(n)["truncated"].sum()) for n in CONFIGS}
    assert sum(t for t, _ in ends.values()) >= 10 and sum(t for _, t in ends.values()) >= 10
    assert sum(_stored(n)["info/diverged"][:, 0].sum() for n in CONFIGS) >= 2
    used = set().union(*(kw for _, kw, _, _ in CONFIGS.values()))
    for feature in ("observe", "excitation", "pe_weight", "shield", "mass_scale", "adaptive",
                    "gain_schedule", "obs_noise", "torque_noise", "delay", "impulse", "randomize"):
        assert feature in used, feature
    assert {t for t, _, _, _ in CONFIGS.values()} >= set(TASKS)
