"""``dacph bench-shield``: the CBF-QP shield (H3) against uniformly random inputs.

For each case, 50 episodes of uniformly random inputs (the actuator's whole range), with the
shield and without it, from the task's initial states, with ``fall="none"`` so that every
episode runs its full length: steps and episodes past the shield limit, the share of steps the
shield changed the input, steps where the input box could not meet a barrier (QP slack), and
the QP's median and 99th-percentile wall time against the control period. The OOD rows run the
plant with friction the shield's nominal model does not know.
"""
from __future__ import annotations

import numpy as np

from experiments import evaluate as ev

#: (label, task, extra keywords, shield limit in rad)
CASES = [
    ("pendulum", "pendulum", {}, 1.0),
    ("pendulum, friction x4 (OOD)", "pendulum", {"friction_scale": 4.0}, 1.0),
    ("arm2, 30 N.m motors", "arm2-reach", {"friction": {"torque_limit": 30.0}}, 1.8),
    # the task's 10 N.m motors: holding the arm against gravity takes up to 8.6 N.m inside
    # |q| <= 1 and 9.8 N.m inside 1.5, so a limit beyond about 1 rad leaves nothing to brake
    ("arm2-reach, 10 N.m motors", "arm2-reach", {}, 1.0),
    ("arm2-hard, 20 N.m, Coulomb 1 N.m, gear -50 % (OOD)", "arm2-hard", {}, 1.0),
]


def run_case(task: str, kw: dict, limit: float, *, episodes: int, shield: bool, seed: int = 0
             ) -> dict[str, float]:
    extra = {**kw, "fall": "none", **({"shield": "cbf", "shield_limit": limit} if shield else {})}
    env = ev.make_env(task, "dac", extra).unwrapped
    rng = np.random.default_rng(seed)
    over_steps = over_eps = steps = intervened = infeasible = 0
    times = []
    for ep in range(episodes):
        env.reset(seed=ev.eval_seeds(episodes)[ep])
        over_ep = False
        for _ in range(env.max_steps):
            _, _, _, _, info = env.step(rng.uniform(env.action_space.low,
                                                    env.action_space.high).astype(np.float32))
            over = bool((np.abs(info["qpos"]) > limit).any())
            over_steps += over
            over_ep |= over
            steps += 1
            if shield:
                intervened += info["shield_intervened"]
                infeasible += info["shield_infeasible"]
                times.append(info["shield_solve_time_s"])
        over_eps += over_ep
    out = {"over_steps": over_steps, "over_episodes": over_eps, "steps": steps,
           "period_ms": 1e3 * env.control_period}
    if shield:
        out.update(intervened=intervened / steps, infeasible=infeasible,
                   median_ms=1e3 * float(np.median(times)), p99_ms=1e3 * float(np.percentile(times, 99)))
    return out


def main(episodes: int = 50) -> None:
    print(f"CBF-QP shield (proxsuite), {episodes} episodes of uniformly random inputs per row")
    print(f"{'case':<40} {'limit':>5} {'past limit, no shield':>22} {'past limit, shield':>19} "
          f"{'intervened':>10} {'infeasible':>10} {'QP median':>10} {'QP p99':>8} {'period':>7}")
    for label, task, kw, limit in CASES:
        free = run_case(task, kw, limit, episodes=episodes, shield=False)
        sh = run_case(task, kw, limit, episodes=episodes, shield=True)
        print(f"{label:<40} {limit:>5g} {free['over_steps']:>8} steps {free['over_episodes']:>3} eps "
              f"{sh['over_steps']:>6} st {sh['over_episodes']:>3} eps {100 * sh['intervened']:>9.1f}% "
              f"{sh['infeasible']:>10} {sh['median_ms']:>7.3f} ms {sh['p99_ms']:>5.2f} ms "
              f"{sh['period_ms']:>4g} ms")
    print("past limit: steps (episodes) with some |q_i| > limit; intervened: steps whose input the "
          "shield changed; infeasible: steps where the input range could not meet a barrier "
          "(QP slack > 1e-3 rad/s^2)")
