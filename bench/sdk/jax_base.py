"""The JAX plumbing every flax.nnx method shares, written once.

A JAX method subclasses JaxMethod and writes only what is its own: ``build`` (one nnx
module holding its networks), ``inputs`` (the numpy arrays a step needs, drawn from the
batch on the host: any random perturbation happens here), ``losses`` (a pure function of
the module and those arrays, traced by jit: the loss minimised and a dict of other terms)
and ``predict_positions``; ``after_step`` is a hook for updates outside the optimiser. Every
nnx.Param of the module is trained by one Adam, whose learning rate is a leaf of the
optimiser state, so the runner can cut it without recompiling the step.

``losses`` is traced once, so a number that changes from step to step (a ramp-up weight
from bench/teacher.py, computed from ``self.step``) reaches it as one of the arrays
``inputs`` returns, never as a Python constant. A teacher-student method keeps its
teacher inside the module as ``ema_copy(student)``, whose parameters are EmaParam
variables (so Adam and the gradient checks leave them alone), and moves it in
``after_step`` with ``ema_update``.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx

from bench.api import Batch, DataInfo, Method
from bench.config import cache_dir

ONE_THREAD_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def flat_keys(state) -> list[tuple[str, object]]:
    return [(".".join(map(str, path)), leaf) for path, leaf in nnx.to_flat_state(state)]


class EmaParam(nnx.Variable):
    """A teacher's parameter: saved and restored with the module, never trained."""


def ema_copy(module: nnx.Module) -> nnx.Module:
    """A copy of ``module`` whose nnx.Param variables are EmaParam ones (its batch
    statistics stay nnx.BatchStat)."""
    graphdef, params, rest = nnx.split(module, nnx.Param, ...)
    params = jax.tree.map(lambda p: EmaParam(jnp.array(p[...])), params,
                          is_leaf=lambda leaf: isinstance(leaf, nnx.Variable))
    # new buffers for the rest too: one buffer in both modules would be donated twice
    rest = jax.tree.map(lambda array: jnp.array(array, copy=True), rest)
    return nnx.merge(graphdef, params, rest, copy=True)


@nnx.jit
def ema_update(teacher: nnx.Module, student: nnx.Module, alpha) -> None:
    """teacher <- alpha * teacher + (1 - alpha) * student for every parameter; batch
    statistics are copied from the student, as torch_base.ema_update copies buffers.
    Jitted: ``alpha`` is traced, so a changing rate does not recompile it."""
    def pairs(kind, source):
        mine = nnx.to_flat_state(nnx.state(teacher, kind))
        theirs = nnx.to_flat_state(nnx.state(student, source))
        return [(t, s) for (_, t), (_, s) in zip(mine, theirs, strict=True)]

    for t, s in pairs(EmaParam, nnx.Param):
        t[...] = alpha * t[...] + (1 - alpha) * s[...]
    for t, s in pairs(nnx.BatchStat, nnx.BatchStat):
        # a copy: jit would hand back the student's own buffer, which the next training
        # step (donating the whole module) would then donate twice
        t[...] = jnp.copy(s[...])


