"""Fuzzing the input parsers (Hypothesis): the BVH reader, the robot description parser, the ``--set`` parser with
the config checks, and the drive frame parser. Property: any input gives a result or the project's own error naming
what is wrong (BVHError, RobotError, ConfigError, ValueError for a dropped frame), never another exception, and
never a hang (each example has a deadline). Bounded and derandomized: the same examples on every run, a few
seconds in all."""

import copy
import tomllib
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from crossloco.apps.drive import parse_frame
from crossloco.config import ConfigError, TrainConfig, _leaf_keys, make_config, parse_sets
from crossloco.motion.bvh import BVHError, Motion, parse_bvh
from crossloco.motion.skeleton import CANONICAL
from crossloco.robot.description import ROBOTS_DIR, RobotDescription, RobotError, _parse, load_robot

REPO = Path(__file__).resolve().parent.parent
FUZZ = settings(max_examples=40, deadline=2000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# ------------------------------------------------------------------ BVH
BVH_LINES = (REPO / "data" / "synthetic" / "walk.bvh").read_text().splitlines()
BVH_SHORT = BVH_LINES[:BVH_LINES.index("MOTION") + 3] + BVH_LINES[BVH_LINES.index("MOTION") + 3:][:4]
BVH_SHORT[BVH_LINES.index("MOTION") + 1] = "Frames: 5"
TOKENS = st.sampled_from(["{", "}", "ROOT", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "6", "3", "Xposition",
                          "Zrotation", "MOTION", "Frames:", "Frame", "Time:", "-1", "0", "1e308", "nan", "inf", "x", ""])


@st.composite
def mutated_bvh(draw):
    """A valid short BVH with a few lines deleted, duplicated or with a token replaced."""
    lines = list(BVH_SHORT)
    for _ in range(draw(st.integers(1, 4))):
        if not lines:
            break
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["delete", "duplicate", "token", "number"]))
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        else:
            words = lines[i].split() or [""]
            j = draw(st.integers(0, len(words) - 1))
            words[j] = draw(TOKENS) if op == "token" else repr(draw(st.floats(allow_nan=True, allow_infinity=True)))
            lines[i] = " ".join(words)
    return "\n".join(lines)


@FUZZ
@example("\n".join(BVH_SHORT[:2] + BVH_SHORT[1:]))  # a ROOT line twice: found by this test, once a numpy ValueError
@given(st.one_of(mutated_bvh(), st.text(max_size=300), st.lists(TOKENS, max_size=60).map(" ".join)))
def test_the_bvh_reader_gives_a_motion_or_a_bvh_error(text):
    try:
        motion = parse_bvh(text, "fuzz.bvh")
    except BVHError as exc:
        assert str(exc).startswith("fuzz.bvh: ")
        return
    assert isinstance(motion, Motion) and np.isfinite(motion.positions).all() and np.isfinite(motion.rotations).all()


# ------------------------------------------------------------------ robot description
GO2 = tomllib.loads((ROBOTS_DIR / "go2.toml").read_text())
VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True), st.text(max_size=8),
                   st.lists(st.floats(-10, 10), max_size=13), st.lists(st.text(max_size=6), max_size=13),
                   st.dictionaries(st.text(max_size=6), st.floats(-1, 1), max_size=3))


def _paths(table, prefix=()):
    for k, v in table.items():
        yield (*prefix, k)
        if isinstance(v, dict):
            yield from _paths(v, (*prefix, k))


GO2_PATHS = list(_paths(GO2))


@st.composite
def mutated_description(draw):
    """The Go2's description table with a few values replaced, removed, or keys added."""
    data = copy.deepcopy(GO2)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(GO2_PATHS))
        parent = data
        for k in path[:-1]:
            parent = parent.get(k) if isinstance(parent, dict) else None
        if not isinstance(parent, dict):
            continue
        op = draw(st.sampled_from(["replace", "remove", "add"]))
        if op == "replace":
            parent[path[-1]] = draw(VALUES)
        elif op == "remove":
            parent.pop(path[-1], None)
        else:
            parent[draw(st.text(min_size=1, max_size=6))] = draw(VALUES)
    return data


