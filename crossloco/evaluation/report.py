"""The reports of an evaluation (:mod:`crossloco.evaluation.evaluate`): writing a run's figures as ``metrics.json``,
``metrics.md``, ``per_clip.csv``, ``falls.csv`` (:mod:`crossloco.evaluation.falls`) and ``poses.npz``, reading them back, and the console summary line.

``metrics.json`` holds :meth:`Evaluation.summary` and every :class:`EpisodeResult`; :func:`load_evaluation` also
reads the files of earlier versions (played-step ACR/RTR without a split, DIV over standardised features).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

from crossloco.config import LOCOMOTION_SPEED
from crossloco.core.io import atomic_output, write_text_atomic
from crossloco.core.words import count

from .evaluate import DIV_FEATURES, EpisodeResult, Evaluation, nan_if_none
from .falls import FALL_COLUMNS, PUSHED_S, RARE, summarize_falls
from .stats import BOOTSTRAP_RESAMPLES

__all__ = ["write_report", "falls_lines", "load_evaluation", "summary_line", "format_interval", "number_cell"]


def number_cell(x, spec: str = ".3f") -> str:
    """A number for a table; "–" where there is none."""
    return "–" if x is None or not math.isfinite(x) else format(x, spec)


_f = number_cell  # this module's tables are long lines of them


def format_interval(iv, spec: str = ".3f") -> str:
    return "–" if iv is None or not all(v is not None and math.isfinite(v) for v in iv) else f"[{iv[0]:{spec}}, {iv[1]:{spec}}]"


def summary_line(summary: dict) -> str:
    """The console line of one evaluation: the primary ACR / RTR, the played-step ones, DIV, and the splits."""
    s = summary
    line = (f"{s['method']}: ACR {_f(s['ACR'])}  RTR {_f(s['RTR'])} (falls counted; played steps only: ACR "
            f"{_f(s['ACR_played'])}, RTR {_f(s['RTR_played'])})  DIV {_f(s['DIV'], '.2f')} ± {_f(s['DIV_std'], '.2f')}  "
            f"upright {s['upright']:.0%}  completion {s['completion']:.0%}"
            + (f"  locomotion distance {loco:.0%}" if (loco := s.get("speed_ratio_locomotion")) is not None else ""))
    parts = [f"{name} ({count(p['episodes'], 'episode')}): ACR {_f(p['ACR'])}  RTR {_f(p['RTR'])}  DIV {_f(p['DIV'], '.2f')}  "
             f"upright {p['upright']:.0%}  completion {p['completion']:.0%}" for name, p in s.get("splits", {}).items()]
    return line + ("\n  " + "  |  ".join(parts) if parts else "")


def repeated_starts(episodes) -> tuple[int, list[str]]:
    """The episodes that start where an earlier one of the same clip did (a clip too short for several starts), and
    those clips: with the mean action such an episode replays the earlier one."""
    seen, repeated = set(), []
    for e in episodes:
        if e.start_key in seen:
            repeated.append(e.clip)
        seen.add(e.start_key)
    return len(repeated), list(dict.fromkeys(repeated))


def write_report(ev: Evaluation, out_dir: str | Path) -> dict:
    """``metrics.json``, ``metrics.md``, ``per_clip.csv``, ``falls.csv`` (its header alone when no episode fell) and,
    with poses, ``poses.npz`` in ``out_dir``, each written atomically. Every file is rewritten, or removed where this
    evaluation has none, so that a folder evaluated again holds nothing of the earlier run."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = ev.summary()
    write_text_atomic(out / "metrics.json", json.dumps({"summary": summary, "episodes": [
        asdict(e) | {"completion": e.completion, "acr": e.acr, "rtr": e.rtr} for e in ev.episodes]}, indent=2) + "\n")
    parts = {"all clips": summary, **summary["splits"]}
    repeats, short = repeated_starts(ev.episodes)
    rows = [("ACR", lambda p: f"{_f(p['ACR'])} {format_interval(p['ACR_bootstrap95'])}"),
            ("DIV", lambda p: f"{_f(p['DIV'], '.2f')} ± {_f(p['DIV_std'], '.2f')}"),
            ("DIV, windows", lambda p: f"{_f(p.get('DIV_windows'), '.2f')} ± {_f(p.get('DIV_windows_std'), '.2f')} "
                                       f"({count(p.get('div_windows', 0), 'window')})"),
            ("RTR", lambda p: f"{_f(p['RTR'])} {format_interval(p['RTR_bootstrap95'])}"),
            ("ACR, played steps", lambda p: _f(p["ACR_played"])), ("RTR, played steps", lambda p: _f(p["RTR_played"])),
            ("upright", lambda p: f"{p['upright']:.0%}"), ("completion", lambda p: f"{p['completion']:.0%}"),
            ("episodes", lambda p: str(p["episodes"])), ("steps played / planned", lambda p: f"{p['steps']} / {p['planned_steps']}")]
    lines = [
        f"# Evaluation: {ev.method}", "", f"Motions: {ev.source}; {count(summary['episodes'], 'episode')}, {summary['steps']} of "
        f"{summary['planned_steps']} planned steps played "
        f"({'deterministic policy' if ev.actions == 'mean' else 'actions ' + ev.actions + ', as in training'}).", "",
        *([f"{count(repeats, 'episode')} start where another of the same clip does ({', '.join(short)}: too short for "
           "several starts); they count in their clip's value, which the bootstrap intervals resample as one unit.",
           ""] if repeats else []),
        "ACR, RTR: means over the planned steps, the steps after a fall counting 0, with a 95% bootstrap interval "
        f"over clips ({BOOTSTRAP_RESAMPLES} resamples); \"played steps\": over the steps played only. DIV: "
        f"features in raw units ({DIV_FEATURES}), subset S_d = {ev.div_subset} (over all clips), "
        f"{ev.div_repeats} repetitions, mean ± s.d. DIV, windows: the same features over the steps of whole "
        f"{summary['div_window_steps']}-step windows of locomotion only (s̄_root at ≥ {LOCOMOTION_SPEED} m/s over the "
        f"window), {summary['div_window_pairs']} pairs from two independent subsets, as the authors' code computes it "
        "(crossloco/evaluation/diversity.py). Definitions: crossloco/evaluation/evaluate.py.", "",
        "| | " + " | ".join(parts) + " |", "|---|" + "---|" * len(parts),
        *[f"| {label} | " + " | ".join(cell(p) for p in parts.values()) + " |" for label, cell in rows], "",
        f"Over the played steps of all clips: torque {summary['torque_Nm']:.1f} N m, "
        f"{summary['limit_violations_per_s']:.3f} joint-limit violations / s. Torque is the mean over the played steps "
        "of ‖τ‖, the Euclidean norm of the applied joint torques over all the robot's joints (not a per-joint mean).", "",
        *([f"r_cpd = exp(-e_r2h) · exp(-e_cycle) (Eq. 8): mean factors {summary['r2h_factor']:.3f} and "
           f"{summary['cycle_factor']:.3f} over the evaluated steps.", ""] if "cycle_factor" in summary else []),
        (f"Locomotion (s̄_root at ≥ {LOCOMOTION_SPEED} m/s on average, {count(len(ev.locomotion()), 'episode')}): RTR "
         f"{summary['RTR_locomotion']:.3f}, and the base covers {summary['speed_ratio_locomotion']:.0%} of s̄_root's distance."
         if summary["speed_ratio_locomotion"] is not None else
         f"No locomotion episodes (s̄_root at ≥ {LOCOMOTION_SPEED} m/s on average)."), "",
        "| clip | split | start [s] | steps / planned | ACR | RTR | ACR, played | RTR, played | upright | torque ‖τ‖ [N m] | limits / s | speed / s̄_root [m/s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for e in ev.episodes:
        lines.append(f"| {e.clip} | {e.split} | {e.start_s:.1f} | {e.steps} / {e.planned_steps} | {e.acr:.3f} | {e.rtr:.3f} | "
                     f"{e.acr_played:.3f} | {e.rtr_played:.3f} | {'yes' if e.upright else 'no'} | {e.torque_nm:.1f} | "
                     f"{e.limit_violations_per_s:.3f} | {e.speed_mps:.2f} / {e.ref_speed_mps:.2f} |")
    if ev.falls:
        lines += ["", *falls_lines(ev.falls, len(ev.episodes))]
    write_text_atomic(out / "metrics.md", "\n".join(lines) + "\n")
    if not ev.poses:
        (out / "poses.npz").unlink(missing_ok=True)
    else:
        with atomic_output(out / "poses.npz") as tmp:
            with open(tmp, "wb") as f:
                # the DIV features and the root signals too, so that a new measure needs no new rollout
                extra = {k: np.concatenate(v) for k, v in (("features", ev.features), ("follow", ev.follow))
                         if len(v) == len(ev.poses)}
                np.savez_compressed(f, p_r=np.concatenate([p for p, _ in ev.poses]), p_h=np.concatenate([h for _, h in ev.poses]),
                                    lengths=np.array([len(p) for p, _ in ev.poses]), clips=np.array([e.clip for e in ev.episodes]),
                                    **extra)
    with atomic_output(out / "per_clip.csv") as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["clip", "split", "start_s", "steps", "planned_steps", "completion", "acr", "rtr", "acr_played",
                        "rtr_played", "upright", "torque_nm", "limit_violations_per_s", "speed_mps", "ref_speed_mps",
                        "pushes"])
            for e in ev.episodes:
                w.writerow([e.clip, e.split, e.start_s, e.steps, e.planned_steps, f"{e.completion:.4f}", f"{e.acr:.5f}",
                            f"{e.rtr:.5f}", f"{e.acr_played:.5f}", f"{e.rtr_played:.5f}", int(e.upright),
                            f"{e.torque_nm:.3f}", f"{e.limit_violations_per_s:.4f}", f"{e.speed_mps:.4f}",
                            f"{e.ref_speed_mps:.4f}", "" if e.pushes is None else e.pushes])
    with atomic_output(out / "falls.csv") as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=FALL_COLUMNS)
            w.writeheader()
            w.writerows({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()} for r in ev.falls)
    return summary


