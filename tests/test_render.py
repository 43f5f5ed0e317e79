import math

import numpy as np
import pytest
from PIL import Image

from crossloco.export import render as render_mod
from crossloco.export.render import Skeleton, frame_indices, render

FPS = 30.0
FRAMES = 45  # 1.5 s
BLUE = (31, 119, 180)  # tab:blue
RED = (214, 39, 40)  # tab:red


def chain(speed=(1.0, 0.0), frames=FRAMES, color="tab:blue", label="chain"):
    """3-joint vertical chain (root at hip height) translating at constant speed."""
    t = np.arange(frames) / FPS
    rest = np.array([[0.0, 0.0, 0.9], [0.0, 0.0, 0.45], [0.1, 0.0, 0.0]])
    pos = rest[None] + np.stack([speed[0] * t, speed[1] * t, 0 * t], axis=1)[:, None, :]
    return Skeleton(pos, [-1, 0, 1], label=label, color=color, markers=[2])


def frames_of(path):
    im = Image.open(path)
    out = []
    for k in range(im.n_frames):
        im.seek(k)
        out.append(np.asarray(im.convert("RGB"), dtype=np.int16))
    return im, out


def colour_mask(frame, rgb, tol=12):
    return np.all(np.abs(frame - np.array(rgb)) <= tol, axis=-1)


def test_side_by_side_gif(tmp_path):
    out = tmp_path / "clip.gif"
    got = render([chain(), chain(speed=(0.3, 0.4), color="tab:red", label="robot")], out, FPS,
                 out_fps=10, size_px=(320, 200), dpi=80, title="test")
    assert got == out and out.is_file()
    im, frames = frames_of(out)
    assert im.size == (320, 200)
    assert len(frames) == math.ceil(FRAMES / FPS * 10) == 15
    assert im.info["duration"] == 100
    # motion is visible: every frame differs from the previous one, and not just the clock
    for a, b in zip(frames, frames[1:]):
        assert (a != b).any(axis=-1).sum() > 50
    # each skeleton is in its own panel, in its colour; the camera follows it
    centroids = []
    for f in frames:
        blue, red = colour_mask(f, BLUE), colour_mask(f, RED)
        assert blue[:, :160].sum() > 30 and blue[:, 160:].sum() == 0
        assert red[:, 160:].sum() > 30 and red[:, :160].sum() == 0
        centroids.append(np.nonzero(blue)[1].mean())
    # the chain moved 1.5 m, more than the panel's width, yet stays near the panel's centre
    assert max(centroids) - min(centroids) < 16
    assert all(40 < c < 120 for c in centroids)
    assert list(tmp_path.iterdir()) == [out]  # no temp files left behind


def test_overlay_and_truncation(tmp_path):
    out = tmp_path / "sub" / "overlay.gif"  # missing folder is created
    render([chain(), chain(speed=(0.0, 0.5), color="tab:red")], out, FPS, layout="overlay",
           max_seconds=0.5, out_fps=None, size_px=(200, 180), dpi=60)
    im, frames = frames_of(out)
    assert im.size == (200, 180)
    assert len(frames) == 15  # 0.5 s at the source's 30 fps
    assert colour_mask(frames[-1], BLUE).sum() > 20 and colour_mask(frames[-1], RED).sum() > 20


def test_frame_indices():
    assert frame_indices(45, 30, 10).tolist() == list(range(0, 45, 3))
    assert frame_indices(60, 30, 25).tolist()[:6] == [0, 1, 2, 3, 4, 6]
    assert len(frame_indices(60, 30, 25)) == 50 and frame_indices(60, 30, 25)[-1] == 58
    assert frame_indices(45, 30, None).tolist() == list(range(45))
    assert frame_indices(45, 30, 60).tolist() == list(range(45))  # no duplicated frames
    assert frame_indices(45, 30, 10, max_seconds=0.5).tolist() == [0, 3, 6, 9, 12]
    assert frame_indices(45, 30, 10, max_seconds=10).tolist() == list(range(0, 45, 3))
    with pytest.raises(ValueError):
        frame_indices(45, 0, 10)


def test_mismatched_frames(tmp_path):
    with pytest.raises(ValueError, match=r"same number of frames.*human: 45.*robot: 40"):
        render([chain(label="human"), chain(frames=40, label="robot")], tmp_path / "x.gif", FPS)
    assert not any(tmp_path.iterdir())


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown output format '.avi'"):
        render([chain()], tmp_path / "x.avi", FPS)
    with pytest.raises(ValueError, match="layout"):
        render([chain()], tmp_path / "x.gif", FPS, layout="grid")
    with pytest.raises(ValueError):
        render([], tmp_path / "x.gif", FPS)
    assert not any(tmp_path.iterdir())
    with pytest.raises(ValueError, match="parents"):
        Skeleton(np.zeros((4, 3, 3)), [-1, 0])
    with pytest.raises(ValueError, match="positions"):
        Skeleton(np.zeros((4, 3)), [-1, 0, 1])


def test_mp4_without_ffmpeg(tmp_path, monkeypatch):
    monkeypatch.setitem(render_mod.rcParams, "animation.ffmpeg_path", "no-such-ffmpeg-binary")
    with pytest.raises(RuntimeError, match=r"ffmpeg.*\.gif"):
        render([chain()], tmp_path / "x.mp4", FPS)
    assert not any(tmp_path.iterdir())


@pytest.mark.skipif(not render_mod.shutil.which("ffmpeg"), reason="ffmpeg not on PATH")
def test_mp4(tmp_path):
    out = render([chain()], tmp_path / "x.mp4", FPS, out_fps=10, size_px=(161, 120))
    assert out.stat().st_size > 1000


def test_interrupted_render_leaves_no_file(tmp_path, monkeypatch):
    out = tmp_path / "clip.gif"
    calls = []
    update = render_mod._Panel.update

    def failing(self, i, t):
        calls.append(i)
        if len(calls) == 3:
            raise KeyboardInterrupt
        update(self, i, t)

    monkeypatch.setattr(render_mod._Panel, "update", failing)
    with pytest.raises(KeyboardInterrupt):
        render([chain()], out, FPS, out_fps=10, size_px=(120, 100))
    assert len(calls) == 3
    assert not any(tmp_path.iterdir())
    # an existing preview survives an interrupted re-render untouched
    out.write_bytes(b"old preview")
    calls.clear()
    with pytest.raises(KeyboardInterrupt):
        render([chain()], out, FPS, out_fps=10, size_px=(120, 100))
    assert out.read_bytes() == b"old preview"
    assert list(tmp_path.iterdir()) == [out]


@pytest.mark.parametrize("title", ["short", "dataset-1_walk-back_active_001: human reference | Unitree Aliengo policy"])
def test_the_title_fits_the_frame(tmp_path, title):
    """A title wider than the frame is shrunk to fit: its row of the first frame has ink, but none at either edge."""
    out = tmp_path / "clip.gif"
    render([chain(), chain(color="tab:red", label="robot")], out, FPS, out_fps=10, size_px=(220, 150), dpi=80,
           title=title)
    _, frames = frames_of(out)
    row = frames[0][:20]  # the title band: the top 40 px of the frame are the title's, its text centred in them
    ink = (np.abs(row - 255) > 60).any(axis=-1)
    assert ink.sum() > 20
    assert not ink[:, :3].any() and not ink[:, -3:].any()
