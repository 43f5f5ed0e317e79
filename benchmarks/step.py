"""Environment step benchmark: :func:`crossloco.sim.bench.bench` (the one behind ``crossloco sim bench``), its table in
the output."""

from __future__ import annotations

from dataclasses import asdict

from .common import machine_info, write_outputs

STEP_COLUMNS = ["num_envs", "build_s", "zero_sps", "random_sps", "physics_sps", "resets_per_step", "overflows", "ratio",
                "zero_step_s", "random_step_s", "physics_step_s", "random_physics_steps_per_s", "steps", "warmup"]


def bench_step(device: str, sizes: list[int], steps: int, warmup: int, out_dir, name: str = "step", log=print) -> dict:
    import warp as wp

    wp.config.quiet = True
    from crossloco.config import EnvConfig
    from crossloco.sim.bench import HEADER, bench, format_row

    cfg = EnvConfig()
    info = machine_info(device)
    s = cfg.solver
    rows = []
    lines = []
    for r in bench(sizes, device, steps, warmup, cfg, log=lambda line: None):
        lines.append(format_row(r, cfg.decimation))
        log("  " + lines[-1])
        rows.append({**asdict(r), "ratio": r.ratio, "zero_step_s": r.num_envs / r.zero_sps, "random_step_s": r.num_envs / r.random_sps,
                     "physics_step_s": r.num_envs / r.physics_sps, "random_physics_steps_per_s": r.random_sps * cfg.decimation,
                     "steps": steps, "warmup": warmup})
    intro = [f"device: {info['device_name']} ({device}); {info['cpu_count']} host cores",
             f"versions: python {info['python']}, numpy {info['numpy']}, torch {info['torch']}, warp {info['warp']}, "
             f"newton {info['newton']}, mujoco-warp {info['mujoco_warp']}; commit {info['git_commit']}",
             f"crossloco.sim.bench.bench (as `crossloco sim bench`): solver {s.solver}, {s.iterations} it, {s.ls_iterations} ls it, "
             f"nconmax {s.nconmax or 'worst case'}, njmax {s.njmax or 'worst case'}; {cfg.decimation} x {cfg.sim_dt * 1e3:g} ms substeps; {steps} timed steps, {warmup} warm-up",
             "rates: policy env-steps/s (one = decimation physics steps of one robot)"]
    payload = {"benchmark": "step", "meta": {**info, "sizes": sizes, "steps": steps, "warmup": warmup}, "columns": STEP_COLUMNS, "rows": rows}
    write_outputs(out_dir, name, f"Environment step ({device})", intro, "\n".join([HEADER, *lines]), payload, log=log)
    return payload
