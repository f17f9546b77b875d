"""The learning rate over a run: constant, cosine, warm-up; applied by the runner to the
method's optimiser, recorded per run, and absent from the identity of older cells."""

import math

import pytest

from bench.config import resolve
from bench.run import learning_rate, loop
from bench.sweep.cells import cell_id
from tests.helpers import learning_rates_set


def _cfg(**overrides):
    return resolve({"profile": "smoke", "category": "car", "labels": 50,
                    "method": "regression", **overrides})


def test_cosine_falls_from_the_rate_to_zero_after_a_linear_warm_up():
    cfg = _cfg(max_steps=110, lr_schedule="cosine", warmup_steps=10)
    factors = [learning_rate.lr_factor(cfg, step) for step in range(1, 111)]
    assert factors[:10] == pytest.approx([k / 10 for k in range(1, 11)])
    assert factors[59] == pytest.approx(0.5)  # half way through the decay
    assert factors[-1] == pytest.approx(0.0, abs=1e-12)
    assert all(a >= b for a, b in zip(factors[10:], factors[11:], strict=False))
    constant = _cfg(max_steps=110)
    assert not learning_rate.scheduled(constant)
    assert {learning_rate.lr_factor(constant, s) for s in range(1, 111)} == {1.0}


def test_the_runner_sets_the_scheduled_rate_on_the_method_each_step(monkeypatch):
    cfg = _cfg(max_steps=20, lr=0.01, lr_schedule="cosine", warmup_steps=4, select="last")
    prepared = loop.prepare(cfg, True)
    rates = learning_rates_set(monkeypatch, prepared.method_cls)
    loop.train(prepared, progress=False)
    expected = [0.01 * learning_rate.lr_factor(cfg, step) for step in range(1, 21)]
    assert rates == pytest.approx(expected)
    # the decay reaches 0 at the last step
    assert rates[-1] == pytest.approx(0.01 * 0.5 * (1 + math.cos(math.pi * 16 / 16)))


def test_a_constant_schedule_leaves_a_cells_identity_as_it_was():
    plain = _cfg()
    assert cell_id(plain) == cell_id(_cfg(lr_schedule="constant", warmup_steps=0))
    assert cell_id(_cfg(lr_schedule="cosine")) != cell_id(plain)
    assert cell_id(_cfg(warmup_steps=5)) != cell_id(plain)


@pytest.mark.parametrize("params, name", [
    ({}, "constant"), ({"lr_schedule": "constant", "max_steps": "3000"}, "constant"),
    ({"lr_schedule": "cosine", "max_steps": "2000"}, "cosine/2000"),
    ({"lr_schedule": "constant", "warmup_steps": "200", "max_steps": "3000"},
     "constant+warmup200"),
    ({"lr_schedule": "cosine", "warmup_steps": "200", "max_steps": "1500"},
     "cosine+warmup200/1500")])
def test_records_name_the_schedule_and_older_runs_had_a_constant_one(params, name):
    assert learning_rate.schedule_name(params) == name


def test_a_warm_up_as_long_as_the_run_is_refused():
    from bench.config import validate
    from bench.errors import ConfigError

    with pytest.raises(ConfigError, match="--warmup-steps must be under --max-steps"):
        validate(_cfg(max_steps=10, warmup_steps=10))
