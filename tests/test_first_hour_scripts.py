"""Every script in benchmarks/ runs in its smoke mode, as a user would start it (from the repository root), so a
script that falls behind the code (e.g. a policy input it builds by hand) fails here instead of on a user."""

import re
import subprocess
import sys

import pytest

from .conftest import REPO

# script -> its smoke command line, or the test file that already runs it
SMOKE = {
    "__main__.py": "tests/test_benchmarks.py",  # python -m benchmarks smoke, and its tables checked
    "bench_bvh.py": ["--smoke"],
    "bench_drive.py": ["--smoke"],
    "bench_update.py": ["--smoke"],
    "chart.py": "tests/test_benchmarks.py",  # its main() on merged iteration files, and the smoke run's chart
    "rollout_ops.py": "tests/test_rollout_ops.py",  # its main() at 2 envs, the counts checked
    "sweep_rate.py": "tests/test_sweep_rate.py",  # its main() on metrics.csv files with known clocks
    "throughput.py": "tests/test_benchmarks.py",  # its main() on 4 CPU envs, against the run's own metrics.csv
}


def _scripts() -> set[str]:
    return {p.name for p in (REPO / "benchmarks").glob("*.py") if re.search(r"^if __name__ == .__main__.:", p.read_text(), re.M)}


def test_every_benchmark_script_has_a_smoke_run():
    assert _scripts() == set(SMOKE), "give each benchmarks/*.py script a smoke command here"
    for name, how in SMOKE.items():
        if isinstance(how, str):  # that file runs `python -m benchmarks smoke`, or the script's own main()
            text = (REPO / how).read_text()
            runs_main = re.search(rf"from benchmarks(\.{name[:-3]} import main| import {name[:-3]})\b", text)
            assert re.search(r'"-m", "benchmarks", "smoke"', text) or runs_main, (name, how)


@pytest.mark.parametrize("script", [k for k, v in SMOKE.items() if isinstance(v, list)])
def test_benchmark_script_smoke(script, tmp_path):
    args = [*SMOKE[script], "--quiet"]
    if script == "bench_update.py":
        args += ["--out", str(tmp_path / "run")]
    p = subprocess.run([sys.executable, f"benchmarks/{script}", *args], cwd=REPO, capture_output=True, text=True,
                       timeout=600)
    out = p.stdout + p.stderr
    assert p.returncode == 0 and "Traceback" not in out, out[-3000:]
    expected = {"bench_bvh.py": r"total +[\d.]+ s", "bench_drive.py": r"\| \*\*all\*\* \| \d+ \|",
                "bench_update.py": r"samples per iteration"}[script]
    assert re.search(expected, p.stdout), p.stdout[-2000:]
    assert "%|" not in out  # --quiet (and no terminal): no progress bars


def test_bench_drive_builds_the_input_its_policy_takes():
    """The latency part lays the input out as the policy's config says: 238 for the shipped policy (e_root)."""
    sys.path.insert(0, str(REPO))
    from benchmarks.bench_drive import input_layout

    from crossloco.learn.checkpoint import load_policy

    cfg, policy, _ = load_policy(REPO / "data" / "checkpoints" / "crossloco_synthetic.pt")
    layout = input_layout(cfg, policy)
    assert layout["size"] == policy.actor[0].in_features == 238
    assert layout["groups"]["x_h"] == [47, 235] and layout["groups"]["e_root"] == [235, 238]
    cfg.env.observe_root_error = False  # a config that does not match the weights is refused, not run
    with pytest.raises(SystemExit, match="238 inputs"):
        input_layout(cfg, policy)
