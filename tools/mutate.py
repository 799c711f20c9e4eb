"""Mutation testing of the core with mutmut (``make mutate``; docs/mutation.md).

One mutmut pass per group of core modules, each in its own folder ``runs/mutate/<group>/``
with its own configuration: the group's files are mutated, and only the group's test files
are run (mutmut then runs, for each mutant, only those of them that call the mutated
function). The packages are copied whole into the pass's ``mutants/`` folder, so every import
resolves to the copy, never to the checkout or an installed version. mutmut keeps its results
there: a second call runs the mutants without a result and the survivors (new tests may kill
them), and mutmut itself forgets what edited functions or tests may change.

After the passes, ``runs/mutate/report.md`` lists, per module, how many mutants the tests
killed, and every survivor with its diff and, where it is equivalent to the original, the
reason written in ``tools/mutation_equivalent.toml``.

    python tools/mutate.py                     # every group, then the report
    python tools/mutate.py --groups stats fast # some groups, then the report of all
    python tools/mutate.py --sample 20         # 20 mutants of each module (a seeded draw)
    python tools/mutate.py --report-only
"""
from __future__ import annotations

import fnmatch
import json
import math
import os
import random
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import tyro

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "runs" / "mutate"
EQUIVALENT = ROOT / "tools" / "mutation_equivalent.toml"
#: the folders mutmut copies for the tests to import (and the leaderboard data they read)
PACKAGES = ("dacph", "envs", "agents", "experiments", "assets", "leaderboard")

#: group -> (the files it mutates, the pytest arguments that select its tests)
GROUPS: dict[str, tuple[list[str], list[str]]] = {
    "stats": (["experiments/stats.py"],
              ["tests/experiments/test_stats.py", "tests/experiments/test_stats_mutants.py"]),
    "fast": (["agents/sac/fast.py"],
             ["tests/agents/test_sac_fast_mutants.py",
              "tests/agents/test_sac.py::test_fast_update_matches_torchrl_sacloss",
              "tests/agents/test_sac.py::test_deterministic_action_matches_torchrl_and_respects_the_bounds",
              "tests/agents/test_sac.py::test_explore_is_uniform_first_then_samples_the_actor_within_bounds",
              "tests/agents/test_sac.py::test_actor_warmup_trains_the_critics_alone_first"]),
    "components": (["envs/components/*"],
                   ["tests/envs/test_components_mutants.py",
                    "tests/envs/test_disturbances.py", "tests/envs/test_excitation.py",
                    "tests/envs/test_gain_schedule.py", "tests/dacph/test_adaptive.py",
                    "tests/dacph/test_observer.py", "tests/dacph/test_shield.py",
                    "tests/envs/test_golden.py"]),
    "dacph": (["dacph/*"],
              ["tests/dacph/", "tests/envs/test_golden.py"]),  # with test_dacph_mutants.py
    "tasks": (["envs/tasks.py", "envs/registry.py"],
              ["tests/envs/test_task_costs.py", "tests/envs/test_golden.py",
               "tests/envs/test_registry.py"]),
    "evaluate": (["experiments/evaluate.py"],
                 ["tests/experiments/test_batched_eval.py", "tests/experiments/test_evaluate.py"]),
    # the scoring of outside methods: loading, the public contract, checks, budget, checkpoints,
    # and the anchored score
    "score": (["experiments/methods.py", "envs/public.py", "experiments/anchored.py"],
              ["tests/experiments/test_score.py", "tests/experiments/test_anchored.py",
               "tests/envs/test_public.py", "tests/experiments/test_suite.py"]),
}

#: mutmut's exit codes (mutmut.stats.status_by_exit_code), in the words of the report
STATUS = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests",
          36: "timeout", -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout",
          -11: "segfault", -9: "segfault", None: "not checked"}
CAUGHT = ("killed", "timeout", "segfault")


@dataclass
class Args:
    """Mutation testing of the core (docs/mutation.md)."""

    groups: list[str] = field(default_factory=lambda: list(GROUPS))
    """the groups to run, of: stats fast components dacph tasks evaluate score"""
    max_children: int = 2
    """mutants tested at once"""
    sample: int | None = None
    """test only this many mutants of each module (a seeded draw; the report says so)"""
    report_only: bool = False
    """write runs/mutate/report.md from the results there, run nothing"""


