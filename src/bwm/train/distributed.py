"""torch.distributed glue: `torchrun --nproc-per-node N -m bwm train ...`.

Each rank steps its own environments; rank 0's initial parameters are broadcast, gradients are
averaged after every backward pass, and the KL that steers the learning rate is averaged too, so
every rank keeps identical parameters. NCCL on GPUs, gloo on the CPU. Without torchrun every
function here is a no-op.
"""

from __future__ import annotations

import os

import torch.distributed as tdist
from torch import Tensor, nn


def is_distributed() -> bool:
    """True inside an initialised process group."""
    return tdist.is_available() and tdist.is_initialized()


def init_from_env(device: str) -> None:
    """Join the process group torchrun describes in the environment (WORLD_SIZE > 1)."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not is_distributed():
        backend = "nccl" if device.startswith("cuda") else "gloo"
        tdist.init_process_group(backend=backend)


def rank() -> int:
    """This process's rank (0 without a group)."""
    return tdist.get_rank() if is_distributed() else 0


def world_size() -> int:
    """Number of processes (1 without a group)."""
    return tdist.get_world_size() if is_distributed() else 1


def broadcast_parameters(module: nn.Module) -> None:
    """Copy rank 0's parameters and buffers to every rank."""
    if is_distributed():
        for t in list(module.parameters()) + list(module.buffers()):
            tdist.broadcast(t.data, src=0)


def average_gradients(module: nn.Module) -> None:
    """All-reduce and average gradients in place."""
    if not is_distributed():
        return
    n = world_size()
    for p in module.parameters():
        if p.grad is not None:
            tdist.all_reduce(p.grad, op=tdist.ReduceOp.SUM)
            p.grad.div_(n)


def _sum(x: Tensor) -> Tensor:
    """A detached copy of x summed over ranks."""
    y = x.detach().clone()
    tdist.all_reduce(y, op=tdist.ReduceOp.SUM)
    return y


def mean(x: Tensor) -> Tensor:
    """Mean of a scalar over ranks."""
    return _sum(x) / world_size() if is_distributed() else x


def sum_fn():
    """A function summing a tensor over ranks, or None without a group."""
    return _sum if is_distributed() else None


def barrier() -> None:
    """Wait for every rank."""
    if is_distributed():
        tdist.barrier()
