"""Streaming control: the constant-twist prediction of x_h, a hostile stream, and the drive CLI."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from crossloco.apps.drive import DriveController, FeatureStream, live, parse_frame, replay
from crossloco.cli.main import cli
from crossloco.core.rotations import wrap_angle, yaw_matrix
from crossloco.motion.human import human_feature
from crossloco.motion.skeleton import CANONICAL
from tests.test_motion import make_clip, rigid_motion

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "crossloco_synthetic.pt"
OFFSETS = (1 / 30, 2 / 30, 10 / 30, 1.0)


def test_constant_twist_prediction_is_exact_for_a_constant_twist():
    # walking at 1.1 m/s along a circle (yaw rate 0.5 rad/s): the future really is a constant twist
    w, v = 0.5, 1.1
    psi = lambda t: 0.3 + w * t  # noqa: E731
    pos = lambda t: np.array([v / w * (np.sin(psi(t)) - np.sin(0.3)), -v / w * (np.cos(psi(t)) - np.cos(0.3)), 0.0])  # noqa: E731
    clip = make_clip(rigid_motion(300, 50.0, psi, pos))  # 6 s at 50 Hz: the reference x_h uses the real future
    stream = FeatureStream(OFFSETS, velocity_window_s=0.02)
    f = 100
    for k in range(f - 5, f + 1):  # the stream sees only the past
        stream.push(k / 50.0, clip.canonical[k])
    x_pred, p_h = stream.features()
    x_true = human_feature(clip.frame_table(), clip.heading, f, np.array(OFFSETS) * 50.0)
    np.testing.assert_allclose(p_h, clip.p_h[f], atol=1e-5)
    # backward vs central differences differ by O(dt) on a curve: 1 cm/s, 0.01 rad/s level
    np.testing.assert_allclose(x_pred, x_true, atol=0.03)
    x = x_pred.reshape(4, 47)
    np.testing.assert_allclose(x[:, 28], w, atol=1e-3)  # yaw rate (angular velocity z)
    speed = np.linalg.norm(x[:, 23:25], axis=1)
    np.testing.assert_allclose(speed, v, atol=0.01)
    # the velocity turns with the predicted heading: after 1 s it points 0.5 rad to the left
    assert math.atan2(x[3, 24], x[3, 23]) - math.atan2(x[0, 24], x[0, 23]) == pytest.approx(w * (1 - 1 / 30), abs=0.02)


def test_stream_root_reference_matches_the_training_reference():
    """s̄_root from the stream is training's (kernels.motion.reference_frame) on the unsmoothed trajectory: the
    human walks a circle from heading 0.3; anchored at frame 40, then again at frame 150 after reanchor()."""
    w, v = 0.5, 1.1
    psi = lambda t: 0.3 + w * t  # noqa: E731
    pos = lambda t: np.array([v / w * (np.sin(psi(t)) - np.sin(0.3)), -v / w * (np.cos(psi(t)) - np.cos(0.3)), 0.0])  # noqa: E731
    clip = make_clip(rigid_motion(250, 50.0, psi, pos))
    traj, scale = clip.trajectory(), 0.42 / clip.standing_hip_height
    stream = FeatureStream(OFFSETS, velocity_window_s=0.02, robot_base_height=0.42)

    def expected(f, f0):  # NumPy from the clip's trajectory, the motion-library rule
        R0 = yaw_matrix(np.array(-traj[f0, 4]))[:2, :2]
        return np.r_[scale * R0 @ (traj[f, :2] - traj[f0, :2]), scale * R0 @ traj[f, 2:4], wrap_angle(traj[f, 4] - traj[f0, 4])]

    for k in range(40, 250):
        stream.push(k / 50.0, clip.canonical[k])
        if k == 150:
            stream.reanchor()
        got = stream.root_reference()
        want = expected(k, 40 if k < 150 else 150)
        np.testing.assert_allclose(got[[0, 1, 4]], want[[0, 1, 4]], atol=1e-5)
        if k > 41:  # a backward difference against a central one on a curve of radius 2.2 m: O(v w dt) = 1 cm/s
            np.testing.assert_allclose(got[2:4], want[2:4], atol=0.015)
    assert np.linalg.norm(got[:2]) > 0.5 and abs(got[4]) > 0.9  # it really walked and turned since frame 150


def test_parse_frame_formats_and_errors():
    joints = {c: [float(i), 0.0, 1.0] for i, c in enumerate(CANONICAL)}
    t, pos = parse_frame(json.dumps({"t": 1.5, "joints": joints}))
    assert t == 1.5 and pos.shape == (15, 3) and pos[3, 0] == 3.0
    t, pos2 = parse_frame({"t": 2, "positions": pos.tolist()})
    np.testing.assert_array_equal(pos, pos2)
    for bad in ["not json", json.dumps({"joints": joints}), json.dumps({"t": 0, "positions": [[0, 0]]}),
                json.dumps({"t": 0, "joints": {"root": [0, 0, 0]}})]:
        with pytest.raises(ValueError):
            parse_frame(bad)


def _line(t, joints):
    return json.dumps({"t": t, "positions": joints.tolist()})


def test_hostile_stream_is_survived_and_reported():
    from crossloco.config import override
    from crossloco.learn.checkpoint import load_policy
    from crossloco.sim.env import QuadrupedEnv

    cfg, policy, _ = load_policy(SHIPPED)
    env = QuadrupedEnv(cfg=override(cfg.env, num_envs=1, device="cpu", episode_length_s=1e6))
    ctl = DriveController(policy, env, FeatureStream(OFFSETS, stale_s=0.2))
    clip = make_clip(rigid_motion(200, 50.0, lambda t: 0.0, lambda t: np.array([0.8 * t, 0.0, 0.0])))
    lines = []
    for k in range(200):
        t = k / 50.0
        if 50 <= k < 100:
            continue  # a 1 s outage
        lines.append(_line(t, clip.canonical[k]))
        if k == 20:
            lines.append("{garbage")
            lines.append(_line(t + 0.01, np.full((15, 3), np.nan)))
        if k == 30:
            lines.append(_line(t - 0.1, clip.canonical[k]))  # late, out of order
    out = []
    stats = replay(ctl, lines, emit=out.append)
    assert stats.malformed == 1 and stats.nonfinite == 1 and stats.out_of_order == 1 and stats.frames == 150
    assert all(np.isfinite(c["q_target"]).all() for c in out)
    held = [c["t"] for c in out if c["held"]]
    # the outage starts at 0.98 s (last frame) and lasts until 2.0 s; after stale_s = 0.2 commands are held
    assert len(held) == pytest.approx(40, abs=2) and min(held) == pytest.approx(1.2, abs=0.03) and max(held) < 2.0
    held_cmds = [c["q_target"] for c in out if c["held"]]
    assert all(c == held_cmds[0] for c in held_cmds)  # the last good command, unchanged
    assert len(out) == pytest.approx(199, abs=1)  # one command per 20 ms over 3.98 s


HOSTILE = [b"[" * 60000, b"{" * 60 + b"}" * 60, b"[" * 900 + b"]" * 900, b"\xff\xfe\x00garbage", b"",
           b'{"t": 1, "positions": [[' + b"9" * 400 + b", 0, 0]" + b", [0, 0, 1]" * 14 + b"]}",  # too large for a float
           b'{"t": ' + b"9" * 400 + b', "positions": []}', b'{"t": [1], "positions": []}',
           b'{"t": 1, "joints": {"root": {}}}', b'{"t": 1, "positions": ' + b"1" * 5000 + b"}",
           b'{"t": "x", "positions": [[0, 0, 0]]}', b'[{"t": 1}]', b"null", b"1e999"]


def test_any_bytes_are_a_frame_or_a_counted_drop_over_udp():
    """Hostile datagrams sent over loopback to a drive source: each one is a counted drop (never an exception), and
    the valid frame sent after them is accepted."""
    import socket
    import time

    from crossloco.apps.drive_io import open_source

    clip = make_clip(rigid_motion(5, 50.0, lambda t: 0.0, lambda t: np.array([t, 0.0, 0.0])))
    stream = FeatureStream(OFFSETS, robot_base_height=0.42)
    with open_source("udp::0") as src, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        assert src.address[0] == "127.0.0.1"
        for d in [_line(0.0, clip.canonical[0]).encode(), *HOSTILE, _line(0.02, clip.canonical[1]).encode()]:
            s.sendto(d, src.address)
        got, end = [], time.monotonic() + 2.0
        while len(got) < len(HOSTILE) + 2 and time.monotonic() < end:
            got += src.poll()
            time.sleep(0.005)
    assert len(got) == len(HOSTILE) + 2
    accepted = [stream.push_line(d) for d in got]
    assert accepted == [True] + [False] * len(HOSTILE) + [True]
    assert stream.stats.frames == 2 and stream.stats.dropped == len(HOSTILE) == stream.stats.malformed + stream.stats.nonfinite
    assert stream.latest_time == 0.02 and np.isfinite(stream.features()[0]).all()
    for d in HOSTILE:  # and parse_frame itself raises ValueError only
        with pytest.raises(ValueError):
            parse_frame(d)


def test_times_far_off_the_streams_clock_are_refused_and_the_stream_goes_on():
    """t = 1e300 (or inf, or beyond 1e10 s) is refused, so the valid frames after it are not out of order; a frame
    more than max_ahead_s (5 s) ahead of the newest accepted one or of the receiver's clock is refused too."""
    clip = make_clip(rigid_motion(60, 50.0, lambda t: 0.0, lambda t: np.array([t, 0.0, 0.0])))
    stream = FeatureStream(OFFSETS, robot_base_height=0.42)
    for k in range(10):
        assert stream.push(k / 50.0, clip.canonical[k])
    for t in (1e300, math.inf, -1e300, 2e10):
        assert not stream.push(t, clip.canonical[10])
    assert stream.stats.nonfinite == 4 and stream.stats.out_of_order == 0
    assert not stream.push(0.18 + 5.1, clip.canonical[10]) and stream.stats.far_ahead == 1
    assert not stream.push(6.0, clip.canonical[10], now=0.25) and stream.stats.far_ahead == 2  # of the receiver's clock
    assert stream.push(4.0, clip.canonical[10], now=0.25)  # 4 s ahead of the receiver's clock: an offset, taken
    stream2 = FeatureStream(OFFSETS, robot_base_height=0.42)
    for k in range(40):  # every valid frame after the bad ones is taken
        assert stream2.push(k / 50.0, clip.canonical[k]) == (k < 40)
        if k == 20:
            assert not stream2.push(1e300, clip.canonical[k]) and not stream2.push(k / 50 + 60.0, clip.canonical[k])
    assert stream2.stats.frames == 40 and stream2.stats.out_of_order == 0 and stream2.stats.dropped == 2
    out = []  # a replay does not step its clock to t = 1e300 (it would never end)
    ctl = type("Ctl", (), {"stream": FeatureStream(OFFSETS, robot_base_height=0.42), "step": lambda self, now: {"t": now}})()
    lines = [_line(k / 50, clip.canonical[k]) for k in range(20)]
    replay(ctl, [*lines[:10], _line(1e300, clip.canonical[10]), _line(9.0, clip.canonical[10]), *lines[10:]], emit=out.append)
    assert len(out) == 20 and ctl.stream.stats.frames == 20 and ctl.stream.stats.dropped == 2


