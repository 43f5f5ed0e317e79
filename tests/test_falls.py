"""The diagnosis of falls: every fallen episode gets a row that matches the state it ended in (recorded beside the
evaluation), the human motion at that clip frame (NumPy on the clip) and the ranges of the training clips; the
clearance kernel against an analytic shift."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from crossloco.evaluation.evaluate import evaluate
from crossloco.evaluation.falls import UNKNOWN
from crossloco.motion.coverage import ranges_of_motions, training_ranges
from crossloco.evaluation.report import write_report
from crossloco.learn.trained import load_trained

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "crossloco_synthetic.pt"
SPLITS = ["train", "held-out", "train", "train", "held-out", "train", "train", "held-out"]


@pytest.fixture(scope="module")
def fallen(tmp_path_factory):
    """The shipped policy on the eight synthetic clips for 1.5 s with a base-height limit its gait dips below (most
    episodes fall), and what each step left behind, recorded beside the evaluation."""
    runner = load_trained(SHIPPED, num_envs=8, env__episode_length_s=1.5, env__min_base_height=0.4)
    task, env = runner.task, runner.task.env
    task.motion.splits = list(SPLITS)
    stream, step = [], task.step
    tau = env.tau.numpy  # the torques of the step's last substep

    def spy(actions):
        out = step(actions)
        extras = out[3]
        stream.append({"s_r": env.final_obs["s_r"].clone().numpy(), "bits": extras["term_bits"].clone().numpy(),
                       "done": out[2].clone().numpy(), "tau": tau().copy()})
        return out

    task.step = spy
    ev = evaluate(task, runner.policy, runner.mappers, episodes=1)
    out = tmp_path_factory.mktemp("falls")
    write_report(ev, out)
    return runner, ev, stream, out


def test_every_fall_is_diagnosed_from_the_state_it_ended_in(fallen):
    runner, ev, stream, out = fallen
    env, motion = runner.task.env, runner.task.motion
    done = np.stack([s["done"] for s in stream])
    first = done.argmax(0)
    fell = [not e.upright for e in ev.episodes]
    assert 2 <= sum(fell) <= 8 and len(ev.falls) == sum(fell)
    rows = {r["clip"]: r for r in ev.falls}
    for i, e in enumerate(ev.episodes):
        if e.upright:
            assert e.clip not in rows
            continue
        r, t = rows[e.clip], int(first[i])
        s_r, bits = stream[t]["s_r"][i], int(stream[t]["bits"][i])
        assert r["split"] == SPLITS[i] and r["fall_s"] == pytest.approx((t + 1) * 0.02)
        assert r["base_height_m"] == pytest.approx(float(s_r[0]), abs=1e-6)
        assert ("low base" in r["cause"]) == bool(bits & 2) and ("contact" in r["cause"]) == bool(bits & 1)
        assert bool(r["bodies"]) or "contact" not in r["cause"]  # a contact names the collider on the ground
        assert set(filter(None, r["bodies"].split("+"))) <= set(env.watched_bodies)
        x, y, z, w = s_r[1:5]  # roll and pitch of the heading-free quaternion, by the textbook formulas
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        assert r["roll_deg"] == pytest.approx(math.degrees(roll), abs=1e-3)
        assert r["pitch_deg"] == pytest.approx(math.degrees(pitch), abs=1e-3)
        window = range(max(0, t - 49), t + 1)  # the last second: 50 policy steps
        torques = [np.linalg.norm(stream[k]["tau"][i]) for k in window]
        assert r["torque_mean_nm"] == pytest.approx(float(np.mean(torques)), rel=1e-4)
        ratio = max(np.max(np.abs(stream[k]["tau"][i]) / np.asarray(env.effort_limit)) for k in window)
        assert r["torque_peak_ratio"] == pytest.approx(float(ratio), rel=1e-4)
        q = [stream[k]["s_r"][i, 5:17] for k in window]
        assert r["limit_steps"] == sum(int(((qq < env.joint_lower) | (qq > env.joint_upper)).sum()) for qq in q)
        clip = motion.clips[i]  # episodes=1: env i plays clip i from its first frame, one frame per policy step
        f = t + 1
        assert r["clip_time_s"] == pytest.approx(f / 50.0)
        assert r["human_speed_mps"] == pytest.approx(float(np.linalg.norm(clip.root_vel[f, :2])), rel=1e-5)
        assert r["human_turn_dps"] == pytest.approx(math.degrees(float(clip.root_angvel[f, 2])), rel=1e-5)
        assert r["human_root_height_m"] == pytest.approx(float(clip.root_pos[f, 2]), rel=1e-6)
        speed_max = max(float(np.linalg.norm(c.root_vel[:, :2], axis=1).max())
                        for c, s in zip(motion.clips, SPLITS) if s == "train")
        seen = float(np.linalg.norm(clip.root_vel[max(0, f - 50):f + 1, :2], axis=1).max())
        assert ("speed" in r["outside_training"]) == (seen > speed_max)
        train = [c for c, s in zip(motion.clips, SPLITS) if s == "train"]  # the shares, counted over their frames
        v = np.concatenate([np.linalg.norm(c.root_vel[:, :2], axis=1) for c in train])
        w = np.concatenate([np.abs(c.root_angvel[:, 2]) for c in train])
        h = np.concatenate([c.root_pos[:, 2] for c in train])
        turned = float(np.abs(clip.root_angvel[max(0, f - 50):f + 1, 2]).max())
        assert r["train_share_faster"] == pytest.approx(float(np.mean(v >= seen)), abs=0.02)
        assert r["train_share_turning_faster"] == pytest.approx(float(np.mean(w >= turned)), abs=0.02)
        assert r["train_share_as_low"] == pytest.approx(float(np.mean(h <= clip.root_pos[f, 2])), abs=0.02)


def test_the_reports_carry_the_falls(fallen):
    _, ev, _, out = fallen
    with open(out / "falls.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["clip"] for r in rows] == [r["clip"] for r in ev.falls]
    assert float(rows[0]["base_height_m"]) == pytest.approx(ev.falls[0]["base_height_m"], rel=1e-3)
    md = (out / "metrics.md").read_text()
    assert f"Falls: {len(ev.falls)} of 8 episodes" in md
    shares = ("train_share_faster", "train_share_turning_faster", "train_share_as_low")
    rare = sum(min(float(r[k]) for k in shares) < 0.01 for r in rows)  # read back from the CSV
    assert f"; {rare} in motion that fewer than 1% of the training frames match" in md


def test_a_run_clip_leaves_the_range_of_walking_clips():
    """training_ranges over the training clips' frames, and a faster clip is outside them."""
    from crossloco.motion.clips import load_clips

    synthetic = Path(__file__).resolve().parents[1] / "data" / "synthetic"
    walk, run = load_clips([synthetic / "walk.bvh", synthetic / "run.bvh"])
    r = training_ranges([walk, run], ["train", "held-out"])
    assert r["speed_max"] == pytest.approx(float(np.linalg.norm(walk.root_vel[:, :2], axis=1).max()))
    assert r["root_height"] == [pytest.approx(float(walk.root_pos[:, 2].min())), pytest.approx(float(walk.root_pos[:, 2].max()))]
    assert float(np.linalg.norm(run.root_vel[:, :2], axis=1).max()) > r["speed_max"]
    np.testing.assert_array_equal(r["p_h_max"], walk.p_h.max(axis=0))
    assert training_ranges([walk, run], [None, None])["speed_max"] > r["speed_max"]  # no split: every clip counts
    assert training_ranges([walk, run], ["held-out", "held-out"]) is None  # nothing says what trained


