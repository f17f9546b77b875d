"""The calibration table: plain regression per candidate set beside the paper's Table 1."""

import importlib.util

import pandas as pd
import pytest

from tests.helpers import REPO


def _script():
    spec = importlib.util.spec_from_file_location("calibration_table",
                                                  REPO / "scripts" / "calibration_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_each_cell_is_set_beside_the_papers_regression_and_judged_by_the_tolerance():
    runs = pd.DataFrame([
        dict(method="regression", augment="none", dataset="hard", category="car",
             labels=100.0, labelled_models=2573, test_acc30=acc) for acc in (80.0, 84.0)] + [
        dict(method="regression", augment="none", dataset="hard", category="car",
             labels=1.0, labelled_models=26, test_acc30=acc) for acc in (60.0, 56.0)] + [
        dict(method="fixmatch", augment="light", dataset="hard", category="car",
             labels=1.0, labelled_models=26, test_acc30=99.0)])
    rows = _script().calibration_rows(runs, tolerance=8.0)
    assert list(rows.labels) == [100.0, 1.0]  # the other method's run is no part of it
    full, scarce = rows.to_dict("records")
    # the paper's car regression: 89.3 at 100%, 45.1 at 1%
    assert full["mean"] == 82.0 and full["gap"] == pytest.approx(82.0 - 89.3)
    assert full["within"] and full["sd"] == pytest.approx(2 ** 1.5)
    assert scarce["gap"] == pytest.approx(58.0 - 45.1) and not scarce["within"]
    text = _script().markdown(rows, 8.0, "records/")
    assert "`hard`, constant learning rate: 1 of 2 cells within ±8" in text
    assert "| car | 1 | 26 | 2 | 58.0 ± 2.8 |" in text


def test_a_decay_is_headed_with_its_length_whichever_records_named_it():
    """Records from before a decay was named with its length say "cosine"; later ones
    "cosine/3000": one block, headed with the steps."""
    runs = pd.DataFrame([
        dict(method="regression", augment="none", dataset="hard", category="car",
             labels=100.0, labelled_models=2573, test_acc30=acc, schedule=name, steps=3000.0)
        for acc, name in ((80.0, "cosine"), (84.0, "cosine/3000"))])
    rows = _script().calibration_rows(runs, tolerance=8.0)
    assert list(rows.schedule) == ["cosine/3000"] and rows.n.iloc[0] == 2
    text = _script().markdown(rows, 8.0, "`records/`")
    assert "`hard`, a cosine decay over 3000 steps: 1 of 1 cells within ±8" in text