def test_stale_is_measured_on_the_receivers_clock_and_a_stale_live_stream_restarts():
    clip = make_clip(rigid_motion(60, 50.0, lambda t: 0.0, lambda t: np.array([t, 0.0, 0.0])))
    stream = FeatureStream(OFFSETS, stale_s=0.5, robot_base_height=0.42)
    assert stream.push(100.0, clip.canonical[0], now=97.0)  # the sender's clock runs 3 s ahead of the receiver's
    assert not stream.is_stale(97.4) and stream.is_stale(97.6)  # stale 0.5 s after it arrived, not at t + 0.5
    # the sender restarts its clock: behind the newest frame, refused while the stream is fresh, then a new start
    assert not stream.push(0.0, clip.canonical[1], now=97.3) and stream.stats.out_of_order == 1
    assert stream.push(0.5, clip.canonical[2], now=97.7) and stream.stats.restarts == 1 and stream.latest_time == 0.5
    assert [f[0] for f in stream.frames] == [0.5] and np.isfinite(stream.features()[0]).all()


def _live_controller(stale_s=0.3):
    from crossloco.config import override
    from crossloco.learn.checkpoint import load_policy
    from crossloco.sim.env import QuadrupedEnv

    cfg, policy, _ = load_policy(SHIPPED)
    env = QuadrupedEnv(cfg=override(cfg.env, num_envs=1, device="cpu", episode_length_s=1e6))
    return DriveController(policy, env, FeatureStream(OFFSETS, stale_s=stale_s))


