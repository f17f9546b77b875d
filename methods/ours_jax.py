"""Ours in JAX/Flax (flax.nnx + optax): the same model, loss and outputs as ours_torch.

The training step is one jitted function over (model, optimizer, batch); networks and
initialisation mirror the PyTorch ones so that weights can be copied across (see
tests/test_parity.py). The perceptual loss is PyTorch-only: its VGG16 weights come as a
PyTorch file, and this method never imports torch.
"""

from __future__ import annotations

import numpy as np

from bench.config import ConfigError, cache_dir
from methods.base import Batch, Method


def _jax():
    import jax  # imported lazily so that listing methods stays framework-free

    return jax


class OursModel:
    """f_v, f_e and f_d as one nnx module, built lazily to keep imports light."""

    @staticmethod
    def build(image_size: int, width: int, points: int, seed: int):
        import jax
        from flax import nnx

        from methods import nets_jax as nets

        class Model(nnx.Module):
            def __init__(self, rngs):
                self.viewpoint = nets.ConvEncoder(image_size, width, 3, rngs)
                self.encoder = nets.ConvEncoder(image_size, width, 3 * points, rngs)
                self.decoder = nets.ConvDecoder(image_size, width, 3 * points, rngs)

            def reconstruct(self, source, camera_positions):
                code = self.encoder(source).reshape(source.shape[0], -1, 3)
                return self.decoder(nets.rotate_points(code, camera_positions)
                                    .reshape(source.shape[0], -1))

        # JAX's default threefry generator costs seconds of XLA compilation per distinct
        # weight shape on a CPU (about 30 s for this model); "rbg" draws from the same
        # distributions and compiles in a fraction of a second.
        return Model(nnx.Rngs(jax.random.key(seed, impl="rbg")))


def ours_losses(model, images, positions, source, target, weight, recon_fn):
    """The loss of methods/ours_torch.py: a shared f_v pass, then both terms."""
    import jax.numpy as jnp

    from methods import nets_jax as nets

    predicted = model.viewpoint(jnp.concatenate([images, target]))
    n = images.shape[0]
    supervised = nets.position_loss(predicted[:n], positions) if n else jnp.zeros(())
    recon = recon_fn(model.reconstruct(source, predicted[n:]), target)
    return supervised + weight * recon, {"supervised": supervised, "reconstruction": recon}


class OursJax(Method):
    name = "ours_jax"
    framework = "jax"
    supports_unsupervised = True

    def init(self, example: Batch, seed: int) -> None:
        jax = _jax()
        import optax
        from flax import nnx

        from methods import nets_jax as nets

        if self.run.recon_loss not in nets.RECON_LOSSES:
            raise ConfigError(f"ours_jax supports --recon-loss {', '.join(nets.RECON_LOSSES)}"
                              f"; the perceptual loss is PyTorch-only (use --method ours)")
        if not jax.config.jax_compilation_cache_dir:
            # Every run of a sweep compiles the same step for the same shapes; XLA's
            # persistent cache lets the second and later runs skip that compilation.
            jax.config.update("jax_compilation_cache_dir", str(cache_dir(self.run) / "xla"))
        if self.run.device == "cuda" and jax.default_backend() != "gpu":
            raise RuntimeError("--device cuda was asked for but JAX sees no GPU "
                               "(install jax[cuda12])")
        size = example.pair_source.shape[1]
        self.model = OursModel.build(size, self.run.width, self.run.points, seed)
        # The learning rate is a leaf of the optimizer state, so the runner can cut it
        # without recompiling the step.
        adam = optax.inject_hyperparams(optax.adam)(learning_rate=self.run.lr)
        self.optimizer = nnx.Optimizer(self.model, adam, wrt=nnx.Param)
        recon_fn = nets.RECON_LOSSES[self.run.recon_loss]

        def loss_fn(model, images, positions, source, target, weight):
            return ours_losses(model, images, positions, source, target, weight, recon_fn)

        @nnx.jit(donate_argnums=(0, 1))
        def train_step(model, optimizer, images, positions, source, target, weight):
            (loss, parts), grads = nnx.value_and_grad(loss_fn, has_aux=True)(
                model, images, positions, source, target, weight)
            optimizer.update(model, grads)
            return {"loss": loss, **parts}

        @nnx.jit
        def grads_fn(model, images, positions, source, target, weight):
            return nnx.grad(lambda m: loss_fn(m, images, positions, source, target,
                                              weight)[0])(model)

        self._train_step, self._grads, self._loss_fn = train_step, grads_fn, loss_fn
        self._predict = nnx.jit(lambda model, images: model.viewpoint(images))
        self._synth = nnx.jit(lambda model, images, cams: model.reconstruct(images, cams))

    def _arrays(self, batch: Batch):
        return (batch.images, batch.positions, batch.pair_source, batch.pair_target,
                np.float32(batch.recon_weight))

    def train_step(self, batch: Batch) -> dict[str, float]:
        self.model.train()
        out = self._train_step(self.model, self.optimizer, *self._arrays(batch))
        return {name: float(value) for name, value in out.items()}

    def set_learning_rate(self, learning_rate: float) -> None:
        variable = self.optimizer.opt_state.hyperparams["learning_rate"]
        variable[...] = _jax().numpy.asarray(learning_rate, variable[...].dtype)

    def predict(self, images: np.ndarray) -> np.ndarray:
        self.model.eval()
        return np.asarray(self._predict(self.model, images))

    def synthesize(self, images: np.ndarray, positions: np.ndarray) -> np.ndarray:
        import jax.numpy as jnp

        self.model.eval()
        out = [self._synth(self.model, images, jnp.broadcast_to(cam, (len(images), 3)))
               for cam in np.asarray(positions, np.float32)]
        return np.stack([np.asarray(o) for o in out], axis=1)

    def state(self):
        from flax import nnx

        _, state = nnx.split(self.model)
        return _jax().tree_util.tree_map(np.asarray, nnx.to_pure_dict(state))

    def load_state(self, state) -> None:
        from flax import nnx

        graph, current = nnx.split(self.model)
        nnx.replace_by_pure_dict(current, state)
        nnx.update(self.model, current)

    def gradient_norms(self, batch: Batch) -> dict[str, float]:
        from flax import nnx

        self.model.train()
        grads = self._grads(self.model, *self._arrays(batch))
        flat = nnx.to_flat_state(grads)
        return {".".join(map(str, path)): float(np.linalg.norm(np.asarray(leaf[...])))
                for path, leaf in flat}

    def flops_per_step(self, batch: Batch) -> float:
        """XLA's count for the forward and backward pass."""
        from flax import nnx

        jax, loss_fn = _jax(), self._loss_fn
        graph, state = nnx.split(self.model)

        def gradients(state, *arrays):
            return jax.grad(lambda s: loss_fn(nnx.merge(graph, s), *arrays)[0])(state)

        # The count of the lowered (not yet optimised) graph: compiling it just to count
        # would cost as long as compiling the training step itself.
        cost = jax.jit(gradients).lower(state, *self._arrays(batch)).cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        return float(cost.get("flops", float("nan")))
