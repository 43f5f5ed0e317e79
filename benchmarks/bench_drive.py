"""Streaming control: latency of one control step, and what predicting the future costs in ACR.

    python benchmarks/bench_drive.py [--checkpoint data/checkpoints/crossloco_synthetic.pt] [--motions PATH] [--seconds 5]
    python benchmarks/bench_drive.py --smoke     # a few steps, one clip for 0.2 s: checks that it runs (CI)

1. Latency (one CPU thread): FeatureStream.features() (p_h and the constant-twist x_h from the two newest
   frames; with a policy that observes e_root also the stream's s̄_root) + the policy's mean action for one
   robot, median and 99th percentile over 2,000 steps. The policy input is laid out as the checkpoint's
   config says (crossloco.export.policy.observation_layout: [s_r | x_h] or [s_r | x_h | e_root]); s_r and
   e_root come from the robot's own state, zeros here. The simulated robot's step is not counted.
2. ACR / RTR on recorded clips with the true future x_h (the motion library) against x_h predicted from
   the past only (a FeatureStream per env fed the clip's frames up to now; the rest of the input as in
   evaluation), every clip from its start, deterministic policy, until the clip ends, ``--seconds`` pass or
   the robot falls.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]


def _stick(t):
    """A walking stick figure (15 canonical joints) at time t: enough for timing."""
    from crossloco.motion.skeleton import CANONICAL

    base = np.array([[0, 0, 0.95], [0, 0, 1.25], [0, 0, 1.65], [0, 0.2, 1.45], [0.05, 0.25, 1.18], [0.12, 0.25, 0.95],
                     [0, -0.2, 1.45], [0.05, -0.25, 1.18], [0.12, -0.25, 0.95], [0, 0.1, 0.9], [0.02, 0.1, 0.48],
                     [0, 0.1, 0.07], [0, -0.1, 0.9], [0.02, -0.1, 0.48], [0, -0.1, 0.07]])
    assert len(base) == len(CANONICAL)
    out = base.copy()
    out[:, 0] += 1.2 * t
    out[[5, 11], 0] += 0.2 * np.sin(6 * t)
    return out


def input_layout(cfg, policy) -> dict:
    """The policy input's layout from its config, checked against the actor's input size."""
    from crossloco.export.policy import observation_layout
    from crossloco.robot.embodiment import env_robot

    layout = observation_layout(cfg.motion.future_offsets_s, cfg.env.observe_root_error, env_robot(cfg.env).joint_names,
                                cfg.env.s_r_history)
    if layout["size"] != policy.actor[0].in_features:
        raise SystemExit(f"the policy takes {policy.actor[0].in_features} inputs, its config's layout {layout['size']}")
    return layout


def measure_latency(policy, cfg, steps=2000, warmup=100, quiet=False):
    from crossloco.apps.drive import FeatureStream
    from crossloco.core.progress import progress
    from crossloco.robot.embodiment import motion_base_height

    layout = input_layout(cfg, policy)
    (s0, s1), (x0, x1) = layout["groups"]["s_r"], layout["groups"]["x_h"]
    torch.set_num_threads(1)
    stream = FeatureStream(cfg.motion.future_offsets_s, robot_base_height=motion_base_height(cfg.motion, cfg.env.robot))
    obs = torch.zeros(1, layout["size"])  # s_r and e_root: the robot's state, not the stream's work
    root_error = "e_root" in layout["groups"]
    t_feat, t_pol = [], []
    for k in progress(range(steps + warmup), desc="latency", unit="step", quiet=quiet):
        stream.push(k / 50.0, _stick(k / 50.0))
        a = time.perf_counter()
        x_h, _ = stream.features()
        if root_error:
            stream.root_reference()
        b = time.perf_counter()
        obs[0, x0:x1] = torch.from_numpy(x_h)
        with torch.no_grad():
            policy.act_inference(obs)
        c = time.perf_counter()
        if k >= warmup:
            t_feat.append(b - a)
            t_pol.append(c - b)
    f, p = np.array(t_feat) * 1e3, np.array(t_pol) * 1e3
    tot = f + p
    return {"features_ms": float(np.median(f)), "policy_ms": float(np.median(p)), "total_ms": float(np.median(tot)),
            "total_p99_ms": float(np.percentile(tot, 99))}


def acr_true_vs_predicted(checkpoint, motions, seconds, quiet=False):
    """``crossloco.evaluation.evaluate.evaluate`` twice on the same clips: with the true future ``x_h``, then with
    ``x_h`` predicted by a FeatureStream per env that is fed each env's clip frames up to now."""
    from crossloco.apps.drive import FeatureStream
    from crossloco.core.progress import first_run_note, progress
    from crossloco.evaluation.evaluate import evaluate
    from crossloco.learn.trained import load_trained
    from crossloco.motion.clips import default_motions, find_clips

    n = len(find_clips(motions or default_motions()))
    results = {}
    modes = ("true future", "predicted")
    for mode in progress(modes, desc="ACR true vs predicted", unit="run", quiet=quiet):
        with first_run_note(quiet=quiet):
            trained = load_trained(checkpoint, num_envs=n, motions=motions, env__episode_length_s=seconds)
        m = trained.task.motion
        x0, x1 = input_layout(trained.cfg, trained.policy)["groups"]["x_h"]
        streams = [FeatureStream(m.cfg.future_offsets_s) for _ in range(n)]

        def predicted(task):
            x = []
            for i, s in enumerate(streams):
                f = int(m.frame_t[i])
                s.push(f / m.cfg.rate_hz, m.clips[int(m.clip_t[i])].canonical[f])
                x.append(torch.from_numpy(s.features()[0]))
            obs = task.observations().clone()  # s_r (and e_root) as in evaluation; only x_h is predicted
            obs[:, x0:x1] = torch.stack(x).to(obs)
            return obs

        ev = evaluate(trained.task, trained.policy, trained.mappers, observe=predicted if mode == "predicted" else None)
        results[mode] = {"names": [e.clip for e in ev.episodes], "acr": [e.acr for e in ev.episodes],
                         "rtr": [e.rtr for e in ev.episodes], "steps": [e.steps for e in ev.episodes]}
    return results


