"""The Earth at rest: WGS-84 rotation rate and normal gravity, and the stationary truth.

Conventions (physics brief section 2): navigation frame n is ENU, body frame b is RFU.
A body at rest at latitude ``L`` senses ``omega_ib_b = C_b_n.T @ omega_ie_n`` with
``omega_ie_n = [0, Omega cos L, Omega sin L]`` and ``f_ib_b = C_b_n.T @ [0, 0, g]``.

This module is the emulator's own copy; the DUT shim keeps an independent one.
"""

from __future__ import annotations

import numpy as np

OMEGA_IE = 7.292115e-5
"""WGS-84 Earth rotation rate, rad/s."""

GRAVITY_EQUATOR = 9.7803253359
"""WGS-84 normal gravity on the equator, m/s^2."""
SOMIGLIANA_K = 0.00193185265241
"""Somigliana's constant k = (b g_p) / (a g_e) - 1."""
ECCENTRICITY_SQ = 0.00669437999013
"""First eccentricity squared e^2 of the WGS-84 ellipsoid."""
FREE_AIR_GRADIENT = 3.086e-6
"""Free-air gravity gradient, (m/s^2) per m of height (docs/conventions.md)."""


def gravity_mps2(lat_rad, height_m=0.0):
    """WGS-84 normal gravity magnitude at geodetic latitude ``lat_rad`` and height ``height_m``.

    Somigliana's closed form on the ellipsoid,
    ``g0 = 9.7803253359 (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L)``, minus the free-air term
    ``3.086e-6 h`` (docs/conventions.md). Accepts scalars or arrays (broadcast); returns m/s^2.
    """
    lat = np.asarray(lat_rad, dtype=float)
    h = np.asarray(height_m, dtype=float)
    s2 = np.sin(lat) ** 2
    g = GRAVITY_EQUATOR * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - ECCENTRICITY_SQ * s2) - FREE_AIR_GRADIENT * h
    return float(g) if g.ndim == 0 else g


def omega_ie_n(lat_rad) -> np.ndarray:
    """Earth rate in the ENU navigation frame, ``[0, Omega cos L, Omega sin L]`` in rad/s, shape (3,)."""
    return np.array([0.0, OMEGA_IE * np.cos(lat_rad), OMEGA_IE * np.sin(lat_rad)])


def gravity_n(lat_rad, height_m=0.0) -> np.ndarray:
    """Specific force of a body at rest in ENU, ``[0, 0, g]`` in m/s^2, shape (3,).

    (The reaction to gravity: an accelerometer at rest reads +g along Up.)
    """
    return np.array([0.0, 0.0, gravity_mps2(lat_rad, height_m)])
