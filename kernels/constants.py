# SPDX-License-Identifier: BSD-3-Clause
"""The Aliengo's leg geometry from its official URDF, defined once for the kernels and crossloco.retarget.

Plain floats, so that this module depends on nothing: kernels wrap them in ``wp.constant``, crossloco.retarget
builds its per-leg arrays from them. The four legs mirror each other, so one magnitude per axis describes all
of them; the signs per leg (FR, FL, RR, RL) are x +, +, -, - and y -, +, -, +.
"""

HIP_X = 0.2407  # |x| of the hip joints in the trunk frame [m]
HIP_Y = 0.051  # |y| of the hip joints in the trunk frame [m]
THIGH_Y = 0.0868  # |y| of the thigh joint from its hip joint [m]
L_THIGH = 0.25  # thigh joint to knee [m]
L_CALF = 0.25  # knee to foot centre [m]
FOOT_RADIUS = 0.0265  # foot sphere [m]
