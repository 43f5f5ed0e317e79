"""The optional root-error observation e_root (env.observe_root_error): kernel against NumPy, its place in the
policy input, training, export layout and driving from a stream."""

import numpy as np
import torch
import warp as wp
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.export.policy import observation_layout
from crossloco.kernels import observations as obs_k
from crossloco.learn.runner import Runner, make_config
from crossloco.learn.trained import load_trained
from tests import reference_kernels as ref

SMALL = dict(network__actor_hidden=(32, 32), network__critic_hidden=(32, 32), network__mapper_hidden=(32, 32))


def test_kernel_matches_numpy():
    assert make_config("crossloco").env.observe_root_error is True  # on by default; "crossloco-paper" has 235 inputs
    rng = np.random.default_rng(7)
    n = 2048
    root = rng.uniform(-3, 3, (n, 5)).astype(np.float32)
    root_ref = rng.uniform(-3, 3, (n, 5)).astype(np.float32)
    root[:, 4] *= 2.0  # headings beyond [-pi, pi): the error must still be wrapped
    out = wp.zeros((n, 3), dtype=float, device="cpu")
    wp.launch(obs_k.root_error, dim=n, inputs=[wp.array(root, device="cpu"), wp.array(root_ref, device="cpu")],
              outputs=[out], device="cpu")
    want = ref.root_error(root, root_ref)
    got = out.numpy()
    np.testing.assert_allclose(got[:, :2], want[:, :2], atol=2e-5)
    dh = (got[:, 2] - want[:, 2] + np.pi) % (2 * np.pi) - np.pi  # equal modulo 2 pi (float32 at the wrap edge)
    assert np.abs(dh).max() < 2e-5 and np.all(np.abs(got[:, 2]) <= np.pi + 1e-6)


def test_analytic_case():
    """A robot facing +y (psi = pi/2) with s̄_root 1 m further along +y sees it 1 m straight ahead."""
    root = np.array([[2.0, 3.0, 0, 0, np.pi / 2]], np.float32)
    root_ref = np.array([[2.0, 4.0, 0, 0, np.pi / 2 + 0.25]], np.float32)
    np.testing.assert_allclose(ref.root_error(root, root_ref), [[1.0, 0.0, 0.25]], atol=1e-6)


def test_policy_input_carries_the_reference_walking_away(tmp_path):
    """Standing still on the synthetic walk clip: e_root is [s_r | x_h | e_root]'s tail, starts at zero and
    grows as s̄_root walks away, and its length is the planar distance to s̄_root."""
    cfg = make_config("crossloco", env__num_envs=2, env__observe_root_error=True, **SMALL)
    runner = Runner(cfg, tmp_path, log=lambda s: None)
    assert runner.task.num_obs == 47 + 188 + 3
    walk = runner.task.motion.names.index("walk")
    runner.task.start_episodes([walk])
    obs = runner.task.observations()
    assert obs.shape == (2, 238)
    assert torch.allclose(obs[:, 235:], torch.zeros(2, 3), atol=0.02)
    zeros = torch.zeros(2, 12)
    for _ in range(50):  # 1 s
        obs, _, dones, _ = runner.task.step(zeros)
        assert not dones.any()
    root, root_ref = runner.task.env.obs["root"], runner.task.motion.reference(0)[0]
    dist = torch.linalg.norm(root_ref[:, :2] - root[:, :2], dim=1)
    assert torch.all(dist > 0.3)  # the walk clip covers ~0.46 m/s at robot scale
    torch.testing.assert_close(torch.linalg.norm(obs[:, 235:237], dim=1), dist, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(obs[:, :47], runner.task.env.obs["s_r"])


def test_trains_exports_and_drives(tmp_path):
    cfg = make_config("crossloco", env__num_envs=4, env__observe_root_error=True, **SMALL)
    runner = Runner(cfg, tmp_path / "run", log=lambda s: None)
    runner.learn(1)
    assert runner.policy.actor[0].in_features == 238
    loaded = load_trained(tmp_path / "run", num_envs=2)
    assert loaded.task.observations().shape == (2, 238)
    layout = observation_layout(root_error=True)
    assert layout["size"] == 238 and layout["groups"]["e_root"] == [235, 238]
    assert observation_layout()["size"] == 235 and "e_root" not in observation_layout()["groups"]
    r = CliRunner().invoke(cli, ["export", "policy", str(tmp_path / "run"), "--out", str(tmp_path / "p.pt")])
    assert r.exit_code == 0, r.output
    # drive: s̄_root comes from the stream (walking forward at 1 m/s) and e_root from the training kernel
    out = tmp_path / "cmds.jsonl"
    r = CliRunner().invoke(cli, ["drive", str(tmp_path / "run"), "--source", "scripted:1,1.0,0", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert len(out.read_text().splitlines()) >= 45


def test_drive_controller_observes_the_streams_root_error(tmp_path):
    """The e_root a driven policy sees is NumPy's root_error of the simulated robot and the stream's s̄_root."""
    from crossloco.apps.drive import DriveController, FeatureStream
    from crossloco.config import override
    from crossloco.learn.checkpoint import load_policy
    from crossloco.sim.env import QuadrupedEnv
    from tests.test_motion import make_clip, rigid_motion

    cfg = make_config("crossloco", env__num_envs=2, env__observe_root_error=True, **SMALL)
    Runner(cfg, tmp_path / "run", log=lambda s: None).learn(1)
    cfg, policy, _ = load_policy(tmp_path / "run")
    seen = []
    forward = policy.act_inference
    policy.act_inference = lambda obs, noise=None: (seen.append(obs.clone()), forward(obs, noise))[1]
    env = QuadrupedEnv(cfg=override(cfg.env, num_envs=1, device="cpu", episode_length_s=1e6, max_root_distance=0.0))
    stream = FeatureStream(cfg.motion.future_offsets_s)
    ctl = DriveController(policy, env, stream)
    clip = make_clip(rigid_motion(60, 50.0, lambda t: 0.4, lambda t: np.array([np.cos(0.4), np.sin(0.4), 0.0]) * t))
    ahead = 0.0
    for k in range(60):
        stream.push(k / 50.0, clip.canonical[k])
        # the robot's root and the stream's s̄_root before this step: what the policy sees (a fall in the step
        # re-anchors the stream, so s̄_root is read before it)
        want = ref.root_error(env.obs["root"].numpy().copy(), stream.root_reference()[None])
        ctl.step(k / 50.0)
        np.testing.assert_allclose(seen[-1][:, 235:].numpy(), want, atol=1e-5)
        ahead = max(ahead, float(want[0, 0]))
    assert ahead > 0.3  # s̄_root walked ahead of the robot: 1 m/s x 1.2 s x 0.42 / hip height, until a fall re-anchors
