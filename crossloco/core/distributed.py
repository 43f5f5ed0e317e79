"""Data-parallel training on several devices of one host: ``torch.distributed``, one process per device.

Every process simulates its own share of the envs and keeps an identical copy of the networks. What must
stay identical is made so here, at the few points where the ranks' data meet:

* gradients of the policy, critic and mappers are averaged before clipping (:func:`average_gradients`),
  so every rank takes the same optimiser step (each rank's loss is a mean over an equal-sized shard,
  so the average is the gradient of the mean loss over all shards);
* per-mini-batch advantage statistics and the KL estimate that drives the adaptive learning rate are
  global (:func:`global_mean_std`, :func:`mean_over_ranks`);
* running normalisers merge the moments of all ranks' batches (:func:`global_moments`);
* a time limit's stop is decided together (:func:`any_rank`): the ranks' clocks differ.

With one process (or no process group) every helper is the identity, so single-device code pays nothing.
NCCL on CUDA (``NCCL_NVLS_ENABLE=0``: NVLink multicast off), gloo on the CPU (tests).
"""

from __future__ import annotations

import os

import torch
import torch.distributed as dist

__all__ = ["active", "rank", "world_size", "setup", "teardown", "average_gradients", "mean_over_ranks",
           "any_rank", "global_mean_std", "global_moments", "broadcast_module"]


def active() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def rank() -> int:
    return dist.get_rank() if active() else 0


def world_size() -> int:
    return dist.get_world_size() if active() else 1


def setup(rank_: int, world: int, backend: str, port: int) -> None:
    os.environ.setdefault("MASTER_ADDR", "127.0.0.1")
    os.environ["MASTER_PORT"] = str(port)
    os.environ.setdefault("NCCL_NVLS_ENABLE", "0")
    dist.init_process_group(backend, rank=rank_, world_size=world)


def teardown() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def average_gradients(params) -> None:
    """All-reduce the gradients of ``params`` to their mean over ranks (one flat buffer, one collective)."""
    if not active():
        return
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= dist.get_world_size()
    k = 0
    for g in grads:
        g.copy_(flat[k : k + g.numel()].view_as(g))
        k += g.numel()


def mean_over_ranks(x: torch.Tensor) -> torch.Tensor:
    if not active():
        return x
    y = x.detach().clone()
    dist.all_reduce(y)
    return y / dist.get_world_size()


def any_rank(flag: bool, device) -> bool:
    """Whether ``flag`` holds on any rank, the same answer on every rank (one collective): a decision that ends the
    loop must be shared, or a rank that goes on waits for the others at its next all-reduce."""
    if not active():
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0.0)


def global_mean_std(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and unbiased std of ``x`` over all ranks' samples (like ``x.mean(), x.std()`` on the union)."""
    if not active():
        return x.mean(), x.std()
    s = torch.stack([torch.tensor(float(x.numel()), device=x.device, dtype=x.dtype), x.sum(), x.square().sum()])
    dist.all_reduce(s)
    n, total, sq = s[0], s[1], s[2]
    mean = total / n
    var = (sq - n * mean * mean) / (n - 1)
    return mean, var.clamp(min=0).sqrt()


def global_moments(n: int, mean: torch.Tensor, var: torch.Tensor):
    """``(n, mean, biased var)`` of the union of every rank's batch, from each rank's own moments. With several
    ranks ``n`` comes back as a device tensor, so the rollout's normaliser updates need no host sync."""
    if not active():
        return n, mean, var
    count = torch.tensor(float(n), device=mean.device, dtype=mean.dtype)
    packed = torch.cat([count.view(1), (n * mean).reshape(-1), (n * (var + mean * mean)).reshape(-1)])
    dist.all_reduce(packed)
    total = packed[0]
    d = mean.numel()
    g_mean = (packed[1 : 1 + d] / total).view_as(mean)
    g_var = (packed[1 + d :] / total).view_as(var) - g_mean * g_mean
    return total.round().long(), g_mean, g_var.clamp(min=0)


def broadcast_module(module: torch.nn.Module, src: int = 0) -> None:
    """Make every rank's parameters and buffers rank ``src``'s."""
    if not active():
        return
    for t in list(module.parameters()) + list(module.buffers()):
        dist.broadcast(t.data, src)
