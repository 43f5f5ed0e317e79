"""Drive's sources and sinks: spec parsing, UDP and stdin in, stdout/file/UDP out, recorded clips."""

import json
import os
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from crossloco.apps.drive_io import (SOURCES, LineSink, RecordedSource, SpecError, StdinSource, UdpSink, UdpSource,
                                     open_sink, open_source, parse_scripted, udp_address)

SYNTHETIC = Path(__file__).resolve().parents[1] / "data" / "synthetic"


def _receive(poll, n, timeout=2.0):
    """What ``poll()`` returns until ``n`` items have come (loopback delivery is fast but not synchronous)."""
    got, end = [], time.monotonic() + timeout
    while len(got) < n and time.monotonic() < end:
        got += poll()
        time.sleep(0.005)
    return got


def test_scripted_spec_parses_to_segments():
    assert parse_scripted("3,1.0,0;4,1.0,30") == [(3.0, 1.0, 0.0), (4.0, 1.0, 30.0)]
    assert parse_scripted("2,-0.5,-10;") == [(2.0, -0.5, -10.0)]  # a trailing ';' is no segment


@pytest.mark.parametrize("spec", ["3,1", "", "1,x,0", "1,2,3,4", "1,nan,0", "0,1,0", "-1,1,0"])
def test_bad_scripted_spec_is_a_one_line_error_naming_it(spec):
    with pytest.raises(ValueError) as exc:
        parse_scripted(spec)
    msg = str(exc.value)
    assert msg.startswith(f"scripted:{spec}: ") and "\n" not in msg
    with pytest.raises(SpecError, match="SECONDS"):
        open_source(f"scripted:{spec}")


def test_unknown_source_and_bad_udp_addresses():
    with pytest.raises(SpecError) as exc:
        open_source("tcp:nowhere")
    assert "unknown source 'tcp:nowhere'" in str(exc.value) and "udp:HOST:PORT" in str(exc.value)
    assert "\n" not in str(exc.value)
    for spec in ["udp:x:y", "udp:5000", "udp:host:70000"]:
        with pytest.raises(SpecError, match=f"^{spec}: give udp:HOST:PORT$"):
            open_source(spec)
        with pytest.raises(SpecError, match=f"^{spec}: give udp:HOST:PORT$"):
            open_sink(spec)
    assert udp_address("udp::9000", "0.0.0.0") == ("0.0.0.0", 9000)
    assert udp_address("udp:example.org:9000", "0.0.0.0") == ("example.org", 9000)


def test_udp_source_returns_datagrams_in_order():
    with open_source("udp:127.0.0.1:0") as src:
        assert isinstance(src, UdpSource) and src.poll() == []  # nothing sent yet, and it does not block
        sent = [json.dumps({"t": k / 50, "k": k}).encode() for k in range(20)]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for d in sent:
                s.sendto(d, src.address)
        assert _receive(src.poll, len(sent)) == sent


def test_udp_source_listens_on_loopback_unless_a_host_is_named():
    with open_source("udp::0") as src:  # no host: this machine only, never every interface
        assert src.address[0] == "127.0.0.1"
    with open_source("udp:127.0.0.1:0") as src:
        assert src.address[0] == "127.0.0.1"
    assert udp_address("udp:0.0.0.0:9000", "127.0.0.1") == ("0.0.0.0", 9000)  # every interface only when asked
    assert "udp::PORT listens on" in SOURCES and "127.0.0.1 only" in SOURCES and "udp:0.0.0.0:PORT" in SOURCES


def test_stdin_cuts_an_endless_line_and_goes_on():
    """A line longer than a frame may be is returned cut (so it is dropped as too long, not buffered without
    bound); the rest of it is skipped up to its newline, and the next line comes whole."""
    from crossloco.apps.drive_io import MAX_FRAME_BYTES

    r, w = os.pipe()
    with os.fdopen(r) as rf, StdinSource(rf) as src:
        os.write(w, b"[" * 40000)
        first = src.poll()
        assert len(first) == 1 and len(first[0]) == MAX_FRAME_BYTES + 1
        for _ in range(5):  # more of the same line: nothing new, nothing kept
            os.write(w, b"[" * 40000)
            assert src.poll() == [] and src._partial == b""
        os.write(w, b'[[[\n{"t": 0.5}\n')
        assert src.poll() == ['{"t": 0.5}']
        os.close(w)
        assert src.poll() == []


def test_udp_source_on_a_taken_port_cannot_listen():
    with UdpSource("127.0.0.1", 0) as taken:
        port = taken.address[1]
        with pytest.raises(SpecError, match=f"^udp:127.0.0.1:{port}: cannot listen \\(.+\\)$"):
            open_source(f"udp:127.0.0.1:{port}")


