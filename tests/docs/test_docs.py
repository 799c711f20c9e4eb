"""The documentation describes the software as it is: every ``dacph`` command shown in README.md
and docs/*.md parses with the CLI's own parser (its verb and flags exist; nothing runs), and
the code, the tests, the README and the docs name no round of work, issue number or sentence
about what the software did before a change (that belongs in docs/log.md and CHANGELOG.md).
This file is checked like every other: the phrases it looks for are spelled in parts."""
from __future__ import annotations

import functools
import re
import shlex
from pathlib import Path

import pytest
import tyro

from experiments import cli

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
#: verbs that the docs may show before the CLI has them (the coordinator's merge brings them);
#: a command of such a verb is parsed once the verb exists and skipped until then
PENDING_VERBS = {"score"}
#: the only places that may tell the project's history
HISTORY_PAGES = {ROOT / "docs" / "log.md", ROOT / "CHANGELOG.md"}


def _fenced_lines(text: str) -> list[str]:
    """The lines of the fenced code blocks, a line continued by a backslash joined."""
    out, inside, buf = [], False, ""
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            inside = not inside
            continue
        if inside:
            buf += line.rstrip()
            if buf.endswith("\\"):
                buf = buf[:-1] + " "
                continue
            out.append(buf)
            buf = ""
    return out


_INLINE = re.compile(r"`((?:\.venv/bin/)?dacph [^`]+)`")
_FENCED = re.compile(r"(?:^\s*(?:\$\s+)?|&&\s*|;\s*)"
                     r"((?:\.venv/bin/)?dacph\s+[a-z][\w-]*(?:\s.*)?)$")


def commands(text: str) -> list[str]:
    """Every ``dacph VERB ...`` command line of a markdown text: in code blocks (after a shell
    prompt, ``&&`` or the like; a ``#`` comment dropped) and in inline code spans."""
    found = []
    for line in _fenced_lines(text):
        m = _FENCED.search(line)
        if m:
            found.append(m.group(1))
    found += [m.group(1) for m in _INLINE.finditer(text)]
    return [c for c in found if not c.startswith("dacph/")]


def _argv(command: str) -> list[str]:
    words = shlex.split(command, comments=True)
    return words[1:]


def _stub(fn):
    @functools.wraps(fn)
    def parsed(*args, **kwargs):
        return None
    return parsed


#: the CLI's verbs with the functions replaced by stubs of the same signature: tyro parses the
#: flags against them and calls the stub, so nothing runs; dataclass verbs are only built
VERBS = {k: (v if isinstance(v, type) else _stub(v)) for k, v in cli.VERBS.items()}

CASES = [(path.relative_to(ROOT).as_posix(), c) for path in DOCS
         for c in dict.fromkeys(commands(path.read_text()))]


def test_the_docs_show_commands_of_every_main_verb():
    shown = {_argv(c)[0] for _, c in CASES if _argv(c)}
    assert {"list", "train", "eval", "compare", "suite", "generalize", "hypotheses", "paper",
            "view"} <= shown, shown


@pytest.mark.parametrize("where, command", CASES, ids=[f"{w}: {c}"[:90] for w, c in CASES])
def test_a_documented_command_parses(where, command, capsys):
    argv = cli.merge_repeated(_argv(command))
    assert argv, f"{where}: {command!r} names no verb"
    if argv[0] in PENDING_VERBS and argv[0] not in cli.VERBS:
        pytest.skip(f"{argv[0]} is not a verb of this checkout yet")
    if any(a in ("--help", "-h") for a in argv):
        pytest.skip("--help exits by design")
    if len(argv) == 1 and argv[0] in cli.VERBS:
        return  # prose naming a verb (`dacph eval` refuses ...): the verb exists
    try:
        tyro.extras.subcommand_cli_from_dict(VERBS, args=argv, prog="dacph")
    except SystemExit as e:
        pytest.fail(f"{where}: `{command}` does not parse (exit {e.code}): "
                    f"{capsys.readouterr().err.strip()[-400:]}")


