"""Warp kernel benchmarks: the CrossLoco reward kernels and the observation / motion-library gathers.

Rewards (``crossloco.kernels.rewards.fused_reward`` and the unfused kernels of ``tests/reference_kernels.py``): every
kernel against the same computation in eager torch, ``torch.compile``d torch and NumPy (``tests/reference_kernels.py``),
at the paper's settings
(hard joint-limit count, -||tau||, weights 1, 1, 1e-4, 5). Observations: ``robot_observations`` (s_r,
root) against a vectorised NumPy version, and the motion library's ``x_h`` gather (``features()``) and
s̄_root / p_h lookup (``reference(1)``) against vectorised NumPy versions of their kernels.

Every implementation's outputs are compared with Warp's (NumPy's for the Warp row) before it is timed:
``match`` is true when every element agrees within ``|a - b| <= ATOL + RTOL * |b|`` (angles modulo 2 pi).
Bytes per call are the arrays each kernel must read and write (counted from the shapes, once each),
so GB/s is effective bandwidth, comparable with the device's copy bandwidth measured in the same run.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .common import (cache_bytes, copy_bandwidth, copy_line, graph_copies, machine_info, markdown_table, syncs, time_call,
                     time_graph, versions_line, write_outputs)

RTOL = ATOL = 1e-5
N_DOF = 12
F32 = 4  # bytes of a float32 / int32
IMPLS = ("warp", "torch", "torch.compile", "numpy")
GRAPH = "warp graph"  # the Warp launches replayed from a captured graph (no host launch cost)

REWARD_COLUMNS = ["kernel", "num_envs", "impl", "time_s", "time_min_s", "calls_per_repeat", "repeats", "bytes", "gbps",
                  "frac_copy_bw", "ratio_vs_numpy", "check_against", "max_abs_diff", "match"]
OBS_COLUMNS = REWARD_COLUMNS


# ---------------------------------------------------------------------------------------------- checks


def compare(a: dict[str, np.ndarray], b: dict[str, np.ndarray], angles: dict[str, list[int]] | None = None) -> tuple[float, bool]:
    """Max abs difference of ``a`` against reference ``b`` over all keys, and whether all are within tolerance.

    ``angles[key]`` lists columns compared modulo 2 pi (a heading of pi and -pi is the same).
    """
    worst, ok = 0.0, True
    for k, ref in b.items():
        x = np.asarray(a[k], dtype=np.float64)
        y = np.asarray(ref, dtype=np.float64)
        if x.shape != y.shape:
            return math.inf, False
        d = np.abs(x - y)
        for c in (angles or {}).get(k, []):
            dc = np.abs(np.angle(np.exp(1j * (x[:, c] - y[:, c]))))
            d[:, c] = dc
        both_nan = np.isnan(x) & np.isnan(y)
        d = np.where(both_nan, 0.0, d)
        if d.size:
            worst = max(worst, float(np.nanmax(np.where(np.isnan(d), np.inf, d))))
            ok &= bool(np.all(d <= ATOL + RTOL * np.abs(np.nan_to_num(y))))
    return worst, ok


# ---------------------------------------------------------------------------------------------- rewards


def reward_inputs(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Random batch like ``tests/test_reward_kernels.py``: headings anywhere, many limit violations."""
    rng = np.random.default_rng(seed)
    f = np.float32
    root = rng.normal(0.0, 1.0, (n, 5)).astype(f)
    root_ref = (root + rng.normal(0.0, 0.5, (n, 5))).astype(f)
    root[:, 4] = rng.uniform(-math.pi, math.pi, n)
    root_ref[:, 4] = rng.uniform(-math.pi, math.pi, n)
    d = {
        "root": root,
        "root_ref": root_ref,
        "tau": rng.normal(0.0, 30.0, (n, N_DOF)).astype(f),
        "q": rng.uniform(-2.5, 2.5, (n, N_DOF)).astype(f),
        "lower": rng.uniform(-2.0, -0.3, N_DOF).astype(f),
        "upper": rng.uniform(0.3, 2.0, N_DOF).astype(f),
        "r_cpd": rng.normal(0.0, 1.0, n).astype(f),
    }
    from tests import reference_kernels as ref

    terms = ref.fused_reward(d["root"], d["root_ref"], d["tau"], d["q"], d["lower"], d["upper"], 1.0, 0, 0, d["r_cpd"])
    d["r_root"], d["r_tor"], d["r_lim"] = terms["r_root"], terms["r_tor"], terms["r_lim"]  # inputs of weighted_reward
    return d


