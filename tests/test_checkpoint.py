"""Policy files: slim round trip, damaged files, and the shipped checkpoint still controls the robot."""

from pathlib import Path

import pytest
import torch

from crossloco.learn.checkpoint import CheckpointError, load, load_policy, save_policy
from crossloco.learn.runner import Runner, make_config
from crossloco.learn.trained import load_trained

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "crossloco_synthetic.pt"
SMALL = dict(network__actor_hidden=(32, 32), network__critic_hidden=(32, 32), network__mapper_hidden=(32, 32))


def test_policy_file_round_trip(tmp_path):
    runner = Runner(make_config("crossloco", env__num_envs=4, **SMALL), tmp_path / "run", log=lambda s: None)
    runner.learn(1)
    path = save_policy(load(tmp_path / "run"), tmp_path / "policy.pt", note="test")
    cfg, ac, mappers = load_policy(path)
    assert cfg.network.actor_hidden == (32, 32) and load(path)["note"] == "test"
    obs = torch.randn(64, runner.task.num_obs)
    runner.policy.eval()
    torch.testing.assert_close(ac.act_inference(obs), runner.policy.act_inference(obs), rtol=0, atol=0)
    p_r, p_h = torch.randn(64, 17), torch.randn(64, 23)
    torch.testing.assert_close(mappers.correspondence_reward(p_h, p_r), runner.mappers.correspondence_reward(p_h, p_r))
    assert path.stat().st_size < (tmp_path / "run" / "checkpoints" / "last.pt").stat().st_size


def test_damaged_and_foreign_files(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"bad.pt: not a policy file or checkpoint \(a text file, "):
        load(bad)
    cut = tmp_path / "cut.pt"  # a policy file cut short (a full disk): damaged, one line, not "refused"
    cut.write_bytes(SHIPPED.read_bytes()[:100_000])
    with pytest.raises(CheckpointError) as err:
        load(cut)
    assert str(err.value).startswith(f"{cut}: cannot read checkpoint (") and "\n" not in str(err.value)
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="other.pt: not a crossloco checkpoint"):
        load(tmp_path / "other.pt")
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load(tmp_path)


def test_shipped_policy_walks_runs_and_turns_and_falls_only_where_readme_says(tmp_path):
    """The committed policy (trained on the GPU on the synthetic clips), mean action, every clip from its start for
    4 s on the CPU: on walk, run and the turns the base covers s̄_root's distance (within 15%: stepping in place would
    cover none) without a fall; the in-place clips stay up; it falls on walk_back and side_step, as README says."""
    runner = load_trained(SHIPPED, num_envs=8, env__episode_length_s=4.0)
    runner.task.start_episodes(torch.arange(8))
    obs, alive, fell = runner.task.observations(), torch.ones(8, dtype=torch.bool), torch.zeros(8, dtype=torch.bool)
    distance = torch.zeros(8, 2)  # base, s̄_root [m]
    for _ in range(200):
        with torch.no_grad():
            obs, rewards, dones, info = runner.task.step(runner.policy.act_inference(obs))
        distance += ((alive & ~dones).float()[:, None] * torch.stack(runner.task.env.planar_speeds(), 1)) * runner.cfg.env.policy_dt
        fell |= alive & dones & ~info["time_outs"]
        alive &= ~dones
    by_clip = dict(zip(runner.task.motion.names, zip(fell.tolist(), (distance[:, 0] / distance[:, 1]).tolist(), distance[:, 1].tolist())))
    for clip in ("walk", "run", "turn_left", "turn_right"):
        fallen, ratio, ref = by_clip[clip]
        assert not fallen and ref > 1.0 and 0.85 < ratio < 1.15, (clip, by_clip[clip])
    assert {c for c, (f, _, _) in by_clip.items() if f} == {"walk_back", "side_step"}, by_clip