def _config(files: list[str], tests: list[str]) -> str:
    """The pass's pyproject.toml: mutmut's settings and the project's pytest settings."""
    q = lambda xs: "[" + ", ".join(json.dumps(x) for x in xs) + "]"  # noqa: E731
    pytest_opts = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]
    return "\n".join([
        "[tool.mutmut]",
        f"source_paths = {q(PACKAGES)}",
        f"only_mutate = {q(files)}",
        # one mutant per string literal (wrapped in XX); a case change says no more
        'disable_mutation_types = ["string.lower", "string.upper", "string.method.swap"]',
        f"pytest_add_cli_args_test_selection = {q(tests)}",
        "[tool.pytest.ini_options]",
        f"addopts = {json.dumps(pytest_opts['ini_options'].get('addopts', ''))}",
        "",
    ])


def _refresh_copies(work: Path, files: list[str]) -> None:
    """mutmut copies a file into mutants/ once; refresh the copies of the files it does not
    mutate, and copy the files added since (it re-creates the mutated ones itself when their
    source changes)."""
    mutants = work / "mutants"
    if not mutants.is_dir():  # the first pass: mutmut copies everything itself
        return
    for pkg in (*PACKAGES, "tests"):  # the tests too: mutmut copies them with the packages
        for src in (ROOT / pkg).rglob("*"):
            rel = src.relative_to(ROOT).as_posix()
            if not src.is_file() or "__pycache__" in rel or any(fnmatch.fnmatch(rel, f) for f in files):
                continue
            dst = mutants / rel
            if not dst.exists() or dst.read_bytes() != src.read_bytes():
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dst)


#: mutmut's own first step (the start of ``mutmut run``): copy the packages, write the mutants
GENERATE = """
from mutmut.__main__ import create_mutants, store_lines_covered_by_tests
from mutmut.configuration import config
from mutmut.mutation.trampoline import set_mutant_under_test
from mutmut.utils.file_utils import copy_also_copy_files, copy_src_dir, setup_source_paths
set_mutant_under_test("mutant_generation")
config().mutants_dir.mkdir(exist_ok=True)
copy_src_dir(); copy_also_copy_files(); setup_source_paths(); store_lines_covered_by_tests()
create_mutants(2)
"""


def _results(work: Path) -> dict[str, dict[str, int | None]]:
    """{module path: {mutant: mutmut's exit code, None where not run yet}}."""
    out = {}
    for meta in sorted((work / "mutants").rglob("*.py.meta")):
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        if codes:
            out[meta.relative_to(work / "mutants").as_posix().removesuffix(".meta")] = codes
    return out


def _sample(work: Path, k: int | None) -> set[str] | None:
    """The mutants of the pass's sample: ``k`` of each module, drawn with a seed of the module's
    name (the same draw on every call while the module's mutants stay the same); None: all."""
    if k is None:
        return None
    picked: set[str] = set()
    for module, codes in _results(work).items():
        names = sorted(codes)
        picked |= set(random.Random(module).sample(names, min(k, len(names))))
    return picked


def _prepare(name: str) -> Path:
    files, tests = GROUPS[name]
    work = OUT / name
    work.mkdir(parents=True, exist_ok=True)
    (work / "pyproject.toml").write_text(_config(files, tests))
    for link in (*PACKAGES, "tests"):
        if not (work / link).is_symlink():
            (work / link).symlink_to(ROOT / link)
    _refresh_copies(work, files)
    return work


