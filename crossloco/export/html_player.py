"""A recorded rollout (:class:`crossloco.export.rollout.Recording`) as one self-contained HTML page that plays it.

The page is written from the same :class:`~crossloco.export.rollout.Recording` as the USD stage
(:mod:`crossloco.export.usd`), so the two can never disagree. It needs no network when viewed: the template,
script and style under ``crossloco/export/player/`` are inlined, and the data go in one JSON object,
``<script type="application/json" id="crossloco-data">``, which :func:`read_page_data` parses back. The
script draws the robot from the asset's primitive colliders (box / sphere / cylinder, coloured per leg) with
plain WebGL (why not a library: ``docs/player.md``), the human skeleton beside it (by default at the robot's
scale, ``clip_scale``, so it stays beside the robot as s̄_root does; a switch shows it life-size), s̄_root
(where the robot is asked to be) and a ground grid, plus plots of r_cpd, r_root and the planar speeds, and the
episode's metrics.

Arrays in the JSON are ``{"dtype": "float32", "shape": [...], "base64": "..."}``, little-endian float32
(:func:`encode_array`, :func:`decode_array`): a 10 s clip takes ~0.5 MB. Per frame ``k`` (as in the
Recording): ``body_pos`` (T, B, 3) and ``body_quat`` (T, B, 4, xyzw) relative to the env origin,
``human_pos`` (T, J, 3) (drawn scaled by ``human_scale`` or not, then shifted by ``human_offset``),
``rewards`` (T, 5) (``REWARD_TERMS``), ``root_ref`` (T, 4) s̄_root ``[x, y, vx, vy]`` when known, ``speed``
(T,) the base's planar speed and ``ref_speed`` (T,) s̄_root's.
"""

from __future__ import annotations

import base64
import html
import json
import re
from importlib.resources import files
from pathlib import Path

import numpy as np

from crossloco.core.io import write_text_atomic

from .rollout import REWARD_TERMS, Recording, record

__all__ = ["write_html", "rollout_page", "page_html", "page_data", "read_page_data", "decode_array", "encode_array",
           "collider_shapes", "root_reference", "planned_steps", "episode_metrics", "write_index", "DATA_ID"]

DATA_ID = "crossloco-data"
SCHEMA = 1
# per leg, by body-name prefix; the human is drawn in matplotlib's tab:blue, as in the GIF and the USD stage
LEG_COLORS = {"FR": "#d62728", "FL": "#ff7f0e", "RR": "#9467bd", "RL": "#2ca02c"}
TRUNK_COLOR = "#5b6470"
HUMAN_COLOR = "#1f77b4"
_PLACEHOLDER = re.compile(r"\{\{(\w+)\}\}")


# ---------------------------------------------------------------------------------------------------- arrays
def encode_array(a) -> dict:
    """``a`` as little-endian float32, base64: compact and exact for what the page draws (float32 on the GPU)."""
    a = np.ascontiguousarray(np.asarray(a, dtype="<f4"))
    return {"dtype": "float32", "shape": list(a.shape), "base64": base64.b64encode(a.tobytes()).decode("ascii")}


def decode_array(spec: dict) -> np.ndarray:
    """The inverse of :func:`encode_array`."""
    if spec.get("dtype") != "float32":
        raise ValueError(f"unsupported dtype {spec.get('dtype')!r}")
    return np.frombuffer(base64.b64decode(spec["base64"]), dtype="<f4").reshape(spec["shape"])


# ---------------------------------------------------------------------------------------------------- the robot
def _leg_color(body: str) -> str:
    return LEG_COLORS.get(body.split("_", 1)[0], TRUNK_COLOR)


def _unit_axis(axis: str) -> np.ndarray:
    """(3, 3) mapping the unit cylinder's +z onto ``axis`` (a right-handed permutation)."""
    return {"Z": np.eye(3), "X": np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]]),
            "Y": np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])}[axis]


