"""The committed reference leaderboard (leaderboard/): complete, consistent, and its table in
sync with its data. The lhs and oracle rows are recomputed in tests/envs/test_registry.py."""
import json
from pathlib import Path

import numpy as np
import pytest

import envs
from envs.versions import RETIRED
from experiments import evaluate as ev
from experiments import leaderboard as lb
from experiments import stats
from experiments.cli import main


def test_every_task_version_has_every_built_in_method_on_seeds_15_to_19():
    """Every row names a registered (or retired) task version; a task with learned rows has
    all three learned methods on seeds 15-19, and every task has its lhs and oracle rows
    (a new task's learned rows come with its first full suite, make full)."""
    rows = lb.rows()
    ids = {r["task_id"] for r in rows}
    assert ids <= {s.id for s in envs.TASKS.values()} | set(RETIRED), ids
    learned = {r["task_id"] for r in rows if r["source"] == lb.LEARNED}
    assert {"pendulum-v1", "arm2-hard-v1", "chain5-reach-v1"} <= learned
    for spec in envs.TASKS.values():
        for m in lb.BUILT_IN if spec.id in learned else ("lhs", "oracle"):
            seeds = sorted(r["seed"] for r in rows if r["task_id"] == spec.id and r["method"] == m)
            assert seeds == list(lb.SEEDS), (spec.id, m, seeds)


def test_the_transcribed_rows_give_the_published_iqms():
    """learned.csv was transcribed from a table that rounded the ratios: its IQMs must be the
    ones published beside it, to their 2-3 significant figures."""
    rows = lb.rows()
    check = lb.provenance()["learned.csv"]["check_iqm"]
    for task_id, by_method in check.items():
        for m, published in by_method.items():
            s = np.array([r["score"] for r in rows if r["task_id"] == task_id
                          and r["method"] == m])
            assert stats.iqm(s) == pytest.approx(published, rel=0.012, abs=1e-4), (task_id, m)


def test_an_aggregate_goes_over_the_tasks_every_method_has():
    """The learned methods have no committed rows on the cart-pole swing-ups: the aggregates go
    over the 11 tasks where every method has rows (the references' rows on the other 2 are left
    out of them), and over the 9 regulation tasks the learned methods' IQM is the README's;
    without a task every method has, over every task, leaving out the methods short of one."""
    rows = lb.rows()
    ids = list(dict.fromkeys(r["task_id"] for r in rows))
    common = lb.common_tasks(rows, ids, lb.methods_of(rows))
    cart_swing = [t for t in ids if t.startswith("cartpole-swingup")]
    assert len(ids) == 13 and len(common) == 11 and len(cart_swing) == 2
    assert not set(cart_swing) & set(common)
    est = lb.anchored_estimates(rows, ids, ["dac", "pd"], reps=50)
    assert est["aggregate"]["tasks"] == common and {"dac", "pd"} <= set(est["aggregate"]["score"])
    regulation = [t for t in common if "swingup" not in t]
    assert len(regulation) == 9
    assert stats.iqm(lb.score_matrix(rows, "dac", regulation).ravel()) == pytest.approx(0.211,
                                                                                     abs=1e-3)
    assert lb.common_tasks(rows, cart_swing, ["dac", "pd"]) == cart_swing
    only = lb.anchored_estimates(rows, cart_swing, ["dac", "pd"], reps=50)["aggregate"]
    assert only["tasks"] == cart_swing and set(only["score"]) == {"pd"}


def test_every_file_names_its_provenance():
    prov = lb.provenance()
    assert "transcribed from README.md" in prov["learned.csv"]["source"]
    assert ".." in prov["learned.csv"]["commits"]
    ref = prov["references.csv"]
    assert len(ref["commit"].split("+")[0]) == 40 and ref["package_versions"]["mujoco"]


def test_the_committed_table_is_generated_from_the_files(capsys):
    """LEADERBOARD.md is what `dacph leaderboard` makes of the data files now."""
    assert (lb.ROOT / lb.MARKDOWN).read_text() == lb.markdown(), (
        "leaderboard/LEADERBOARD.md is not what its data files give: run `dacph leaderboard "
        "--write` and commit it")
    assert main(["leaderboard"]) == 0
    assert capsys.readouterr().out == lb.markdown()