def main(argv=None):
    from crossloco.learn.checkpoint import CheckpointError, load_policy

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=str(REPO / "data" / "checkpoints" / "crossloco_synthetic.pt"))
    ap.add_argument("--motions", default=None)
    ap.add_argument("--seconds", type=_positive(float), default=5.0, help="longest episode of the ACR part [s]")
    ap.add_argument("--steps", type=_positive(int), default=2000, help="timed control steps of the latency part")
    ap.add_argument("--smoke", action="store_true",
                    help="20 latency steps, one clip (walk) for 0.2 s: checks that the script runs, not its numbers")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    a = ap.parse_args(argv)
    if a.smoke:
        a.steps, a.seconds = 20, 0.2
        a.motions = a.motions or str(REPO / "data" / "synthetic" / "walk.bvh")
    try:
        cfg, policy, _ = load_policy(a.checkpoint)
    except (FileNotFoundError, CheckpointError) as exc:  # the file named, one line, exit status 1
        raise SystemExit(f"bench_drive: {exc}") from None
    lat = measure_latency(policy, cfg, a.steps, warmup=5 if a.smoke else 100, quiet=a.quiet)
    print(f"control step, one CPU thread: features {lat['features_ms']:.3f} ms + policy {lat['policy_ms']:.3f} ms "
          f"= {lat['total_ms']:.3f} ms median ({lat['total_p99_ms']:.3f} ms p99)")
    torch.set_num_threads(2)
    res = acr_true_vs_predicted(a.checkpoint, a.motions, a.seconds, quiet=a.quiet)
    t, p = res["true future"], res["predicted"]
    print("\n| clip | steps | ACR true | ACR predicted | RTR true | RTR predicted |\n|---|---|---|---|---|---|")
    for k, name in enumerate(t["names"]):
        print(f"| {name} | {int(p['steps'][k])} | {t['acr'][k]:.3f} | {p['acr'][k]:.3f} | {t['rtr'][k]:.3f} | {p['rtr'][k]:.3f} |")
    w_t, w_p = np.array(t["steps"]), np.array(p["steps"])
    print(f"| **all** | {int(w_p.sum())} | {np.average(t['acr'], weights=w_t):.3f} | {np.average(p['acr'], weights=w_p):.3f} | "
          f"{np.average(t['rtr'], weights=w_t):.3f} | {np.average(p['rtr'], weights=w_p):.3f} |")


def _positive(kind):
    def parse(s):
        v = kind(s)
        if not v > 0:
            raise argparse.ArgumentTypeError(f"{s}: must be positive")
        return v
    return parse


if __name__ == "__main__":
    main()
