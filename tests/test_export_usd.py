"""Recorded rollouts -> animated USD stages and side-by-side previews (CPU, one env)."""

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402

from crossloco.cli.main import cli  # noqa: E402
from crossloco.core.rotations import quat_to_matrix  # noqa: E402
from crossloco.export.rollout import REWARD_TERMS, Recording, record, robot_skeleton  # noqa: E402
from crossloco.export.usd import write_usd  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
POLICY = REPO / "data" / "checkpoints" / "crossloco_synthetic.pt"


@pytest.fixture(scope="module")
def runner():
    from crossloco.learn.trained import load_trained

    return load_trained(POLICY, num_envs=1)


@pytest.fixture(scope="module")
def walk(runner):
    return record(runner.task, runner.policy, runner.mappers, "walk", seconds=1.0)


def test_record_walk(runner, walk):
    import warp as wp

    rec = walk
    assert rec.clip == "walk" and rec.fps == 50 and rec.num_frames == 50 and rec.termination == "seconds"
    assert rec.body_pos.shape == (50, 13, 3) and rec.body_quat.shape == (50, 13, 4)
    assert rec.joint_angles.shape == (50, 12) and rec.actions.shape == (50, 12) and rec.rewards.shape == (50, 5)
    assert rec.human_pos.shape[0] == 50 and rec.human_pos.shape[1] == len(rec.human_parents) == len(rec.human_names)
    assert rec.body_names[0] == "trunk" and len(set(rec.body_names)) == 13
    assert np.isfinite(rec.rewards).all() and np.allclose(np.linalg.norm(rec.body_quat, axis=-1), 1, atol=1e-12)
    # the last frame is the env's current state (the rollout stopped on seconds, no reset)
    bq = wp.to_torch(runner.task.env.state_0.body_q)[:13].double().numpy()
    origin = runner.task.env.env_origin.numpy()[0]
    np.testing.assert_allclose(rec.body_pos[-1], bq[:, :3] - origin, atol=1e-6)
    np.testing.assert_allclose(np.abs((rec.body_quat[-1] * bq[:, 3:]).sum(-1)), 1.0, atol=1e-6)
    np.testing.assert_allclose(rec.joint_angles[-1], runner.task.env.obs["s_r"][0, 5:17].double().numpy(), atol=1e-7)
    # the human is anchored: the root starts at the origin (planar) and heads along +x
    assert np.abs(rec.human_pos[0, 0, :2]).max() < 0.1
    assert rec.human_pos[-1, 0, 0] > 0.5  # walked forward along +x
    # deterministic: the same rollout again
    again = record(runner.task, runner.policy, runner.mappers, "walk", seconds=0.2)
    np.testing.assert_array_equal(again.body_pos, rec.body_pos[:10])
    pos, parents, names = robot_skeleton(rec)
    assert pos.shape == (50, 17, 3) and parents[0] == -1 and names[-1].endswith("_foot")


def test_unknown_clip_raises(runner):
    with pytest.raises(KeyError, match="available: .*walk"):
        record(runner.task, runner.policy, runner.mappers, "no_such_clip", seconds=0.1)


def _check_stage(path: Path, rec: Recording, offset=(0.0, 1.0, 0.0)):
    stage = Usd.Stage.Open(str(path))
    T = rec.num_frames
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == T - 1
    assert stage.GetTimeCodesPerSecond() == 50
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 1
    robot = stage.GetPrimAtPath("/World/Robot")
    assert robot.HasAuthoredReferences()
    for b, name in enumerate(rec.body_names):
        prim = stage.GetPrimAtPath(f"/World/Robot/{name}")
        assert prim.IsValid(), name
        assert prim.GetChildren(), f"{name}: the asset's colliders did not compose"
        xf = UsdGeom.Xformable(prim)
        for op in xf.GetOrderedXformOps():
            assert list(op.GetTimeSamples()) == list(range(T)), (name, op.GetOpName())
        for t in range(T):
            m = np.array(xf.ComputeLocalToWorldTransform(Usd.TimeCode(t)))
            np.testing.assert_allclose(m[3, :3], rec.body_pos[t, b], atol=1e-5)
            np.testing.assert_allclose(m[:3, :3].T, quat_to_matrix(rec.body_quat[t, b]), atol=1e-5)
    joints = stage.GetPrimAtPath("/World/Human/joints").GetChildren()
    assert len(joints) == rec.human_pos.shape[1]
    for j, prim in enumerate(joints):
        for t in (0, T // 2, T - 1):
            p = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(t)).ExtractTranslation())
            np.testing.assert_allclose(p, rec.human_pos[t, j] + np.asarray(offset), atol=1e-5)
    angles = robot.GetAttribute("crossloco:jointAngles")
    np.testing.assert_allclose(np.array(angles.Get(Usd.TimeCode(7))), rec.joint_angles[7], atol=1e-6)
    return stage


