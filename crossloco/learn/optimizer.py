"""The optimiser of the PPO and mapper updates: Adam, fused and capturable, so that a CUDA graph
(:mod:`crossloco.learn.cuda_graph`) may replay its step, and the loading of older checkpoints' Adam state into it."""

from __future__ import annotations

import torch

__all__ = ["adam", "load_adam_state"]


def adam(params, lr) -> torch.optim.Adam:
    """The updates' Adam: fused (one kernel per step, CPU and CUDA alike) and capturable (a graph may replay it)."""
    return torch.optim.Adam(params, lr=lr, fused=True, capturable=True)


def load_adam_state(optimizer: torch.optim.Adam, state: dict) -> None:
    """``optimizer.load_state_dict(state)``, then back to :func:`adam`'s settings: checkpoints from before them saved
    a foreach, non-capturable Adam whose step counters live on the host."""
    optimizer.load_state_dict(state)
    for group in optimizer.param_groups:
        group.update(fused=True, capturable=True, foreach=None)
        for p in group["params"]:
            st = optimizer.state.get(p, {})
            if "step" in st:
                st["step"] = st["step"].to(device=p.device, dtype=torch.float32)
