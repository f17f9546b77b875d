"""A sweep goes on in a fresh store from its committed run records (--resume-from)."""

import shutil

import pandas as pd
import pytest

from bench import tracking
from bench.cli.sweep import SweepRequest, sweep_command
from bench.errors import ConfigError
from bench.report import records
from bench.report.stored import store_records


def _sweep(uri, seeds, resume_from=None):
    request = SweepRequest(preset="smoke", name="carried", seeds=seeds,
                           methods=("regression",), labels=("50",), parallel="1",
                           resume_from=resume_from and str(resume_from))
    code, summary = sweep_command(request, {"tracking_uri": uri})
    assert code == 0
    return summary["counts"]


def _records(uri):
    store = tracking.client(uri)
    experiment = store.get_experiment_by_name("viewbench").experiment_id
    return store_records(store, experiment, "carried")


def test_a_sweep_resumed_in_a_fresh_store_trains_only_what_its_records_lack(
        tmp_path, empty_store_file, smoke_car, new_store, monkeypatch):
    # The first part ran in a store that is then lost; its report's records were committed,
    # in the checkout (a worktree) the sweep goes on from.
    monkeypatch.setattr(tracking, "REPO_ROOT", tmp_path / "worktree")
    monkeypatch.setattr(tracking, "is_source_checkout", lambda: True)
    assert _sweep(new_store, 2)["ran"] == 2
    committed = tmp_path / "worktree" / "reports" / "data" / "carried"
    records.write(_records(new_store), committed)
    first = records.read(committed).runs.set_index("cell")
    # one method of the four ran, yet the family is the sweep file's: 12 planned contrasts
    assert records.read(committed).questions[0]["family"] == 12
    assert first.code.str.fullmatch("[0-9a-f]{16}").all()

    fresh = tmp_path / "fresh.db"
    shutil.copyfile(empty_store_file, fresh)
    uri = f"sqlite:///{fresh}"
    # one more seed: only the new cell trains, the two committed ones are carried
    counts = _sweep(uri, 3, resume_from=committed)
    assert counts["ran"] == 1 and counts["already_finished"] == 2
    both = _records(uri).runs.set_index("cell")
    assert len(both) == 3 and set(first.index) < set(both.index)
    pd.testing.assert_series_equal(both.loc[first.index, "test_acc30"], first.test_acc30)
    # written back and resumed again, nothing is left to run
    records.write(_records(uri), committed)
    assert _sweep(uri, 3, resume_from=committed)["ran"] == 0
    # the parent names the records inside the checkout, so a report from another checkout
    # of the repository (main, the worktree removed) reads that checkout's copy of them
    store = tracking.client(uri)
    experiment = store.get_experiment_by_name("viewbench").experiment_id
    tags = tracking.sweep_parent(store, experiment, "carried").data.tags
    assert tags[tracking.CARRIED_TAG] == "reports/data/carried"
    shutil.copytree(tmp_path / "worktree", tmp_path / "main")
    shutil.rmtree(tmp_path / "worktree")
    monkeypatch.setattr(tracking, "REPO_ROOT", tmp_path / "main")
    again = _records(uri).runs.set_index("cell")
    pd.testing.assert_frame_equal(again.loc[both.index], both)


def test_a_carried_row_of_other_code_is_trained_again_and_other_records_are_refused(
        tmp_path, empty_store_file, smoke_car, new_store):
    assert _sweep(new_store, 1)["ran"] == 1
    committed = tmp_path / "carried"
    records.write(_records(new_store), committed)
    runs = pd.read_csv(committed / "runs.csv", dtype=str, keep_default_na=False)
    runs["code"] = "0" * 16  # made by code that has changed since
    runs.to_csv(committed / "runs.csv", index=False)
    fresh = tmp_path / "fresh.db"
    shutil.copyfile(empty_store_file, fresh)
    assert _sweep(f"sqlite:///{fresh}", 1, resume_from=committed)["ran"] == 1
    with pytest.raises(ConfigError, match="holds the records of sweep 'carried', not"):
        sweep_command(SweepRequest(preset="smoke", name="other", seeds=1,
                                   resume_from=str(committed)), {"tracking_uri": new_store})
    with pytest.raises(ConfigError, match="not a sweep's run records"):
        _sweep(new_store, 1, resume_from=tmp_path / "nowhere")
