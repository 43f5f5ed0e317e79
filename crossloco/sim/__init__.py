"""The batched simulation: the Newton scene, the quadruped environment with its observation, reward and
termination kernels, domain randomisation, the motion library on the device, the CrossLoco task (rsl_rl's VecEnv
shape), and the robot in C MuJoCo for sim-to-sim. Imports :mod:`crossloco.motion` and :mod:`crossloco.robot`,
never training.
"""

from crossloco.core.warp_setup import quiet_warp

quiet_warp()  # before any Warp code of this package runs (crossloco.core.warp_setup)