class JaxMethod(Method):
    framework = "jax"

    def __init__(self, run, options, data: DataInfo):
        super().__init__(run, options, data)
        flags = os.environ.get("XLA_FLAGS", "")
        if run.threads == 1 and "xla_cpu_multi_thread_eigen" not in flags:
            # One thread, as torch gets: read when XLA's CPU backend starts (the first
            # computation of this process), so a sweep's one-thread cells stay one thread.
            os.environ["XLA_FLAGS"] = f"{flags} {ONE_THREAD_XLA_FLAGS}".strip()
        if not jax.config.jax_compilation_cache_dir:
            # Every run of a sweep compiles the same step for the same shapes; XLA's
            # persistent cache lets the second and later runs skip that compilation. The
            # small ones too (by default only those over a second are kept): drawing the
            # initial weights compiles one sampler per weight shape.
            jax.config.update("jax_compilation_cache_dir", str(cache_dir(run) / "xla"))
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
        if run.device == "cuda" and jax.default_backend() != "gpu":
            raise RuntimeError("--device cuda was asked for but JAX sees no GPU "
                               "(install jax[cuda12])")
        # JAX's default threefry generator costs seconds of XLA compilation per distinct
        # weight shape on a CPU; "rbg" draws from the same distributions and compiles in a
        # fraction of a second.
        rngs = nnx.Rngs(jax.random.key(data.seed, impl="rbg"))
        dtype = jnp.bfloat16 if run.precision == "bf16" else None  # None: fp32 throughout
        self.model = self.build(data, rngs, dtype)
        adam = optax.inject_hyperparams(optax.adam)(learning_rate=run.lr)
        self.optimizer = nnx.Optimizer(self.model, adam, wrt=nnx.Param)
        loss_fn = self.losses

        @nnx.jit(donate_argnums=(0, 1))
        def train_step(model, optimizer, *arrays):
            (loss, parts), grads = nnx.value_and_grad(loss_fn, has_aux=True)(model, *arrays)
            optimizer.update(model, grads)
            return {"loss": loss, **parts}

        @nnx.jit
        def grads_fn(model, *arrays):
            return nnx.grad(lambda m: loss_fn(m, *arrays)[0])(model)

        self._train_step, self._grads = train_step, grads_fn
        self._predict = nnx.jit(lambda model, images: self.predict_positions(model, images))

    # --- what a method writes ------------------------------------------------------------
    def build(self, data: DataInfo, rngs: nnx.Rngs, dtype) -> nnx.Module:
        raise NotImplementedError

    def inputs(self, batch: Batch) -> tuple:
        """The arrays ``losses`` takes after the module, from a batch."""
        raise NotImplementedError

    def losses(self, model: nnx.Module, *inputs) -> tuple[jax.Array, dict]:
        """(the loss minimised, {other term name: scalar}), traced under jit."""
        raise NotImplementedError

    def predict_positions(self, model: nnx.Module, images: jax.Array) -> jax.Array:
        raise NotImplementedError

    def after_step(self, batch: Batch) -> None:
        """Called after every optimiser step (``self.step`` already counts it)."""

    # --- the contract, once --------------------------------------------------------------
    def train_step(self, batch: Batch) -> dict[str, float]:
        self.model.train()
        out = self._train_step(self.model, self.optimizer, *self.inputs(batch))
        self.step += 1
        self.after_step(batch)
        return {name: float(value) for name, value in out.items()}

    def set_learning_rate(self, learning_rate: float) -> None:
        variable = self.optimizer.opt_state.hyperparams["learning_rate"]
        variable[...] = jnp.asarray(learning_rate, variable[...].dtype)

    def predict(self, images: np.ndarray) -> np.ndarray:
        self.model.eval()
        return np.asarray(self._predict(self.model, images))

    def state(self) -> dict[str, np.ndarray]:
        return {key: np.array(leaf[...]) for key, leaf in flat_keys(nnx.state(self.model))}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        _, current = nnx.split(self.model)
        for key, leaf in flat_keys(current):
            leaf.set_value(jnp.asarray(state[key]))
        nnx.update(self.model, current)

    def trainable_arrays(self) -> list[np.ndarray]:
        return [np.array(leaf) for leaf in jax.tree.leaves(nnx.state(self.model, nnx.Param))]

    def gradient_norms(self, batch: Batch) -> dict[str, float]:
        self.model.train()
        with self.streams_kept():
            grads = self._grads(self.model, *self.inputs(batch))
        return {key: float(np.linalg.norm(np.asarray(leaf[...])))
                for key, leaf in flat_keys(grads)}

    def flops_per_step(self, batch: Batch) -> float:
        """XLA's count for the forward and backward pass."""
        loss_fn = self.losses
        graph, state = nnx.split(self.model)

        def gradients(state, *arrays):
            return jax.grad(lambda s: loss_fn(nnx.merge(graph, s), *arrays)[0])(state)

        with self.streams_kept():
            arrays = self.inputs(batch)
        # The count of the lowered (not yet optimised) graph: compiling it just to count
        # would cost as long as compiling the training step itself.
        cost = jax.jit(gradients).lower(state, *arrays).cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        return float(cost.get("flops", float("nan")))

    def numerics(self) -> dict[str, str]:
        one_thread = "xla_cpu_multi_thread_eigen=false" in os.environ.get("XLA_FLAGS", "")
        return {"threads": "1" if one_thread else str(len(os.sched_getaffinity(0))),
                "compile": "xla", "precision": self.run.precision,
                "device": jax.default_backend(), "jax_version": jax.__version__}
