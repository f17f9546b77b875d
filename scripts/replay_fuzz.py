"""Replay the broken cases of a fuzz report (../shared/reliability/fuzz-cases.md) that
need nothing but their command, their input files and the fixture's sweep file: each in
a fresh folder with an empty cache and store, as the fuzz ran them. A case keeps the
promise when it exits 2 with one line on stderr (one per command of a ";" chain) and
writes nothing, or when a chain of commands ends with exit 0 (valid input that now
works; read its line). Cases that need the fuzz harness (its instrumented plugin, fake
servers, signals, mutated records) are listed with the test files that name them.

    python scripts/replay_fuzz.py [FUZZ_CASES.md] [--only N,N,...]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CASES = REPO.parent / "shared" / "reliability" / "fuzz-cases.md"
SECONDS = 300

# The fixture's sweep file as the report describes it (regression and Mean Teacher at 50%,
# car, the smoke profile, 3 seeds), for the cases that name fx.toml without giving it.
FIXTURE = """about = "fuzz fixture"

[[grid]]
method = ["regression", "mean_teacher"]
labels = [50]
category = ["car"]
profile = ["smoke"]
seeds = {"50" = 3}
"""

HARNESS_NEEDS = (("extra environment", "the fuzz's instrumented plugin or environment"),
                 ("signals sent", "signals at set moments"))
FIXTURE_PATHS = ("recs", "case2", "ro/", "$FUZZ", "rep/data", "127.0.0.1")
FIXTURE_REPORTS = ("bench index --out rep", "bench index --out ro")  # the fixture's reports


@dataclass
class Case:
    number: int
    kind: str
    title: str
    command: str = ""
    inputs: dict[str, str] = field(default_factory=dict)
    needs: str = ""


def parse(text: str) -> list[Case]:
    cases: list[Case] = []
    lines = text.splitlines()
    index = 0
    while index < len(lines):
        line = lines[index]
        header = re.match(r"#### case (\d+) \[([\w-]+)\] (.*)", line)
        if header:
            cases.append(Case(int(header[1]), header[2], header[3]))
        elif cases and line.startswith("- command: `"):
            cases[-1].command = line[len("- command: `"):].rstrip("`")
        elif cases and (name := re.match(r"- input `(.+)`:$", line)):
            start = lines.index("```", index) + 1
            end = lines.index("```", start)
            cases[-1].inputs[name[1]] = "\n".join(lines[start:end]) + "\n"
            index = end
        elif cases:
            for key, need in HARNESS_NEEDS:
                if line.startswith(f"- {key}:"):
                    cases[-1].needs = need
        index += 1
    for case in cases:
        if not case.needs and (any(p in case.command for p in FIXTURE_PATHS)
                               or case.command.startswith(FIXTURE_REPORTS)):
            case.needs = "the fixture's run records or a fake server"
        if not case.needs and not case.command.startswith(("bench ", "bash -c")):
            case.needs = "a command of its own"
    return cases


def named_in_tests(root: Path = REPO / "tests") -> dict[int, set[str]]:
    """Case number -> the test files that name it ("fuzz case 415", "(350, 402)",
    "cases 906-912") in their comments, keys or docstrings."""
    named: dict[int, set[str]] = {}
    for path in root.rglob("*.py"):
        for line in path.read_text().splitlines():
            if not re.search(r"fuzz|cases? \d{3}|\(\d{3}", line):
                continue
            for low, high in re.findall(r"(?<![\d.])(\d{3})(?:-(\d{3}))?(?![\d.])", line):
                for number in range(int(low), int(high or low) + 1):
                    named.setdefault(number, set()).add(str(path.relative_to(REPO)))
    return named


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in folder.rglob("*") if p.is_file()}


def replay(case: Case, root: Path) -> dict:
    folder = root / f"case{case.number}"
    folder.mkdir()
    inputs = dict(case.inputs)
    if "fx.toml" in case.command and "fx.toml" not in inputs:
        inputs["fx.toml"] = FIXTURE
    for name, text in inputs.items():
        (folder / name).write_text(text)
    before = _snapshot(folder)
    env = {**os.environ, "PATH": f"{REPO / '.venv' / 'bin'}:{os.environ['PATH']}",
           "MLFLOW_TRACKING_URI": f"sqlite:///{folder / 'm.db'}",
           "VIEWBENCH_CACHE": str(folder / "cache")}
    try:
        done = subprocess.run(["bash", "-c", case.command], cwd=folder, env=env,
                              capture_output=True, text=True, timeout=SECONDS)
        code, err = done.returncode, done.stderr
    except subprocess.TimeoutExpired as stopped:
        code, err = "timeout", (stopped.stderr or b"").decode(errors="replace")
    after = _snapshot(folder)
    written = sorted(p for p, stamp in after.items() if before.get(p) != stamp)
    lines = [line for line in err.splitlines() if line.strip()]
    commands = case.command.count(" ; ") + 1  # each of a ";" chain says its own line
    refused = code == 2 and len(lines) == commands and not written
    return {"case": case.number, "kind": case.kind, "title": case.title, "exit": code,
            "lines": len(lines), "last": lines[-1] if lines else "", "written": written,
            "outcome": "refused" if refused else "ran" if code == 0 else "BROKEN"}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="?", type=Path, default=DEFAULT_CASES)
    parser.add_argument("--only", default="", help="comma-separated case numbers")
    args = parser.parse_args(argv)
    cases = parse(args.cases.read_text())
    if args.only:
        wanted = {int(n) for n in args.only.split(",")}
        cases = [c for c in cases if c.number in wanted]
    outcomes = {"refused": 0, "ran": 0, "BROKEN": 0, "needs the harness": 0}
    named = named_in_tests()
    with tempfile.TemporaryDirectory(prefix="replay-") as root:
        for case in cases:
            if case.needs:
                outcomes["needs the harness"] += 1
                tests = ", ".join(sorted(named.get(case.number, ()))) or "no test names it"
                print(f"case {case.number} [{case.kind}] {case.title}: not replayed, needs "
                      f"{case.needs}; tested in {tests}")
                continue
            result = replay(case, Path(root))
            outcomes[result["outcome"]] += 1
            written = f"; wrote {', '.join(result['written'][:4])}" if result["written"] else ""
            print(f"case {case.number} [{case.kind}] {case.title}: {result['outcome']} "
                  f"(exit {result['exit']}, {result['lines']} lines{written}): "
                  f"{result['last'][:160]}", flush=True)
    print(", ".join(f"{count} {name}" for name, count in outcomes.items()))
    return 1 if outcomes["BROKEN"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
