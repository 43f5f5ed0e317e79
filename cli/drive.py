"""``crossloco drive``: live human-to-robot control from a stream of human poses."""

from __future__ import annotations

import contextlib
import signal
import threading
from pathlib import Path

import click

from crossloco.apps.drive_io import SOURCES, SpecError

from .options import positive_float, robot_option, stochastic_option


def _open(opener, spec, option, *args):
    """``opener(spec, *args)``, its errors as click's: a bad spec is a bad value of ``option``."""
    try:
        return opener(spec, *args)
    except SpecError as exc:
        raise click.BadParameter(str(exc), param_hint=option) from None
    except ValueError as exc:  # the file it names cannot be read, parsed or written
        raise click.ClickException(str(exc)) from None


@contextlib.contextmanager
def _stop_on_signals():
    """Inside: SIGTERM and SIGINT ask the control loop to stop (the returned dict's ``"signal"`` names the first),
    so that the recording and the summary are still written; the handlers then go back to what they were, and a
    second signal acts as it would have (SIGINT: KeyboardInterrupt, SIGTERM: the process ends). Outside the main
    thread no handler can be set, and nothing is."""
    stop = {"signal": None}
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}

    def handler(signum, frame):
        stop["signal"] = signal.Signals(signum).name
        for sig, old in previous.items():
            signal.signal(sig, old)

    for sig in previous:
        signal.signal(sig, handler)
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@click.command(help=f"""Drive the robot from a stream of human poses with a trained policy.

Every 50 Hz step the policy gets the human feature predicted from the recent past (constant-twist
extrapolation, crossloco/apps/drive.py) and the simulated robot's state, and one JSON line with the joint
targets goes to --out. Bad, late or out-of-order frames, frames timed more than 5 s ahead of the
stream's clock, and all but the newest 8 of the frames that arrive within one step (a flood), are dropped
and counted; a busy machine delays the next step, never bursts to catch up; when no frame has been accepted for --stale seconds (of this
machine's clock) the last command is held. SIGTERM or Ctrl-C stops the loop cleanly: the --record stage
and the summary are still written (a second signal ends the process at once). Sources:

\b
{SOURCES}""")
@click.argument("checkpoint", metavar="RUN_OR_CHECKPOINT")
@click.option("--source", required=True, help="Where the human poses come from (see above).")
@click.option("--seconds", type=positive_float, default=None, help="Stop after this much stream time [s].")
@click.option("--realtime", is_flag=True, help="Pace recorded sources to the wall clock (live sources always are).")
@click.option("--stale", type=positive_float, default=0.5, show_default=True,
              help="Hold the last command after this long without frames [s].")
@click.option("--out", default="-", show_default=True,
              help="Where the JSON lines go: - for stdout, a file, or udp:HOST:PORT (one datagram per step).")
@click.option("--skeleton-map", default=None, help="Skeleton map for bvh: sources (default: detected).")
@click.option("--record", "record", type=click.Path(path_type=Path), default=None,
              help="Also write the live simulation as an animated USD stage (.usda/.usdc, + .npz sidecar) at the end.")
@robot_option(policy=True)
@stochastic_option
def drive(checkpoint, source, seconds, realtime, stale, out, skeleton_map, record, robot, stochastic):
    from crossloco.apps import drive as D
    from crossloco.apps.drive_io import RecordedSource, open_sink, open_source
    from crossloco.config import override
    from crossloco.core.words import count
    from crossloco.learn.checkpoint import CheckpointError, load_policy
    from crossloco.learn.networks import action_noise
    from crossloco.robot.embodiment import motion_base_height
    from crossloco.sim.env import QuadrupedEnv

    try:
        cfg, policy, mappers = load_policy(checkpoint, robot=robot)
    except (FileNotFoundError, CheckpointError) as exc:
        raise click.ClickException(str(exc)) from None
    src = _open(open_source, source, "--source", skeleton_map)
    # no time-out, and no reset on distance from s̄_root: a live robot keeps going (as in evaluation)
    from crossloco.core.progress import first_run_note

    with first_run_note():  # on a terminal only (stderr), never on --out's stream
        env = QuadrupedEnv(cfg=override(cfg.env, num_envs=1, device="cpu", episode_length_s=1e6, max_root_distance=0.0))
    if record is not None and record.suffix.lower() not in (".usda", ".usdc", ".usd"):
        raise click.BadParameter(f"{record}: give a .usda, .usdc or .usd path", param_hint="--record")
    stream = D.FeatureStream(cfg.motion.future_offsets_s, stale_s=stale, robot_base_height=motion_base_height(cfg.motion, cfg.env.robot))
    controller = D.DriveController(policy, env, stream, record=record is not None, noise=action_noise(stochastic, "cpu"),
                                   mappers=mappers, cpd_mode=cfg.mapper.cpd_mode)
    with _stop_on_signals() as stop:
        with src, _open(open_sink, out, "--out") as sink:
            stopped = lambda: stop["signal"] is not None  # noqa: E731
            try:
                if isinstance(src, RecordedSource):
                    stats = D.replay(controller, src.frames, emit=sink.emit, max_seconds=seconds, realtime=realtime,
                                     should_stop=stopped)
                else:
                    stats = D.live(controller, src.poll, emit=sink.emit, max_seconds=seconds, should_stop=stopped)
            except KeyboardInterrupt:  # a second Ctrl-C
                stats = controller.stream.stats
        if stop["signal"]:
            click.echo(f"drive: stopped by {stop['signal']}", err=True)
        if record is not None:
            from crossloco.export.usd import write_usd

            try:
                rec = D.recording(controller, Path(str(source)).stem or "drive")
                click.echo(f"wrote {write_usd(rec, record, asset_path=env.robot.asset())}", err=True)
            except (ValueError, OSError) as exc:
                raise click.ClickException(f"{record}: {exc}") from None
        restarts = f", {count(stats.restarts, 'restart')}" if stats.restarts else ""
        click.echo(f"drive: {count(stats.frames, 'frame')}, dropped {stats.malformed} malformed / {stats.nonfinite} non-finite / "
                   f"{stats.out_of_order} out of order / {stats.far_ahead} far ahead / {stats.superseded} superseded; "
                   f"{count(stats.held_steps, 'step')} held"
                   f"{restarts}", err=True)
