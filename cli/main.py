"""``crossloco``: the command line. Each command lives in the module named for it (``export video``:
export_video.py); options.py and rollouts.py hold what several share."""

from __future__ import annotations

import os

import click

from .asset import asset
from .data import data
from .drive import drive
from .eval import eval_cmd
from .experiment import experiment
from .export import export
from .options import Interrupted
from .robustness import robustness
from .sim import sim
from .sim2sim import sim2sim
from .train import plot, train
from .view import view


class _Group(click.Group):
    """The ``crossloco`` group: Ctrl-C anywhere in a command ends it with one line and exit status 130."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            raise Interrupted("interrupted") from None


def _verbose(ctx, param, value):
    if value:  # before any command loads Warp; the environment variable reaches spawned training processes too
        from crossloco.core.warp_setup import set_verbose

        os.environ["CROSSLOCO_VERBOSE"] = "1"
        set_verbose(True)
    return value


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="crossloco")
@click.option("--verbose", is_flag=True, expose_value=False, is_eager=True, callback=_verbose,
              help="Let Warp print what it keeps quiet by default: its start-up banner, one line per loaded kernel "
                   "module and, on a machine without the NVIDIA driver, its CUDA-driver notice "
                   "(also CROSSLOCO_VERBOSE=1).")
def cli():
    """CrossLoco: human motion capture -> control of a quadruped (the Unitree Aliengo, or any robot given with --robot),
    simulated with Newton on Warp.

    \b
    crossloco asset build   a robot's USD asset from its URDF and description (aliengo, go2, go1, a1)
    crossloco sim bench     environment-step and bare-physics throughput
    crossloco data          synth / inspect / preview human motion clips
    crossloco train         train a policy (PPO + co-trained R2H/H2R mappers)
    crossloco plot          a run's training curves (training.png)
    crossloco eval          ACR, DIV, RTR of a trained policy; --compare for the paper's table
    crossloco robustness    the same under pushes, friction, latency and payload changes
    crossloco experiment    an experiment file's runs side by side, resumed, evaluated and recorded
    crossloco export        deployable policies, USD trajectories, videos, HTML players
    crossloco view          play a rollout in the browser (an HTML player page)
    crossloco sim2sim       the exported policy in C MuJoCo (ONNX Runtime), eval's table
    crossloco drive         live control from a stream of human poses
    """


cli.add_command(asset)
cli.add_command(sim)
cli.add_command(data)
cli.add_command(train)
cli.add_command(plot)
cli.add_command(eval_cmd)
cli.add_command(robustness)
cli.add_command(experiment)
cli.add_command(drive)
cli.add_command(export)
cli.add_command(view)
cli.add_command(sim2sim)


def main():
    cli()


if __name__ == "__main__":
    main()
