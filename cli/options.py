"""Click options and parameter types shared by several commands."""

from __future__ import annotations

import re

import click

stochastic_option = click.option(
    "--stochastic", is_flag=True,
    help="Sample the actions from the policy's Gaussian as in training (seed 0) instead of taking its mean. "
         "A policy that leans on its exploration noise falls more often without it.")

training_motions_option = click.option(
    "--training-motions", default=None, metavar="PATH",
    help="The clips the policy trained on, for falls.csv's outside_training and train_share_* when the policy file "
         "does not record what its motions cover, or not its quantiles (files written before runs saved them).")

quiet_option = click.option(
    "--quiet", "-q", is_flag=True,
    help="No progress bars (they are drawn only on a terminal anyway).")


class _Positive(click.ParamType):
    """A number > 0 (``minimum=0``: >= 0): 0 and negative values are refused with one line, not replaced."""

    def __init__(self, kind: type, minimum: float | None = None):
        self.kind, self.minimum = kind, minimum
        self.name = ("non-negative " if minimum is not None else "positive ") + ("integer" if kind is int else "number")

    def convert(self, value, param, ctx):
        if isinstance(value, self.kind) and not isinstance(value, bool):
            x = value
        else:
            try:
                x = self.kind(str(value).strip())
            except ValueError:
                self.fail(f"{value!r} is not {'an integer' if self.kind is int else 'a number'}", param, ctx)
        ok = x >= self.minimum if self.minimum is not None else x > 0
        if not ok or x != x or x in (float("inf"), float("-inf")):  # NaN and inf make no sense as sizes or times
            self.fail(f"{value} is not a {self.name}", param, ctx)
        return x


class LazyChoice(click.Choice):
    """A ``click.Choice`` whose choices ``load()`` gives on first use (a value to check, help to show), so that
    defining the command line loads nothing: the presets, say, live in crossloco.config, which loads NumPy."""

    def __init__(self, load, case_sensitive: bool = True):
        self._load, self._loaded = load, None
        super().__init__((), case_sensitive)

    @property
    def choices(self):
        if self._loaded is None:
            self._loaded = tuple(self._load())
        return self._loaded

    @choices.setter
    def choices(self, value):  # click.Choice.__init__ sets the (empty) eager ones; the loaded ones stand
        pass

    def get_invalid_choice_message(self, value, ctx):
        """click's message, with the nearest choice where one is close (``--preset crosloco``: did you mean
        'crossloco'?)."""
        import difflib

        close = difflib.get_close_matches(str(value), [str(c) for c in self.choices], n=1)
        hint = f" Did you mean '{close[0]}'?" if close else ""
        return super().get_invalid_choice_message(value, ctx) + hint


class DeferredHelp(click.Option):
    """A ``click.Option`` whose ``help`` is a function, called when the help is shown: help that quotes a config
    default without loading the config when the command line is defined."""

    def __init__(self, *args, help, **kwargs):
        super().__init__(*args, **kwargs)
        self._make_help = help

    def get_help_record(self, ctx):
        if self._make_help is not None:
            self.help, self._make_help = self._make_help(), None
        return super().get_help_record(ctx)


positive_int = _Positive(int)
positive_float = _Positive(float)
non_negative_int = _Positive(int, minimum=0)
non_negative_float = _Positive(float, minimum=0.0)

_DEVICE = re.compile(r"^(cpu|cuda)(?::(\d+))?$")


class Interrupted(click.ClickException):
    """Ctrl-C: the message on stderr, and the shell's exit status for SIGINT (128 + 2)."""

    exit_code = 130


