"""stable-baselines3's SAC as an outside learner (examples/sb3_sac.py), on a tiny budget."""
import dataclasses
from pathlib import Path

import pytest

from experiments import methods as mt
from experiments import rundirs as rd
from experiments.score import ScoreConfig, plan, score_job

pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed (the "
                    "optional sb3 extra: pip install -e '.[sb3]')")

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "sb3_sac.py"


def test_sb3_sac_trains_within_its_budget_and_is_selected_on_validation(tmp_path):
    runs, refused = plan(ScoreConfig(method=f"{EXAMPLE}:make", tasks=("pendulum",),
                                     out=tmp_path, seeds=1))
    assert not refused and [r.kind for r in runs] == ["learner"]
    steps = mt.task_info("pendulum").episode_steps
    run = dataclasses.replace(runs[0], episodes=3, env_steps=3 * steps)
    path = Path(score_job(run.to_dict())[0])
    assert not (path / rd.FAILED).exists(), (path / rd.FAILED).read_text()
    s = rd.read_json(path / rd.SUMMARY)
    assert s["episodes"] == 3 and s["env_steps"] <= 3 * steps
    assert s["select"] == "best" and s["candidates"] == 3
    assert s["eval_episodes"] == 50 and s["cost_ratio"] > 0
    assert (path / "policy.pkl").is_file()  # `dacph eval` can load it again
