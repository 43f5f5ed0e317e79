# SPDX-License-Identifier: BSD-3-Clause
"""``@wp.func`` helpers called by more than one kernel module, defined once here."""

import math

import warp as wp

TWO_PI = wp.constant(2.0 * math.pi)
PI = wp.constant(math.pi)


@wp.func
def wrap_angle(a: float):
    """Wrap an angle to [-pi, pi): ``a - 2 pi floor((a + pi) / (2 pi))``. NaN/inf give NaN."""
    return a - TWO_PI * wp.floor((a + PI) / TWO_PI)