def reward_bytes(kernel: str, n: int) -> int:
    """Bytes a reward kernel must read and write for ``n`` envs (float32 / int32 arrays, each touched once)."""
    lim = 2 * N_DOF * F32  # lower, upper
    return {
        "root_tracking_reward": (2 * 5 * n + n) * F32,  # root, root_ref -> r_root
        "torque_penalty": (N_DOF * n + n) * F32,  # tau -> r_tor
        "joint_limit_penalty": (N_DOF * n + n) * F32 + lim,  # q, limits -> r_lim
        "weighted_reward": (4 * n + 2 * n) * F32,  # r_cpd, r_root, r_tor, r_lim -> total, nonfinite
        # root, root_ref, tau, q, limits, r_cpd -> r_root, r_tor, r_lim, total, nonfinite
        "fused_reward": (2 * 5 * n + 2 * N_DOF * n + n + 5 * n) * F32 + lim,
        "compute_rewards": (2 * 5 * n + 2 * N_DOF * n + n + 5 * n) * F32 + lim,
    }[kernel]


REWARD_KERNELS = ("root_tracking_reward", "torque_penalty", "joint_limit_penalty", "weighted_reward", "fused_reward", "compute_rewards")
REWARD_OUTS = {
    "root_tracking_reward": ("r_root",),
    "torque_penalty": ("r_tor",),
    "joint_limit_penalty": ("r_lim",),
    "weighted_reward": ("total", "nonfinite"),
    "fused_reward": ("r_root", "r_tor", "r_lim", "total", "nonfinite"),
    "compute_rewards": ("r_root", "r_tor", "r_lim", "total", "nonfinite"),
}


def torch_reward_fns(weights):
    """Eager torch versions of the reward kernels (float32, the kernels' operations)."""
    import torch

    w_cpd, w_root, w_tor, w_lim = (float(w) for w in weights)
    two_pi, pi = 2.0 * math.pi, math.pi

    def root_tracking(root, root_ref):
        d = root - root_ref
        dh = d[:, 4]
        dh = dh - two_pi * torch.floor((dh + pi) / two_pi)
        err = torch.sqrt((d[:, :4] * d[:, :4]).sum(1) + dh * dh)
        return torch.exp(-err)

    def torque(tau):
        return -torch.sqrt((tau * tau).sum(1))

    def limits(q, lower, upper):
        inside = (q >= lower) & (q <= upper)
        return -(~inside).sum(1).to(q.dtype)

    def weighted(r_cpd, r_root, r_tor, r_lim):
        t = w_cpd * r_cpd + w_root * r_root + w_tor * r_tor + w_lim * r_lim
        fin = torch.isfinite(t)
        return torch.where(fin, t, torch.zeros_like(t)), (~fin).to(torch.int32)

    def fused(root, root_ref, tau, q, lower, upper, r_cpd):
        rr, rt, rl = root_tracking(root, root_ref), torque(tau), limits(q, lower, upper)
        total, bad = weighted(r_cpd, rr, rt, rl)
        return rr, rt, rl, total, bad

    return {"root_tracking_reward": root_tracking, "torque_penalty": torque, "joint_limit_penalty": limits,
            "weighted_reward": weighted, "fused_reward": fused, "compute_rewards": fused}


_ARGS = {
    "root_tracking_reward": ("root", "root_ref"),
    "torque_penalty": ("tau",),
    "joint_limit_penalty": ("q", "lower", "upper"),
    "weighted_reward": ("r_cpd", "r_root", "r_tor", "r_lim"),
    "fused_reward": ("root", "root_ref", "tau", "q", "lower", "upper", "r_cpd"),
    "compute_rewards": ("root", "root_ref", "tau", "q", "lower", "upper", "r_cpd"),
}


def _row(kernel: str, n: int, impl: str, t: dict, nbytes: int, copy: dict, against: str, diff: float, ok: bool,
         **extra) -> dict:
    """One result row: the timing ``t`` (:func:`time_call` / :func:`time_graph`), effective bandwidth and its share of
    the measured copy bandwidth, and the check against ``against``; ``ratio_vs_numpy`` is filled in later."""
    gbps = nbytes / t["time_s"] / 1e9
    return {"kernel": kernel, "num_envs": n, "impl": impl, **t, "bytes": nbytes, **extra, "gbps": gbps,
            "frac_copy_bw": gbps / copy["copy_gbps"], "ratio_vs_numpy": None, "check_against": against,
            "max_abs_diff": diff, "match": ok}


