"""The click CLI: every command has useful --help; sim bench runs; bad options fail with a clear message."""

import pytest
from click.testing import CliRunner

from crossloco.cli.main import cli

COMMANDS = [[], ["asset"], ["asset", "build"], ["sim"], ["sim", "bench"], ["data"], ["data", "synth"], ["data", "inspect"],
            ["data", "preview"], ["train"], ["plot"], ["eval"], ["export"], ["export", "policy"], ["export", "usd"],
            ["export", "video"]]


@pytest.mark.parametrize("args", COMMANDS, ids=lambda a: " ".join(a) or "crossloco")
def test_help(args):
    r = CliRunner().invoke(cli, [*args, "--help"])
    assert r.exit_code == 0, r.output
    assert "Usage:" in r.output and len(r.output.splitlines()) > 4


def test_sim_bench_smoke(tmp_path):
    out = tmp_path / "bench.md"
    r = CliRunner().invoke(cli, ["sim", "bench", "--num-envs", "4", "--steps", "3", "--warmup", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    row = [l for l in out.read_text().splitlines() if l.startswith("| 4 |")]
    assert len(row) == 1 and len(row[0].split("|")) == 11


def test_sim_bench_rejects_bad_env_counts():
    r = CliRunner().invoke(cli, ["sim", "bench", "--num-envs", "4,x"])
    assert r.exit_code != 0 and "comma-separated" in r.output


def test_train_rejects_bad_options(tmp_path):
    r = CliRunner().invoke(cli, ["train", "--set", "ppo.no_such_field=1", "--out", str(tmp_path / "x")])
    assert r.exit_code != 0 and "bad configuration" in r.output and "no_such_field" in r.output
    r = CliRunner().invoke(cli, ["train", "--motions", str(tmp_path / "missing"), "--out", str(tmp_path / "y")])
    assert r.exit_code != 0 and "no such motion file or folder" in r.output
    r = CliRunner().invoke(cli, ["train", "--resume", "--out", str(tmp_path / "none")])
    assert r.exit_code != 0 and "no checkpoint" in r.output


def test_a_mistyped_choice_gets_the_nearest_one():
    """`--preset crosloco` and `--robot go3` list the choices and name the nearest one (issue 56); a value near none
    gets the list alone."""
    r = CliRunner().invoke(cli, ["train", "--preset", "crosloco"])
    assert r.exit_code == 2 and "is not one of" in r.output and "Did you mean 'crossloco'?" in r.output
    r = CliRunner().invoke(cli, ["train", "--preset", "xyz"])
    assert r.exit_code == 2 and "is not one of" in r.output and "Did you mean" not in r.output
    r = CliRunner().invoke(cli, ["train", "--robot", "go3"])
    assert r.exit_code != 0 and "the shipped ones are a1, aliengo, go1, go2" in r.output and "did you mean 'go2'?" in r.output
