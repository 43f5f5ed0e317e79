"""Every command README shows exists, with the options it is shown with, and every script it names has a smoke
run (tests/test_first_hour_scripts.py): a renamed command or option fails here, not on a new user."""

import re
import shlex

import click
import pytest

from crossloco.cli.main import cli

from .conftest import REPO
from .test_first_hour_scripts import SMOKE

README = (REPO / "README.md").read_text()


def _commands() -> list[str]:
    blocks = re.findall(r"```[a-z]*\n(.*?)```", README, re.S)
    lines = [ln.strip() for b in blocks for ln in b.splitlines()]
    rest = re.sub(r"```[a-z]*\n.*?```", "", README, flags=re.S)
    spans = [" ".join(s.split()) for s in re.findall(r"`([^`]+)`", rest)]  # inline code may wrap lines
    found = [c for c in lines + spans if c.startswith("crossloco ") or c == "crossloco"]
    return sorted({c.split("  #")[0].split(" # ")[0].replace("\\|", "|").strip() for c in found})


def _resolve(tokens: list[str]) -> list[tuple[click.Command, list[str]]]:
    """(command, its arguments) for a README command line; ``a|b|c`` as a subcommand means each of them."""
    cmd, i = cli, 0
    while isinstance(cmd, click.Group) and i < len(tokens) and not tokens[i].startswith("-"):
        names = tokens[i].split("|")
        subs = [cmd.get_command(None, n) for n in names]
        missing = [n for n, c in zip(names, subs) if c is None]
        assert not missing, f"README names `{' '.join(tokens[:i])} {missing[0]}`, which is not a command"
        if len(subs) > 1:
            return [(c, tokens[i + 1:]) for c in subs]
        cmd, i = subs[0], i + 1
    return [(cmd, tokens[i:])]


COMMANDS = _commands()


def test_readme_shows_the_main_commands():
    assert len(COMMANDS) > 10
    for name in ("train", "eval", "export video", "export usd", "export policy", "drive", "sim bench"):
        assert any(c.startswith(f"crossloco {name}") for c in COMMANDS), name


@pytest.mark.parametrize("line", COMMANDS)
def test_readme_command_exists_with_its_options(line):
    tokens = shlex.split(line)[1:]
    for cmd, args in _resolve(tokens):
        assert cmd is not None, line
        known = {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)}
        used = {a.split("=")[0] for a in args if a.startswith("-") and not re.fullmatch(r"-\d.*", a)}
        assert used <= known, f"{line}: {sorted(used - known)} not options of `{cmd.name}`"


def test_every_script_readme_names_is_smoke_tested():
    named = set(re.findall(r"benchmarks/(\w+\.py)", README)) | set(re.findall(r"`(bench_\w+\.py)`", README))
    assert named, "README names no benchmark scripts"
    for script in named:
        assert (REPO / "benchmarks" / script).is_file(), script
        assert script in SMOKE, f"{script} has no smoke run in tests/test_first_hour_scripts.py"
    if "python -m benchmarks" in README:
        assert "__main__.py" in SMOKE
