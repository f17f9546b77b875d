"""The PyTorch plumbing every torch method shares, written once: seeding, threads and the
device, FLOP counting, gradient norms, the optimiser, state and compilation.

A torch method subclasses TorchMethod and writes only what is its own: ``build`` (its
networks), ``losses`` (a dict of scalar tensors with "loss", the one minimised) and
``predict_positions``; ``after_step`` is a hook for updates outside the optimiser. Every
network returned by ``build`` is trained by one Adam over its parameters that require a
gradient, moved to the device in channels_last layout, saved and restored as a whole.

A teacher-student method builds its teacher with ``ema_copy(student)`` (a copy the
optimiser leaves alone) and moves it in ``after_step`` with ``ema_update``; the schedules
are in bench/teacher.py.
"""

from __future__ import annotations

import copy
import os

import numpy as np
import torch

from bench.api import Batch, DataInfo, Method
from bench.config import cache_dir
from bench.sdk import nets_torch as nets
from bench.sdk import torch_compile


def pick_device(requested: str) -> torch.device:
    if requested == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if requested == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("--device cuda was asked for but torch sees no CUDA device")
    return torch.device(requested)


def start(run, seed: int) -> torch.device:
    """Seed torch, set its CPU threads (the cores this process may use unless the run says
    otherwise, so parallel sweep workers do not oversubscribe) and pick the device."""
    torch.manual_seed(seed)
    torch.set_num_threads(run.threads or len(os.sched_getaffinity(0)))
    return pick_device(run.device)


def count_training_flops(step, *args) -> float:
    """FLOPs of one forward+backward call of ``step`` (counted by torch, not estimated)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        step(*args)
    return float(counter.get_total_flops())


def gradient_norms(module: torch.nn.Module, loss: torch.Tensor) -> dict[str, float]:
    module.zero_grad(set_to_none=True)
    loss.backward()
    norms = {name: 0.0 if p.grad is None else p.grad.norm().item()
             for name, p in module.named_parameters() if p.requires_grad}
    module.zero_grad(set_to_none=True)
    return norms


def ema_copy(network: torch.nn.Module) -> torch.nn.Module:
    """A copy of ``network`` whose parameters take no gradient, so the optimiser (which
    trains only parameters that require one) and gradient checks leave it alone."""
    teacher = copy.deepcopy(network)
    for parameter in teacher.parameters():
        parameter.requires_grad_(False)
    return teacher


@torch.no_grad()
def ema_update(teacher: torch.nn.Module, student: torch.nn.Module, alpha: float) -> None:
    """teacher <- alpha * teacher + (1 - alpha) * student for every parameter; buffers
    (batch-norm running statistics) are copied from the student, which the teacher's
    normalisation then follows."""
    for t, s in zip(teacher.parameters(), student.parameters(), strict=True):
        t.mul_(alpha).add_(s, alpha=1 - alpha)
    for t, s in zip(teacher.buffers(), student.buffers(), strict=True):
        t.copy_(s)


class TorchMethod(Method):
    framework = "torch"

    def __init__(self, run, options, data: DataInfo):
        super().__init__(run, options, data)
        self.device = start(run, data.seed)
        self.networks = torch.nn.ModuleDict(self.build(data)).to(
            self.device, memory_format=torch.channels_last)
        self.optimizer = torch.optim.Adam(
            [p for p in self.networks.parameters() if p.requires_grad], lr=run.lr)
        if run.compile == "auto":  # from this machine's verdict (torch_compile.py)
            wanted, self.compile_reason = torch_compile.auto_compiles(
                cache_dir(run), torch_compile.verdict_key(run.method, self.device),
                run.max_steps)
        else:
            wanted, self.compile_reason = run.compile == "on", run.compile
        self.compiled = wanted and torch_compile.compile_networks(
            self.networks, self.device, cache_dir(run))
        # bf16 autocast for the networks' matmuls and convolutions; weights, optimiser
        # state and the losses stay fp32.
        self.autocast = torch.autocast(self.device.type, torch.bfloat16,
                                       enabled=run.precision == "bf16")

    # --- what a method writes ------------------------------------------------------------
    def build(self, data: DataInfo) -> dict[str, torch.nn.Module]:
        raise NotImplementedError

    def losses(self, batch: Batch) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def predict_positions(self, images: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def after_step(self, batch: Batch) -> None:
        """Called after every optimiser step."""

    def positions_and_uncertainty(self, images: torch.Tensor):
        """(positions, uncertainty) tensors from one forward pass: what a method with
        ``has_uncertainty`` writes instead of only ``predict_positions``."""
        raise NotImplementedError

    # --- helpers for methods -------------------------------------------------------------
    def tensor(self, array: np.ndarray) -> torch.Tensor:
        """A numpy batch on the device: NHWC images become NCHW (channels_last) tensors."""
        if array.ndim == 4:
            return nets.to_nchw(array, self.device)
        return torch.from_numpy(array).to(self.device)

    # --- the contract, once --------------------------------------------------------------
    def eager(self):
        """Where compiled networks must run eagerly: evaluation, decoding, diagnostics."""
        return torch_compile.eager()

    def train_step(self, batch: Batch) -> dict[str, float]:
        self.networks.train()
        with self.autocast:
            losses = self.losses(batch)
        self.optimizer.zero_grad(set_to_none=True)
        losses["loss"].backward()
        self.optimizer.step()
        self.step += 1
        self.after_step(batch)
        return {name: value.item() for name, value in losses.items()}

    def set_learning_rate(self, learning_rate: float) -> None:
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate

    @torch.no_grad()
    def predict(self, images: np.ndarray) -> np.ndarray:
        self.networks.eval()
        with self.eager(), self.autocast:
            return self.predict_positions(self.tensor(images)).float().cpu().numpy()

    @torch.no_grad()
    def predict_with_uncertainty(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.networks.eval()
        with self.eager(), self.autocast:
            positions, uncertainty = self.positions_and_uncertainty(self.tensor(images))
        return positions.float().cpu().numpy(), uncertainty.float().cpu().numpy()

    def state(self) -> dict[str, np.ndarray]:
        return {name: value.detach().cpu().numpy().copy()
                for name, value in self.networks.state_dict().items()}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        self.networks.load_state_dict({name: torch.from_numpy(np.array(value))
                                       for name, value in state.items()})

    def trainable_arrays(self) -> list[np.ndarray]:
        return [p.detach().cpu().numpy().copy() for group in self.optimizer.param_groups
                for p in group["params"]]

    def gradient_norms(self, batch: Batch) -> dict[str, float]:
        self.networks.train()
        with self.eager(), self.streams_kept():
            return gradient_norms(self.networks, self.losses(batch)["loss"])

    def flops_per_step(self, batch: Batch) -> float:
        self.networks.train()
        # the counter sees eager operators, not inductor kernels
        with self.eager(), self.streams_kept():
            return count_training_flops(lambda: self.losses(batch)["loss"].backward())

    def numerics(self) -> dict[str, str]:
        return {"threads": str(torch.get_num_threads()),
                "compile": "inductor" if self.compiled else "eager",
                "compile_reason": self.compile_reason,
                "precision": self.run.precision, "device": str(self.device),
                "cpu_capability": torch.backends.cpu.get_cpu_capability(),
                "torch_version": torch.__version__}
