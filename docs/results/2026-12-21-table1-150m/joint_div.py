"""Where DIV's gap between the methods lies: DIV (crossloco.evaluation.evaluate.diversity, the same subsets and
draws as eval's) of the joint angles alone, p_r[5:17], per split, beside eval's DIV of Psi = (root velocity, joint
angles).

    python docs/results/2026-12-21-table1-150m/joint_div.py EVAL_FOLDER...

Each EVAL_FOLDER is a `crossloco eval` output with its poses.npz (played steps of every episode, in per_clip.csv's
order). The poses hold the mocap's human poses too, so they stay off the repository (docs/gpu.md).
"""

import csv
import json
import sys
from pathlib import Path

import numpy as np

from crossloco.evaluation.evaluate import diversity
from crossloco.sim.layout import S_R_JOINT_POS

SPLITS = ("train", "held-out")


def joint_div(folder: Path, subsets: dict[str, int]) -> dict[str, float]:
    poses = np.load(folder / "poses.npz")
    lengths = poses["lengths"]
    splits = [row["split"] for row in csv.DictReader(open(folder / "per_clip.csv"))]
    if len(splits) != len(lengths):
        raise SystemExit(f"{folder}: {len(splits)} episodes in per_clip.csv, {len(lengths)} in poses.npz")
    starts = np.concatenate([[0], np.cumsum(lengths)])
    out = {}
    for split in SPLITS:
        rows = np.concatenate([np.arange(starts[i], starts[i + 1]) for i, s in enumerate(splits) if s == split])
        out[split] = diversity(poses["p_r"][rows, S_R_JOINT_POS], subset=subsets[split])[0]
    return out


def main(folders: list[str]) -> None:
    print("| eval folder | DIV train | joints only, train | DIV held-out | joints only, held-out |")
    print("|---|---|---|---|---|")
    for f in map(Path, folders):
        reported = json.loads((f / "metrics.json").read_text())["summary"]["splits"]
        joints = joint_div(f, {s: reported[s]["div_subset"] for s in SPLITS})
        print(f"| {f.name} | " + " | ".join(f"{reported[s]['DIV']:.3f} | {joints[s]:.3f}" for s in SPLITS) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
