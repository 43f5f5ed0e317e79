"""Which held-out clips carry the push row's drop in ACR and RTR, and how much of it the falls make, for the shipped
recipes of both robots: for each run and held-out clip, over the three draws of the push directions (draw 0 in
`heldout-perturbations/`, draws 1-2 in `heldout-push-seed1|2/`, each against its own nominal run), the episodes, the
falls, the change from nominal (weighted by planned steps, as the reports' means are) and the clip's share of the
run's whole change (its planned steps times its change, over the run's); then, from this folder's evaluations (which
count each episode's pushes), each run's change over all episodes and over the episodes a push reached. Run from the
repository root:

    python docs/results/2026-12-24-push-row/push_clips.py > docs/results/2026-12-24-push-row/push_clips.md
"""

import csv
from collections import defaultdict
from pathlib import Path

RESULTS = Path(__file__).resolve().parent.parent
RUNS = {
    "go2_all (Go2 shipped)": ["2026-12-23-robust-2seeds/go2_all_s1", "2026-12-23-robust-2seeds/go2_all_s2"],
    "augment_push15 (Aliengo shipped)": ["2026-12-23-augment-push15/augment_push15_s1",
                                         "2026-12-23-augment-push15/augment_push15_s2"],
}
DRAWS = ["heldout-perturbations", "heldout-push-seed1", "heldout-push-seed2"]


def held_out(folder: Path) -> dict[tuple[str, str], dict]:
    with open(folder / "per_clip.csv") as f:
        return {(r["clip"], r["start_s"]): r for r in csv.DictReader(f) if r["split"] == "held-out"}


def pairs(run: Path) -> list[tuple[dict, dict]]:
    """(nominal, pushed) per held-out episode over the three draws."""
    out = []
    for draw in DRAWS:
        nominal, pushed = held_out(run / draw / "nominal"), held_out(run / draw / "push-1.0")
        assert sorted(nominal) == sorted(pushed), f"{run.name}/{draw}: the two conditions played different episodes"
        out += [(nominal[k], pushed[k]) for k in sorted(nominal)]
    return out


def change(episodes: list[tuple[dict, dict]], metric: str) -> tuple[float, float]:
    """(planned steps x change summed, planned steps): the weighted change is their ratio."""
    steps = sum(int(p["planned_steps"]) for _, p in episodes)
    return sum(int(p["planned_steps"]) * (float(p[metric]) - float(n[metric])) for n, p in episodes), steps


def main() -> None:
    print("| method | run | clip | episodes | fallen under pushes | ΔACR | share of the run's ΔACR | ΔRTR "
          "| share of the run's ΔRTR | ΔACR / ΔRTR, upright in both |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for method, runs in RUNS.items():
        for name in runs:
            episodes = pairs(RESULTS / name)
            by_clip = defaultdict(list)
            for n, p in episodes:
                by_clip[p["clip"]].append((n, p))
            total = {m: change(episodes, m) for m in ("acr", "rtr")}
            for clip, eps in sorted(by_clip.items()):
                up = [(n, p) for n, p in eps if n["upright"] == "1" and p["upright"] == "1"]
                cells = []
                for m in ("acr", "rtr"):
                    summed, steps = change(eps, m)
                    cells += [f"{summed / steps:+.3f}", f"{summed / total[m][0]:.0%}"]
                d_up = " / ".join(f"{change(up, m)[0] / change(up, m)[1]:+.3f}" if up else "-" for m in ("acr", "rtr"))
                fallen = sum(p["upright"] != "1" for _, p in eps)
                print(f"| {method} | {Path(name).name} | {clip} | {len(eps)} | {fallen} | " + " | ".join(cells) + f" | {d_up} |")
            summed = [total[m][0] / total[m][1] for m in ("acr", "rtr")]
            up = [(n, p) for n, p in episodes if n["upright"] == "1" and p["upright"] == "1"]
            d_up = " / ".join(f"{change(up, m)[0] / change(up, m)[1]:+.3f}" for m in ("acr", "rtr"))
            fallen = sum(p["upright"] != "1" for _, p in episodes)
            print(f"| {method} | {Path(name).name} | **all** | {len(episodes)} | {fallen} | {summed[0]:+.3f} | 100% "
                  f"| {summed[1]:+.3f} | 100% | {d_up} |")

    print("\n| run | ΔACR / ΔRTR, all 72 episodes | the same, the 60 a push reached |")
    print("|---|---|---|")
    here = Path(__file__).resolve().parent
    for runs in RUNS.values():
        for name in runs:
            run = here / Path(name).name
            nominal = held_out(run / "nominal")
            episodes = [(nominal[k], p) for s in range(3) for k, p in held_out(run / "push-1.0" / f"seed-{s}").items()]
            pushed = [(n, p) for n, p in episodes if int(p["pushes"]) > 0]
            cells = [" / ".join(f"{change(eps, m)[0] / change(eps, m)[1]:+.3f}" for m in ("acr", "rtr"))
                     for eps in (episodes, pushed)]
            print(f"| {run.name} | {cells[0]} | {cells[1]} ({len(pushed)}) |")


if __name__ == "__main__":
    main()
