"""What every layer uses: atomic file writes (:mod:`~crossloco.core.io`), rotation maths
(:mod:`~crossloco.core.rotations`), Warp <-> torch streams (:mod:`~crossloco.core.interop`), Warp's console noise
(:mod:`~crossloco.core.warp_setup`), progress bars (:mod:`~crossloco.core.progress`), counts in words (:mod:`~crossloco.core.words`) and the
data-parallel process group (:mod:`~crossloco.core.distributed`). Nothing here imports the rest of crossloco.
"""
