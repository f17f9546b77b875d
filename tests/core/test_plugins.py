"""Methods are plugins: entry points and VIEWBENCH_PLUGINS, seen by every process."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from tests.helpers import REPO, bench

TOY_METHOD = '''
"""A throwaway plugin: regression on the pair source images of the labelled set."""

from bench.sdk import nets_torch as nets
from bench.sdk.torch_base import TorchMethod


class Toy(TorchMethod):
    """Toy regression written outside the package."""

    name = "toy_regression"

    def build(self, data):
        return {"viewpoint": nets.ConvEncoder(data.image_size, self.run.width, 3)}

    def losses(self, batch):
        labelled = batch.labelled
        loss = nets.position_loss(self.networks.viewpoint(self.tensor(labelled.images)),
                                  self.tensor(labelled.positions))
        return {"loss": loss}

    def predict_positions(self, images):
        return self.networks.viewpoint(images)
'''


BROKEN_METHOD = TOY_METHOD + '''

class Broken(Toy):
    """A plugin whose loss crashes."""

    name = "broken"

    def losses(self, batch):
        return {"loss": 1 / 0}
'''


def plugin_env(tmp_path, store: str, mode: str, source: str = TOY_METHOD,
               entry: str = "toy_regression") -> dict:
    """An environment in which `toy_regression` is known, by entry point (named ``entry``)
    or by name, and runs log to ``store``."""
    folder = tmp_path / "plugins"
    folder.mkdir()
    (folder / "toy_plugin.py").write_text(source)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(folder), str(REPO)]),
           "MLFLOW_TRACKING_URI": store}
    if mode == "entry_point":  # what `pip install` of a plugin package leaves behind
        info = folder / "toy_plugin-0.1.dist-info"
        info.mkdir()
        (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-plugin\nVersion: 0.1\n")
        (info / "entry_points.txt").write_text(
            f"[viewbench.methods]\n{entry} = toy_plugin:Toy\n")
    else:
        env["VIEWBENCH_PLUGINS"] = "toy_plugin"
    return env


@pytest.mark.parametrize("mode", ["entry_point", "environment"])
def test_a_plugin_is_listed_and_runs(tmp_path, new_store, mode):
    env = plugin_env(tmp_path, new_store, mode)
    out = bench("ls", env=env)
    assert out.returncode == 0, out.stderr
    assert "toy_regression" in out.stdout and "Toy regression written outside" in out.stdout
    out = bench("run", "--method", "toy_regression", "--profile", "smoke", "--labels", "50",
                "--json", "--quiet", env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout.splitlines()[-1])
    assert summary["method"] == "toy_regression" and summary["steps"] > 0


def test_a_crashing_plugin_says_where_in_one_line_and_keeps_its_traceback(tmp_path, new_store):
    from mlflow.tracking import MlflowClient

    env = plugin_env(tmp_path, new_store, "environment", BROKEN_METHOD)
    args = ("run", "--method", "broken", "--profile", "smoke", "--quiet")
    out = bench(*args, env=env)
    assert out.returncode == 1
    line, = out.stderr.strip().splitlines()
    assert line.startswith("bench: failed: ZeroDivisionError: division by zero (at ")
    assert "toy_plugin.py:" in line and "in losses" in line and "--debug" in line
    debug = bench("--debug", *args, env=env)
    assert debug.returncode == 1 and "Traceback (most recent call last)" in debug.stderr
    assert debug.stderr.strip().splitlines()[-1].startswith("bench: failed: ZeroDivision")
    store = MlflowClient(env["MLFLOW_TRACKING_URI"])
    runs = store.search_runs([store.get_experiment_by_name("viewbench").experiment_id])
    assert [r.info.status for r in runs] == ["FAILED", "FAILED"]
    kept = store.download_artifacts(runs[0].info.run_id, "traceback.txt", str(tmp_path))
    text = open(kept).read()
    assert "Traceback" in text and "toy_plugin.py" in text and "return {\"loss\": 1 / 0}" in text


def test_an_entry_point_named_unlike_its_class_is_refused_with_both_names(tmp_path, new_store):
    from mlflow.tracking import MlflowClient

    env = plugin_env(tmp_path, new_store, "entry_point", entry="toy2")
    out = bench("run", "--method", "toy2", "--profile", "smoke", "--quiet", env=env)
    assert out.returncode == 2, out.stderr
    line, = out.stderr.strip().splitlines()
    assert "'toy2'" in line and "'toy_regression'" in line and "one name" in line
    store = MlflowClient(new_store)
    assert store.get_experiment_by_name("viewbench") is None  # nothing was written


def test_check_method_refuses_a_class_registered_under_another_name(monkeypatch):
    from bench.registry import METHODS, Entry
    from bench.sdk.testing import check_registered_name
    from methods.regression import Regression

    check_registered_name(Regression)
    METHODS.names()  # filled first, so the entry below is not overwritten
    monkeypatch.setitem(METHODS._entries, "regression2",
                        Entry("regression2", "methods.regression:Regression", ""))
    with pytest.raises(AssertionError, match="registered as 'regression2'.*'regression'"):
        check_registered_name(Regression)


def test_check_method_refuses_a_class_that_is_not_registered():
    from bench.sdk.testing import check_registered_name
    from methods.regression import Regression

    unregistered = type("Unregistered", (Regression,), {"name": "unregistered"})
    with pytest.raises(AssertionError, match="test_plugins:Unregistered is not registered"):
        check_registered_name(unregistered)


@pytest.mark.slow
def test_spawned_sweep_workers_see_the_plugin(tmp_path, new_store):
    env = plugin_env(tmp_path, new_store, "environment")
    out = bench("sweep", "smoke", "--methods", "toy_regression", "--labels-list", "50",
                "--seeds", "2", "--parallel", "2", "--name", "toy", env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "2 cells, ran 2, 0 failed" in out.stdout


def test_a_plugin_module_without_a_method_or_with_a_syntax_error_is_a_clear_error(tmp_path):
    (tmp_path / "empty_plugin.py").write_text("x = 1\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(REPO)]),
           "VIEWBENCH_PLUGINS": "empty_plugin"}
    out = bench("ls", env=env)
    assert out.returncode == 2 and "defines no bench.api.Method" in out.stderr
    out = bench("ls", env={**env, "VIEWBENCH_PLUGINS": "no_such_module"})
    assert out.returncode == 2 and "cannot be imported" in out.stderr
    (tmp_path / "broken_plugin.py").write_text("def method(:\n")
    out = bench("ls", env={**env, "VIEWBENCH_PLUGINS": "broken_plugin"})
    assert out.returncode == 2 and "cannot be imported: SyntaxError" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_the_core_imports_no_method():
    code = textwrap.dedent("""
        import sys
        import bench.api, bench.run.loop, bench.cli.sweep, bench.report, bench.run.experiment
        import bench.cli, bench.run.novel_views, bench.tracking, bench.registry
        from bench.registry import METHODS
        METHODS.names()  # listing reads entry points and docstrings, imports no method
        loaded = sorted(m for m in sys.modules if m == "methods" or m.startswith("methods."))
        print("LOADED", loaded, "torch" in sys.modules, "jax" in sys.modules)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert "LOADED [] False False" in out.stdout


