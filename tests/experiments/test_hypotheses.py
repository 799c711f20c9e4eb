"""``dacph hypotheses`` end to end on tiny budgets: every claim gets a verdict, runs are shared
between experiments, and bad input is refused before anything is written."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import reference_stats as ref
from agents import SACConfig
from experiments import rundirs as rd
from experiments import stats
from experiments.cli import main as cli_main
from experiments.files import csv_float, read_csv
from experiments.protocols.hypotheses import HypothesesConfig, run_hypotheses
from experiments.provenance import same_runs

TINY_SAC = SACConfig(hidden_sizes=(16, 16), batch_size=16, init_random_frames=5, utd_ratio=1.0,
                     min_updates_per_episode=20)


@pytest.fixture(scope="module")
def hyp(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("hyp")
    run_hypotheses(HypothesesConfig(out=out, experiments=("h1", "reward", "integrator", "gamma", "adaptive",
                                                          "designs"),
                                    tasks=("pendulum",), design_tasks=("pendulum-hard",),
                                    seeds=2, episodes=1, sac=TINY_SAC,
                                    quick=True,  # the quick evaluation: 5 final states, not 10
                                    workers=2, progress=False, bootstrap_reps=50))
    return out


def test_every_claim_has_a_verdict_and_an_interval(hyp):
    s = json.loads((hyp / rd.SUMMARY).read_text())
    claims = [v for e in s["experiments"].values() for v in e["verdicts"]]
    assert {e for e in s["experiments"]} == {"h1", "reward", "integrator", "gamma", "adaptive",
                                             "designs"}
    assert len(claims) >= 5
    for v in claims:
        assert v["verdict"].split()[0] in ("supported", "rejected", "inconclusive")
        p = v["p_improvement"]
        if p is not None:
            assert 0 <= p["lo"] <= p["point"] <= p["hi"] <= 1
    text = (hyp / rd.REPORT).read_text()
    assert text.count("**supported**") + text.count("**rejected") + text.count("**inconclusive**") == len(claims)
    assert (hyp / "figures" / "hypotheses.png").stat().st_size > 10_000


#: which way each verdict's metric is better, by what it measures (docs/design.md#metrics and
#: the hypotheses module's docstring): every one is a cost or a count of episodes, so lower is
#: better
LOWER_IS_BETTER = {
    "eval_cost": "the task's evaluation cost",
    "cost_ratio": "evaluation cost / the oracle's on the same states",
    "episodes_to_threshold_censored": "training episodes needed to come within 1.1x the oracle",
    "curve_geomean_ratio": "the learning curve's cost / oracle, geometric mean",
    "rms_u_minus_oracle": "RMS distance of the input from the oracle's",
    "steady_state_error": "the state error left at the end",
    "retuning_fidelity": "RMS distance of q from the oracle's under the design in use",
}


def _arm_values(rows, exp: str, arm: str, metric: str) -> list[float]:
    """The metric of one arm's results.csv rows, seed by seed (non-finite ones dropped, as the
    statistics drop them)."""
    got = sorted((int(r["seed"]), csv_float(r[metric])) for r in rows
                 if r["experiment"] == exp and r["arm"] == arm)
    assert got, (exp, arm)
    return [v for _, v in got if math.isfinite(v)]


def test_every_verdict_follows_from_its_rows_in_results_csv(hyp):
    """Each verdict recomputed from results.csv alone: P(A better than B) as the Mann-Whitney
    count over the arms' runs with lower counting as better, its interval as a percentile
    bootstrap over the same draws, the verdict from that interval, and each arm's IQM as the
    mean of its middle half."""
    rows = read_csv(hyp / "results.csv")
    s = json.loads((hyp / rd.SUMMARY).read_text())
    reps = 50  # the fixture's bootstrap_reps
    checked = 0
    for exp, sec in s["experiments"].items():
        for v in sec["verdicts"]:
            assert v["metric"] in LOWER_IS_BETTER, v["metric"]
            better = _arm_values(rows, exp, v["better"], v["metric"])
            worse = _arm_values(rows, exp, v["worse"], v["metric"])
            for side, vals in (("better_iqm", better), ("worse_iqm", worse)):
                if side in v:
                    assert v[side]["point"] == pytest.approx(ref.trimmed_mean(vals), rel=1e-12)
                    if len(vals) > 1:
                        assert (v[side]["lo"], v[side]["hi"]) == pytest.approx(
                            ref.bootstrap_interval(vals, reps=reps), rel=1e-12)
            if v["p_improvement"] is None:  # gamma: the same gamma was best under both designs
                assert exp == "gamma" and v["verdict"].startswith("rejected")
                continue
            score = lambda vals: [-x for x in vals]  # noqa: E731 - lower is better
            p = v["p_improvement"]
            assert p["point"] == pytest.approx(ref.p_better(score(better), score(worse)),
                                               rel=1e-12), v["claim"]
            lo, hi = ref.p_better_interval(score(better), score(worse), reps=reps)
            assert (p["lo"], p["hi"]) == pytest.approx((lo, hi), rel=1e-12), v["claim"]
            assert v["verdict"] == ref.verdict(lo, hi), v["claim"]
            checked += 1
    assert checked >= 5
    # the arms a verdict names are the design's: A the arm the claim says is better
    h1 = s["experiments"]["h1"]["verdicts"]
    assert {(v["better"], v["worse"]) for v in h1} == {("dac@pendulum", "e2e@pendulum")}
    reward = {v["better"] for v in s["experiments"]["reward"]["verdicts"]}
    assert reward == {"reward=port", "reward=both"}
    assert {v["worse"] for v in s["experiments"]["reward"]["verdicts"]} == {"reward=state"}
    (adaptive,) = s["experiments"]["adaptive"]["verdicts"]
    assert (adaptive["better"], adaptive["worse"]) == ("adaptive LHS, mass x1.5",
                                                       "fixed LHS, mass x1.5")
    (designs,) = s["experiments"]["designs"]["verdicts"]
    assert (designs["better"], designs["worse"]) == ("randomized designs@pendulum-hard",
                                                     "one design@pendulum-hard")


def test_the_best_gamma_is_the_lowest_iqm_cost_ratio_of_each_design(hyp):
    """Finding 1's verdict: the best gamma of each design recomputed from results.csv (the
    lowest IQM cost / oracle over seeds), and the pair the verdict compares: the fast design's
    best against the paper design's best gamma, both under the fast gains."""
    from experiments.protocols.hypotheses import GAMMAS  # noqa: PLC0415

    rows = read_csv(hyp / "results.csv")
    (v,) = json.loads((hyp / rd.SUMMARY).read_text())["experiments"]["gamma"]["verdicts"][-1:]
    best = {}
    for design in ("paper", "fast"):
        iqm = {f"gamma={g:g}, {design} gains": ref.trimmed_mean(
            _arm_values(rows, "gamma", f"gamma={g:g}, {design} gains", "cost_ratio"))
            for g in GAMMAS}
        best[design] = min(iqm, key=iqm.get)
    assert v["best"] == best
    assert v["better"] == best["fast"]
    assert v["worse"] == best["paper"].replace("paper gains", "fast gains")
    assert (v["p_improvement"] is None) == (v["better"] == v["worse"])


