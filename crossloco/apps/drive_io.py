"""Where drive's human frames come from and where its commands go.

A source spec (:func:`open_source`, the forms in :data:`SOURCES`) gives either a :class:`RecordedSource`,
whose ``frames`` feed :func:`crossloco.apps.drive.replay`, or a live source (:class:`StdinSource`,
:class:`UdpSource`), whose ``poll`` feeds :func:`crossloco.apps.drive.live`. A sink spec (:func:`open_sink`:
``-``, a file path or ``udp:HOST:PORT``) gives an object whose ``emit`` takes one command dict and writes
it as one JSON line or datagram. Sources and sinks are context managers.

Errors are ValueError with a one-line message naming the spec: :class:`SpecError` when the spec itself
is at fault (unknown kind, bad syntax, an address that cannot be bound), a plain ValueError when a file
it names cannot be read, parsed or written.
"""

from __future__ import annotations

import json
import math
import os
import select
import socket
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

__all__ = ["MAX_FRAME_BYTES", "SOURCES", "SpecError", "RecordedSource", "StdinSource", "UdpSource", "LineSink", "UdpSink",
           "open_source", "open_sink", "parse_scripted", "udp_address"]

MAX_FRAME_BYTES = 16384
"""The longest frame (line or datagram) a source passes on whole and :func:`crossloco.apps.drive.parse_frame` reads;
a full-precision frame is about 1.2 kB."""

# (form, description lines): the source kinds, as help text and in the unknown-source message
_SOURCE_FORMS = (
    ("bvh:FILE.bvh", ["a recorded clip, replayed frame by frame (its skeleton detected or --skeleton-map)"]),
    ("humanml3d:FILE.npy", ["text-to-motion output (HumanML3D 22-joint positions, 20 fps, Y-up)"]),
    ("scripted:SPEC", ["a scripted character controller, SPEC = SECONDS,SPEED,TURN[;...] (m/s, deg/s),",
                       "e.g. scripted:3,1.0,0;4,1.0,30  (walk 3 s straight, then turn left at 30 deg/s)"]),
    ("stdin", ["JSON lines, one frame each (format: crossloco/apps/drive.py)"]),
    ("udp:HOST:PORT", ["JSON datagrams, one frame each, received on HOST:PORT; udp::PORT listens on",
                       "127.0.0.1 only (this machine), udp:0.0.0.0:PORT on every interface"]),
)
SOURCES = "\n".join(f"  {form if k == 0 else '':<22} {line}" for form, lines in _SOURCE_FORMS for k, line in enumerate(lines))
"""The source forms, one per row, as a help table."""


class SpecError(ValueError):
    """A source or sink spec that cannot be used as given."""


class _Closing:
    """``with`` support: :meth:`close` on exit."""

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def udp_address(spec: str, default_host: str) -> tuple[str, int]:
    """``(host, port)`` of ``udp:HOST:PORT`` (HOST may be empty: ``default_host``); raises SpecError."""
    kind, _, addr = spec.partition(":")
    host, sep, port = addr.rpartition(":")
    if kind != "udp" or not sep or not (port.isascii() and port.isdigit()) or int(port) > 65535:
        raise SpecError(f"{spec}: give udp:HOST:PORT")
    return host or default_host, int(port)


# --- sources ---------------------------------------------------------------------------------------------

class RecordedSource(_Closing):
    """Frames known in advance: ``frames`` is a list of ``(t, joints (15, 3))``, ``rate_hz`` their rate."""

    def __init__(self, frames: list[tuple[float, np.ndarray]], rate_hz: float):
        self.frames, self.rate_hz = frames, rate_hz

    @classmethod
    def from_clip(cls, clip) -> RecordedSource:
        """Every frame of a :class:`crossloco.motion.human.HumanClip`, timed from 0 at the clip's rate."""
        return cls([(k / clip.rate_hz, clip.canonical[k]) for k in range(clip.num_frames)], clip.rate_hz)


class StdinSource(_Closing):
    """JSON lines from a readable file (default ``sys.stdin``); :meth:`poll` never blocks. A line longer than
    ``max_line`` bytes is cut there (and the rest of it skipped): the parser drops it as too long, and memory
    stays bounded whatever is written."""

    max_line = MAX_FRAME_BYTES + 1  # a cut line is never a frame
    max_reads = 16  # 64 kB reads per poll at most: a writer faster than the loop cannot hold it in poll()

    def __init__(self, file=None):
        file = sys.stdin if file is None else file
        try:
            self._fd = file.fileno()
        except (AttributeError, OSError, ValueError) as exc:  # io.UnsupportedOperation is both of the last two
            raise SpecError(f"stdin: cannot read ({exc})") from None
        self._partial = b""
        self._skipping = False  # inside a line already cut at max_line: drop bytes until its newline
        self._eof = False

    def poll(self) -> list[str]:
        """The lines (without newline) completed since the last call; at end of file an unterminated last one too."""
        # read the descriptor itself: a buffered readline() can pull several lines into Python's buffer,
        # where select() no longer sees them, so they would wait for the next write
        data = b""
        for _ in range(self.max_reads):
            if self._eof or not select.select([self._fd], [], [], 0)[0]:
                break
            chunk = os.read(self._fd, 65536)
            if not chunk:
                self._eof = True
            data += chunk
        *complete, partial = (self._partial + data).split(b"\n")
        lines = []
        for line in complete:
            if self._skipping:  # the end of a line already returned cut
                self._skipping = False
            else:
                lines.append(line[:self.max_line])
        if self._skipping:
            partial = b""
        elif len(partial) > self.max_line:
            lines.append(partial[:self.max_line])
            partial, self._skipping = b"", True
        self._partial = partial
        if self._eof and self._partial:
            lines.append(self._partial)
            self._partial = b""
        return [line.decode("utf-8", "replace") for line in lines]


