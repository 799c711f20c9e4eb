"""``dacph generalize`` end to end on tiny runs: the grid reaches the plant, the oracle's retuning
fidelity is zero, runs are reused, and bad input is refused before anything is written."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from agents import SACConfig
from experiments import rundirs as rd
from experiments.cli import main as cli_main
from experiments.files import csv_float, read_csv, write_json
from experiments.protocols.compare import CompareConfig, run_compare
from experiments.protocols.generalize import (RANDOMIZED, GeneralizeConfig, conditions,
                                              run_generalize)
from experiments.provenance import finished_runs, source_hash

TINY_SAC = SACConfig(hidden_sizes=(16, 16), batch_size=16, init_random_frames=5, utd_ratio=1.0,
                     min_updates_per_episode=20)
PICK = ("coulomb_0.3", "gains_fast", "integrator_on", "delay_1", "obs_noise_high")


@pytest.fixture(scope="module")
def gen(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("gen")
    run_compare(CompareConfig(task="pendulum", out=root / "cmp", methods=("dac", "e2e", "oracle"),
                              seeds=2, episodes=1, sac=TINY_SAC, env=("episode_seconds=1",),
                              eval_episodes=2, record=0, workers=2, progress=False,
                              bootstrap_reps=50))
    report = run_generalize(GeneralizeConfig(runs=root / "cmp", out=root / "gen", conditions=PICK,
                                             workers=2, progress=False, bootstrap_reps=50))
    return root, report


def _rows(root: Path) -> list[dict[str, str]]:
    return read_csv(root / "gen" / "results.csv")


def test_every_run_and_baseline_is_scored_at_every_condition(gen):
    root, report = gen
    rows = _rows(root)
    grid = {r["condition"] for r in rows}
    assert grid == {"nominal", *PICK}
    for m in ("dac", "e2e", RANDOMIZED):
        for c in grid:
            assert len([r for r in rows if r["method"] == m and r["condition"] == c]) == 2
    for m in ("lhs", "oracle"):
        assert len([r for r in rows if r["method"] == m]) == len(grid)
    text = report.read_text()
    assert "## pendulum" in text and "Robustness score" in text
    # the compare's runs report their validated policy (its default), and the report says so
    assert "`select=best`" in text and "`select=last`" not in text
    s = json.loads((root / "gen" / rd.SUMMARY).read_text())
    assert s["grids"] == {"total": 8, "evaluated": 8}  # 6 runs' and 2 baselines', none cached
    assert set(s["tasks"]["pendulum"]["robustness"]) == {"dac", "e2e", RANDOMIZED, "lhs", "oracle"}
    assert [Path(f).name for f in s["figures"]] == ["degradation.png", "fidelity.png",
                                                    "robustness.png"]
    for fig in s["figures"]:
        assert Path(fig).stat().st_size > 10_000


def test_the_oracles_fidelity_is_zero_and_lhs_follows_the_design_closely(gen):
    rows = _rows(gen[0])
    # the oracle's row is a second run of it (episode by episode on the single env) against the
    # reference every run is scored on (one batch where the condition allows): they must agree
    oracle = [r for r in rows if r["method"] == "oracle"]
    for r in oracle:
        assert abs(csv_float(r["fidelity"])) < 1e-9
        assert csv_float(r["cost_ratio"]) == pytest.approx(1.0)
    lhs = {r["condition"]: csv_float(r["fidelity"]) for r in rows if r["method"] == "lhs"}
    assert 0 < lhs["nominal"] < 0.05 and 0 < lhs["gains_fast"] < 0.05
    # Coulomb friction the LHS does not know pulls lhs away from the oracle's loop
    assert lhs["coulomb_0.3"] > 3 * lhs["nominal"]


def test_the_report_gives_rms_u_minus_u_star_at_every_condition(gen):
    """RMS |u - u*| (whether the RHS map was learned) per method and condition, in summary.json
    and the report: 0 for the oracle, and for lhs the friction compensation it lacks, which
    Coulomb friction enlarges. u is the input applied: a delay puts last period's in it, so
    there the oracle's is not 0."""
    root, report = gen
    s = json.loads((root / "gen" / rd.SUMMARY).read_text())["tasks"]["pendulum"]
    umiss = s["rms_u_minus_oracle"]
    assert set(umiss) == {"nominal", *PICK}
    lhs_rows = {r["condition"]: csv_float(r["rms_u_minus_oracle"])
                for r in _rows(root) if r["method"] == "lhs"}
    for c in umiss:
        if c != "delay_1":
            assert umiss[c]["oracle"]["point"] < 1e-6  # float32 actions
        assert umiss[c]["lhs"]["point"] == pytest.approx(lhs_rows[c])  # one row: its value
    assert umiss["coulomb_0.3"]["lhs"]["point"] > 2 * umiss["nominal"]["lhs"]["point"] > 0
    assert umiss["delay_1"]["oracle"]["point"] > 1e-3
    section = report.read_text().split("### RMS \\|u - u*\\|")[1].split("###")[0]
    line = next(x for x in section.splitlines() if x.startswith("| `coulomb_0.3`"))
    assert f"{umiss['coulomb_0.3']['lhs']['point']:.3g}" in line