def test_h1_across_tasks_is_p_averaged_over_the_tasks(hyp, tmp_path):
    """With two H1 tasks, the across-tasks verdicts: P(DAC better than E2E) of each task's
    runs, averaged over the tasks, recomputed from results.csv (lower is better), and its
    interval a bootstrap of the runs within each task. The pendulum's runs are the fixture's
    (--runs-from); pendulum-hard's train here."""
    out = tmp_path / "h1"
    tasks = ("pendulum", "pendulum-hard")
    run_hypotheses(HypothesesConfig(out=out, experiments=("h1",), tasks=tasks, seeds=2,
                                    episodes=1, sac=TINY_SAC, quick=True, workers=2,
                                    progress=False, bootstrap_reps=50, runs_from=(hyp,)))
    rows = read_csv(out / "results.csv")
    s = json.loads((out / rd.SUMMARY).read_text())
    assert s["runs_from"] == {str(hyp): 4}
    across = [v for v in s["experiments"]["h1"]["verdicts"] if v["claim"].startswith("across")]
    assert sorted(v["metric"] for v in across) == sorted(
        ["episodes_to_threshold_censored", "curve_geomean_ratio"])
    for v in across:
        assert (v["better"], v["worse"]) == ("dac", "e2e")
        mat = lambda m: np.array([_arm_values(rows, "h1", f"{m}@{t}", v["metric"])  # noqa: E731
                                  for t in tasks]).T  # runs x tasks
        dac, e2e = -mat("dac"), -mat("e2e")  # lower is better
        assert dac.shape == e2e.shape == (2, 2)
        p = v["p_improvement"]
        assert p["point"] == pytest.approx(ref.p_better(dac, e2e), rel=1e-12)
        lo, hi = ref.p_better_interval(dac, e2e, reps=50)
        assert (p["lo"], p["hi"]) == pytest.approx((lo, hi), rel=1e-12)
        assert v["verdict"] == ref.verdict(lo, hi)