def check_device(device: str, param_hint: str = "'--device'") -> str:
    """``device`` if this machine has it, else ``click.BadParameter`` saying what is missing and what to pass.

    Call it before any work: a CUDA device that is not there otherwise fails late, with torch's or Warp's
    "invalid device identifier". Accepts ``auto`` (``cuda`` where a CUDA GPU is present, else ``cpu``), ``cpu``,
    ``cuda`` and ``cuda:N``."""
    if str(device).strip() == "auto":
        return "cuda" if _cuda_available() else "cpu"
    m = _DEVICE.match(str(device).strip())
    if m is None or (m.group(1) == "cpu" and m.group(2) is not None):
        raise click.BadParameter(f"{device!r} is not a device; give auto, cpu, cuda or cuda:N", param_hint=param_hint)
    if m.group(1) == "cpu":
        return "cpu"
    import torch

    if not torch.cuda.is_available():
        raise click.BadParameter(f"{device}: no CUDA GPU found on this machine (no driver or no device); "
                                 "use --device cpu", param_hint=param_hint)
    count, index = torch.cuda.device_count(), int(m.group(2) or 0)
    if index >= count:
        have = "cuda:0" if count == 1 else f"cuda:0 .. cuda:{count - 1}"
        raise click.BadParameter(f"{device}: this machine has {count} CUDA device{'s' if count > 1 else ''} ({have}); "
                                 f"use one of those or --device cpu", param_hint=param_hint)
    return str(device).strip()


def _cuda_available() -> bool:
    """A CUDA GPU is usable here. Without the driver library the answer is no at once, without loading torch (3 s):
    a CPU machine's commands start, and fail on a bad argument, without waiting for it."""
    from crossloco.core.warp_setup import cuda_driver_loadable

    if not cuda_driver_loadable():
        return False
    import torch

    return torch.cuda.is_available()


def device_option(default: str = "auto",
                  help: str = "auto (CUDA where present, else the CPU), cpu, cuda or cuda:N; checked before any work starts.",
                  **kwargs):
    """``--device`` checked (``auto`` resolved) by :func:`check_device` as soon as it is parsed."""
    return click.option("--device", default=default, show_default=True, help=help,
                        callback=lambda ctx, param, value: check_device(value), **kwargs)


def _robot(ctx, param, value):
    """A ``--robot`` value checked as soon as it is parsed: the description must load (one line if not); shipped
    names stay names, description files become absolute paths (:func:`crossloco.robot.embodiment.robot_spec`)."""
    if value is None:
        return None
    from crossloco.robot.description import RobotError
    from crossloco.robot.embodiment import robot_spec

    try:
        return robot_spec(value)
    except RobotError as exc:  # one line naming the file (no usage text: the value's form was right)
        raise click.ClickException(str(exc)) from None


def robot_option(policy: bool = False, default: str | None = None):
    """``--robot NAME|TOML``: a shipped robot (aliengo, a1, go1, go2) or a robot description .toml (docs/robots.md).
    ``policy``: for commands that load a trained policy, where the option is optional and only checked against the
    robot the policy was trained on (the policy's own robot runs); else it picks the robot (``default``, None: the
    config's, aliengo)."""
    if policy:
        help = ("Refuse the policy unless it was trained on this robot (a shipped name or a robot description "
                ".toml). Default: no check; the policy's own robot runs either way.")
    else:
        help = ("The robot: a shipped one (aliengo, a1, go1, go2) or a robot description .toml (docs/robots.md). "
                "Default: aliengo.")
    return click.option("--robot", default=default, metavar="NAME|TOML", callback=_robot, help=help)


def compare_options(what: str, default_name: str):
    """``--compare`` (``what``: the help, what the table holds) and ``--name`` (repeatable, one per source; ``default_name``:
    what names a source without one) for a command that puts several policies side by side, the seeds of one method
    under one name (``eval``, ``robustness``)."""
    def decorate(f):
        f = click.option("--name", "names", multiple=True,
                         help=f"Method name per RUN_OR_CHECKPOINT for the table (default: {default_name}). Those with the "
                              "same name are seeds of one method: the table gives their mean and 95% intervals.")(f)
        return click.option("--compare", is_flag=True, help=what)(f)
    return decorate


def check_sources(sources, compare: bool, names) -> None:
    """One line for what no command with :func:`compare_options` runs: several sources without --compare, or a
    number of --name that is not one per source."""
    from crossloco.core.words import count

    if len(sources) > 1 and not compare:
        raise click.UsageError("several RUN_OR_CHECKPOINT arguments need --compare")
    if names and len(names) != len(sources):
        raise click.BadParameter(f"{count(len(names), 'name')} for {count(len(sources), 'RUN_OR_CHECKPOINT argument')}",
                                 param_hint="--name")
