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


def test_sb3_sac_interrupted_goes_on_from_its_checkpoint_as_the_whole_run(tmp_path, monkeypatch):
    """Stopped right after its second checkpoint (as a killed run would be) and started again,
    the SB3 run trains the same episodes as the run that never stopped: metrics.csv and the
    final evaluation are equal."""
    steps = mt.task_info("pendulum").episode_steps

    def one(out: Path):
        runs, _ = plan(ScoreConfig(method=f"{EXAMPLE}:make", tasks=("pendulum",), out=out,
                                   seeds=1))
        run = dataclasses.replace(runs[0], episodes=4, env_steps=4 * steps, eval_episodes=3)
        return run, Path(score_job(run.to_dict())[0])

    _, whole = one(tmp_path / "whole")
    save = mt.Checkpoints.save

    def save_then_stop(self, state):
        save(self, state)
        if self.saves == 2:
            raise RuntimeError("interrupted")

    monkeypatch.setattr(mt.Checkpoints, "save", save_then_stop)
    _, cut = one(tmp_path / "cut")
    assert "interrupted" in rd.read_json(cut / rd.FAILED)["error"]
    monkeypatch.setattr(mt.Checkpoints, "save", save)
    _, cut = one(tmp_path / "cut")
    s, w = rd.read_json(cut / rd.SUMMARY), rd.read_json(whole / rd.SUMMARY)
    assert s["checkpoints"]["resumed_from"]["episodes"] == 2
    assert (cut / rd.METRICS).read_text() == (whole / rd.METRICS).read_text()
    assert (s["episodes"], s["env_steps"]) == (w["episodes"], w["env_steps"])
    assert s["episodes"] == 4
    assert s["eval_cost_mean"] == w["eval_cost_mean"]