def _warp_reward_call(kernel: str, device: str, a: dict, n: int, weights) -> tuple[Callable, Callable]:
    import warp as wp

    from crossloco.kernels import rewards as rk
    from tests import reference_kernels as ref

    w = wp.vec4(*weights)
    out = {k: wp.zeros(n, dtype=float, device=device) for k in ("r_root", "r_tor", "r_lim", "total")}
    out["nonfinite"] = wp.zeros(n, dtype=wp.int32, device=device)
    if kernel == "root_tracking_reward":
        fn = lambda: wp.launch(ref.wp_root_tracking_reward, dim=n, inputs=[a["root"], a["root_ref"]], outputs=[out["r_root"]], device=device)
    elif kernel == "torque_penalty":
        fn = lambda: wp.launch(ref.wp_torque_penalty, dim=n, inputs=[a["tau"], 0], outputs=[out["r_tor"]], device=device)
    elif kernel == "joint_limit_penalty":
        fn = lambda: wp.launch(ref.wp_joint_limit_penalty, dim=n, inputs=[a["q"], a["lower"], a["upper"], 1.0, ref.LIM_HARD],
                               outputs=[out["r_lim"]], device=device)
    elif kernel == "weighted_reward":
        fn = lambda: wp.launch(ref.wp_weighted_reward, dim=n, inputs=[a["r_cpd"], a["r_root"], a["r_tor"], a["r_lim"], w],
                               outputs=[out["total"], out["nonfinite"]], device=device)
    elif kernel == "fused_reward":
        fn = lambda: wp.launch(
            rk.fused_reward, dim=n,
            inputs=[a["root"], a["root_ref"], a["tau"], a["q"], a["lower"], a["upper"], 1.0, ref.LIM_HARD, 0, a["r_cpd"], w],
            outputs=[out["r_root"], out["r_tor"], out["r_lim"], out["total"], out["nonfinite"]], device=device)
    else:
        fn = lambda: ref.wp_compute_rewards(a["root"], a["root_ref"], a["tau"], a["q"], a["lower"], a["upper"], a["r_cpd"],
                                            weights=weights, out=out)
    fn.outputs = out  # the graph benchmark clears them before its replays, then checks what the replays wrote
    return fn, lambda: {k: out[k].numpy() for k in REWARD_OUTS[kernel]}


def _numpy_reward_call(kernel: str, a: dict, weights) -> tuple[Callable, Callable]:
    from tests import reference_kernels as ref

    res = {}
    if kernel == "root_tracking_reward":
        def fn():
            res["r_root"] = ref.root_tracking_reward(a["root"], a["root_ref"])
    elif kernel == "torque_penalty":
        def fn():
            res["r_tor"] = ref.torque_penalty(a["tau"], 0)
    elif kernel == "joint_limit_penalty":
        def fn():
            res["r_lim"] = ref.joint_limit_penalty(a["q"], a["lower"], a["upper"], 1.0, 0)
    elif kernel == "weighted_reward":
        def fn():
            res["total"], res["nonfinite"] = ref.weighted_reward(a["r_cpd"], a["r_root"], a["r_tor"], a["r_lim"], weights)
    elif kernel == "fused_reward":
        def fn():
            res.update(ref.fused_reward(a["root"], a["root_ref"], a["tau"], a["q"], a["lower"], a["upper"], 1.0, 0, 0, a["r_cpd"], weights))
    else:
        def fn():
            res.update(ref.compute_rewards(a["root"], a["root_ref"], a["tau"], a["q"], a["lower"], a["upper"], a["r_cpd"], weights))
    return fn, lambda: {k: res[k] for k in REWARD_OUTS[kernel]}


def _torch_reward_call(kernel: str, fns: dict, a: dict) -> tuple[Callable, Callable]:
    f = fns[kernel]
    args = [a[k] for k in _ARGS[kernel]]
    res = {}

    def fn():
        r = f(*args)
        res["r"] = r if isinstance(r, tuple) else (r,)

    return fn, lambda: {k: v.detach().cpu().numpy() for k, v in zip(REWARD_OUTS[kernel], res["r"])}


