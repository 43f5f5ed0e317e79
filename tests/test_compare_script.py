"""tools/offline-gpu/gpu_compare.sh on the CPU: the presets train side by side, resume, and their policy files are all
taken at the last iteration every preset saved (the device sessions depend on it)."""

import json
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TOOLS = REPO / "tools" / "offline-gpu"  # the scripts for a GPU host without network access
SCRIPT = TOOLS / "gpu_compare.sh"


def _run(tmp_path, minutes, iterations, *presets, stagger=True):
    env = {**os.environ, "STAGGER": "1" if stagger else "0", "DEVICE": "cpu", "NUM_ENVS": "4", "SAVE_INTERVAL": "2",
           "PYTHON": sys.executable, "MOTIONS": str(REPO / "data" / "synthetic"), "RUNS": str(tmp_path / "runs"), "OUT": str(tmp_path / "out"),
           "MOTIONS_ROOT": str(tmp_path / "motions")}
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
    own = tmp_path / "own_clips.tgz"  # a run with its own carried motion archive (motion.motions) instead of MOTIONS
    with tarfile.open(own, "w:gz") as tar:
        for clip in ("walk", "run", "turn_left", "sway"):
            tar.add(REPO / "data" / "synthetic" / f"{clip}.bvh", arcname=f"{clip}.bvh")
    variant = f"tonly=task-only+ppo.entropy_coef=0.01+env.reward.w_tor=0.0+motion.motions={own}" + small  # NAME=PRESET+KV
    _run(tmp_path, 100, 3, plain_spec, variant)
    assert _iteration(out / "crossloco.pt") == 3 and _iteration(out / "tonly.pt") == 3
    cfg = json.loads((tmp_path / "runs" / "tonly" / "config.json").read_text())
    assert cfg["preset"] == "task-only" and cfg["ppo"]["entropy_coef"] == 0.01 and cfg["env"]["reward"]["w_tor"] == 0.0
    assert cfg["env"]["reward"]["w_cpd"] == 0.0  # the preset's own settings stay
    unpacked = Path(cfg["motion"]["motions"])  # the archive, unpacked into a folder of its own
    assert unpacked.parent == tmp_path / "motions" and unpacked.name.startswith("own_clips-")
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
    r = subprocess.run(["bash", str(TOOLS / script), "--list", *args], cwd=REPO, capture_output=True,
                       text=True, timeout=60, env={**os.environ, **(env or {})})
    assert r.returncode == 0, r.stdout + r.stderr
    return dict(line.split("=", 1) for line in r.stdout.split())


def test_every_robust_variant_is_a_run_train_accepts():
    """tools/offline-gpu/gpu_robust.sh's table, read as `crossloco train --preset P --set ...` reads it: every variant is a
    valid config, each differs from `dr` in exactly what its name says, and ROBOT, ROBOT/VARIANT and VARIANT:SEED reach the specs."""
    from crossloco.config import config_to_dict, make_config, parse_sets

    names = ("plain", "dr", "privileged", "history", "curriculum", "augment", "fast", "boost", "pushes", "all", "all_push15",
             "history_push15", "augment_push15")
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
    harder = config(specs["all_push15_s1"])
    assert changed(harder, config(specs["all_s1"])) == {"env.randomization.push_velocity"}
    assert list(harder["env"]["randomization"]["push_velocity"]) == [0.0, 1.5]
    push_side = expect["pushes"] | expect["curriculum"] | {"env.randomization.push_velocity"}
    assert changed(config(specs["history_push15_s1"]), dr) == expect["history"] | push_side
    assert changed(config(specs["augment_push15_s1"]), dr) == expect["augment"] | push_side
    assert list(config(specs["augment_push15_s1"])["env"]["randomization"]["push_velocity"]) == [0.0, 1.5]
    assert not config(specs["plain_s1"])["env"]["randomization"]["enabled"]
    go2 = _specs("gpu_robust.sh", "dr", env={"ROBOT": "go2"})
    assert list(go2) == ["go2_dr_s1"] and config(go2["go2_dr_s1"])["env"]["robot"] == "go2"
    both = _specs("gpu_robust.sh", "all:2", "go2/all:2", "aliengo/dr")  # ROBOT/VARIANT: both robots in one call
    assert set(both) == {"all_s2", "go2_all_s2", "dr_s1"}
    assert config(both["go2_all_s2"])["env"]["robot"] == "go2" and config(both["all_s2"])["env"]["robot"] == "aliengo"
    assert changed(config(both["go2_all_s2"]), config(both["all_s2"])) == {"env.robot"}