def _p_better(x: list[float], y: list[float]) -> float:
    """P(a draw of x beats one of y), ties half: the Mann-Whitney statistic, written out."""
    return sum((a > b) + 0.5 * (a == b) for a in x for b in y) / (len(x) * len(y))


def test_each_claim_gets_a_verdict_from_its_own_rows(gen):
    """The retuning claim (a learned method follows the design in use more closely than lhs)
    at the training design and each retuned one, and dac+rand against dac on robustness: each
    P is the Mann-Whitney statistic of the claim's own results.csv rows, and the report lists
    it beside the verdict its CI gives."""
    root, report = gen
    rows = _rows(root)
    verdicts = json.loads((root / "gen" / rd.SUMMARY).read_text())["tasks"]["pendulum"]["verdicts"]
    fid = [v for v in verdicts if v["metric"] == "fidelity"]
    assert {(v["better"], v["condition"]) for v in fid} == {
        (m, c) for m in ("dac", "e2e", RANDOMIZED) for c in ("nominal", "gains_fast",
                                                                "integrator_on")}
    val = lambda m, c, k: [csv_float(r[k]) for r in rows  # noqa: E731
                           if r["method"] == m and r["condition"] == c]
    for v in fid:
        mine, lhs = val(v["better"], v["condition"], "fidelity"), val("lhs", v["condition"], "fidelity")
        assert len(mine) == 2 and len(lhs) == 1
        assert v["p_improvement"]["point"] == pytest.approx(_p_better([-a for a in mine], [-lhs[0]]))
        p = v["p_improvement"]
        assert p["lo"] <= p["point"] <= p["hi"]
        assert v["verdict"] == ("supported" if p["lo"] > 0.5 else "rejected" if p["hi"] < 0.5
                                else "inconclusive")

    def pass_rates(m):
        return [sum(csv_float(r["pass_rate"]) for r in rows if r["method"] == m
                    and r["seed"] == s and r["condition"] != "nominal") / len(PICK)
                for s in sorted({r["seed"] for r in rows if r["method"] == m})]

    (rob,) = [v for v in verdicts if v["metric"] == "robustness"]
    assert (rob["better"], rob["worse"]) == (RANDOMIZED, "dac")
    assert rob["p_improvement"]["point"] == pytest.approx(
        _p_better(pass_rates(RANDOMIZED), pass_rates("dac")))
    table = report.read_text().split("### Verdicts")[1].split("###")[0]
    body = [x.split(" | ") for x in table.splitlines() if x.startswith("| ") and "---" not in x]
    assert [c[1] for c in body[1:]].count(RANDOMIZED) == 4  # 3 fidelity rows and robustness
    assert len(body) == 1 + len(verdicts)  # the header, then one row a claim
    for v in verdicts:
        assert any(v["claim"] in x and v["verdict"] in x for x in table.splitlines())


def test_conditions_reach_the_plant(gen):
    rows = _rows(gen[0])
    oracle = {r["condition"]: csv_float(r["oracle_cost"]) for r in rows if r["method"] == "oracle"}
    for c in PICK:  # the oracle's own cost moves with each condition
        assert not math.isclose(oracle[c], oracle["nominal"], rel_tol=1e-6), c


def test_the_randomized_policy_was_trained_with_randomize(gen):
    runs = [p for p in (gen[0] / "gen" / "runs").iterdir() if p.name != rd.LOCKS]
    assert len(runs) == 2
    cfg = rd.read_config(runs[0])
    assert any(e.startswith("randomize=") for e in cfg["env"]) and cfg["method"] == "dac"