@FUZZ
@given(mutated_description())
def test_the_robot_description_parser_gives_a_description_or_a_robot_error(data):
    try:
        desc = _parse(data, Path("fuzz.toml"))
    except RobotError as exc:
        assert "fuzz.toml" in str(exc)
        return
    assert isinstance(desc, RobotDescription)


@settings(FUZZ, max_examples=30)
@given(st.text(max_size=200))
def test_a_description_file_of_any_text_gives_a_robot_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("robot") / "fuzz.toml"
    path.write_text(text, encoding="utf-8", errors="replace")
    try:
        load_robot(path)
    except RobotError as exc:
        assert str(path) in str(exc)


# ------------------------------------------------------------------ --set
KEYS = _leaf_keys(TrainConfig())
RAW = st.one_of(st.sampled_from(["NaN", "-Infinity", "1e999", "0", "-1", "1.5", "true", "null", "[]", "[1,2]",
                                 "[[1]]", "{\"a\": 1}", "\"x\"", "elu", "cuda:0", "", "[" * 50, "9" * 400]),
                st.text(max_size=20))


@FUZZ
@given(st.one_of(st.sampled_from(KEYS), st.text(max_size=20)), RAW, st.booleans())
def test_a_set_gives_a_config_or_a_config_error(key, raw, with_eq):
    item = f"{key}={raw}" if with_eq else key + raw
    try:
        sets = parse_sets([item])
        cfg = make_config(sets.pop("preset", "crossloco"), **sets)  # as crossloco train takes a preset from --set
    except ConfigError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(cfg, TrainConfig)


# ------------------------------------------------------------------ drive frames
JOINT = st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(), st.text(max_size=3)),
                 min_size=2, max_size=4)
FRAME = st.one_of(
    st.fixed_dictionaries({"t": st.one_of(st.floats(allow_nan=True), st.integers(), st.text(max_size=3), st.none()),
                           "positions": st.lists(JOINT, min_size=14, max_size=16)}),
    st.fixed_dictionaries({"t": st.floats(allow_nan=True),
                           "joints": st.dictionaries(st.sampled_from(CANONICAL), JOINT, max_size=15)}),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=3),
)


@FUZZ
@given(st.one_of(FRAME, FRAME.map(lambda d: __import__("json").dumps(d, allow_nan=True)), st.text(max_size=200),
                 st.binary(max_size=200), st.integers(), st.none()))
def test_the_drive_frame_parser_gives_a_frame_or_a_value_error(line):
    try:
        t, joints = parse_frame(line)
    except ValueError as exc:
        assert str(exc)
        return
    assert np.isfinite(t) and joints.shape == (len(CANONICAL), 3) and np.isfinite(joints).all()


SPEC_TEXT = st.one_of(st.text(max_size=40), st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                                               st.integers(-5, 5), st.text(max_size=3)),
                                                     max_size=7).map(lambda v: ",".join(map(str, v))))


@FUZZ
@given(st.lists(SPEC_TEXT, min_size=1, max_size=3).map(";".join), st.text(max_size=30))
def test_the_drive_source_specs_give_a_value_or_a_spec_error(scripted, address):
    from crossloco.apps.drive_io import SpecError, parse_scripted, udp_address

    try:
        segments = parse_scripted(scripted)
    except SpecError as exc:
        assert str(exc).startswith(f"scripted:{scripted}: ")
    else:
        assert all(len(s) == 3 and s[0] > 0 and all(np.isfinite(s)) for s in segments)
    try:
        host, port = udp_address(f"udp:{address}", "127.0.0.1")
    except SpecError as exc:
        assert "give udp:HOST:PORT" in str(exc)
    else:
        assert 0 <= port <= 65535 and isinstance(host, str)