def test_the_run_scripts_take_their_motion_archive_from_motions_tgz(tmp_path):
    """gpu_robust.sh and gpu_table1.sh hand gpu_runs.sh their own archive unless MOTIONS_TGZ names another one (a
    copy an earlier call left on the machine when the tree leaves no room to carry it beside the code)."""
    bench = tmp_path / "tools" / "offline-gpu"
    bench.mkdir(parents=True)
    for script in ("gpu_robust.sh", "gpu_table1.sh"):
        shutil.copy(TOOLS / script, bench / script)
    (bench / "gpu_runs.sh").write_text('echo "motions=$MOTIONS_TGZ iterations=$3"\n')  # stands in for the runs

    def motions(script, method, env=None):
        r = subprocess.run(["bash", f"tools/offline-gpu/{script}", "-", "1", "1", method], cwd=tmp_path, capture_output=True,
                           text=True, timeout=60, env={**os.environ, **(env or {})})
        assert r.returncode == 0, r.stdout + r.stderr
        return r.stdout.split()[0]

    assert motions("gpu_robust.sh", "dr") == "motions=.gpu-work/motions_ship.tgz"
    assert motions("gpu_table1.sh", "crossloco") == "motions=.gpu-work/motions_table.tgz"
    for script, method in (("gpu_robust.sh", "dr"), ("gpu_table1.sh", "crossloco")):
        assert motions(script, method, {"MOTIONS_TGZ": "/tmp/m.tgz"}) == "motions=/tmp/m.tgz"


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
    helper = TOOLS / "gpu_archives.sh"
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