def test_a_second_generalize_reuses_every_runs_grid(gen, capsys):
    root, _ = gen
    evals = sorted((root / "gen" / "evals").glob("*.json"))
    before = {p: p.stat().st_mtime_ns for p in evals}
    first = _rows(root)
    capsys.readouterr()
    run_generalize(GeneralizeConfig(runs=root / "cmp", out=root / "gen", conditions=PICK,
                                    workers=1, progress=True, bootstrap_reps=50))
    assert {p: p.stat().st_mtime_ns for p in evals} == before
    assert _rows(root) == first
    # the report's wall time is this call's, and says that it read every grid
    assert "0 of 8 grids evaluated, the others read from `evals/`" in \
        (root / "gen" / rd.REPORT).read_text()
    # and it says so at its start (2 dac, 2 e2e and 2 dac+rand runs; nominal and PICK; 2 states)
    out = capsys.readouterr().out.splitlines()
    assert out[:2] == ["2 randomized dac runs: 2 finished (read, not trained again)",
                       f"pendulum: 6 runs' and 2 baselines' grids ({len(PICK) + 1} conditions "
                       f"x 2 states): 8 cached in {root / 'gen' / 'evals'} (read), "
                       "0 to evaluate"]
    assert sorted(p.name for p in evals if "__dac__" not in p.name and "__e2e__" not in p.name
                  and RANDOMIZED not in p.name) == ["pendulum__lhs.json", "pendulum__oracle.json"]


def test_a_grid_cached_by_other_code_is_evaluated_again(gen):
    """A cached grid's key holds the source hash of the code that evaluated it: a grid cached by
    other code (an earlier checkout, before a change to the environments) is evaluated again,
    not read, and cached under this code's hash; the others are read."""
    root, _ = gen
    first = _rows(root)
    cache = root / "gen" / "evals" / "pendulum__dac__0.json"
    saved = json.loads(cache.read_text())
    assert saved["key"]["source_hash"] == source_hash()
    saved["key"]["source_hash"] = "0123456789abcdef"
    write_json(cache, saved)
    report = run_generalize(GeneralizeConfig(runs=root / "cmp", out=root / "gen", conditions=PICK,
                                             workers=1, progress=False, bootstrap_reps=50))
    assert "1 of 8 grids evaluated, the others read from `evals/`" in report.read_text()
    assert json.loads(cache.read_text())["key"]["source_hash"] == source_hash()
    assert _rows(root) == first  # the same code on the same states: the same rows


def test_the_same_runs_given_by_a_relative_path_read_every_cached_grid(gen, monkeypatch):
    """A cached grid belongs to the run, not to how its path was typed: the fixture wrote its
    caches with absolute paths; the same folders named relative to the working directory
    evaluate nothing again."""
    root, _ = gen
    evals = sorted((root / "gen" / "evals").glob("*.json"))
    before = {p: p.stat().st_mtime_ns for p in evals}
    monkeypatch.chdir(root)
    report = run_generalize(GeneralizeConfig(runs=Path("cmp"), out=Path("gen"), conditions=PICK,
                                             workers=1, progress=False, bootstrap_reps=50))
    assert {p: p.stat().st_mtime_ns for p in evals} == before
    assert "0 of 8 grids evaluated" in Path(report).read_text()


def test_a_report_over_two_tasks_leads_with_a_table_across_them(gen, tmp_path):
    """Runs of two tasks under one folder: one section each, and a first table of every task's
    robustness score and nominal cost / oracle."""
    import shutil  # noqa: PLC0415

    shutil.copytree(gen[0] / "cmp", tmp_path / "two" / "pendulum")
    run_compare(CompareConfig(task="cartpole", out=tmp_path / "two" / "cartpole",
                              methods=("dac",), seeds=2, episodes=1, sac=TINY_SAC,
                              env=("episode_seconds=0.5",), eval_episodes=2, record=0,
                              workers=2, progress=False, bootstrap_reps=50))
    report = run_generalize(GeneralizeConfig(runs=tmp_path / "two", out=tmp_path / "g",
                                             conditions=("delay_1",), randomized=False,
                                             workers=2, progress=False, bootstrap_reps=50))
    text = report.read_text()
    first = min(text.index("\n## pendulum"), text.index("\n## cartpole"))
    head = text[:first]
    assert "## Across tasks" in head
    rows = [line for line in head.splitlines() if line.startswith(("| pendulum", "| cartpole"))]
    assert [r.split("|")[1].strip() for r in rows] == ["cartpole", "pendulum"] * 2  # 2 tables
    s = json.loads((tmp_path / "g" / rd.SUMMARY).read_text())
    robust = s["tasks"]["cartpole"]["robustness"]
    assert set(robust) == {"dac", "lhs", "oracle"}
    header = next(line for line in head.splitlines() if line.startswith("| task"))
    cols = [c.strip() for c in header.split("|")]
    cells = dict(zip(cols, (c.strip() for c in rows[0].split("|"))))  # cartpole's robustness
    assert cols[2:-1] == ["dac", "e2e", "lhs", "oracle"]
    assert cells["e2e"] == "-" and cells["dac"].startswith(f"{robust['dac']['point']:.3g} [")