def test_more_methods_from_a_subfolder_join_the_rows(tmp_path):
    for name in (lb.LEARNED, lb.REFERENCES, lb.PROVENANCE):
        (tmp_path / name).write_text((lb.ROOT / name).read_text())
    (tmp_path / "baselines").mkdir()
    (tmp_path / "baselines" / "scores.csv").write_text(
        "task_id,method,seed,cost_ratio\n" + "".join(f"pendulum-v1,pd,{s},2.0\n"
                                                      for s in lb.SEEDS))
    rows = [r for r in lb.rows(tmp_path) if r["method"] == "pd"]
    assert [r["score"] for r in rows] == [0.5] * 5
    assert rows[0]["source"] == "baselines/scores.csv"
    assert "| task | dac | e2e | residual | lhs | oracle | pd |" in lb.markdown(tmp_path, reps=50)
    json.loads((tmp_path / lb.PROVENANCE).read_text())


def test_make_full_rewrites_the_learned_rows_from_a_full_suite(tmp_path):
    root, suite = tmp_path / "lb", tmp_path / "suite"
    root.mkdir()
    suite.mkdir()
    (root / lb.PROVENANCE).write_text("{}")
    (suite / "scores.csv").write_text("task,method,seed,cost_ratio\npendulum,dac,15,0.5\n"
                                      "pendulum,lhs,15,1.04\n")
    (suite / "summary.json").write_text(json.dumps({"pending_tasks": ["cartpole"]}))
    with pytest.raises(ValueError, match="the suite is partial or --quick"):
        lb.import_suite(suite, root)
    (suite / "summary.json").write_text(json.dumps({"pending_tasks": [], "quick": False,
                                                    "seed_list": [15], "select": "best"}))
    lb.import_suite(suite, root)
    assert (root / lb.LEARNED).read_text() == "task_id,method,seed,cost_ratio\npendulum-v1,dac,15,0.5\n"
    assert lb.provenance(root)[lb.LEARNED]["seeds"] == [15]
    assert lb.provenance(root)[lb.LEARNED]["tasks"] == ["pendulum-v1"]


def test_a_suite_of_a_retired_task_version_is_refused(tmp_path):
    """Runs that recorded a retired version of their task (a suite run before the bump) are
    not filed under the current version; runs of the current version are."""
    root, suite = tmp_path / "lb", tmp_path / "suite"
    run = suite / "pendulum-swingup" / "runs" / "pendulum-swingup__dac__15"
    run.mkdir(parents=True)
    root.mkdir()
    (root / lb.PROVENANCE).write_text("{}")
    (suite / "scores.csv").write_text("task,method,seed,cost_ratio\npendulum-swingup,dac,15,0.6\n")
    (suite / "summary.json").write_text(json.dumps({"pending_tasks": [], "quick": False,
                                                    "seed_list": [15], "select": "best"}))
    swing = ev.task_table()["pendulum-swingup"].id
    (run / "provenance.json").write_text(json.dumps({"task_id": "pendulum-swingup-v1"}))
    with pytest.raises(ValueError, match=f"its runs ran pendulum-swingup-v1, not the registry's "
                                         f"current version \\({swing}\\)"):
        lb.import_suite(suite, root)
    assert not (root / lb.LEARNED).exists()
    (run / "provenance.json").write_text(json.dumps({"task_id": swing}))
    lb.import_suite(suite, root)
    assert (root / lb.LEARNED).read_text() == f"task_id,method,seed,cost_ratio\n{swing},dac,15,0.6\n"


def test_a_run_records_its_task_version():
    from experiments.protocols.train import TrainConfig, provenance  # noqa: PLC0415

    cfg = TrainConfig(task="pendulum-swingup", method="dac", seed=0)
    assert provenance(cfg)["task_id"] == ev.task_table()["pendulum-swingup"].id


