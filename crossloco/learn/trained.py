"""A trained policy ready to play: a checkpoint's networks on the task they were trained on.

Evaluation, export and live control start here (:func:`load_trained`): the policy file (or run folder, or
training checkpoint) gives the config, the actor-critic and the mappers
(:func:`crossloco.learn.checkpoint.load_policy`) with the ranges of its training motions, and the config builds the task
(:class:`crossloco.sim.task.CrossLocoTask`) with every clip of the motion set.
"""

from __future__ import annotations

from dataclasses import dataclass

from crossloco.config import TrainConfig, override
from crossloco.sim.task import CrossLocoTask

from .checkpoint import CheckpointError, load, policy_from_state, slim
from .mappers import Mappers
from .networks import ActorCritic

__all__ = ["Trained", "load_trained", "playback_task"]


@dataclass
class Trained:
    """A trained policy ready to play: the task it was trained on (with the given envs and clips), its
    actor-critic and its mappers, both in eval mode on the task's device."""

    task: CrossLocoTask
    policy: ActorCritic
    mappers: Mappers
    # what the training motions cover (crossloco.evaluation.falls.training_ranges), None in older files
    motion_ranges: dict | None = None

    @property
    def cfg(self) -> TrainConfig:
        return self.task.cfg


def load_trained(path, num_envs: int, device: str = "cpu", motions=None, robot: str | None = None,
                 training_motions=None, **overrides) -> Trained:
    """The policy of a run folder, checkpoint or policy file on its task with ``num_envs``, ``device`` and
    ``motions`` (None: the shipped clips), every clip of the set (held-out ones labelled). The training-only
    early termination on root distance is off (an episode is judged whole), unless ``env__max_root_distance``
    is passed, and so is any domain randomisation the policy trained with (the nominal robot), unless
    ``env__randomization__...`` overrides are passed (``crossloco robustness``). ``robot``: refuse a policy trained
    on another robot (:func:`crossloco.learn.checkpoint.load_policy`). ``training_motions``: the clips the policy
    trained on, whose ranges (:func:`crossloco.motion.coverage.ranges_of_motions`) replace the file's record; for
    files written before runs recorded them."""
    state = slim(load(path))
    cfg, ac, mappers = policy_from_state(state, path, robot=robot)
    task = playback_task(cfg, num_envs, device, motions, **overrides)
    takes, gives = ac.actor[0].in_features, ac.log_std.shape[0]
    if (takes, gives) != (task.num_obs, task.num_actions):  # weights of another robot or input layout, under this config
        raise CheckpointError(f"{path}: the policy takes {takes} observations and gives {gives} actions, but its robot and "
                              f"config have {task.num_obs} and {task.num_actions}")
    ranges = state.get("motion_ranges")
    if training_motions:
        from crossloco.motion.coverage import ranges_of_motions

        ranges = ranges_of_motions(training_motions, cfg.motion)
    return Trained(task, ac.to(task.device).eval(), mappers.to(task.device).eval(), ranges)


def playback_task(cfg: TrainConfig, num_envs: int, device: str = "cpu", motions=None, **overrides) -> CrossLocoTask:
    """The task a policy trained with ``cfg`` is played on (:func:`load_trained`'s): ``num_envs`` on ``device``,
    every clip of ``motions`` (None: the shipped clips), whole episodes (no root-distance termination), the
    nominal robot (no domain randomisation), unless ``overrides`` say otherwise."""
    cfg = override(cfg, **{"env__num_envs": num_envs, "env__device": device, "motion__motions": motions and str(motions),
                           "env__max_root_distance": 0.0, "env__randomization__enabled": False, **overrides})
    return CrossLocoTask(cfg, part="all")
