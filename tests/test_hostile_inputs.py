"""Small or endless inputs that would take unbounded memory or time: a BVH frame time of 1e5 s (gigabytes of
resampling), a .npy header claiming a 24 TiB shape, /dev/zero or a FIFO given as a motion set, a config or a drive
source. Each is refused before it is read whole or allocated, in one line naming the file."""

import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.motion.bvh import BVHError, load_bvh
from crossloco.motion.clips import default_motions, load_clips
from crossloco.motion.humanml3d import load_humanml3d

WALK = default_motions() / "walk.bvh"


def _bvh(path: Path, frames: int, frame_time: str) -> Path:
    """walk.bvh's skeleton with ``frames`` of its frames (repeated) and the given Frame Time line."""
    head, motion = WALK.read_text().split("MOTION\n", 1)
    lines = motion.splitlines()[2:]
    body = "\n".join(lines[k % len(lines)] for k in range(frames))
    path.write_text(f"{head}MOTION\nFrames: {frames}\nFrame Time: {frame_time}\n{body}\n")
    return path


def _one_line_error(r, *needles):
    assert r.exit_code == 1 and (r.exception is None or isinstance(r.exception, SystemExit)), r.output
    errors = [line for line in r.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "Traceback" not in r.output, r.output
    assert all(n in errors[0] for n in needles), r.output


@pytest.mark.parametrize("frame_time", ["1e5", "1e300", "1e-300", "2", "0.00001", "nan"])
def test_a_bvh_frame_time_outside_its_range_is_refused_naming_the_file(tmp_path, frame_time):
    """1e5 s resampled to 50 Hz allocated 3.1 GiB; 1e-300 trained on a 1-frame clip; 1e300 named no file."""
    f = _bvh(tmp_path / "slow.bvh", 2, frame_time)
    with pytest.raises(BVHError, match=rf"^{f}: line 129: Frame Time must be 0.0001 to 1 s, got "):
        load_bvh(f)
    with pytest.raises(BVHError, match=rf"^{f}: "):  # the training path too (its cache key reads the file first)
        load_clips([f], cache_dir=tmp_path / "cache")


def test_a_bvh_clip_longer_than_an_hour_is_refused_before_its_frames_are_parsed(tmp_path):
    f = _bvh(tmp_path / "long.bvh", 2, "0.0333333")
    f.write_text(f.read_text().replace("Frames: 2\n", "Frames: 200000\n"))  # 1.85 hours claimed, 2 frames given
    with pytest.raises(BVHError, match=rf"^{f}: line 129: 200000 frames of 0.0333333 s are 1.85 hours; a clip may be "
                                       r"at most 1 hour long"):
        load_bvh(f)
    assert load_bvh(_bvh(tmp_path / "ok.bvh", 300, "0.0333333")).num_frames == 300  # a usual clip still loads


def test_data_inspect_refuses_a_frame_time_of_1e5_in_one_line(tmp_path):
    f = _bvh(tmp_path / "slow.bvh", 2, "1e5")
    r = CliRunner().invoke(cli, ["data", "inspect", str(f)])
    assert r.exit_code == 1 and "Frame Time must be 0.0001 to 1 s, got 100000" in r.output, r.output
    assert "Traceback" not in r.output and "MemoryError" not in r.output


def _npy_claiming(path: Path, shape, data: bytes = b"\0" * 264) -> Path:
    header = f"{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}"
    header += " " * (63 - (10 + len(header)) % 64) + "\n"  # numpy pads the header to 64 bytes
    path.write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + data)
    return path


def test_a_npy_header_claiming_24_tib_is_refused_before_loading(tmp_path):
    f = _npy_claiming(tmp_path / "claims.npy", (100_000_000_000, 22, 3))
    with pytest.raises(ValueError, match=rf"^{f}: its header claims shape \(100000000000, 22, 3\) .* but it holds 264"):
        load_humanml3d(f)
    g = _npy_claiming(tmp_path / "fits.npy", (2, 22, 3), np.random.default_rng(0).normal(size=(2, 22, 3)).astype("<f4").tobytes())
    assert load_humanml3d(g).num_frames > 2  # a header that tells the truth loads (and is resampled to 50 Hz)


