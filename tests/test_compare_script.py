"""benchmarks/gpu_compare.sh on the CPU: the presets train side by side, resume, and their policy files are all
taken at the last iteration every preset saved (the device sessions depend on it)."""

import json
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "gpu_compare.sh"


def _run(tmp_path, minutes, iterations, *presets, stagger=True):
    env = {**os.environ, "STAGGER": "1" if stagger else "0", "DEVICE": "cpu", "NUM_ENVS": "4", "SAVE_INTERVAL": "2",
           "PYTHON": sys.executable, "MOTIONS": str(REPO / "data" / "synthetic"), "RUNS": str(tmp_path / "runs"), "OUT": str(tmp_path / "out")}
    (tmp_path / "out").mkdir(exist_ok=True)
    r = subprocess.run(["bash", str(SCRIPT), str(minutes), str(iterations), *presets], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def _iteration(path):
    from crossloco.learn.checkpoint import load

    return load(path)["iteration"]


def test_side_by_side_runs_resume_and_export_at_a_common_iteration(tmp_path):
    out = tmp_path / "out"
    small = ("+network.actor_hidden=[32,32]+network.critic_hidden=[32,32]+network.mapper_hidden=[32,32]"
             "+ppo.num_steps_per_env=4")  # fast: the script, not the learning, is under test
    plain_spec = "crossloco=crossloco" + small
    own = tmp_path / "own_clips"  # a run with its own motion folder (motion.motions) instead of MOTIONS
    own.mkdir()
    for clip in ("walk", "run", "turn_left", "sway"):
        shutil.copy(REPO / "data" / "synthetic" / f"{clip}.bvh", own)
    variant = f"tonly=task-only+ppo.entropy_coef=0.01+env.reward.w_tor=0.0+motion.motions={own}" + small  # NAME=PRESET+KV
    _run(tmp_path, 100, 3, plain_spec, variant)
    assert _iteration(out / "crossloco.pt") == 3 and _iteration(out / "tonly.pt") == 3
    cfg = json.loads((tmp_path / "runs" / "tonly" / "config.json").read_text())
    assert cfg["preset"] == "task-only" and cfg["ppo"]["entropy_coef"] == 0.01 and cfg["env"]["reward"]["w_tor"] == 0.0
    assert cfg["env"]["reward"]["w_cpd"] == 0.0  # the preset's own settings stay
    assert cfg["motion"]["motions"] == str(own)
    assert cfg["motion"]["train_clips"] and set(cfg["motion"]["train_clips"]) <= {"walk", "run", "turn_left", "sway"}
    plain = json.loads((tmp_path / "runs" / "crossloco" / "config.json").read_text())
    assert plain["ppo"]["entropy_coef"] == 0.003
    assert plain["motion"]["motions"] == str(REPO / "data" / "synthetic")  # the others keep MOTIONS
    with tarfile.open(out / "results.tgz") as tar:
        names = set(tar.getnames())
    for p in ("crossloco", "tonly"):
        assert {f"{p}/metrics.csv", f"{p}/config.json", f"{p}/train.log", f"{p}/training.png"} <= names
        assert not any(n.startswith(f"{p}/checkpoints") for n in names)  # checkpoints stay on the machine
    _run(tmp_path, 100, 4, plain_spec, stagger=False)  # crossloco runs ahead to 4; the kernel cache is warm now
    # a time-limited piece: each stops after one more iteration, crossloco at 5 (saved off the 2-grid), tonly at 4
    text = _run(tmp_path, 0.001, 100, plain_spec, variant, stagger=False)
    assert "resumed at iteration 4" in (tmp_path / "runs" / "crossloco" / "train.log").read_text()
    assert (tmp_path / "runs" / "crossloco" / "checkpoints" / "ckpt_000005.pt").is_file()
    assert "policies at iteration 4" in text
    assert _iteration(out / "crossloco.pt") == 4 and _iteration(out / "tonly.pt") == 4


def _specs(script, *args, env=None):
    r = subprocess.run(["bash", str(REPO / "benchmarks" / script), "--list", *args], cwd=REPO, capture_output=True,
                       text=True, timeout=60, env={**os.environ, **(env or {})})
    assert r.returncode == 0, r.stdout + r.stderr
    return dict(line.split("=", 1) for line in r.stdout.split())


def test_every_robust_variant_is_a_run_train_accepts():
    """benchmarks/gpu_robust.sh's table, read as `crossloco train --preset P --set ...` reads it: every variant is a
    valid config, each differs from `dr` in exactly what its name says, and ROBOT / VARIANT:SEED reach the specs."""
    from crossloco.config import config_to_dict, make_config, parse_sets

    names = ("plain", "dr", "privileged", "history", "curriculum", "augment", "fast", "boost", "pushes", "all")
    specs = _specs("gpu_robust.sh", *names, "dr:2")
    assert set(specs) == {f"{n}_s1" for n in names} | {"dr_s2"}

    def config(spec):
        preset, *sets = spec.split("+")
        return config_to_dict(make_config(preset, **parse_sets(sets)))

    def changed(a, b, prefix=""):
        out = set()
        for k in a:
            if isinstance(a[k], dict):
                out |= changed(a[k], b[k], f"{prefix}{k}.")
            elif a[k] != b[k]:
                out.add(prefix + k)
        return out

    dr = config(specs["dr_s1"])
    assert dr["env"]["randomization"]["enabled"] and dr["seed"] == 1 and dr["env"]["robot"] == "aliengo"
    assert changed(config(specs["dr_s2"]), dr) == {"seed"}
    expect = {"privileged": {"network.privileged_critic"}, "history": {"env.s_r_history"},
              "curriculum": {"env.randomization.curriculum_iterations"}, "augment": {"motion.mirror", "motion.speed_scales"},
              "fast": {"motion.mirror", "motion.speed_scales"},
              "boost": {"motion.fast_turn_boost"}, "pushes": {"env.randomization.push_interval_s"}}
    for name, keys in expect.items():
        assert changed(config(specs[f"{name}_s1"]), dr) == keys, name
    assert changed(config(specs["all_s1"]), dr) == set().union(*expect.values())
    assert not config(specs["plain_s1"])["env"]["randomization"]["enabled"]
    go2 = _specs("gpu_robust.sh", "dr", env={"ROBOT": "go2"})
    assert list(go2) == ["go2_dr_s1"] and config(go2["go2_dr_s1"])["env"]["robot"] == "go2"


def test_each_motion_archive_unpacks_into_a_folder_of_its_own(tmp_path):
    """Two archives in one visit (the table's clips, then the shipped ones) must not mix: the runs of the second
    would train on the first one's clips too. The same archive again gives the same folder, unpacked once."""
    archives = {}
    for name, clips in (("table", ["a.bvh", "b.bvh"]), ("ship", ["c.bvh"])):
        src = tmp_path / name
        src.mkdir()
        for c in clips:
            (src / c).write_text(c)
        archives[name] = tmp_path / f"motions_{name}.tgz"
        with tarfile.open(archives[name], "w:gz") as tar:
            for c in clips:
                tar.add(src / c, arcname=c)
    helper = REPO / "benchmarks" / "gpu_motions.sh"
    script = (f"set -euo pipefail; source {helper}; motions_folder {archives['table']}; motions_folder {archives['ship']}; "
              f"motions_folder {archives['table']}")
    r = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "MOTIONS_ROOT": str(tmp_path / "root")})
    assert r.returncode == 0, r.stderr
    table, ship, again = r.stdout.split()
    assert sorted(p.name for p in Path(table).iterdir()) == ["a.bvh", "b.bvh"]
    assert sorted(p.name for p in Path(ship).iterdir()) == ["c.bvh"]
    assert again == table and len(list((tmp_path / "root").iterdir())) == 2
    missing = subprocess.run(["bash", "-c", f"set -e; source {helper}; motions_folder {tmp_path / 'none.tgz'}"],
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode != 0 and "no motion archive" in missing.stderr
