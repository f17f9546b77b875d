"""Copy the weights of a PyTorch 'ours' into a JAX 'ours_jax' (for parity checks).

Layouts: convolutions OIHW -> HWIO, dense layers (out, in) -> (in, out), batch-norm
weight/bias/running statistics -> scale/bias/mean/var. Imports both frameworks, so only
tests and benchmarks use it.
"""

from __future__ import annotations

import jax.numpy as jnp
from torch import nn


def _array(tensor):
    return jnp.asarray(tensor.detach().cpu().numpy())


def _conv(torch_conv: nn.Conv2d, jax_conv) -> None:
    jax_conv.kernel.set_value(_array(torch_conv.weight.permute(2, 3, 1, 0)))
    if torch_conv.bias is not None:
        jax_conv.bias.set_value(_array(torch_conv.bias))


def _norm(torch_bn: nn.BatchNorm2d, jax_bn) -> None:
    jax_bn.scale.set_value(_array(torch_bn.weight))
    jax_bn.bias.set_value(_array(torch_bn.bias))
    jax_bn.mean.set_value(_array(torch_bn.running_mean))
    jax_bn.var.set_value(_array(torch_bn.running_var))


def _linear(torch_fc: nn.Linear, jax_fc) -> None:
    jax_fc.kernel.set_value(_array(torch_fc.weight.T))
    jax_fc.bias.set_value(_array(torch_fc.bias))


def _conv_blocks(torch_seq: nn.Sequential, jax_layers) -> None:
    convs = [m for m in torch_seq if isinstance(m, nn.Conv2d)]
    norms = [m for m in torch_seq if isinstance(m, nn.BatchNorm2d)]
    if not (len(convs) == len(norms) == len(jax_layers)):
        raise ValueError("the PyTorch and JAX networks differ in depth")
    for conv, norm, layer in zip(convs, norms, jax_layers, strict=True):
        _conv(conv, layer.conv)
        _norm(norm, layer.norm)


def copy_encoder(torch_net, jax_net) -> None:
    _conv_blocks(torch_net.features, jax_net.layers)
    _linear(torch_net.fc, jax_net.fc)


def copy_decoder(torch_net, jax_net) -> None:
    _linear(torch_net.fc, jax_net.fc)
    _conv_blocks(torch_net.features, jax_net.layers)
    _conv(torch_net.to_rgb, jax_net.to_rgb)
    if torch_net.colour is not None:
        _linear(torch_net.colour[0], jax_net.colour_in)
        _linear(torch_net.colour[2], jax_net.colour_out)


def copy_ours(torch_method, jax_method) -> None:
    """Make ``jax_method``'s networks equal to ``torch_method``'s (optimiser left fresh)."""
    copy_encoder(torch_method.networks.viewpoint, jax_method.model.viewpoint)
    copy_encoder(torch_method.networks.encoder, jax_method.model.encoder)
    copy_decoder(torch_method.networks.decoder, jax_method.model.decoder)
