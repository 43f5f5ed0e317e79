"""``crossloco drive``: live human-to-robot control from a stream of human poses."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click  # noqa: I001

from .options import positive_float, stochastic_option

SOURCES = """\b
  bvh:FILE.bvh           a recorded clip, replayed frame by frame (its skeleton detected or --skeleton-map)
  humanml3d:FILE.npy     text-to-motion output (HumanML3D 22-joint positions, 20 fps, Y-up)
  scripted:SPEC          a scripted character controller, SPEC = SECONDS,SPEED,TURN[;...] (m/s, deg/s),
                         e.g. scripted:3,1.0,0;4,1.0,30  (walk 3 s straight, then turn left at 30 deg/s)
  stdin                  JSON lines, one frame each (format: crossloco/drive.py)
  udp:HOST:PORT          JSON datagrams, one frame each"""


def _recorded_frames(source: str, skeleton_map):
    """(t, joints (15, 3)) tuples of a recorded or scripted source."""
    kind, _, arg = source.partition(":")
    if kind in ("bvh", "humanml3d"):
        from crossloco.motion_library import load_motion_file

        clip = load_motion_file(arg, skeleton_map)
    elif kind == "scripted":
        from crossloco import synth
        from crossloco.bvh import parse_bvh
        from crossloco.human import clip_from_motion

        try:
            segments = [tuple(float(v) for v in seg.split(",")) for seg in arg.split(";") if seg.strip()]
            if not segments or any(len(s) != 3 for s in segments):
                raise ValueError
        except ValueError:
            raise click.BadParameter(f"scripted:{arg}: give SECONDS,SPEED,TURN[;SECONDS,SPEED,TURN...]", param_hint="--source") from None
        clip = clip_from_motion(parse_bvh(synth.generate(synth.command_clip(segments)), source="scripted"))
    else:
        return None
    return [(k / clip.rate_hz, clip.canonical[k]) for k in range(clip.num_frames)]


def _live_poll(source: str):
    import select
    import socket

    if source == "stdin":
        def poll():
            lines = []
            while select.select([sys.stdin], [], [], 0)[0]:
                line = sys.stdin.readline()
                if not line:
                    break
                lines.append(line)
            return lines
        return poll
    kind, _, addr = source.partition(":")
    if kind == "udp":
        host, _, port = addr.rpartition(":")
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind((host or "0.0.0.0", int(port)))
        except (ValueError, OSError) as exc:
            raise click.BadParameter(f"{source}: cannot listen ({exc})", param_hint="--source") from None
        sock.setblocking(False)

        def poll():
            out = []
            while True:
                try:
                    out.append(sock.recv(65536))
                except BlockingIOError:
                    return out
        return poll
    raise click.BadParameter(f"unknown source {source!r}; one of:\n{SOURCES}", param_hint="--source")


def _sink(out: str):
    """``(closable or None, emit)`` for --out: stdout, a file, or UDP datagrams to HOST:PORT."""
    if out == "-":
        return None, lambda cmd: print(json.dumps(cmd), flush=True)
    if out.startswith("udp:"):
        import socket

        host, _, port = out[4:].rpartition(":")
        try:
            addr = (host or "127.0.0.1", int(port))
        except ValueError:
            raise click.BadParameter(f"{out}: give udp:HOST:PORT", param_hint="--out") from None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        return sock, lambda cmd: sock.sendto(json.dumps(cmd).encode(), addr)
    try:
        f = open(out, "w")
    except OSError as exc:
        raise click.ClickException(f"{out}: cannot write ({exc.strerror})") from None
    return f, lambda cmd: print(json.dumps(cmd), file=f, flush=True)


@click.command(help=f"""Drive the robot from a stream of human poses with a trained policy.

Every 50 Hz step the policy gets the human feature predicted from the recent past (constant-twist
extrapolation, crossloco/drive.py) and the simulated robot's state, and one JSON line with the joint
targets goes to --out. Bad, late or out-of-order frames are dropped and counted; when no valid frame
arrives for --stale seconds the last command is held. Sources:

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
@stochastic_option
def drive(checkpoint, source, seconds, realtime, stale, out, skeleton_map, record, stochastic):
    from crossloco import drive as D
    from crossloco.checkpoint import CheckpointError, load_policy
    from crossloco.config import override
    from crossloco.env import AliengoEnv
    from crossloco.networks import action_noise

    try:
        cfg, policy, _ = load_policy(checkpoint)
    except (FileNotFoundError, CheckpointError) as exc:
        raise click.ClickException(str(exc)) from None
    try:
        frames = _recorded_frames(source, skeleton_map)
    except (ValueError, OSError) as exc:
        raise click.ClickException(str(exc)) from None
    poll = None if frames is not None else _live_poll(source)
    # no time-out, and no reset on distance from s̄_root: a live robot keeps going (as in evaluation)
    from crossloco.progress import first_run_note

    with first_run_note():  # on a terminal only (stderr), never on --out's stream
        env = AliengoEnv(cfg=override(cfg.env, num_envs=1, device="cpu", episode_length_s=1e6, max_root_distance=0.0))
    if record is not None and record.suffix.lower() not in (".usda", ".usdc", ".usd"):
        raise click.BadParameter(f"{record}: give a .usda, .usdc or .usd path", param_hint="--record")
    stream = D.FeatureStream(cfg.motion.future_offsets_s, stale_s=stale, robot_base_height=cfg.motion.robot_base_height)
    controller = D.DriveController(policy, env, stream, record=record is not None, noise=action_noise(stochastic, "cpu"))
    sink, emit = _sink(out)
    try:
        if frames is not None:
            stats = D.replay(controller, frames, emit=emit, max_seconds=seconds, realtime=realtime)
        else:
            stats = D.live(controller, poll, emit=emit, max_seconds=seconds)
    except KeyboardInterrupt:
        stats = controller.stream.stats
    finally:
        if sink is not None:
            sink.close()
    if record is not None:
        from crossloco.usd_export import write_usd

        try:
            click.echo(f"wrote {write_usd(D.recording(controller, Path(str(source)).stem or 'drive'), record)}", err=True)
        except (ValueError, OSError) as exc:
            raise click.ClickException(f"{record}: {exc}") from None
    click.echo(f"drive: {stats.frames} frames, dropped {stats.malformed} malformed / {stats.nonfinite} non-finite / "
               f"{stats.out_of_order} out of order; {stats.held_steps} steps held", err=True)
