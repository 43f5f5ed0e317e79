"""Run folders and checkpoints: the folder lock, earlier runs refused or overwritten, --keep-last, --init-from,
`export slim`, the default folder name, TensorBoard's tag groups and the optional W&B logger."""

import csv
import fcntl
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.learn.checkpoint import load, load_latest, load_policy
from crossloco.learn.logger import METRICS
from crossloco.learn.networks import ActorCritic
from crossloco.learn.run_folder import RunFolderBusy, RunLock, default_run_dir, record_written
from crossloco.learn.runner import Runner, config_from_checkpoint

SMALL = ["--set", "network.actor_hidden=[32,32]", "--set", "network.critic_hidden=[32,32]",
         "--set", "network.mapper_hidden=[32,32]"]
TINY = ["--num-envs", "4", "--quiet", *SMALL]


def _train(*args):
    return CliRunner().invoke(cli, ["train", *TINY, *args])


def _iterations(run: Path) -> list[int]:
    with open(run / "metrics.csv") as f:
        return [int(r["iteration"]) for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    """A finished 3-iteration run, a checkpoint every iteration, the 2 newest kept."""
    run = tmp_path_factory.mktemp("source") / "run"
    r = _train("--iterations", "3", "--save-interval", "1", "--keep-last", "2", "--out", str(run))
    assert r.exit_code == 0, r.output
    return run


# ------------------------------------------------------------------ the lock
def test_a_folder_locked_by_another_process_is_refused_with_its_pid(tmp_path):
    run = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from crossloco.learn.run_folder import RunLock\n"
         "with RunLock(sys.argv[1]):\n    print('held', flush=True); time.sleep(120)", str(run)],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    try:
        assert holder.stdout.readline().strip() == "held"
        r = _train("--iterations", "1", "--out", str(run))
        assert r.exit_code == 1 and "Traceback" not in r.output
        assert f"{run} is in use by another run (pid {holder.pid})" in r.output
        assert not (run / "metrics.csv").exists() and not (run / "config.json").exists()
    finally:
        holder.kill()
        holder.wait()
    with RunLock(run):  # the kernel dropped the dead holder's lock
        pass


def test_the_lock_is_refused_while_any_descriptor_holds_it_and_reentrant_in_its_holder(tmp_path):
    run = tmp_path / "run"
    with RunLock(run):
        with RunLock(run):  # the CLI holds it, the runner takes it again
            (run / "config.json").write_text("{}\n")  # a run that wrote something: its folder and lock stay
        with open(run / "run.lock") as other:  # another open file (as another process has): refused at once
            with pytest.raises(BlockingIOError):
                fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
    with open(run / "run.lock") as f:  # released on exit
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(RunFolderBusy, match=rf"pid {os.getpid()}"):
            with RunLock(run):
                pass


