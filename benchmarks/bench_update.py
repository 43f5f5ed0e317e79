"""Time one training iteration's pieces at a given env count, and the PPO / mapper updates in fp32, TF32 and bf16,
eager and (on CUDA) replayed as CUDA graphs or compiled.

    python -m benchmarks.bench_update --device cuda:0 --num-envs 16384 [--checkpoint RUN/checkpoints/last.pt] [--profile] [--compile]
    python benchmarks/bench_update.py --smoke     # CPU, 2 envs, one repeat: checks that it runs (CI)

One rollout fills the PPO storage and the mapper pairs; the storage, weights and Adam state are snapshot and
restored in place before each timed update (in place, so a captured graph stays valid), so every mode updates
from the same data and the same network weights. Each mode runs one untimed update first (warm-up, graph
capture, compilation). Prints a table (ms per update, and the losses, which must agree across modes for a
faster one to be usable). With a checkpoint, its own config (input size included) is used. ``--profile`` runs
one eager bf16 PPO update and one mapper update under torch.profiler and prints the ops that take the most
device time. ``--breakdown`` profiles one eager bf16 PPO update and sums its time by part, the named ranges of
crossloco/learn/ppo.py (mini-batch gather, forward and loss, backward, gradient clip and Adam, the KL and the
learning-rate schedule, the update's host sync), host and device. ``--compile`` adds rows with the mini-batch steps
under ``torch.compile`` (CUDA).
"""

from __future__ import annotations

import argparse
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
    from crossloco.learn.runner import Runner, config_from_checkpoint, load_checkpoint, make_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--num-envs", type=int, default=16384)
    ap.add_argument("--motions", default=None)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="also profile one bf16 PPO and mapper update")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile'd mini-batch steps (CUDA)")
    ap.add_argument("--breakdown", action="store_true", help="also the PPO update's time by part (profiler ranges)")
    ap.add_argument("--out", default="/tmp/bench_update", help="scratch run folder")
    ap.add_argument("--smoke", action="store_true", help="--device cpu --num-envs 2 --repeats 1: checks that it runs")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    a = ap.parse_args(argv)
    if a.smoke:
        a.device, a.num_envs, a.repeats = "cpu", 2, 1
    if a.num_envs < 1 or a.repeats < 1:
        ap.error("--num-envs and --repeats must be positive")
    from crossloco.core.progress import first_run_note, progress
    state = load_checkpoint(a.checkpoint) if a.checkpoint else None
    cfg = config_from_checkpoint(state) if state else make_config("crossloco")
    cfg = override(cfg, env__device=a.device, env__num_envs=a.num_envs, motion__motions=a.motions)
    with first_run_note(quiet=a.quiet):
        runner = Runner(cfg, a.out, log=lambda s: None)
    if state:
        runner.ppo.load_state_dict(state["ppo"])
        runner.mapper_trainer.load_state_dict(state["mappers"])
    cuda = runner.device.type == "cuda"
    sync = (lambda: torch.cuda.synchronize(runner.device)) if cuda else (lambda: None)
    obs = runner.run_iteration(runner.task.observations())[1]  # warm-up: compilation, graph capture, Adam state
    # one more rollout, scored, without the updates: keep its storage and pairs
    ppo, mt = runner.ppo, runner.mapper_trainer

    def rollout():
        next_obs, sums, _ = runner.rollout(obs)
        runner.score_rollout(sums)
        return next_obs

    rollout_s, next_obs = _timed(rollout, sync)
    ppo.compute_returns(next_obs)
    captured = {"storage": _tensors(ppo.storage), "pairs": (runner.pairs_h.clone(), runner.pairs_r.clone())}
    nets = {"ppo": _tensors(ppo.actor_critic), "ppo_adam": _adam_state(ppo.optimizer), "lr": ppo.learning_rate,
            "map": _tensors(mt.mappers), "map_adam": _adam_state(mt.optimizer)}

    def restore():  # in place: the addresses a captured step reads stay the same
        _copy_into(ppo.storage, captured["storage"])
        _copy_into(ppo.actor_critic, nets["ppo"])
        _copy_adam(ppo.optimizer, nets["ppo_adam"])
        ppo.learning_rate = nets["lr"]
        _copy_into(mt.mappers, nets["map"])
        _copy_adam(mt.optimizer, nets["map_adam"])
        torch.manual_seed(0)

    modes = [("fp32", "none", False, False), ("tf32", "none", False, False), ("bf16", "bf16", False, False)]
    if cuda:
        modes.append(("bf16+graph", "bf16", True, False))
        if a.compile:
            modes += [("bf16+compile", "bf16", False, True), ("bf16+compile+graph", "bf16", True, True)]
    eager_steps = (ppo._step.fn, mt._step.fn)
    rows = []
    bar = progress(modes, desc="modes", unit="mode", quiet=a.quiet)
    for mode, amp, graph, compiled in bar:
        torch.backends.cuda.matmul.allow_tf32 = mode != "fp32"
        torch.backends.cudnn.allow_tf32 = mode != "fp32"
        ppo.cfg.amp = mt.cfg.amp = amp
        for step, fn in zip((ppo._step, mt._step), eager_steps):
            step.enabled, step.fn = graph, (torch.compile(fn) if compiled else fn)
            step.reset()
        try:
            t_ppo, t_map = [], []
            for r in range(a.repeats + 1):  # the first is the untimed warm-up (capture, compilation)
                restore()
                dt, losses = _timed(ppo.update, sync)
                dt_m, mlosses = _timed(lambda: mt.update(*captured["pairs"]), sync)
                if r:
                    t_ppo.append(dt)
                    t_map.append(dt_m)
        except Exception as e:  # noqa: BLE001 - report the mode as failed, go on with the others
            bar.write(f"{mode}: failed ({type(e).__name__}: {e})")
            continue
        rows.append((mode, min(t_ppo), min(t_map), losses["value_loss"], losses["surrogate_loss"], mlosses["loss_r2h"]))
        bar.write(f"{mode}: PPO {rows[-1][1] * 1e3:.1f} ms, mapper {rows[-1][2] * 1e3:.1f} ms")  # if a later mode hangs
    for step, fn in zip((ppo._step, mt._step), eager_steps):
        step.enabled, step.fn = False, fn
    if a.profile:
        from torch.profiler import ProfilerActivity, profile

        ppo.cfg.amp = mt.cfg.amp = "bf16"
        restore()
        with profile(activities=[ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])) as prof:
            ppo.update()
            mt.update(*captured["pairs"])
            sync()
        key = "self_cuda_time_total" if cuda else "self_cpu_time_total"
        print(f"\nbf16 PPO update + mapper update, the 25 ops with the most {key}:")
        print(prof.key_averages().table(sort_by=key, row_limit=25))
    if a.breakdown:
        ppo.cfg.amp = "bf16"
        restore()
        _breakdown(ppo, cuda, sync)
    n = a.num_envs * cfg.ppo.num_steps_per_env
    dev = torch.cuda.get_device_name(runner.device) if cuda else "cpu"
    print(f"\n{dev}, {a.num_envs} envs x {cfg.ppo.num_steps_per_env} steps = {n} samples per iteration; "
          f"rollout {rollout_s * 1e3:.0f} ms ({n / rollout_s / 1e6:.2f}M steps/s)")
    print(f"{'mode':18s} {'PPO ms':>8s} {'mapper ms':>10s} {'updates/rollout':>16s} {'value loss':>11s} {'surrogate':>10s} {'L_r2h':>8s}")
    for mode, tp, tm, vl, sl, lm in rows:
        print(f"{mode:18s} {tp * 1e3:8.1f} {tm * 1e3:10.1f} {(tp + tm) / rollout_s:16.2f} {vl:11.4g} {sl:10.4g} {lm:8.4g}")


