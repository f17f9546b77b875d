"""Made-up runs for report tests: a runs frame, its run records, and a Markdown check."""


import numpy as np
import pandas as pd

NO_CURVES = pd.DataFrame(columns=["cell", "step", "val_acc30"])  # runs with no curve logged


def report_frame():
    rows = []
    rng = np.random.default_rng(0)
    for method, base in (("regression", 50.0), ("ours", 60.0)):
        for labels in (10.0, 1.0):
            for category in ("car", "chair"):
                for seed in range(3):
                    acc = round(base - (10 - labels) * 2 + rng.normal(0, 2), 3)
                    rows.append(dict(run_id=f"{method}{labels}{category}{seed}",
                                     cell=f"c{len(rows)}",
                                     method=method, category=category, labels=labels, views=10,
                                     lam="auto", seed=seed, profile="default", dataset_hash="ab",
                                     git_commit="x", test_acc30=acc, test_mederr=round(
                                         80 - acc, 3), wall_s=100.0 + seed,
                                     train_flops=5e12, steps=1000 + 100 * seed,
                                     lr_cuts=float(seed > 0), stopped_by="early_stopping",
                                     stopping_rule="r",
                                     start_time=len(rows)))
    return pd.DataFrame(rows)


def assert_markdown_tables(text: str, results: int, verdicts: int) -> None:
    """``text`` parses as Markdown into a results table and a verdict table with these
    many body rows (GitHub's table extension, as markdown-it implements it)."""
    from markdown_it import MarkdownIt

    tokens = MarkdownIt("commonmark").enable("table").parse(text)
    rows, table = [], None
    for token in tokens:
        if token.type == "table_open":
            table = 0
        elif token.type == "tr_open" and table is not None:
            table += 1
        elif token.type == "table_close":
            rows.append(table - 1)  # less the header row
            table = None
    assert rows == [results, verdicts], rows


def report_records(frame=None, questions=()):
    """Made-up run records of a sweep ``ci`` (every column a real run has)."""
    from bench.report import records

    frame = report_frame() if frame is None else frame
    full = pd.DataFrame({column: frame[column] if column in frame else np.nan
                         for column in records.COLUMNS})
    text = {"reused_from": "", "augment": "none", "precision": "fp32", "val_labels": "budget",
            "select": "best", "options": "", "dataset": "default", "lam": "auto"}
    for column, value in text.items():
        full[column] = frame[column] if column in frame else value
    full["label_seed"] = full.seed
    full["lr"] = frame["lr"] if "lr" in frame else 1e-3
    full["test_acc30_by_model"] = None
    full["test_azimuth_by_model"] = None
    curves = pd.DataFrame([{"cell": cell, "step": 100 * k, "val_acc30": 10.0 * k}
                           for cell in full.cell for k in range(1, 4)])
    return records.Records("ci", full, curves, ["bench sweep smoke --name ci"], "smoke", {},
                           list(questions))


def two_methods(gains):
    """Regression and ours at car 10%, one run each per seed, ours ahead by ``gains``."""
    rows = []
    for seed, gain in enumerate(gains):
        for method, acc in (("regression", 50.0), ("ours", 50.0 + gain)):
            rows.append(dict(method=method, seed=seed, category="car", labels=10.0, views=10,
                             lam="auto", test_acc30=acc, test_mederr=100 - acc))
    return pd.DataFrame(rows)


def steady_then_noisy():
    """Run records of regression and ours at car 1%, one cell per method and seed: five
    steady gains of ours (decided "B ahead" at 5 pairs) and three noisy later seeds that
    leave all eight pairs undecided, though decidable within 30."""
    gains = [5.0, 6.0, 5.5, 5.2, 5.8, -4.0, 8.0, -5.0]
    frame = pd.DataFrame([dict(method=method, seed=seed, category="car", labels=1.0, views=10,
                               test_acc30=60.0 + gain * (method == "ours"),
                               test_mederr=40.0 - gain * (method == "ours"),
                               cell=f"{method}{seed}", run_id=f"{method}{seed}")
                          for seed, gain in enumerate(gains) for method in ("regression", "ours")])
    return report_records(frame)
