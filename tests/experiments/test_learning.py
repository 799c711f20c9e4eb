"""SAC learns: a tiny-budget DAC run on the paper's pendulum with a fixed seed must end far cheaper
than it started. It fails if the agent learns nothing (a broken loss, a frozen actor, updates
that never run, rewards that do not reach the loss)."""
from __future__ import annotations

from pathlib import Path

from agents import SACConfig
from experiments import rundirs as rd
from experiments.files import read_csv
from experiments.protocols.train import TrainConfig, train

#: the quick SAC of compare --quick; 12 episodes of the paper's pendulum take about 20 s here
QUICK = SACConfig(hidden_sizes=(64, 64), batch_size=64, utd_ratio=1.0, min_updates_per_episode=200)


def test_dac_learns_the_pendulum_within_twelve_episodes(tmp_path: Path):
    run = train(TrainConfig(task="pendulum", method="dac", seed=0, episodes=12, out=tmp_path,
                            name="learn", sac=QUICK, curve_eval_episodes=2, eval_episodes=2,
                            record_episodes=0, progress=False))
    rows = read_csv(run / rd.METRICS)
    ratios = [float(r["eval_cost_ratio"]) for r in rows]
    lengths = [int(r["length"]) for r in rows]
    # the early policies let the pendulum fall: short episodes, and on the two validation
    # states a cost far above the oracle's
    early = max(ratios[:7])
    assert lengths[0] < 50 and early > 10, (lengths[0], ratios)
    # learned: it holds the pendulum for whole episodes and costs a small multiple of the oracle
    assert all(n == 200 for n in lengths[-3:]), lengths
    assert max(ratios[-3:]) < 0.2 * early, ratios
    assert min(ratios[-3:]) < 12, ratios
