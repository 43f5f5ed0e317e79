"""Where the shipped Aliengo policy's falls sit in the human motion it trained on.

    python tools/analysis/falls/analyse.py EVAL_FOLDER MOTIONS

EVAL_FOLDER: `crossloco eval data/checkpoints/crossloco_aliengo.pt --motions MOTIONS --out EVAL_FOLDER` (falls.csv);
MOTIONS: the 48 clips the policy file names (CMU, Bandai Namco, data/synthetic; docs/gpu.md, motions_ship). Prints,
for each fall, the share of training frames whose |yaw rate| and planar speed exceed the human's in the second before
the fall, and the share of training frames turning faster than 200 deg/s, per clip.
"""

import csv
import sys
from pathlib import Path

import numpy as np

from crossloco.learn.checkpoint import load_policy
from crossloco.motion.clips import find_clips, load_clips

folder, motions = Path(sys.argv[1]), Path(sys.argv[2])
cfg, _, _ = load_policy("data/checkpoints/crossloco_aliengo.pt")
train_names = set(cfg.motion.train_clips)
clips = load_clips(find_clips(motions))
train = [c for c in clips if c.name in train_names]
turn = np.concatenate([np.degrees(np.abs(c.root_angvel[:, 2])) for c in train])
speed = np.concatenate([np.linalg.norm(c.root_vel[:, :2], axis=1) for c in train])
print(f"{len(train)} training clips, {len(turn)} frames; |yaw rate| p50 {np.percentile(turn, 50):.0f}, p99 "
      f"{np.percentile(turn, 99):.0f}, max {turn.max():.0f} deg/s; frames above 200 deg/s: {np.mean(turn > 200):.2%}")
for c in train:
    t = np.degrees(np.abs(c.root_angvel[:, 2]))
    if (t > 200).any():
        print(f"  {c.name}: {np.mean(t > 200):.1%} of its {len(t)} frames above 200 deg/s")
with open(folder / "falls.csv", newline="") as f:
    for r in csv.DictReader(f):
        tmax, smax = float(r["human_turn_max_dps"]), float(r["human_speed_max_mps"])
        print(f"{r['clip']} ({r['split']}) at {float(r['clip_time_s']):.2f} s: {r['cause']} ({r['bodies']}), heading error "
              f"{float(r['heading_error_deg']):.0f} deg; human |yaw rate| up to {tmax:.0f} deg/s (exceeded by "
              f"{np.mean(turn > tmax):.2%} of training frames), speed up to {smax:.2f} m/s (exceeded by "
              f"{np.mean(speed > smax):.1%})")