def test_from_policy_judges_whole_episodes(tmp_path):
    """Training may end episodes on root distance; a loaded policy runs without it unless asked."""
    cfg = make_config("crossloco", env__num_envs=4, env__max_root_distance=0.5, **SMALL)
    runner = Runner(cfg, tmp_path / "run", log=lambda s: None)
    runner.learn(1)
    assert runner.task.env.cfg.max_root_distance == 0.5
    loaded = load_trained(tmp_path / "run", num_envs=2)
    assert loaded.cfg.env.max_root_distance == 0.0
    again = load_trained(tmp_path / "run", num_envs=2,
                               env__max_root_distance=0.5)
    assert again.cfg.env.max_root_distance == 0.5


def test_a_config_saved_before_a_field_gets_the_value_it_ran_with():
    """A config saved before e_root, reward_scale, the root-distance termination and the held-out split (an earlier
    shipped policy) loads with the values it was trained with, not today's defaults; a saved value always wins."""
    import dataclasses

    from crossloco.config import VALUE_BEFORE_FIELD, EnvConfig, MapperConfig, MotionConfig, PPOConfig
    from crossloco.learn.runner import config_from_checkpoint

    classes = {c.__name__: c for c in (EnvConfig, PPOConfig, MapperConfig, MotionConfig)}
    # entries whose old value is today's default, kept so that it holds should the default move (env.robot: every
    # config before it is the Aliengo's; mapper.pose_distance: every config before it standardised the poses)
    guards = {("EnvConfig", "robot"), ("MapperConfig", "pose_distance")}
    for (cls, name), value in VALUE_BEFORE_FIELD.items():  # every entry names a real field whose default moved, or
        # is one of the guards above
        assert getattr(classes[cls](), name) != value or (cls, name) in guards, (cls, name)
        assert name in {f.name for f in dataclasses.fields(classes[cls])}
    old = config_from_checkpoint({"config": {"env": {"num_envs": 8}, "ppo": {}}})
    assert (old.env.observe_root_error, old.env.max_root_distance, old.ppo.reward_scale) == (False, 0.0, 1.0)
    assert old.ppo.amp == old.mapper.amp == "none"
    assert old.motion.holdout_fraction == 0.0 and old.motion.train_clips == ()  # trained on every clip, not recorded
    assert old.env.num_envs == 8 and old.ppo.gamma == PPOConfig().gamma  # other missing fields: today's defaults
    assert old.env.robot == "aliengo"
    new = config_from_checkpoint({"config": {"env": {"observe_root_error": True, "max_root_distance": 1.0}}})
    assert new.env.observe_root_error is True and new.env.max_root_distance == 1.0
    cfg, policy, _ = load_policy(SHIPPED)  # the shipped policy was saved with the fields: they win
    assert cfg.env.observe_root_error is True and policy.actor[0].in_features == 238
    assert (cfg.env.max_root_distance, cfg.ppo.reward_scale) == (1.0, 0.02)


class _Payload:
    """Unpickled with ``torch.load(weights_only=False)``, this calls ``open(marker, "w")``: the marker file appears."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


class _Shell:
    """Unpickled with ``torch.load(weights_only=False)``, this runs ``touch MARKER`` through ``os.system``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        import os

        return (os.system, (f"touch '{self.marker}'",))


def _evil_file(tmp_path, name="evil.pt", payload=_Payload):
    marker = tmp_path / "MARKER"
    path = tmp_path / name
    torch.save({"format": "crossloco-policy-1", "config": {}, "actor": {}, "mappers": {}, "x": payload(marker)}, path)
    return path, marker


@pytest.mark.parametrize("payload, name", [(_Payload, "io.open"), (_Shell, "posix.system")])
def test_a_file_holding_code_is_refused_and_its_code_never_runs(tmp_path, payload, name):
    path, marker = _evil_file(tmp_path, payload=payload)
    with pytest.raises(CheckpointError) as err:
        load(path)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"{path}: refused: it holds {name};"), message
    with pytest.raises(CheckpointError, match="refused"):
        load_policy(path)
    assert not marker.exists()


