"""Headless previews of skeleton motion (human mocap, robot bodies) as GIF or MP4.

One 3D panel per skeleton (``layout="side_by_side"``) or all skeletons in one panel
(``layout="overlay"``). Every panel has a camera that follows its skeleton's root horizontally
(smoothed, fixed elevation/azimuth, fixed extent), a floor grid fixed to the world so walking is
visible as the floor sliding by, the root's recent trail and the skeleton's shadow on the floor,
equal aspect in metres, a label and a time readout. All panels show the same instant.

NumPy + Matplotlib only (Agg canvas, no pyplot, no display). Artists are created once and only
their data is updated per frame. Output is written atomically (:func:`crossloco.core.io.atomic_output`):
an interrupted render never leaves a partial file at ``out``.

Example::

    from crossloco.export.render import Skeleton, render
    render([Skeleton(pos, parents, label="human")], "preview.gif", fps=30)
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib import rcParams
from matplotlib.animation import FFMpegWriter, PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Line3DCollection
from PIL import Image  # a matplotlib dependency

from crossloco.core.io import atomic_output

__all__ = ["Skeleton", "render", "check_format", "frame_indices", "LAYOUTS", "FORMATS"]

LAYOUTS = ("side_by_side", "overlay")
FORMATS = (".gif", ".mp4")

_TRAIL_SECONDS = 2.0
_GRID_COLOR = "#c9ced6"
_GRID_AXIS_COLOR = "#9aa3ad"
_SHADOW_COLOR = "#8a8f96"
_TEXT_COLOR = "#333333"


@dataclass
class Skeleton:
    """One skeleton's motion and how to draw it.

    ``positions``: ``(F, J, 3)`` world joint positions in metres, Z up. ``parents``: parent index
    per joint, ``-1`` for roots; one bone is drawn from each joint to its parent. ``root``: the
    joint the camera follows. ``markers``: joints drawn with a larger, dark-edged marker (feet,
    hands, end effectors).
    """

    positions: np.ndarray
    parents: Sequence[int]
    label: str = ""
    color: str = "tab:blue"
    root: int = 0
    line_width: float = 3.0
    joint_size: float = 3.5
    markers: Sequence[int] = field(default_factory=tuple)
    marker_size: float = 7.0

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float64)
        name = f"skeleton {self.label!r}" if self.label else "skeleton"
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise ValueError(f"{name}: positions must be (frames, joints, 3), got {pos.shape}")
        frames, joints, _ = pos.shape
        if frames < 1 or joints < 1:
            raise ValueError(f"{name}: positions must have at least one frame and one joint, got {pos.shape}")
        if not np.isfinite(pos).all():
            raise ValueError(f"{name}: positions contain NaN or inf")
        parents = [int(p) for p in self.parents]
        if len(parents) != joints:
            raise ValueError(f"{name}: {len(parents)} parents for {joints} joints")
        bad = [(j, p) for j, p in enumerate(parents) if p < -1 or p >= joints or p == j]
        if bad:
            raise ValueError(f"{name}: invalid parent indices (joint, parent): {bad[:5]}")
        if not 0 <= int(self.root) < joints:
            raise ValueError(f"{name}: root {self.root} out of range for {joints} joints")
        markers = [int(m) for m in self.markers]
        if any(not 0 <= m < joints for m in markers):
            raise ValueError(f"{name}: marker joints {markers} out of range for {joints} joints")
        to_rgb(self.color)  # raises ValueError on an unknown colour
        self.positions = pos
        self.parents = parents
        self.root = int(self.root)
        self.markers = markers

    @property
    def num_frames(self) -> int:
        return self.positions.shape[0]



def fit_text(text, max_width_px: float):
    """Shrink ``text`` (a matplotlib Text) so that it is at most ``max_width_px`` wide: a long clip or robot name
    must not run off a small frame."""
    renderer = text.figure.canvas.get_renderer()
    for _ in range(5):  # glyph widths do not scale exactly with the size: shrink until it fits
        width = text.get_window_extent(renderer).width
        if width <= max_width_px:
            break
        text.set_fontsize(text.get_fontsize() * 0.98 * max_width_px / width)
    return text

def frame_indices(num_frames: int, fps: float, out_fps: float | None = 25.0,
                  max_seconds: float | None = None) -> np.ndarray:
    """Source frame shown at each output frame.

    The clip lasts ``num_frames / fps`` seconds (cut to ``max_seconds``). Output frame ``k`` is
    shown at ``t = k / out_fps`` and holds the latest source frame at or before ``t``, so the
    output has ``ceil(duration * out_fps)`` frames. ``out_fps`` is capped at ``fps`` (no
    duplicated frames); ``None`` keeps every source frame.
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    n = int(num_frames)
    if max_seconds is not None:
        if not max_seconds > 0:
            raise ValueError(f"max_seconds must be positive, got {max_seconds}")
        n = min(n, max(1, int(round(max_seconds * fps))))
    if out_fps is None or out_fps >= fps:
        return np.arange(n)
    if not out_fps > 0:
        raise ValueError(f"out_fps must be positive, got {out_fps}")
    count = max(1, math.ceil(n * out_fps / fps - 1e-9))
    idx = np.floor(np.arange(count) * (fps / out_fps) + 1e-9).astype(np.int64)
    return np.minimum(idx, n - 1)


