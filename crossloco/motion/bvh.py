"""Vectorised NumPy reader for BVH motion-capture files: the text -> a :class:`Motion` of local channels.

Conventions (those of every clip in ``shared/data``, see its README):

* Euler angles are in degrees and each joint's rotation channels are applied in the order they are
  listed in its ``CHANNELS`` line: ``Zrotation Yrotation Xrotation`` means ``R = Rz @ Ry @ Rx``
  (intrinsic rotations, column vectors, ``child_in_parent = R @ v``).
* Position channels, where present, *replace* the corresponding component of the joint's
  ``OFFSET`` (they are not added to it).
* Lengths stay in file units (cm for LaFAN1 / Bandai Namco, 0.056444 m for CMU); world poses and
  Z-up metres come from :mod:`crossloco.motion.kinematics`.

Only joints (``ROOT``/``JOINT``) are returned; ``End Site`` blocks are parsed and dropped.
The MOTION block is parsed in one vectorised pass; every structural problem raises
:class:`BVHError` (a ``ValueError``) naming the file and the line or joint, never a partial load.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from crossloco.core.io import read_bounded
from crossloco.core.rotations import euler_to_matrix

__all__ = ["BVHError", "Motion", "load_bvh", "read_bvh_bytes", "parse_bvh", "MAX_BVH_BYTES", "MAX_CLIP_S"]

# Limits that keep a small or endless input from taking unbounded memory or time: the largest clips of the
# mocap sets in shared/data are a few MiB and minutes long; resampling allocates by duration, not by frames.
MAX_BVH_BYTES = 256 * 2**20
FRAME_TIME_RANGE = (1e-4, 1.0)  # [s] 10 kHz to one frame a second
MAX_CLIP_S = 3600.0  # [s] a clip's duration (also HumanML3D's)

_POS_CHANNELS = {"xposition": 0, "yposition": 1, "zposition": 2}
_ROT_CHANNELS = {"xrotation": 0, "yrotation": 1, "zrotation": 2}
_CANON = {
    "xposition": "Xposition",
    "yposition": "Yposition",
    "zposition": "Zposition",
    "xrotation": "Xrotation",
    "yrotation": "Yrotation",
    "zrotation": "Zrotation",
}


class BVHError(ValueError):
    """A BVH file that cannot be loaded completely and unambiguously."""


@dataclass
class Motion:
    """A BVH clip. ``J`` joints (End Sites excluded), ``F`` frames, file length units."""

    names: list[str]
    parents: np.ndarray  # (J,) int64, -1 for a root; parents come before children
    offsets: np.ndarray  # (J, 3) float64 OFFSET values
    channels: list[tuple[str, ...]]  # per joint, canonical names ("Xposition", "Zrotation", ...)
    frame_time: float  # seconds per frame
    positions: np.ndarray  # (F, J, 3) local translations (OFFSET, position channels substituted)
    rotations: np.ndarray  # (F, J, 3, 3) local rotation matrices
    source: Path | None = None
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)  # joint index -> End Site offsets (n, 3)

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint {name!r} in {self.source}") from None


# ----------------------------------------------------------------------------------------------
# parsing


def load_bvh(path: str | Path) -> Motion:
    """Read a BVH file (any mix of CRLF/LF line endings, tabs or spaces)."""
    path = Path(path)
    data = read_bvh_bytes(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return parse_bvh(text, source=path)


def read_bvh_bytes(path: Path) -> bytes:
    """The bytes of a BVH file, at most :data:`MAX_BVH_BYTES` of a regular file; :class:`BVHError` naming it."""
    try:
        return read_bounded(path, MAX_BVH_BYTES, "a BVH file")
    except OSError as e:
        raise BVHError(f"{path}: cannot read ({e.strerror or e})") from e


def parse_bvh(text: str, source: str | Path | None = None) -> Motion:
    """Parse BVH text; ``source`` is used in error messages and stored on the result."""
    name = str(source) if source is not None else "<string>"
    lines = text.splitlines()  # handles \n, \r\n, \r and mixtures

    def err(msg: str) -> BVHError:
        return BVHError(f"{name}: {msg}")

    # locate the MOTION keyword (first token of its line)
    motion_line = None
    for i, line in enumerate(lines):
        s = line.split(None, 1)
        if s and s[0].upper() == "MOTION":
            motion_line = i
            break
    if motion_line is None:
        raise err("no MOTION section")

    hier = _parse_hierarchy(lines[:motion_line], err)
    names, parents, offsets, channels, end_sites = hier
    n_ch = sum(len(c) for c in channels)

    # header: "Frames: N" and "Frame Time: t" (either may be separated by tabs/spaces)
    i = motion_line + 1
    n_frames, i = _header_value(lines, i, ("frames:",), err, int)
    frame_time, i = _header_value(lines, i, ("frame", "time:"), err, float)
    if n_frames < 0:
        raise err(f"line {i - 1}: negative frame count {n_frames}")
    lo, hi = FRAME_TIME_RANGE
    if not lo <= frame_time <= hi:  # NaN fails too
        raise err(f"line {i}: Frame Time must be {lo:g} to {hi:g} s, got {frame_time:g}")
    if (n_frames - 1) * frame_time > MAX_CLIP_S:
        raise err(f"line {i}: {n_frames} frames of {frame_time:g} s are {(n_frames - 1) * frame_time / 3600:.3g} hours; "
                  f"a clip may be at most {MAX_CLIP_S / 3600:g} hour long (cut it into shorter clips)")

    values = _parse_frames(lines, i, n_frames, n_ch, err)  # (F, C)

    J = len(names)
    F = n_frames
    positions = np.broadcast_to(offsets, (F, J, 3)).copy()
    rotations = np.empty((F, J, 3, 3))
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    col = 0
    for j, chans in enumerate(channels):
        rot_cols, order = [], ""
        for c in chans:
            key = c.lower()
            if key in _POS_CHANNELS:
                positions[:, j, _POS_CHANNELS[key]] = values[:, col]
            else:
                rot_cols.append(col)
                order += "XYZ"[_ROT_CHANNELS[key]]
            col += 1
        g = groups.setdefault(order, ([], []))
        g[0].append(j)
        g[1].append(rot_cols)
    for order, (joints, cols) in groups.items():
        if order:
            angles = values[:, np.asarray(cols)]  # (F, G, n)
            rotations[:, joints] = euler_to_matrix(angles, order)
        else:
            rotations[:, joints] = np.eye(3)

    return Motion(
        names=names,
        parents=np.asarray(parents, dtype=np.int64),
        offsets=offsets,
        channels=[tuple(_CANON[c.lower()] for c in ch) for ch in channels],
        frame_time=float(frame_time),
        positions=positions,
        rotations=rotations,
        source=Path(source) if source is not None else None,
        end_sites={k: np.asarray(v, dtype=np.float64).reshape(-1, 3) for k, v in end_sites.items()},
    )


def _header_value(lines, i, keys, err, conv):
    """Skip blank lines, expect a line starting with ``keys`` (case-insensitive), return value."""
    while i < len(lines) and not lines[i].strip():
        i += 1
    label = " ".join(k.capitalize() if n == 0 else k for n, k in enumerate(keys))
    if i >= len(lines):
        raise err(f"file ends before '{label}'")
    toks = lines[i].split()
    # tolerate "Frames:12" / "Frame Time:0.03" written without a separator
    head = [t.lower() for t in toks[: len(keys)]]
    rest = toks[len(keys):]
    if len(head) == len(keys) and head[-1] != keys[-1] and head[-1].startswith(keys[-1]):
        rest = [toks[len(keys) - 1][len(keys[-1]):]] + rest
        head[-1] = keys[-1]
    if head != list(keys) or len(rest) != 1:
        raise err(f"line {i + 1}: expected '{label} <value>', got {lines[i].strip()!r}")
    try:
        return conv(rest[0]), i + 1
    except ValueError:
        raise err(f"line {i + 1}: bad value {rest[0]!r} for '{label}'") from None


def _parse_frames(lines, start, n_frames, n_ch, err) -> np.ndarray:
    """Frame lines ``lines[start:]`` -> (n_frames, n_ch) float64, strictly checked."""
    body = lines[start:]
    # line numbers (1-based) of non-blank lines; blank lines are allowed anywhere in the block
    nonblank = [k for k, ln in enumerate(body) if ln and not ln.isspace()]
    if len(nonblank) < n_frames:
        raise err(f"truncated: header says Frames: {n_frames} but only {len(nonblank)} frame lines follow")
    if len(nonblank) > n_frames:
        k = nonblank[n_frames]
        raise err(f"line {start + k + 1}: more frame lines than Frames: {n_frames}")
    if n_frames == 0:
        return np.zeros((0, n_ch))
    if n_ch == 0:
        raise err(f"line {start + nonblank[0] + 1}: frame values but the hierarchy has no channels")
    rows = [body[k].split() for k in nonblank]
    counts = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
    bad = np.flatnonzero(counts != n_ch)
    if bad.size:
        b = int(bad[0])
        raise err(f"line {start + nonblank[b] + 1}: frame {b} has {counts[b]} values, expected {n_ch}")
    try:
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        values = None
    if values is not None and np.isfinite(values).all():
        return values
    # slow path, only to name the offending line
    for b, r in enumerate(rows):
        for t in r:
            try:
                v = float(t)
            except ValueError:
                raise err(f"line {start + nonblank[b] + 1}: non-numeric value {t!r} in frame {b}") from None
            if not np.isfinite(v):
                raise err(f"line {start + nonblank[b] + 1}: non-finite value {t!r} in frame {b}")
    raise err("could not parse MOTION values")  # pragma: no cover


def _parse_hierarchy(lines, err):
    toks: list[tuple[str, int]] = []
    for ln, line in enumerate(lines, start=1):
        for t in line.replace("{", " { ").replace("}", " } ").split():
            toks.append((t, ln))
    if not toks or toks[0][0].upper() != "HIERARCHY":
        where = f"line {toks[0][1]}" if toks else "start of file"
        raise err(f"{where}: expected HIERARCHY")

    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    end_sites: dict[int, list[list[float]]] = {}
    # stack entries: joint index, or -2 for an End Site block
    stack: list[int] = []
    pending: tuple[str, int] | None = None  # ("joint"/"end", line) awaiting its "{"
    pos = 1
    n = len(toks)

    def current_joint(t_line) -> int:
        for s in reversed(stack):
            if s >= 0:
                return s
        raise err(f"line {t_line}: OFFSET/CHANNELS outside a joint")

    while pos < n:
        t, ln = toks[pos]
        u = t.upper()
        if u in ("ROOT", "JOINT") or u == "END":
            if pending is not None:  # a second joint before the first's "{" (a duplicated line)
                raise err(f"line {ln}: expected '{{' after the {pending[0] if pending[0] == 'joint' else 'End Site'} on line {pending[1]}")
        if u in ("ROOT", "JOINT"):
            if u == "JOINT" and not stack:
                raise err(f"line {ln}: JOINT outside a ROOT block")
            if u == "ROOT" and stack:
                raise err(f"line {ln}: ROOT inside another joint (unbalanced braces?)")
            if stack and stack[-1] == -2:
                raise err(f"line {ln}: joint inside an End Site")
            name_toks = []
            pos += 1
            while pos < n and toks[pos][1] == ln and toks[pos][0] != "{":
                name_toks.append(toks[pos][0])
                pos += 1
            if not name_toks:
                raise err(f"line {ln}: {t} without a name")
            jname = " ".join(name_toks)
            parents.append(stack[-1] if stack else -1)
            names.append(jname)
            offsets.append([])
            channels.append([])
            pending = ("joint", ln)
            continue
        if u == "END":
            if pos + 1 >= n or toks[pos + 1][0].upper() != "SITE":
                raise err(f"line {ln}: expected 'End Site'")
            if not stack or stack[-1] < 0:
                raise err(f"line {ln}: End Site outside a joint")
            pending = ("end", ln)
            end_sites.setdefault(stack[-1], [])
            pos += 2
            continue
        if t == "{":
            if pending is None:
                raise err(f"line {ln}: '{{' without ROOT/JOINT/End Site")
            stack.append(len(names) - 1 if pending[0] == "joint" else -2)
            pending = None
            pos += 1
            continue
        if t == "}":
            if pending is not None:
                raise err(f"line {ln}: '}}' before the '{{' of the block opened on line {pending[1]}")
            if not stack:
                raise err(f"line {ln}: unbalanced braces (extra '}}')")
            top = stack.pop()
            if top >= 0 and not offsets[top]:
                raise err(f"joint {names[top]!r}: no OFFSET")
            pos += 1
            continue
        if pending is not None:
            raise err(f"line {ln}: expected '{{' after the {pending[0] if pending[0] == 'joint' else 'End Site'} on line {pending[1]}")
        if u == "OFFSET":
            vals = toks[pos + 1 : pos + 4]
            if len(vals) < 3:
                raise err(f"line {ln}: OFFSET needs 3 values")
            try:
                off = [float(v) for v, _ in vals]
            except ValueError:
                raise err(f"line {ln}: non-numeric OFFSET {' '.join(v for v, _ in vals)!r}") from None
            if stack and stack[-1] == -2:
                parent_j = next(s for s in reversed(stack) if s >= 0)
                end_sites[parent_j].append(off)
            else:
                j = current_joint(ln)
                if offsets[j]:
                    raise err(f"line {ln}: joint {names[j]!r} has two OFFSETs")
                offsets[j] = off
            pos += 4
            continue
        if u == "CHANNELS":
            j = current_joint(ln)
            if stack[-1] == -2:
                raise err(f"line {ln}: CHANNELS inside an End Site")
            if pos + 1 >= n:
                raise err(f"line {ln}: CHANNELS without a count")
            try:
                k = int(toks[pos + 1][0])
            except ValueError:
                raise err(f"line {ln}: bad CHANNELS count {toks[pos + 1][0]!r}") from None
            ch = [c for c, _ in toks[pos + 2 : pos + 2 + k]]
            if len(ch) != k or any(c.lower() not in _CANON for c in ch):
                raise err(f"line {ln}: joint {names[j]!r}: bad CHANNELS list (count {k}, got {ch})")
            lc = [c.lower() for c in ch]
            if len(set(lc)) != len(lc):
                raise err(f"line {ln}: joint {names[j]!r}: repeated channel in {ch}")
            if channels[j]:
                raise err(f"line {ln}: joint {names[j]!r} has two CHANNELS lines")
            channels[j] = ch
            pos += 2 + k
            continue
        raise err(f"line {ln}: unexpected token {t!r} in HIERARCHY")

    if pending is not None:
        raise err(f"line {pending[1]}: block not opened before MOTION")
    if stack:
        j = next((s for s in reversed(stack) if s >= 0), None)
        what = f"joint {names[j]!r}" if j is not None else "End Site"
        raise err(f"unbalanced braces: {what} not closed before MOTION")
    if not names:
        raise err("HIERARCHY has no ROOT joint")
    return names, parents, np.asarray(offsets, dtype=np.float64).reshape(-1, 3), channels, end_sites
