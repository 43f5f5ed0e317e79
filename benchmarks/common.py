"""Shared pieces of the benchmarks: timing with device sync, copy bandwidth, machine info, output files."""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np

REPO = Path(__file__).resolve().parent.parent


def _torch():
    import torch

    return torch


def syncs(device: str) -> tuple[Callable[[], None], Callable[[], None]]:
    """(Warp sync, torch sync) for ``device``; both no-ops on the CPU, where launches are synchronous."""
    import warp as wp

    dev = wp.get_device(device)
    if dev.is_cuda:
        torch = _torch()
        tdev = torch.device("cuda", dev.ordinal)
        return (lambda: wp.synchronize_device(dev)), (lambda: torch.cuda.synchronize(tdev))
    return (lambda: None), (lambda: None)


def time_call(fn: Callable[[], object], sync: Callable[[], None], repeats: int, min_time: float) -> dict:
    """Seconds per call of ``fn``: the median (and min) over ``repeats`` timed repeats.

    Each repeat runs ``calls`` back-to-back calls between two device syncs and divides by ``calls``; ``calls``
    is chosen from one untimed call so that a repeat lasts about ``min_time`` (at least one call). One
    warm-up call comes first (kernel loading, compilation, allocator).
    """
    fn()
    sync()
    t0 = time.perf_counter()
    fn()
    sync()
    one = time.perf_counter() - t0
    calls = max(1, min(10_000, int(min_time / max(one, 1e-7))))
    times = []
    for _ in range(max(1, repeats)):
        sync()
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        sync()
        times.append((time.perf_counter() - t0) / calls)
    return {"time_s": statistics.median(times), "time_min_s": min(times), "calls_per_repeat": calls, "repeats": len(times)}


def time_graph(fns, device: str, repeats: int, launches: int = 100) -> dict:
    """Seconds per call of a Warp launch without the host's launch cost: ``launches`` calls captured in one
    graph (a CUDA graph; on the CPU, Warp's recorded replay), replayed ``repeats`` times between syncs; the
    median replay over ``launches``. ``fns`` is one callable or a list of them (the same launch on separate
    copies of its arrays), called in turn: with enough copies the working set of one replay exceeds the
    cache (:func:`cache_bytes`) and every launch reads its inputs from memory, not from L2.

    Per-call timing from Python (:func:`time_call`) is bounded by the host's launch cost (~20-30 us per
    ``wp.launch``), which hides the kernel itself at every env count; the training loop replays its step as a
    graph too (crossloco/sim/env.py), so this is the cost a kernel adds there.
    """
    import warp as wp

    fns = list(fns) if isinstance(fns, (list, tuple)) else [fns]
    for fn in fns:
        fn()
    wp.synchronize_device(device)
    with wp.ScopedCapture(device=device) as capture:
        for k in range(launches):
            fns[k % len(fns)]()
    wp.capture_launch(capture.graph)  # warm-up replay
    wp.synchronize_device(device)
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        wp.capture_launch(capture.graph)
        wp.synchronize_device(device)
        times.append((time.perf_counter() - t0) / launches)
    return {"time_s": statistics.median(times), "time_min_s": min(times), "calls_per_repeat": launches,
            "repeats": len(times), "copies": len(fns)}


def cache_bytes(device: str) -> int:
    """The last-level cache a graph benchmark's working set must exceed: the GPU's L2 as torch reports it (60 MiB
    on an H200), or 64 MiB on the CPU (above the L3 of common hosts; Warp does not report it)."""
    import warp as wp

    d = wp.get_device(device)
    if d.is_cuda:
        try:
            return int(_torch().cuda.get_device_properties(d.ordinal).L2_cache_size)
        except Exception:  # pragma: no cover - torch without CUDA next to a CUDA Warp
            return 50 << 20
    return 64 << 20


