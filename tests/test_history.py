"""The s_r history of ``env.s_r_history`` (crossloco/sim/history.py): the buffer against a plain list reference, and
every runner of a policy (training's task, ``crossloco drive``, ``crossloco sim2sim``) feeding the policy the s_r it
read on the previous steps, newest first, restarted at each episode's start; the layout and the exported JSON."""

import json

import numpy as np
import pytest
import torch

from crossloco.learn.checkpoint import load_policy, save_policy
from crossloco.learn.runner import Runner, make_config
from crossloco.sim.history import SRHistory
from crossloco.sim.layout import policy_input_dim, policy_input_groups, s_r_dim
from crossloco.sim.task import CrossLocoTask

SMALL = dict(network__actor_hidden=(16, 16), network__critic_hidden=(16, 16), network__mapper_hidden=(16, 16))
K = 3
S = s_r_dim()


def expected(seen: list[np.ndarray], k: int) -> np.ndarray:
    """The history after ``seen`` (the s_r read since the episode began, the current one last): the k before the
    current one, newest first, the first one repeated where the episode is younger than k steps."""
    return np.concatenate([seen[max(len(seen) - 1 - j, 0)] for j in range(1, k + 1)])


def check_inputs(obs: list[np.ndarray], starts: list[np.ndarray], k: int) -> int:
    """``obs[t]`` (N, D): the policy inputs of steps t = 0.., ``starts[t]`` (N,) bool: env began an episode at t. The
    s_r columns of each step are the reference's sequence; returns how many entries were checked."""
    n, groups = obs[0].shape[0], policy_input_groups(obs[0].shape[1] - (1 + k) * S - 3, True, history=k)
    hist = groups["s_r_history"]
    checked = 0
    for e in range(n):
        seen: list[np.ndarray] = []
        for t, o in enumerate(obs):
            if starts[t][e]:
                seen = []
            seen.append(o[e, :S])
            np.testing.assert_allclose(o[e, hist], expected(seen, k), rtol=0, atol=1e-6, err_msg=f"env {e}, step {t}")
            checked += 1
    return checked


def test_the_buffer_shifts_newest_first_and_a_restart_fills_it_with_the_first_state():
    g = torch.Generator().manual_seed(0)
    h = SRHistory(4, K, 5)
    first = torch.randn(4, 5, generator=g)
    h.restart(first)
    seen = [[first[e].numpy()] for e in range(4)]
    for t in range(7):
        h.push(torch.from_numpy(np.stack([s[-1] for s in seen])))
        now = torch.randn(4, 5, generator=g)
        restart = torch.tensor([t == 2, False, t % 3 == 0, False])
        h.restart(now, restart)
        for e in range(4):
            seen[e] = [now[e].numpy()] if restart[e] else seen[e] + [now[e].numpy()]
            np.testing.assert_array_equal(h.flat()[e].numpy(), expected(seen[e], K))
    with pytest.raises(ValueError, match="at least one step"):
        SRHistory(2, 0, 5)


def test_the_layout_appends_the_history_after_e_root():
    groups = policy_input_groups(188, True, history=2)
    assert groups["e_root"] == slice(235, 238) and groups["s_r_history"] == slice(238, 238 + 2 * 47)
    assert policy_input_dim(188, True, history=2) == 238 + 94 and "s_r_history" not in policy_input_groups(188, True)
    from crossloco.export.policy import observation_layout

    plain, with_history = observation_layout(root_error=True), observation_layout(root_error=True, history=2)
    assert with_history["parts"][: len(plain["parts"])] == plain["parts"]  # the history only appends
    assert with_history["size"] == 332 and with_history["groups"]["s_r_history"] == [238, 332]
    assert [p["name"] for p in with_history["parts"][-2:]] == ["s_r_history[0]", "s_r_history[1]"]
    assert with_history["s_r_history"] == 2 and plain["s_r_history"] == 0


def test_the_tasks_input_holds_the_noisy_s_r_of_the_last_steps_and_restarts_with_each_episode():
    """Observation noise on (the history is what the actor read, not the true state) and 5-step episodes, so that
    envs restart during the check; the reference is the input's own s_r columns, step by step."""
    cfg = make_config("crossloco", env__num_envs=5, env__s_r_history=K, env__episode_length_s=0.1,
                      env__randomization__enabled=True, **SMALL)
    task = CrossLocoTask(cfg)
    assert task.num_obs == policy_input_dim(task.motion.x_h_dim, True, history=K)
    g = torch.Generator().manual_seed(1)
    obs, starts = [task.observations().numpy().copy()], [np.ones(5, bool)]
    for _ in range(12):
        o, _, dones, _ = task.step(torch.rand(5, 12, generator=g) * 2 - 1)
        obs.append(o.numpy().copy())
        starts.append(dones.numpy().copy())
    assert sum(s.sum() for s in starts[1:]) >= 5  # every env restarted at least once on the way
    assert not np.allclose(obs[-1][:, :S], task.env.obs["s_r"].numpy())  # the noisy copy
    assert check_inputs(obs, starts, K) == 5 * 13
    # a resumed run keeps the history (the task's checkpoint state); the next step is the same
    other = CrossLocoTask(cfg)
    other.load_state_dict(task.state_dict())
    np.testing.assert_array_equal(other.history.buffer.numpy(), task.history.buffer.numpy())


