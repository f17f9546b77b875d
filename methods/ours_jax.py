"""Ours in JAX/Flax (flax.nnx + optax): the same model, loss and outputs as ours_torch.

The model is one nnx module and the training step one jitted function over (model,
optimizer, batch), as in Flax's own examples. Networks and initialisation mirror the
PyTorch ones so that weights can be copied across (tests/test_parity.py). The perceptual
loss is PyTorch-only: its VGG16 weights come as a PyTorch file, and this method never
imports torch.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx

from bench.api import Batch, DataInfo, Method
from bench.config import cache_dir
from bench.errors import ConfigError
from methods import nets_jax as nets
from methods.ours_options import OursOptions, recon_weight

ONE_THREAD_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


class OursModel(nnx.Module):
    """f_v, f_e and f_d."""

    def __init__(self, image_size: int, width: int, points: int, rngs: nnx.Rngs,
                 dtype=None, colour_offset: bool = True):
        self.viewpoint = nets.ConvEncoder(image_size, width, 3, rngs, dtype)
        self.encoder = nets.ConvEncoder(image_size, width, 3 * points, rngs, dtype)
        self.decoder = nets.ConvDecoder(image_size, width, 3 * points, rngs, dtype,
                                        colour_offset)

    def reconstruct(self, source, camera_positions):
        code = self.encoder(source).reshape(source.shape[0], -1, 3)
        return self.decoder(nets.rotate_points(code, camera_positions)
                            .reshape(source.shape[0], -1))


def ours_losses(model, images, positions, source, target_input, target, weight, recon_fn):
    """The loss of methods/ours_torch.py: a shared f_v pass, then both terms."""
    predicted = model.viewpoint(jnp.concatenate([images, target_input]))
    n = images.shape[0]
    supervised = nets.position_loss(predicted[:n], positions) if n else jnp.zeros(())
    recon = recon_fn(model.reconstruct(source, predicted[n:]), target)
    return supervised + weight * recon, {"supervised": supervised, "reconstruction": recon}


def flat_keys(state) -> list[tuple[str, object]]:
    return [(".".join(map(str, path)), leaf) for path, leaf in nnx.to_flat_state(state)]


@dataclass(frozen=True)
class OursJaxOptions(OursOptions):
    """The options of ours; the perceptual loss is PyTorch-only (its weights are a PyTorch
    file and this method never imports torch)."""

    def __post_init__(self):
        super().__post_init__()
        if self.recon_loss not in nets.RECON_LOSSES:
            raise ConfigError(f"ours_jax supports recon_loss {', '.join(nets.RECON_LOSSES)}; "
                              f"the perceptual loss is PyTorch-only (use --method ours)")


class OursJax(Method):
    name = "ours_jax"
    report_order = 21
    framework = "jax"
    supports_unsupervised = True
    has_decoder = True
    Options = OursJaxOptions

    def __init__(self, run, options, data: DataInfo):
        super().__init__(run, options, data)
        flags = os.environ.get("XLA_FLAGS", "")
        if run.threads == 1 and "xla_cpu_multi_thread_eigen" not in flags:
            # One thread, as torch gets: read when XLA's CPU backend starts (the first
            # computation of this process), so a sweep's one-thread cells stay one thread.
            os.environ["XLA_FLAGS"] = f"{flags} {ONE_THREAD_XLA_FLAGS}".strip()
        if not jax.config.jax_compilation_cache_dir:
            # Every run of a sweep compiles the same step for the same shapes; XLA's
            # persistent cache lets the second and later runs skip that compilation.
            jax.config.update("jax_compilation_cache_dir", str(cache_dir(run) / "xla"))
        if run.device == "cuda" and jax.default_backend() != "gpu":
            raise RuntimeError("--device cuda was asked for but JAX sees no GPU "
                               "(install jax[cuda12])")
        # JAX's default threefry generator costs seconds of XLA compilation per distinct
        # weight shape on a CPU (about 30 s for this model); "rbg" draws from the same
        # distributions and compiles in a fraction of a second.
        rngs = nnx.Rngs(jax.random.key(data.seed, impl="rbg"))
        dtype = jnp.bfloat16 if run.precision == "bf16" else None  # None: fp32 throughout
        self.model = OursModel(data.image_size, run.width, options.points, rngs, dtype,
                               options.colour_offset)
        # The learning rate is a leaf of the optimizer state, so the runner can cut it
        # without recompiling the step.
        adam = optax.inject_hyperparams(optax.adam)(learning_rate=run.lr)
        self.optimizer = nnx.Optimizer(self.model, adam, wrt=nnx.Param)
        self.recon_fn = nets.RECON_LOSSES[options.recon_loss]
        self.recon_weight = recon_weight(options.lam, data.labelled_images,
                                         data.unlabelled_images)

        def loss_fn(model, *arrays):
            return ours_losses(model, *arrays, self.recon_fn)

        @nnx.jit(donate_argnums=(0, 1))
        def train_step(model, optimizer, *arrays):
            (loss, parts), grads = nnx.value_and_grad(loss_fn, has_aux=True)(model, *arrays)
            optimizer.update(model, grads)
            return {"loss": loss, **parts}

        @nnx.jit
        def grads_fn(model, *arrays):
            return nnx.grad(lambda m: loss_fn(m, *arrays)[0])(model)

        self._train_step, self._grads, self._loss_fn = train_step, grads_fn, loss_fn
        self._predict = nnx.jit(lambda model, images: model.viewpoint(images))
        self._decode = nnx.jit(lambda model, images, cams: model.reconstruct(images, cams))

    def _arrays(self, batch: Batch):
        return (batch.images, batch.positions, batch.pair_source, batch.pair_target_input,
                batch.pair_target, np.float32(self.recon_weight))

    def train_step(self, batch: Batch) -> dict[str, float]:
        self.model.train()
        out = self._train_step(self.model, self.optimizer, *self._arrays(batch))
        return {name: float(value) for name, value in out.items()}

    def set_learning_rate(self, learning_rate: float) -> None:
        variable = self.optimizer.opt_state.hyperparams["learning_rate"]
        variable[...] = jnp.asarray(learning_rate, variable[...].dtype)

    def predict(self, images: np.ndarray) -> np.ndarray:
        self.model.eval()
        return np.asarray(self._predict(self.model, images))

    def run_metrics(self) -> dict[str, float]:
        return {"recon_weight": self.recon_weight}

    def numerics(self) -> dict[str, str]:
        one_thread = "xla_cpu_multi_thread_eigen=false" in os.environ.get("XLA_FLAGS", "")
        return {"threads": "1" if one_thread else str(len(os.sched_getaffinity(0))),
                "compile": "xla", "precision": self.run.precision,
                "device": jax.default_backend(),
                "jax_version": jax.__version__}

    def decode(self, images: np.ndarray, positions: np.ndarray) -> np.ndarray:
        self.model.eval()
        return np.asarray(self._decode(self.model, images, np.asarray(positions, np.float32)))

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
        grads = self._grads(self.model, *self._arrays(batch))
        return {key: float(np.linalg.norm(np.asarray(leaf[...])))
                for key, leaf in flat_keys(grads)}

    def flops_per_step(self, batch: Batch) -> float:
        """XLA's count for the forward and backward pass."""
        loss_fn = self._loss_fn
        graph, state = nnx.split(self.model)

        def gradients(state, *arrays):
            return jax.grad(lambda s: loss_fn(nnx.merge(graph, s), *arrays)[0])(state)

        # The count of the lowered (not yet optimised) graph: compiling it just to count
        # would cost as long as compiling the training step itself.
        cost = jax.jit(gradients).lower(state, *self._arrays(batch)).cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        return float(cost.get("flops", float("nan")))
