"""The INS computer's own constants: WGS-84 Earth rate and normal gravity, unit factors.

The DUT shim stands in for independent INS firmware, so it keeps its own copy of these
constants (it never imports the emulator). Values as in docs/conventions.md.
"""

from __future__ import annotations

import math

OMEGA_IE = 7.292115e-5
"""WGS-84 Earth rotation rate, rad/s."""

GRAVITY_EQUATOR = 9.7803253359
"""WGS-84 normal gravity on the equator, m/s^2."""
SOMIGLIANA_K = 0.00193185265241
"""Somigliana's constant k of WGS-84."""
ECCENTRICITY_SQ = 0.00669437999013
"""First eccentricity squared of the WGS-84 ellipsoid."""
FREE_AIR_GRADIENT = 3.086e-6
"""Free-air gravity gradient, (m/s^2) per metre of height."""

UG = 9.80665e-6
"""One micro-g in m/s^2."""
DEG_PER_H = math.pi / 180.0 / 3600.0
"""One degree per hour in rad/s (4.8481368e-6)."""
ARCSEC = math.pi / 180.0 / 3600.0
"""One arcsecond in rad."""


def gravity(lat_rad: float, height_m: float = 0.0) -> float:
    """Normal gravity magnitude (m/s^2): Somigliana on the WGS-84 ellipsoid, free-air term.

    ``g = 9.7803253359 (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L) - 3.086e-6 h``.
    """
    s2 = math.sin(lat_rad) ** 2
    return GRAVITY_EQUATOR * (1.0 + SOMIGLIANA_K * s2) / math.sqrt(1.0 - ECCENTRICITY_SQ * s2) - FREE_AIR_GRADIENT * height_m
