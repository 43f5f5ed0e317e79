"""The falls under the held-out push row against the push that came last before each: how soon after it, and from
which side of the base (falls.csv's since_push_s and push_heading_deg; directions are drawn uniformly, so a quarter
of the pushes come from each side). Over the three draws of each run in this folder. Run from the repository root:

    python docs/results/2026-12-24-push-row/push_falls.py > docs/results/2026-12-24-push-row/push_falls.md
"""

import csv
from pathlib import Path

HERE = Path(__file__).resolve().parent
RUNS = {"augment_push15 (Aliengo shipped)": ["augment_push15_s1", "augment_push15_s2"],
        "go2_all (Go2 shipped)": ["go2_all_s1", "go2_all_s2"]}
SIDES = (("forwards", -45, 45), ("to the left", 45, 135), ("to the right", -135, -45))  # the rest: backwards


def side(heading: float) -> str:
    return next((name for name, lo, hi in SIDES if lo <= heading < hi), "backwards")


def main() -> None:
    print("| method | run | falls (of 72) | within 0.5 s of a push | 0.5-1 s | later | push forwards | to the left "
          "| to the right | backwards | roll at the fall, median |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for method, runs in RUNS.items():
        for run in runs:
            falls = [r for s in range(3) for r in csv.DictReader(open(HERE / run / "push-1.0" / f"seed-{s}" / "falls.csv"))]
            since = [float(r["since_push_s"]) for r in falls]
            sides = [side(float(r["push_heading_deg"])) for r in falls]
            rolls = sorted(abs(float(r["roll_deg"])) for r in falls)
            cells = [sum(t <= 0.5 for t in since), sum(0.5 < t <= 1.0 for t in since), sum(t > 1.0 for t in since)]
            cells += [sides.count(name) for name in ("forwards", "to the left", "to the right", "backwards")]
            print(f"| {method} | {run} | {len(falls)} | " + " | ".join(map(str, cells)) + f" | {rolls[len(rolls) // 2]:.0f}° |")


if __name__ == "__main__":
    main()