def test_gpu_runs_runs_the_code_archive_it_is_given_and_says_when_a_resume_changes_it(tmp_path):
    """tools/offline-gpu/gpu_runs.sh on the CPU: the code archive (.gpu-work/src.tgz) unpacks into a folder named by its
    checksum, so an archive rebuilt within a visit is the code that runs (the first one used to stay, silently); a
    run resumed under another archive says so."""
    checkout = tmp_path / "checkout"
    (checkout / ".gpu-work" / "extra-site").mkdir(parents=True)
    shutil.copytree(TOOLS, checkout / "tools" / "offline-gpu")
    with tarfile.open(checkout / ".gpu-work" / "motions.tgz", "w:gz") as tar:
        tar.add(REPO / "data" / "synthetic", arcname=".")

    def archive(mark):  # the scripts (gpu_runs.sh runs gpu_compare.sh from the archive) and a mark to tell it by
        src = tmp_path / f"code_{mark}"
        shutil.copytree(TOOLS, src / "tools" / "offline-gpu")
        script = src / "tools" / "offline-gpu" / "gpu_compare.sh"
        script.write_text(script.read_text().replace("set -euo pipefail\n", f"set -euo pipefail\necho 'code mark: {mark}'\n", 1))
        (src / "MARK").write_text(mark)
        with tarfile.open(checkout / ".gpu-work" / "src.tgz", "w:gz") as tar:
            tar.add(src, arcname=".")

    scratch, runs = tmp_path / "scratch", tmp_path / "runs"
    env = {**os.environ, "DEVICE": "cpu", "NUM_ENVS": "4", "PYTHON": sys.executable, "RUNS": str(runs),
           "OUT": str(tmp_path / "out"), "SCRATCH": str(scratch), "MOTIONS_ROOT": str(tmp_path / "motions"),
           "MOTIONS_TGZ": ".gpu-work/motions.tgz"}
    (tmp_path / "out").mkdir()
    spec = "a=crossloco+network.actor_hidden=[32]+network.critic_hidden=[32]+network.mapper_hidden=[32]+ppo.num_steps_per_env=4"

    def call(iterations):
        r = subprocess.run(["bash", "tools/offline-gpu/gpu_runs.sh", "-", "1", str(iterations), spec], cwd=checkout, env=env,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stdout + r.stderr
        return r.stdout

    archive("one")
    first = call(1)
    [one] = list(scratch.glob("src-*"))
    assert (one / "MARK").read_text() == "one" and f"(code {one.name[4:]})" in first and "code mark: one" in first
    assert (runs / "a" / "code_id").read_text().strip() == one.name[4:]
    archive("two")
    second = call(2)
    [two] = [p for p in scratch.glob("src-*") if p != one]
    assert (two / "MARK").read_text() == "two" and "code mark: two" in second and "code mark: one" not in second
    assert f"gpu_compare: a started with code {one.name[4:]} and resumes with {two.name[4:]}" in second
    assert _iteration(runs / "a" / "checkpoints" / "last.pt") == 2
    log = (tmp_path / "out" / "gpu_runs.log").read_text()  # both calls' output, there even if a call is cut
    assert log.count("runs start") == 2 and "code mark: one" in log and "code mark: two" in log


def test_a_run_started_later_gets_what_is_left_of_the_calls_minutes(tmp_path):
    """MINUTES bounds the whole call: the first run compiles alone (STAGGER), and the runs started after it stop at the
    same deadline rather than MINUTES after their own start (a call of four runs ran past the device's limit that way
    and returned nothing). A stand-in for `crossloco train` records the --max-minutes each run was given."""
    fake = tmp_path / "python"
    log = tmp_path / "max_minutes.txt"
    fake.write_text(f"""#!/usr/bin/env bash
if [ "$1 $2" = "-m crossloco.cli.main" ]; then
  while [ $# -gt 0 ]; do [ "$1" = --max-minutes ] && echo "$2" >> {log}; shift; done
  sleep 3; echo "it 1"; exit 0
fi
exec {sys.executable} "$@"
""")
    fake.chmod(0o755)
    env = {**os.environ, "STAGGER": "1", "DEVICE": "cpu", "NUM_ENVS": "4", "PYTHON": str(fake),
           "MOTIONS": str(REPO / "data" / "synthetic"), "RUNS": str(tmp_path / "runs"), "OUT": str(tmp_path / "out")}
    (tmp_path / "out").mkdir()
    r = subprocess.run(["bash", str(SCRIPT), "1", "10", "a=crossloco", "b=crossloco+seed=2"], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    first, second = (float(x) for x in log.read_text().split())
    assert 0.95 <= first <= 1.0  # the setup before it took a second or two at most
    assert second <= first - 2.5 / 60  # started after the first one's 3 s: that much less


def test_gpu_runs_refuses_minutes_that_leave_no_time_to_unpack_the_last_part_and_pack(tmp_path):
    """A call that takes the last dependency part unpacks the whole archive before the runs start: MINUTES x 60 + 60 s
    fitted a 595 s call without it and was cut before it packed anything. The check refuses at once (exit 2, nothing
    run) and counts the unpacking only when a part is given."""
    def run(part, minutes, limit):
        env = {**os.environ, "CALL_LIMIT_S": str(limit), "OUT": str(tmp_path)}
        env.pop("MOTIONS_TGZ", None)  # a call past the check stops at once for want of motions
        return subprocess.run(["bash", "tools/offline-gpu/gpu_runs.sh", part, str(minutes), "400", "a=crossloco"], cwd=REPO,
                              env=env, capture_output=True, text=True, timeout=60)

    refused = run(str(tmp_path / "part4"), 5, 400)  # 5 x 60 + 60 = 360 s fits 400 s, + 90 s to unpack does not
    assert refused.returncode == 2 and "no time to pack" in refused.stdout
    assert "at most 4.2 minutes after 90 s to unpack the last dependency part" in refused.stdout
    assert not (tmp_path / "part4").exists()
    for part, minutes, limit in (("-", 5, 400), (str(tmp_path / "part4"), 5, 450)):
        passed = run(part, minutes, limit)
        assert "no time to pack" not in passed.stdout + passed.stderr
        assert "MOTIONS_TGZ must name" in passed.stdout + passed.stderr  # past the check, at the next one
    plain = run("-", 6, 400)  # 6 x 60 + 60 = 420 s: refused without a part too
    assert plain.returncode == 2 and "at most 5.7 minutes)" in plain.stdout
