"""The command line answers at once: its definitions, and every command's --help, load no simulator or tensor library;
``import crossloco`` has no side effects."""

import json
import os
import subprocess
import sys

from .conftest import REPO

HEAVY = ("warp", "newton", "torch", "mujoco", "pxr")


def _fresh(code: str) -> subprocess.CompletedProcess:
    """``code`` in a new interpreter (a test process has torch loaded already), from this checkout."""
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(REPO)})


def test_every_help_loads_no_heavy_module():
    code = f"""
import json, sys
import click
from crossloco.cli.main import cli

def walk(cmd, path):
    yield path, cmd
    if isinstance(cmd, click.Group):
        for name in cmd.list_commands(None):
            yield from walk(cmd.get_command(None, name), path + [name])

seen = []
for path, cmd in walk(cli, ["crossloco"]):
    ctx = click.Context(cmd, info_name=" ".join(path))
    assert "Usage:" in cmd.get_help(ctx), path
    seen.append(" ".join(path))
print(json.dumps({{"commands": seen, "heavy": sorted(m for m in sys.modules if m.split(".")[0] in {HEAVY!r})}}))
"""
    r = _fresh(code)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.splitlines()[-1])
    # the walk reached the subcommands, not only the group
    assert {"crossloco train", "crossloco eval", "crossloco export video", "crossloco robustness",
            "crossloco drive", "crossloco view"} <= set(out["commands"])
    assert out["heavy"] == []


def test_argument_error_loads_no_heavy_module():
    r = _fresh(f"""
import sys
from crossloco.cli.main import cli
try:
    cli(["train", "--no-such-option"], standalone_mode=False)
except Exception as exc:
    print(type(exc).__name__)
print(sorted(m for m in sys.modules if m.split(".")[0] in {HEAVY!r}))
""")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[-2:] == ["NoSuchOption", "[]"]


def test_the_top_level_help_loads_not_even_numpy():
    """`crossloco --help` reads the commands' definitions only: not the config (NumPy), whose presets and
    defaults the commands' own help shows."""
    r = _fresh("""
import sys
from crossloco.cli.main import cli
try:
    cli(["--help"], standalone_mode=False)
except SystemExit:
    pass
print(sorted(m for m in sys.modules if m.split(".")[0] == "numpy" or m == "crossloco.config"))
""")
    assert r.returncode == 0, r.stderr
    assert "Commands:" in r.stdout and r.stdout.splitlines()[-1] == "[]"


def test_import_crossloco_has_no_side_effects():
    r = _fresh("import sys, crossloco; print(sorted(m for m in sys.modules if m.split('.')[0] in ('warp', 'torch', 'newton')))")
    assert r.returncode == 0, r.stderr
    assert r.stdout == "[]\n" and r.stderr == ""


def test_train_help_loads_not_even_numpy():
    """train's help lists the presets from crossloco.config, which checks values without NumPy."""
    r = _fresh("""
import sys
import click
from crossloco.cli.main import cli
cmd = cli.get_command(None, "train")
assert "--preset" in cmd.get_help(click.Context(cmd, info_name="crossloco train"))
print(sorted(m for m in sys.modules if m.split(".")[0] == "numpy"))
""")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[-1] == "[]"