def _smooth_xy(xy: np.ndarray, fps: float, seconds: float) -> np.ndarray:
    """Centred box filter over time (edge-padded) so hip sway doesn't shake the camera."""
    w = int(round(seconds * fps))
    if w < 2 or len(xy) < 3:
        return xy.copy()
    w = min(w | 1, len(xy) if len(xy) % 2 else len(xy) - 1)  # odd, at most the clip length
    pad = w // 2
    padded = np.pad(xy, ((pad, pad), (0, 0)), mode="edge")
    c = np.cumsum(np.vstack([np.zeros((1, 2)), padded]), axis=0)
    return (c[w:] - c[:-w]) / w


def _nice_step(span: float) -> float:
    """Grid spacing near span/5 from {1, 2, 2.5, 5} x 10^k metres."""
    raw = span / 5.0
    k = math.floor(math.log10(raw))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * 10**k >= raw * 0.8:
            return m * 10**k
    return 10.0 ** (k + 1)


class _Panel:
    """One 3D axes: a camera, a floor and the artists of its skeletons."""

    def __init__(self, fig: Figure, rect, skeletons: list[Skeleton], cam_xy: np.ndarray,
                 fps: float, frames: np.ndarray, elev: float, azim: float, show_labels: bool):
        self.skeletons = skeletons
        self.cam_xy = cam_xy  # (F, 2) camera centre per source frame
        self.fps = fps
        # Extent: fixed over the frames shown, from every joint's horizontal offset to the camera.
        rel = np.concatenate([s.positions[frames, :, :2] - cam_xy[frames, None, :] for s in skeletons], axis=1)
        zs = np.concatenate([s.positions[frames, :, 2] for s in skeletons], axis=1)
        self.floor = min(0.0, float(zs.min()))
        height = max(float(zs.max()) - self.floor, 1e-3)
        reach = float(np.abs(rel).max())
        self.half = max(1.2 * reach + 0.05 * height, 0.6 * height, 0.25)
        self.top = self.floor + 1.1 * height
        self.step = _nice_step(2 * self.half)

        ax = fig.add_axes(rect, projection="3d", computed_zorder=False)
        ax.set_axis_off()
        ax.set_xlim(-self.half, self.half)
        ax.set_ylim(-self.half, self.half)
        ax.set_zlim(self.floor, self.top)
        ax.set_box_aspect((2 * self.half, 2 * self.half, self.top - self.floor), zoom=1.0)
        ax.view_init(elev=elev, azim=azim)
        ax.patch.set_alpha(0.0)
        self.ax = ax

        self.grid = Line3DCollection([], colors=_GRID_COLOR, linewidths=0.9, zorder=0)
        self.grid_axes = Line3DCollection([], colors=_GRID_AXIS_COLOR, linewidths=1.4, zorder=0.1)
        ax.add_collection3d(self.grid, autolim=False)
        ax.add_collection3d(self.grid_axes, autolim=False)
        h, f = self.half, self.floor
        border = [[(-h, -h, f), (h, -h, f)], [(h, -h, f), (h, h, f)], [(h, h, f), (-h, h, f)], [(-h, h, f), (-h, -h, f)]]
        ax.add_collection3d(Line3DCollection(border, colors=_GRID_AXIS_COLOR, linewidths=1.0, zorder=0.05),
                            autolim=False)

        self.trails, self.shadows, self.bones, self.joints, self.marks, self.bone_pairs = [], [], [], [], [], []
        for s in skeletons:
            pairs = np.array([(j, p) for j, p in enumerate(s.parents) if p >= 0], dtype=np.int64).reshape(-1, 2)
            self.bone_pairs.append(pairs)
            (trail,) = ax.plot([], [], [], color=s.color, alpha=0.55, lw=2.0, solid_capstyle="round", zorder=1)
            shadow = Line3DCollection([], colors=_SHADOW_COLOR, alpha=0.35, linewidths=s.line_width * 1.4,
                                      capstyle="round", zorder=1.5)
            bones = Line3DCollection([], colors=s.color, linewidths=s.line_width, capstyle="round",
                                     joinstyle="round", zorder=2)
            ax.add_collection3d(shadow, autolim=False)
            ax.add_collection3d(bones, autolim=False)
            dark = tuple(0.55 * c for c in to_rgb(s.color))
            (joints,) = ax.plot([], [], [], ls="", marker="o", ms=s.joint_size, mfc=s.color, mec="white",
                                mew=0.6, zorder=3)
            (marks,) = ax.plot([], [], [], ls="", marker="o", ms=s.marker_size, mfc=s.color, mec=dark,
                               mew=1.4, zorder=4)
            self.trails.append(trail)
            self.shadows.append(shadow)
            self.bones.append(bones)
            self.joints.append(joints)
            self.marks.append(marks)

        kw = dict(transform=ax.transAxes, color=_TEXT_COLOR)
        if show_labels:
            for i, s in enumerate(skeletons):
                if s.label:
                    ax.text2D(0.03, 0.96 - 0.06 * i, s.label, ha="left", va="top", fontsize=12,
                              fontweight="bold", **{**kw, "color": s.color})
        self.clock = ax.text2D(0.03, 0.03, "", ha="left", va="bottom", fontsize=11, family="monospace", **kw)
        ax.text2D(0.97, 0.03, f"grid {self.step:g} m", ha="right", va="bottom", fontsize=9,
                  **{**kw, "color": "#777777"})

    def _grid_segments(self, cx: float, cy: float):
        h, f, s = self.half, self.floor, self.step
        minor, major = [], []
        for k in range(math.ceil((cx - h) / s - 1e-9), math.floor((cx + h) / s + 1e-9) + 1):
            x = k * s - cx
            (major if k == 0 else minor).append([(x, -h, f), (x, h, f)])
        for k in range(math.ceil((cy - h) / s - 1e-9), math.floor((cy + h) / s + 1e-9) + 1):
            y = k * s - cy
            (major if k == 0 else minor).append([(-h, y, f), (h, y, f)])
        return minor, major

    def update(self, i: int, t: float) -> None:
        cx, cy = self.cam_xy[i]
        minor, major = self._grid_segments(float(cx), float(cy))
        self.grid.set_segments(minor)
        self.grid_axes.set_segments(major)
        off = np.array([cx, cy, 0.0])
        first = max(0, i - int(round(_TRAIL_SECONDS * self.fps)))
        for s, pairs, trail, shadow, bones, joints, marks in zip(
                self.skeletons, self.bone_pairs, self.trails, self.shadows, self.bones, self.joints, self.marks):
            p = s.positions[i] - off
            seg = np.stack([p[pairs[:, 0]], p[pairs[:, 1]]], axis=1) if len(pairs) else np.zeros((0, 2, 3))
            bones.set_segments(seg)
            flat = seg.copy()
            flat[..., 2] = self.floor
            shadow.set_segments(flat)
            joints.set_data_3d(p[:, 0], p[:, 1], p[:, 2])
            m = p[s.markers] if len(s.markers) else np.zeros((0, 3))
            marks.set_data_3d(m[:, 0], m[:, 1], m[:, 2])
            tr = s.positions[first:i + 1, s.root, :2] - off[:2]
            inside = np.all(np.abs(tr) <= self.half, axis=1)
            # keep the recent run of points that stays inside the floor square
            cut = len(inside) - (np.argmin(inside[::-1]) if not inside.all() else len(inside))
            tr = tr[cut:]
            trail.set_data_3d(tr[:, 0], tr[:, 1], np.full(len(tr), self.floor))
        self.clock.set_text(f"t = {t:.2f} s")


