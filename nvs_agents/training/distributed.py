"""Data-parallel training under ``torchrun``: the process group, batch shards, gathered state.

``torchrun --nproc-per-node N $(which nvs-train) ...`` starts N processes with ``WORLD_SIZE``,
``RANK`` and ``LOCAL_RANK`` set; :func:`from_env` joins them into one group (gloo on CPU, nccl
on CUDA, one GPU per process). Every process draws the same global batch from the shared data
stream and trains on its own contiguous shard of it, and DistributedDataParallel averages the
gradients, so N processes take the steps one process would take with that batch (the presets'
batch sizes are the global ones). Without ``WORLD_SIZE`` (or with 1) nothing here is used.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


@dataclass(frozen=True)
class Distributed:
    """This process's place in the run: rank, number of processes and its device."""

    rank: int = 0
    world: int = 1
    device: torch.device = torch.device("cpu")

    @property
    def main(self) -> bool:
        """Whether this process writes the checkpoint, curves and progress bar."""
        return self.rank == 0

    def check_batch(self, name: str, size: int) -> None:
        """A global batch must split evenly over the processes."""
        if size % self.world:
            raise ValueError(f"{name} {size} does not split over {self.world} processes: make it a multiple of "
                             f"{self.world}")

    def shard(self, value: Any) -> Any:
        """This process's contiguous share of a global batch (tensors, and dicts or tuples of them)."""
        if self.world == 1:
            return value
        if isinstance(value, dict):
            return {k: self.shard(v) for k, v in value.items()}
        if isinstance(value, tuple):
            return tuple(self.shard(v) for v in value)
        if isinstance(value, torch.Tensor) and value.dim() > 0:
            return value.chunk(self.world)[self.rank]
        return value

    def seed(self, seed: int) -> int:
        """The seed of this process's own random streams (dropout, noise): ``seed`` on rank 0."""
        if self.rank == 0:
            return seed
        return int(np.random.SeedSequence([seed, self.rank]).generate_state(1)[0])

    def mean(self, values: dict[str, float]) -> dict[str, float]:
        """Each value averaged over the processes (for the logged losses)."""
        if self.world == 1 or not values:
            return values
        keys = sorted(values)
        t = torch.tensor([values[k] for k in keys], dtype=torch.float64, device=self.device)
        torch.distributed.all_reduce(t)
        return {k: float(v) / self.world for k, v in zip(keys, t.tolist())}

    def gather(self, obj: Any) -> list[Any]:
        """``obj`` of every process, in rank order (on every process)."""
        if self.world == 1:
            return [obj]
        out: list[Any] = [None] * self.world
        torch.distributed.all_gather_object(out, obj)
        return out

    def wrap(self, module: torch.nn.Module) -> torch.nn.Module:
        """``module`` under DistributedDataParallel (itself in a single process)."""
        if self.world == 1:
            return module
        from torch.nn.parallel import DistributedDataParallel

        ids = [self.device.index] if self.device.type == "cuda" else None
        return DistributedDataParallel(module, device_ids=ids, find_unused_parameters=True)

    def close(self) -> None:
        """Leave the process group (a no-op in a single process)."""
        if self.world > 1 and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def from_env(device: torch.device) -> Distributed:
    """The run's :class:`Distributed` from torchrun's environment; joins the process group."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Distributed(device=device)
    if not torch.distributed.is_available():
        raise RuntimeError("WORLD_SIZE is set but this torch build has no torch.distributed")
    if device.type == "cuda":
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    if not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return Distributed(torch.distributed.get_rank(), torch.distributed.get_world_size(), device)