def collider_shapes(body_names, asset_path: str | Path | None = None) -> list[dict]:
    """The asset's primitive colliders, each ``{"body", "name", "shape", "color", "matrix"}``: ``shape`` one of
    box (unit cube, -0.5 .. 0.5), sphere (unit radius), cylinder (unit radius and height, centred, along z);
    ``matrix`` (16, column-major, column vectors) takes that unit shape into its body's frame (the collider's
    local transform times its size). Capsules come as a cylinder and two spheres. ``body`` indexes
    ``body_names``; bodies the asset lacks raise ``ValueError``."""
    from pxr import Usd, UsdGeom

    from crossloco.robot.embodiment import default_asset

    asset = Path(asset_path) if asset_path is not None else default_asset()
    stage = Usd.Stage.Open(str(asset))
    if stage is None:
        raise FileNotFoundError(f"{asset}: cannot open the robot asset")
    root = stage.GetDefaultPrim()
    shapes = []
    for b, body in enumerate(body_names):
        prim = root.GetChild(body) if root else None
        if not prim:
            raise ValueError(f"{asset}: no body prim {body!r}")
        for child in prim.GetChildren():
            local = np.array(UsdGeom.Xformable(child).GetLocalTransformation(), dtype=np.float64).T  # column vectors
            pieces = []  # (shape, 4x4 unit -> collider frame)
            if child.IsA(UsdGeom.Cube):
                a = float(child.GetAttribute("size").Get())
                pieces.append(("box", np.diag([a, a, a, 1.0])))
            elif child.IsA(UsdGeom.Sphere):
                r = float(child.GetAttribute("radius").Get())
                pieces.append(("sphere", np.diag([r, r, r, 1.0])))
            elif child.IsA(UsdGeom.Cylinder) or child.IsA(UsdGeom.Capsule):
                r, h = float(child.GetAttribute("radius").Get()), float(child.GetAttribute("height").Get())
                P = np.eye(4)
                P[:3, :3] = _unit_axis(str(child.GetAttribute("axis").Get() or "Z"))
                pieces.append(("cylinder", P @ np.diag([r, r, h, 1.0])))
                if child.IsA(UsdGeom.Capsule):
                    for end in (-0.5, 0.5):
                        S = np.diag([r, r, r, 1.0])
                        S[2, 3] = end * h
                        pieces.append(("sphere", P @ S))
            for shape, unit in pieces:
                shapes.append({"body": b, "name": child.GetName(), "shape": shape, "color": _leg_color(body),
                               "matrix": [round(float(v), 7) for v in (local @ unit).T.reshape(-1)]})
    return shapes


# ---------------------------------------------------------------------------------------------------- the episode
def root_reference(task, rec: Recording) -> np.ndarray:
    """(T, 4) s̄_root ``[x, y, vx, vy]`` at each frame of ``rec`` (a rollout from the clip's first frame on
    ``task``): what the env's ``root_reference`` held for that step, by :func:`crossloco.motion.human.reference_root`
    (the NumPy reference of the motion kernel's ``reference_frame``), anchored at the clip's first frame."""
    from crossloco.motion.human import reference_root

    motion = task.motion
    c = motion.names.index(rec.clip)
    traj = motion.clips[c].trajectory(motion.cfg.root_smoothing_s).astype(np.float64)
    frames = rec.clip_frames if rec.clip_frames is not None else np.arange(1, rec.num_frames + 1)
    scale = float(motion.clip_scale_np[c])
    return np.array([reference_root(traj, int(f), 0, scale)[:4] for f in np.minimum(frames, len(traj) - 1)]).reshape(-1, 4)


def planned_steps(task, clip: str, seconds: float | None = None) -> int:
    """The steps an episode on ``clip`` from its first frame plays unless it falls (to the clip's end or the
    episode length), cut to ``seconds``: the denominator of ACR and RTR, as in :mod:`crossloco.evaluation.evaluate`."""
    motion = task.motion
    c = motion.names.index(clip)
    steps = int(np.clip(motion.clip_len_np[c] - 1, 1, task.cfg.env.max_episode_steps))
    if seconds is not None:
        steps = min(steps, max(1, int(round(seconds * float(motion.cfg.rate_hz)))))
    return steps


def _planar_speed(xy: np.ndarray, fps: float) -> np.ndarray:
    """(T,) |d xy / dt| by finite differences (one-sided at the ends), m/s."""
    if len(xy) < 2:
        return np.zeros(len(xy))
    return np.linalg.norm(np.gradient(xy, axis=0), axis=1) * fps