def test_the_extractor_finds_commands_and_the_parser_refuses_a_bad_flag(capsys):
    text = "Run `dacph list`.\n\n```bash\nmake x && dacph train --seed 1  # one run\n```\n"
    assert commands(text) == ["dacph train --seed 1  # one run", "dacph list"]
    with pytest.raises(SystemExit):
        tyro.extras.subcommand_cli_from_dict(VERBS, args=["train", "--no-such-flag", "1"],
                                             prog="dacph")


# --------------------------------------------------------------------------- no history
#: a numbered round of work, an issue reference, the missing design document, or a sentence
#: about what the software did before a change
_ROUND, _DOC, _HASH = "ses" + "sion", "DES" + "IGN", "#"  # in parts: this file is checked too
HISTORY = re.compile(
    rf"\b[Ss]{_ROUND[1:]}s? \d+|(?<![&\w/]){_HASH}\d+\b|\b[Ii]ssue {_HASH}?\d+"
    rf"|\b{_DOC}(?:\.md)? ?\d|{_DOC}\.md"
    rf"|\b(?:until|since|before|after) (?:this|the last|that) (?:change|{_ROUND}|round)"
    rf"|\bthis {_ROUND}\b|\blast {_ROUND}\b|\bin {_ROUND}\b")


def _product_files() -> list[Path]:
    skip = {".venv", ".git", "site", "runs", "__pycache__", "node_modules"}
    files = [p for ext in ("*.py", "*.md") for p in ROOT.rglob(ext)
             if not skip & set(p.relative_to(ROOT).parts)]
    return sorted(p for p in files if p not in HISTORY_PAGES)


def history_phrases(text: str) -> list[tuple[int, str]]:
    return [(n, m.group(0)) for n, line in enumerate(text.splitlines(), 1)
            for m in HISTORY.finditer(line)]


def test_the_product_tells_no_history():
    hits = [f"{p.relative_to(ROOT)}:{n}: {s!r}" for p in _product_files()
            for n, s in history_phrases(p.read_text())]
    assert not hits, "history outside docs/log.md and CHANGELOG.md:\n" + "\n".join(hits)


@pytest.mark.parametrize("line", [
    f"measured in {_ROUND} 19", f"see {_HASH}10", "iss" + "ue 12's target", f"({_DOC} 3.4)",
    f"{_DOC}.md section 6", "until " + "this change the env", f"Since the last {_ROUND}"])
def test_a_history_phrase_is_found(line):
    assert history_phrases(line)


@pytest.mark.parametrize("line", [
    "| `reward` | state \\| port |", "&#124;", "the design (docs/design.md#methods)",
    "seeds 15-19", "HEAD:6379", "a test checks it"])
def test_a_present_tense_line_is_not_flagged(line):
    assert not history_phrases(line)


# --------------------------------------------------------------------------- code -> docs
_DOC_REF = re.compile(r"\bdocs/([\w/-]+\.md)#([\w-]+)")


def _anchors(page: Path) -> set[str]:
    """A page's explicit ``{#id}`` anchors and the slugs of its headings (mkdocs' toc)."""
    text = page.read_text()
    ids = set(re.findall(r"\{#([\w-]+)\}", text))
    for title in re.findall(r"^#+ (.+?)\s*(?:\{#[\w-]+\})?$", text, flags=re.M):
        ids.add(re.sub(r"[\s]+", "-", re.sub(r"[^\w\s-]", "", title).strip().lower()))
    return ids


def test_every_reference_from_the_code_to_the_docs_points_to_a_section():
    refs = [(p.relative_to(ROOT), page, anchor) for p in _product_files() if p.suffix == ".py"
            for page, anchor in _DOC_REF.findall(p.read_text())]
    assert refs, "the code cites docs/design.md"
    missing = [f"{p}: docs/{page}#{anchor}" for p, page, anchor in refs
               if not (ROOT / "docs" / page).exists()
               or anchor not in _anchors(ROOT / "docs" / page)]
    assert not missing, "references to missing docs sections:\n" + "\n".join(missing)
