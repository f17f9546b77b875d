"""A report made from run records reads nothing but the records: not the dataset specs,
not the method registry, so renaming either leaves a committed report as it is."""

import os
import shutil
import subprocess
import sys

import pytest

from tests.helpers import REPO


@pytest.mark.slow
def test_a_report_from_records_is_unchanged_by_renaming_a_dataset_and_a_method(tmp_path):
    checkout = tmp_path / "checkout"
    for folder in ("bench", "methods", "datasets", "sweeps"):
        shutil.copytree(REPO / folder, checkout / folder,
                        ignore=shutil.ignore_patterns("__pycache__"))
    # the records' dataset renamed, and a spec of the old name that orders the categories
    # otherwise; the records' method renamed and moved to the end of report order
    datasets = checkout / "datasets"
    (datasets / "default.toml").rename(datasets / "default_v2.toml")
    (datasets / "default.toml").write_text(
        'categories = ["chair", "car", "aeroplane"]\nmodels_per_category = 20\nviews = 4\n')
    method = checkout / "methods" / "fishermatch.py"
    text = method.read_text()
    assert 'name = "fishermatch"' in text and "report_order = 17" in text
    method.write_text(text.replace('name = "fishermatch"', 'name = "fisher_match"')
                      .replace("report_order = 17", "report_order = 99"))
    out = tmp_path / "out"
    shutil.copytree(REPO / "reports" / "data" / "fishermatch", out / "data" / "fishermatch")
    env = {**os.environ, "PYTHONPATH": str(checkout), "VIEWBENCH_PLUGINS": ""}
    done = subprocess.run(
        [sys.executable, "-m", "bench.cli", "report", "fishermatch", "--from",
         str(out / "data" / "fishermatch"), "--out", str(out)],
        cwd=checkout, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert (out / "fishermatch.md").read_text() == (
        REPO / "reports" / "fishermatch.md").read_text()
