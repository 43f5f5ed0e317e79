"""The shipped policy under fixed actuator changes inside its own training randomisation (crossloco-dr:
effort_scale, kp_scale, kd_scale in [0.8, 1.2]), so the policy has met each one in training. Everything else at the
asset's nominal value (crossloco.sim.randomization.NOMINAL: friction 1, no pushes, no noise, no latency).
Uses only the project's API (load_trained, evaluate, write_report); changes no code. Run from the repository root:
    python tools/analysis/why_aliengo/counterfactual.py POLICY OUT CONDITION...
CONDITION: dr-nominal, effort-1.2, effort-0.8, kd-0.8, kp-1.2, kp-0.8, kp-1.2-kd-0.8. Each is played on the shipped synthetic clips (the
default motions) into OUT/synthetic/CONDITION and on heldout_real_clips.txt into OUT/heldout-real/CONDITION, 2 episodes
per clip, mean action, CPU.
"""

import sys
from pathlib import Path

from crossloco.evaluation.evaluate import evaluate
from crossloco.evaluation.report import summary_line, write_report
from crossloco.learn.trained import load_trained
from crossloco.motion.clips import default_motions, find_clips
from crossloco.sim.randomization import NOMINAL

CONDITIONS = {
    "dr-nominal": {},
    "effort-1.2": {"effort_scale": (1.2, 1.2)},
    "effort-0.8": {"effort_scale": (0.8, 0.8)},
    "kd-0.8": {"kd_scale": (0.8, 0.8)},
    "kp-1.2": {"kp_scale": (1.2, 1.2)},
    "kp-0.8": {"kp_scale": (0.8, 0.8)},
    "kp-1.2-kd-0.8": {"kp_scale": (1.2, 1.2), "kd_scale": (0.8, 0.8)},
}
SETS = {"synthetic": None, "heldout-real": Path(__file__).resolve().parents[3] / "docs/results/2026-12-25-why-aliengo" / "heldout_real_clips.txt"}
EPISODES = 2

policy, out, names = sys.argv[1], Path(sys.argv[2]), sys.argv[3:]
for name in names:
    fields = {**NOMINAL, **CONDITIONS[name], "push_interval_s": (2.0, 2.0)}
    overrides = {"env__randomization__enabled": True, **{f"env__randomization__{k}": v for k, v in fields.items()}}
    for where, motions in SETS.items():
        clips = len(find_clips(motions or default_motions()))
        trained = load_trained(policy, num_envs=clips * EPISODES, device="cpu", motions=motions, seed=0, **overrides)
        ev = evaluate(trained.task, trained.policy, trained.mappers, EPISODES, method=name, ranges=trained.motion_ranges)
        summary = write_report(ev, out / where / name)
        print(where, name, summary_line(summary), flush=True)
