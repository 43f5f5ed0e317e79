"""Warp kernels of crossloco (installed as ``crossloco.kernels``); they depend on Warp and nothing of crossloco.

- ``observations``: robot pose/state assembly (p_r 17, s_r 47, root 5, e_root 3) and PD targets.
- ``rewards``: root tracking, torque, joint-limit and the weighted sum in one kernel (paper Sec. 4.3).
- ``imitation``: the DeepMimic baseline's tracking reward.
- ``terminations``: ground contact, non-finite state, solver overflow, time-out and resets.
- ``motion``: the motion library's gathers (x_h, p_h, s̄_root).
- ``common``: ``@wp.func`` helpers shared by those modules.

The NumPy references of the reward and root-error kernels, and the unfused reward kernels, live in
tests/reference_kernels.py.
"""