def test_a_live_stream_survives_t_1e300_and_a_frozen_input_is_held():
    """A live sender (its clock 1000 s ahead of ours) sends a frame at t = 1e300 after 0.4 s: it is refused, every
    valid frame after it is taken and commands stay live. At 1.2 s the sender freezes (resends its last frame):
    within stale_s of the receiver's clock every command is held."""
    import time

    ctl = _live_controller(stale_s=0.3)
    ctl.step(0.0)  # the first step compiles and warms up (seconds on a cold cache): not part of the stream
    ctl.stream.stats.held_steps = 0
    clip = make_clip(rigid_motion(200, 50.0, lambda t: 0.0, lambda t: np.array([0.5 * t, 0.0, 0.0])))
    start, sent, state = time.perf_counter(), [], {"k": 0, "bad": False}

    def poll():
        elapsed, out = time.perf_counter() - start, []
        while state["k"] / 50 <= min(elapsed, 1.2):  # a 50 Hz sender, frozen at 1.2 s
            out.append(_line(1000 + state["k"] / 50, clip.canonical[state["k"]]))
            sent.append(elapsed)
            state["k"] += 1
        if elapsed > 0.4 and not state["bad"]:
            out.append(_line(1e300, clip.canonical[0]))
            state["bad"] = True
        if elapsed > 1.2:
            out.append(_line(1000 + (state["k"] - 1) / 50, clip.canonical[state["k"] - 1]))  # the same frame again
        return out

    out = []
    stats = live(ctl, poll, emit=lambda c: out.append((time.perf_counter() - start, c)), max_seconds=2.2)
    assert stats.nonfinite == 1 and stats.frames == len(sent) == state["k"]  # no valid frame lost after t = 1e300
    assert stats.out_of_order >= 1 and stats.far_ahead == 0 and stats.restarts == 0
    live_cmds = [c["held"] for w, c in out if 0.2 < w < 1.1]
    assert live_cmds and not any(live_cmds)  # live commands before the freeze, through the bad frame
    frozen = [c["held"] for w, c in out if w > 1.2 + 0.3 + 0.3]
    assert frozen and all(frozen)  # the frozen input is held: its timestamps are 1000 s ahead of us, and repeat


