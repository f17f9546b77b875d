"""Patches + matmul against XLA's convolution, per layer, forward and backward.

    .venv/bin/python scripts/probes/jax_patch_conv.py

For each 3x3 layer shape of the default profile at 128 images, times the gradient of
sum(y²) with `jax.lax.conv_general_dilated` and with `nets_jax.PatchConv`'s lowering,
and prints the speed-up: where it is above 1, `nets_jax.lowered_as_patches` should
say yes.
"""

import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from methods import nets_jax

LAYERS = {"32px-3to8-s1": (32, 3, 8, 1), "32px-8to8-s1": (32, 8, 8, 1),
          "32px-8to8-s2": (32, 8, 8, 2), "16px-16to16-s1": (16, 16, 16, 1),
          "16px-16to16-s2": (16, 16, 16, 2), "8px-32to32-s2": (8, 32, 32, 2),
          "4px-64to64-s2": (4, 64, 64, 2)}


def timed(layer, x, rounds: int = 20) -> float:
    graph, state = nnx.split(layer)
    grad = jax.jit(jax.grad(lambda s, x: (nnx.merge(graph, s)(x) ** 2).sum(), (0, 1)))
    jax.block_until_ready(grad(state, x))
    tick = time.perf_counter()
    for _ in range(rounds):
        jax.block_until_ready(grad(state, x))
    return (time.perf_counter() - tick) / rounds * 1000


def main() -> None:
    rng = np.random.default_rng(0)
    for name, (side, cin, cout, stride) in LAYERS.items():
        settings = dict(strides=stride, padding=nets_jax.PAD, use_bias=False)
        x = jnp.asarray(rng.random((128, side, side, cin), dtype=np.float32))
        conv = timed(nnx.Conv(cin, cout, (3, 3), rngs=nnx.Rngs(0), **settings), x)
        patches = timed(nets_jax.PatchConv(cin, cout, (3, 3), rngs=nnx.Rngs(0), **settings), x)
        print(f"{name}: XLA conv {conv:.1f} ms, patches {patches:.1f} ms, "
              f"speed-up {conv / patches:.2f}")


if __name__ == "__main__":
    main()