def bench_rewards(device: str, sizes: list[int], repeats: int, min_time: float, use_compile: bool, copy_bytes: int, out_dir,
                  name: str = "rewards", log=print) -> dict:
    import torch
    import warp as wp

    from crossloco.kernels import rewards as rk
    from tests import reference_kernels as ref

    wp.init()
    wp.load_module(rk, device=device)
    wp.load_module(ref, device=device)
    wsync, tsync = syncs(device)
    tdev = torch.device("cpu") if wp.get_device(device).is_cpu else torch.device("cuda", wp.get_device(device).ordinal)
    weights = ref.PAPER_WEIGHTS
    info = machine_info(device)
    copy = copy_bandwidth(device, copy_bytes)
    cache = cache_bytes(device)
    log(f"copy bandwidth on {device}: {copy['copy_gbps']:.1f} GB/s (wp.copy {copy['warp_copy_gbps']:.1f}, torch copy_ {copy['torch_copy_gbps']:.1f})")
    notes = []
    eager = torch_reward_fns(weights)
    compiled = None
    if use_compile:
        try:
            compiled = {k: torch.compile(v, dynamic=True) for k, v in eager.items() if k != "compute_rewards"}
            compiled["compute_rewards"] = compiled["fused_reward"]
            x = torch.randn(8, 5, device=tdev)
            compiled["root_tracking_reward"](x, x)
        except Exception as e:  # no C++ compiler, unsupported platform, ...
            compiled = None
            notes.append(f"torch.compile skipped: {type(e).__name__}: {str(e).splitlines()[0][:200]}")
    else:
        notes.append("torch.compile not run (--no-compile or smoke mode)")
    rows = []
    for n in sizes:
        a_np = reward_inputs(n, seed=n)
        a_wp = {k: wp.array(v, dtype=wp.int32 if v.dtype == np.int32 else float, device=device) for k, v in a_np.items()}
        a_t = {k: torch.from_numpy(v).to(tdev) for k, v in a_np.items()}
        for kernel in REWARD_KERNELS:
            nbytes = reward_bytes(kernel, n)
            calls = {"warp": (_warp_reward_call(kernel, device, a_wp, n, weights), wsync),
                     "torch": (_torch_reward_call(kernel, eager, a_t), tsync),
                     "numpy": (_numpy_reward_call(kernel, a_np, weights), lambda: None)}
            if compiled is not None:
                calls["torch.compile"] = (_torch_reward_call(kernel, compiled, a_t), tsync)
            outs = {}
            for impl, ((fn, result), sync) in calls.items():
                try:
                    fn()
                    sync()
                except Exception as e:
                    if impl != "torch.compile":
                        raise
                    notes.append(f"torch.compile failed on {kernel}: {type(e).__name__}")
                    continue
                outs[impl] = result()
            timed = {}
            for impl in IMPLS:
                if impl not in outs:
                    continue
                (fn, _), sync = calls[impl]
                t = time_call(fn, sync, repeats, min_time)
                against = "numpy" if impl == "warp" else "warp"
                diff, ok = compare(outs[impl], outs[against])
                timed[impl] = t["time_s"]
                rows.append(_row(kernel, n, impl, t, nbytes, copy, against, diff, ok))
            # graph replay: CUDA graphs, or Warp's recorded launches (APIC) on the CPU, cycling over copies of
            # the arrays so the replay's working set is beyond the cache (bandwidth from memory, not from L2)
            try:
                copies = [_warp_reward_call(kernel, device, {k: wp.clone(v) for k, v in a_wp.items()}, n, weights)
                          for _ in range(graph_copies(nbytes, cache) - 1)]
                copies.insert(0, calls["warp"][0])
                for fn, _ in copies:
                    for arr in fn.outputs.values():
                        arr.fill_(-1)
                t = time_graph([fn for fn, _ in copies], device, repeats)
                checks = [compare(result(), outs["numpy"]) for _, result in copies]
                diff, ok = max(c[0] for c in checks), all(c[1] for c in checks)
                del copies
                timed[GRAPH] = t["time_s"]
                rows.append(_row(kernel, n, GRAPH, t, nbytes, copy, "numpy", diff, ok, working_set_bytes=nbytes * t["copies"]))
            except Exception as e:  # a benchmark that cannot capture keeps its other columns
                notes.append(f"graph timing failed on {kernel}: {type(e).__name__}: {str(e).splitlines()[0][:160]}")
            for r in rows:
                if r["kernel"] == kernel and r["num_envs"] == n:
                    r["ratio_vs_numpy"] = r["time_s"] / timed["numpy"]
            log(f"  {kernel:22s} N={n:>7,}  " + "  ".join(f"{i} {timed[i] * 1e6:9.1f} us" for i in (*IMPLS, GRAPH) if i in timed))
        del a_wp, a_t
    table = reward_table(rows, wp.get_device(device).is_cuda)
    intro = [f"device: {info['device_name']} ({device}); {info['cpu_count']} host cores, torch threads {info['torch_threads']}",
             versions_line(info),
             copy_line(copy) + f" (wp.copy {copy['warp_copy_gbps']:.1f}, torch copy_ {copy['torch_copy_gbps']:.1f})",
             f"time per call: median of {repeats} repeats of back-to-back calls between device syncs; Warp / NumPy = time ratio (< 1: Warp faster)",
             f"{GRAPH}: 100 Warp launches captured in one graph (a CUDA graph; on the CPU Warp's recorded replay) and "
             "replayed: the kernels without the host cost of a Python wp.launch (~20-30 us on CUDA, which bounds the "
             "per-call column at every N there); the training step is replayed the same way",
             f"{GRAPH} working set: the launches cycle over copies of their arrays (up to 100) so one replay touches at "
             f"least 2 x the {cache / 2**20:.0f} MiB cache where N allows ('graph working set' column); below that "
             "the inputs stay cache-resident and the GB/s is the cache's, not memory's",
             "NumPy = tests/reference_kernels.py (float64 inside, float32 out); paper settings (hard limits, -||tau||)",
             *notes]
    payload = {"benchmark": "rewards", "meta": {**info, "copy": copy, "sizes": sizes, "rtol": RTOL, "atol": ATOL, "notes": notes},
               "columns": REWARD_COLUMNS, "rows": rows}
    write_outputs(out_dir, name, f"Reward kernels ({device})", intro, table, payload, log=log)
    return payload