def test_the_streams_reference_is_scored_and_restarts_when_the_robot_is_reset():
    """The env's r_root scores the stream's s̄_root; after a reset (here a fall forced on the 50th step) s̄_root
    starts again from the robot's spawn point instead of staying metres ahead of it."""
    from crossloco.config import override
    from crossloco.learn.checkpoint import load_policy
    from crossloco.sim.env import QuadrupedEnv

    cfg, policy, _ = load_policy(SHIPPED)
    env = QuadrupedEnv(cfg=override(cfg.env, num_envs=1, device="cpu", episode_length_s=1e6))
    stream = FeatureStream(OFFSETS)
    ctl = DriveController(policy, env, stream)
    clip = make_clip(rigid_motion(60, 50.0, lambda t: 0.0, lambda t: np.array([1.0 * t, 0.0, 0.0])))
    real_step = env.step

    def falls_on_step_50(action, k=[0]):
        k[0] += 1
        result = real_step(action)
        if k[0] == 50:
            result.dones.fill_(True)
        return result

    env.step = falls_on_step_50
    for k in range(60):
        stream.push(k / 50.0, clip.canonical[k])
        ctl.step(k / 50.0)
        if k != 49:  # the step that reset: the env holds the old s̄_root until the next step writes the new one
            np.testing.assert_array_equal(env.root_reference[0].numpy(), stream.root_reference())
        if k == 48:
            assert stream.root_reference()[0] > 0.3  # ~1 s at 1 m/s, scaled by 0.42 / hip height
    assert 0.02 < stream.root_reference()[0] < 0.1  # 10 frames since the re-anchor at frame 50


