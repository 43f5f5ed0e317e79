"""Warp's console noise, kept off the console: its banner, its per-module load lines and, on a machine without the
NVIDIA driver, its no-driver notice (:func:`quiet_warp`).

Every module that runs Warp code gets here before Warp starts: :mod:`crossloco.sim` (its ``__init__``) and
:mod:`crossloco.core.interop` call :func:`quiet_warp` when they are imported, so ``import crossloco`` alone loads
neither Warp nor torch. A script that launches :mod:`crossloco.kernels` directly calls it first (the benchmarks do).
"""

import os
import sys

__all__ = ["quiet_warp"]

# printed by Warp's native library (fprintf, so no Python setting reaches it) whenever it starts on a machine
# without the NVIDIA driver, i.e. on every CPU-only run; it says nothing a CPU user can act on
_NO_DRIVER_NOTICE = "Could not find or load the NVIDIA CUDA driver"
_done = False  # quiet_warp ran in this process


def quiet_warp() -> None:
    """Warp prints a banner and one line per loaded module; keep the console for progress (CROSSLOCO_VERBOSE=1
    shows them). Warnings stay on (log level WARNING). Once per process; later calls do nothing."""
    global _done
    if _done:
        return
    _done = True
    if os.environ.get("CROSSLOCO_VERBOSE"):
        return
    import warp as wp

    wp.config.quiet = True  # Warp < 1.10's switch; newer versions read log_level
    wp.config.log_level = wp.LOG_WARNING
    if not _cuda_driver_loadable():
        _init_without_driver_notice(wp)


def _cuda_driver_loadable() -> bool:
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
