"""Contract checks for a method class, for plugin authors and for the project's own tests.

``check_method(MyMethod)`` builds the class on the smoke profile and checks what the
runner relies on: a step gives finite float losses, predictions have the right shape,
every parameter gets a gradient, a learning rate of 0 freezes the weights, a saved state
restores predictions, ``losses`` can be called again (FLOPs, gradient norms) without
changing training, one seed gives one result, a few steps on one batch lower its loss, a
text option with a bad value is refused when the options are built (not at the first
step), and an entry point names the class by the class's own ``name``. It raises
AssertionError naming the first check that fails, and returns the losses of the first
step.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bench.api import NEEDS, Method
from bench.errors import ConfigError

BAD_TEXT = "not-a-valid-value"  # what the option check sets every text option to
FALL_STEPS = 12  # steps on one fixed batch after which its loss must be lower


def smoke_splits(labels: float = 50, seed: int = 0):
    """The smoke dataset's car category, rendered into the cache when not there yet."""
    from bench.config import cache_dir
    from bench.data import cache, spec, splits

    smoke = spec.load_spec("smoke")
    cache.render_category(smoke, cache_dir(), "car", workers=1, quiet=True)
    rendered = cache.load_category(smoke, cache_dir(), "car")
    return splits.make_splits(smoke, rendered, splits.LabelRequest(labels, views=4,
                                                                label_seed=seed))


def build(method_cls: type, splits, seed: int = 0, **settings):
    """``(method, sampler)``: the class built on the smoke profile for ``splits``."""
    from bench.config import resolve
    from bench.run.loop import build_method, sampler_for

    cfg = resolve({"method": method_cls.name, "profile": "smoke", "seed": seed, **settings},
                  method_cls=method_cls)
    method = build_method(cfg, splits, method_cls)
    return method, sampler_for(method, splits, cfg)


def check_method(method_cls: type, splits=None, **settings) -> dict[str, float]:
    """Run the contract checks on ``method_cls`` (see the module docstring)."""
    assert issubclass(method_cls, Method), f"{method_cls} does not derive from bench.api.Method"
    assert set(method_cls.needs) <= set(NEEDS), f"needs {method_cls.needs}: known {NEEDS}"
    splits = smoke_splits() if splits is None else splits
    method, sampler = build(method_cls, splits, **settings)
    batch = sampler.next(0.5)
    for part in NEEDS:
        assert (getattr(batch, part) is not None) == (part in method_cls.needs), part

    norms = method.gradient_norms(batch)
    dead = [k for k, v in norms.items() if not (np.isfinite(v) and v > 0)]
    assert norms and not dead, f"parameters without a gradient: {dead[:5] or 'none listed'}"
    assert method.gradient_norms(batch) == norms, "losses() gave another result when called again"
    method.flops_per_step(batch)  # must not change what training does next

    saved = method.state()
    assert saved and all(isinstance(v, np.ndarray) for v in saved.values()), "state()"
    images = batch.labelled.images
    before = method.predict(images)
    assert before.shape == (len(images), 3) and np.isfinite(before).all(), "predict()"

    losses = method.train_step(batch)
    assert "loss" in losses and all(isinstance(v, float) for v in losses.values()), losses
    assert all(np.isfinite(v) for v in losses.values()), f"non-finite losses: {losses}"
    # A second build, without the gradient and FLOP calls: the same losses, step by step,
    # and the same weights (batch-norm running statistics aside: those calls run the
    # networks in training mode, as a step does).
    fresh, fresh_sampler = build(method_cls, splits, **settings)
    assert fresh.train_step(fresh_sampler.next(0.5)) == losses, (
        "one seed gave two results, or gradient_norms/flops_per_step changed training")
    assert fresh.train_step(fresh_sampler.next(0.5)) == method.train_step(sampler.next(0.5))
    assert all(np.array_equal(a, b) for a, b in zip(
        method.trainable_arrays(), fresh.trainable_arrays(), strict=True)), "weights differ"

    method.set_learning_rate(0.0)
    frozen = method.trainable_arrays()
    method.train_step(batch)
    assert all(np.array_equal(a, b) for a, b in zip(frozen, method.trainable_arrays(),
                                                    strict=True)), "lr 0 moved the weights"
    assert not np.allclose(method.predict(images), before), "training changed nothing"
    method.load_state(saved)
    np.testing.assert_allclose(method.predict(images), before, rtol=1e-5, atol=1e-6,
                               err_msg="load_state(state()) did not restore predictions")
    check_loss_falls(method_cls, splits, **settings)
    check_text_options(method_cls, splits, **settings)
    check_registered_name(method_cls)
    return losses


def check_loss_falls(method_cls: type, splits, **settings) -> None:
    """A few steps on one fixed batch lower that batch's loss (the mean of the last three
    steps' against the first three, since a method may draw perturbations each step)."""
    method, sampler = build(method_cls, splits, **settings)
    batch = dataclasses.replace(sampler.next(1.0), progress=1.0)  # ramp-ups done
    seen = [method.train_step(batch)["loss"] for _ in range(FALL_STEPS)]
    assert np.mean(seen[-3:]) < np.mean(seen[:3]), (
        f"{FALL_STEPS} steps on one batch did not lower its loss: {np.round(seen, 4)}")


def check_text_options(method_cls: type, splits, **settings) -> None:
    """Every text option set to a bad value is refused when the options are built (a
    ConfigError, which the command line turns into exit 2 before anything is written), or
    works; failing later, at the first step, would leave a FAILED run behind."""
    for option in dataclasses.fields(method_cls.Options):
        if not isinstance(option.default, str):
            continue
        chosen = dict(settings.get("method_options", ()))
        chosen[option.name] = BAD_TEXT
        try:
            method, sampler = build(method_cls, splits,
                                    **{**settings, "method_options": tuple(chosen.items())})
        except ConfigError:
            continue
        try:
            method.train_step(sampler.next(0.5))
        except Exception as err:
            raise AssertionError(
                f"option {option.name}={BAD_TEXT!r} was accepted when the options were "
                f"built, then failed at the first step ({type(err).__name__}: {err}); "
                "refuse it in Options.__post_init__, or use "
                "bench.augment.perturbation_option for a perturbation's name") from None


def check_registered_name(method_cls: type) -> None:
    """The class is registered (an entry point, or a VIEWBENCH_PLUGINS module), and under
    its own name."""
    from bench.registry import METHODS, PLUGINS_VARIABLE

    target = f"{method_cls.__module__}:{method_cls.__qualname__}"
    names = [e.name for e in METHODS.entries() if e.target == target]
    assert names, (f"{target} is not registered: declare it as an entry point of group "
                   f"viewbench.methods, or name its module in {PLUGINS_VARIABLE}")
    others = [name for name in names if name != method_cls.name]
    assert not others, (f"registered as {others[0]!r}, but the class's name is "
                        f"{method_cls.name!r}: give both one name")

