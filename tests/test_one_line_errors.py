"""Damaged or hostile files where a traceback used to come: each is one line naming the file. An all-zero
HumanML3D array (zero-length legs), a garbage line in a run's metrics.csv, an eval folder whose metrics.json or
poses.npz is not what eval writes, a sim2sim model or sidecar that is not one, a policy file that is not one,
and a refused run's folder left behind."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from crossloco.cli.main import cli
from tests.test_hostile_folders import TINY
from tests.test_hostile_inputs import _one_line_error


# ------------------------------------------------------------------ an all-zero clip
def test_an_all_zero_humanml3d_clip_is_unusable_in_inspect_and_refused_by_training(tmp_path):
    """np.zeros((40, 22, 3)): data inspect called it usable, training died with ZeroDivisionError (the clip's
    standing hip height, which s̄_root's scale divides by, is 0)."""
    z = tmp_path / "z.npy"
    np.save(z, np.zeros((40, 22, 3), "f4"))
    r = CliRunner().invoke(cli, ["data", "inspect", str(z)])
    assert r.exit_code == 1 and "unusable: a standing hip height of 0 m" in r.output, r.output
    assert r.output.splitlines()[-1].startswith("0 usable clips")
    r = CliRunner().invoke(cli, ["train", *TINY, "--iterations", "1", "--motions", str(z), "--out", str(tmp_path / "run"),
                                 "--set", f"motion.cache_dir={tmp_path / 'cache'}"])
    _one_line_error(r, f"{z}: a standing hip height of 0 m")
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------ metrics.csv
def test_a_garbage_line_in_metrics_csv_is_one_line_naming_file_and_line(tmp_path):
    """--resume cuts metrics.csv back to the checkpoint's iteration (and plot reads it): a line appended by hand
    was a ValueError traceback (resume) or 'cannot convert float NaN to integer' (plot)."""
    from crossloco.learn.logger import RunLogger

    run = tmp_path / "run"
    r = CliRunner().invoke(cli, ["train", *TINY, "--iterations", "1", "--out", str(run)])
    assert r.exit_code == 0, r.output
    metrics = run / "metrics.csv"
    with open(metrics, "a") as f:
        f.write("garbage,line,here\n")
    where = f"{metrics}: line 3: 'garbage' is no iteration number; remove that line (the file is damaged) and try again"
    with pytest.raises(ValueError, match=f"^{re.escape(where)}$"):
        RunLogger(run, log=lambda *a: None).truncate(0)
    _one_line_error(CliRunner().invoke(cli, ["plot", str(run)]), where)
    r = CliRunner().invoke(cli, ["train", "--resume", "--out", str(run), "--iterations", "2", "--device", "cpu", "--quiet"])
    _one_line_error(r, where)


# ------------------------------------------------------------------ eval --compare of damaged folders
def _evaluation(folder: Path) -> Path:
    from crossloco.evaluation.report import write_report
    from tests.test_eval_compare import _seed

    write_report(_seed("crossloco", 1), folder)
    return folder


@pytest.mark.parametrize("damage", ["garbage", "empty", "wrong types", "wrong episode types", "object poses",
                                    "garbage poses", "short poses"])
def test_eval_compare_of_a_damaged_folder_is_one_line_naming_the_file(tmp_path, damage):
    a, b = _evaluation(tmp_path / "A"), _evaluation(tmp_path / "B")
    metrics = json.loads((a / "metrics.json").read_text())
    bad = a / "metrics.json"
    if damage == "garbage":
        bad.write_text("{not json")
    elif damage == "empty":
        bad.write_text("{}")
    elif damage == "wrong types":
        metrics["summary"]["div_subset"] = "many"
        bad.write_text(json.dumps(metrics))
    elif damage == "wrong episode types":
        metrics["episodes"][0]["steps"] = "x"
        bad.write_text(json.dumps(metrics))
    else:
        bad = a / "poses.npz"
        if damage == "object poses":
            np.savez(bad, lengths=np.array([1] * 8), p_r=np.array([{"x": 1}] * 8, dtype=object), p_h=np.zeros((8, 23)))
        elif damage == "garbage poses":
            bad.write_bytes(b"PK\x03\x04 not a zip")
        else:
            np.savez(bad, lengths=np.array([5] * 8), p_r=np.zeros((8, 17)), p_h=np.zeros((8, 23)))
    r = CliRunner().invoke(cli, ["eval", str(a), str(b), "--compare", "--out", str(tmp_path / "cmp")])
    _one_line_error(r, f"{a}: cannot compare this evaluation: {bad}: not an evaluation's {bad.name}")
    assert not (tmp_path / "cmp").exists()


# ------------------------------------------------------------------ a policy file that is not one
@pytest.mark.parametrize("kind, data", [("a raw pickle", __import__("pickle").dumps({"actor": [1, 2]})),
                                        ("bytes of no known format", bytes(range(256)) * 20),
                                        ("a text file", b"hello, I am a policy\n"), ("an empty file", b"")])
def test_a_policy_that_is_no_zip_archive_is_not_a_policy_file(tmp_path, kind, data):
    """torch's weights-only loader answered a raw pickle or random bytes with 'Please file an issue ... WeightsUnpickler
    error', a text file with '(101)'."""
    bad = tmp_path / "policy.pt"
    bad.write_bytes(data)
    r = CliRunner().invoke(cli, ["drive", str(bad), "--source", "scripted:1,1,0"])
    _one_line_error(r, f"{bad}: not a policy file or checkpoint ({kind}, where torch.save writes a zip archive)")


def test_bench_drive_with_a_bad_checkpoint_is_one_line(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "BAD.pt"
    bad.write_bytes(b"not a checkpoint")
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_drive.py"
    for path in (bad, tmp_path / "missing.pt"):
        p = subprocess.run([sys.executable, str(script), "--checkpoint", str(path), "--smoke", "--quiet"],
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
        assert p.stderr.strip().splitlines() == [p.stderr.strip()] and p.stderr.startswith(f"bench_drive: {path}: "), p.stderr


# ------------------------------------------------------------------ sim2sim of a model or sidecar that is not one
@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    pytest.importorskip("onnxruntime")
    folder = tmp_path_factory.mktemp("onnx")
    shipped = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "crossloco_synthetic.pt"
    r = CliRunner().invoke(cli, ["export", "policy", str(shipped), "--out", str(folder / "good.onnx")])
    assert r.exit_code == 0, r.output
    return folder / "good.onnx"


@pytest.mark.parametrize("damage", ["random model", "empty model", "sidecar {}", "sidecar wrong types",
                                    "sidecar garbage", "sidecar wrong lengths"])
def test_sim2sim_of_a_model_or_sidecar_that_is_not_one_is_one_line_naming_it(tmp_path, exported, damage):
    model, sidecar = tmp_path / "p.onnx", tmp_path / "p.onnx.json"
    model.write_bytes(exported.read_bytes())
    meta = json.loads(Path(f"{exported}.json").read_text())
    sidecar.write_text(json.dumps(meta))
    if damage == "random model":
        model.write_bytes(np.random.default_rng(0).bytes(3000))
        bad, why = model, "not an ONNX model onnxruntime can load ("
    elif damage == "empty model":
        model.write_bytes(b"")
        bad, why = model, "not an ONNX model onnxruntime can load ("
    elif damage == "sidecar {}":
        sidecar.write_text("{}")
        bad, why = sidecar, "not a policy's metadata (no observation; `crossloco export policy` writes it)"
    elif damage == "sidecar wrong types":
        sidecar.write_text(json.dumps({**meta, "joint_names": 7}))
        bad, why = sidecar, "not a policy's metadata (joint_names is int)"
    elif damage == "sidecar garbage":
        sidecar.write_text("{garbage")
        bad, why = sidecar, "not a policy's metadata (not JSON: "
    else:
        sidecar.write_text(json.dumps({**meta, "joint_names": meta["joint_names"][:3]}))
        bad, why = sidecar, "not a policy's metadata (joint_names, action.default_pose"
    r = CliRunner().invoke(cli, ["sim2sim", str(model), "--seconds", "0.2", "--out", str(tmp_path / "out")])
    _one_line_error(r, f"{bad}: {why}")


# ------------------------------------------------------------------ a refused run leaves no folder behind
def _robot_with_a_bad_urdf(tmp_path: Path) -> Path:
    shipped = Path(__file__).resolve().parents[1] / "crossloco" / "robot" / "descriptions" / "a1.toml"
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link name=")  # cut off: no URDF
    toml = tmp_path / "badurdf.toml"
    toml.write_text(shipped.read_text().replace('file = "a1/a1.urdf"', f'file = "{tmp_path / "bad.urdf"}"'))
    return toml


@pytest.mark.parametrize("why", ["init-from", "robot", "urdf"])
def test_a_refused_run_removes_the_folder_it_made_and_nothing_else(tmp_path, why):
    """A run refused after it took its folder's lock (--init-from a file that is no checkpoint, an env.robot that is
    not there, a robot TOML whose URDF does not parse) left a folder holding only run.lock."""
    bad = tmp_path / "bad.pt"
    bad.write_text("no checkpoint")
    args = {"init-from": ["--init-from", str(bad)], "robot": ["--set", f"env.robot={tmp_path / 'none.toml'}"],
            "urdf": ["--set", f"env.robot={_robot_with_a_bad_urdf(tmp_path)}"]}[why]
    run = tmp_path / "runs" / "new"  # neither it nor its parent exists
    r = CliRunner().invoke(cli, ["train", *TINY, "--iterations", "1", "--out", str(run), *args])
    assert r.exit_code == 1 and "Traceback" not in r.output, r.output
    assert not (tmp_path / "runs").exists(), sorted(p.name for p in (tmp_path / "runs").rglob("*"))
    mine = tmp_path / "mine"  # a folder that was there before, and what it held, stay
    (mine / "notes").mkdir(parents=True)
    r = CliRunner().invoke(cli, ["train", *TINY, "--iterations", "1", "--out", str(mine), *args])
    assert r.exit_code == 1 and (mine / "notes").is_dir(), r.output
    empty = tmp_path / "empty"  # an empty folder that was there: the lock the run made goes, the folder stays
    empty.mkdir()
    r = CliRunner().invoke(cli, ["train", *TINY, "--iterations", "1", "--out", str(empty), *args])
    assert r.exit_code == 1 and empty.is_dir() and list(empty.iterdir()) == [], r.output


def test_a_lock_made_and_released_unused_leaves_nothing_but_a_used_one_stays(tmp_path):
    from crossloco.learn.run_folder import LOCK_FILE, RunLock

    with RunLock(tmp_path / "a" / "b"):
        assert (tmp_path / "a" / "b" / LOCK_FILE).is_file()
    assert list(tmp_path.iterdir()) == []
    with RunLock(tmp_path / "c"):
        (tmp_path / "c" / "metrics.csv").write_text("iteration\n")
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["metrics.csv", LOCK_FILE]
    with RunLock(tmp_path / "d"), RunLock(tmp_path / "d"):  # re-entrant: removed once, when the outer one ends
        pass
    assert not (tmp_path / "d").exists()
