"""How far an unseen capture set's motion lies from what a policy trained on, frame by frame rather than by ranges.

    python docs/results/2026-12-21-unseen-lafan1/motion_gap.py TRAINING UNSEEN [ROBUSTNESS_FOLDER...]

TRAINING: the clips the shipped policies name (the 48 of `.gpu-work/ship`, docs/gpu.md; the policy's own training
split, 42, is kept); UNSEEN: the other set (here the 11 LaFAN1 clips). Prints, for each set, the share of frames
whose planar root speed, |yaw rate| or pelvis height passes a threshold, and the largest of each (the ranges that
falls.csv's outside_training judges by); then, for each ROBUSTNESS_FOLDER (a `crossloco robustness` output), the same
shares over the last second before each nominal fall, and each clip's upright count.
"""

import csv
import sys
from pathlib import Path

import numpy as np

from crossloco.evaluation.falls import UNKNOWN
from crossloco.learn.checkpoint import load_policy
from crossloco.motion.clips import find_clips, load_clips
from crossloco.motion.coverage import frame_motion

SPEED = (1.0, 2.0, 3.0)  # m/s
TURN = (100.0, 200.0, 300.0)  # deg/s
LOW = (0.7, 0.5)  # pelvis height below, m: crouching, crawling or lying


def shares(speed, turn, height) -> str:
    cells = [f"v>{t:g}: {np.mean(speed > t):6.1%}" for t in SPEED]
    cells += [f"|w|>{t:g}: {np.mean(turn > t):6.1%}" for t in TURN]
    cells += [f"h<{t:g}: {np.mean(height < t):6.1%}" for t in LOW]
    return "  ".join(cells)


def frames(clip, lo=0, hi=None):
    speed, yaw, height = (x[lo:hi] for x in frame_motion(clip))
    return speed, np.degrees(np.abs(yaw)), height


cfg, _, _ = load_policy("data/checkpoints/crossloco_aliengo.pt")
train = [c for c in load_clips(find_clips(Path(sys.argv[1]))) if c.name in set(cfg.motion.train_clips)]
unseen = load_clips(find_clips(Path(sys.argv[2])))
by_name = {c.name: c for c in unseen}
print("share of frames past each threshold (speed: planar root speed; |w|: yaw rate; h: pelvis height)")
for label, clips in ((f"training ({len(train)} clips)", train), (f"unseen ({len(unseen)} clips)", unseen)):
    v, w, h = (np.concatenate(x) for x in zip(*(frames(c) for c in clips)))
    seconds = len(v) / clips[0].rate_hz
    print(f"  {label:22s} {seconds:6.0f} s  {shares(v, w, h)}")
    print(f"  {'':22s} largest: speed {v.max():.2f} m/s, |w| {w.max():.0f} deg/s, pelvis height {h.min():.2f}-{h.max():.2f} m")

for folder in map(Path, sys.argv[3:]):
    rows = list(csv.DictReader(open(folder / "nominal" / "falls.csv")))
    per_clip = list(csv.DictReader(open(folder / "nominal" / "per_clip.csv")))
    rate = unseen[0].rate_hz
    last = [frames(by_name[r["clip"]], max(0, round(float(r["clip_time_s"]) * rate) - int(rate)),
                   round(float(r["clip_time_s"]) * rate) + 1) for r in rows]
    v, w, h = (np.concatenate(x) for x in zip(*last))
    outside = sum(r["outside_training"] not in ("", UNKNOWN) for r in rows)
    posed = sum(r["pose_dims_outside"] not in ("", UNKNOWN, "0") for r in rows)
    early = sum(float(r["fall_s"]) < 3.0 for r in rows)
    print(f"\n{folder.name}: {len(rows)} nominal falls; {outside} outside the training ranges of speed, turn rate or "
          f"pelvis height, {posed} with a p_h dimension outside its training range; {early} within 3 s of the "
          f"episode's start")
    print(f"  last second before the falls  {shares(v, w, h)}")
    ups = {}
    for r in per_clip:
        up = ups.setdefault(r["clip"], [0, 0])
        up[0] += int(r["upright"])
        up[1] += 1
    print("  upright per clip: " + ", ".join(f"{c} {u}/{n}" for c, (u, n) in sorted(ups.items())))