def graph_copies(nbytes: int, cache: int, launches: int = 100) -> int:
    """How many copies of a kernel's arrays a graph benchmark cycles through so one replay touches at least
    twice ``cache`` bytes (at most one copy per launch)."""
    return max(1, min(launches, -(-2 * cache // max(1, nbytes))))


def copy_bandwidth(device: str, nbytes: int, repeats: int = 5) -> dict:
    """Device-to-device copy bandwidth (read + write bytes / time) of a ``wp.copy`` and a torch ``copy_``.

    The larger of the two is the device's copy bandwidth used for the "% of copy" columns.
    """
    import warp as wp

    torch = _torch()
    wsync, tsync = syncs(device)
    n = nbytes // 4
    src = wp.full(n, 1.0, dtype=float, device=device)
    dst = wp.zeros(n, dtype=float, device=device)
    tw = time_call(lambda: wp.copy(dst, src), wsync, repeats, 0.0)["time_s"]
    del src, dst
    tdev = "cpu" if wp.get_device(device).is_cpu else f"cuda:{wp.get_device(device).ordinal}"
    ts_ = torch.ones(n, device=tdev)
    td = torch.empty_like(ts_)
    tt = time_call(lambda: td.copy_(ts_), tsync, repeats, 0.0)["time_s"]
    del ts_, td
    bw_w, bw_t = 2 * n * 4 / tw, 2 * n * 4 / tt
    return {"bytes": 4 * n, "warp_copy_gbps": bw_w / 1e9, "torch_copy_gbps": bw_t / 1e9, "copy_gbps": max(bw_w, bw_t) / 1e9}


def env_steps(env, actions) -> Callable[[], None]:
    """A call that steps ``env`` once per row of ``actions`` ((T, N, A), e.g. the rollout storage's): the physics
    under the policy's own actions. A benchmark of the physics should use these rather than zeros: the solver stops
    early in robots standing still, so zero actions time the solver at rest (benchmarks/RESULTS.md, 2026-12-23)."""
    steps = list(actions.clone())

    def run() -> None:
        for a in steps:
            env.step(a)
    return run


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(device: str) -> dict:
    import warp as wp

    torch = _torch()
    from importlib.metadata import PackageNotFoundError, version

    def ver(p):
        try:
            return version(p)
        except PackageNotFoundError:
            return None

    dev = wp.get_device(device)
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True, timeout=10).stdout.strip()
    except Exception:
        commit = ""
    return {
        "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M"),
        "device": device,
        "device_name": dev.name if dev.is_cuda else _cpu_name(),
        "host_cpu": _cpu_name(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "torch": torch.__version__,
        "warp": wp.__version__,
        "newton": ver("newton"),
        "mujoco_warp": ver("mujoco-warp"),
        "git_commit": commit,
        "command": "python -m benchmarks " + " ".join(sys.argv[1:]),
    }


def _cell(v) -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    if isinstance(v, int) and not isinstance(v, bool):
        return f"{v:,}"
    return "-" if v is None else str(v)


def markdown_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def _finite_or_none(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return _finite_or_none(x.item())
    return x


def versions_line(info: dict) -> str:
    """The versions line every benchmark's intro starts with."""
    return (f"versions: python {info['python']}, numpy {info['numpy']}, torch {info['torch']}, warp {info['warp']}; "
            f"commit {info['git_commit']}")


def copy_line(copy: dict) -> str:
    return f"copy bandwidth (read + write, {copy['bytes'] / 2**20:.0f} MiB): {copy['copy_gbps']:.1f} GB/s"


def write_outputs(out_dir: str | Path, name: str, title: str, intro: list[str], table: str, payload: dict, log=print) -> tuple[Path, Path]:
    """Write ``name.md`` (title, intro lines, table) and ``name.json`` (payload) to ``out_dir``; print the table."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = "\n".join([f"## {title}", "", *[f"- {l}" for l in intro], "", table, ""])
    md_path, json_path = out / f"{name}.md", out / f"{name}.json"
    md_path.write_text(md)
    json_path.write_text(json.dumps(_finite_or_none(payload), indent=1) + "\n")
    log(md)
    log(f"wrote {md_path} and {json_path}")
    return md_path, json_path
