"""Everything a method author imports, in one package (docs/writing_a_method.md).

Framework-free, from here: the contract (``Method``, ``Batch`` and its parts,
``DataInfo``, ``NoOptions``), the one way to validate a method's options
(``check_ranges``, raising ``ConfigError``), the shared perturbations
(``Perturbation``, ``perturbation_option``, ``WEAK``, ``STRONG``), the teacher schedules
(``ema_rate``, ``sigmoid_rampup``, ``linear_rampup``) and the look-at geometry.

By framework, from the submodules (importing one never imports the other framework):

- ``bench.sdk.torch_base``: ``TorchMethod`` and its hooks, ``ema_copy``, ``ema_update``;
  ``bench.sdk.nets_torch``, ``bench.sdk.losses_torch``: the shared networks and losses;
- ``bench.sdk.jax_base``: ``JaxMethod`` and its hooks, ``ema_copy``, ``ema_update``;
  ``bench.sdk.nets_jax``: the shared flax.nnx networks;
- ``bench.sdk.testing``: ``check_method``, the contract's checks, as the project's own
  tests run them.
"""

from bench.api import (
    NEEDS,
    STREAMS,
    Batch,
    DataInfo,
    Labelled,
    Method,
    NoOptions,
    Pairs,
    Unlabelled,
    check_ranges,
)
from bench.augment import STRONG, WEAK, Perturbation, perturbation_option
from bench.errors import ConfigError
from bench.geometry import (
    camera_position,
    jax_look_at_rotation,
    look_at_rotation,
    torch_look_at_rotation,
)
from bench.teacher import ema_rate, linear_rampup, sigmoid_rampup

__all__ = ["NEEDS", "STREAMS", "STRONG", "WEAK", "Batch", "ConfigError", "DataInfo",
           "Labelled", "Method", "NoOptions", "Pairs", "Perturbation", "Unlabelled",
           "camera_position", "check_ranges", "ema_rate", "jax_look_at_rotation",
           "linear_rampup", "look_at_rotation", "perturbation_option", "sigmoid_rampup",
           "torch_look_at_rotation"]
