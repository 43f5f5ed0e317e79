"""How much fast turning the shipped Aliengo's training clips hold, as recorded and with the augmentation of
crossloco/motion/augment.py (mirror images, speed-scaled copies).

    python docs/results/2026-12-17-augment/coverage.py MOTIONS [EXTRA]

MOTIONS: the 48 clips the shipped policy file names (CMU, Bandai Namco, data/synthetic; docs/gpu.md). The training
split is the policy's own (42 clips). Prints, per variant, the training seconds and the share of training frames
whose yaw rate exceeds 200, 291 and 467 deg/s (the falls of docs/results/2026-12-16-falls), to the left and to the
right, and the same as seconds of motion. EXTRA: a folder of clips added to the training clips as they are (e.g. the
synthetic spins, `crossloco data synth --set spins --out EXTRA`): the variants then start from both.
"""

import sys
from pathlib import Path

import numpy as np

from crossloco.learn.checkpoint import load_policy
from crossloco.motion.augment import augment
from crossloco.motion.clips import find_clips, load_clips

motions = Path(sys.argv[1])
cfg, _, _ = load_policy("data/checkpoints/crossloco_aliengo.pt")
train = [c for c in load_clips(find_clips(motions)) if c.name in set(cfg.motion.train_clips)]
if len(sys.argv) > 2:
    extra = load_clips(find_clips(Path(sys.argv[2])))
    print(f"+ {len(extra)} clips of {sys.argv[2]}: {', '.join(c.name for c in extra)}")
    train += extra
variants = {"as recorded": augment(train), "mirror": augment(train, mirror=True),
            "speeds 0.8, 1.25": augment(train, speeds=(0.8, 1.25)),
            "mirror + speeds 0.8, 1.25": augment(train, mirror=True, speeds=(0.8, 1.25)),
            "mirror + speeds 0.8, 1.25, 1.5": augment(train, mirror=True, speeds=(0.8, 1.25, 1.5))}
print(f"{len(train)} training clips; yaw rate > 0 turns left")
print(f"{'variant':32s} {'clips':>5s} {'seconds':>8s}  " + "  ".join(f"{'>' + str(t) + ' L / R':>18s}" for t in (200, 291, 467)))
for name, clips in variants.items():
    yaw = np.concatenate([np.degrees(c.root_angvel[:, 2]) for c in clips])
    rate = clips[0].rate_hz
    cells = []
    for t in (200, 291, 467):
        left, right = np.mean(yaw > t), np.mean(yaw < -t)
        cells.append(f"{left:6.2%} / {right:6.2%} ({(np.sum(yaw > t) + np.sum(yaw < -t)) / rate:4.0f} s)")
    print(f"{name:32s} {len(clips):5d} {len(yaw) / rate:8.0f}  " + "  ".join(cells))

# the episode starts: the share that begin within 2 s before a turn faster than 200 deg/s, with fast_turn_boost b
from crossloco.config import MotionConfig  # noqa: E402
from crossloco.sim.motion_library import fast_turn_ahead, start_weights  # noqa: E402

print("\nshare of episode starts within 2 s before a turn > 200 deg/s (MotionConfig.fast_turn_boost b)")
for name in ("as recorded", "mirror + speeds 0.8, 1.25"):
    clips = variants[name]
    near = np.concatenate([fast_turn_ahead(c, 200.0, 2.0) for c in clips])
    cells = [f"b={b:g}: {start_weights(clips, MotionConfig(fast_turn_boost=b))[near].sum():.1%}" for b in (0, 3, 10)]
    print(f"  {name:30s} " + "  ".join(cells))
