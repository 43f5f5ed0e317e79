"""Per-clip locomotion distance from the committed per_clip.csv files: the base's distance over the human's scaled
distance, sum(speed_mps x steps) / sum(ref_speed_mps x steps) over a clip's episodes with ref_speed_mps >= 0.2
(the evaluator's rule, crossloco/evaluation/evaluate.py). Run from the repository root:
    python tools/analysis/why_aliengo/distance.py > docs/results/2026-12-25-why-aliengo/distance.md
"""

import csv
import json
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parents[3] / "docs/results/2026-12-25-why-aliengo"
SETS = (("synthetic", "aliengo-synthetic", "go2-synthetic"), ("held-out real", "aliengo-heldout-real", "go2-heldout-real"))


def read(folder):
    per = defaultdict(list)
    with open(HERE / "eval" / folder / "per_clip.csv") as f:
        for r in csv.DictReader(f):
            per[r["clip"].rsplit("/", 1)[-1]].append(r)
    return per


def ratio(rows, threshold=0.2):
    loco = [r for r in rows if float(r["ref_speed_mps"]) >= threshold]
    ref = sum(float(r["ref_speed_mps"]) * int(r["steps"]) for r in loco)
    base = sum(float(r["speed_mps"]) * int(r["steps"]) for r in loco)
    return (base / ref if ref > 0 else None), len(loco), len(rows)


def fmt(x):
    return "-" if x is None else f"{100 * x:.0f}%"


for title, fa, fg in SETS:
    a, g = read(fa), read(fg)
    print(f"### {title} clips (eval/{fa}, eval/{fg})\n")
    print("| clip | split | Aliengo speed / ref speed per episode [m/s] | Aliengo distance | Go2 speed / ref speed per episode [m/s] | Go2 distance | distance, every episode: Aliengo / Go2 | Aliengo upright | Go2 upright |")
    print("|---|---|---|---|---|---|---|---|---|")
    all_a, all_g = [], []
    for clip in a:
        ra, rg = a[clip], g[clip]
        all_a += ra
        all_g += rg
        sp = lambda rows: ", ".join(f"{float(r['speed_mps']):.2f}/{float(r['ref_speed_mps']):.2f}" for r in rows)  # noqa: E731
        up = lambda rows: f"{sum(int(r['upright']) for r in rows)}/{len(rows)}"  # noqa: E731
        print(f"| {clip} | {ra[0]['split']} | {sp(ra)} | {fmt(ratio(ra)[0])} | {sp(rg)} | {fmt(ratio(rg)[0])} | {fmt(ratio(ra, 0.0)[0])} / {fmt(ratio(rg, 0.0)[0])} | {up(ra)} | {up(rg)} |")
    ma = json.load(open(HERE / "eval" / fa / "metrics.json"))["summary"]["speed_ratio_locomotion"]
    mg = json.load(open(HERE / "eval" / fg / "metrics.json"))["summary"]["speed_ratio_locomotion"]
    print(f"| **all locomotion episodes** | | | **{fmt(ratio(all_a)[0])}** (metrics.json {fmt(ma)}) | | **{fmt(ratio(all_g)[0])}** (metrics.json {fmt(mg)}) | {fmt(ratio(all_a, 0.0)[0])} / {fmt(ratio(all_g, 0.0)[0])} | | |")
    print()
print("'every episode': the same ratio over all of a clip's episodes, whatever their reference speed. The Go2's\n"
      "reference speeds are 0.32/0.42 = 0.76 of the Aliengo's on the same clip and start (root scale = base height / hip\n"
      "height), so an episode can pass the 0.2 m/s rule for one robot and not the other (05_20).\n")
print("'-': no episode of the clip has a reference speed >= 0.2 m/s (not a locomotion clip).")
