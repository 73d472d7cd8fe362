"""Compiled row passes of :mod:`fishuav_msgs_py.cdr`: the arithmetic of the Odometry doubles, bit for bit NumPy's.

:func:`odometry_rows` is :func:`fishuav_msgs_py.cdr.odometry_fields_oracle`'s products and sums per row, the same
IEEE operations in the same order (``fastmath=False``: no FMA contraction, no reassociation). The sines and
cosines are NumPy's own ufuncs, computed by the caller once per array (numba's libm ``sin``/``cos`` may differ
from NumPy's SIMD ones in the last bit; an element's NumPy result does not depend on the array's length or
strides). A row with a non-finite input or result makes the pass answer False, and the caller then takes the
oracle (its NaN payloads are NumPy's).

Imported lazily by :mod:`fishuav_msgs_py.cdr` (only where odometry is encoded: the bag writer), so importing the
codecs never loads numba (the figure process must stay without it).
"""

from __future__ import annotations

import math

import numba

jit = numba.njit(cache=True, fastmath=False, nogil=True)

TWIST_AT = 3 + 4 + 36  # the twist's first double in an Odometry's 85 (position, orientation, pose covariance)


@jit
def odometry_rows(position, velocity, rates, cos_h, sin_h, out, column):
    """Write the 13 non-zero doubles of every row's Odometry into ``out[n, column:column + 85]`` (the covariance
    columns are left as they are: zero): position, orientation xyzw, body velocity R^T v, body rates.

    ``cos_h`` / ``sin_h`` (N, 6): cos / sin of the Euler angles (roll, pitch, yaw) then of their halves. False: a
    non-finite velocity, angle or result somewhere (``out`` is then partly written; the caller redoes it)."""
    finite = True
    for n in range(position.shape[0]):
        cf, ct, cp = cos_h[n, 0], cos_h[n, 1], cos_h[n, 2]
        sf, st, sp = sin_h[n, 0], sin_h[n, 1], sin_h[n, 2]
        cr, cq, cy = cos_h[n, 3], cos_h[n, 4], cos_h[n, 5]
        sr, sq, sy = sin_h[n, 3], sin_h[n, 4], sin_h[n, 5]
        out[n, column + 0] = position[n, 0]
        out[n, column + 1] = position[n, 1]
        out[n, column + 2] = position[n, 2]
        qx = sr * cq * cy - cr * sq * sy
        qy = cr * sq * cy + sr * cq * sy
        qz = cr * cq * sy - sr * sq * cy
        qw = cr * cq * cy + sr * sq * sy
        out[n, column + 3] = qx
        out[n, column + 4] = qy
        out[n, column + 5] = qz
        out[n, column + 6] = qw
        a0, a1, a2 = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
        b0, b1, b2 = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
        c0, c1, c2 = -st, ct * sf, ct * cf
        x, y, z = velocity[n, 0], velocity[n, 1], velocity[n, 2]
        v0 = a0 * x + b0 * y + c0 * z
        v1 = a1 * x + b1 * y + c1 * z
        v2 = a2 * x + b2 * y + c2 * z
        at = column + TWIST_AT
        out[n, at + 0] = v0
        out[n, at + 1] = v1
        out[n, at + 2] = v2
        out[n, at + 3] = rates[n, 0]
        out[n, at + 4] = rates[n, 1]
        out[n, at + 5] = rates[n, 2]
        for value in (cf, ct, cp, x, y, z, qx, qy, qz, qw, v0, v1, v2):
            if not math.isfinite(value):
                finite = False
    return finite
