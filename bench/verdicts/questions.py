"""What a sweep file says its report answers: its about line and its declared questions
(a sweep file's grids are bench/sweep/files.py's)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from bench.errors import ConfigError
from bench.paths import sweep_file
from bench.verdicts.rule import Question

# the top-level keys of a sweep file; paper_labels: the paper's label percent whose
# Tables 1-2 the report sets its verdicts beside (bench/verdicts/paper_check.py)
SWEEP_KEYS = ("about", "grid", "question", "paper_labels")
# paper_labels = "same": each contrast beside the paper at its own label percent
SAME_LABELS = "same"


def read_sweep_file(preset: str) -> tuple[Path, dict]:
    """A sweep file's path and its tables, read and checked for unknown keys."""
    path = sweep_file(preset)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"{path}: not a readable sweep file ({error})") from None
    unknown = set(data) - set(SWEEP_KEYS)
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}; a sweep file "
                          f"has {', '.join(SWEEP_KEYS)}")
    return path, data


def declared_questions(preset: str) -> list[Question]:
    """The sweep file's declared questions; [] where it declares none."""
    path, data = read_sweep_file(preset)
    questions = [Question.from_dict(q, str(path)) for q in data.get("question", [])]
    names = [q.name for q in questions]
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise ConfigError(f"{path}: two questions are named {twice[0]!r}; a verdict names "
                          "its question")
    if not isinstance(data.get("about", ""), str):
        raise ConfigError(f"{path}: about is a string, got {data['about']!r}")
    return questions


def sweep_about(preset: str) -> str:
    """The sweep file's about line ("" where it has none)."""
    return str(read_sweep_file(preset)[1].get("about", ""))


def paper_labels(preset: str) -> float | str | None:
    """The paper's label percent the sweep file sets its verdicts beside: a percent, or
    SAME_LABELS (each contrast beside the paper's number at its own percent, for a set at
    the paper's model counts); None where it names none or the file is gone."""
    try:
        path, data = read_sweep_file(preset)
    except ConfigError:
        return None
    if "paper_labels" not in data:
        return None
    from bench.verdicts.paper_numbers import TABLE1

    value, published = data["paper_labels"], sorted({labels for _, labels in TABLE1})
    if value == SAME_LABELS:
        return SAME_LABELS
    if isinstance(value, bool) or value not in published:
        raise ConfigError(f"{path}: paper_labels is one of the paper's label percents "
                          f"({', '.join(map(str, published))}) or {SAME_LABELS!r}, "
                          f"got {value!r}")
    return float(value)
