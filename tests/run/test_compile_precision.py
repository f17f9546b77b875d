"""--compile and --precision: what they change, what they must not, and their fallbacks."""

import dataclasses

import numpy as np
import pytest

from bench.config import resolve
from bench.registry import METHODS
from bench.sweep.cells import cell_id
from tests.helpers import make_method

TORCH_METHODS = ["regression", "mean_teacher", "ours"]


def test_compile_and_fp32_leave_the_cell_identity_alone_and_bf16_changes_it():
    base = resolve({"method": "ours", "labels": 10})
    assert cell_id(dataclasses.replace(base, compile="on")) == cell_id(base)
    assert cell_id(dataclasses.replace(base, precision="fp32")) == cell_id(base)
    assert cell_id(dataclasses.replace(base, precision="bf16")) != cell_id(base)


def test_compile_auto_follows_this_machines_verdict_and_says_why(smoke_splits, tmp_path):
    from bench.sdk import torch_compile

    assert resolve({"profile": "smoke"}).compile == "off"
    assert resolve({}).compile == "auto"
    method, _ = make_method("ours", smoke_splits)  # smoke: off, whatever the machine
    assert method.numerics()["compile"] == "eager" and method.numerics()["compile_reason"] \
        == "off"
    unmeasured, _ = make_method("regression", smoke_splits, compile="auto",
                                cache_dir=str(tmp_path))
    assert unmeasured.numerics()["compile"] == "eager"
    assert "no compiled step measured" in unmeasured.numerics()["compile_reason"]
    key = torch_compile.verdict_key("regression", unmeasured.device)
    assert key.startswith("regression|cpu-") and "threads|torch-" in key
    torch_compile.save_verdict(tmp_path, key, eager_s=0.10, compiled_s=0.098, compile_s=120)
    slight, _ = make_method("regression", smoke_splits, compile="auto",
                            cache_dir=str(tmp_path), max_steps=2000)
    assert slight.numerics()["compile"] == "eager"  # 4 s saved does not pay 120 s back
    assert "1.02x here, too little to earn back its 120 s compile in 2000 steps" in \
        slight.numerics()["compile_reason"]
    torch_compile.save_verdict(tmp_path, key, eager_s=0.10, compiled_s=0.05, compile_s=60)
    assert torch_compile.auto_compiles(tmp_path, key, 2000) == (
        True, "auto: compiled, a compiled step measured 2.00x here")
    assert not torch_compile.auto_compiles(tmp_path, key, 1000)[0]  # 50 s < 60 s
    assert not torch_compile.auto_compiles(tmp_path, key.replace("regression", "ours"),
                                           10**6)[0]  # another method: not measured
    torch_compile.verdicts_path(tmp_path).write_text("{not json")
    assert not torch_compile.auto_compiles(tmp_path, key, 2000)[0]  # unreadable: eager


@pytest.mark.slow
@pytest.mark.parametrize("name", TORCH_METHODS)
def test_a_compiled_step_matches_the_eager_step(name, smoke_splits, tmp_path, monkeypatch):
    from bench.sdk import torch_compile

    # as in a fresh process whose user named no kernel folder: whatever an earlier test of
    # this worker left in the variable (inductor writes its default back) is not the user's
    monkeypatch.setattr(torch_compile, "USER_CACHE", None)
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", "")  # restored after the test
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


# XLA compiles ours_jax's bf16 step for a minute or more: an end-to-end test, marked slow.
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "ours_jax"
                                  else n for n in METHODS.names()])
def test_bf16_trains_close_to_fp32_and_says_so(name, smoke_splits):
    fp32, batch = make_method(name, smoke_splits)
    bf16, _ = make_method(name, smoke_splits, precision="bf16")
    assert bf16.numerics()["precision"] == "bf16"
    want, got = fp32.train_step(batch)["loss"], bf16.train_step(batch)["loss"]
    assert np.isfinite(got) and got != want  # rounded differently ...
    assert abs(got - want) < 0.05 * abs(want)  # ... but the same computation
    predicted = bf16.predict(batch.labelled.images)
    assert predicted.dtype == np.float32 and np.isfinite(predicted).all()
