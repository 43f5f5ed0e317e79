"""Warp's console noise: off by default (tests/test_first_hour_cli.py builds the README's env and finds none),
back with the verbose switch: ``crossloco --verbose``, ``CROSSLOCO_VERBOSE=1`` or ``set_verbose()`` in a script."""

import os
import re
import subprocess
import sys

from click.testing import CliRunner

from crossloco.cli.main import cli

from .conftest import REPO

TINY_ENV = """
import torch
{switch}
from crossloco.sim.env import QuadrupedEnv

env = QuadrupedEnv(num_envs=2, device="cpu")
env.step(torch.zeros(2, 12))
print("stepped")
"""


def _output(switch: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "CROSSLOCO_VERBOSE"}
    p = subprocess.run([sys.executable, "-c", TINY_ENV.format(switch=switch)], cwd=REPO, capture_output=True, text=True,
                       timeout=600, env={**env, "PYTHONPATH": str(REPO)})
    assert p.returncode == 0, (p.stdout + p.stderr)[-3000:]
    assert "stepped" in p.stdout
    return p.stdout + p.stderr


def test_set_verbose_brings_warp_back():
    loud = _output("from crossloco.core.warp_setup import set_verbose; set_verbose()")
    assert "Warp 1." in loud  # the banner
    # one line per kernel module the env loads (dozens: the env's own and MuJoCo Warp's)
    assert len(re.findall(r"^Module .* load on device 'cpu'", loud, re.M)) >= 10, loud[-3000:]


def test_verbose_flag_switches_warp_on(monkeypatch, tmp_path):
    import crossloco.core.warp_setup as warp_setup

    monkeypatch.delenv("CROSSLOCO_VERBOSE", raising=False)
    monkeypatch.setattr(warp_setup, "_verbose", None)
    assert not warp_setup.verbose()
    try:
        r = CliRunner().invoke(cli, ["--verbose", "data", "synth", "--out", str(tmp_path), "--clip", "walk"])
        assert r.exit_code == 0, r.output
        assert warp_setup.verbose() and os.environ["CROSSLOCO_VERBOSE"] == "1"  # spawned training processes inherit it
    finally:
        warp_setup.set_verbose(False)  # Warp quiet again for the rest of this test process