def _pivot(rows, keys, impls):
    groups = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), {})[r["impl"]] = r
    return groups


def reward_table(rows: list[dict], cuda: bool) -> str:
    impls = [i for i in (*IMPLS, GRAPH) if any(r["impl"] == i for r in rows)]
    header = ["kernel", "envs", "bytes"]
    for i in impls:
        header += [f"{i} µs", f"{i} GB/s"]
    header += ["Warp / NumPy", "Warp % of copy" if cuda else "Warp % of memcpy"]
    header += ["graph working set", "graph % of copy"] if GRAPH in impls else []
    header += ["all match"]
    out = []
    for (kernel, n), g in _pivot(rows, ("kernel", "num_envs"), impls).items():
        line = [kernel, n, _bytes(g["warp"]["bytes"])]
        for i in impls:
            r = g.get(i)
            line += [r["time_s"] * 1e6 if r else None, r["gbps"] if r else None]
        line += [f"{g['warp']['ratio_vs_numpy']:.2f}", f"{100 * g['warp']['frac_copy_bw']:.1f}%"]
        if GRAPH in impls:
            r = g.get(GRAPH)
            line += [_bytes(r["working_set_bytes"]) if r else None, f"{100 * r['frac_copy_bw']:.1f}%" if r else None]
        line += ["yes" if all(r["match"] for r in g.values()) else "**NO**"]
        out.append(line)
    return markdown_table(header, out)


def _bytes(b: int) -> str:
    return f"{b / 2**20:.1f} MiB" if b >= 2**20 else f"{b / 2**10:.0f} KiB"


# ---------------------------------------------------------------------------------------------- observations

COORDS, DOFS = 19, 18
ROOT_COM = (0.008465, 0.004045, -0.000763)  # a trunk COM offset of the order of the Aliengo's