class _GifWriter(PillowWriter):
    """matplotlib's PillowWriter with one fixed palette for the whole clip.

    Pillow's default per-frame median-cut quantisation costs ~40 ms a frame and makes colours
    flicker, and its palette mapping works at reduced precision (white comes out light grey).
    Here the palette is built once from the first frame plus the exact colours of the background,
    text, floor and every skeleton, and each frame is mapped onto it by exact nearest colour
    through a lazily filled 24-bit lookup table (~3 ms a frame, no dithering).
    """

    def __init__(self, fps: float, colors: Sequence[str] = ()):
        super().__init__(fps=fps)
        fixed = ["white", "black", _TEXT_COLOR, _GRID_COLOR, _GRID_AXIS_COLOR, _SHADOW_COLOR]
        rgb = [tuple(int(round(255 * c)) for c in to_rgb(col)) for col in [*fixed, *colors]]
        self._reserved = list(dict.fromkeys(rgb))[:64]

    def setup(self, fig, outfile, dpi=None):
        super().setup(fig, outfile, dpi=dpi)
        self._palette: np.ndarray | None = None  # (256, 3) uint8
        self._lut = np.zeros(1 << 24, dtype=np.uint8)  # calloc: only touched pages cost memory
        self._known = np.zeros(1 << 24, dtype=bool)
        self._images: list[Image.Image] = []

    def grab_frame(self, **savefig_kwargs):
        buf = BytesIO()
        self.fig.savefig(buf, **{**savefig_kwargs, "format": "rgba", "dpi": self.dpi})
        w, h = self.frame_size
        rgb = np.frombuffer(buf.getbuffer(), dtype=np.uint8).reshape(h, w, 4)[..., :3]
        if self._palette is None:
            self._palette = self._make_palette(rgb)
        key = (rgb[..., 0].astype(np.uint32) << 16) | (rgb[..., 1].astype(np.uint32) << 8) | rgb[..., 2]
        fresh = key[~self._known[key]]
        if fresh.size:
            self._learn(np.unique(fresh))
        im = Image.frombytes("P", (w, h), self._lut[key].tobytes())
        im.putpalette(self._palette.ravel().tolist())
        self._images.append(im)

    def _make_palette(self, rgb: np.ndarray) -> np.ndarray:
        n = 256 - len(self._reserved)
        base = Image.fromarray(np.ascontiguousarray(rgb)).quantize(n, method=Image.Quantize.MEDIANCUT,
                                                                    dither=Image.Dither.NONE)
        extra = np.asarray(base.getpalette()[: 3 * n], dtype=np.uint8).reshape(-1, 3)
        pal = np.zeros((256, 3), dtype=np.uint8)
        pal[: len(self._reserved)] = self._reserved
        pal[len(self._reserved): len(self._reserved) + len(extra)] = extra
        return pal

    def _learn(self, keys: np.ndarray) -> None:
        cols = np.stack([(keys >> 16) & 255, (keys >> 8) & 255, keys & 255], axis=1).astype(np.int32)
        pal = self._palette.astype(np.int32)
        for lo in range(0, len(keys), 4096):
            d = ((cols[lo:lo + 4096, None, :] - pal[None, :, :]) ** 2).sum(axis=2)
            self._lut[keys[lo:lo + 4096]] = d.argmin(axis=1)
        self._known[keys] = True

    def finish(self):
        if not self._images:
            raise RuntimeError("no frames were rendered")
        self._images[0].save(self.outfile, format="GIF", save_all=True, append_images=self._images[1:],
                             duration=int(round(1000 / self.fps)), loop=0)


