"""Multi-process data-parallel training under ``torchrun``.

``torchrun --nproc_per_node N savo train ...`` starts N processes with
RANK / WORLD_SIZE / LOCAL_RANK / MASTER_ADDR set. :func:`setup` joins the
process group (NCCL on CUDA, gloo on CPU) and pins each rank to its GPU.
Every rank builds the same networks from the same seed and rank 0's weights
are broadcast; after each backward pass :func:`average_gradients` averages the
gradients over the ranks in flattened buckets (one all-reduce each), which is
what DistributedDataParallel does, done explicitly because a step has two
separate backward passes (generator, then critic) over partly shared modules
and a batch may be skipped on every rank at once (``--skip-nonfinite``),
neither of which DDP's reducer hooks allow. As with DDP, rank 0's buffers
(BatchNorm statistics) are broadcast after each step. Only rank 0 writes logs
and checkpoints.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Dict, Iterable, Optional

import torch
import torch.distributed as dist

from savo.util.runtime import resolve_device


@dataclass(frozen=True)
class DistContext:
    """This process's place in the job: rank, world size, device."""

    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    initialized: bool

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def setup(device_name: str) -> DistContext:
    """Join the torchrun process group if WORLD_SIZE > 1; return this process's context."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = resolve_device(device_name, local_rank)  # cuda: this rank's GPU
    initialized = False
    if world > 1 and not dist.is_initialized():
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
        initialized = True
    return DistContext(rank, world, local_rank, device, initialized)


def cleanup(ctx: DistContext) -> None:
    """Leave the process group this module joined."""
    if ctx.initialized and dist.is_initialized():
        dist.destroy_process_group()


def broadcast_module(module: torch.nn.Module, ctx: DistContext) -> None:
    """Copy rank 0's parameters and buffers to every rank."""
    if not ctx.distributed:
        return
    with torch.no_grad():
        for tensor in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(tensor.data, src=0)


def broadcast_buffers(module: torch.nn.Module, ctx: DistContext) -> None:
    """Copy rank 0's buffers (BatchNorm statistics) to every rank, as DDP does each step."""
    if not ctx.distributed:
        return
    with torch.no_grad():
        for tensor in module.buffers():
            dist.broadcast(tensor.data, src=0)


def average_gradients(params: Iterable[torch.nn.Parameter], ctx: DistContext, bucket_mb: float = 16.0) -> None:
    """Average the gradients of ``params`` over the ranks (flattened buckets, one all-reduce each)."""
    if not ctx.distributed:
        return
    grads = [p.grad for p in params if p.grad is not None]
    limit = int(bucket_mb * 2 ** 20)
    bucket, size = [], 0
    for g in grads + [None]:
        if g is not None:
            bucket.append(g)
            size += g.numel() * g.element_size()
        if bucket and (g is None or size >= limit):
            flat = torch.cat([b.reshape(-1) for b in bucket])
            dist.all_reduce(flat)
            flat /= ctx.world_size
            offset = 0
            for b in bucket:
                b.copy_(flat[offset:offset + b.numel()].view_as(b))
                offset += b.numel()
            bucket, size = [], 0


def all_true(flag: bool, ctx: DistContext) -> bool:
    """Whether ``flag`` holds on every rank."""
    if not ctx.distributed:
        return flag
    t = torch.tensor([0 if flag else 1], device=ctx.device if ctx.device.type == "cuda" else "cpu")
    dist.all_reduce(t)
    return int(t.item()) == 0


def mean_values(values: Dict[str, float], ctx: DistContext) -> Dict[str, float]:
    """Average a dict of floats over the ranks (every rank passes the same keys)."""
    if not ctx.distributed or not values:
        return values
    keys = list(values)  # every rank builds the dict in the same order
    t = torch.tensor([values[k] for k in keys], dtype=torch.float64,
                     device=ctx.device if ctx.device.type == "cuda" else "cpu")
    dist.all_reduce(t)
    t /= ctx.world_size
    return {k: float(v) for k, v in zip(keys, t.tolist())}


def broadcast_object(obj: Optional[object], ctx: DistContext) -> object:
    """Rank 0's ``obj`` on every rank (used to share an error found by rank 0)."""
    if not ctx.distributed:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]