def test_runs_are_shared_between_experiments(hyp):
    # h1's dac@pendulum, reward=state and gamma=0.99 under the paper's gains are one setting;
    # so are reward=port and the integrator experiment's "off"
    names = sorted(p.name for p in (hyp / "runs").iterdir() if p.name != rd.LOCKS)
    settings = {n.rsplit("__", 1)[0] for n in names}
    assert len(names) == 2 * len(settings)
    assert "pendulum__dac__default" in settings and "pendulum__dac__gamma-0.99" not in settings
    # dac, e2e, port/both, integrator on, gammas, the two adaptive settings, H5's two
    assert len(settings) == 1 + 1 + 2 + 1 + 3 + 4 + 2 + 2
    rows = read_csv(hyp / "results.csv")
    same = {r["run"] for r in rows if r["arm"] in ("dac@pendulum", "reward=state",
                                                   "gamma=0.99, paper gains")}
    assert len(same) == 2  # one run per seed


def test_every_experiment_plans_its_runs_and_validates_their_keywords():
    """The experiments the end-to-end fixture leaves out (observer, excitation, schedule,
    shield: the verdicts are the same code) plan runs whose keywords build real envs, and share
    the default DAC run with each other."""
    from experiments.protocols.hypotheses import EXPERIMENTS  # noqa: PLC0415

    designs, cfgs, names = HypothesesConfig(quick=True, seeds=2, experiments=EXPERIMENTS).plan()
    assert set(designs) == set(EXPERIMENTS)
    for exp in ("observer", "excitation", "schedule", "shield"):
        arms, comps = designs[exp]
        assert comps and {c.better for c in comps} | {c.worse for c in comps} <= {a.label for a in arms}
    run = {n for (label, s), n in names.items() if s == 10 and label in (
        "full state@pendulum", "fixed gains", "no shield", "dac@pendulum")}
    assert run == {"pendulum__dac__default__10"}
    assert len({c.name for c in cfgs}) == len(cfgs)


def test_the_verdict_follows_the_interval():
    assert stats.verdict(stats.Estimate(0.9, 0.6, 1.0)) == "supported"
    assert stats.verdict(stats.Estimate(0.1, 0.0, 0.4)) == "rejected"
    assert stats.verdict(stats.Estimate(0.6, 0.3, 0.9)) == "inconclusive"
    better = stats.probability_of_improvement(np.arange(5, 10.0), np.arange(0, 5.0), reps=200)
    assert better.point > 0.9 and stats.verdict(better) == "supported"
    worse = stats.probability_of_improvement(np.arange(0, 5.0), np.arange(5, 10.0), reps=200)
    assert stats.verdict(worse) == "rejected"