def falls_lines(rows: list[dict], episodes: int) -> list[str]:
    """metrics.md's paragraph on the falls (one row each in falls.csv): how many, what ended them, which colliders
    touched, and how many fell where the human left what the training clips cover."""
    s = summarize_falls(rows, episodes)
    fmt = lambda d: ", ".join(f"{k} {v}" for k, v in sorted(d.items(), key=lambda kv: -kv[1])) or "none"  # noqa: E731
    return [f"Falls: {s['falls']} of {count(episodes, 'episode')} (falls.csv: each one's cause, the robot's state as it "
            "fell and over the second before, and the human motion then). Causes: " + fmt(s["by_cause"]) +
            "; colliders on the ground: " + fmt(s["by_body"]) + "; " + _outside_line(s) + _push_line(s)]


def _push_line(s: dict) -> str:
    """How many falls followed a push closely (nothing where no episode was pushed)."""
    if s["after_push"] is None:
        return ""
    by_side = ", ".join(f"{side} {n}" for side, n in s["after_push_by_side"].items())
    return (f" {s['after_push']} of the falls came within {PUSHED_S:g} s of a push (falls.csv's since_push_s, "
            f"push_heading_deg); by the side the push kicked towards: {by_side}.")


def _outside_line(s: dict) -> str:
    """How many falls came where the human left the training range, or why that is unknown."""
    if s["outside_unknown"]:
        return (f"{s['outside_unknown']} against no known training range (every clip held out, and a policy file "
                "without its training ranges: give `--training-motions` the clips it trained on).")
    line = (f"{s['outside_training']} while the human's speed, turn rate or pelvis height left the range of every "
            "training clip")
    if s["rare_in_training"] is None:
        return line + ("; how rare their motion was in training is unknown (a policy file without the quantiles of its "
                       "training clips: give `--training-motions` the clips it trained on).")
    return (line + f"; {s['rare_in_training']} in motion that fewer than {RARE:.0%} of the training frames match "
            "(as fast, turning as fast, or the pelvis as low; falls.csv's train_share_*).")