def test_the_share_of_training_frames_read_off_the_quantiles_matches_a_count():
    """share_at_least / share_at_most from the recorded quantiles against counting the frames (NumPy): within the
    levels' spacing, 0.1% in the tails where a fall's motion is rare; 0 beyond the largest frame, 1 below the least;
    a record without quantiles (written before they were kept) leaves a fall's shares unknown."""
    from crossloco.evaluation.falls import _shares
    from crossloco.motion.clips import find_clips, load_clips
    from crossloco.motion.coverage import share_at_least, share_at_most

    clips = load_clips(find_clips(Path(__file__).resolve().parents[1] / "data" / "synthetic"))
    r = training_ranges(clips, ["train"] * len(clips))
    v = np.concatenate([np.linalg.norm(c.root_vel[:, :2], axis=1) for c in clips])
    h = np.concatenate([c.root_pos[:, 2] for c in clips])
    for p, tol in ((0.5, 0.02), (0.9, 0.02), (0.995, 0.0015), (0.999, 0.0015)):
        x = float(np.quantile(v, p))
        assert share_at_least(r["speed_quantiles"], x) == pytest.approx(float(np.mean(v >= x)), abs=tol)
        y = float(np.quantile(h, 1 - p))
        assert share_at_most(r["root_height_quantiles"], y) == pytest.approx(float(np.mean(h <= y)), abs=tol)
    assert share_at_least(r["speed_quantiles"], float(v.max()) + 0.1) == 0.0
    assert share_at_least(r["speed_quantiles"], float(v.min()) - 0.1) == 1.0
    assert share_at_most(r["root_height_quantiles"], float(h.min()) - 0.1) == 0.0
    w = np.concatenate([np.abs(c.root_angvel[:, 2]) for c in clips])
    assert np.mean(w == 0.0) > 0.05  # straight walks: a tie at 0 that "at least" must count whole
    assert share_at_least(r["turn_quantiles"], 0.0) == 1.0
    old = {k: r[k] for k in ("speed_max", "turn_max", "root_height", "p_h_min", "p_h_max")}
    assert set(_shares(old, 1.0, 1.0, 0.9).values()) == {UNKNOWN}
    from crossloco.evaluation.report import falls_lines

    row = {"cause": "contact", "bodies": "trunk", "outside_training": "", **_shares(old, 1.0, 1.0, 0.9)}
    assert "how rare their motion was in training is unknown" in falls_lines([row], 1)[0]
    row.update(_shares(r, 1.0, 1.0, 0.9))
    assert "fewer than 1% of the training frames match" in falls_lines([row], 1)[0]
    assert all(isinstance(x, float) for x in _shares(r, 1.0, 1.0, 0.9).values())