@pytest.mark.parametrize("argv, match", [
    (["--experiments", "h5"], "unknown experiment"),
    (["--seeds", "1"], "--seeds must be >= 2"),
    (["--tasks", "pendulm"], "unknown task"),
    (["--episodes", "0"], "--episodes must be a whole number >= 1"),
    (["--experiments", "designs", "--design-tasks", "pendulm"], "unknown task"),
])
def test_bad_input_is_refused_before_anything_is_written(tmp_path, capsys, argv, match):
    out = tmp_path / "h"
    assert cli_main(["hypotheses", "--out", str(out), *argv]) == 2
    assert match in capsys.readouterr().err
    assert not out.exists()


def test_runs_from_reads_a_compares_runs_of_the_same_configuration(tmp_path):
    """A quick compare on seed 11 holds H1's pendulum runs for seed 11; hypotheses on seeds 11-12
    with --runs-from it reads seed 11's from there (the compare's own numbers) and trains only
    seed 12's. A run that differs in any result key is not taken."""
    from dataclasses import replace  # noqa: PLC0415

    from experiments.protocols.compare import CompareConfig, run_compare  # noqa: PLC0415

    cmp_out, out = tmp_path / "cmp", tmp_path / "hyp"
    run_compare(CompareConfig(task="pendulum", out=cmp_out, quick=True, first_seed=11, seeds=1,
                              methods=("dac", "e2e"), episodes=1, sac=TINY_SAC,
                              record=0, workers=2, progress=False, bootstrap_reps=50))
    run_hypotheses(HypothesesConfig(out=out, experiments=("h1",), tasks=("pendulum",),
                                    first_seed=11, seeds=2, episodes=1, sac=TINY_SAC, quick=True,
                                    workers=2, progress=False, bootstrap_reps=50,
                                    runs_from=(cmp_out,)))
    s = json.loads((out / rd.SUMMARY).read_text())
    assert s["runs_from"] == {str(cmp_out): 2}
    assert sorted(p.name for p in (out / "runs").iterdir() if p.name != rd.LOCKS) == [
        "pendulum__dac__default__12", "pendulum__e2e__default__12"]
    theirs = {(r["method"], r["seed"]): r for r in read_csv(cmp_out / "results.csv")}
    for r in read_csv(out / "results.csv"):
        if r["seed"] == "11":
            assert Path(r["run"]).parent == cmp_out / "runs"
            mine = theirs[(r["method"], "11")]
            assert r["eval_cost"] == mine["eval_cost"] and r["run"] == mine["run"]
    # the matching is on every result key: another environment or budget is not the same run
    (c,) = [c for c in HypothesesConfig(experiments=("h1",), tasks=("pendulum",), first_seed=11,
                                        seeds=2, episodes=1, sac=TINY_SAC, quick=True).plan()[1]
            if c.method == "dac" and c.seed == 11]
    assert same_runs([c], [cmp_out]) == {c.name: cmp_out / "runs" / "pendulum__dac__11"}
    assert same_runs([replace(c, env=("episode_seconds=1",))], [cmp_out]) == {}
    assert same_runs([replace(c, episodes=2)], [cmp_out]) == {}
    with pytest.raises(FileNotFoundError, match="--runs-from .*nowhere: no such folder"):
        run_hypotheses(HypothesesConfig(out=tmp_path / "x", experiments=("h1",), quick=True,
                                        tasks=("pendulum",), runs_from=(tmp_path / "nowhere",)))
    assert not (tmp_path / "x").exists()


