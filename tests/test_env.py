"""QuadrupedEnv on Warp's CPU backend: standing, random actions, resets, NaN handling, observations."""


import numpy as np
import pytest
import torch
import warp as wp

from crossloco.config import EnvConfig, override
from crossloco.kernels import terminations as term_k
from crossloco.sim.env import QuadrupedEnv

N = 16


@pytest.fixture(scope="module")
def env():
    return QuadrupedEnv(N, "cpu")


def _random_actions(env, steps, seed=0, scale=1.0):
    g = torch.Generator().manual_seed(seed)
    dones = 0
    for _ in range(steps):
        out = env.step(scale * (2 * torch.rand(env.num_envs, 12, generator=g) - 1))
        assert torch.isfinite(out.obs["s_r"]).all() and torch.isfinite(out.rewards["total"]).all()
        dones += int(out.dones.sum())
    return dones


def test_stands_for_4_seconds_with_zero_actions(env):
    env.reset()
    before = env.counts()["resets"]
    zeros = torch.zeros(N, 12)
    heights = []
    for _ in range(round(4.0 / env.cfg.policy_dt)):
        obs, rew, dones, info = env.step(zeros)
        heights.append(obs["p_r"][:, 0].clone())
        assert not dones.any(), info["term_bits"]
        assert torch.isfinite(obs["s_r"]).all()
    h = torch.stack(heights)
    assert h.min() > 0.25
    assert env.counts()["resets"] == before
    # every robot behaves the same: they are identical and start identically
    assert (h[-1].max() - h[-1].min()) < 1e-3


def test_random_actions_for_10_seconds_reset_and_count(env):
    env.reset()
    before = env.counts()
    dones = _random_actions(env, round(10.0 / env.cfg.policy_dt), scale=4.0)
    after = env.counts()
    assert dones > 0, "random actions at 4x scale should make some robots fall"
    assert after["resets"] - before["resets"] == dones
    assert after["nonfinite"] == before["nonfinite"]


def test_reset_of_a_subset_leaves_others_untouched(env):
    env.reset()
    _random_actions(env, 20, seed=1)
    q = wp.to_torch(env.state_0.joint_q).view(N, -1)
    qd = wp.to_torch(env.state_0.joint_qd).view(N, -1)
    q_before, qd_before, s_r_before = q.clone(), qd.clone(), env.obs["s_r"].clone()
    init = wp.to_torch(env.init_q).view(N, -1)
    env.reset(torch.tensor([2, 5]))
    others = [i for i in range(N) if i not in (2, 5)]
    assert torch.equal(q[others], q_before[others])
    assert torch.equal(qd[others], qd_before[others])
    assert torch.equal(env.obs["s_r"][others], s_r_before[others])
    assert torch.equal(q[[2, 5]], init[[2, 5]])
    assert torch.count_nonzero(qd[[2, 5]]) == 0
    assert torch.count_nonzero(env.obs["s_r"][[2, 5], 35:]) == 0  # previous action cleared


def test_per_env_episode_limit_times_out_exactly(env):
    """The motion library lowers each env's time-out to the steps left in its clip."""
    env.reset()
    limits = torch.tensor([3, 5] + [1000] * (N - 2), dtype=torch.int32)
    env.episode_limit_t.copy_(limits)
    ended = {}
    for step in range(1, 7):
        out = env.step(torch.zeros(N, 12))
        for i in torch.nonzero(out.dones).flatten().tolist():
            assert out.info["time_outs"][i], f"env {i} ended for {int(out.info['term_bits'][i])}, not time-out"
            ended.setdefault(i, []).append(step)
    assert ended == {0: [3, 6], 1: [5]}
    assert int(env.episode_step_t[0]) == 0 and int(env.episode_step_t[1]) == 1  # restarted at 6 and at 5
    env.episode_limit_t.fill_(env.cfg.max_episode_steps)


@pytest.mark.parametrize("value", [float("nan"), 1e7])  # 1e7 rad/s: finite, but past STATE_LIMIT
def test_nan_state_is_detected_counted_and_reset(env, value):
    env.reset()
    zeros = torch.zeros(N, 12)
    for _ in range(5):
        env.step(zeros)
    before = env.counts()["nonfinite"]
    wp.to_torch(env.state_0.joint_qd).view(N, -1)[3, 8] = value
    obs, rew, dones, info = env.step(zeros)
    assert dones[3] and dones.sum() == 1 and info["lost"][3] and info["lost"].sum() == 1
    assert env.counts()["nonfinite"] == before + 1
    assert rew["total"][3] == 0.0 or value == 1e7
    assert torch.isfinite(obs["s_r"]).all() and torch.isfinite(rew["total"]).all()
    for _ in range(25):  # the reset world simulates normally again (no poisoned solver state)
        obs, rew, dones, info = env.step(zeros)
        assert not dones.any()
    assert obs["p_r"][3, 0] > 0.3


