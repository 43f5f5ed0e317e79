"""``crossloco export slim``: a training checkpoint slimmed to a policy file, like the shipped ones."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.argument("source", metavar="RUN_OR_CHECKPOINT", type=click.Path(exists=True, path_type=Path))
@click.option("--out", "-o", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Policy file to write (.pt).")
@click.option("--half", is_flag=True,
              help="Store the network weights as float16, as the shipped policies do (half the size; the normaliser "
                   "statistics stay float32; the mean action moves by about 1e-3).")
@click.option("--note", default="", help="A line of text stored in the file (where it came from, its licence).")
def slim(source: Path, out: Path, half: bool, note: str):
    """Slim a training checkpoint (a run folder means its checkpoints/last.pt) into a policy file: the config,
    the actor with its observation normaliser and the mappers with their pose statistics; no critic, optimiser,
    RNG or env state (it cannot be resumed; `train --init-from` starts a new run from it). Every command that takes
    a policy (eval, export, view, drive, sim2sim) reads it. The written file is loaded back and its mean action
    compared with the checkpoint's.

    \b
    crossloco export slim runs/2026-12-16_14-25-01_crossloco_aliengo --out my_policy.pt --half
    """
    from crossloco.learn.checkpoint import CheckpointError, slim_checkpoint

    try:
        r = slim_checkpoint(source, out, half_weights=half, note=note)
    except (CheckpointError, FileNotFoundError) as exc:
        raise click.ClickException(str(exc)) from None
    except OSError as exc:
        raise click.ClickException(f"cannot write {out}: {exc.strerror or exc}") from None
    click.echo(f"wrote {r.path} ({r.bytes / 1e6:.1f} MB from {r.source_bytes / 1e6:.1f} MB; "
               f"{'float16' if half else 'float32'} weights, mean action max |diff| {r.max_abs_diff:.1e} vs the checkpoint)")
