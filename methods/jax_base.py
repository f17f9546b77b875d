"""The JAX plumbing every flax.nnx method shares, written once.

A JAX method subclasses JaxMethod and writes only what is its own: ``build`` (one nnx
module holding its networks), ``inputs`` (the numpy arrays a step needs, drawn from the
batch on the host: any random perturbation happens here), ``losses`` (a pure function of
the module and those arrays, traced by jit: the loss minimised and a dict of other terms)
and ``predict_positions``. Every nnx.Param of the module is trained by one Adam, whose
learning rate is a leaf of the optimiser state, so the runner can cut it without
recompiling the step.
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

    # --- the contract, once --------------------------------------------------------------
    def train_step(self, batch: Batch) -> dict[str, float]:
        self.model.train()
        out = self._train_step(self.model, self.optimizer, *self.inputs(batch))
        self.step += 1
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