def test_a_policy_file_records_what_its_training_clips_cover(tmp_path):
    """A run's policy file carries the ranges of its training clips (NumPy over the clip files, the held-out one
    left out), and --training-motions computes the same from the clips for files without the record."""
    from crossloco.learn.checkpoint import load, save_policy
    from crossloco.learn.runner import Runner, make_config
    from crossloco.motion.clips import find_clips, load_clips

    small = dict(network__actor_hidden=(32, 32), network__critic_hidden=(32, 32), network__mapper_hidden=(32, 32))
    cfg = make_config("crossloco", env__num_envs=2, motion__holdout_clips=("run",), **small)
    runner = Runner(cfg, tmp_path / "run", log=lambda s: None)
    record = load(save_policy(runner.state_dict(), tmp_path / "policy.pt"))["motion_ranges"]
    synthetic = Path(__file__).resolve().parents[1] / "data" / "synthetic"
    clips = {c.name: c for c in load_clips(find_clips(synthetic))}
    train = [c for n, c in clips.items() if n != "run"]
    speed = max(float(np.linalg.norm(c.root_vel[:, :2], axis=1).max()) for c in train)
    assert record["speed_max"] == pytest.approx(speed)
    assert float(np.linalg.norm(clips["run"].root_vel[:, :2], axis=1).max()) > record["speed_max"]
    assert record["turn_max"] == pytest.approx(max(float(np.abs(c.root_angvel[:, 2]).max()) for c in train))
    np.testing.assert_allclose(record["p_h_min"], np.min([c.p_h.min(axis=0) for c in train], axis=0), rtol=1e-6)
    again = ranges_of_motions(synthetic, runner.cfg.motion)  # the run's config names its training clips
    assert again["speed_max"] == pytest.approx(record["speed_max"]) and again["p_h_max"] == pytest.approx(record["p_h_max"])


