"""Warp's console noise, kept off the console: its banner, its per-module load lines and, on a machine without the
NVIDIA driver, its no-driver notice (:func:`quiet_warp`); :func:`set_verbose` (``crossloco --verbose``,
``CROSSLOCO_VERBOSE=1``) brings them back.

Every module that runs Warp code gets here before Warp starts: :mod:`crossloco.sim` (its ``__init__``) and
:mod:`crossloco.core.interop` call :func:`quiet_warp` when they are imported, so ``import crossloco`` alone loads
neither Warp nor torch. A script that launches :mod:`crossloco.kernels` directly calls it first (the benchmarks do).
"""

import os
import sys

__all__ = ["cuda_driver_loadable", "quiet_warp", "set_verbose", "verbose"]

# printed by Warp's native library (fprintf, so no Python setting reaches it) whenever it starts on a machine
# without the NVIDIA driver, i.e. on every CPU-only run; it says nothing a CPU user can act on
_NO_DRIVER_NOTICE = "Could not find or load the NVIDIA CUDA driver"
_done = False  # quiet_warp ran in this process
_verbose = None  # set_verbose's choice; None: CROSSLOCO_VERBOSE decides


def verbose() -> bool:
    """Whether Warp may speak: :func:`set_verbose`'s choice, else the ``CROSSLOCO_VERBOSE`` environment variable."""
    return _verbose if _verbose is not None else bool(os.environ.get("CROSSLOCO_VERBOSE"))


def set_verbose(on: bool = True) -> None:
    """Let Warp print its banner, per-module load lines and no-driver notice (``on=False``: keep them off again).
    Called before Warp starts (before the first import of :mod:`crossloco.sim`) it brings all of them back; after,
    the banner and the notice are already past and only the load lines follow."""
    global _verbose
    _verbose = bool(on)
    if _done and "warp" in sys.modules:
        _apply(sys.modules["warp"], _verbose)


def _apply(wp, loud: bool) -> None:
    wp.config.quiet = not loud  # Warp < 1.10's switch; newer versions read log_level
    wp.config.log_level = wp.LOG_INFO if loud else wp.LOG_WARNING  # warnings stay on either way


def quiet_warp() -> None:
    """Warp prints a banner and one line per loaded module; keep the console for progress unless :func:`verbose`.
    Warnings stay on (log level WARNING). Once per process; later calls do nothing."""
    global _done
    if _done:
        return
    _done = True
    if verbose():
        return
    import warp as wp

    _apply(wp, False)
    if not cuda_driver_loadable():
        _init_without_driver_notice(wp)


def cuda_driver_loadable() -> bool:
    """Whether Warp will find the CUDA driver library (the same names it tries); True where Warp has no CUDA."""
    import ctypes

    if sys.platform == "darwin":
        return True
    for name in ("nvcuda.dll",) if sys.platform == "win32" else ("libcuda.so", "libcuda.so.1"):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            pass
    return False


def _init_without_driver_notice(wp) -> None:
    """``wp.init()`` now, with its native stderr captured and replayed minus the no-driver notice: anything
    else Warp says while it starts still reaches stderr."""
    import tempfile

    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no usable fd 2 (embedded, closed): init as Warp would
        wp.init()
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            wp.init()
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode(errors="replace")
    kept = [line for line in text.splitlines(keepends=True) if _NO_DRIVER_NOTICE not in line]
    if kept:
        sys.stderr.write("".join(kept))
        sys.stderr.flush()
