"""Progress on long work (rollouts, renders, training, benchmarks): tqdm bars and a note while kernels compile.

Every caller goes through these two functions, so all bars look alike and obey the same rule: they are drawn
on stderr only when it is a terminal (tqdm's ``disable=None``) and never with ``quiet``. Logs, pipes, CI and
tests therefore get nothing from here; lines a command prints while a bar runs go through ``bar.write(line)``
(tqdm's write, which keeps the bar intact).

    from crossloco.core.progress import first_run_note, progress

    with first_run_note():           # a note with the elapsed time, only if the block takes a while
        runner = Runner(cfg, out)
    with progress(total=n, desc="rollout walk", unit="step") as bar:
        for _ in range(n):
            ...
            bar.update()
"""

from __future__ import annotations

import contextlib
import numbers
import sys
import threading
import time
from typing import IO, Iterable, Iterator

from tqdm import tqdm

__all__ = ["progress", "follow", "first_run_note", "COMPILING"]

COMPILING = "loading Warp kernels (compiling them takes a minute, on the first run only)"


def progress(total: int | float | Iterable | None = None, desc: str = "", quiet: bool = False, unit: str = "it",
             file: IO[str] | None = None, **kwargs) -> tqdm:
    """A tqdm bar (count, rate, ETA) on ``file`` (default stderr); disabled if ``quiet`` or ``file`` is not a
    terminal. ``total`` is a count (update the bar yourself) or an iterable to wrap (``for x in progress(xs)``).
    Extra keyword arguments go to tqdm (``initial``, ``leave``, ``postfix``...)."""
    iterable = None
    if total is not None and not isinstance(total, numbers.Real):
        iterable, total = total, None  # tqdm takes the length from the iterable
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=file if file is not None else sys.stderr,
                disable=True if quiet else None, dynamic_ncols=True, **kwargs)


def follow(bar: tqdm):
    """A ``progress(done, total, label=None)`` callback that sets ``bar`` to ``done`` of ``total`` (and shows the
    label), for library functions that report their own progress (``evaluate``, ``sim2sim``)."""

    def advance(done: int, total: int, label: str | None = None) -> None:
        bar.total, bar.n = total, done
        if label is None:
            bar.refresh()
        else:
            bar.set_postfix_str(label, refresh=True)

    return advance


@contextlib.contextmanager
def first_run_note(message: str = COMPILING, quiet: bool = False, after_s: float = 10.0,
                   file: IO[str] | None = None) -> Iterator[None]:
    """While the block runs longer than ``after_s`` seconds, show ``message`` with the elapsed time.

    Warp compiles a module the first time it is used and caches it on disk, so a first run can sit silent for
    a minute where later runs take seconds; the note appears only in the slow case. Same rules as
    :func:`progress` (terminal only, never with ``quiet``)."""
    stream = file if file is not None else sys.stderr
    if quiet or not _is_tty(stream):
        yield
        return
    done, outcome, t0 = threading.Event(), ["done"], time.time()

    def tick():
        if done.wait(after_s):
            return
        bar = tqdm(desc=message, file=stream, bar_format="{desc}: {elapsed}", leave=True, dynamic_ncols=True)
        bar.start_t = t0  # count from the block's start, not from when the note appears
        while not done.wait(0.5):  # kernel builds release the GIL (ctypes), so this thread keeps ticking
            bar.refresh()
        bar.set_description_str(f"{message}: {outcome[0]} after {bar.format_interval(time.time() - t0)}", refresh=False)
        bar.bar_format = "{desc}"
        bar.close()

    thread = threading.Thread(target=tick, name="first_run_note", daemon=True)
    thread.start()
    try:
        yield
    except BaseException:
        outcome[0] = "stopped"
        raise
    finally:
        done.set()
        thread.join()


def _is_tty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False