def episode_metrics(rec: Recording, planned: int | None = None, ref_speed: np.ndarray | None = None) -> dict:
    """The episode's figures, defined as :mod:`crossloco.evaluation.evaluate` defines them per episode: the played steps
    are the frames plus the step that ended the episode (its rewards are ``terminal_rewards``), ACR / RTR sum
    r_cpd / r_root over the played steps and divide by the ``planned`` ones (None: the played ones). The
    base's speed comes from the trunk's positions (finite differences), not the observed velocity."""
    cpd, root = REWARD_TERMS.index("r_cpd"), REWARD_TERMS.index("r_root")
    last = np.asarray(rec.terminal_rewards, dtype=np.float64)
    ended = bool(np.isfinite(last).all())
    rows = np.vstack([rec.rewards, last[None]]) if ended else rec.rewards
    played = len(rows)
    planned = max(int(planned if planned is not None else played), played, 1)
    sums = rows.sum(axis=0) if played else np.zeros(len(REWARD_TERMS))

    def num(x):
        return None if x is None or not np.isfinite(x) else round(float(x), 6)

    speed = _planar_speed(rec.body_pos[:, 0, :2], rec.fps)
    return {
        "frames": rec.num_frames, "duration_s": num(rec.duration), "played_steps": played, "planned_steps": planned,
        "termination": rec.termination, "upright": rec.termination not in ("fall", "nonfinite", "overflow"),
        "completion": num(played / planned),
        "ACR": num(sums[cpd] / planned), "RTR": num(sums[root] / planned),
        "ACR_played": num(sums[cpd] / played) if played else None,
        "RTR_played": num(sums[root] / played) if played else None,
        "mean_reward": num(sums[0] / played) if played else None,
        "speed_mps": num(speed.mean()) if len(speed) else None,
        "ref_speed_mps": num(np.mean(ref_speed)) if ref_speed is not None and len(ref_speed) else None,
    }  # fmt: skip


# ---------------------------------------------------------------------------------------------------- the page
def page_data(rec: Recording, policy: str = "", reference: np.ndarray | None = None, planned: int | None = None,
              shapes: list[dict] | None = None, human_offset=(0.0, 1.0, 0.0), asset_path: str | Path | None = None,
              index_href: str | None = None) -> dict:
    """The JSON object the page plays (module docstring). ``reference``: :func:`root_reference` (None: no
    s̄_root marker and no s̄_root speed); ``planned``: :func:`planned_steps`; ``shapes``: :func:`collider_shapes`
    (None: read from ``asset_path`` / the default asset); ``index_href``: a link back to a batch's index."""
    if rec.num_frames < 1:
        raise ValueError(f"recording of {rec.clip!r} has no frames (terminated: {rec.termination})")
    shapes = shapes if shapes is not None else collider_shapes(rec.body_names, asset_path)
    arrays = {"body_pos": rec.body_pos, "body_quat": rec.body_quat, "human_pos": rec.human_pos, "rewards": rec.rewards,
              "speed": _planar_speed(rec.body_pos[:, 0, :2], rec.fps)}
    ref_speed = None
    if reference is not None:
        reference = np.asarray(reference, dtype=np.float64)
        if reference.shape != (rec.num_frames, 4):
            raise ValueError(f"reference must be ({rec.num_frames}, 4), got {reference.shape}")
        ref_speed = np.linalg.norm(reference[:, 2:4], axis=1)
        arrays.update(root_ref=reference, ref_speed=ref_speed)
    return {
        "schema": SCHEMA, "clip": rec.clip, "policy": str(policy), "fps": float(rec.fps), "frames": rec.num_frames,
        "termination": rec.termination, "body_names": list(rec.body_names), "human_names": list(rec.human_names),
        "human_parents": [int(p) for p in rec.human_parents], "human_offset": [float(v) for v in human_offset],
        "human_scale": float(rec.meta.get("clip_scale", 1.0)),
        "human_color": HUMAN_COLOR, "leg_colors": LEG_COLORS, "trunk_color": TRUNK_COLOR,
        "reward_terms": list(REWARD_TERMS), "shapes": shapes,
        "metrics": episode_metrics(rec, planned, ref_speed), "index_href": index_href,
        "meta": {k: v for k, v in rec.meta.items() if isinstance(v, (str, int, float, bool))},
        "arrays": {k: encode_array(v) for k, v in arrays.items()},
    }  # fmt: skip


def rollout_page(task, policy, mappers, clip: str, seconds: float | None = None, noise=None, source: str = "",
                 human_offset=(0.0, 1.0, 0.0), index_href: str | None = None, quiet: bool = True):
    """Roll ``policy`` out on ``clip`` of ``task`` (:func:`crossloco.export.rollout.record`; mean action unless a
    ``noise`` generator is given) and build its page's data (:func:`page_data`, with s̄_root, the planned steps and
    the robot's own colliders; ``source``: the policy's name on the page). Returns ``(recording, data)``, data None
    when the robot terminated on the first step (nothing to play)."""
    rec = record(task, policy, mappers, clip, seconds, noise, quiet=quiet)
    if rec.num_frames == 0:
        return rec, None
    shapes = collider_shapes(rec.body_names, task.env.robot.asset())
    return rec, page_data(rec, str(source), reference=root_reference(task, rec), planned=planned_steps(task, clip, seconds),
                          shapes=shapes, human_offset=human_offset, index_href=index_href)


