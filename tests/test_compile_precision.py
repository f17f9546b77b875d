"""--compile and --precision: what they change, what they must not, and their fallbacks."""

import dataclasses

import numpy as np
import pytest

from bench.config import resolve
from bench.registry import METHODS
from bench.sweep import cell_id
from tests.helpers import make_method

TORCH_METHODS = ["regression", "mean_teacher", "ours"]


def test_compile_and_fp32_leave_the_cell_identity_alone_and_bf16_changes_it():
    base = resolve({"method": "ours", "labels": 10})
    assert cell_id(dataclasses.replace(base, compile="on")) == cell_id(base)
    assert cell_id(dataclasses.replace(base, precision="fp32")) == cell_id(base)
    assert cell_id(dataclasses.replace(base, precision="bf16")) != cell_id(base)


def test_compile_auto_follows_the_method_and_the_smoke_profile_stays_eager(smoke_splits):
    assert resolve({"profile": "smoke"}).compile == "off"
    assert resolve({}).compile == "auto"
    wants = {name: METHODS.load(name).compile_pays for name in TORCH_METHODS}
    assert wants == {"regression": False, "mean_teacher": True, "ours": True}
    method, _ = make_method("ours", smoke_splits)  # smoke: off, whatever the method
    assert method.numerics()["compile"] == "eager"
    one_thread, _ = make_method("ours", smoke_splits, compile="auto", threads=1)
    assert one_thread.numerics()["compile"] == "eager"  # a packed sweep cell


@pytest.mark.slow
@pytest.mark.parametrize("name", TORCH_METHODS)
def test_a_compiled_step_matches_the_eager_step(name, smoke_splits, tmp_path):
    eager, batch = make_method(name, smoke_splits, cache_dir=str(tmp_path))
    compiled, _ = make_method(name, smoke_splits, compile="on", cache_dir=str(tmp_path))
    assert compiled.numerics()["compile"] == "inductor"
    assert eager.numerics()["compile"] == "eager"
    # The same weights and batch: the same losses up to rounding. After a step, Adam's
    # normalised update turns rounding-sized gradient differences into ones of order lr.
    want, got = eager.train_step(batch), compiled.train_step(batch)
    for key, value in want.items():
        np.testing.assert_allclose(got[key], value, rtol=1e-3, atol=1e-6)
    want, got = eager.train_step(batch), compiled.train_step(batch)
    np.testing.assert_allclose(got["loss"], want["loss"], rtol=1e-2)
    images = batch.labelled.images
    np.testing.assert_allclose(compiled.predict(images), eager.predict(images),
                               rtol=0.05, atol=0.02)
    assert (tmp_path / "inductor").is_dir()  # kernels cached with the rendered data


def test_without_a_cpp_compiler_compile_says_so_and_stays_eager(smoke_splits, monkeypatch,
                                                                 capsys):
    monkeypatch.setenv("CXX", "no-such-compiler-xyz")
    method, batch = make_method("regression", smoke_splits, compile="on")
    assert "no C++ compiler" in capsys.readouterr().err
    assert method.numerics()["compile"] == "eager"
    assert np.isfinite(method.train_step(batch)["loss"])


@pytest.mark.parametrize("name", METHODS.names())
def test_bf16_trains_close_to_fp32_and_says_so(name, smoke_splits):
    fp32, batch = make_method(name, smoke_splits)
    bf16, _ = make_method(name, smoke_splits, precision="bf16")
    assert bf16.numerics()["precision"] == "bf16"
    want, got = fp32.train_step(batch)["loss"], bf16.train_step(batch)["loss"]
    assert np.isfinite(got) and got != want  # rounded differently ...
    assert abs(got - want) < 0.05 * abs(want)  # ... but the same computation
    predicted = bf16.predict(batch.labelled.images)
    assert predicted.dtype == np.float32 and np.isfinite(predicted).all()