def test_builtin_descriptions_and_order_come_from_the_source():
    from bench.registry import METHODS

    assert METHODS.entry("regression").description.startswith("Supervised regression")
    assert METHODS.ordered(["ours_jax", "ours", "mean_teacher", "regression", "zzz"]) == [
        "regression", "mean_teacher", "ours", "ours_jax", "zzz"]


@pytest.mark.parametrize("name", ["evil/../../x", 3, "9lives", "toy-regression", "ça"])
def test_a_method_name_that_is_not_an_identifier_is_refused(name):
    from bench.errors import RegistryError
    from bench.registry import MethodRegistry

    registry = MethodRegistry()
    registry._loaded = True  # only what this test adds
    with pytest.raises(RegistryError, match="letters, digits and underscores"):
        registry.add(name, "toy_plugin:Toy", "")
    registry.add("toy_regression", "toy_plugin:Toy", "")
    assert registry.names() == ["toy_regression"]


PI_MODEL = '''
"""Π-model (Laine & Aila 2017): two perturbed views of an unlabelled image agree."""

from dataclasses import dataclass, field

import torch

from bench.sdk import check_ranges, perturbation_option, sigmoid_rampup
from bench.sdk import nets_torch as nets
from bench.sdk.torch_base import TorchMethod


@dataclass(frozen=True)
class PiOptions:
    weight: float = field(default=1.0, metadata={"help": "weight of the agreement loss"})
    rampup: int = field(default=10, metadata={"help": "steps of the sigmoid ramp-up"})
    view: str = perturbation_option("weak", "perturbation of both unlabelled views")

    def __post_init__(self):
        check_ranges(self, {"weight": (lambda v: v >= 0, "at least 0"),
                            "rampup": (lambda v: v >= 1, "at least 1")})


class PiModel(TorchMethod):
    """Π-model: labelled regression plus the agreement of two perturbed views."""

    name = "pi_model"
    needs = ("unlabelled",)
    Options = PiOptions
    report_order = 12

    def build(self, data):
        return {"viewpoint": nets.ConvEncoder(data.image_size, self.run.width, 3)}

    def losses(self, batch):
        net = self.networks.viewpoint
        supervised = nets.position_loss(net(self.tensor(batch.labelled.images)),
                                        self.tensor(batch.labelled.positions))
        clean = batch.unlabelled.clean
        one, two = (nets.unit(net(self.tensor(self.perturb(clean, self.options.view))))
                    for _ in range(2))
        agreement = ((one - two) ** 2).sum(-1).mean()
        weight = self.options.weight * sigmoid_rampup(self.step, self.options.rampup)
        return {"loss": supervised + weight * agreement, "agreement": agreement.detach()}

    def predict_positions(self, images):
        return self.networks.viewpoint(images)
'''


def test_a_plugin_written_against_bench_sdk_alone_meets_the_contract(
        tmp_path, monkeypatch, smoke_splits):
    """A method that imports nothing of bench but bench.sdk (the page for method authors'
    public package) registers by VIEWBENCH_PLUGINS and passes check_method."""
    import ast
    import importlib

    from bench.registry import METHODS
    from bench.sdk.testing import check_method

    imported = {node.module for node in ast.walk(ast.parse(PI_MODEL))
                if isinstance(node, ast.ImportFrom) and node.module.startswith("bench")}
    assert imported == {"bench.sdk", "bench.sdk.torch_base"}
    (tmp_path / "pi_plugin.py").write_text(PI_MODEL)
    monkeypatch.syspath_prepend(str(tmp_path))
    METHODS.names()  # filled first; the plugin's entry is then undone with the dict
    monkeypatch.setattr(METHODS, "_entries", dict(METHODS._entries))
    METHODS._add_module("pi_plugin")
    method_cls = importlib.import_module("pi_plugin").PiModel
    losses = check_method(METHODS.load("pi_model"), smoke_splits)
    assert METHODS.load("pi_model") is method_cls and losses["agreement"] >= 0
    assert METHODS.ordered(["ours", "pi_model", "regression"]) == [
        "regression", "pi_model", "ours"]