def test_a_partial_suite_replaces_its_tasks_rows_and_keeps_the_others(tmp_path):
    """A suite of some tasks (the swing-ups after the others were committed) replaces those
    tasks' rows and provenance only, the rows of a retired version of the same task included
    (pendulum-swingup-v1's, once the suite ran the current version); a later full suite leaves
    one entry again."""
    swing = ev.task_table()["pendulum-swingup"].id
    assert swing != "pendulum-swingup-v1"  # v1 is retired (envs/versions.py)
    root, suite = tmp_path / "lb", tmp_path / "suite"
    root.mkdir()
    suite.mkdir()
    (root / lb.LEARNED).write_text("task_id,method,seed,cost_ratio\npendulum-v1,dac,15,0.4\n"
                                   "cartpole-v1,e2e,15,0.9\npendulum-swingup-v1,dac,15,9.0\n")
    (root / lb.PROVENANCE).write_text(json.dumps({lb.LEARNED: {
        "source": "by hand", "tasks": ["pendulum-v1", "cartpole-v1", "pendulum-swingup-v1"]},
        lb.REFERENCES: {"source": "elsewhere"}}))
    (suite / "summary.json").write_text(json.dumps({"pending_tasks": [], "quick": False,
                                                    "seed_list": [15, 16], "select": "best"}))
    (suite / "scores.csv").write_text("task,method,seed,cost_ratio\npendulum-swingup,dac,15,0.7\n"
                                      "pendulum-swingup,dac,16,0.8\npendulum-swingup,lhs,15,1.0\n"
                                      "cartpole,residual,15,0.6\n")
    lb.import_suite(suite, root)
    assert (root / lb.LEARNED).read_text() == (
        f"task_id,method,seed,cost_ratio\npendulum-v1,dac,15,0.4\n{swing},dac,15,0.7\n"
        f"{swing},dac,16,0.8\ncartpole-v1,residual,15,0.6\n")
    prov = lb.provenance(root)
    part = f"{lb.LEARNED} ({swing}, cartpole-v1)"
    assert sorted(prov) == sorted([lb.LEARNED, part, lb.REFERENCES])
    assert prov[lb.LEARNED] == {"source": "by hand", "tasks": ["pendulum-v1"]}
    assert prov[part]["tasks"] == [swing, "cartpole-v1"]
    assert prov[part]["seeds"] == [15, 16]
    (suite / "scores.csv").write_text("task,method,seed,cost_ratio\npendulum,e2e,15,0.3\n"
                                      "pendulum-swingup,dac,15,0.6\ncartpole,dac,15,0.5\n")
    lb.import_suite(suite, root)
    prov = lb.provenance(root)
    assert sorted(prov) == sorted([lb.LEARNED, lb.REFERENCES])
    assert prov[lb.LEARNED]["tasks"] == ["pendulum-v1", swing, "cartpole-v1"]
    assert prov[lb.REFERENCES] == {"source": "elsewhere"}
    # a partial entry that loses some of its tasks is named by the ones it keeps
    (suite / "scores.csv").write_text("task,method,seed,cost_ratio\npendulum-swingup,e2e,15,0.6\n"
                                      "cartpole,e2e,15,0.5\n")
    lb.import_suite(suite, root)
    (suite / "scores.csv").write_text("task,method,seed,cost_ratio\ncartpole,e2e,15,0.4\n")
    lb.import_suite(suite, root)
    assert sorted(lb.provenance(root)) == sorted([lb.LEARNED, f"{lb.LEARNED} ({swing})",
                                                  f"{lb.LEARNED} (cartpole-v1)", lb.REFERENCES])
    (suite / "scores.csv").write_text("task,method,seed,cost_ratio\npendulum,lhs,15,1.0\n")
    with pytest.raises(ValueError, match="no rows of dac, e2e, residual"):
        lb.import_suite(suite, root)


def _files_by_hand(task_id: str) -> tuple[dict[str, list[float]], float, float]:
    """Per method its per-seed costs on ``task_id``, the floor and the optimum, read from the
    committed files with csv and json alone (learned rows: cost / oracle x the oracle's cost)."""
    import csv

    root = lb.ROOT
    with open(root / "references.csv") as f:
        ref = next(r for r in csv.DictReader(f) if r["task_id"] == task_id)
    oracle = float(ref["oracle_cost"])
    costs: dict[str, list[float]] = {}
    with open(root / "learned.csv") as f:
        for r in csv.DictReader(f):
            if r["task_id"] == task_id:
                costs.setdefault(r["method"], []).append(float(r["cost_ratio"]) * oracle)
    base = json.loads((root / "baselines" / f"{task_id}.json").read_text())
    mean = {m: sum(c) / len(c) for m, c in base["evaluation"]["cost"].items()}
    for m in ("lhs", "oracle", "pd", "lqr"):
        costs[m] = [mean[m]] * 5
    with open(root / "optimum" / f"{task_id}.csv") as f:
        opt = [float(r["cost"]) for r in csv.DictReader(f)]
    floor = mean["lhs"] if mean["lhs"] <= mean["zero"] else mean["zero"]
    return costs, floor, sum(opt) / len(opt)


