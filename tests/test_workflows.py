"""The CI workflows cannot run here: every command they run must exist and parse."""

import re
import shlex
from pathlib import Path

import pytest
import yaml

from bench.cli import build_parser
from bench.paths import PRESETS
from tests.helpers import REPO

WORKFLOWS = sorted((REPO / ".github" / "workflows").glob("*.yml"))
INPUT = re.compile(r"\$\{\{\s*inputs\.(\w+)\s*\}\}")


def make_targets() -> set[str]:
    text = (REPO / "Makefile").read_text()
    return {m.group(1) for m in re.finditer(r"(?m)^([\w-]+):", text)}


def apt_packages() -> set[str]:
    text = (REPO / "scripts" / "setup.sh").read_text()
    return set(re.search(r'APT_PACKAGES="([^"]+)"', text).group(1).split())


VARIABLE = re.compile(r"\$\{?(\w+)\}?")


def commands(workflow: dict) -> list[str]:
    """Every line of every `run:` step, with each input passed through the step's env
    (VAR: ${{ inputs.X }}) as X's default. An input pasted into the script itself is
    refused: a value with a quote or a semicolon would run as shell code."""
    triggers = workflow.get(True) or workflow.get("on") or {}  # YAML reads `on` as True
    dispatch = (triggers.get("workflow_dispatch") or {}) if isinstance(triggers, dict) else {}
    defaults = {name: str(spec["default"]) for name, spec in
                (dispatch.get("inputs") or {}).items()}
    lines = []
    for job in workflow["jobs"].values():
        for step in job["steps"]:
            env = {key: INPUT.sub(lambda m: defaults[m.group(1)], str(value))
                   for key, value in (step.get("env") or {}).items()}
            for line in step.get("run", "").splitlines():
                assert "${{" not in line, f"an expression pasted into a script: {line!r}"
                if line.strip():
                    lines.append(VARIABLE.sub(lambda m, env=env: env.get(m.group(1), m.group(0)),
                                              line.strip()))
    return lines


def test_there_is_a_test_workflow_and_a_sweep_workflow():
    assert {path.name for path in WORKFLOWS} == {"ci.yml", "sweep.yml"}


@pytest.mark.parametrize("path", WORKFLOWS, ids=[p.name for p in WORKFLOWS])
def test_every_command_a_workflow_runs_exists_and_parses(path: Path):
    workflow = yaml.safe_load(path.read_text())
    found = commands(workflow)
    assert found, "a workflow that runs nothing"
    sweeps = set()
    for line in found:
        words = shlex.split(line.split(">>")[0])
        if words[0] == "make":
            assert set(words[1:]) <= make_targets(), line
        elif words[:2] == ["sudo", "apt-get"]:
            if "install" in words:  # exactly the libraries the set-up script installs
                assert {w for w in words[3:] if not w.startswith("-")} == apt_packages()
        elif words[0] == ".venv/bin/bench":
            args = build_parser().parse_args(words[1:])  # exits (fails) on a bad flag
            if args.command == "sweep":
                assert args.preset in PRESETS, line
                sweeps.add(args.name or args.preset)
            if args.command == "report":  # reports a sweep the workflow ran
                assert args.sweep in sweeps, line
        else:
            raise AssertionError(f"{path.name}: unknown command {line!r}")
    assert "make test" in found or "make setup" in found


def test_ci_and_its_workflow_run_every_test_and_make_test_leaves_out_only_the_slow_ones():
    assert (REPO / ".ci" / "run").read_text().strip().splitlines()[-1] == "make test-all"
    workflow = yaml.safe_load((REPO / ".github" / "workflows" / "ci.yml").read_text())
    assert "make test-all" in commands(workflow)
    recipes = dict(re.findall(r"(?m)^([\w-]+): setup\n\t(.+)$", (REPO / "Makefile").read_text()))
    assert recipes["test"] == '$(PYTEST) -m "not slow"'
    assert recipes["test-all"].startswith("$(PYTEST)") and " -m " not in recipes["test-all"]
