"""``python -m benchmarks {all,rewards,observations,step,iteration,smoke} --device cpu|cuda:0 --out benchmarks/out/``

Run from the repository root. Each benchmark writes ``NAME.md`` (a Markdown table) and ``NAME.json``
(meta + one row per measurement) to ``--out`` and prints the table; ``smoke`` runs all of them at tiny
sizes with 2 repeats (it checks that they run and agree, not speed) and writes ``smoke_NAME.*``.
"""

from __future__ import annotations

import argparse
import sys
import time

DEFAULT_SIZES = [1024, 4096, 16384, 65536, 262144]
STEP_SIZES = {"cpu": [16, 64, 256], "cuda": [1024, 4096, 16384]}
STEP_STEPS = {"cpu": (10, 2), "cuda": (200, 20)}  # timed steps, warm-up steps
ITERATION_SIZES = {"cpu": [16, 64], "cuda": [1024, 4096, 8192, 16384]}
COPY_BYTES = {"cpu": 256 * 2**20, "cuda": 2**30}


def _ints(s: str) -> list[int]:
    try:
        v = [int(x[:-1]) * 1024 if x.lower().endswith("k") else int(x) for x in (y.strip() for y in s.split(",")) if x]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r}: give comma-separated positive integers, e.g. 1024,4096 or 1k,4k") from None
    if not v or min(v) < 1:
        raise argparse.ArgumentTypeError(f"{s!r}: give one or more positive integers")
    return v


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["all", "rewards", "observations", "step", "iteration", "smoke"])
    ap.add_argument("--device", default="cpu", help="Warp device: cpu or cuda:0")
    ap.add_argument("--out", default="benchmarks/out/", help="folder for the .md and .json files")
    ap.add_argument("--sizes", type=_ints, default=None, help="env counts of the kernel benchmarks (default 1k,4k,16k,64k,256k)")
    ap.add_argument("--step-sizes", type=_ints, default=None, help="env counts of the step benchmark (CPU 16,64,256; CUDA 1k,4k,16k)")
    ap.add_argument("--steps", type=int, default=None, help="timed policy steps of the step benchmark (CPU 10, CUDA 200)")
    ap.add_argument("--warmup", type=int, default=None, help="warm-up policy steps of the step benchmark (CPU 2, CUDA 20)")
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats per measurement (default 7, smoke 2)")
    ap.add_argument("--min-time", type=float, default=None, help="seconds per repeat: calls are batched up to this (default 0.02, smoke 0)")
    ap.add_argument("--copy-mib", type=int, default=None, help="buffer of the copy-bandwidth measurement (CPU 256, CUDA 1024 MiB)")
    ap.add_argument("--torch-threads", type=int, default=None,
                    help="torch intra-op threads on the CPU (default 1: Warp's CPU backend and NumPy run on one thread, "
                         "and spare threads stall on a shared machine)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--compile", dest="compile", action="store_true", default=None, help="also time torch.compile (default: on, off in smoke)")
    g.add_argument("--no-compile", dest="compile", action="store_false")
    return ap


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    import warp as wp

    from crossloco.core.warp_setup import quiet_warp

    quiet_warp()  # Warp's banner and per-module lines stay off the console unless CROSSLOCO_VERBOSE=1

    wp.init()
    kind = "cuda" if wp.get_device(a.device).is_cuda else "cpu"
    if kind == "cpu":
        import torch

        torch.set_num_threads(a.torch_threads or 1)
    smoke = a.what == "smoke"
    sizes = a.sizes or ([256] if smoke else DEFAULT_SIZES)
    repeats = a.repeats or (2 if smoke else 7)
    min_time = a.min_time if a.min_time is not None else (0.0 if smoke else 0.02)
    use_compile = a.compile if a.compile is not None else not smoke
    copy_bytes = a.copy_mib * 2**20 if a.copy_mib else (16 * 2**20 if smoke else COPY_BYTES[kind])
    step_sizes = a.step_sizes or ([16] if smoke else STEP_SIZES[kind])
    steps, warmup = STEP_STEPS[kind] if not smoke else (2, 1)
    steps, warmup = a.steps or steps, a.warmup if a.warmup is not None else warmup
    prefix = "smoke_" if smoke else ""
    todo = ["rewards", "observations", "step", "iteration"] if a.what in ("all", "smoke") else [a.what]

    from crossloco.core.progress import progress

    from .iteration import bench_iteration
    from .kernels import bench_observations, bench_rewards
    from .step import bench_step

    t0 = time.perf_counter()
    bad = []
    bar = progress(todo, desc="benchmarks", unit="bench", quiet=a.quiet)
    for name in bar:
        bar.set_postfix_str(name)
        print(f"== {name} on {a.device}", flush=True)
        if name == "rewards":
            p = bench_rewards(a.device, sizes, repeats, min_time, use_compile, copy_bytes, a.out, name=prefix + name)
        elif name == "observations":
            p = bench_observations(a.device, sizes, repeats, min_time, copy_bytes, a.out, name=prefix + name)
        elif name == "step":
            p = bench_step(a.device, step_sizes, steps, warmup, a.out, name=prefix + name)
        else:
            it_sizes = a.step_sizes or ([16] if smoke else ITERATION_SIZES[kind])
            p = bench_iteration(a.device, it_sizes, a.out, name=prefix + name, repeats=1 if smoke else 3)
        bad += [f"{r['kernel']} N={r['num_envs']} {r['impl']}" for r in p["rows"] if r.get("match") is False]
    print(f"done in {time.perf_counter() - t0:.0f} s")
    if bad:
        print("MISMATCH (outputs differ from Warp's beyond 1e-5): " + "; ".join(bad), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