# ------------------------------------------------------------------ earlier runs
def test_a_folder_with_an_earlier_run_is_refused_and_overwrite_replaces_it(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    # a run killed before its first checkpoint: config.json and two rows, no checkpoint, both recorded as written
    record_written(run, run / "config.json", run / "metrics.csv")
    (run / "config.json").write_text("{}\n")
    (run / "metrics.csv").write_text(",".join(METRICS) + "\n" + "1," * (len(METRICS) - 1) + "1\n")
    (run / "notes.txt").write_text("mine\n")
    before = (run / "metrics.csv").read_text()
    r = _train("--iterations", "1", "--out", str(run))
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert f"{run} holds an earlier run (config.json, metrics.csv)" in r.output and "--overwrite" in r.output
    assert (run / "metrics.csv").read_text() == before
    r = _train("--resume", "--out", str(run))  # nothing to resume: said so, with the way out
    assert r.exit_code == 1 and "no checkpoint to resume from" in r.output and "--overwrite" in r.output
    r = _train("--iterations", "2", "--out", str(run), "--overwrite")
    assert r.exit_code == 0, r.output
    assert "removed the earlier run's config.json, metrics.csv" in r.output
    assert _iterations(run) == [1, 2]  # not 1, 1, 2
    assert (run / "notes.txt").read_text() == "mine\n"  # the user's own file stays
    r = _train("--resume", "--overwrite", "--out", str(run))
    assert r.exit_code == 2 and "cannot be combined" in r.output


# ------------------------------------------------------------------ --keep-last
def test_keep_last_keeps_the_newest_checkpoints_and_what_resume_reads(source):
    names = sorted(p.name for p in (source / "checkpoints").iterdir())
    assert names == ["ckpt_000002.pt", "ckpt_000003.pt", "last.pt"]
    path, state, _ = load_latest(source)
    assert path.name == "last.pt" and state["iteration"] == 3
    assert load(source / "checkpoints" / "ckpt_000003.pt")["iteration"] == 3  # intact, for a damaged last.pt


# ------------------------------------------------------------------ --init-from
def test_init_from_starts_a_new_run_with_the_source_weights(source, tmp_path):
    state = load(source)
    cfg = config_from_checkpoint(state)
    runner = Runner(cfg, tmp_path / "b", log=lambda s: None)
    fresh = {k: v.clone() for k, v in runner.policy.state_dict().items()}
    runner.init_from(state, source)
    got, want = runner.policy.state_dict(), state["ppo"]["actor_critic"]
    assert got.keys() == want.keys()
    for k in want:
        torch.testing.assert_close(got[k], want[k], rtol=0, atol=0, msg=k)
    assert any(not torch.equal(fresh[k], want[k]) for k in want)  # not true by chance of the seed
    for k, v in state["mappers"]["mappers"].items():
        torch.testing.assert_close(runner.mappers.state_dict()[k], v, rtol=0, atol=0, msg=k)
    assert runner.iteration == 0 and runner.env_steps == 0
    assert not runner.ppo.optimizer.state  # fresh Adam moments
    assert float(runner.ppo.learning_rate) == pytest.approx(cfg.ppo.learning_rate)
    assert float(state["ppo"]["learning_rate"]) != pytest.approx(cfg.ppo.learning_rate)  # the source's adapted one


def test_cli_init_from_trains_a_new_run_and_refuses_other_shapes(source, tmp_path):
    new = tmp_path / "new"
    r = _train("--iterations", "1", "--out", str(new), "--init-from", str(source / "checkpoints" / "ckpt_000002.pt"))
    assert r.exit_code == 0, r.output
    assert "initialised from" in r.output and "this run starts at 0" in r.output
    assert _iterations(new) == [1]
    assert load(new)["iteration"] == 1 and load(new)["init_from"].endswith("ckpt_000002.pt")
    # the paper's preset observes 235 inputs, not 238: one line naming the tensor and both shapes
    r = _train("--iterations", "1", "--out", str(tmp_path / "paper"), "--preset", "crossloco-paper",
               "--init-from", str(source))
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert "actor.0.weight is (32, 238), this run's is (32, 235)" in r.output
    assert not (tmp_path / "paper" / "metrics.csv").exists()
    r = _train("--resume", "--init-from", str(source), "--out", str(source))
    assert r.exit_code == 2 and "cannot be combined" in r.output


# ------------------------------------------------------------------ export slim
def _mean_action(actor_critic, obs):
    with torch.no_grad():
        return actor_critic.act_inference(obs)


def test_export_slim_writes_a_smaller_file_that_acts_like_the_checkpoint(source, tmp_path):
    state = load(source)
    cfg = config_from_checkpoint(state)
    sd = state["ppo"]["actor_critic"]
    reference = ActorCritic(sd["actor.0.weight"].shape[1], sd["critic.0.weight"].shape[1], sd["log_std"].shape[0],
                            cfg.network)
    reference.load_state_dict(sd)  # the training checkpoint's own actor-critic, critic included
    reference.eval()
    norm = reference.obs_normalizer
    obs = norm.mean + norm.std * torch.randn(128, sd["actor.0.weight"].shape[1], generator=torch.Generator().manual_seed(3))
    ckpt = source / "checkpoints" / "last.pt"
    for half, tol in ((False, 0.0), (True, 5e-3)):
        out = tmp_path / f"policy{'_half' if half else ''}.pt"
        r = CliRunner().invoke(cli, ["export", "slim", str(source), "--out", str(out), *(["--half"] if half else [])])
        assert r.exit_code == 0, r.output
        assert f"wrote {out}" in r.output
        assert out.stat().st_size < ckpt.stat().st_size / 2
        assert load(out)["format"] == "crossloco-policy-1"
        _, slim_ac, slim_mappers = load_policy(out)
        torch.testing.assert_close(_mean_action(slim_ac, obs), _mean_action(reference, obs), rtol=0, atol=tol)
        for k, v in state["mappers"]["mappers"].items():
            torch.testing.assert_close(slim_mappers.state_dict()[k], v, rtol=0, atol=tol * 10)
    assert (tmp_path / "policy_half.pt").stat().st_size < 0.7 * (tmp_path / "policy.pt").stat().st_size
    r = CliRunner().invoke(cli, ["export", "slim", str(tmp_path / "policy.pt"), "--out", str(tmp_path / "again.pt")])
    assert r.exit_code == 1 and "already a policy file" in r.output and not (tmp_path / "again.pt").exists()


# ------------------------------------------------------------------ the default folder name
def test_default_run_folder_names_the_date_preset_and_robot(tmp_path, monkeypatch):
    when = time.mktime((2026, 12, 16, 19, 30, 5, 0, 0, -1))
    assert default_run_dir("crossloco", "aliengo", now=when) == Path("runs/2026-12-16_19-30-05_crossloco_aliengo")
    assert default_run_dir("task-only", "/robots/my_dog.toml", now=when).name == "2026-12-16_19-30-05_task-only_my_dog"
    monkeypatch.chdir(tmp_path)
    r = _train("--iterations", "1", "--preset", "task-only", "--robot", "go2")
    assert r.exit_code == 0, r.output
    (run,) = (tmp_path / "runs").iterdir()
    assert re.fullmatch(r"\d{4}-\d\d-\d\d_\d\d-\d\d-\d\d_task-only_go2", run.name), run.name
    assert load(run)["iteration"] == 1 and f"run folder {Path('runs') / run.name}" in r.output


# ------------------------------------------------------------------ TensorBoard
def test_tensorboard_tags_are_grouped_as_rsl_rl_does(source):
    from tensorboardX.proto.event_pb2 import Event

    tags = set()
    for path in (source / "tensorboard").glob("events.out.tfevents.*"):
        data, pos = path.read_bytes(), 0
        while pos + 12 <= len(data):
            n = int.from_bytes(data[pos : pos + 8], "little")
            tags |= {v.tag for v in Event.FromString(data[pos + 12 : pos + 12 + n]).summary.value}
            pos += 16 + n
    groups = {t.split("/")[0] for t in tags}
    assert groups == {"Loss", "Policy", "Perf", "Episode", "Reward"}
    for tag in ("Loss/value_loss", "Loss/surrogate_loss", "Loss/learning_rate", "Loss/loss_r2h", "Policy/action_std",
                "Perf/steps_per_s", "Perf/t_rollout_s", "Episode/episode_length_s", "Reward/reward", "Reward/r_cpd",
                "Reward/acr"):
        assert tag in tags, tag
    assert {t.split("/", 1)[1] for t in tags} <= set(METRICS[1:])  # the metrics.csv column after the group


# ------------------------------------------------------------------ Weights & Biases
def _wandb_history(path: Path) -> list[dict]:
    """The history rows of an offline W&B run file, read as its format is written: a 7-byte header, then
    LevelDB log records (crc u32, length u16, type u8: 1 full, 2 first, 3 middle, 4 last) in 32 KiB blocks."""
    import json

    from wandb.proto import wandb_internal_pb2 as pb

    data, pos, block, parts, rows = path.read_bytes(), 7, 32768, b"", []
    assert data[:4] == b":W&B"
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        length, kind = int.from_bytes(data[pos + 4 : pos + 6], "little"), data[pos + 6]
        parts += data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):
            record = pb.Record.FromString(parts)
            parts = b""
            if record.WhichOneof("record_type") == "history":
                rows.append({item.key or "/".join(item.nested_key): json.loads(item.value_json)
                             for item in record.history.item})
    return rows