@pytest.mark.parametrize("command", [
    ["export", "policy", "{f}", "--out", "{d}/p.onnx"], ["eval", "{f}", "--out", "{d}/eval"],
    ["drive", "{f}", "--source", "scripted:1,1.0,0"], ["view", "{f}", "--clip", "walk"],
    ["export", "html", "{f}", "--clip", "walk", "--out", "{d}/h.html"], ["export", "video", "{f}", "--clip", "walk", "--out", "{d}/v.gif"],
    ["export", "usd", "{f}", "--clip", "walk", "--out", "{d}/u.usda"], ["robustness", "{f}", "--out", "{d}/rob"],
], ids=lambda c: " ".join(c[:2]).replace(" {f}", ""))
def test_every_command_refuses_it_with_one_line(tmp_path, command):
    from click.testing import CliRunner

    from crossloco.cli.main import cli

    path, marker = _evil_file(tmp_path)
    r = CliRunner().invoke(cli, [a.format(f=path, d=tmp_path) for a in command])
    assert r.exit_code not in (0, None) and r.exception is None or isinstance(r.exception, SystemExit), r.output
    errors = [line for line in r.output.splitlines() if line.startswith("Error:")]
    assert errors == [line for line in r.output.splitlines() if "refused" in line] and len(errors) == 1, r.output
    assert f"{path}: refused: it holds io.open" in errors[0] and "Traceback" not in r.output
    assert not marker.exists()


def test_export_policy_refuses_a_shell_payload(tmp_path):
    from click.testing import CliRunner

    from crossloco.cli.main import cli

    path, marker = _evil_file(tmp_path, payload=_Shell)
    r = CliRunner().invoke(cli, ["export", "policy", str(path), "--out", str(tmp_path / "p.onnx")])
    assert r.exit_code == 1 and r.output.strip().splitlines() == [
        f"Error: {path}: refused: it holds posix.system; crossloco opens only tensors, plain values and NumPy RNG "
        "state (any other pickled object can run code when loaded)"], r.output
    assert not marker.exists() and not (tmp_path / "p.onnx").exists()


def test_resume_passes_over_a_refused_last_pt(tmp_path):
    """A run whose last.pt was replaced by a file holding code resumes from its newest intact ckpt_*.pt; the code never
    runs."""
    from crossloco.learn.checkpoint import load_latest

    runner = Runner(make_config("crossloco", env__num_envs=2, **SMALL), tmp_path / "run", log=lambda s: None)
    runner.learn(1)
    last = tmp_path / "run" / "checkpoints" / "last.pt"
    evil, marker = _evil_file(tmp_path)
    evil.replace(last)
    path, state, problems = load_latest(tmp_path / "run")
    assert path.name == "ckpt_000001.pt" and state["iteration"] == 1 and np_state_ok(state)
    assert len(problems) == 1 and "refused" in problems[0] and not marker.exists()


def np_state_ok(state) -> bool:
    import numpy as np

    key = state["rng"]["numpy"][1]
    return isinstance(key, np.ndarray) and key.dtype == np.uint32 and key.shape == (624,)


def test_shipped_files_and_a_fresh_training_checkpoint_load_safely(tmp_path):
    """Every shipped checkpoint and a training checkpoint (NumPy and Python RNG state) load with the safe loader;
    the allow-list does not outlive the load."""
    for shipped in sorted(SHIPPED.parent.glob("*.pt")):
        assert load(shipped)["format"] == "crossloco-policy-1", shipped
    runner = Runner(make_config("crossloco", env__num_envs=2, **SMALL), tmp_path / "run", log=lambda s: None)
    runner.learn(1)
    state = load(tmp_path / "run")
    assert state["format"] == "crossloco-checkpoint-1" and np_state_ok(state)
    assert isinstance(state["rng"]["python"], tuple) and len(state["rng"]["python"][1]) == 625
    import numpy as np

    assert np.ndarray not in torch.serialization.get_safe_globals()
    policy = save_policy(state, tmp_path / "policy.pt", half_weights=True)
    assert load(policy)["format"] == "crossloco-policy-1"