def test_cli_drive_scripted_and_bad_source(tmp_path):
    out = tmp_path / "cmd.jsonl"
    r = CliRunner().invoke(cli, ["drive", str(SHIPPED), "--source", "scripted:1,1.0,0", "--out", str(out)])
    assert r.exit_code == 0, r.output
    cmds = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(cmds) == pytest.approx(50, abs=1) and all(len(c["q_target"]) == 12 for c in cmds)
    assert "0 steps held" in r.output
    # --stochastic samples pi (seed 0): other commands than the mean's, the same on a second run
    sampled = []
    for k in range(2):
        r = CliRunner().invoke(cli, ["drive", str(SHIPPED), "--source", "scripted:1,1.0,0", "--stochastic",
                                     "--out", str(tmp_path / f"s{k}.jsonl")])
        assert r.exit_code == 0, r.output
        sampled.append([json.loads(line)["action"] for line in (tmp_path / f"s{k}.jsonl").read_text().splitlines()])
    assert sampled[0] == sampled[1] and sampled[0][0] != cmds[0]["action"]
    r = CliRunner().invoke(cli, ["drive", str(SHIPPED), "--source", "tcp:nowhere"])
    assert r.exit_code != 0 and "unknown source" in r.output
    r = CliRunner().invoke(cli, ["drive", str(SHIPPED), "--source", "scripted:1,x"])
    assert r.exit_code != 0 and "SECONDS,SPEED,TURN" in r.output