def test_a_run_with_history_trains_and_its_export_names_the_history(tmp_path):
    from crossloco.export.policy import export_policy, metadata_path

    cfg = make_config("crossloco", env__num_envs=4, env__s_r_history=2, **SMALL)
    runner = Runner(cfg, tmp_path / "run", log=lambda s: None)
    row = runner.learn(1, save_interval=1)
    assert np.isfinite(row["value_loss"])
    assert runner.ppo.storage.obs.shape[-1] == runner.task.num_obs == 238 + 2 * S
    path = save_policy(runner.state_dict(), tmp_path / "policy.pt")
    loaded_cfg, ac, _ = load_policy(path)
    assert loaded_cfg.env.s_r_history == 2 and ac.actor[0].in_features == 238 + 2 * S
    result = export_policy(path, tmp_path / "policy.ts")
    meta = json.loads(metadata_path(result.model).read_text())
    assert meta["observation"]["s_r_history"] == 2 and meta["observation"]["groups"]["s_r_history"] == [238, 332]
    assert meta["model"]["input"]["shape"] == ["batch", 332]


def test_drive_feeds_the_history_of_every_control_step():
    from crossloco.apps.drive import DriveController, FeatureStream, replay
    from crossloco.config import EnvConfig, NetworkConfig
    from crossloco.learn.networks import ActorCritic
    from crossloco.sim.env import QuadrupedEnv
    from tests.test_drive import OFFSETS, _line
    from tests.test_motion import make_clip, rigid_motion

    env = QuadrupedEnv(cfg=EnvConfig(num_envs=1, device="cpu", episode_length_s=1e6, s_r_history=K))
    n_obs = policy_input_dim(188, True, history=K)
    policy = ActorCritic(n_obs, n_obs, 12, NetworkConfig(actor_hidden=(16,), critic_hidden=(16,)))
    inputs, starts, last_done = [], [], [False]
    act, step = policy.act_inference, env.step

    def recording_act(obs, noise=None):
        inputs.append(obs.numpy().copy())
        starts.append(np.array([len(inputs) == 1 or bool(last_done[0])]))
        return act(obs, noise)

    def recording_step(a):
        result = step(a)
        last_done[0] = bool(result.dones[0])
        return result

    policy.act_inference, env.step = recording_act, recording_step
    ctl = DriveController(policy, env, FeatureStream(OFFSETS, stale_s=0.2))
    clip = make_clip(rigid_motion(40, 50.0, lambda t: 0.0, lambda t: np.array([0.5 * t, 0.0, 0.0])))
    replay(ctl, [_line(k / 50.0, clip.canonical[k]) for k in range(40)], emit=lambda c: None)
    assert len(inputs) >= 30
    assert check_inputs(inputs, starts, K) == len(inputs)


def test_sim2sim_feeds_the_history_as_training_does(tmp_path, monkeypatch):
    pytest.importorskip("mujoco")
    pytest.importorskip("onnxruntime")
    from crossloco.export import sim2sim as s2s

    cfg = make_config("crossloco", env__num_envs=2, env__s_r_history=K, **SMALL)
    path = save_policy(Runner(cfg, tmp_path / "run", log=lambda s: None).state_dict(), tmp_path / "policy.pt")
    inputs = []
    load = s2s.load_sim2sim_policy

    def recording_load(*a, **kw):
        policy = load(*a, **kw)
        run = policy.run

        def recording_run(obs):
            inputs.append(np.asarray(obs, dtype=np.float64).copy())
            return run(obs)

        policy.run = recording_run
        return policy

    monkeypatch.setattr(s2s, "load_sim2sim_policy", recording_load)
    ev, _ = s2s.sim2sim(path, clips=("walk",), seconds=0.5)
    assert len(inputs) == ev.episodes[0].steps >= 10
    starts = [np.array([t == 0]) for t in range(len(inputs))]
    assert check_inputs(inputs, starts, K) == len(inputs)


def test_an_asymmetric_critic_reads_the_actors_history_before_the_privileged_state():
    from crossloco.sim.privileged import PRIVILEGED_DIM

    cfg = make_config("crossloco", env__num_envs=3, env__s_r_history=2, network__privileged_critic=True,
                      env__randomization__enabled=True, **SMALL)
    task = CrossLocoTask(cfg)
    obs, *_ = task.step(torch.zeros(3, 12))
    critic = task.critic_observations(obs)
    assert critic.shape[1] == task.num_obs + PRIVILEGED_DIM
    torch.testing.assert_close(critic[:, :S], task.env.obs["s_r"])  # the true s_r ...
    torch.testing.assert_close(critic[:, S:task.num_obs], obs[:, S:])  # ... then the actor's x_h, e_root, history