@pytest.mark.parametrize("task_id", ["pendulum-v1", "cartpole-v1", "arm2-reach-v1",
                                     "arm2-track-v1"])
def test_the_anchored_cells_are_recomputed_from_the_files(task_id):
    """Every method's anchored score and gap on a task with a committed optimum, recomputed
    from the data files by hand: per seed (floor - cost) / (floor - optimum) and cost /
    optimum - 1, then their IQM (the trimmed mean written out in reference_stats)."""
    import reference_stats as ref

    costs, floor, opt = _files_by_hand(task_id)
    table = lb.rows()
    est = lb.anchored_estimates(table, [task_id], lb.methods_of(table), reps=50)[task_id]
    assert est["anchors"].floor == pytest.approx(floor, rel=1e-12)
    assert est["anchors"].optimum == pytest.approx(opt, rel=1e-12)
    assert set(est["score"]) == set(costs) == {"dac", "e2e", "residual", "lhs", "oracle", "pd",
                                               "lqr"}
    for m, c in costs.items():
        score = ref.trimmed_mean([(floor - x) / (floor - opt) for x in c])
        gap = ref.trimmed_mean([x / opt - 1 for x in c])
        assert est["score"][m].point == pytest.approx(score, rel=1e-9, abs=1e-12), m
        assert est["gap"][m].point == pytest.approx(gap, rel=1e-9, abs=1e-12), m
        assert est["score"][m].lo <= est["score"][m].point <= est["score"][m].hi
    assert est["score"]["lhs"].point == pytest.approx(0.0, abs=1e-12) or floor < costs["lhs"][0]


def test_a_task_without_an_optimum_says_so_and_a_new_file_is_read(tmp_path, monkeypatch):
    """The table names the missing file in the task's row (no number), and an optimum file
    dropped into the optimum folder is in the next table."""
    from experiments import optimum, references

    def copy_but(module, attr: str, pattern: str, leave_out: str) -> Path:
        """The committed files ``pattern`` of folder ``module.attr`` but ``leave_out``, copied
        to a folder put in its place."""
        folder = tmp_path / getattr(module, attr).name
        folder.mkdir()
        for p in getattr(module, attr).glob(pattern):
            if p.name != leave_out:
                (folder / p.name).write_text(p.read_text())
        monkeypatch.setattr(module, attr, folder)
        return folder

    folder = copy_but(optimum, "OPTIMUM_DIR", "*.csv", "cartpole-hard-v1.csv")
    base = copy_but(references, "DATA_DIR", "*.json", "pendulum-swingup-hard-v1.json")
    text = lb.markdown(reps=50)
    row = next(x for x in text.splitlines() if x.startswith("| cartpole-hard-v1 |"))
    assert f"no optimum committed ({folder / 'cartpole-hard-v1.csv'})" in row
    swing = next(x for x in text.splitlines() if x.startswith("| pendulum-swingup-hard-v1 |"))
    assert f"no tuned references (the floor) committed ({base / 'pendulum-swingup-hard-v1.json'})" \
        in swing
    # a stand-in optimum for cartpole-hard on its 50 states: the tuned PD's own costs
    pd = json.loads((lb.ROOT / "baselines" / "cartpole-hard-v1.json").read_text())
    seeds, cost = pd["evaluation"]["seeds"], pd["evaluation"]["cost"]["pd"]
    (folder / "cartpole-hard-v1.csv").write_text("index,seed,cost\n" + "".join(
        f"{i},{s},{c!r}\n" for i, (s, c) in enumerate(zip(seeds, cost))))
    table = lb.rows()
    est = lb.anchored_estimates(table, ["cartpole-hard-v1"], ["pd"], reps=50)
    assert est["cartpole-hard-v1"]["score"]["pd"].point == pytest.approx(1.0)
    assert est["aggregate"]["tasks"] == ["cartpole-hard-v1"]
    row = next(x for x in lb.markdown(reps=50).splitlines()
               if x.startswith("| cartpole-hard-v1 |"))
    assert "no optimum" not in row and "| 1 [1, 1]<br>gap " in row