def test_falls_on_unseen_clips_are_judged_against_the_policys_training_ranges(tmp_path):
    """Every clip held out (a user's own mocap): without the policy's ranges the comparison is unknown, not
    "inside" (the clips against themselves); with them, each fall's speed is judged against them (NumPy)."""
    runner = load_trained(SHIPPED, num_envs=8, env__episode_length_s=1.5, env__min_base_height=0.4)
    task, motion = runner.task, runner.task.motion
    task.motion.splits = ["held-out"] * 8
    assert runner.motion_ranges is None  # the synthetic policy predates the record
    ev = evaluate(task, runner.policy, runner.mappers, episodes=1)
    assert ev.falls and all(r["outside_training"] == UNKNOWN == r["pose_dims_outside"] for r in ev.falls)
    write_report(ev, tmp_path / "unknown")
    assert "against no known training range" in (tmp_path / "unknown" / "metrics.md").read_text()
    walk = motion.clips[motion.names.index("walk")]
    ranges = training_ranges([walk], ["train"])
    ev = evaluate(task, runner.policy, runner.mappers, episodes=1, ranges=ranges)
    walk_speed = float(np.linalg.norm(walk.root_vel[:, :2], axis=1).max())
    judged = 0
    for r in ev.falls:
        clip = motion.clips[motion.names.index(r["clip"])]
        f = round(r["clip_time_s"] * 50)
        seen = float(np.linalg.norm(clip.root_vel[max(0, f - 50):f + 1, :2], axis=1).max())
        assert ("speed" in r["outside_training"]) == (seen > walk_speed)
        assert isinstance(r["pose_dims_outside"], int)
        judged += seen > walk_speed
    assert judged >= 1  # some fall came faster than the walk: the check can say "outside"


def test_robustness_judges_every_condition_against_the_given_training_motions(tmp_path, monkeypatch):
    """--training-motions reaches every condition of `crossloco robustness`: each one's policy carries the ranges of
    exactly those clips (NumPy over the clip), and a path holding none of the policy's clips is refused in one line
    before any evaluation."""
    from click.testing import CliRunner

    import crossloco.evaluation.robustness as robustness
    from crossloco.cli.main import cli
    from crossloco.motion.clips import load_clips

    walk_file = Path(__file__).resolve().parents[1] / "data" / "synthetic" / "walk.bvh"
    (walk,) = load_clips([walk_file])
    seen, load = [], robustness.load_condition

    def spy(*args, **kwargs):
        trained = load(*args, **kwargs)
        seen.append(trained.motion_ranges)
        return trained

    monkeypatch.setattr(robustness, "load_condition", spy)
    out = tmp_path / "rb"
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), "--motions", str(walk_file), "--seconds", "0.2",
                                 "--condition", "friction-0.4", "--no-sim2sim", "--training-motions", str(walk_file),
                                 "--quiet", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert len(seen) == 2  # nominal, friction-0.4
    for ranges in seen:
        assert ranges["speed_max"] == pytest.approx(float(np.linalg.norm(walk.root_vel[:, :2], axis=1).max()))
        np.testing.assert_allclose(ranges["p_h_max"], walk.p_h.max(axis=0), rtol=1e-6)
    other = tmp_path / "other"
    other.mkdir()
    (other / "dance.bvh").write_bytes(walk_file.read_bytes())  # a clip the policy never trained on, by name
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), "--motions", str(walk_file), "--seconds", "0.2",
                                 "--condition", "friction-0.4", "--no-sim2sim", "--training-motions", str(other),
                                 "--out", str(tmp_path / "no")])
    assert r.exit_code == 1 and str(other) in r.output and "none of its 1 clips" in r.output, r.output
    assert not (tmp_path / "no" / "nominal").exists()