def run_group(name: str, max_children: int, sample: int | None) -> float:
    """One mutmut pass; returns its wall time (s), also kept in the pass's folder."""
    files, tests = GROUPS[name]
    work = _prepare(name)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # the copy, not the checkout
    mutmut = Path(sys.executable).parent / "mutmut"
    print(f"== {name}: mutating {' '.join(files)}; tests {' '.join(tests)}", flush=True)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", GENERATE], cwd=work, env=env, check=True,
                   stdout=subprocess.DEVNULL)
    picked = _sample(work, sample)
    (work / "sample.json").write_text(json.dumps(sorted(picked) if picked is not None else None))
    log_text, todo, rc = "", [], 0
    for _ in range(3):  # mutmut forgets the results that edited tests may change: run those again
        # what has no result yet, and the survivors (new tests may kill them); the rest stands
        todo = sorted(m for codes in _results(work).values() for m, c in codes.items()
                      if (picked is None or m in picked) and STATUS.get(c, "suspicious") not in CAUGHT
                      and (c is None or not log_text))
        if not todo:
            break
        proc = subprocess.run([str(mutmut), "run", "--max-children", str(max_children), *todo],
                              cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
        log_text += proc.stdout
        (work / "mutmut.log").write_text(log_text)
        rc = proc.returncode
        if rc != 0:
            break
    wall = time.perf_counter() - start
    if not log_text:
        print("   every mutant has been caught", flush=True)
        return wall
    tail = log_text.replace("\r", "\n").strip().splitlines()[-3:]
    print("\n".join(tail), f"\n   {wall:.0f} s (exit {rc})", flush=True)
    calls = json.loads((work / "wall.json").read_text())["calls"] if (work / "wall.json").exists() else []
    calls.append({"wall_s": round(wall, 1), "exit": rc})
    (work / "wall.json").write_text(json.dumps({"calls": calls}))
    if rc != 0:
        raise SystemExit(f"mutmut failed in {work} (exit {rc}); see {work / 'mutmut.log'}")
    return wall


def _diff(work: Path, mutant: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([str(Path(sys.executable).parent / "mutmut"), "show", mutant], cwd=work,
                         env=env, capture_output=True, text=True).stdout
    return "\n".join(line for line in out.splitlines() if line[:1] in "+-" and line[:3] not in ("---", "+++"))


def _reason(mutant: str, reasons: dict[str, str]) -> str | None:
    for pattern, why in reasons.items():
        if fnmatch.fnmatchcase(mutant, pattern):
            return why
    return None


def report() -> Path:
    """runs/mutate/report.md from every pass's results (a pass run with ``--sample``: its
    sample only)."""
    reasons = tomllib.loads(EQUIVALENT.read_text()).get("equivalent", {}) if EQUIVALENT.exists() else {}
    rows, survivors = [], []
    for name in GROUPS:
        work = OUT / name
        if not (work / "mutants").is_dir():
            rows.append(f"| ({name}: not run) | | | | | | | | |")
            continue
        calls = json.loads((work / "wall.json").read_text())["calls"] if (work / "wall.json").exists() else []
        wall = sum(c["wall_s"] for c in calls) if calls else math.nan
        picked = json.loads((work / "sample.json").read_text()) if (work / "sample.json").exists() else None
        for module, codes in _results(work).items():
            total = len(codes)
            if picked is not None:
                codes = {k: v for k, v in codes.items() if k in set(picked)}
            status = {k: STATUS.get(v, "suspicious") for k, v in codes.items()}
            checked = {k: s for k, s in status.items() if s != "not checked"}
            caught = sum(s in CAUGHT for s in checked.values())
            left = sorted(k for k, s in checked.items() if s not in CAUGHT)
            equiv = [k for k in left if _reason(k, reasons)]
            n = len(checked)
            rate = f"{100 * caught / n:.1f} %" if n else "-"
            rate_eq = f"{100 * caught / (n - len(equiv)):.1f} %" if n > len(equiv) else "-"
            rows.append(f"| {module} | {name}, {wall:.0f} s in {len(calls)} calls | {total} | {n} | {caught} "
                        f"| {len(left) - len(equiv)} | {len(equiv)} | {rate} | {rate_eq} |")
            survivors += [(k, checked[k], _reason(k, reasons), work) for k in left]
    lines = ["# Mutation testing of the core", "",
             "Written by `make mutate` (tools/mutate.py; docs/mutation.md). Tested: the mutants "
             "run (all, or the pass's seeded sample). Caught: killed by a test, or a timeout. "
             "Rate: caught / tested; without equivalents: caught / (tested - equivalent).", "",
             "| module | pass, wall time | mutants | tested | caught | survived | equivalent "
             "| rate | without equivalents |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |", *rows, "",
             "## Survivors", ""]
    for k, s, why, work in survivors:
        lines += [f"### {k} ({s})", "", f"Equivalent: {why}" if why else "**No reason written.**",
                  "", "```diff", _diff(work, k), "```", ""]
    path = OUT / "report.md"
    OUT.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    return path


def main() -> None:
    args = tyro.cli(Args)
    unknown = sorted(set(args.groups) - set(GROUPS))
    if unknown:
        raise SystemExit(f"unknown group(s) {unknown}; accepted: {list(GROUPS)}")
    if not args.report_only:
        for name in args.groups:
            run_group(name, args.max_children, args.sample)
    print(f"report: {report()}")


if __name__ == "__main__":
    main()
