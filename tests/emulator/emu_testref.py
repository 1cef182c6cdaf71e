"""Independent references for the emulator tests, written from docs/conventions.md.

Nothing here imports the emulator: a bug shared by the emulator and its test would otherwise
pass unnoticed.
"""

import math

import numpy as np

OMEGA = 7.292115e-5  # WGS-84, rad/s (conventions)
UG = 9.80665e-6
ARCSEC = math.pi / 180 / 3600
DEG = math.pi / 180


def gravity(lat, h=0.0):
    s2 = math.sin(lat) ** 2
    return 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(1 - 0.00669437999013 * s2) - 3.086e-6 * h


def Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def C_b_n(roll, pitch, heading):
    return Rz(-heading) @ Rx(pitch) @ Ry(roll)


def omega_ie_n(lat):
    return np.array([0.0, OMEGA * math.cos(lat), OMEGA * math.sin(lat)])


def at_rest(lat, roll, pitch, heading, h=0.0):
    """(omega_ib_b, f_ib_b) of a body at rest."""
    C = C_b_n(roll, pitch, heading)
    return C.T @ omega_ie_n(lat), C.T @ np.array([0.0, 0.0, gravity(lat, h)])


def omega_nb_b(r, p, rd, pd, hd):
    """Body rate from Euler rates, derived by hand from C = Rz(-h) Rx(p) Ry(r)."""
    sr, cr, sp, cp = np.sin(r), np.cos(r), np.sin(p), np.cos(p)
    return np.stack([hd * sr * cp + pd * cr, rd - hd * sp, -hd * cr * cp + pd * sr], axis=-1)


def simpson_cumulative(f, t_end, n_per, n_intervals):
    """Cumulative integrals of f (vectorised, returns (..., 3)) from 0 to k*t_end/n_intervals for
    k = 1..n_intervals, composite Simpson with n_per (even) sub-steps per interval."""
    h_int = t_end / n_intervals
    out = np.zeros((n_intervals, 3))
    m = n_per
    w = np.ones(m + 1)
    w[1:-1:2] = 4
    w[2:-1:2] = 2
    w *= h_int / m / 3
    t = (np.arange(n_intervals)[:, None] + np.linspace(0, 1, m + 1)[None, :]) * h_int
    vals = f(t)  # (n_intervals, m+1, 3)
    per = np.einsum("nmi,m->ni", vals, w)
    out = np.cumsum(per, axis=0)
    return out
