"""A dispatch mode that counts the torch ops which make the host wait for a GPU."""

from __future__ import annotations

import torch
from torch.utils._python_dispatch import TorchDispatchMode

SYNC_OPS = ("_local_scalar_dense", "nonzero", "masked_select", "unique", "_unique2", "is_nonzero")
"""Data-dependent ops: their result (or its size) depends on tensor values."""


class CountSyncs(TorchDispatchMode):
    """Counts the ops of `SYNC_OPS`, and indexing by a bool mask, dispatched inside it.

    On the CPU, `x[mask]` reaches the dispatcher as `index` with a bool index (it calls
    `nonzero` inside the kernel, unseen); on CUDA the same op waits for the device.
    """

    def __init__(self) -> None:
        super().__init__()
        self.counts: dict[str, int] = {}

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = func.__name__.split(".")[0]
        if name in ("index", "index_put", "index_put_") and any(
            isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in args[1] or ()
        ):
            name = "bool_index"
        if name in (*SYNC_OPS, "bool_index"):
            self.counts[name] = self.counts.get(name, 0) + 1
        return func(*args, **(kwargs or {}))