def _episode_from_json(e: dict) -> EpisodeResult:
    """An episode of metrics.json; files written before the falls were counted have "acr"/"rtr" as the
    played-step means, and none has a split (all clips were training clips then)."""
    names = {f.name for f in fields(EpisodeResult)}
    e = dict(e)
    if "acr_played" not in e:
        e["acr_played"], e["rtr_played"] = e.pop("acr"), e.pop("rtr")
    return EpisodeResult(**{k: v for k, v in e.items() if k in names})


class EvaluationFileError(ValueError):
    """An evaluation folder's file that is not what :func:`write_report` writes; ``str()`` names the file."""


# the types an episode's fields are declared with (evaluate.py's annotations are strings): what a file must hold
_FIELD_TYPES = {"str": str, "float": (int, float), "int": int, "bool": (bool, int), "int | None": (int, type(None))}


def _typed(ep: EpisodeResult) -> EpisodeResult:
    for f in fields(EpisodeResult):
        v, kind = getattr(ep, f.name), _FIELD_TYPES.get(f.type, object)  # a type not listed here: not checked
        if not isinstance(v, kind) or (isinstance(v, bool) and f.type in ("float", "int")):
            raise TypeError(f"episode field {f.name!r} is {type(v).__name__}, not {f.type}")
    return ep


