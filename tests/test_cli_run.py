"""How a command run ends: a finished training says what to do next, a resumed run already at its iterations says how
to extend it, Ctrl-C exits with 130, --device auto picks the CUDA GPU where there is one."""

import os
import re
import subprocess
import sys

import click
import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.cli.options import check_device

from .conftest import REPO

TINY = ["--num-envs", "4", "--iterations", "1", "--set", "network.actor_hidden=[32]", "--set", "network.critic_hidden=[32]",
        "--set", "network.mapper_hidden=[32]"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A finished one-iteration run on the CPU and what `crossloco train` printed."""
    out = tmp_path_factory.mktemp("cli-run") / "run"
    r = CliRunner().invoke(cli, ["train", *TINY, "--device", "cpu", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    return out, r.output


def test_training_ends_with_the_next_steps(run):
    out, output = run
    steps = output.split("next steps:\n", 1)[1].splitlines()
    commands = [line.split("  #")[0].strip() for line in steps]
    held_out = re.search(r"held out for evaluation: (\S+)", output).group(1)  # the shipped set holds turn_left out
    assert commands[:2] == [f"crossloco eval {out}", f"crossloco view {out} --clip {held_out}"]
    assert commands[2] == f"tensorboard --logdir {out / 'tensorboard'}"
    assert list((out / "tensorboard").glob("events.out.tfevents.*"))  # the events are where the line points


def test_the_next_steps_name_commands_that_exist(run):
    """Each suggested command parses: its help runs with the arguments the line gives."""
    out, output = run
    for line in output.split("next steps:\n", 1)[1].splitlines():
        words = line.split("  #")[0].split()
        if words[0] == "crossloco":
            r = CliRunner().invoke(cli, [*words[1:], "--help"])
            assert r.exit_code == 0, (line, r.output)


def test_resume_of_a_finished_run_says_how_to_extend_it(run):
    out, _ = run
    r = CliRunner().invoke(cli, ["train", "--resume", "--out", str(out), "--device", "cpu"])
    assert r.exit_code == 0, r.output
    assert r.exception is None
    assert "already at iteration 1 of 1; pass --iterations M (more than 1) to extend" in r.output
    assert "next steps:" in r.output


def test_ctrl_c_in_training_exits_130_and_says_how_to_continue(run, monkeypatch):
    from crossloco.learn.runner import Runner

    out, _ = run

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(Runner, "learn", interrupted)
    r = CliRunner().invoke(cli, ["train", "--resume", "--out", str(out), "--iterations", "2", "--device", "cpu", "--quiet"])
    assert r.exit_code == 130, r.output
    assert f"interrupted at iteration 1; continue with --resume --out {out}" in r.output


def test_max_minutes_counts_the_setup(run, tmp_path, monkeypatch):
    """--max-minutes runs from the command's start: a setup that took 2 of 1 minutes leaves time for one iteration
    only (a caller's time limit would otherwise be overrun by the setup)."""
    import shutil
    import time
    import types

    from crossloco.cli import train as train_cmd

    out = tmp_path / "run"
    shutil.copytree(run[0], out)
    real = time.monotonic  # the command reads its start 2 minutes early, as if its setup had taken that long
    monkeypatch.setattr(train_cmd, "time", types.SimpleNamespace(monotonic=lambda: real() - 120.0), raising=False)
    r = CliRunner().invoke(cli, ["train", "--resume", "--out", str(out), "--iterations", "4", "--max-minutes", "1",
                                 "--device", "cpu", "--quiet"])
    assert r.exit_code == 0, r.output
    rows = (out / "metrics.csv").read_text().splitlines()[1:]
    assert [int(row.split(",")[0]) for row in rows] == [1, 2], rows


def test_resume_names_only_the_settings_a_set_changes(run, monkeypatch):
    """A resumed run's --set that repeats the run's own value (a script that passes the seed every call) changes
    nothing and is not reported as a change; one that differs is named with its new value."""
    from crossloco.learn.runner import Runner

    out, _ = run
    monkeypatch.setattr(Runner, "learn", lambda self, *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    resume = ["train", "--resume", "--out", str(out), "--iterations", "2", "--device", "cpu", "--quiet"]
    same = CliRunner().invoke(cli, [*resume, "--set", "network.actor_hidden=[32]"])
    assert same.exit_code == 130, same.output
    assert "changed from the checkpoint's config" not in same.output
    other = CliRunner().invoke(cli, [*resume, "--set", "network.actor_hidden=[32]", "--set", "ppo.learning_rate=0.0005"])
    assert other.exit_code == 130, other.output
    assert "resuming with ppo.learning_rate=0.0005 changed from the checkpoint's config" in other.output


def test_ctrl_c_exits_130(tmp_path):
    """A real SIGINT while a command works (here: while `data synth` writes), through the installed entry point."""
    code = f"""
import os, signal, time
import crossloco.motion.synth as synth
from crossloco.cli.main import main

def write_all(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(30)

synth.write_all = write_all
# Python turns SIGINT into KeyboardInterrupt only where it was not ignored at start (a shell's background job
# ignores it): give the child an interactive shell's disposition
signal.signal(signal.SIGINT, signal.default_int_handler)
main()
"""
    p = subprocess.run([sys.executable, "-c", code, "data", "synth", "--out", str(tmp_path / "clips")], cwd=REPO,
                       capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 130, p.stdout + p.stderr
    assert "interrupted" in p.stderr and "Traceback" not in p.stderr


def _gpus(monkeypatch, n, driver=True):
    import crossloco.core.warp_setup as warp_setup

    monkeypatch.setattr(warp_setup, "cuda_driver_loadable", lambda: driver)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: n > 0)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: n)


def test_device_auto(monkeypatch):
    _gpus(monkeypatch, 1)
    assert check_device("auto") == "cuda"
    _gpus(monkeypatch, 0)  # a driver but no device
    assert check_device("auto") == "cpu"
    _gpus(monkeypatch, 1, driver=False)
    assert check_device("auto") == "cpu"
    with pytest.raises(click.BadParameter, match="give auto, cpu, cuda or cuda:N"):
        check_device("gpu")


def _commands(group=cli, path=()):
    for name in group.list_commands(None):
        cmd = group.get_command(None, name)
        if isinstance(cmd, click.Group):
            yield from _commands(cmd, (*path, name))
        else:
            yield " ".join((*path, name)), cmd


def test_every_device_option_defaults_to_auto():
    devices = {name: p for name, cmd in _commands() for p in cmd.params if p.name == "device"}
    assert {"train", "eval", "robustness", "sim bench", "export usd", "export video", "export html", "view"} <= set(devices)
    assert {name: p.default for name, p in devices.items()} == {name: "auto" for name in devices}


def test_device_auto_on_a_cpu_machine_runs_the_cpu(monkeypatch):
    """The default reaches the command as the device it resolved to (README's main job: the CPU of a CPU machine)."""
    import crossloco.learn.runner as R

    _gpus(monkeypatch, 0, driver=False)
    seen = {}

    def make_config(preset, **overrides):
        seen.update(overrides)
        raise ValueError("stop here")

    monkeypatch.setattr(R, "make_config", make_config)
    r = CliRunner().invoke(cli, ["train", "--out", "unused"])
    assert r.exit_code == 1 and "stop here" in r.output
    assert seen["env__device"] == "cpu" and seen["env__num_envs"] == 32