def observation_inputs(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Newton-layout state of ``n`` robots: joint_q (N*19) = [p, quat xyzw, 12 joints], joint_qd (N*18).

    Headings anywhere, roll/pitch within +-0.5 rad (the heading-free quaternion stays away from w = 0); the
    joint columns are gathered through a shuffled ``joint_coord`` / ``joint_dof`` as for an importer's order.
    """
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-math.pi, math.pi, n)
    roll, pitch = rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n)
    cy, sy, cp, sp, cr, sr = np.cos(yaw / 2), np.sin(yaw / 2), np.cos(pitch / 2), np.sin(pitch / 2), np.cos(roll / 2), np.sin(roll / 2)
    quat = np.stack([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy], 1)
    q = np.zeros((n, COORDS))
    q[:, :3] = rng.normal(0.0, 3.0, (n, 3))
    q[:, 3:7] = quat
    q[:, 7:] = rng.uniform(-2.0, 2.0, (n, 12))
    qd = rng.normal(0.0, 1.0, (n, DOFS))
    perm = rng.permutation(12)
    return {
        "joint_q": q.astype(np.float32).reshape(-1),
        "joint_qd": qd.astype(np.float32).reshape(-1),
        "joint_coord": (7 + perm).astype(np.int32),
        "joint_dof": (6 + perm).astype(np.int32),
        "env_origin": rng.normal(0.0, 10.0, (n, 3)).astype(np.float32),
        "prev_action": rng.uniform(-1.0, 1.0, (n, 12)).astype(np.float32),
    }


def _qmul(a, b):  # xyzw, (..., 4)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], -1)


def _qrot(q, v):  # rotate v (..., 3) by unit q (..., 4) xyzw
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def numpy_robot_observations(joint_q, joint_qd, joint_coord, joint_dof, root_com, env_origin, prev_action):
    """Vectorised NumPy version of ``robot_observations`` (float64 inside): returns ``{"s_r", "root"}``."""
    n = prev_action.shape[0]
    q = joint_q.reshape(n, COORDS).astype(np.float64)
    qd = joint_qd.reshape(n, DOFS).astype(np.float64)
    rot = q[:, 3:7] / np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    x, y, z, w = rot.T
    psi = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
    zero = np.zeros(n)
    yaw_inv = np.stack([zero, zero, -np.sin(psi / 2), np.cos(psi / 2)], 1)
    local = _qmul(yaw_inv, rot)
    local *= np.where(local[:, 3:4] < 0, -1.0, 1.0)
    omega = qd[:, 3:6]
    v_origin = qd[:, :3] - np.cross(omega, _qrot(rot, np.broadcast_to(np.asarray(root_com, np.float64), (n, 3))))
    s_r = np.concatenate([q[:, 2:3], local, q[:, joint_coord], _qrot(yaw_inv, v_origin), _qrot(yaw_inv, omega),
                          qd[:, joint_dof], prev_action], axis=1)
    root = np.stack([q[:, 0] - env_origin[:, 0], q[:, 1] - env_origin[:, 1], v_origin[:, 0], v_origin[:, 1], psi], 1)
    return {"s_r": s_r.astype(np.float32), "root": root.astype(np.float32)}


def observation_bytes(n: int) -> int:
    # joint_q (19), joint_qd (18), env_origin (3), prev_action (12) -> s_r (47), root (5); + joint_coord/dof
    return (COORDS + DOFS + 3 + 12 + 47 + 5) * F32 * n + 2 * 12 * F32


def numpy_features(table, traj, clip_start, clip_len, env_clip, env_frame, offsets):
    """Vectorised NumPy version of ``crossloco.kernels.motion.human_features``: ``x_h`` (N, 47 K), float32."""
    first = clip_start[env_clip]
    length = clip_len[env_clip]
    f = env_frame
    g = np.minimum(f[:, None].astype(np.float32) + offsets[None, :].astype(np.float32), (length - 1)[:, None].astype(np.float32))
    g0 = np.floor(g).astype(np.int64)
    g1 = np.minimum(g0 + 1, (length - 1)[:, None])
    a = (g - g0)[..., None]
    rows = (1.0 - a) * table[first[:, None] + g0] + a * table[first[:, None] + g1]  # (N, K, 47)
    rows[..., 1:5] /= np.linalg.norm(rows[..., 1:5], axis=-1, keepdims=True)
    psi = traj[first + f, 4][:, None, None]
    vel = rows[..., 23:].reshape(len(f), -1, 8, 3)
    c, s = np.cos(psi), np.sin(psi)
    vx, vy = vel[..., 0].copy(), vel[..., 1].copy()
    vel[..., 0] = c * vx + s * vy
    vel[..., 1] = c * vy - s * vx
    rows[..., 23:] = vel.reshape(len(f), -1, 24)
    return rows.reshape(len(f), -1).astype(np.float32)


def numpy_reference_frame(table, traj, clip_start, clip_len, clip_scale, env_clip, env_frame, env_anchor, ahead):
    """Vectorised NumPy version of ``crossloco.kernels.motion.reference_frame``: ``{"root_ref", "p_h"}``."""
    first = clip_start[env_clip]
    r = first + np.minimum(env_frame + ahead, clip_len[env_clip] - 1)
    r0 = first + env_anchor
    s = clip_scale[env_clip]
    psi0 = traj[r0, 4]
    c, sn = np.cos(psi0), np.sin(psi0)
    dx, dy = traj[r, 0] - traj[r0, 0], traj[r, 1] - traj[r0, 1]
    vx, vy = traj[r, 2], traj[r, 3]
    dh = traj[r, 4] - psi0
    root_ref = np.stack([s * (c * dx + sn * dy), s * (c * dy - sn * dx), s * (c * vx + sn * vy), s * (c * vy - sn * vx),
                         np.arctan2(np.sin(dh), np.cos(dh))], 1)
    return {"root_ref": root_ref.astype(np.float32), "p_h": table[r, :23].astype(np.float32)}


def features_bytes(n: int, k: int) -> int:
    # env_clip, env_frame, clip_start[c], clip_len[c]; per offset: 2 table rows (47) read, 47 written; heading
    return n * (4 * F32 + k * (2 * 47 + 47) * F32 + F32) + k * F32


def reference_bytes(n: int) -> int:
    # env_clip, env_frame, env_anchor, clip_start/len/scale[c]; traj rows r and r0 (5 each); table row r (23)
    # -> root_ref (5), p_h (23)
    return n * (6 + 10 + 23 + 5 + 23) * F32


def bench_observations(device: str, sizes: list[int], repeats: int, min_time: float, copy_bytes: int, out_dir,
                       name: str = "observations", log=print, verify_sample: int = 32) -> dict:
    import torch
    import warp as wp

    from crossloco.kernels import observations as ok
    from crossloco.motion.clips import default_motions
    from crossloco.motion.human import human_feature, reference_root
    from crossloco.sim.motion_library import MotionLibrary

    wp.init()
    wp.load_module(ok, device=device)
    wsync, tsync = syncs(device)

    def sync():
        wsync()
        tsync()

    info = machine_info(device)
    copy = copy_bandwidth(device, copy_bytes)
    lib = MotionLibrary.from_path(default_motions(), device=device)
    table_np, traj_np = lib.table.numpy(), lib.traj.numpy()
    K = len(lib.offsets_frames)
    notes = [f"motion library: {lib.num_clips} clips of data/synthetic, {len(table_np):,} frames, x_h = {K} x 47 per env"]
    rows = []

    def add(what, n, impl, t, nbytes, diff, ok_, against):
        rows.append(_row(what, n, impl, t, nbytes, copy, against, diff, ok_))

    for n in sizes:
        # --- robot_observations
        a = observation_inputs(n, seed=n)
        w = {k: wp.array(v, dtype=int if v.dtype == np.int32 else (wp.vec3 if k == "env_origin" else float), device=device)
             for k, v in a.items()}
        s_r = wp.zeros((n, 47), dtype=float, device=device)
        root = wp.zeros((n, 5), dtype=float, device=device)
        com = wp.vec3(*ROOT_COM)

        def warp_obs():
            wp.launch(ok.robot_observations, dim=n,
                      inputs=[w["joint_q"], w["joint_qd"], COORDS, DOFS, w["joint_coord"], w["joint_dof"], com, w["env_origin"], w["prev_action"]],
                      outputs=[s_r, root], device=device)

        res = {}

        def numpy_obs():
            res.update(numpy_robot_observations(a["joint_q"], a["joint_qd"], a["joint_coord"], a["joint_dof"], ROOT_COM,
                                                a["env_origin"], a["prev_action"]))

        warp_obs()
        wsync()
        numpy_obs()
        got = {"s_r": s_r.numpy(), "root": root.numpy()}
        diff, good = compare(got, res, angles={"root": [4]})
        nb = observation_bytes(n)
        tw = time_call(warp_obs, wsync, repeats, min_time)
        tn = time_call(numpy_obs, lambda: None, repeats, min_time)
        add("robot_observations", n, "warp", tw, nb, diff, good, "numpy")
        add("robot_observations", n, "numpy", tn, nb, diff, good, "warp")
        del w, s_r, root

        # --- motion library: x_h gather and the s̄_root / p_h lookup
        lib.bind(n, seed=0)
        gen = torch.Generator().manual_seed(n)
        # spread the envs over their clips (bind starts them at sampled start frames; move some on)
        lib.advance(torch.zeros(n, dtype=torch.bool, device=lib.torch_device))
        clip_np = lib.clip_t.cpu().numpy()
        frame_np = (lib.frame_t.cpu().numpy() + torch.randint(0, 40, (n,), generator=gen).numpy()).astype(np.int32)
        frame_np = np.minimum(frame_np, lib.clip_len_np[clip_np] - 1).astype(np.int32)
        lib.frame_t.copy_(torch.from_numpy(frame_np).to(lib.torch_device))
        anchor_np = lib.anchor_t.cpu().numpy()
        cs, cl, sc = lib.clip_start_np.astype(np.int64), lib.clip_len_np.astype(np.int64), lib.clip_scale_np.astype(np.float32)
        offs = lib.offsets_frames.astype(np.float32)
        x_h = lib.features().detach().cpu().numpy().copy()
        rr, ph = (t.detach().cpu().numpy().copy() for t in lib.reference(1))
        res = {}

        def numpy_feat():
            res["x_h"] = numpy_features(table_np, traj_np, cs, cl, clip_np, frame_np, offs)

        def numpy_ref():
            res.update(numpy_reference_frame(table_np, traj_np, cs, cl, sc, clip_np, frame_np, anchor_np, 1))

        numpy_feat()
        numpy_ref()
        d_f, ok_f = compare({"x_h": x_h}, {"x_h": res["x_h"]})
        d_r, ok_r = compare({"root_ref": rr, "p_h": ph}, {"root_ref": res["root_ref"], "p_h": res["p_h"]}, angles={"root_ref": [4]})
        # the vectorised NumPy versions against the project's per-env references (crossloco.motion.human)
        for i in np.linspace(0, n - 1, min(n, verify_sample)).astype(int):
            c = lib.clips[clip_np[i]]
            s0, ln = cs[clip_np[i]], cl[clip_np[i]]
            tab, tr = table_np[s0:s0 + ln], traj_np[s0:s0 + ln]
            d1, o1 = compare({"x": res["x_h"][i][None]}, {"x": human_feature(tab, tr[:, 4], int(frame_np[i]), lib.offsets_frames)[None]})
            nxt = min(int(frame_np[i]) + 1, c.num_frames - 1)
            d2, o2 = compare({"x": res["root_ref"][i][None]}, {"x": reference_root(tr, nxt, int(anchor_np[i]), float(sc[clip_np[i]]))[None]},
                             angles={"x": [4]})
            d_f, ok_f = max(d_f, d1), ok_f and o1
            d_r, ok_r = max(d_r, d2), ok_r and o2
        feat_b, ref_b = features_bytes(n, K), reference_bytes(n)
        add("motion x_h features()", n, "warp", time_call(lib.features, sync, repeats, min_time), feat_b, d_f, ok_f, "numpy")
        add("motion x_h features()", n, "numpy", time_call(numpy_feat, lambda: None, repeats, min_time), feat_b, d_f, ok_f, "warp")
        add("motion reference(1)", n, "warp", time_call(lambda: lib.reference(1), sync, repeats, min_time), ref_b, d_r, ok_r, "numpy")
        add("motion reference(1)", n, "numpy", time_call(numpy_ref, lambda: None, repeats, min_time), ref_b, d_r, ok_r, "warp")
        for what in ("robot_observations", "motion x_h features()", "motion reference(1)"):
            g = {r["impl"]: r for r in rows if r["kernel"] == what and r["num_envs"] == n}
            for r in g.values():
                r["ratio_vs_numpy"] = r["time_s"] / g["numpy"]["time_s"]
            log(f"  {what:22s} N={n:>7,}  " + "  ".join(f"{i} {r['time_s'] * 1e6:9.1f} us" for i, r in g.items()))
    table = reward_table(rows, wp.get_device(device).is_cuda)
    intro = [f"device: {info['device_name']} ({device}); {info['cpu_count']} host cores",
             versions_line(info),
             copy_line(copy),
             f"time per call: median of {repeats} repeats; NumPy = vectorised versions written for this benchmark "
             f"(checked against crossloco.motion.human's per-env references on {verify_sample} envs)",
             "bytes: the arrays each kernel reads and writes once; the clip table is small and cached, so motion GB/s is logical traffic",
             *notes]
    payload = {"benchmark": "observations", "meta": {**info, "copy": copy, "sizes": sizes, "rtol": RTOL, "atol": ATOL, "notes": notes},
               "columns": OBS_COLUMNS, "rows": rows}
    write_outputs(out_dir, name, f"Observation assembly and motion library ({device})", intro, table, payload, log=log)
    return payload
