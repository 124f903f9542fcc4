"""Data-parallel training with PyTorch DDP over gloo that gives the model a single process
would give, up to floating-point noise. Training runs on the CPU (the cell's step is a few
small operators, and the state table and batches are CPU tensors), so the process group is
gloo on every machine: NCCL would refuse the CPU tensors on a host with a GPU.

Every rank walks the same batches (same seed). Each global batch is split into contiguous
chunks, one per rank; estimates, states and targets are all-gathered (with gradients), so every
rank computes the loss over the whole batch exactly as one process would, and keeps the whole
state table. The all-gather's backward sums the identical loss's gradients over ranks
(world_size x) and DDP averages them again: the update equals the single-process one.

Under ``torchrun --nproc_per_node N`` the environment (RANK, WORLD_SIZE, MASTER_ADDR) selects it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist

from polycepta.train.sampler import StepBatch


@dataclass
class World:
    rank: int = 0
    size: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @classmethod
    def current(cls) -> World:
        if "WORLD_SIZE" not in os.environ or int(os.environ["WORLD_SIZE"]) <= 1:
            return cls()
        if not dist.is_initialized():
            dist.init_process_group("gloo")
        return cls(rank=dist.get_rank(), size=dist.get_world_size())

    def wrap(self, model: torch.nn.Module) -> torch.nn.Module:
        if self.size == 1:
            return model
        return torch.nn.parallel.DistributedDataParallel(model)

    def _chunks(self, n: int) -> list[np.ndarray]:
        return np.array_split(np.arange(n), self.size)

    def shard(self, batches: Iterator[StepBatch]) -> Iterator[tuple[StepBatch, StepBatch]]:
        """(this rank's chunk, the whole batch) for every global batch."""
        for batch in batches:
            if self.size == 1:
                yield batch, batch
                continue
            rows = self._chunks(len(batch.object_index))[self.rank]
            yield (
                StepBatch(
                    batch.object_index[rows],
                    batch.x[rows],
                    batch.target[rows],
                    None if batch.x_rows is None else batch.x_rows[rows],
                    None if batch.target_rows is None else batch.target_rows[rows],
                ),
                batch,
            )

    def gather(self, *local: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Concatenate each tensor's chunks of all ranks in rank order, keeping gradients."""
        if self.size == 1:
            return local
        from torch.distributed.nn.functional import all_gather

        out = []
        for tensor in local:
            sizes = [0] * self.size
            sizes[self.rank] = len(tensor)
            sizes_t = torch.tensor(sizes)
            dist.all_reduce(sizes_t)
            width = int(sizes_t.max())
            pad = width - len(tensor)
            padded = (
                torch.cat([tensor, tensor.new_zeros(pad, *tensor.shape[1:])]) if pad else tensor
            )
            parts = all_gather(padded)
            out.append(torch.cat([p[: int(s)] for p, s in zip(parts, sizes_t, strict=True)]))
        return tuple(out)
