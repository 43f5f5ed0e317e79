"""Tables of counterfactual/: per clip, the locomotion distance (sum speed x steps / sum ref speed x steps over the
episodes with ref speed >= 0.2 m/s) and the upright count, per condition, from the committed per_clip.csv files.
    python tools/analysis/why_aliengo/counterfactual_table.py > docs/results/2026-12-25-why-aliengo/counterfactual.md
"""

import csv
import json
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parents[3] / "docs/results/2026-12-25-why-aliengo" / "counterfactual"
ORDER = ("dr-nominal", "effort-1.2", "effort-0.8", "kd-0.8", "kp-1.2", "kp-0.8", "kp-1.2-kd-0.8")


def per_clip(folder):
    per = defaultdict(list)
    with open(folder / "per_clip.csv") as f:
        for r in csv.DictReader(f):
            per[r["clip"].rsplit("/", 1)[-1]].append(r)
    return per


def ratio(rows):
    loco = [r for r in rows if float(r["ref_speed_mps"]) >= 0.2]
    ref = sum(float(r["ref_speed_mps"]) * int(r["steps"]) for r in loco)
    return sum(float(r["speed_mps"]) * int(r["steps"]) for r in loco) / ref if ref > 0 else None


for robot in ("aliengo", "go2"):
    for where in ("synthetic", "heldout-real"):
        conds = [c for c in ORDER if (HERE / robot / where / c).is_dir()]
        data = {c: per_clip(HERE / robot / where / c) for c in conds}
        print(f"### {robot}, {where} clips: locomotion distance (upright episodes of 2)\n")
        print("| clip | " + " | ".join(conds) + " |")
        print("|---|" + "---|" * len(conds))
        for clip in data[conds[0]]:
            cells = []
            for c in conds:
                rows = data[c][clip]
                x = ratio(rows)
                up = sum(int(r["upright"]) for r in rows)
                cells.append(("-" if x is None else f"{100 * x:.0f}%") + f" ({up}/{len(rows)})")
            print(f"| {clip} | " + " | ".join(cells) + " |")
        summ = {c: json.load(open(HERE / robot / where / c / "metrics.json"))["summary"] for c in conds}
        print("| **all (metrics.json: speed_ratio_locomotion, upright)** | " + " | ".join(
            f"**{100 * summ[c]['speed_ratio_locomotion']:.0f}%** ({100 * summ[c]['upright']:.0f}%)" for c in conds) + " |")
        print("| mean torque norm [N m] (metrics.json torque_Nm) | " + " | ".join(f"{summ[c]['torque_Nm']:.1f}" for c in conds) + " |")
        print()