def test_write_usda(tmp_path, walk):
    out = write_usd(walk, tmp_path / "traj.usda")
    assert out == tmp_path / "traj.usda"
    assert out.read_text().startswith("#usda 1.0")
    stage = _check_stage(out, walk)
    custom = stage.GetRootLayer().customLayerData
    assert custom["crossloco:sidecar"] == "traj.npz" and custom["crossloco:clip"] == "walk"
    side = Recording.load_npz(tmp_path / custom["crossloco:sidecar"])
    np.testing.assert_array_equal(side.joint_angles, walk.joint_angles)
    np.testing.assert_array_equal(side.rewards, walk.rewards)
    np.testing.assert_array_equal(side.actions, walk.actions)
    assert side.clip == "walk" and side.body_names == walk.body_names
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traj.npz", "traj.usda"]  # no temp files left
    # the asset is referenced relative to the output: the stage composes from another folder too
    assert "@./" in out.read_text() or "@../" in out.read_text()


def test_write_usdc_and_offset(tmp_path, walk):
    out = write_usd(walk, tmp_path / "traj.usdc", fmt="usdc", human_offset=(0.0, -2.0, 0.0))
    assert out.read_bytes()[:8] == b"PXR-USDC"
    _check_stage(out, walk, offset=(0.0, -2.0, 0.0))
    out2 = write_usd(walk, tmp_path / "traj2.usd", fmt="usda")
    assert out2.read_text().startswith("#usda 1.0")
    with pytest.raises(ValueError, match="does not match"):
        write_usd(walk, tmp_path / "bad.usda", fmt="usdc")
    assert not (tmp_path / "bad.usda").exists() and not (tmp_path / "bad.npz").exists()


def test_cli_usd_and_video(tmp_path, runner, monkeypatch):
    import crossloco.cli.rollouts as m
    from crossloco.export.render import frame_indices
    from PIL import Image

    monkeypatch.setattr(m, "trained_policy", lambda *a, **k: runner)  # reuse the module's env (build ~3-6 s)
    out = tmp_path / "walk.usda"
    r = CliRunner().invoke(cli, ["export", "usd", str(POLICY), "--clip", "walk", "--seconds", "0.2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert out.is_file() and (tmp_path / "walk.npz").is_file() and "10 frames" in r.output
    assert Usd.Stage.Open(str(out)).GetEndTimeCode() == 9
    # --stochastic plays pi's samples (seed 0): the same clip, other actions than the mean's
    r = CliRunner().invoke(cli, ["export", "usd", str(POLICY), "--clip", "walk", "--seconds", "0.2", "--stochastic",
                                 "--out", str(tmp_path / "sampled.usda")])
    assert r.exit_code == 0, r.output
    mean_a, sampled_a = (np.load(tmp_path / f"{n}.npz")["actions"] for n in ("walk", "sampled"))
    assert mean_a.shape == sampled_a.shape and np.abs(mean_a - sampled_a).max() > 0.1

    gif = tmp_path / "walk.gif"
    r = CliRunner().invoke(cli, ["export", "video", str(POLICY), "--clip", "walk", "--seconds", "1", "--fps", "10",
                                 "--panel-px", "120", "--out", str(gif)])
    assert r.exit_code == 0, r.output
    with Image.open(gif) as im:
        assert im.n_frames == len(frame_indices(50, 50, 10)) == 10
        assert im.size == (240, 160)


def test_cli_batch(tmp_path, runner, monkeypatch):
    import crossloco.cli.rollouts as m

    monkeypatch.setattr(m, "trained_policy", lambda *a, **k: runner)
    r = CliRunner().invoke(cli, ["export", "usd", str(POLICY), "--batch", "--seconds", "0.04", "--format", "usdc",
                                 "--out", str(tmp_path / "usd")])
    assert r.exit_code == 0, r.output
    assert "[8/8]" in r.output and "done: 8 clips" in r.output
    assert len(list((tmp_path / "usd").glob("*.usdc"))) == 8 == len(list((tmp_path / "usd").glob("*.npz")))


@pytest.mark.parametrize("command", ["usd", "video"])
def test_cli_errors(tmp_path, command):
    suffix = ".usda" if command == "usd" else ".gif"
    out = tmp_path / f"x{suffix}"
    r = CliRunner().invoke(cli, ["export", command, str(POLICY), "--clip", "nope", "--out", str(out)])
    assert r.exit_code != 0
    assert "unknown clip 'nope'; available: " in r.output and "walk" in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert not out.exists()

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    bad = blocker / f"traj{suffix}"
    r = CliRunner().invoke(cli, ["export", command, str(POLICY), "--clip", "walk", "--out", str(bad)])
    assert r.exit_code != 0 and "cannot write" in r.output and "not a folder" in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_cli_help():
    for command in ("usd", "video"):
        r = CliRunner().invoke(cli, ["export", command, "--help"])
        assert r.exit_code == 0 and "RUN_OR_CHECKPOINT" in r.output and "--clip" in r.output and "--out" in r.output
    assert REWARD_TERMS[0] == "total"
