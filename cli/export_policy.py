"""``crossloco export policy``: the trained actor, normaliser baked in, as ONNX or TorchScript."""

from __future__ import annotations

import click

from .options import robot_option


@click.command()
@click.argument("source", metavar="RUN_OR_CHECKPOINT", type=click.Path(path_type=str))
@click.option("--out", "-o", required=True, type=click.Path(dir_okay=False, path_type=str),
              help="Model file to write (.onnx, .pt or .ts); its metadata goes to OUT.json beside it.")
@click.option("--format", "fmt", type=click.Choice(["onnx", "torchscript"], case_sensitive=False), default=None,
              help="Model format; default from the suffix of --out (.onnx -> onnx, .pt/.ts -> torchscript).")
@robot_option(policy=True)
def policy(source, out, fmt, robot):
    """Export the policy of RUN_OR_CHECKPOINT (a run folder, a training checkpoint or a policy file) for
    deployment: obs float32 (batch, 238) = [s_r (47) | x_h (188) | e_root (3)], raw, in (the default,
    env.observe_root_error; (batch, 235) = [s_r | x_h] for preset crossloco-paper and policies trained before
    e_root); the deterministic mean action (batch, 12) out. The observation normaliser is part of the model,
    the batch size is free.

    \b
    OUT.json tells a controller the rest: the observation layout (names and index ranges), the joint
    order, target_q = default_pose + action_scale * clip(action), the PD gains, the 50 Hz policy rate,
    the robot and the source checkpoint. The written model is loaded back and checked against the policy.

    \b
    crossloco export policy runs/2026-12-12_10-00-00_crossloco_aliengo --out policy.onnx
    crossloco export policy data/checkpoints/crossloco_aliengo.pt --out policy.pt
    ONNX needs the onnx package: pip install 'crossloco[export]'.
    """
    from crossloco.export.policy import ExportError, export_policy
    from crossloco.learn.checkpoint import CheckpointError

    try:
        r = export_policy(source, out, fmt, robot=robot)
    except (ExportError, CheckpointError, FileNotFoundError) as e:
        raise click.ClickException(str(e).splitlines()[0] if str(e) else type(e).__name__) from None
    except OSError as e:
        raise click.ClickException(f"cannot write {out}: {e.strerror or e}") from None
    diff = "not run" if r.max_abs_diff != r.max_abs_diff else f"max |diff| {r.max_abs_diff:.1e}"
    click.echo(f"wrote {r.model} ({r.format}, checked with {r.checked_with}: {diff} vs the policy)")
    click.echo(f"wrote {r.metadata}")
