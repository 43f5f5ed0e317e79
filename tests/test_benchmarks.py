"""``python -m benchmarks smoke``: every benchmark runs at a tiny size, writes its columns, and times correct code."""

import json
import math
import subprocess
import sys

import pytest

from .conftest import REPO

REWARD_COLUMNS = ["kernel", "num_envs", "impl", "time_s", "time_min_s", "calls_per_repeat", "repeats", "bytes", "gbps",
                  "frac_copy_bw", "ratio_vs_numpy", "check_against", "max_abs_diff", "match"]
STEP_COLUMNS = ["num_envs", "build_s", "zero_sps", "random_sps", "physics_sps", "resets_per_step", "overflows", "ratio",
                "zero_step_s", "random_step_s", "physics_step_s"]
REWARD_KERNELS = {"root_tracking_reward", "torque_penalty", "joint_limit_penalty", "weighted_reward", "fused_reward", "compute_rewards"}
OBS_KERNELS = {"robot_observations", "motion x_h features()", "motion reference(1)"}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    # run as a user would, from the repo root: `benchmarks` is a plain folder, not an installed package
    p = subprocess.run([sys.executable, "-m", "benchmarks", "smoke", "--device", "cpu", "--out", str(out)],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return out, p.stdout


def _load(out, name):
    md = (out / f"smoke_{name}.md").read_text()
    data = json.loads((out / f"smoke_{name}.json").read_text())
    assert data["benchmark"] == name and data["rows"]
    return md, data


def _positive(x):
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


@pytest.mark.parametrize("name,kernels", [("rewards", REWARD_KERNELS), ("observations", OBS_KERNELS)])
def test_kernel_benchmarks_have_every_column_and_match(smoke, name, kernels):
    out, stdout = smoke
    md, data = _load(out, name)
    assert "| kernel | envs |" in md and "| kernel | envs |" in stdout
    rows = data["rows"]
    assert {r["kernel"] for r in rows} == kernels
    impls = {"warp", "warp graph", "torch", "numpy"} if name == "rewards" else {"warp", "numpy"}
    for k in kernels:
        assert impls <= {r["impl"] for r in rows if r["kernel"] == k}, k
    for r in rows:
        missing = [c for c in REWARD_COLUMNS if c not in r or r[c] is None]
        assert not missing, (r["kernel"], r["impl"], missing)
        for c in ("time_s", "time_min_s", "bytes", "gbps", "frac_copy_bw", "ratio_vs_numpy"):
            assert _positive(r[c]), (r["kernel"], r["impl"], c, r[c])
        assert r["num_envs"] == 256
        # the timed implementations computed the same values as Warp (Warp's own row: as NumPy)
        assert r["match"] is True and r["max_abs_diff"] <= 1e-3, (r["kernel"], r["impl"], r["max_abs_diff"])
        assert r["check_against"] == ("numpy" if r["impl"] in ("warp", "warp graph") else "warp")
        if r["impl"] == "warp graph":  # 256 envs are small: one copy per launch, every copy's output checked
            assert r["copies"] == 100 and r["working_set_bytes"] == 100 * r["bytes"]
    assert data["meta"]["copy"]["copy_gbps"] > 0
    if name == "rewards":
        assert "| graph working set |" in md


def test_graph_copies_exceed_the_cache():
    from benchmarks.common import graph_copies

    mib = 2**20
    assert graph_copies(40 * mib, 50 * mib) == 3  # 256k envs of the fused reward on an H100/H200: 120 MiB a replay
    assert graph_copies(100 * mib, 50 * mib) == 1
    assert graph_copies(160 * 1024, 50 * mib) == 100  # 1k envs: capped at one copy per launch (16 MiB, cache-resident)


def test_step_benchmark_has_every_column(smoke):
    out, _ = smoke
    md, data = _load(out, "step")
    assert "| envs | step, zero actions |" in md
    for r in data["rows"]:
        missing = [c for c in STEP_COLUMNS if c not in r or r[c] is None]
        assert not missing, missing
        for c in ("build_s", "zero_sps", "random_sps", "physics_sps", "zero_step_s", "random_step_s", "physics_step_s"):
            assert _positive(r[c]), (c, r[c])
        assert r["overflows"] == 0


def test_iteration_benchmark_breaks_the_iteration_down(smoke):
    from benchmarks.iteration import KERNELS_PIECE

    out, _ = smoke
    md, data = _load(out, "iteration")
    assert "| envs | piece | ms / iteration |" in md
    rows = data["rows"]
    pieces = {r["piece"]: r for r in rows}
    total = pieces.pop("iteration")
    kernels = pieces.pop(KERNELS_PIECE)  # a part of the env step, outside the sum
    step = pieces["env step (physics + Warp reward/observation/termination kernels)"]
    assert 0 < kernels["ms_per_iteration"] < step["ms_per_iteration"]
    assert _positive(total["ms_per_iteration"]) and _positive(total["env_steps_per_s"])
    assert {"PPO update", "mapper update", "policy + critic inference"} <= set(pieces)
    assert all(r["ms_per_iteration"] >= 0 for r in pieces.values())
    assert all(_positive(pieces[k]["ms_per_iteration"]) for k in ("PPO update", "mapper update"))
    # the timed pieces account for the iteration (they are timed apart, so allow for noise)
    assert 0.5 < sum(r["ms_per_iteration"] for r in pieces.values()) / total["ms_per_iteration"] < 2.0
    assert (out / "smoke_iteration.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the stacked bar chart


def _piece_rows(n, **ms):
    from benchmarks.chart import STEP_PIECE
    from benchmarks.iteration import KERNELS_PIECE

    names = {"iteration": "iteration", "step": STEP_PIECE, "kernels": KERNELS_PIECE, "infer": "policy + critic inference",
             "rcpd": "r_cpd (mappers, torch)", "mupd": "mapper update", "motion": "motion library (x_h, s_root, p_h kernels)",
             "ppo": "PPO update", "other": "other (storage, statistics, bookkeeping)"}
    return [{"num_envs": n, "piece": names[k], "ms_per_iteration": v, "env_steps_per_s": 24 * n / v * 1e3 if k == "iteration" else None,
             "peak_mem_bytes_per_env": 2048.0 if k == "iteration" else None} for k, v in ms.items()]


def test_chart_groups_the_pieces_into_what_bounds_them(tmp_path):
    """Physics is the env step less its own kernels; the mappers are r_cpd plus their update; sizes merge over
    files with the later file winning; a file of another benchmark is refused by name."""
    from benchmarks.chart import main, read_rows, shares

    a = _piece_rows(4096, iteration=100.0, step=60.0, kernels=15.0, infer=10.0, rcpd=4.0, mupd=6.0, motion=3.0, ppo=12.0, other=5.0)
    b = _piece_rows(16384, iteration=300.0, step=200.0, kernels=20.0, infer=30.0, rcpd=8.0, mupd=10.0, motion=5.0, ppo=40.0, other=7.0)
    t = shares(a + b)
    assert list(t) == [4096, 16384]
    assert t[4096]["ms"] == {"physics": 45.0, "env kernels": 15.0, "policy inference": 10.0, "mappers": 10.0,
                             "motion library": 3.0, "PPO update": 12.0, "host, bookkeeping": 5.0}
    assert t[16384]["ms"]["physics"] == 180.0 and abs(t[16384]["env_steps_per_s"] - 24 * 16384 / 0.3) < 1e-6
    f1, f2, bad = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "bad.json"
    f1.write_text(json.dumps({"benchmark": "iteration", "meta": {"device_name": "H100"}, "rows": a + b}))
    later = _piece_rows(16384, iteration=250.0, step=150.0, kernels=20.0, infer=30.0)
    f2.write_text(json.dumps({"benchmark": "iteration", "meta": {"device_name": "H100"}, "rows": later}))
    rows, devices = read_rows([f1, f2])
    assert devices == "H100" and shares(rows)[16384]["iteration_ms"] == 250.0 and shares(rows)[4096]["iteration_ms"] == 100.0
    assert main([str(f1), str(f2), "--out", str(tmp_path / "c.png")]) == 0 and (tmp_path / "c.png").stat().st_size > 1000
    bad.write_text(json.dumps({"benchmark": "step", "rows": []}))
    assert main([str(bad), "--out", str(tmp_path / "d.png")]) == 2 and not (tmp_path / "d.png").exists()
    with pytest.raises(ValueError, match="16 envs: no"):
        shares(_piece_rows(16, iteration=1.0, step=0.5))


def test_comparison_catches_wrong_values():
    """The check the benchmarks rely on flags a wrong result and treats headings modulo 2 pi."""
    import numpy as np

    sys.path.insert(0, str(REPO))
    from benchmarks.kernels import compare

    a = np.zeros((4, 5), np.float32)
    assert compare({"x": a}, {"x": a})[1]
    b = a.copy()
    b[2, 1] = 1e-3
    assert not compare({"x": a}, {"x": b})[1]
    c = a.copy()
    c[:, 4], a[:, 4] = math.pi, -math.pi
    assert not compare({"x": a}, {"x": c})[1]
    assert compare({"x": a}, {"x": c}, angles={"x": [4]})[1]


def test_throughput_record_reads_a_real_training_run(tmp_path):
    """benchmarks.throughput on 4 CPU envs: the record's rate is the median of the run's own metrics.csv rates after
    the warm-up, and its split adds up to the iteration."""
    import csv
    import json
    import statistics

    from benchmarks.throughput import main, training_row

    assert main(["--device", "cpu", "--num-envs", "4", "--iterations", "2", "--warmup", "1", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "throughput.json").read_text())
    (row,) = record["rows"]
    assert record["meta"]["git_commit"] is not None and record["meta"]["warp"]
    assert row["num_envs"] == 4 and row["iterations_timed"] == 2 and row["exit_code"] == 0
    assert row["overflow_warnings"] == 0 and row["nonfinite_stops"] == 0 and row["physics_steps_per_s"] > 0
    split = row["split_ms"]
    assert sum(split[k] for k in ("rollout", "ppo", "mappers", "other")) >= split["iteration"] * 0.999
    # the median against the run's own file, read independently
    run = tmp_path / "again"
    again = training_row(4, "cpu", None, iterations=2, warmup=1, run_dir=run)
    rates = [float(r["steps_per_s"]) for r in csv.DictReader(open(run / "metrics.csv")) if int(r["iteration"]) > 1]
    assert again["end_to_end_steps_per_s"] == statistics.median(rates) and len(rates) == 2
