"""dacph bench-sac on tiny budgets: the project's loop runs exactly the asked steps, the FLOP
count is the layer arithmetic, and bad input is refused."""
from __future__ import annotations

import pytest

from experiments import bench_sac


def test_project_measurement_runs_whole_episodes_of_the_asked_steps():
    rate = bench_sac.project_steps_per_s(8, 2 * bench_sac.episode_steps())
    assert rate > 0  # (the function raises if the run took another number of env steps)


def test_update_flops_is_the_sum_over_layers_and_passes():
    # actor 3-8-8-2, critic 4-8-8-1, batch 2: F = sum 2 B in out
    f_actor = 2 * 2 * (3 * 8 + 8 * 8 + 8 * 2)
    f_critic = 2 * 2 * (4 * 8 + 8 * 8 + 8 * 1)
    assert bench_sac.update_flops(3, 1, 8, 2) == 4 * f_actor + 12 * f_critic


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="steps must exceed"):
        bench_sac.main(steps=50)
    with pytest.raises(ValueError, match="sizes must be positive"):
        bench_sac.main(sizes=(0,))


def test_seed_batch_rows_measure_the_same_runs_both_ways():
    one, many = bench_sac.seed_batch_steps_per_s(8, 8, 2 * bench_sac.episode_steps(), 2)
    assert one > 0 and many > 0  # (each run raises if it took another number of env steps)


def test_a_seed_batch_of_one_is_refused():
    with pytest.raises(ValueError, match="seeds must be 0"):
        bench_sac.main(seeds=1)
