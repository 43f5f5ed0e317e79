"""The rollout's statistics reduced once after the rollout equal the step-by-step bookkeeping (a NumPy loop)."""

import numpy as np
import torch

from crossloco.learn.rollout_log import RolloutLog


def _step_by_step(reward, done, falls, time_outs, lost, v_base, v_ref, ep_len0, speed):
    """What the rollout used to do at every step: sum the rewards of the steps not lost, count the ended episodes,
    their lengths and the falls (ends that were not time-outs) as they come, and the distances over the locomotion
    steps (s̄_root at ``speed`` or faster, the env not ended)."""
    ep_len = ep_len0.astype(np.float64).copy()
    episodes = steps = n_falls = base = ref = 0.0
    for t in range(len(done)):
        ep_len += 1
        episodes += done[t].sum()
        steps += (ep_len * done[t]).sum()
        n_falls += (falls[t] & ~time_outs[t]).sum()
        moving = (v_ref[t] >= speed) & ~done[t]
        base += (v_base[t] * moving).sum()
        ref += (v_ref[t] * moving).sum()
        ep_len *= 1 - done[t]
    return reward[~lost].sum(), episodes, steps, n_falls, base, ref, ep_len


def test_the_reduction_equals_the_step_by_step_counts():
    rng = np.random.default_rng(0)
    T, N = 24, 300
    for p_done in (0.0, 0.05, 0.5, 1.0):  # no episode ends, a few, many, every step
        reward = rng.normal(size=(T, N)).astype(np.float32)
        done = rng.random((T, N)) < p_done
        falls = done & (rng.random((T, N)) < 0.5)
        time_outs = done & (rng.random((T, N)) < 0.4)  # some ends both: a time-out is never a fall
        lost = done & (rng.random((T, N)) < 0.1)  # the solver overflowed or the state went non-finite: NaN terms
        reward[lost] = np.nan
        v_base, v_ref = (0.5 * rng.random((T, N))).astype(np.float32), (0.5 * rng.random((T, N))).astype(np.float32)
        ep_len0 = rng.integers(0, 500, N).astype(np.float32)  # carried in from the rollouts before
        log = RolloutLog(("reward",), T, N, locomotion_speed=0.2)
        for t in range(T):
            log.write(t, {"reward": torch.from_numpy(reward[t]), "done": torch.from_numpy(done[t]),
                          "falls": torch.from_numpy(falls[t]), "time_outs": torch.from_numpy(time_outs[t]),
                          "lost": torch.from_numpy(lost[t]),
                          "v_base": torch.from_numpy(v_base[t]), "v_ref": torch.from_numpy(v_ref[t])})
        sums, ep, ep_len = log.reduce(torch.from_numpy(ep_len0))
        r, episodes, steps, n_falls, b, rf, ep_len_ref = _step_by_step(reward, done, falls, time_outs, lost, v_base,
                                                                      v_ref, ep_len0, 0.2)
        assert abs(float(sums["reward"]) - r) < 1e-3 * max(1.0, abs(r))
        assert float(ep["episodes"]) == episodes and float(ep["falls"]) == n_falls
        assert float(ep["lost"]) == lost.sum() and np.array_equal(log.lost().numpy(), lost)
        assert float(ep["episode_steps"]) == steps  # whole numbers: exact
        assert 0 < rf or p_done == 1.0  # the threshold splits the steps, so the distances are not all 0
        assert abs(float(ep["base_distance"]) - b) < 1e-2 and abs(float(ep["reference_distance"]) - rf) < 1e-2
        np.testing.assert_array_equal(ep_len.numpy(), ep_len_ref)
