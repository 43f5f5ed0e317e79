# SPDX-License-Identifier: BSD-3-Clause
"""``@wp.func`` helpers called by more than one kernel module, defined once here."""

import math

import warp as wp

TWO_PI = wp.constant(2.0 * math.pi)
PI = wp.constant(math.pi)
# the joints every robot description drives (4 legs x hip, thigh, calf): the kernels' loops and s_r's offsets
# (17 = 5 + 12, 23, 35, 47) are written for it; host code reads the layout from crossloco/sim/layout.py
NUM_JOINTS = 12


@wp.func
def wrap_angle(a: float):
    """Wrap an angle to [-pi, pi): ``a - 2 pi floor((a + pi) / (2 pi))``. NaN/inf give NaN."""
    return a - TWO_PI * wp.floor((a + PI) / TWO_PI)
