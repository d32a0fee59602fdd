"""Data parallelism across Train workers: gather raw contexts, average gradients (as DDP does).

Stage-2 methods take several optimiser steps on different sub-networks per iteration (BCQ-style
VAE / critic / actor), which DDP's one-forward-one-backward contract does not fit; averaging the
flattened gradients with one all-reduce per optimiser step is the same arithmetic as DDP.
"""

from __future__ import annotations

import torch
import torch.distributed as dist


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def average_gradients(grads: list[torch.Tensor | None]) -> None:
    """In place: every gradient becomes its mean over workers (one all-reduce of a flat buffer)."""
    present = [g for g in grads if g is not None]
    if not present:
        return
    flat = torch.cat([g.reshape(-1) for g in present])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    flat /= dist.get_world_size()
    offset = 0
    for g in present:
        g.copy_(flat[offset:offset + g.numel()].view_as(g))
        offset += g.numel()


def make_gather(counts: list[int]):
    """A function (K_local, ...) -> (K, ...) concatenating every worker's block in rank order.

    `counts[r]` is how many tasks rank r owns; blocks are padded to the largest for all_gather.
    """
    largest = max(counts)

    def gather(local: torch.Tensor) -> torch.Tensor:
        pad = largest - local.shape[0]
        if pad:
            local = torch.cat([local, local.new_zeros(pad, *local.shape[1:])])
        parts = [torch.empty_like(local) for _ in counts]
        dist.all_gather(parts, local.contiguous())
        return torch.cat([p[:c] for p, c in zip(parts, counts)])

    return gather


def broadcast_parameters(module: torch.nn.Module) -> None:
    """Rank 0's parameters and buffers on every worker (DDP does this at construction)."""
    for tensor in list(module.parameters()) + list(module.buffers()):
        dist.broadcast(tensor.data, src=0)


def gather_objects(obj):
    """Every rank's `obj`, in rank order (on every rank)."""
    out = [None] * dist.get_world_size()
    dist.all_gather_object(out, obj)
    return out