def test_nonfinite_actions_are_replaced_and_counted(env):
    env.reset()
    a = torch.zeros(N, 12)
    a[4, 2] = float("inf")
    a[7, 0] = float("nan")
    before = env.counts()["nonfinite_actions"]
    obs, *_ = env.step(a)
    assert env.counts()["nonfinite_actions"] == before + 2
    assert torch.isfinite(obs["s_r"]).all()


def _quat_mul(a, b):  # xyzw
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack(
        [aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
         aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=1)


def _rotate(q, v):  # rotate v by unit quaternion q (xyzw)
    qv = np.concatenate([v, np.zeros((len(v), 1))], axis=1)
    conj = q * np.array([-1, -1, -1, 1])
    return _quat_mul(_quat_mul(q, qv), conj)[:, :3]


def test_observations_match_numpy_reference(env):
    env.reset()
    _random_actions(env, 30, seed=2)
    q = env.state_0.joint_q.numpy().reshape(N, -1).astype(np.float64)
    qd = env.state_0.joint_qd.numpy().reshape(N, -1).astype(np.float64)
    rot = q[:, 3:7] / np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    x, y, z, w = rot.T
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    yaw_q = np.stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    yaw_inv = yaw_q * np.array([-1, -1, -1, 1])
    local = _quat_mul(yaw_inv, rot)
    local *= np.where(local[:, 3:4] < 0, -1, 1)
    com = env.model.body_com.numpy()[0]
    v_origin = qd[:, :3] - np.cross(qd[:, 3:6], _rotate(rot, np.tile(com, (N, 1))))
    names = [l.rsplit("/", 1)[-1] for l in env.model.joint_label[: len(env.joint_names) + 1]]
    coords = [env.model.joint_q_start.numpy()[names.index(n)] for n in env.joint_names]
    dofs = [env.model.joint_qd_start.numpy()[names.index(n)] for n in env.joint_names]

    s_r = env.obs["s_r"].numpy()
    p_r = env.obs["p_r"].numpy()
    np.testing.assert_allclose(p_r, s_r[:, :17])
    np.testing.assert_allclose(s_r[:, 0], q[:, 2], atol=1e-6)
    np.testing.assert_allclose(s_r[:, 1:5], local, atol=1e-5)
    np.testing.assert_allclose(s_r[:, 5:17], q[:, coords], atol=1e-6)
    np.testing.assert_allclose(s_r[:, 17:20], _rotate(yaw_inv, v_origin), atol=1e-4)
    np.testing.assert_allclose(s_r[:, 20:23], _rotate(yaw_inv, qd[:, 3:6]), atol=1e-4)
    np.testing.assert_allclose(s_r[:, 23:35], qd[:, dofs], atol=1e-5)
    root = env.obs["root"].numpy()
    origin = env.env_origin.numpy()
    np.testing.assert_allclose(root[:, :2], q[:, :2] - origin[:, :2], atol=1e-5)
    np.testing.assert_allclose(root[:, 2:4], v_origin[:, :2], atol=1e-4)
    np.testing.assert_allclose(root[:, 4], yaw, atol=1e-5)
    # the heading-free orientation has no yaw left
    lx, ly, lz, lw = local.T
    np.testing.assert_allclose(np.arctan2(2 * (lw * lz + lx * ly), 1 - 2 * (ly * ly + lz * lz)), 0.0, atol=1e-5)


def test_torques_respect_effort_limits(env):
    env.reset()
    g = torch.Generator().manual_seed(3)
    for _ in range(10):
        env.step(20 * (2 * torch.rand(N, 12, generator=g) - 1))
        tau = wp.to_torch(env.tau)
        assert (tau.abs() <= torch.from_numpy(env.effort_limit) * (1 + 1e-5)).all()
        # r_tor (torque_term "torque", the default) is -||tau|| of those torques
        np.testing.assert_allclose(env.rewards["r_tor"].numpy(), -np.linalg.norm(tau.numpy(), axis=1), rtol=1e-5)
    assert (wp.to_torch(env.tau).abs().amax(0) > 0.9 * torch.from_numpy(env.effort_limit)).any()


def test_action_torque_term_penalises_the_clipped_action():
    """torque_term "action" (the paper's text, preset crossloco-paper): r_tor = -||a_t|| of the clipped action, not of
    the torques."""
    from crossloco.config import override

    env = QuadrupedEnv(cfg=override(EnvConfig(num_envs=N), reward__torque_term="action", action_clip=5.0))
    g = torch.Generator().manual_seed(4)
    for _ in range(3):
        a = 8 * (2 * torch.rand(N, 12, generator=g) - 1)
        env.step(a)
        want = -np.linalg.norm(np.clip(a.numpy(), -5.0, 5.0), axis=1)
        np.testing.assert_allclose(env.rewards["r_tor"].numpy(), want, rtol=1e-5)
        assert not np.allclose(want, -np.linalg.norm(wp.to_torch(env.tau).numpy(), axis=1), rtol=1e-2)
    with pytest.raises(ValueError, match="torque_term"):
        QuadrupedEnv(cfg=override(EnvConfig(num_envs=2), reward__torque_term="effort"))


def test_actions_move_joint_targets(env):
    env.reset()
    a = torch.zeros(N, 12)
    a[:, 1] = 1.0  # FR thigh
    target = env.control.joint_target_q
    env.step(a)
    idx = env._joint_coord[1]
    np.testing.assert_allclose(target.numpy().reshape(N, -1)[:, idx], 0.6 + 0.25, atol=1e-6)


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_envs"):
        QuadrupedEnv(0, "cpu")
    env = QuadrupedEnv(2, "cpu", EnvConfig(episode_length_s=0.1))
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(3, 12))
    for _ in range(4):  # 0.1 s = 5 policy steps: the 5th times out
        obs, rew, dones, info = env.step(torch.zeros(2, 12))
        assert not dones.any()
    obs, rew, dones, info = env.step(torch.zeros(2, 12))
    assert dones.all() and info["time_outs"].all()
    assert env.counts()["timeout"] == 2


