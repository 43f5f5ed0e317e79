"""Warp kernels of crossloco (installed as ``crossloco.kernels``).

- ``observations``: robot pose/state assembly (p_r 17, s_r 47, root 5) and PD targets.
- ``rewards``: root tracking, torque, joint-limit and the weighted sum (paper Sec. 4.3).
- ``terminations``: ground contact, non-finite state, solver overflow, time-out and resets.
- ``numpy_reference``: NumPy versions of the reward terms, the reference for tests and benchmarks.
"""