def test_cli_drive_from_a_humanml3d_file(tmp_path):
    """Text-to-motion output (HumanML3D joint positions) drives the robot: here a file made from a synthetic clip."""
    from crossloco.motion.humanml3d import humanml3d_from_bvh, write_humanml3d

    npy = write_humanml3d(humanml3d_from_bvh(Path(__file__).resolve().parents[1] / "data" / "synthetic" / "walk.bvh"),
                          tmp_path / "walk.npy")
    out = tmp_path / "cmd.jsonl"
    r = CliRunner().invoke(cli, ["drive", str(SHIPPED), "--source", f"humanml3d:{npy}", "--seconds", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    cmds = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(cmds) == 50 and not any(c["held"] for c in cmds)


def test_cli_drive_records_a_usd_stage(tmp_path):
    from pxr import Usd

    usda = tmp_path / "drive.usda"
    r = CliRunner().invoke(cli, ["drive", str(SHIPPED), "--source", "scripted:1,0.8,0", "--out", str(tmp_path / "c.jsonl"),
                                 "--record", str(usda)])
    assert r.exit_code == 0, r.output
    stage = Usd.Stage.Open(str(usda))
    assert stage.GetTimeCodesPerSecond() == 50 and stage.GetEndTimeCode() >= 45
    assert stage.GetPrimAtPath("/World/Robot").IsValid() and stage.GetPrimAtPath("/World/Human").IsValid()


def test_sigint_and_sigterm_ask_the_loop_to_stop_and_the_handlers_go_back():
    import os
    import signal

    from crossloco.cli.drive import _stop_on_signals

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with _stop_on_signals() as stop:
        assert stop["signal"] is None
        os.kill(os.getpid(), signal.SIGINT)  # handled: no KeyboardInterrupt
        for _ in range(100):
            if stop["signal"]:
                break
        assert stop["signal"] == "SIGINT"
        assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before  # a second one acts
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


@pytest.mark.parametrize("sig", ["SIGTERM"])
def test_a_signal_stops_drive_cleanly_and_the_recording_and_summary_are_written(tmp_path, sig):
    """``drive --record`` in a process of its own, a 60 s scripted source paced to the wall clock: SIGTERM once
    commands flow ends it at once with the commands, the USD stage (+ .npz) and the summary written, exit 0
    (SIGINT takes the same handler: the test above)."""
    import signal
    import subprocess
    import sys
    import time

    from pxr import Usd

    cmds, usda = tmp_path / "c.jsonl", tmp_path / "drive.usda"
    with open(tmp_path / "stderr.txt", "w") as err:
        p = subprocess.Popen([sys.executable, "-m", "crossloco.cli.main", "drive", str(SHIPPED), "--source",
                              "scripted:60,1.0,0", "--realtime", "--out", str(cmds), "--record", str(usda)],
                             cwd=Path(__file__).resolve().parents[1], stdout=subprocess.DEVNULL, stderr=err)
        try:
            end = time.monotonic() + 120
            while time.monotonic() < end and p.poll() is None:
                if cmds.exists() and len(cmds.read_text().splitlines()) >= 25:  # half a second of commands
                    break
                time.sleep(0.1)
            assert p.poll() is None, (tmp_path / "stderr.txt").read_text()
            p.send_signal(getattr(signal, sig))
            assert p.wait(timeout=120) == 0, (tmp_path / "stderr.txt").read_text()
        finally:
            if p.poll() is None:
                p.kill()
    stderr = (tmp_path / "stderr.txt").read_text()
    assert f"drive: stopped by {sig}" in stderr and f"wrote {usda}" in stderr, stderr
    summary = [line for line in stderr.splitlines() if line.startswith("drive: ") and " frames, dropped " in line]
    assert len(summary) == 1, stderr
    lines = cmds.read_text().splitlines()
    assert 25 <= len(lines) < 50 * 30 and all(len(json.loads(line)["q_target"]) == 12 for line in lines)
    stage = Usd.Stage.Open(str(usda))
    assert stage.GetPrimAtPath("/World/Robot").IsValid() and stage.GetEndTimeCode() >= 20
    assert usda.with_suffix(".npz").is_file()


def test_cli_drive_udp_in_and_out(tmp_path):
    """Frames in over UDP (live source, wall clock), commands out over UDP."""
    import socket
    import threading
    import time

    recv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    recv.bind(("127.0.0.1", 0))
    recv.settimeout(0.2)
    out_port = recv.getsockname()[1]
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    in_port = probe.getsockname()[1]
    probe.close()
    clip = make_clip(rigid_motion(100, 50.0, lambda t: 0.0, lambda t: np.array([0.5 * t, 0.0, 0.0])))
    got = []

    started, finished = threading.Event(), threading.Event()

    def sender():
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        started.wait(300)  # the CLI loads the policy and builds the env first; its first (held) command says it is up
        for k in range(50):
            s.sendto(_line(k / 50.0, clip.canonical[k]).encode(), ("127.0.0.1", in_port))
            s.sendto(b"{bad json", ("127.0.0.1", in_port))
            if k == 10:  # each of these killed the process once
                for d in HOSTILE:
                    s.sendto(d, ("127.0.0.1", in_port))
            time.sleep(0.02)

    def receiver():
        while not finished.is_set():
            try:
                got.append(json.loads(recv.recv(65536)))
                started.set()
            except socket.timeout:
                pass

    threads = [threading.Thread(target=sender), threading.Thread(target=receiver)]
    for t in threads:
        t.start()
    r = CliRunner().invoke(cli, ["drive", str(SHIPPED), "--source", f"udp:127.0.0.1:{in_port}", "--seconds", "4",
                                 "--out", f"udp:127.0.0.1:{out_port}"])
    time.sleep(0.5)  # the last datagrams in flight
    finished.set()
    started.set()  # a run that never commanded must not leave the sender waiting
    for t in threads:
        t.join()
    assert r.exit_code == 0, r.output
    # 4 s at 50 Hz is 200 commands; the CPU sim step (~25 ms alone, several times that on a loaded 2-core machine)
    # lags the wall clock, so the count is only a floor; every command is whole
    assert len(got) >= 10 and all(len(c["q_target"]) == 12 for c in got)
    assert any(not c["held"] for c in got) and got[0]["held"]  # held until frames arrive, then live commands
    assert max(c["dropped"] for c in got) >= 40 + len(HOSTILE)  # the bad datagrams were counted


def test_cli_export_usd_from_a_humanml3d_motion(tmp_path):
    from pxr import Usd

    from crossloco.motion.humanml3d import humanml3d_from_bvh, write_humanml3d

    npy = write_humanml3d(humanml3d_from_bvh(Path(__file__).resolve().parents[1] / "data" / "synthetic" / "turn_left.bvh"),
                          tmp_path / "text2motion.npy")
    out = tmp_path / "t2m.usda"
    r = CliRunner().invoke(cli, ["export", "usd", str(SHIPPED), "--motions", str(npy), "--clip", "text2motion",
                                 "--seconds", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    stage = Usd.Stage.Open(str(out))
    assert stage.GetEndTimeCode() == 49 and stage.GetPrimAtPath("/World/Human").IsValid()


def test_a_collapsed_skeleton_is_dropped_not_fatal():
    """All joints at one point (legs of zero length) gives no hip height to scale s̄_root by: the frame is dropped
    and counted as malformed, and the stream goes on with the next good frame."""
    stream = FeatureStream(OFFSETS)
    clip = make_clip(rigid_motion(5, 50.0, lambda t: 0.0, lambda t: np.array([t, 0.0, 0.0])))
    assert not stream.push(0.0, np.zeros((15, 3))) and stream.stats.malformed == 1 and stream.root_reference() is None
    assert stream.push(0.02, clip.canonical[1]) and np.isfinite(stream.root_reference()).all()


_FLOODER = r"""
import socket, sys, time
port, seconds, positions = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
print("go", flush=True)
end = time.monotonic() + seconds
while time.monotonic() < end:  # well-formed frames in bursts of 100, about 10k/s (the slow-down was seen at 5k-9k/s)
    for _ in range(100):
        s.sendto(b'{"t": %.6f, "positions": %s}' % (time.monotonic(), positions.encode()), ("127.0.0.1", port))
    time.sleep(0.01)
"""


def test_a_local_flood_neither_slows_the_live_loop_nor_makes_it_burst():
    """Another process on this machine floods a udp:: source with well-formed frames for the first 1.4 s of a
    2.2 s live loop: commands keep their 50/s during the flood (each step parses a bounded number of frames,
    the rest are counted as superseded) and no catch-up burst follows it. The controller's step is a stand-in
    (the stream's features and reference, no simulation: a CPU sim step alone can be slower than 20 ms here),
    so what is measured is the loop's own work."""
    import subprocess
    import sys
    import time

    from crossloco.apps.drive_io import open_source

    stream = FeatureStream(OFFSETS, robot_base_height=0.42)

    class Stepper:  # what DriveController.step asks of the stream, without the physics
        def __init__(self):
            self.stream = stream

        def step(self, now):
            stream.features(), stream.root_reference()
            return {"t": now}

    clip = make_clip(rigid_motion(5, 50.0, lambda t: 0.0, lambda t: np.array([t, 0.0, 0.0])))
    with open_source("udp::0") as src:
        flooder = subprocess.Popen([sys.executable, "-c", _FLOODER, str(src.address[1]), "1.4",
                                    json.dumps(clip.canonical[0].tolist())], stdout=subprocess.PIPE)
        try:
            assert flooder.stdout.readline().strip() == b"go"
            start, emitted = time.perf_counter(), []
            stats = live(Stepper(), src.poll, emit=lambda c: emitted.append(time.perf_counter() - start), max_seconds=2.2)
        finally:
            flooder.kill()
            flooder.wait()
    during = [w for w in emitted if 0.2 < w < 1.3]
    rate = (len(during) - 1) / (during[-1] - during[0])
    assert 45 <= rate <= 55, f"{rate:.1f} commands/s under the flood, not 50"
    busiest = max(sum(1 for v in emitted if w <= v < w + 0.1) for w in emitted)
    assert busiest <= 7, f"{busiest} commands in 100 ms (50/s gives 5): a catch-up burst"
    assert stats.frames > 50 and stats.superseded > 10 * stats.frames  # the flood was received, and mostly skipped
