"""Task versions: every registered task is ``name-vN``, the bare name meaning its latest version.

A task's version changes whenever a change moves its published numbers: its dynamics (design
keywords, the MJCF asset, friction), its evaluation cost (weights, fall handling), its
evaluation or validation states, its training budget or its SAC settings (docs/versions.md).
``experiments.versions`` computes a fingerprint of each of those and
``tests/envs/test_versions.py`` compares it with the committed table ``envs/task_versions.json``:
a definition that changes under the same version fails there, with what to do.

A version that is replaced is *retired*: it stays listed in ``RETIRED`` with the commit that last
produced its results, so a number published for it can still be reproduced (check that commit
out) and is never mistaken for the current version's.
"""
from __future__ import annotations

import re
from typing import Any, Mapping

#: retired task versions: ``"name-vN"`` -> the commit (40 hex digits) that last produced its
#: results and a line on why it was replaced.
RETIRED: dict[str, dict[str, str]] = {
    "pendulum-swingup-v1": {
        "commit": "cd9c3ce3b8789d18aec30cc05012adc17409bbb6",
        "reason": "a new known-plant optimum, which also swings the pole up the other way "
                  "round; the anchored scores moved, the definition did not"},
}

_VERSIONED = re.compile(r"^(?P<name>.+)-v(?P<version>\d+)$")


def split(task_id: str) -> tuple[str, int | None]:
    """``"pendulum-v1"`` -> ("pendulum", 1); a bare name -> (name, None)."""
    m = _VERSIONED.match(task_id)
    return (m["name"], int(m["version"])) if m else (task_id, None)


def resolve(name: Any, tasks: Mapping[str, Any],
            retired: Mapping[str, Mapping[str, str]] | None = None) -> str:
    """The registry name (a key of ``tasks``, whose values have ``version``) that ``name``
    means: a bare name is its latest version; ``name-vN`` must be the registered version.
    Raises ValueError naming the known tasks for an unknown name, and the commit to check out
    for a retired version (``retired``: default ``RETIRED``)."""
    retired = RETIRED if retired is None else retired
    known = (", ".join(tasks) + " (or as versioned ids: "
             + ", ".join(f"{tasks[k].name}-v{tasks[k].version}" for k in tasks) + ")")
    if not isinstance(name, str):
        raise ValueError(f"unknown task {name!r}; known tasks: {known}")
    if name in tasks:
        return name
    base, version = split(name)
    if base in tasks and version == tasks[base].version:
        return base
    if name in retired:
        r = retired[name]
        current = (f"; the current version is {base}-v{tasks[base].version}"
                   if base in tasks else "")
        raise ValueError(f"task {name} is retired ({r.get('reason', 'replaced')}): its results "
                         f"were last produced by commit {r['commit']}; check that commit out to "
                         f"reproduce them{current}")
    if version is not None and base in tasks:
        raise ValueError(f"task {base} has no version {version}: its current version is "
                         f"{base}-v{tasks[base].version} (retired versions: "
                         f"{', '.join(k for k in retired if split(k)[0] == base) or 'none'})")
    raise ValueError(f"unknown task {name!r}; known tasks: {known}")