def test_udp_sink_sends_one_json_datagram_per_command():
    cmds = [{"t": 0.02 * k, "q_target": [0.1 * k] * 12, "held": k == 2} for k in range(5)]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as recv:
        recv.bind(("127.0.0.1", 0))
        recv.settimeout(2.0)
        with open_sink(f"udp:127.0.0.1:{recv.getsockname()[1]}") as sink:
            assert isinstance(sink, UdpSink)
            for c in cmds:
                sink.emit(c)
        assert [json.loads(recv.recv(65536)) for _ in cmds] == cmds


def test_file_sink_writes_json_lines(tmp_path):
    out = tmp_path / "cmd.jsonl"
    cmds = [{"t": 0.0, "action": [0.5, -1.0]}, {"t": 0.02, "action": [0.25, 2.0], "held": True}]
    with open_sink(str(out)) as sink:
        assert isinstance(sink, LineSink)
        sink.emit(cmds[0])
        assert out.read_text() == json.dumps(cmds[0]) + "\n"  # flushed at once: a live reader sees each step
        sink.emit(cmds[1])
    assert sink.stream.closed
    assert [json.loads(line) for line in out.read_text().splitlines()] == cmds


def test_stdout_sink_prints_and_stays_open(capsys):
    with open_sink("-") as sink:
        sink.emit({"t": 1.5})
    assert capsys.readouterr().out == '{"t": 1.5}\n'
    assert not sink.stream.closed


def test_unwritable_sink_path_is_a_one_line_error(tmp_path):
    bad = tmp_path / "no_such_folder" / "out.jsonl"
    with pytest.raises(ValueError) as exc:
        open_sink(str(bad))
    assert str(exc.value) == f"{bad}: cannot write (No such file or directory)"
    assert not isinstance(exc.value, SpecError)  # the spec is fine, the file system is not


def test_bvh_source_gives_the_clips_frames_at_its_rate():
    # walk.bvh (data/synthetic/README.md): 240 frames at 30 fps, hips 0.979 m up, walking 1.2 m/s
    src = open_source(f"bvh:{SYNTHETIC / 'walk.bvh'}")
    assert isinstance(src, RecordedSource) and src.rate_hz == 50.0
    t = np.array([f[0] for f in src.frames])
    np.testing.assert_allclose(np.diff(t), 1 / 50, atol=1e-12)
    assert t[0] == 0.0 and abs(t[-1] - 239 / 30) < 1 / 50
    assert all(j.shape == (15, 3) and np.isfinite(j).all() for _, j in src.frames)
    root = np.stack([j[0] for _, j in src.frames])
    assert root[0, 2] == pytest.approx(0.979, abs=0.01)  # Z up, metres
    k0, k1 = 100, 300  # mid-clip, away from the start-up ramp
    speed = np.linalg.norm(root[k1, :2] - root[k0, :2]) / (t[k1] - t[k0])
    assert speed == pytest.approx(1.2, abs=0.05)


def test_scripted_source_lasts_its_segments():
    src = open_source("scripted:1.5,1.0,0;0.5,1.0,30")
    assert isinstance(src, RecordedSource)
    assert len(src.frames) == pytest.approx(2.0 * 50, abs=1) and src.frames[1][0] == pytest.approx(1 / 50)


def test_missing_recorded_file_is_a_value_error_naming_it(tmp_path):
    for spec in [f"bvh:{tmp_path / 'gone.bvh'}", f"humanml3d:{tmp_path / 'gone.npy'}"]:
        with pytest.raises(ValueError, match="gone"):
            open_source(spec)


def test_stdin_source_reads_lines_from_a_pipe():
    r, w = os.pipe()
    with os.fdopen(r) as rf, StdinSource(rf) as src:
        assert src.poll() == []  # nothing written: it does not block
        os.write(w, b'{"t": 0}\n{"t": 0.02}\n{"t": 0.0')
        assert src.poll() == ['{"t": 0}', '{"t": 0.02}']  # both lines of one write, the partial third held back
        os.write(w, b'4}\n')
        assert src.poll() == ['{"t": 0.04}']
        os.write(w, b'{"t": 0.06}')
        os.close(w)
        assert src.poll() == ['{"t": 0.06}']  # at end of file an unterminated last line counts
        assert src.poll() == []


def test_stdin_without_a_descriptor_cannot_be_read():
    import io

    with pytest.raises(SpecError, match="^stdin: cannot read"):
        StdinSource(io.StringIO("{}"))


def test_sources_table_names_every_form():
    rows = [line.split()[0] for line in SOURCES.splitlines() if not line.startswith(" " * 4)]
    assert rows == ["bvh:FILE.bvh", "humanml3d:FILE.npy", "scripted:SPEC", "stdin", "udp:HOST:PORT"]