def test_root_distance_kernel_matches_numpy():
    """TERM_ROOT_DISTANCE where the planar distance to s̄_root exceeds the limit, other bits kept."""

    rng = np.random.default_rng(3)
    n, limit = 4096, 1.5  # about half the pairs are farther
    root = rng.uniform(-1.5, 1.5, (n, 5)).astype(np.float32)
    ref = rng.uniform(-1.5, 1.5, (n, 5)).astype(np.float32)
    d = np.hypot(*(root[:, :2].astype(np.float64) - ref[:, :2]).T)
    keep = np.abs(d - limit) > 1e-4  # no float32 ties at the threshold
    bits0 = rng.choice([0, int(term_k.TERM_CONTACT), int(term_k.TERM_TIMEOUT)], n).astype(np.int32)
    term = wp.array(bits0, dtype=wp.int32, device="cpu")
    count = wp.zeros(1, dtype=wp.int64, device="cpu")
    wp.launch(term_k.root_distance, dim=n, inputs=[wp.array(root, device="cpu"), wp.array(ref, device="cpu"), limit],
              outputs=[term, count], device="cpu")
    far = d > limit
    flagged = (term.numpy() & int(term_k.TERM_ROOT_DISTANCE)) != 0
    assert np.array_equal(flagged[keep], far[keep])
    assert np.array_equal(term.numpy() & ~int(term_k.TERM_ROOT_DISTANCE), bits0)  # other bits untouched
    assert count.numpy()[0] == flagged.sum() and 0.2 * n < flagged.sum() < 0.8 * n


def test_flags_from_term_match_the_bits():
    """done (any bit), time_out (TERM_TIMEOUT), fall (any of FALL_BITS) and lost (overflow or non-finite) per env,
    and the reset mask, against NumPy's bit tests over every combination of the six termination bits."""
    bits = np.arange(64, dtype=np.int32)  # all combinations of the 6 bits
    n = len(bits)
    out = [wp.zeros(n, dtype=wp.int32, device="cpu")] + [wp.zeros(n, dtype=wp.bool, device="cpu") for _ in range(4)]
    wp.launch(term_k.flags_from_term, dim=n, inputs=[wp.array(bits, dtype=wp.int32, device="cpu")], outputs=out,
              device="cpu")
    reset, done, time_out, fall, lost = (a.numpy() for a in out)
    fall_bits = int(term_k.TERM_CONTACT) | int(term_k.TERM_LOW_BASE) | int(term_k.TERM_NONFINITE) | int(term_k.TERM_OVERFLOW)
    np.testing.assert_array_equal(reset, (bits != 0).astype(np.int32))
    np.testing.assert_array_equal(done, bits != 0)
    np.testing.assert_array_equal(time_out, (bits & int(term_k.TERM_TIMEOUT)) != 0)
    np.testing.assert_array_equal(fall, (bits & fall_bits) != 0)
    np.testing.assert_array_equal(lost, (bits & (int(term_k.TERM_OVERFLOW) | int(term_k.TERM_NONFINITE))) != 0)
    assert not fall[int(term_k.TERM_ROOT_DISTANCE)] and not fall[int(term_k.TERM_TIMEOUT)]  # neither is a fall


