"""Player pages of a policy while it trains (``crossloco train --preview-interval N``).

Every N iterations the runner calls a :class:`TrainingPreviews` with itself; it plays the current policy (mean
action) on one training clip and one held-out clip, whole episodes from the clip's start as ``crossloco view`` does,
and writes each as a self-contained player page, ``RUN/previews/it<iteration>_<clip>.html``
(:func:`crossloco.export.html_player.rollout_page`). The pages play on a task of their own (one env, every clip of
the run's motion set); the runner keeps its RNG states across the call, so a run with previews trains exactly as
one without.
"""

from __future__ import annotations

from pathlib import Path

from crossloco.core.io import write_text_atomic
from crossloco.learn.run_folder import record_written
from crossloco.learn.trained import playback_task

from .html_player import page_html, rollout_page

__all__ = ["TrainingPreviews", "PREVIEW_SECONDS"]

PREVIEW_SECONDS = 10.0  # at most this much of each clip: a page a few hundred kB, a few seconds of CPU per clip


class TrainingPreviews:
    """``TrainingPreviews(seconds)(runner) -> [page paths]``; the playback task is built on the first call (a
    picklable object until then, for the processes of a multi-GPU run)."""

    def __init__(self, seconds: float | None = None):
        self.seconds = PREVIEW_SECONDS if seconds is None else seconds  # read when built, so a test can shorten it
        self._task = None

    def clips(self, runner) -> list[str]:
        """The run's first training clip and its first held-out clip (if it holds any out)."""
        motion = runner.task.motion
        return [motion.names[0], *motion.held_out_names[:1]]

    def __call__(self, runner) -> list[Path]:
        cfg = runner.cfg
        if self._task is None:
            self._task = playback_task(cfg, 1, cfg.env.device, cfg.motion.motions)
        folder = Path(runner.out) / "previews"
        folder.mkdir(parents=True, exist_ok=True)
        written = []
        for clip in self.clips(runner):
            _, data = rollout_page(self._task, runner.policy, runner.mappers, clip, self.seconds,
                                   source=f"{runner.out} iteration {runner.iteration}")
            if data is not None:  # a robot down on its first step has nothing to play
                page = folder / f"it{runner.iteration:06d}_{clip}.html"
                record_written(runner.out, page)
                written.append(write_text_atomic(page, page_html(data)))
        return written