def check_format(out: str | Path) -> None:
    """Raise now what :func:`render` would raise for ``out``'s format: ``ValueError`` for a suffix other than
    :data:`FORMATS`, ``RuntimeError`` for .mp4 without ffmpeg. For commands to call before the work that feeds it."""
    suffix = Path(out).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"unknown output format {suffix!r}: use one of {', '.join(FORMATS)}")
    if suffix == ".mp4":
        exe = str(rcParams["animation.ffmpeg_path"])
        if shutil.which(exe) is None:
            raise RuntimeError(f"cannot write .mp4: ffmpeg ({exe!r}) is not on PATH; install ffmpeg "
                               "or render a .gif instead")


def _writer(suffix: str, fps: float, colors: Sequence[str]):
    check_format(f"out{suffix}")
    if suffix == ".gif":
        return _GifWriter(fps, colors)
    return FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p", "-crf", "20"])


def render(skeletons: Sequence[Skeleton], out: str | Path, fps: float, *, layout: str = "side_by_side",
           title: str = "", max_seconds: float | None = None, out_fps: float | None = 25.0,
           size_px: tuple[int, int] | None = None, dpi: int = 100, elev: float = 20.0,
           azim: float = -60.0, camera_smoothing: float = 0.5, quiet: bool = True) -> Path:
    """Render ``skeletons`` (all with the same frame count, sampled at ``fps``) to ``out``.

    ``.gif`` (Pillow) or ``.mp4`` (ffmpeg on PATH, else ``RuntimeError``); anything else is a
    ``ValueError``. ``out_fps`` picks the frames shown (see :func:`frame_indices`), ``max_seconds``
    truncates. ``size_px`` is the whole image, ``(width, height)``; by default 480x480 per panel
    (+40 px of height for a title). ``elev``/``azim`` fix the camera direction (degrees);
    ``camera_smoothing`` is the camera's box-filter window on the root path, in seconds (0: locked
    to the root). ``quiet=False`` shows a progress bar on a terminal (:func:`crossloco.core.progress.progress`).
    Returns ``Path(out)``.
    """
    out = Path(out)
    skeletons = list(skeletons)
    if not skeletons:
        raise ValueError("render needs at least one skeleton")
    if layout not in LAYOUTS:
        raise ValueError(f"unknown layout {layout!r}: use one of {', '.join(LAYOUTS)}")
    counts = [s.num_frames for s in skeletons]
    if len(set(counts)) != 1:
        desc = ", ".join(f"{s.label or f'#{i}'}: {n}" for i, (s, n) in enumerate(zip(skeletons, counts)))
        raise ValueError(f"all skeletons must have the same number of frames, got {desc}")
    suffix = out.suffix.lower()
    frames = frame_indices(counts[0], fps, out_fps, max_seconds)
    shown_fps = fps if out_fps is None else min(float(out_fps), float(fps))
    writer = _writer(suffix, shown_fps, [s.color for s in skeletons])  # fails before any drawing for bad formats / missing ffmpeg

    groups = [[s] for s in skeletons] if layout == "side_by_side" else [skeletons]
    n = len(groups)
    title_px = 40 if title else 0
    if size_px is None:
        size_px = (480 * n, 480 + title_px)
    w_px, h_px = int(size_px[0]), int(size_px[1])
    if suffix == ".mp4":  # yuv420p needs even dimensions
        w_px, h_px = w_px + w_px % 2, h_px + h_px % 2
    if w_px < 16 or h_px < 16:
        raise ValueError(f"size_px too small: {size_px}")

    fig = Figure(figsize=((w_px + 1e-6) / dpi, (h_px + 1e-6) / dpi), dpi=dpi, facecolor="white")
    FigureCanvasAgg(fig)
    top = 1.0 - min(title_px / h_px, 0.3)
    panels = []
    for k, group in enumerate(groups):
        lead = group[0]
        cam = _smooth_xy(lead.positions[:, lead.root, :2], fps, camera_smoothing)
        panels.append(_Panel(fig, (k / n, 0.0, 1.0 / n, top), group, cam, fps, frames, elev, azim, True))
    if title:
        fit_text(fig.text(0.5, 1.0 - 0.5 * (1.0 - top), title, ha="center", va="center", fontsize=14, color=_TEXT_COLOR),
                 0.96 * w_px)

    from crossloco.core.progress import progress

    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(out) as tmp:
        with writer.saving(fig, str(tmp), dpi):
            for i in progress(frames, desc=f"render {out.name}", unit="frame", quiet=quiet):
                for panel in panels:
                    panel.update(int(i), i / fps)
                writer.grab_frame()
    return out
