"""Direction cosine matrices and Euler angles, vectorised.

``C_b_n = Rz(-heading) @ Rx(pitch) @ Ry(roll)`` with right-handed elementary rotations
(physics brief section 2): heading clockwise from true North to the body y axis, pitch nose-up
positive about x, roll right-wing-down positive about y. ``x_n = C_b_n @ x_b``.

Every function takes scalars or arrays of shape (n,) and returns (3, 3) or (n, 3, 3)
(and (3,) or (n, 3) for vectors). This is the emulator's own copy; the DUT shim has its own.
"""

from __future__ import annotations

import numpy as np


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def dcm_from_euler(roll, pitch, heading) -> np.ndarray:
    """``C_b_n = Rz(-heading) @ Rx(pitch) @ Ry(roll)``; angles in rad; (3, 3) or (n, 3, 3)."""
    roll, pitch, heading = np.broadcast_arrays(
        np.asarray(roll, dtype=float), np.asarray(pitch, dtype=float), np.asarray(heading, dtype=float)
    )
    return _rz(-heading) @ _rx(pitch) @ _ry(roll)


def euler_from_dcm(C_b_n):
    """Inverse of :func:`dcm_from_euler`: ``(roll, pitch, heading)`` in rad.

    ``pitch = asin(C[2,1])`` in [-pi/2, pi/2], ``roll = atan2(-C[2,0], C[2,2])`` in (-pi, pi],
    ``heading = atan2(C[0,1], C[1,1])`` wrapped to [0, 2 pi). Accepts (3, 3) or (n, 3, 3).
    """
    C = np.asarray(C_b_n, dtype=float)
    pitch = np.arcsin(np.clip(C[..., 2, 1], -1.0, 1.0))
    roll = np.arctan2(-C[..., 2, 0], C[..., 2, 2])
    heading = np.mod(np.arctan2(C[..., 0, 1], C[..., 1, 1]), 2.0 * np.pi)
    if C.ndim == 2:
        return float(roll), float(pitch), float(heading)
    return roll, pitch, heading


def omega_nb_b_from_euler_rates(roll, pitch, roll_rate, pitch_rate, heading_rate) -> np.ndarray:
    """Body rate relative to n, ``omega_nb_b`` (rad/s), from Euler angles and their rates.

    From ``C_b_n = A B D`` with ``A = Rz(-heading)``, ``B = Rx(pitch)``, ``D = Ry(roll)``:
    ``[omega_nb_b x] = C_b_n.T dC_b_n/dt`` gives
    ``omega_nb_b = -heading_rate (B D).T e_z + pitch_rate D.T e_x + roll_rate e_y``.
    Heading does not enter (a turn about the vertical does not change how rates project).
    Accepts scalars or (n,) arrays; returns (3,) or (n, 3).
    """
    roll, pitch, roll_rate, pitch_rate, heading_rate = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (roll, pitch, roll_rate, pitch_rate, heading_rate))
    )
    BD = _rx(pitch) @ _ry(roll)
    D = _ry(roll)
    e_z_b = BD[..., 2, :]  # (B D).T e_z is the third row of B D
    e_x_b = D[..., 0, :]  # D.T e_x is the first row of D
    out = -heading_rate[..., None] * e_z_b + pitch_rate[..., None] * e_x_b
    out[..., 1] += roll_rate
    return out