def test_the_arms_grid_has_unseen_targets_and_the_cartpole_none():
    arm = {c.name: c for c in conditions("arm2-reach")}
    assert arm["targets_unseen"].kwargs["target_range"][0] == pytest.approx(math.pi / 4)
    assert "integrator_off" in arm  # arm2-reach runs the integrator: the grid switches it off
    cart = {c.name for c in conditions("cartpole")}
    assert "targets_unseen" not in cart and "integrator_off" in cart  # its LQR's cart integral
    pend = {c.name: c.kwargs for c in conditions("pendulum")}
    # the paper's (-0.5, -1.5) twice as fast: K21 x 4, K22 x 2 (same damping ratio)
    assert pend["gains_fast"]["gains"] == (-2.0, -3.0)
    assert pend["gains_slow"]["gains"] == (-0.125, -0.75)


def test_only_evaluates_the_runs_its_patterns_name(gen, tmp_path):
    """A folder whose runs of one task differ in their keywords (a hypotheses folder) is refused
    with --only named; --only then evaluates one set, and only those runs."""
    import shutil  # noqa: PLC0415

    mixed = tmp_path / "mixed"
    shutil.copytree(gen[0] / "cmp" / "runs", mixed / "runs")
    run_compare(CompareConfig(task="pendulum", out=tmp_path / "port", methods=("dac",), seeds=1,
                              episodes=1, sac=TINY_SAC, env=("episode_seconds=1", "reward=port"),
                              eval_episodes=2, record=0, workers=1, progress=False,
                              bootstrap_reps=50))
    (port_run,) = finished_runs(tmp_path / "port")
    shutil.copytree(port_run, mixed / "runs" / "pendulum__dac__reward-port__0")
    with pytest.raises(ValueError, match="must share their environment keywords.*--only PATTERN"):
        run_generalize(GeneralizeConfig(runs=mixed, out=tmp_path / "g0", randomized=False,
                                        conditions=("delay_1",), progress=False))
    assert not (tmp_path / "g0").exists()
    run_generalize(GeneralizeConfig(runs=mixed, out=tmp_path / "g", randomized=False,
                                    only=("*reward-port*",), conditions=("delay_1",),
                                    workers=1, progress=False, bootstrap_reps=50))
    rows = read_csv(tmp_path / "g" / "results.csv")
    assert {(r["method"], r["seed"]) for r in rows} == {("dac", "0"), ("lhs", "-1"),
                                                        ("oracle", "-1")}
    assert sorted(p.name for p in (tmp_path / "g" / "evals").iterdir()) == [
        "pendulum__dac__reward-port__0.json", "pendulum__lhs.json", "pendulum__oracle.json"]
    # runs of one method and seed that differ in their SAC (gamma) would pool as one arm
    twin = mixed / "runs" / "pendulum__dac__gamma-0.9__0"
    shutil.copytree(mixed / "runs" / "pendulum__dac__0", twin)
    cfg = rd.read_config(twin)
    cfg["sac"]["gamma"] = 0.9
    write_json(twin / rd.CONFIG, cfg)
    with pytest.raises(ValueError, match="two pendulum runs of dac seed 0: pendulum__dac__0 "
                                         "and pendulum__dac__gamma"):
        run_generalize(GeneralizeConfig(runs=mixed, out=tmp_path / "g2", randomized=False,
                                        only=("pendulum__dac__0", "*gamma*"), progress=False))
    with pytest.raises(ValueError, match=r"residual\) named \['x\*'\] .*--only matches the run "
                                         "folders' names"):
        run_generalize(GeneralizeConfig(runs=mixed, out=tmp_path / "g1", only=("x*",),
                                        progress=False))


@pytest.mark.parametrize("argv, match", [
    ([], "give --runs DIR"),
    (["--quick", "--only", "pendulum__dac__*"], "--only picks runs of --runs DIR"),
    (["--quick", "--runs", "."], "not both"),
    (["--runs", "/nonexistent/x"], "no such folder"),
    (["--quick", "--task", "pendulm"], "unknown task"),
    (["--quick", "--threshold", "0"], "threshold"),
])
def test_bad_input_is_refused_before_anything_is_written(tmp_path, capsys, argv, match):
    out = tmp_path / "g"
    assert cli_main(["generalize", "--out", str(out), *argv]) == 2
    assert match in capsys.readouterr().err
    assert not out.exists()


def test_an_unknown_condition_lists_the_grid(gen, tmp_path, capsys):
    assert cli_main(["generalize", "--runs", str(gen[0] / "cmp"), "--out", str(tmp_path / "g"),
                     "--conditions", "friction_x9", "--no-randomized", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "friction_x9" in err and "gains_fast" in err
