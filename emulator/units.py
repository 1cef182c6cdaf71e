"""Unit conversion factors: multiply a value in the named unit to get SI.

Inside the emulator everything is SI (rad, rad/s, m/s, m/s^2, s); a name that holds anything
else carries the unit as a suffix (``heading_deg``, ``cycle_time_ms``). These factors are for
the edges (tests, the bench's scenario mapping, the benchmark):
``arw_rad_per_sqrt_s = 0.002 * DEG_PER_SQRT_H``.
"""

from __future__ import annotations

import math

DEG = math.pi / 180.0
"""1 degree in rad."""
ARCSEC = DEG / 3600.0
"""1 arcsecond in rad (4.8481368e-6)."""
DEG_PER_H = DEG / 3600.0
"""1 deg/h in rad/s (4.8481368e-6, physics brief section 2)."""
DEG_PER_SQRT_H = DEG / 60.0
"""1 deg/sqrt(h) in rad/sqrt(s): sqrt(3600 s) = 60 sqrt(s)."""
G0 = 9.80665
"""Standard gravity in m/s^2 (only for the g and ug units, never as the local gravity)."""
UG = G0 * 1e-6
"""1 micro-g in m/s^2 (9.80665e-6, physics brief section 2)."""
UG_PER_SQRT_HZ = UG
"""1 ug/sqrt(Hz) in (m/s^2)/sqrt(Hz) = m/s/sqrt(s)."""
PPM = 1e-6
"""1 part per million, dimensionless."""
