"""Every metric is declared once, in bench/metrics.py, and spelled nowhere else."""

import re

from bench import metrics
from tests.core.test_layout import SOURCES
from tests.helpers import REPO

DECLARED = {value.name for value in vars(metrics).values() if isinstance(value, metrics.Metric)}
NAMES = DECLARED | {metrics.VAL_ACC30, metrics.VAL_MEDERR, metrics.BEST_VAL_ACC30,
                    metrics.BEST_VAL_MEDERR, *metrics.BY_MODEL, *metrics.SURE_COLUMNS}


def spelled_out(sources, names) -> list[str]:
    """Where a metric's name stands as a string literal or an attribute outside
    bench/metrics.py."""
    alternatives = "|".join(sorted(names, key=len, reverse=True))
    pattern = re.compile(rf"""["'.]({alternatives})\b["']?""")
    found = []
    for path in sources:
        if path.name == "metrics.py" and path.parent.name == "bench":
            continue
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            for match in pattern.finditer(line):
                quoted = match.group(0)[0] in "\"'" and match.group(0)[-1] in "\"'"
                attribute = match.group(0)[0] == "."
                if quoted or attribute:
                    found.append(f"{path.relative_to(REPO)}:{number}: {match.group(1)}")
    return found


def test_no_metric_name_is_spelled_outside_its_declaration():
    assert spelled_out(SOURCES, NAMES) == []


def test_the_grep_sees_a_spelled_name(tmp_path, monkeypatch):
    import tests.core.test_metrics as rules

    monkeypatch.setattr(rules, "REPO", tmp_path)
    (tmp_path / "bench" / "report").mkdir(parents=True)
    source = tmp_path / "bench" / "report" / "x.py"
    source.write_text('a = frame["test_acc30"]\nb = frame.val_mederr\nc = "test_acc30_x"\n')
    assert rules.spelled_out([source], NAMES) == [
        "bench/report/x.py:1: test_acc30", "bench/report/x.py:2: val_mederr"]


def test_a_metric_names_itself_on_another_split_and_over_its_surest_share():
    assert metrics.ACC30.on("val") == metrics.VAL_ACC30 == "val_acc30"
    assert metrics.surest(metrics.MEDERR, 25) == "test_mederr_surest25"
    assert metrics.surest(metrics.ACC30, 100) == metrics.PRIMARY
    assert [m.name for m in metrics.RESULT if m.verdict] == [metrics.PRIMARY]
    assert len(set(metrics.COLUMNS)) == len(metrics.COLUMNS)
