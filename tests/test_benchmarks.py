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
