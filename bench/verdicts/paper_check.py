"""Where a sweep's verdicts agree with the paper: each planned contrast between two methods
the paper also ran (regression, ours, Mean Teacher; Tables 1-2), set beside the paper's
Acc@30 difference at the label percent the sweep file names as its counterpart
(``paper_labels``). The paper gives one number per cell, with no interval, so only its
sign (or, for an equivalence, its size against the margin) is compared. The paper ran each
method once per cell, without this harness's arm settings (an augmentation, say): where a
sweep has several contrasts of the same two methods in a category, the one whose arms are
nearest the plain settings answers for the paper's number, and the others are variants the
paper did not run, shown but not counted."""

from __future__ import annotations

import pandas as pd

from bench.metrics import PRIMARY
from bench.verdicts.arms import ARM_AXES, PLAIN_VALUES
from bench.verdicts.paper_numbers import TABLE1, TABLE2
from bench.verdicts.questions import SAME_LABELS

AGREES, DISAGREES, OPEN = "agrees", "disagrees", "undecided here"


def published_acc30(method: str, labels: float, category: str) -> float | None:
    """The paper's Acc@30 (%) of ``method`` at ``labels`` % on ShapeNet ``category``."""
    for table in (TABLE1, TABLE2):
        if (method, labels) in table and category in table[(method, labels)]:
            return table[(method, labels)][category][0]
    return None


def agreement(verdict: str, paper_difference: float, margin: float) -> str:
    """Whether a verdict on B − A says what the paper's B − A difference says."""
    if verdict == "B ahead":
        return AGREES if paper_difference > 0 else DISAGREES
    if verdict == "A ahead":
        return AGREES if paper_difference < 0 else DISAGREES
    if verdict.startswith("equivalent"):
        return AGREES if abs(paper_difference) <= margin else DISAGREES
    return OPEN


def paper_rows(rows: list[dict], frame: pd.DataFrame, labels: float | str,
               margins: dict[str, float]) -> list[dict]:
    """The planned contrasts of ``rows`` (verdict rows of the runs in ``frame``) between two
    methods of the paper, each with the paper's B − A at ``labels`` % (at the row's own
    percent for SAME_LABELS) and whether the verdict agrees. ``margins``: each question's
    equivalence margin."""
    method_of = dict(zip(frame.cell, frame.method, strict=True))
    settings = frame.set_index("cell")
    out = []
    for row in rows:
        methods_a = {method_of[c] for c in row["cells_a"] if c in method_of}
        methods_b = {method_of[c] for c in row["cells_b"] if c in method_of}
        if not row["planned"] or len(methods_a) != 1 or len(methods_b) != 1 \
                or methods_a == methods_b:
            continue
        (a,), (b,) = methods_a, methods_b
        # a category named with its dataset ("car@paper-counts") is the paper's category
        category = row["category"].split("@")[0]
        at = float(row["labels"]) if labels == SAME_LABELS else labels
        paper_a, paper_b = (published_acc30(m, at, category) for m in (a, b))
        if paper_a is None or paper_b is None:
            continue
        result = row[PRIMARY]
        out.append({"question": row["question"], "category": row["category"], "labels": at,
                    "b": row["b"], "a": row["a"], "mean": result["mean"],
                    "ci": result["ci"], "verdict": result["verdict"],
                    "paper": paper_b - paper_a, "methods": (a, b),
                    "unplain": _unplain(settings, row["cells_a"] + row["cells_b"]),
                    "agreement": agreement(result["verdict"], paper_b - paper_a,
                                           margins[row["question"]])})
    answering = {}  # _paper_cell -> the row nearest the paper's settings
    for row in sorted(out, key=lambda r: r["unplain"]):
        answering.setdefault(_paper_cell(row), id(row))
    for row in out:
        row["counted"] = answering[_paper_cell(row)] == id(row)
    return out


def _paper_cell(row: dict) -> tuple:
    """Which one of the paper's numbers a contrast row stands beside."""
    return row["question"], row["category"], row["labels"], row["methods"]


