"""A data-parallel training run: ``crossloco train --gpus N`` spawns N processes, one :class:`~crossloco.learn.runner.Runner`
each (NCCL on CUDA, gloo on the CPU), which average their gradients and normaliser moments
(:mod:`crossloco.core.distributed`). The launching process holds the run folder's lock for the run; the workers do
not take it again."""

from __future__ import annotations

import socket

import torch
import torch.multiprocessing as mp

from crossloco.config import TrainConfig
from crossloco.core import distributed as dist

from .runner import Runner, seconds_left

__all__ = ["launch", "train_worker", "WorkerFailed"]


class WorkerFailed(RuntimeError):
    """A training process raised; the message is its exception's last line."""


def launch(cfg: TrainConfig, out_dir: str, processes: int, resume: bool, save_interval: int | None,
           deadline: float | None, init: tuple | None = None, learn_options: dict | None = None) -> None:
    """Run ``cfg`` in ``processes`` processes on a free loopback port until every one ends, or until the first
    iteration that ends past ``deadline`` (``time.monotonic()``, one clock for every process of the host; None: no
    limit), the workers' own setup included."""
    with socket.socket() as s:  # a free port for the process group's rendezvous
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    try:
        mp.spawn(train_worker, args=(processes, port, cfg, str(out_dir), resume, save_interval, deadline, print, init,
                                     {**(learn_options or {}), "lock": False}), nprocs=processes, join=True)
    except mp.ProcessRaisedException as exc:
        raise WorkerFailed(str(exc).strip().splitlines()[-1]) from None


def train_worker(rank: int, world: int, port: int, cfg: TrainConfig, out_dir: str, resume: bool,
                 save_interval: int | None, deadline: float | None, log=print, init: tuple | None = None,
                 learn_options: dict | None = None) -> None:
    """One process of a data-parallel run (``crossloco train --gpus N`` spawns N): NCCL on CUDA, gloo on the CPU.
    ``deadline``: as :func:`launch` takes it.
    ``init``: ``(state, source)`` for :meth:`Runner.init_from`; ``learn_options``: :meth:`Runner.learn`'s
    ``keep_last``, ``logger`` and ``lock``."""
    backend = "nccl" if cfg.env.device.startswith("cuda") else "gloo"
    if backend == "nccl":
        torch.cuda.set_device(rank)
    dist.setup(rank, world, backend, port)
    try:
        runner = Runner(cfg, out_dir, log=log)
        if resume:
            runner.resume()
        elif init is not None:
            runner.init_from(*init)
        runner.learn(cfg.num_iterations, save_interval, seconds_left(deadline), **(learn_options or {}))
    finally:
        dist.teardown()
