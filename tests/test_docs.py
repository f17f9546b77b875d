"""Every code block of the README and docs/ says what it is, and is checked for it.

``sh`` blocks: each command exists and parses (`bench` with the real parser, `make` with
the Makefile's targets, `apt-get install` with a package the project names); they are
not run, since most take minutes. ``sh not-runnable-here`` blocks need another machine
(a Ray cluster). ``python`` blocks run; ``python from=PATH`` (or ``toml from=PATH``)
blocks quote PATH, and each of their lines is checked to be in it. ``toml`` blocks parse.
``text`` blocks are file trees and transcripts.
"""

import re
import shlex
import tomllib

import pytest

from bench.cli import build_parser
from bench.data.spec import load_spec, spec_names
from bench.paths import PRESETS
from tests.helpers import REPO
from tests.test_workflows import apt_packages, make_targets

PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```$", re.M | re.S)
KINDS = ("sh", "sh not-runnable-here", "python", "toml", "text")


def blocks():
    for page in PAGES:
        for match in FENCE.finditer(page.read_text()):
            line = page.read_text()[:match.start()].count("\n") + 1
            yield pytest.param(match.group(1).strip(), match.group(2),
                               id=f"{page.relative_to(REPO)}:{line}")


def _code(line: str) -> str:
    """A line without its trailing comment (two spaces and a #, as the docs write it)."""
    return re.split(r"\s+#\s", line, maxsplit=1)[0].strip() if " #" in line else line.strip()


def _packages_named() -> set[str]:
    names = apt_packages()
    for name in spec_names():
        names |= {p.package for p in load_spec(name).packages}
    return names


def _check_command(line: str) -> None:
    words = shlex.split(line.split(">>")[0])
    if words[0] == "make":
        assert set(words[1:]) <= make_targets(), line
    elif words[:3] == ["apt-get", "install", "-y"]:
        assert set(words[3:]) <= _packages_named(), line
    elif words[0] in ("bench", ".venv/bin/bench"):
        args = build_parser().parse_args(words[1:])  # exits (fails) on a bad flag
        if args.command == "sweep":
            assert args.preset in PRESETS, line
        if getattr(args, "dataset", None) and args.command == "render":
            load_spec(args.dataset)
    else:
        raise AssertionError(f"not a command the project has: {line!r}")


def _check_quote(body: str, path: str) -> None:
    source = {" ".join(line.split()) for line in (REPO / path).read_text().splitlines()}
    for line in body.splitlines():
        code = " ".join(_code(line).split())
        if code and code != "...":
            assert any(code in kept for kept in source), f"not in {path}: {line.strip()!r}"


@pytest.mark.parametrize("info, body", list(blocks()))
def test_every_code_block_is_checked_for_what_it_says_it_is(info, body):
    kind, _, quoted = info.partition(" from=")
    assert kind in KINDS, f"a code block needs one of {KINDS} (or 'python from=PATH')"
    if quoted:
        _check_quote(body, quoted)
    elif kind == "sh":
        for line in body.splitlines():
            if _code(line):
                _check_command(_code(line))
    elif kind == "python":
        exec(compile(body, "<docs>", "exec"), {})
    elif kind == "toml":
        tomllib.loads(body)
