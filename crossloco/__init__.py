"""CrossLoco: human-motion-driven control of a Unitree Aliengo (Li, Jung, Gombolay, Ha; ICLR 2024).

Data flows one way: motion library -> environment (:mod:`crossloco.env`, Newton physics + the Warp
kernels of :mod:`crossloco.kernels`) -> rollout buffer -> PPO and mapper updates.
"""

import os

__version__ = "0.1.0"


def _quiet_warp() -> None:
    """Warp prints one line per compiled module; keep the console for progress (CROSSLOCO_VERBOSE=1 shows it)."""
    if os.environ.get("CROSSLOCO_VERBOSE"):
        return
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING


_quiet_warp()