def test_clearance_rises_with_the_robot_and_goes_negative_through_the_ground():
    """Raising the whole robot by d raises every watched collider's lowest point by d (analytic), and a robot
    sunk below the floor has its trunk below it."""
    import newton
    import warp as wp

    from crossloco.sim.env import QuadrupedEnv

    env = QuadrupedEnv(num_envs=2, device="cpu")
    m = env.model

    def clearance_with_base_at(dz):
        q = env.init_q.numpy().copy()
        q[2::env.coords_per_env] += dz  # the free root's z of each env
        env.state_0.joint_q.assign(q)
        newton.eval_fk(m, env.state_0.joint_q, env.state_0.joint_qd, env.state_0)
        return env.watched_clearance().clone().numpy()

    c0 = clearance_with_base_at(0.0)
    assert c0.shape == (2, len(env.watched_bodies)) and (c0 > 0).all()  # standing: nothing watched touches
    np.testing.assert_allclose(clearance_with_base_at(0.5), c0 + 0.5, atol=1e-5)
    trunk = [k for k, b in enumerate(env.watched_bodies) if b == env.robot.trunk]
    assert trunk and (clearance_with_base_at(-1.0)[:, trunk] < 0).all()
    wp.synchronize()


def test_a_fall_under_pushes_names_the_last_push(tmp_path):
    """Under pushes every 0.1 s, each fall's row counts the pushes of its episode and gives the last one's time to the
    fall, speed and direction in the base's heading frame, against the kicks and headings recorded beside the
    evaluation at every step (NumPy)."""
    from crossloco.sim.randomization import perturbation_overrides

    runner = load_trained(SHIPPED, num_envs=8, env__episode_length_s=1.5, env__min_base_height=0.4,
                          **perturbation_overrides("push-1.0", 0.1))
    task, env = runner.task, runner.task.env
    task.motion.splits = list(SPLITS)
    stream, step = [], task.step

    def spy(actions):
        out = step(actions)
        stream.append({"kick": env.randomization.kick.clone().numpy(), "psi": env.final_obs["root"][:, 4].clone().numpy(),
                       "done": out[2].clone().numpy()})
        return out

    task.step = spy
    ev = evaluate(task, runner.policy, runner.mappers, episodes=1)
    kicks = np.stack([s["kick"] for s in stream])
    done = np.stack([s["done"] for s in stream])
    first = done.argmax(0)
    rows = {r["clip"]: r for r in ev.falls}
    assert len(rows) >= 2
    for i, e in enumerate(ev.episodes):
        assert e.pushes == int((np.abs(kicks[: (first[i] + 1) if done[:, i].any() else len(stream), i]).sum(1) > 0).sum())
        if e.upright:
            continue
        r, t = rows[e.clip], int(first[i])
        hits = np.flatnonzero(np.abs(kicks[: t + 1, i]).sum(1) > 0)
        assert r["pushes"] == len(hits) == e.pushes and len(hits) >= 1
        last = int(hits[-1])
        assert r["since_push_s"] == pytest.approx((t - last + 1) * 0.02)
        kx, ky = kicks[last, i]
        assert r["push_speed_mps"] == pytest.approx(1.0, rel=1e-5)  # push-1.0 kicks at 1 m/s, curriculum off
        rel = math.degrees(math.atan2(ky, kx) - stream[last]["psi"][i])
        assert r["push_heading_deg"] == pytest.approx((rel + 180) % 360 - 180, abs=1e-3)
    write_report(ev, tmp_path)
    md = (tmp_path / "metrics.md").read_text()
    soon = [r for r in ev.falls if r["since_push_s"] <= 1.0]
    sides = {"forwards": 0, "to the left": 0, "to the right": 0, "backwards": 0}
    for r in soon:  # the quadrants of the kick's direction in the heading frame, by hand
        h = r["push_heading_deg"]
        sides["forwards" if -45 <= h < 45 else "to the left" if 45 <= h < 135 else "to the right" if -135 <= h < -45
              else "backwards"] += 1
    by_side = ", ".join(f"{k} {v}" for k, v in sides.items())
    assert f" {len(soon)} of the falls came within 1 s of a push" in md
    assert f"by the side the push kicked towards: {by_side}." in md
    with open(tmp_path / "falls.csv", newline="") as f:
        assert [int(r["pushes"]) for r in csv.DictReader(f)] == [r["pushes"] for r in ev.falls]