def test_root_distance_terminates_tracking_failures_not_falls():
    """With max_root_distance set, a standing robot whose s̄_root is 0.7 m away ends (and is reset and counted);
    one 0.3 m away goes on; neither is a fall. On by default at 1 m; 0 turns it off (the paper)."""
    assert EnvConfig().max_root_distance == 1.0  # CrossLoco's code ends episodes at 1.73 m
    env = QuadrupedEnv(4, "cpu", EnvConfig(num_envs=4, max_root_distance=0.5))
    env.reset()
    zeros = torch.zeros(4, 12)
    env.step(zeros)
    start = env.obs["root"].clone()
    ref = start.clone()
    ref[0, 0] += 0.3
    ref[1, 1] -= 0.7
    ref[2, :2] += torch.tensor([0.42, 0.42])  # 0.59 m along the diagonal
    ref[3, 4] += 3.0  # a heading error alone is not a distance
    env.root_reference.copy_(ref)
    obs, rew, dones, info = env.step(zeros)
    assert dones.tolist() == [False, True, True, False]
    assert (info["term_bits"][1:3] == int(term_k.TERM_ROOT_DISTANCE)).all()
    assert not info["falls"].any() and not info["time_outs"].any()
    assert env.counts()["root_distance"] == 2
    assert torch.allclose(obs["root"][1:3, :2], torch.zeros(2, 2), atol=0.02)  # reset to the env origin


def test_solver_iteration_limits_are_counted_not_printed(capfd):
    """A world-step that exhausts MuJoCo Warp's iterations is counted (counts()["solver_iteration_limit"]) and not
    printed: MuJoCo Warp's own warning would print one line per world and step."""
    env = QuadrupedEnv(cfg=override(EnvConfig(num_envs=4), solver__iterations=1, solver__ls_iterations=1))
    gen = torch.Generator().manual_seed(0)
    capfd.readouterr()
    for _ in range(10):
        env.step(torch.empty(4, env.num_joints).uniform_(-2.0, 2.0, generator=gen))
    out, err = capfd.readouterr()
    assert env.counts()["solver_iteration_limit"] > 0
    assert "iterations limit reached" not in out + err


@pytest.mark.parametrize("randomized", [False, True])
def test_the_cpu_graph_steps_exactly_as_the_eager_step(randomized):
    """On the CPU the step is replayed as a Warp CPU graph (``env.cpu_graph``, the default), which launches no kernel
    from Python. The reference is the same env stepped eagerly: with the same seed and actions, falls and resets
    included (and pushes, latency and friction drawn inside the graph when randomised), every observation, reward
    and termination bit must be the same."""
    cfg = EnvConfig()
    if randomized:
        cfg = override(cfg, randomization__enabled=True, randomization__push_interval_s=(0.1, 0.3))
    envs = {g: QuadrupedEnv(6, "cpu", cfg=override(cfg, cpu_graph=g), seed=3) for g in (False, True)}
    gen = torch.Generator().manual_seed(0)
    ended = 0
    for t in range(40):
        a = 3.0 * (2 * torch.rand(6, 12, generator=gen) - 1)  # hard enough to topple some envs
        out = {g: env.step(a) for g, env in envs.items()}
        for key in ("s_r", "root"):
            torch.testing.assert_close(out[True].obs[key], out[False].obs[key], rtol=0, atol=1e-6, msg=f"step {t}: {key}")
        torch.testing.assert_close(out[True].rewards["total"], out[False].rewards["total"], rtol=0, atol=1e-6)
        assert torch.equal(out[True].info["term_bits"], out[False].info["term_bits"]), f"step {t}"
        ended += int(out[False].dones.sum())
    assert envs[True]._graph is not None and envs[False]._graph is None  # the replayed path was the one tested
    assert ended > 0  # resets were replayed too
