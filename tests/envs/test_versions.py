"""Task versions: every task's definition against its committed fingerprint, and the names."""
import json

import pytest

import envs
from envs.versions import RETIRED, resolve
from experiments import versions


@pytest.mark.parametrize("name", list(envs.TASKS))
def test_a_definition_changes_only_with_a_version_bump(name):
    """A change of a task's design, MJCF asset, plant, cost, states, budget or SAC moves its
    published numbers: it needs a new version (the message says what changed and what to do)."""
    problem = versions.check(name)
    assert problem is None, problem


def test_a_changed_definition_is_named_with_what_to_do(tmp_path):
    table = versions.committed_table()
    spec = envs.TASKS["arm2-reach"]
    entry = table[spec.id]
    table[spec.id] = {"fingerprint": "0" * 16, "parts": {**entry["parts"], "cost": "0" * 16}}
    msg = versions.check("arm2-reach", table)
    assert "arm2-reach-v1's definition changed without a version bump (changed: cost;" in msg
    assert "version=2" in msg and "RETIRED" in msg and "--write" in msg
    del table[spec.id]
    assert "has no committed fingerprint" in versions.check("arm2-reach", table)


def test_the_table_lists_exactly_the_registered_versions():
    assert set(versions.committed_table()) == {s.id for s in envs.TASKS.values()} | set(RETIRED)
    assert json.loads(versions.TABLE.read_text())  # committed and readable


def test_writing_the_table_keeps_the_retired_versions_fingerprints(tmp_path, monkeypatch, capsys):
    """``python -m experiments.versions --write`` records every registered version's
    fingerprint now and keeps the committed entry of every retired version as it was."""
    table = tmp_path / "task_versions.json"
    committed = versions.committed_table()
    stale = {**committed, "pendulum-v1": {"fingerprint": "0" * 16, "parts": {}}}
    table.write_text(json.dumps(stale))
    monkeypatch.setattr(versions, "TABLE", table)
    assert versions.main(["--write"]) == 0
    written = json.loads(table.read_text())
    assert written == committed  # pendulum-v1's stale entry replaced by its fingerprint now
    assert set(RETIRED) and set(RETIRED) <= set(written)
    assert "task versions" in capsys.readouterr().out


def test_ids_are_versioned_and_the_bare_name_is_the_latest():
    for name, spec in envs.TASKS.items():
        assert spec.id == f"{name}-v{spec.version}"
        assert envs.get_task(spec.id) is spec and envs.get_task(name) is spec
        assert envs.TASKS[name].env_id.endswith("-v1")
    with pytest.raises(ValueError, match="task pendulum has no version 7: its current version "
                                         "is pendulum-v1"):
        envs.get_task("pendulum-v7")
    with pytest.raises(ValueError, match="unknown task 'hopper-v1'; known tasks: pendulum,"):
        envs.get_task("hopper-v1")


def test_a_retired_version_names_the_commit_of_its_results():
    retired = {"pendulum-v0": {"commit": "8a514d3" + "0" * 33,
                               "reason": "the boundary cost changed"}}
    with pytest.raises(ValueError, match=r"task pendulum-v0 is retired \(the boundary cost "
                                         r"changed\): its results were last produced by commit "
                                         r"8a514d30+; check that commit out .*the current "
                                         r"version is pendulum-v1"):
        resolve("pendulum-v0", envs.TASKS, retired)
    assert resolve("pendulum-v1", envs.TASKS, retired) == "pendulum"
    for task_id, r in RETIRED.items():  # every retired version names a full commit
        assert len(r["commit"]) == 40 and int(r["commit"], 16) >= 0, task_id
