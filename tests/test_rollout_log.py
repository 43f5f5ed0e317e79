"""The rollout's statistics reduced once after the rollout equal the step-by-step bookkeeping (a NumPy loop)."""

import numpy as np
import torch

from crossloco.learn.rollout_log import RolloutLog


def _step_by_step(reward, done, fell, base, ref, ep_len0):
    """What the rollout used to do at every step: count the ended episodes and their lengths as they come."""
    ep_len = ep_len0.astype(np.float64).copy()
    episodes = steps = falls = 0.0
    for t in range(len(done)):
        ep_len += 1
        episodes += done[t].sum()
        steps += (ep_len * done[t]).sum()
        falls += fell[t].sum()
        ep_len *= 1 - done[t]
    return reward.sum(), episodes, steps, falls, base.sum(), ref.sum(), ep_len


def test_the_reduction_equals_the_step_by_step_counts():
    rng = np.random.default_rng(0)
    T, N = 24, 300
    for p_done in (0.0, 0.05, 0.5, 1.0):  # no episode ends, a few, many, every step
        reward = rng.normal(size=(T, N)).astype(np.float32)
        done = (rng.random((T, N)) < p_done).astype(np.float32)
        fell = done * (rng.random((T, N)) < 0.5)
        base, ref = rng.random((T, N)).astype(np.float32), rng.random((T, N)).astype(np.float32)
        ep_len0 = rng.integers(0, 500, N).astype(np.float32)  # carried in from the rollouts before
        log = RolloutLog(("reward",), T, N)
        for t in range(T):
            log.write(t, {"reward": torch.from_numpy(reward[t]), "done": torch.from_numpy(done[t] > 0),
                          "fell": torch.from_numpy(fell[t] > 0), "base_distance": torch.from_numpy(base[t]),
                          "reference_distance": torch.from_numpy(ref[t])})
        sums, ep, ep_len = log.reduce(torch.from_numpy(ep_len0))
        r, episodes, steps, falls, b, rf, ep_len_ref = _step_by_step(reward, done, fell, base, ref, ep_len0)
        assert abs(float(sums["reward"]) - r) < 1e-3 * max(1.0, abs(r))
        assert float(ep["episodes"]) == episodes and float(ep["falls"]) == falls
        assert float(ep["episode_steps"]) == steps  # whole numbers: exact
        assert abs(float(ep["base_distance"]) - b) < 1e-2 and abs(float(ep["reference_distance"]) - rf) < 1e-2
        np.testing.assert_array_equal(ep_len.numpy(), ep_len_ref)
