"""Time one training iteration's pieces at a given env count, and the PPO / mapper updates in fp32, TF32 and bf16.

    python -m benchmarks.bench_update --device cuda:0 --num-envs 16384 [--checkpoint RUN/checkpoints/last.pt] [--profile]

One rollout fills the PPO storage and the mapper pairs; the storage is snapshot and restored before each
timed update, so every precision mode updates from the same data and the same network weights. Prints a
table (ms per update, and the relative change of the losses, which must stay small for bf16 to be usable).
With a checkpoint, its own config (input size included) is used. ``--profile`` then runs one bf16 PPO update and
one mapper update under torch.profiler and prints the ops that take the most device time: where an update's
time goes beyond the matmuls.
"""

from __future__ import annotations

import argparse
import copy
import time

import torch


def _timed(fn, sync):
    sync()
    t = time.perf_counter()
    out = fn()
    sync()
    return time.perf_counter() - t, out


def main(argv=None):
    from crossloco.config import override
    from crossloco.runner import Runner, config_from_checkpoint, load_checkpoint, make_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--num-envs", type=int, default=16384)
    ap.add_argument("--motions", default=None)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="also profile one bf16 PPO and mapper update")
    ap.add_argument("--out", default="/tmp/bench_update", help="scratch run folder")
    a = ap.parse_args(argv)
    state = load_checkpoint(a.checkpoint) if a.checkpoint else None
    cfg = config_from_checkpoint(state) if state else make_config("crossloco")
    cfg = override(cfg, env__device=a.device, env__num_envs=a.num_envs, motion__motions=a.motions)
    runner = Runner(cfg, a.out, log=lambda s: None)
    if state:
        runner.ppo.load_state_dict(state["ppo"])
        runner.mapper_trainer.load_state_dict(state["mappers"])
    cuda = runner.device.type == "cuda"
    sync = (lambda: torch.cuda.synchronize(runner.device)) if cuda else (lambda: None)
    runner._iteration(runner.observations())  # warm-up: compilation, graph capture
    # one more rollout, stopped before the updates: replicate _iteration's rollout half
    ppo, mt = runner.ppo, runner.mapper_trainer
    orig_update, orig_mupdate = ppo.update, mt.update
    captured = {}
    ppo.update = lambda: captured.setdefault("storage", copy.deepcopy(ppo.storage.__dict__)) and {"x": 0.0}
    mt.update = lambda p_h, p_r: captured.setdefault("pairs", (p_h.clone(), p_r.clone())) and {"x": 0.0}
    t_it, row = _timed(lambda: runner._iteration(runner.observations()), sync)
    ppo.update, mt.update = orig_update, orig_mupdate
    rollout_s = row["t_rollout_s"]
    nets = copy.deepcopy((ppo.state_dict(), mt.state_dict()))
    rows = []
    for mode in ("fp32", "tf32", "bf16"):
        torch.backends.cuda.matmul.allow_tf32 = mode != "fp32"
        torch.backends.cudnn.allow_tf32 = mode != "fp32"
        ppo.cfg.amp = mt.cfg.amp = "bf16" if mode == "bf16" else "none"
        t_ppo, t_map = [], []
        for _ in range(a.repeats):
            ppo.load_state_dict(copy.deepcopy(nets[0]))
            mt.load_state_dict(copy.deepcopy(nets[1]))
            ppo.storage.__dict__.update(copy.deepcopy(captured["storage"]))
            torch.manual_seed(0)
            dt, losses = _timed(ppo.update, sync)
            t_ppo.append(dt)
            dt, mlosses = _timed(lambda: mt.update(*captured["pairs"]), sync)
            t_map.append(dt)
        rows.append((mode, min(t_ppo), min(t_map), losses["value_loss"], losses["surrogate_loss"], mlosses["loss_r2h"]))
    if a.profile:
        from torch.profiler import ProfilerActivity, profile

        ppo.cfg.amp = mt.cfg.amp = "bf16"
        ppo.storage.__dict__.update(copy.deepcopy(captured["storage"]))
        with profile(activities=[ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])) as prof:
            ppo.update()
            mt.update(*captured["pairs"])
            sync()
        key = "self_cuda_time_total" if cuda else "self_cpu_time_total"
        print(f"\nbf16 PPO update + mapper update, the 25 ops with the most {key}:")
        print(prof.key_averages().table(sort_by=key, row_limit=25))
    n = a.num_envs * cfg.ppo.num_steps_per_env
    dev = torch.cuda.get_device_name(runner.device) if cuda else "cpu"
    print(f"\n{dev}, {a.num_envs} envs x {cfg.ppo.num_steps_per_env} steps = {n} samples per iteration; "
          f"rollout {rollout_s * 1e3:.0f} ms ({n / rollout_s / 1e6:.2f}M steps/s)")
    print(f"{'mode':6s} {'PPO ms':>8s} {'mapper ms':>10s} {'updates/rollout':>16s} {'value loss':>11s} {'surrogate':>10s} {'L_r2h':>8s}")
    for mode, tp, tm, vl, sl, lm in rows:
        print(f"{mode:6s} {tp * 1e3:8.1f} {tm * 1e3:10.1f} {(tp + tm) / rollout_s:16.2f} {vl:11.4g} {sl:10.4g} {lm:8.4g}")


if __name__ == "__main__":
    main()