class UdpSource(_Closing):
    """JSON datagrams received on ``(host, port)`` (port 0: any free one, see :attr:`address`); :meth:`poll`
    never blocks. Datagrams arriving before the first poll wait in the socket's buffer. :func:`open_source`
    listens on 127.0.0.1 unless the spec names a host (``udp:0.0.0.0:PORT``: every interface): anyone who can
    reach the port steers the robot."""

    def __init__(self, host: str, port: int):
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise SpecError(f"udp:{host}:{port}: cannot listen ({exc})") from None
        self._sock.setblocking(False)

    @property
    def address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    max_reads = 1024
    """Datagrams one :meth:`poll` reads at most: a flood cannot hold the control loop in here; what it leaves waits
    in the kernel's buffer (which drops the overflow itself)."""

    def poll(self) -> list[bytes]:
        """The datagrams received since the last call (at most :attr:`max_reads`), oldest first. A datagram longer
        than a frame may be is cut one byte past the limit, so the parser drops it as too long."""
        out = []
        while len(out) < self.max_reads:
            try:
                out.append(self._sock.recv(MAX_FRAME_BYTES + 1))
            except BlockingIOError:
                break
        return out

    def close(self) -> None:
        self._sock.close()


def parse_scripted(spec: str) -> list[tuple[float, float, float]]:
    """``SECONDS,SPEED,TURN[;...]`` (the SPEC of ``scripted:SPEC``) as ``(seconds, m/s, deg/s)`` segments;
    raises SpecError unless every segment has three finite numbers and a positive duration."""
    usage = SpecError(f"scripted:{spec}: give SECONDS,SPEED,TURN[;SECONDS,SPEED,TURN...]")
    try:
        segments = [tuple(float(v) for v in seg.split(",")) for seg in spec.split(";") if seg.strip()]
    except ValueError:
        raise usage from None
    if not segments or any(len(s) != 3 or not all(map(math.isfinite, s)) for s in segments):
        raise usage
    if any(s[0] <= 0 for s in segments):
        raise SpecError(f"scripted:{spec}: every SECONDS must be positive")
    return segments


def _recorded(kind: str, arg: str, skeleton_map) -> RecordedSource:
    if kind == "scripted":
        from crossloco.motion import synth
        from crossloco.motion.bvh import parse_bvh
        from crossloco.motion.human import clip_from_motion

        clip = clip_from_motion(parse_bvh(synth.generate(synth.command_clip(parse_scripted(arg))), source="scripted"))
    else:
        from crossloco.motion.clips import load_motion_file

        try:
            clip = load_motion_file(arg, skeleton_map)
        except OSError as exc:  # the loaders' own errors name the file; a bare OSError names it too
            raise ValueError(str(exc)) from None
    return RecordedSource.from_clip(clip)


def open_source(spec: str, skeleton_map=None) -> RecordedSource | StdinSource | UdpSource:
    """The source of a spec (see :data:`SOURCES`); ``skeleton_map`` applies to ``bvh:`` files. A recorded
    source has ``frames``; a live one ``poll()``, returning the raw lines or datagrams that arrived since."""
    kind, _, arg = spec.partition(":")
    if kind in ("bvh", "humanml3d", "scripted"):
        return _recorded(kind, arg, skeleton_map)
    if spec == "stdin":
        return StdinSource()
    if kind == "udp":
        return UdpSource(*udp_address(spec, "127.0.0.1"))  # another interface only when named
    raise SpecError(f"unknown source {spec!r}; one of {', '.join(form for form, _ in _SOURCE_FORMS)}")


# --- sinks -----------------------------------------------------------------------------------------------

class LineSink(_Closing):
    """One JSON line per command to a text stream, flushed at once (the reader is live); closes the stream
    on :meth:`close` only if ``owned``."""

    def __init__(self, stream, owned: bool = False):
        self.stream, self.owned = stream, owned

    def emit(self, cmd: dict) -> None:
        print(json.dumps(cmd), file=self.stream, flush=True)

    def close(self) -> None:
        if self.owned:
            self.stream.close()


class UdpSink(_Closing):
    """One JSON datagram per command to ``(host, port)``."""

    def __init__(self, host: str, port: int):
        self.address = (host, port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def emit(self, cmd: dict) -> None:
        self._sock.sendto(json.dumps(cmd).encode(), self.address)

    def close(self) -> None:
        self._sock.close()


def open_sink(spec: str) -> LineSink | UdpSink:
    """The sink of a spec: ``-`` for stdout, ``udp:HOST:PORT`` (HOST defaults to 127.0.0.1), else a file
    path (truncated)."""
    if spec == "-":
        return LineSink(sys.stdout)
    if spec.startswith("udp:"):
        return UdpSink(*udp_address(spec, "127.0.0.1"))
    try:
        return LineSink(open(spec, "w"), owned=True)
    except OSError as exc:
        raise ValueError(f"{spec}: cannot write ({exc.strerror or exc})") from None
