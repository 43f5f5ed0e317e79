"""The held-out split: chosen by clip name alone, stored in the run, never trained on, labelled for evaluation."""

import hashlib
import json

import numpy as np
import pytest
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.config import MotionConfig, make_config
from crossloco.learn.runner import Runner, load_checkpoint
from crossloco.learn.trained import load_trained
from crossloco.motion.clips import HELD_OUT, TRAIN, default_motions, held_out, recording_key
from crossloco.sim.motion_library import MotionLibrary

SYNTHETIC = ["crouch", "run", "side_step", "sway", "turn_left", "turn_right", "walk", "walk_back"]
SMALL = dict(network__actor_hidden=(32, 32), network__critic_hidden=(32, 32), network__mapper_hidden=(32, 32))


def _key(name):  # an independent reading of the rule: SHA-256 of the name, first 8 bytes, as a fraction
    return int(hashlib.sha256(name.encode()).hexdigest()[:16], 16) / 2**64


def test_held_out_by_name_alone_in_any_set():
    names = [f"clip_{i:04d}" for i in range(2000)]
    flags = held_out(names, 0.2)
    assert flags == [_key(n) < 0.2 for n in names]
    assert 0.17 < np.mean(flags) < 0.23
    # a clip's flag does not depend on the other clips of the set, nor on their order
    sub = names[::7][::-1]
    assert held_out(sub, 0.2) == [flags[names.index(n)] for n in sub]
    assert held_out(names, 0.0) == [False] * len(names)


def test_held_out_keeps_one_of_each_and_takes_an_explicit_list():
    assert held_out(["a"], 0.2) == [False]  # one clip: nothing to hold out
    two = ["walk", "run"]
    assert sum(held_out(two, 0.2)) == 1 and sum(held_out(two, 0.999)) == 1
    assert held_out(SYNTHETIC, 0.2) == [n == "turn_left" for n in SYNTHETIC]  # the shipped set's held-out clip
    assert held_out(SYNTHETIC, 0.2, ("walk", "crouch")) == [n in ("walk", "crouch") for n in SYNTHETIC]
    with pytest.raises(ValueError, match="no_such_clip"):
        held_out(SYNTHETIC, 0.2, ("no_such_clip",))
    with pytest.raises(ValueError, match="nothing to train"):
        held_out(["a", "b"], 0.2, ("a", "b"))
    with pytest.raises(ValueError, match="fraction"):
        held_out(SYNTHETIC, 1.0)


def test_one_recording_falls_on_one_side():
    # the actors of one LaFAN1 take, and one CMU take in two exports, are one recording each
    assert recording_key("dance1_subject2") == recording_key("dance1_subject1") == "dance1"
    assert recording_key("05_20-daz") == recording_key("05_20-mb") == "05_20"
    assert recording_key("dataset-1_walk_normal_001") == "dataset-1_walk_normal_001"
    takes = [f"take{i}_subject{j}" for i in range(300) for j in (1, 2, 3)]
    flags = held_out(takes, 0.3)
    for i in range(300):
        assert len(set(flags[3 * i : 3 * i + 3])) == 1  # all three actors on one side
        assert flags[3 * i] == (_key(f"take{i}") < 0.3)  # the recording's name decides, by the same hash
    # a set of one recording, however many copies, is too small to split: it trains on all of it
    for one in (["dance"], ["walk"], ["turn_left"], ["dance1_subject1", "dance1_subject2"]):
        assert held_out(one, 0.2) == [False] * len(one)
    assert _key("turn_left") < 0.2  # the case that held a one-clip set out entirely


def test_library_parts_and_labels(tmp_path):
    cfg = MotionConfig(cache_dir=str(tmp_path))
    every = MotionLibrary.from_path(default_motions(), "cpu", cfg)
    assert every.names == SYNTHETIC and every.splits == [HELD_OUT if n == "turn_left" else TRAIN for n in SYNTHETIC]
    train = MotionLibrary.from_path(default_motions(), "cpu", cfg, part="train")
    assert train.names == [n for n in SYNTHETIC if n != "turn_left"] and set(train.splits) == {TRAIN}
    assert train.held_out_names == every.held_out_names == ["turn_left"]


def test_training_never_plays_a_held_out_clip_and_evaluation_labels_it(tmp_path):
    cfg = make_config("crossloco", env__num_envs=8, motion__holdout_clips=("walk", "run"), **SMALL)
    runner = Runner(cfg, tmp_path / "run", log=lambda s: None)
    assert "walk" not in runner.task.motion.names and "run" not in runner.task.motion.names
    runner.learn(1)
    # every env's clip over the iteration came from the training part; the record is in config.json and the checkpoint
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["motion"]
    assert saved["train_clips"] == [n for n in SYNTHETIC if n not in ("walk", "run")]
    assert load_checkpoint(tmp_path / "run")["config"]["motion"]["train_clips"] == saved["train_clips"]
    played = load_trained(tmp_path / "run", num_envs=8)
    assert played.task.motion.names == SYNTHETIC
    assert dict(zip(played.task.motion.names, played.task.motion.splits)) == {n: HELD_OUT if n in ("walk", "run") else TRAIN for n in SYNTHETIC}


def test_a_policy_labels_clips_it_never_saw_as_held_out(tmp_path):
    """The shipped policy trained on all 8 synthetic clips (its file says so); clips of another set are held out."""
    from crossloco.learn.checkpoint import load_policy

    cfg, _, _ = load_policy("data/checkpoints/crossloco_synthetic.pt")
    assert list(cfg.motion.train_clips) == SYNTHETIC
    folder = tmp_path / "other"
    folder.mkdir()
    for name in ("walk", "run"):
        (folder / f"{name}_renamed.bvh").write_bytes((default_motions() / f"{name}.bvh").read_bytes())
    runner = load_trained("data/checkpoints/crossloco_synthetic.pt", num_envs=2, motions=folder)
    assert runner.task.motion.splits == [HELD_OUT, HELD_OUT]


def test_cli_train_holdout_options(tmp_path):
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["train", "--num-envs", "4", "--iterations", "1", "--out", str(out), "--holdout", "sway",
                                 "--set", "network.actor_hidden=[32,32]", "--set", "network.critic_hidden=[32,32]"])
    assert r.exit_code == 0, r.output
    assert "7 clips for training" in r.output and "1 held out for evaluation: sway" in r.output
    assert "sway" not in json.loads((out / "config.json").read_text())["motion"]["train_clips"]
    r = CliRunner().invoke(cli, ["train", "--num-envs", "4", "--iterations", "1", "--out", str(tmp_path / "b"), "--holdout", "nope"])
    assert r.exit_code != 0 and "nope" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(cli, ["train", "--holdout-fraction", "1.5", "--out", str(tmp_path / "c")])
    assert r.exit_code != 0 and "holdout-fraction" in r.output