def test_h1_also_compares_whole_learning_curves(hyp):
    """Episodes to 1.1x is censored where neither method gets there; H1's second measure, the
    geometric mean of a run's validation cost / oracle over its curve, is read from each run's
    metrics.csv, and has its verdicts per task and across tasks."""
    rows = [r for r in read_csv(hyp / "results.csv") if r["experiment"] == "h1"]
    assert len(rows) == 4  # dac and e2e, 2 seeds
    for r in rows:
        curve = [float(m["eval_cost_ratio"]) for m in read_csv(Path(r["run"]) / rd.METRICS)
                 if m["eval_cost_ratio"]]
        assert curve and float(r["curve_geomean_ratio"]) == pytest.approx(
            math.prod(curve) ** (1 / len(curve)), rel=1e-9)
    s = json.loads((hyp / rd.SUMMARY).read_text())
    h1 = [v for v in s["experiments"]["h1"]["verdicts"] if v["metric"] == "curve_geomean_ratio"]
    assert [v["better"] for v in h1] == ["dac@pendulum"]  # one task: no across-tasks row
    assert "learning curve lies lower" in h1[0]["claim"] and h1[0]["p_improvement"] is not None


def test_learning_stats_geometric_mean_skips_what_is_not_a_ratio():
    from experiments import evaluate as ev  # noqa: PLC0415

    got = ev.learning_stats([(1, 100.0), (2, 1.0), (3, float("nan")), (4, 0.1)])
    assert got["curve_geomean_ratio"] == pytest.approx(10 ** (1 / 3))
    assert ev.learning_stats([])["curve_geomean_ratio"] is None


def test_h5_retuning_fidelity_recomputed_from_rollouts_of_the_runs_policy(hyp):
    """H5's metric of one run, recomputed here: its policy and the oracle rolled out one
    episode after another on the single env at each unseen design (the paper gains made 2x
    faster and 2x slower, the integrator on: written out, not taken from the protocol), RMS
    over the steps both ran of q - q_oracle, mean over the evaluation states, then the mean
    over the designs; the randomized arm trained with the design drawn per episode."""
    import gymnasium as gym  # noqa: PLC0415

    from agents import make_baseline  # noqa: PLC0415
    from envs import TASKS  # noqa: PLC0415
    from experiments import evaluate as ev  # noqa: PLC0415
    from experiments.protocols.evaluate import load_run_policy  # noqa: PLC0415
    from experiments.protocols.hypotheses import DESIGN_DRAWS  # noqa: PLC0415

    rows = [r for r in read_csv(hyp / "results.csv") if r["experiment"] == "designs"]
    assert len(rows) == 4
    designs = {"gains_fast": {"gains": ([-2.0], [-3.0])}, "gains_slow": {"gains": ([-0.125], [-0.75])},
               "integrator_on": {"integrator": True}}
    for r in rows:
        fid = [csv_float(r[f"fidelity_{k}"]) for k in designs]
        assert csv_float(r["retuning_fidelity"]) == pytest.approx(np.mean(fid), rel=1e-12)
        env = json.loads((Path(r["run"]) / rd.CONFIG).read_text())["env"]
        randomized = r["arm"].startswith("randomized")
        assert any(e.startswith("randomize=") and json.loads(e.split("=", 1)[1]) == DESIGN_DRAWS
                   for e in env) == randomized
    r = next(r for r in rows if r["arm"] == "randomized designs@pendulum-hard")
    policy, _ = load_run_policy(Path(r["run"]))
    oracle = make_baseline("oracle")
    spec = TASKS["pendulum-hard"]
    seeds = ev.eval_seeds(5)  # the quick protocol's final-evaluation states
    for name, kw in designs.items():
        kwargs = {**spec.kwargs, "reward": "port", **kw}
        per_state = []
        for seed in seeds:
            qs = []
            for pol, method in ((policy, "dac"), (oracle, "dac")):
                e = gym.make(spec.env_id, method=method, **kwargs)
                obs, info = e.reset(seed=seed)
                q, done = [], False
                while not done:
                    obs, _, term, trunc, info = e.step(pol.act(obs, info))
                    q.append(np.asarray(info["qpos"], float))
                    done = term or trunc
                qs.append(np.array(q))
            T = min(len(qs[0]), len(qs[1]))
            d = qs[0][:T] - qs[1][:T]
            per_state.append(np.sqrt(np.mean(np.sum(d * d, axis=1))))
        assert csv_float(r[f"fidelity_{name}"]) == pytest.approx(np.mean(per_state), rel=1e-6), name