def test_a_npy_longer_than_an_hour_is_refused_before_resampling(tmp_path):
    f = tmp_path / "long.npy"
    np.save(f, np.zeros((80_000, 22, 3), np.float32))  # 4000 s at 20 fps
    with pytest.raises(ValueError, match=rf"^{f}: 80000 frames at 20 fps are 1.11 hours; a clip may be at most 1 hour"):
        load_humanml3d(f)


def test_dev_zero_and_fifos_are_refused_not_read_forever(tmp_path):
    """--motions /dev/zero, --config /dev/zero and bvh:/dev/zero read the stream until the OOM killer; a FIFO with
    no writer hung on open."""
    from crossloco.apps.drive_io import open_source
    from crossloco.config import ConfigError, read_config_file

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    for bad in ("/dev/zero", fifo):
        with pytest.raises(ConfigError, match=rf"^{bad}: cannot read the config file \(not a regular file"):
            read_config_file(bad)
        with pytest.raises(ValueError, match=rf"^{bad}: cannot read \(not a regular file, so not read as a BVH file\)$"):
            open_source(f"bvh:{bad}")
        with pytest.raises(BVHError, match=rf"^{bad}: cannot read \(not a regular file"):
            load_clips([bad], cache_dir=tmp_path / "cache")
        with pytest.raises(ValueError, match=rf"^{bad}: cannot read \(not a regular file, so not read as a HumanML3D"):
            load_humanml3d(bad)
    run = ["train", "--num-envs", "2", "--iterations", "1", "--device", "cpu", "--out", str(tmp_path / "run")]
    _one_line_error(CliRunner().invoke(cli, [*run, "--motions", "/dev/zero"]), "/dev/zero: cannot read", "not a regular file")
    _one_line_error(CliRunner().invoke(cli, [*run, "--config", "/dev/zero"]), "/dev/zero: cannot read the config file")
    assert not (tmp_path / "run").exists()


def test_files_larger_than_their_kind_may_be_are_refused_unread(tmp_path):
    """Sparse files (no disk used) past each cap: refused from their size, never read into memory."""
    from crossloco.config import ConfigError, read_config_file
    from crossloco.core.io import ReadError, read_bounded

    big = tmp_path / "big.bvh"
    with open(big, "wb") as f:
        f.truncate(300 * 2**20)
    with pytest.raises(BVHError, match=rf"^{big}: cannot read \(larger than 256 MiB, the most a BVH file may be\)$"):
        load_bvh(big)
    conf = tmp_path / "big.toml"
    with open(conf, "wb") as f:
        f.truncate(2 * 2**20)
    with pytest.raises(ConfigError, match=r"cannot read the config file \(larger than 1 MiB, the most a config file may be\)"):
        read_config_file(conf)
    npy = tmp_path / "big.npy"
    with open(npy, "wb") as f:
        f.truncate(300 * 2**20)
    with pytest.raises(ValueError, match=rf"^{npy}: cannot read \(larger than 256 MiB"):
        load_humanml3d(npy)
    small = tmp_path / "small.txt"
    small.write_bytes(b"x" * 10)
    assert read_bounded(small, 10, "a test file") == b"x" * 10
    with pytest.raises(ReadError, match=rf"^{small}: larger than 9 bytes, the most a test file may be$"):
        read_bounded(small, 9, "a test file")


def test_a_clip_list_that_is_a_fifo_is_refused_in_one_line(tmp_path):
    fifo = tmp_path / "clips.txt"
    os.mkfifo(fifo)
    r = CliRunner().invoke(cli, ["data", "inspect", str(fifo)])
    _one_line_error(r, f"{fifo}: cannot read (not a regular file, so not read as a list of clips)")