PPO_PARTS = ("ppo.gather", "ppo.forward_loss", "ppo.backward", "ppo.clip_adam", "ppo.kl_schedule", "ppo.host_sync")


def _breakdown(ppo, cuda: bool, sync) -> dict[str, tuple[float, float]]:
    """One eager PPO update under torch.profiler: per part of :data:`PPO_PARTS`, its host time and the device time of
    the kernels it launched [ms], summed over the update's mini-batches (the part of the update outside them, the
    mini-batch order, is the rest of the total). Printed, and returned as part -> (host ms, device ms)."""
    from torch.profiler import ProfilerActivity, profile

    ppo._step.enabled = False  # eager, so that the ranges run (a replayed graph has no Python)
    sync()
    t0 = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])) as prof:
        ppo.update()
        sync()
    total = (time.perf_counter() - t0) * 1e3
    rows = {e.key: e for e in prof.key_averages()}
    out = {}
    print(f"\nPPO update (eager, {ppo.cfg.amp}), {total:.1f} ms under the profiler, by part:")
    print(f"{'part':18s} {'calls':>6s} {'host ms':>9s} {'device ms':>10s}")
    for part in PPO_PARTS:
        e = rows.get(part)
        host = e.cpu_time_total / 1e3 if e else 0.0
        device = getattr(e, "device_time_total", 0.0) / 1e3 if e and cuda else float("nan")
        out[part] = (host, device)
        print(f"{part:18s} {e.count if e else 0:6d} {host:9.2f} {device:10.2f}")
    return out


def _tensors(obj) -> dict:
    """Clones of a module's state or of an object's tensor attributes (the rollout storage)."""
    items = obj.state_dict().items() if isinstance(obj, torch.nn.Module) else vars(obj).items()
    return {k: v.detach().clone() for k, v in items if isinstance(v, torch.Tensor)}


def _copy_into(obj, saved: dict) -> None:
    live = obj.state_dict() if isinstance(obj, torch.nn.Module) else vars(obj)
    for k, v in saved.items():
        live[k].copy_(v)


def _adam_state(opt) -> list[dict]:
    return [{k: v.detach().clone() for k, v in opt.state[p].items()} for g in opt.param_groups for p in g["params"]]


def _copy_adam(opt, saved: list[dict]) -> None:
    for p, s in zip((p for g in opt.param_groups for p in g["params"]), saved):
        for k, v in s.items():
            opt.state[p][k].copy_(v)


if __name__ == "__main__":
    main()
