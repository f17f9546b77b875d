"""The teacher-student helpers of the contract, used as a plugin author would use them:
an EMA-teacher consistency method in JAX, written in a test, passes check_method."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bench.sdk.testing import check_method


def jax_ema_method():
    """A Mean-Teacher-like JAX method written only against the contract, on a network of
    one convolution, one batch norm and one linear layer (quick to compile)."""
    import jax
    import jax.numpy as jnp
    from flax import nnx

    from bench.sdk import nets_jax as nets
    from bench.sdk.jax_base import JaxMethod, ema_copy, ema_update
    from bench.teacher import ema_rate, sigmoid_rampup

    @dataclasses.dataclass(frozen=True)
    class EmaOptions:
        ema: float = 0.9
        rampup_steps: int = 4

    class Tiny(nnx.Module):
        def __init__(self, side, rngs):
            self.conv = nnx.Conv(3, 4, (3, 3), strides=4, rngs=rngs)
            self.norm = nets.BatchNorm(4)
            self.fc = nnx.Linear(4 * (side // 4) ** 2, 3, rngs=rngs)

        def __call__(self, images):
            features = jax.nn.relu(self.norm(self.conv(images)))
            return self.fc(features.reshape(len(images), -1))

    class JaxEmaConsistency(JaxMethod):
        name = "jax_ema_consistency"
        needs = ("unlabelled",)
        Options = EmaOptions

        def build(self, data, rngs, dtype):
            student = Tiny(data.image_size, rngs)
            return nnx.Dict(student=student, teacher=ema_copy(student))

        def inputs(self, batch):
            clean = batch.unlabelled.clean
            weight = np.float32(sigmoid_rampup(self.step, self.options.rampup_steps))
            return (batch.labelled.images, batch.labelled.positions, self.perturb(clean),
                    self.perturb(clean), weight)

        def losses(self, model, images, positions, student_view, teacher_view, weight):
            out = model["student"](jnp.concatenate([images, student_view]))
            n = len(images)
            supervised = nets.position_loss(out[:n], positions)
            target = jax.lax.stop_gradient(nets.unit(model["teacher"](teacher_view)))
            consistency = ((nets.unit(out[n:]) - target) ** 2).sum(-1).mean()
            return supervised + weight * consistency, {"consistency": consistency}

        def after_step(self, batch):
            ema_update(self.model["teacher"], self.model["student"],
                       ema_rate(self.step, self.options.ema))

        def predict_positions(self, model, images):
            return model["teacher"](images)

    return JaxEmaConsistency


def flat(module, kind) -> list[np.ndarray]:
    from flax import nnx

    return [np.array(v[...]) for _, v in nnx.to_flat_state(nnx.state(module, kind))]


def test_a_jax_ema_teacher_plugin_meets_the_contract_and_its_teacher_follows(smoke_splits,
                                                                              monkeypatch):
    pytest.importorskip("flax")
    from flax import nnx

    from bench.registry import METHODS, Entry
    from bench.sdk.jax_base import EmaParam
    from bench.sdk.testing import build

    method_cls = jax_ema_method()
    METHODS.names()  # filled first, so that the entry below stays
    monkeypatch.setitem(METHODS._entries, method_cls.name, Entry(
        method_cls.name, f"{method_cls.__module__}:{method_cls.__qualname__}", ""))
    assert np.isfinite(check_method(method_cls, smoke_splits)["loss"])
    method, sampler = build(method_cls, smoke_splits)
    teacher, student = method.model["teacher"], method.model["student"]
    assert len(flat(teacher, EmaParam)) == len(flat(student, nnx.Param)) > 0
    assert not flat(teacher, nnx.Param)  # Adam and the gradient checks see the student only
    for step in (1, 2):  # after_step's rate, min(1 - 1/(step + 1), 0.9): 1/2, then 2/3
        before = flat(teacher, EmaParam)
        method.train_step(sampler.next(0.5))
        rate = step / (step + 1)
        for t, b, s in zip(flat(teacher, EmaParam), before, flat(student, nnx.Param),
                           strict=True):
            np.testing.assert_allclose(t, rate * b + (1 - rate) * s, rtol=1e-5, atol=1e-7)
    for t, s in zip(flat(teacher, nnx.BatchStat), flat(student, nnx.BatchStat), strict=True):
        np.testing.assert_array_equal(t, s)  # batch statistics are the student's
