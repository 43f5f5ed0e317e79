"""The rollout's per-step statistics, stored as they come and reduced once after the rollout.

During a rollout each policy step writes one row of ``(channels, N)`` into a ``(T, channels, N)`` buffer with one
``torch.stack`` of what the step gave, as it came (the reward, every logged reward term, whether the env's episode
ended, fell or timed out, and the planar speeds of the base and of s̄_root), instead of a dozen small reductions
per step. :meth:`RolloutLog.reduce` then gives the sums the logger needs in a few ops over the whole buffer: the
reward sums over the steps that were not lost (a lost step, the solver overflowed or the state went non-finite, has
terms that are not physics, NaN among them), the lost steps, the falls (ends that were not time-outs), the distances over the locomotion steps (s̄_root at ``locomotion_speed`` or
faster, the episode not ended: an ended env's base is the reset one), and the episode lengths from the done flags
(a running maximum over time, no host sync):

    len_t = t - s_t,  s_t = the last step u < t whose episode ended (-1 - L0 if none: L0 steps carried in),

summed over the steps whose episode ended; the length carried out is T - 1 - (the last ended step) (L0 + T if none).
"""

from __future__ import annotations

import torch

from crossloco.config import LOCOMOTION_SPEED

__all__ = ["RolloutLog"]

EPISODE_CHANNELS = ("done", "falls", "time_outs", "lost", "v_base", "v_ref")


class RolloutLog:
    """``RolloutLog(terms, steps, num_envs, device)``: ``terms`` the summed reward channels (e.g. "reward" and every
    term name), then :data:`EPISODE_CHANNELS` (the bools done / falls / time_outs / lost and the planar speeds v_base /
    v_ref [m/s], whose sums over the locomotion steps are the two distances over the policy step dt)."""

    def __init__(self, terms, steps: int, num_envs: int, device=None, locomotion_speed: float = LOCOMOTION_SPEED):
        self.terms = tuple(terms)
        self.locomotion_speed = locomotion_speed
        self.channels = (*self.terms, *EPISODE_CHANNELS)
        self.buffer = torch.zeros(steps, len(self.channels), num_envs, device=device)
        self._steps = torch.arange(steps, device=device, dtype=torch.float32)[:, None]

    def write(self, t: int, values: dict[str, torch.Tensor]) -> None:
        """Step ``t``'s values, one ``(N,)`` tensor per channel (bools as 0/1), in one op."""
        torch.stack([values[k].float() if values[k].dtype == torch.bool else values[k] for k in self.channels],
                    out=self.buffer[t])

    def lost(self) -> torch.Tensor:
        """(T, N) bool: the steps written lost (their outcome is not physics)."""
        return self.buffer[:, self.channels.index("lost")] > 0

    def reduce(self, ep_len: torch.Tensor) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], torch.Tensor]:
        """(the reward channels summed over the steps and envs that were not lost, the episode sums — "episodes",
        "episode_steps", "falls", "lost", "base_distance", "reference_distance" — and each env's running episode
        length after the rollout), given ``ep_len`` (N,), the steps each env's episode had before it. All
        0-dimensional tensors on the device."""
        n_terms = len(self.terms)
        done, falls, time_outs, lost, v_base, v_ref = self.buffer[:, n_terms:].unbind(dim=1)
        kept = torch.where(lost[:, None] > 0, 0.0, self.buffer[:, :n_terms])  # where, not a product: NaN x 0 is NaN
        totals = torch.cat([kept.sum(dim=(0, 2)), done.sum()[None]])  # the reward channels and the ends
        sums = dict(zip(self.terms, totals[:n_terms]))
        moving = (v_ref >= self.locomotion_speed) & (done == 0)
        T = done.shape[0]
        before = -1.0 - ep_len[None]  # where each env's running episode "ended" before the rollout
        marks = torch.where(done > 0, self._steps.expand_as(done), before.expand_as(done))
        last_incl = torch.cummax(marks, dim=0).values  # the last ended step u <= t
        last_excl = torch.cat([before, last_incl[:-1]], dim=0)  # ... u < t
        lengths = self._steps - last_excl
        ep = {"episodes": totals[n_terms], "episode_steps": (lengths * done).sum(), "falls": (falls * (1 - time_outs)).sum(),
              "lost": lost.sum(), "base_distance": (v_base * moving).sum(), "reference_distance": (v_ref * moving).sum()}
        return sums, ep, (T - 1) - last_incl[-1]
