"""The falls under 1 m/s pushes every 2 s against the push that came last before each: how soon after it, and to
which side of the base it kicked (falls.csv's since_push_s and push_heading_deg; directions are drawn uniformly, so
a quarter of the kicks go to each side). On the held-out clips over the three draws of each run in this folder, and
on the unseen LaFAN1 clips (one draw, `unseen-lafan1/`), where the nominal run's falls say how many the motion alone
causes. Run from the repository root:

    python docs/results/2026-12-24-push-row/push_falls.py > docs/results/2026-12-24-push-row/push_falls.md
"""

import csv
from pathlib import Path

from crossloco.evaluation.falls import push_side

HERE = Path(__file__).resolve().parent
RUNS = {"augment_push15 (Aliengo shipped)": ["augment_push15_s1", "augment_push15_s2"],
        "go2_all (Go2 shipped)": ["go2_all_s1", "go2_all_s2"]}


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def push_falls(folder: Path, draws: int) -> list[dict]:
    """The falls.csv rows of a robustness folder's 1 m/s push row: over its ``seed-N`` draws, or its one draw."""
    push = folder / "push-1.0"
    if draws == 1:
        return rows(push / "falls.csv")
    return [r for s in range(draws) for r in rows(push / f"seed-{s}" / "falls.csv")]


def table(runs: dict[str, list[tuple[str, Path, Path]]]) -> str:
    """The markdown table: per method, its runs as (name, held-out robustness folder, LaFAN1 robustness folder)."""
    lines = ["| clips | method | run | episodes | falls, nominal | falls under pushes | within 0.5 s of a push | 0.5-1 s "
             "| later, or no push | kick forwards | to the left | to the right | backwards | |roll| at the fall, median |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for clips, draws in (("held-out, 3 draws", 3), ("LaFAN1, unseen", 1)):
        for method, method_runs in runs.items():
            for run, heldout, lafan in method_runs:
                folder = heldout if draws == 3 else lafan
                falls = push_falls(folder, draws)
                episodes = draws * len(rows(folder / "nominal" / "per_clip.csv"))
                nominal = draws * len(rows(folder / "nominal" / "falls.csv"))  # the same episodes each draw
                since = [float(r["since_push_s"]) if r["since_push_s"] else None for r in falls]
                sides = [push_side(float(r["push_heading_deg"])) for r in falls if r["push_heading_deg"]]
                rolls = sorted(abs(float(r["roll_deg"])) for r in falls)
                cells = [episodes, nominal, len(falls), sum(t is not None and t <= 0.5 for t in since),
                         sum(t is not None and 0.5 < t <= 1.0 for t in since),
                         sum(t is None or t > 1.0 for t in since)]
                cells += [sides.count(name) for name in ("forwards", "to the left", "to the right", "backwards")]
                median = f"{rolls[len(rolls) // 2]:.0f}°" if rolls else "–"
                lines.append(f"| {clips} | {method} | {run} | " + " | ".join(map(str, cells)) + f" | {median} |")
    return "\n".join(lines)


def main() -> None:
    print(table({method: [(run, HERE / run, HERE / "unseen-lafan1" / run) for run in runs]
                 for method, runs in RUNS.items()}))


if __name__ == "__main__":
    main()