def _asset_text(name: str) -> str:
    return files("crossloco.export").joinpath("player", name).read_text(encoding="utf-8")


def _fill(template: str, parts: dict[str, str]) -> str:
    """Replace each ``{{name}}`` of ``template`` in one pass (a value is never scanned for placeholders)."""
    return _PLACEHOLDER.sub(lambda m: parts[m.group(1)], template)


def _head(title: str, generator: str, style: str) -> str:
    """The ``<!DOCTYPE>`` and ``<head>`` every page of the player shares (``player/head.html``)."""
    return _fill(_asset_text("head.html"), {"title": html.escape(title), "generator": generator, "style": style})


def _json_for_script(obj) -> str:
    """JSON that cannot end its ``<script>`` element early (``</`` and ``<!--`` escaped, still valid JSON)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("</", "<\\/").replace("<!--", "<\\u0021--")


def page_html(data: dict) -> str:
    """The whole page for :func:`page_data`'s ``data``: template, style, script and data inlined."""
    script, style = _asset_text("player.js"), _asset_text("player.css")
    if "</script" in script.lower() or "</style" in style.lower():
        raise ValueError("player.js / player.css must not contain a closing </script> or </style> tag")
    title = f"{data['clip']} · {Path(data['policy']).name or 'policy'} · CrossLoco player"
    return _fill(_asset_text("player.html"), {"head": _head(title, "crossloco export html", style), "script": script,
                                              "data_id": DATA_ID, "data": _json_for_script(data)})


def write_html(rec: Recording, out_path: str | Path, policy: str = "", **kwargs) -> Path:
    """Write ``rec`` as a self-contained player page at ``out_path`` (atomically); ``kwargs`` go to
    :func:`page_data`. Returns ``Path(out_path)``."""
    return write_text_atomic(out_path, page_html(page_data(rec, policy, **kwargs)))


def read_page_data(text: str) -> dict:
    """The data object embedded in a page written by :func:`page_html` (``ValueError`` if there is none)."""
    m = re.search(rf'<script type="application/json" id="{DATA_ID}">(.*?)</script>', text, flags=re.DOTALL)
    if m is None:
        raise ValueError("no crossloco player data in this page")
    return json.loads(m.group(1))


def page_href(file_name: str) -> str:
    """The link to a page beside the index: URL-encoded behind ``./``, so that a clip named ``javascript:alert(1)`` or
    ``a?b#c`` links to its file, never runs as a URL scheme nor loses its query or fragment."""
    from urllib.parse import quote

    return "./" + quote(file_name, safe="")


def write_index(entries: list[dict], out_path: str | Path, policy: str = "") -> Path:
    """A batch's ``index.html``: one row per clip page. ``entries``: ``{"clip", "href", "metrics"}`` (metrics as
    :func:`episode_metrics` gives them) or ``{"clip", "error"}`` for a clip that gave no page."""
    def cell(v, spec=".3f"):
        return "–" if v is None else (format(v, spec) if isinstance(v, float) else html.escape(str(v)))

    rows = []
    for e in entries:
        name = html.escape(e["clip"])
        if "href" not in e:
            error = html.escape(e.get("error", ""))
            rows.append(f'<tr class="missing"><td>{name}</td><td colspan="6">{error}</td></tr>')
            continue
        m = e["metrics"]
        end = html.escape(m["termination"])
        rows.append(f'<tr class="end-{end}"><td><a href="{html.escape(page_href(e["href"]))}">{name}</a></td>'
                    f'<td>{m["frames"]}</td><td>{cell(m["duration_s"], ".2f")}</td><td class="end">{end}</td>'
                    f'<td>{cell(m["ACR"])}</td><td>{cell(m["RTR"])}</td><td>{cell(m["completion"], ".0%")}</td></tr>')
    title = f"CrossLoco player · {Path(policy).name or 'policy'}"
    head = _head(title, "crossloco export html --batch", _asset_text("player.css"))
    page = _fill(_asset_text("index.html"), {"head": head, "policy": html.escape(str(policy)), "rows": "\n".join(rows)})
    return write_text_atomic(out_path, page)