def load_evaluation(out_dir: str | Path) -> Evaluation:
    """An :class:`Evaluation` back from the folder :func:`write_report` wrote (episodes, DIV, poses). A
    metrics.json from before DIV was measured in raw units gets DIV NaN and keeps its number as
    ``DIV_standardised`` (a different quantity, see :mod:`crossloco.evaluation.evaluate`). A file that is not
    what write_report writes (not JSON, ``{}``, values of the wrong type, an object array in poses.npz):
    :class:`EvaluationFileError` naming it, one line."""
    out = Path(out_dir)
    try:
        return _read_evaluation(out)
    except EvaluationFileError:
        raise
    except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError) as exc:
        why = f"{type(exc).__name__}: {exc}" if isinstance(exc, (KeyError, AttributeError, IndexError)) else str(exc)
        raise EvaluationFileError(f"{out / 'metrics.json'}: not an evaluation's metrics.json ({why.splitlines()[0][:200]})") from None


def _read_poses(path: Path, episodes: int) -> tuple[list, list, list]:
    """poses.npz's per-episode arrays: (p_r, p_h) pairs, DIV features, root signals; EvaluationFileError unless
    they are numeric arrays of one row per step, cut into ``episodes`` parts."""
    import zipfile

    try:
        with np.load(path) as z:  # allow_pickle stays False: an object array is refused
            arrays = {k: z[k] for k in ("lengths", "p_r", "p_h", "features", "follow") if k in z}
        missing = [k for k in ("lengths", "p_r", "p_h") if k not in arrays]
        if missing:
            raise ValueError(f"no {', '.join(missing)}")
        lengths = arrays["lengths"]
        if lengths.ndim != 1 or len(lengths) != episodes or not np.issubdtype(lengths.dtype, np.integer) or (lengths < 0).any():
            raise ValueError(f"lengths must be one step count per episode ({episodes}), got {lengths.dtype} {lengths.shape}")
        for k, a in arrays.items():
            if k != "lengths" and (a.ndim != 2 or len(a) != lengths.sum() or not np.issubdtype(a.dtype, np.number)):
                raise ValueError(f"{k} must be a numeric array of {lengths.sum()} rows, got {a.dtype} {a.shape}")
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise EvaluationFileError(f"{path}: not an evaluation's poses.npz ({str(exc).splitlines()[0][:200]})") from None
    cuts = np.cumsum(lengths)[:-1]
    split = lambda k: np.split(arrays[k], cuts) if k in arrays else []  # noqa: E731
    return list(zip(split("p_r"), split("p_h"))), split("features"), split("follow")


def _read_evaluation(out: Path) -> Evaluation:
    data = json.loads((out / "metrics.json").read_text())
    summ = data["summary"]
    episodes = [_typed(_episode_from_json(e)) for e in data["episodes"]]
    if not (isinstance(summ["source"], str) and isinstance(summ["method"], str)
            and isinstance(summ["div_subset"], int) and isinstance(summ["div_repeats"], int)):
        raise TypeError("the summary's source and method must be strings, div_subset and div_repeats whole numbers")
    poses, features, follow = [], [], []
    if (out / "poses.npz").is_file():
        poses, features, follow = _read_poses(out / "poses.npz", len(episodes))
    totals = {k: float(summ[k]) for k in ("r2h_factor", "cycle_factor") if k in summ}
    if "div_features" in summ:
        div_mean, div_std = nan_if_none(summ["DIV"]), nan_if_none(summ["DIV_std"])
        div_by_split = {name: {"DIV": nan_if_none(p["DIV"]), "DIV_std": nan_if_none(p["DIV_std"]),
                               "div_subset": p["div_subset"]} for name, p in summ.get("splits", {}).items()}
    else:
        div_mean = div_std = float("nan")
        div_by_split = {}
        totals["DIV_standardised"] = summ["DIV"]
    return Evaluation(summ["source"], summ["method"], episodes, div_mean, div_std, summ["div_subset"],
                      summ["div_repeats"], totals=totals, poses=poses, actions=summ.get("actions", "mean"),
                      div_by_split=div_by_split, features=features, follow=follow)
