"""CrossLoco: human-motion-driven control of a quadruped, the Unitree Aliengo by default (Li, Jung, Gombolay,
Ha; ICLR 2024).

Data flows one way, and the subpackages follow it (docs/architecture.md): human motion (:mod:`crossloco.motion`)
-> the robot (:mod:`crossloco.robot`) -> the batched simulation (:mod:`crossloco.sim`, Newton physics + the Warp
kernels of :mod:`crossloco.kernels`) -> training (:mod:`crossloco.learn`) -> evaluation
(:mod:`crossloco.evaluation`) -> what a user takes away (:mod:`crossloco.export`) -> live control
(:mod:`crossloco.apps`); :mod:`crossloco.core` and :mod:`crossloco.config` serve them all.

Importing the package loads neither Warp nor torch: Warp is quietened (:mod:`crossloco.core.warp_setup`) when the
first module that runs it is imported.
"""

__version__ = "0.1.0"

# what this module defined before the subpackages; read from their new home on first use
_MOVED = {"_quiet_warp": "quiet_warp", "_cuda_driver_loadable": "cuda_driver_loadable",
          "_init_without_driver_notice": "_init_without_driver_notice", "_NO_DRIVER_NOTICE": "_NO_DRIVER_NOTICE"}


def __getattr__(name: str):
    if name in _MOVED:
        from .core import warp_setup

        return getattr(warp_setup, _MOVED[name])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