def _at(labels: float | str) -> str:
    return "at each contrast's label percent" if labels == SAME_LABELS else f"at {labels:g}%"


def _unplain(settings: pd.DataFrame, cells: list[str]) -> int:
    """How many arm settings of these cells' runs are off their plain values."""
    found = settings.loc[[c for c in cells if c in settings.index]]
    return int(sum((found[axis].astype(str) != str(PLAIN_VALUES[axis])).sum()
                   for axis in ARM_AXES if axis in PLAIN_VALUES and axis in found
                   and axis != "lr"))


def paper_table(found: list[dict], labels: float | str) -> str | None:
    if not found:
        return None
    same = labels == SAME_LABELS  # then each row has its own percent, in a column
    header = ["B − A", "Category", *(["Labels (%)"] if same else []), "ΔAcc@30 here [95% CI]",
              "Verdict here", "Paper's ΔAcc@30" + ("" if same else f" at {labels:g}%"),
              "Agreement"]
    align = ["---", "---", *(["---:"] if same else []), "---:", "---", "---:", "---"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    for row in sorted(found, key=lambda r: not r["counted"]):
        here = "–" if row["mean"] is None else f"{row['mean']:+.1f}" + (
            f" [{row['ci'][0]:+.1f}, {row['ci'][1]:+.1f}]" if row["ci"] else "")
        cells = [f"{row['b']} − {row['a']}", row["category"],
                 *([f"{row['labels']:g}"] if same else []), here, row["verdict"],
                 f"{row['paper']:+.1f}", row["agreement"] if row["counted"] else
                 "not counted: a variant the paper did not run"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def paper_summary(found: list[dict], labels: float | str) -> str:
    """One clause for the index: how many of the paper's distinct differences agree, and
    which not."""
    variants = [r for r in found if not r["counted"]]
    found = [r for r in found if r["counted"]]
    if not found:
        return ""
    count = {word: sum(r["agreement"] == word for r in found) for word in (AGREES, DISAGREES,
                                                                           OPEN)}
    against = "".join(f"; {r['b']} − {r['a']}, {r['category']}"
                      + (f" {r['labels']:g}%" if labels == SAME_LABELS else "")
                      + f": {r['verdict']} here, "
                      f"{r['paper']:+.1f} in the paper" for r in found
                      if r["agreement"] == DISAGREES)
    return (f"against the paper's Tables 1-2 {_at(labels)}: {count[AGREES]} agree, "
            f"{count[DISAGREES]} disagree, {count[OPEN]} undecided of the {len(found)} "
            f"distinct paper differences{against}"
            + (f" ({len(variants)} contrasts of variants the paper did not run not counted)"
               if variants else ""))


def paper_section(preset: str, rows: list[dict], frame: pd.DataFrame,
                  questions: list) -> tuple[str, str, str | None] | None:
    """A report's section (title, text, table) for a sweep file that names its
    ``paper_labels``; None for one that does not."""
    from bench.verdicts.questions import paper_labels

    labels = paper_labels(preset)
    if labels is None:
        return None
    margins = {q.name: q.margin for q in questions}
    where = ("at the same label percent: this sweep file's set has the paper's model counts"
             if labels == SAME_LABELS else
             f"at {labels:g}% labels, the setting this sweep file names as its counterpart")
    return ("Against the paper (ShapeNet, "
            + ("the same label percents)" if labels == SAME_LABELS else f"{labels:g}% labels)"),
            "Each planned contrast between two methods of the paper's Tables 1-2, beside the "
            f"paper's Acc@30 difference {where} (`bench/verdicts/paper_check.py`). The paper "
            "reports one number per cell, without an interval: a verdict agrees when it has "
            "the paper's "
            "sign (an equivalence, when the paper's difference lies within the margin). "
            "Where two contrasts of this sweep compare the same two methods, the one nearest "
            "the paper's plain settings is counted and the other is a variant the paper did "
            "not run. "
            "Different data and networks: the sizes are not comparable, only the directions.\n",
            paper_table(paper_rows(rows, frame, labels, margins), labels))
