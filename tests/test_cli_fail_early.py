"""Commands refuse what cannot work before the work: an .mp4 without ffmpeg before the rollout, a robustness
condition that cannot act within the episode before any evaluation."""

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import crossloco.cli.rollouts as rollouts
import crossloco.evaluation.robustness as robustness
from crossloco.cli.main import cli

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "crossloco_synthetic.pt"


def test_export_video_mp4_without_ffmpeg_fails_before_the_rollout(tmp_path, monkeypatch):
    import crossloco.export.render as render

    monkeypatch.setitem(render.rcParams, "animation.ffmpeg_path", "no-such-ffmpeg-binary")
    monkeypatch.setattr(rollouts, "trained_policy", lambda *a, **k: pytest.fail("the env was built"))
    out = tmp_path / "walk.mp4"
    r = CliRunner().invoke(cli, ["export", "video", str(SHIPPED), "--clip", "walk", "--out", str(out)])
    assert r.exit_code == 1, r.output
    assert "ffmpeg" in r.output and "not on PATH" in r.output and ".gif" in r.output
    assert not out.exists()
    r = CliRunner().invoke(cli, ["export", "video", str(SHIPPED), "--clip", "walk", "--out", str(tmp_path / "walk.avi")])
    assert r.exit_code == 2 and "'.avi'" in r.output


def _no_evaluation(monkeypatch):
    def load_condition(*args, **kwargs):
        raise ValueError("evaluation started")

    monkeypatch.setattr(robustness, "load_condition", load_condition)


@pytest.mark.parametrize("args", [["--seconds", "2"], ["--seconds", "2", "--condition", "push-1.0"],
                                  ["--seconds", "0.5", "--push-interval", "0.5", "--condition", "push-0.5"]])
def test_robustness_refuses_a_push_that_cannot_land(args, monkeypatch):
    _no_evaluation(monkeypatch)
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), *args])
    assert r.exit_code == 2, r.output
    assert "no push would land" in r.output and "--push-interval" in r.output
    assert "evaluation started" not in r.output


@pytest.mark.parametrize("args", [["--seconds", "2", "--condition", "friction-0.4"],
                                  ["--seconds", "2", "--push-interval", "1.5"], []])  # [] : 20 s episodes, 2 s pushes
def test_robustness_runs_conditions_that_act(args, monkeypatch):
    _no_evaluation(monkeypatch)
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), *args])
    assert "evaluation started" in r.output, r.output  # past the check, into the work


def test_a_condition_called_idle_changes_nothing(tmp_path):
    """The rule checked against the simulation: a push interval equal to the episode's length leaves every pose as
    the nominal run's, so the row it would give is the nominal one."""
    assert robustness.idle_reason("push-1.0", 0.2, 0.2) and not robustness.idle_reason("push-1.0", 0.2, 0.3)
    poses = {}
    for name in ("nominal", "push-1.0"):
        trained = robustness.load_condition(SHIPPED, name, clips=8, seconds=0.2, push_interval=0.2)
        robustness.run_condition(trained, name, tmp_path / name, push_interval=0.2)
        poses[name] = np.load(tmp_path / name / "poses.npz")["p_r"]
    np.testing.assert_array_equal(poses["nominal"], poses["push-1.0"])
