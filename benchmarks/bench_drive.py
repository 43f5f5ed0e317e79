"""Streaming control: latency of one control step, and what predicting the future costs in ACR.

    python benchmarks/bench_drive.py [--checkpoint data/checkpoints/crossloco_synthetic.pt] [--motions PATH] [--seconds 5]

1. Latency (one CPU thread): FeatureStream.features() (p_h and the constant-twist x_h from the two newest
   frames) + the policy's mean action for one robot, median and 99th percentile over 2,000 steps. The
   simulated robot's own step is not part of the controller and is not counted.
2. ACR / RTR on recorded clips with the true future x_h (the motion library) against x_h predicted from
   the past only (a FeatureStream per env fed the clip's frames up to now), every clip from its start,
   deterministic policy, until the clip ends, ``--seconds`` pass or the robot falls.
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
    from crossloco.skeleton import CANONICAL

    base = np.array([[0, 0, 0.95], [0, 0, 1.25], [0, 0, 1.65], [0, 0.2, 1.45], [0.05, 0.25, 1.18], [0.12, 0.25, 0.95],
                     [0, -0.2, 1.45], [0.05, -0.25, 1.18], [0.12, -0.25, 0.95], [0, 0.1, 0.9], [0.02, 0.1, 0.48],
                     [0, 0.1, 0.07], [0, -0.1, 0.9], [0.02, -0.1, 0.48], [0, -0.1, 0.07]])
    assert len(base) == len(CANONICAL)
    out = base.copy()
    out[:, 0] += 1.2 * t
    out[[5, 11], 0] += 0.2 * np.sin(6 * t)
    return out


def measure_latency(policy, offsets, steps=2000):
    from crossloco.drive import FeatureStream

    torch.set_num_threads(1)
    stream = FeatureStream(offsets)
    s_r = torch.zeros(1, 47)
    t_feat, t_pol = [], []
    for k in range(steps + 100):
        stream.push(k / 50.0, _stick(k / 50.0))
        a = time.perf_counter()
        x_h, _ = stream.features()
        b = time.perf_counter()
        with torch.no_grad():
            policy.act_inference(torch.cat([s_r, torch.from_numpy(x_h)[None]], 1))
        c = time.perf_counter()
        if k >= 100:
            t_feat.append(b - a)
            t_pol.append(c - b)
    f, p = np.array(t_feat) * 1e3, np.array(t_pol) * 1e3
    tot = f + p
    return {"features_ms": float(np.median(f)), "policy_ms": float(np.median(p)), "total_ms": float(np.median(tot)),
            "total_p99_ms": float(np.percentile(tot, 99))}


def acr_true_vs_predicted(checkpoint, motions, seconds):
    """``crossloco.evaluate.evaluate`` twice on the same clips: with the true future ``x_h``, then with ``x_h``
    predicted by a FeatureStream per env that is fed each env's clip frames up to now."""
    from crossloco.drive import FeatureStream
    from crossloco.evaluate import evaluate
    from crossloco.motion_library import default_motions, find_clips
    from crossloco.runner import Runner

    n = len(find_clips(motions or default_motions()))
    results = {}
    for mode in ("true future", "predicted"):
        runner = Runner.from_policy(checkpoint, num_envs=n, motions=motions, log=lambda s: None, env__episode_length_s=seconds)
        m = runner.motion
        streams = [FeatureStream(m.cfg.future_offsets_s) for _ in range(n)]

        def predicted(r):
            x = []
            for i, s in enumerate(streams):
                f = int(m.frame_t[i])
                s.push(f / m.cfg.rate_hz, m.clips[int(m.clip_t[i])].canonical[f])
                x.append(torch.from_numpy(s.features()[0]))
            return torch.cat([r.env.obs["s_r"], torch.stack(x)], 1)

        ev = evaluate(runner, observe=predicted if mode == "predicted" else None)
        results[mode] = {"names": [e.clip for e in ev.episodes], "acr": [e.acr for e in ev.episodes],
                         "rtr": [e.rtr for e in ev.episodes], "steps": [e.steps for e in ev.episodes]}
    return results


def main(argv=None):
    from crossloco.checkpoint import load_policy

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=str(REPO / "data" / "checkpoints" / "crossloco_synthetic.pt"))
    ap.add_argument("--motions", default=None)
    ap.add_argument("--seconds", type=float, default=5.0)
    a = ap.parse_args(argv)
    cfg, policy, _ = load_policy(a.checkpoint)
    lat = measure_latency(policy, cfg.motion.future_offsets_s)
    print(f"control step, one CPU thread: features {lat['features_ms']:.3f} ms + policy {lat['policy_ms']:.3f} ms "
          f"= {lat['total_ms']:.3f} ms median ({lat['total_p99_ms']:.3f} ms p99)")
    torch.set_num_threads(2)
    res = acr_true_vs_predicted(a.checkpoint, a.motions, a.seconds)
    t, p = res["true future"], res["predicted"]
    print("\n| clip | steps | ACR true | ACR predicted | RTR true | RTR predicted |\n|---|---|---|---|---|---|")
    for k, name in enumerate(t["names"]):
        print(f"| {name} | {int(p['steps'][k])} | {t['acr'][k]:.3f} | {p['acr'][k]:.3f} | {t['rtr'][k]:.3f} | {p['rtr'][k]:.3f} |")
    w_t, w_p = np.array(t["steps"]), np.array(p["steps"])
    print(f"| **all** | {int(w_p.sum())} | {np.average(t['acr'], weights=w_t):.3f} | {np.average(p['acr'], weights=w_p):.3f} | "
          f"{np.average(t['rtr'], weights=w_t):.3f} | {np.average(p['rtr'], weights=w_p):.3f} |")


if __name__ == "__main__":
    main()