def test_wandb_logger_offline(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")  # nothing leaves the machine
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wandb_dir"))
    monkeypatch.setenv("WANDB_SILENT", "true")
    run = tmp_path / "run"
    r = _train("--iterations", "2", "--out", str(run), "--logger", "wandb")
    assert r.exit_code == 0, r.output
    (offline,) = (run / "wandb").glob("offline-run-*")
    run_id = (run / "wandb" / "run_id").read_text().strip()
    assert offline.name.endswith(run_id)
    rows = _wandb_history(offline / f"run-{run_id}.wandb")
    with open(run / "metrics.csv") as f:
        logged = list(csv.DictReader(f))
    assert [row["iteration"] for row in rows] == [1, 2]
    for row, csv_row in zip(rows, logged):
        assert row["Reward/reward"] == pytest.approx(float(csv_row["reward"]))
        assert row["Loss/value_loss"] == pytest.approx(float(csv_row["value_loss"]))
        assert {k.split("/")[0] for k in row if "/" in k and not k.startswith("_")} == {
            "Loss", "Policy", "Perf", "Episode", "Reward"}


def test_wandb_missing_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb raises ImportError
    r = _train("--iterations", "1", "--out", str(tmp_path / "run"), "--logger", "wandb")
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert r.output.strip().splitlines()[-1] == "Error: --logger wandb needs the wandb package: pip install -e '.[wandb]'"
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------ --preview-interval
def test_preview_pages_of_a_training_and_a_held_out_clip_and_training_unchanged(source, tmp_path, monkeypatch):
    from crossloco.export import previews
    from crossloco.export.html_player import read_page_data

    monkeypatch.setattr(previews, "PREVIEW_SECONDS", 2.0)  # 100 frames a page: the same pages, shorter
    run = tmp_path / "run"
    r = _train("--iterations", "3", "--save-interval", "1", "--keep-last", "2", "--out", str(run),
               "--preview-interval", "2")
    assert r.exit_code == 0, r.output
    train_clips = config_from_checkpoint(load(run)).motion.train_clips
    pages = {p.name: read_page_data(p.read_text()) for p in (run / "previews").iterdir()}
    assert len(pages) == 2 and "it000002_turn_left.html" in pages, sorted(pages)  # turn_left: the held-out clip
    (trained,) = [name for name in pages if name != "it000002_turn_left.html"]
    assert pages[trained]["clip"] in train_clips and trained == f"it000002_{pages[trained]['clip']}.html"
    for data in pages.values():
        assert 0 < data["frames"] <= 101 and "iteration 2" in data["policy"]
    a, b = load(source)["ppo"]["actor_critic"], load(run)["ppo"]["actor_critic"]
    for k in a:  # the same run without previews: the same weights, bit for bit
        torch.testing.assert_close(b[k], a[k], rtol=0, atol=0, msg=k)
