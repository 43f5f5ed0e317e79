"""Named sums on the device: a rollout's reward and episode statistics, an evaluation's per-episode sums.

A :class:`Tally` keeps one tensor ``(len(names), *shape)``; ``tally["falls"]`` is a view of its row, so named
updates and whole-buffer updates (one op per step, no host sync) write the same memory, and the buffer goes to an
all-reduce (``crossloco.core.distributed.mean_over_ranks``) as it is.
"""

from __future__ import annotations

import torch

__all__ = ["Tally"]


class Tally:
    """``Tally(names, shape=(), device=None)``: a zero sum of ``shape`` per name (``()``: a total; ``(N,)``: per env)."""

    def __init__(self, names, shape: tuple[int, ...] = (), device=None):
        self.names = tuple(names)
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"names must be distinct: {self.names}")
        self.buffer = torch.zeros(len(self.names), *shape, device=device)
        self._index = {k: i for i, k in enumerate(self.names)}

    def __getitem__(self, name: str) -> torch.Tensor:
        """The sum of ``name``: a view, writable in place (``tally["r_cpd"] += x``)."""
        return self.buffer[self._index[name]]

    def __setitem__(self, name: str, value) -> None:
        """Write ``value`` into ``name``'s sum (what ``tally[name] += x`` ends with: its own view, left as it is)."""
        row = self.buffer[self._index[name]]
        if not (torch.is_tensor(value) and value.data_ptr() == row.data_ptr() and value.shape == row.shape):
            row.copy_(value)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def add(self, values: dict[str, torch.Tensor]) -> None:
        """Add ``values`` (every name, each of the tally's shape) in one op."""
        self.buffer += torch.stack([values[k] for k in self.names])

    def add_sums(self, values: dict[str, torch.Tensor]) -> None:
        """Add each of ``values`` (every name, each ``(*shape, M)``) summed over its last dimension, in one op."""
        self.buffer += torch.stack([values[k] for k in self.names]).sum(-1)

    def floats(self, buffer: torch.Tensor | None = None) -> dict[str, float]:
        """name -> value of a scalar tally (or of ``buffer``, the tally's buffer transformed: all-reduced, scaled)."""
        return dict(zip(self.names, (self.buffer if buffer is None else buffer).tolist()))

    def numpy(self) -> dict:
        """name -> its sums as a NumPy array (one host copy)."""
        rows = self.buffer.cpu().numpy()
        return {k: rows[i] for k, i in self._index.items()}
