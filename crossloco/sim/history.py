"""The short history of s_r that a policy trained with ``env.s_r_history`` = k reads after its other inputs.

``h_t = [s_r(t-1) | s_r(t-2) | ... | s_r(t-k)]`` (k x 47, newest first): the s_r of the last k policy steps as
the policy read them. At an episode's start, before k steps have passed, the missing ones are the first state's
s_r (a robot standing still has that history). Training (crossloco/sim/task.py), ``crossloco drive`` and
``crossloco sim2sim`` keep it with this one class, so that every runner of a policy builds the same input; a
controller on a robot does the same (the policy's JSON, ``observation.s_r_history``).
"""

from __future__ import annotations

import torch

__all__ = ["SRHistory"]


class SRHistory:
    """``SRHistory(num_envs, steps, s_r_dim, device)``: the last ``steps`` s_r of each env in one buffer
    (N, steps, s_r_dim) allocated once, updated in place (a CUDA graph replays its address)."""

    def __init__(self, num_envs: int, steps: int, s_r_dim: int, device="cpu"):
        if steps < 1:
            raise ValueError(f"an s_r history needs at least one step, got {steps}")
        self.buffer = torch.zeros(num_envs, steps, s_r_dim, device=device)

    @classmethod
    def starting_at(cls, s_r: torch.Tensor, steps: int) -> SRHistory | None:
        """The history of ``steps`` entries of the envs of ``s_r`` (N, s_r_dim) at an episode's start (every entry
        ``s_r``), on its device; None for 0 steps (a policy that reads none)."""
        if not steps:
            return None
        history = cls(s_r.shape[0], steps, s_r.shape[1], s_r.device)
        history.restart(s_r)
        return history

    def push(self, s_r: torch.Tensor) -> None:
        """The step ends: ``s_r`` (N, s_r_dim), what the policy read this step, becomes the newest entry."""
        self.buffer.copy_(torch.cat([s_r[:, None], self.buffer[:, :-1]], dim=1))

    def restart(self, s_r: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Envs ``mask`` (bool (N,); None: all) start an episode at ``s_r``: every entry becomes it."""
        start = s_r[:, None].expand_as(self.buffer)
        if mask is None:
            self.buffer.copy_(start)
        else:
            self.buffer.copy_(torch.where(mask[:, None, None], start, self.buffer))

    def flat(self) -> torch.Tensor:
        """(N, steps * s_r_dim): the policy input's ``s_r_history`` group."""
        return self.buffer.flatten(1)
