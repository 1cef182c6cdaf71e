"""Linear-system numerics of the oracle's tolerance: poles and residues of a rational transfer
function, the variance of its response to white noise (stationary, and of a window mean), the L1
norm of its impulse response, and the loop's L1 norms the bounded terms use.

The loop polynomial is ``P(s) = s^2 + k s + w^2``; every function here is a pure function of
polynomial coefficients (numpy order, highest power first).
"""

from __future__ import annotations

import functools

import numpy as np


def g2(z):
    """(e^z - 1 - z)/z^2 = integral_0^1 (1 - u) e^(z u) du, accurate near 0 (complex ok)."""
    z = np.asarray(z, complex)
    small = np.abs(z) < 1e-3
    zs = np.where(small, 1.0, z)
    return np.where(small, 0.5 + z / 6.0 + z * z / 24.0 + z ** 3 / 120.0, (np.expm1(zs) - zs) / zs ** 2)


def residues(num, den) -> tuple[np.ndarray, np.ndarray]:
    """Poles and residues of a strictly proper rational function (distinct poles).

    A (near) repeated pole, e.g. the loop at damping exactly 1, is split by a relative 1e-6:
    variances and norms are continuous in the poles, so the result changes by O(1e-6).
    """
    r = np.roots(den).astype(complex)
    for i in range(len(r)):
        for j in range(i):
            if abs(r[i] - r[j]) <= 1e-7 * max(abs(r[i]), 1e-300):
                r[i] *= 1.0 + 1e-6
                r[j] *= 1.0 - 1e-6
    lead = den[0]
    c = np.array([np.polyval(num, r[i]) / (lead * np.prod([r[i] - r[j] for j in range(len(r)) if j != i]))
                  for i in range(len(r))])
    return r, c


def var_stationary(num, den) -> float:
    """Variance of H(s) u for unit white u (var of its integral grows as t): sum c_i c_j / -(r_i + r_j)."""
    if not np.any(num):
        return 0.0
    r, c = residues(num, den)
    tot = sum(c[i] * c[j] / (-(r[i] + r[j])) for i in range(len(r)) for j in range(len(r)))
    return max(float(np.real(tot)), 0.0)


def var_window_mean(num, den, tau) -> np.ndarray:
    """Variance of the window mean (1/tau) int_0^tau y of the stationary y = H(s) u, unit white u.

    ``(2/tau^2) int_0^tau (tau - u) R(u) du`` with ``R(u) = sum c_i c_j e^(r_j u) / -(r_i + r_j)``,
    i.e. ``2 sum c_i c_j g2(r_j tau) / -(r_i + r_j)``, ``g2(z) = (e^z - 1 - z)/z^2``.
    """
    tau = np.asarray(tau, float)
    if not np.any(num):
        return np.zeros_like(tau)
    r, c = residues(num, den)
    tot = np.zeros(tau.shape, complex)
    for i in range(len(r)):
        for j in range(len(r)):
            tot += c[i] * c[j] / (-(r[i] + r[j])) * g2(r[j] * tau)
    return np.maximum(2.0 * np.real(tot), 0.0)


def l1_norm(num, den, n: int = 40000) -> float:
    """integral_0^inf |h(t)| dt of the impulse response of a strictly proper H (numerically)."""
    return l1_norms((num,), den, n)[0]


def l1_norms(nums, den, n: int = 40000) -> tuple[float, ...]:
    """:func:`l1_norm` of each numerator over one denominator: the poles, the time grid and the
    exponentials ``e^(r t)`` depend on ``den`` only, so they are computed once (the same numbers)."""
    r = residues(nums[0], den)[0]
    slow = min(-np.real(r))
    fast = max(abs(r))
    t_end = 40.0 / slow
    # resolve the fastest pole and reach 40 time constants of the slowest
    t = np.concatenate([np.linspace(0.0, min(t_end, 50.0 / fast), n // 2), np.linspace(min(t_end, 50.0 / fast), t_end, n // 2)[1:]])
    e = np.exp(r[:, None] * t[None, :])
    out = []
    for num in nums:
        c = residues(num, den)[1]
        h = np.real(np.sum(c[:, None] * e, axis=0))
        out.append(float(np.trapezoid(np.abs(h), t)))
    return tuple(out)


@functools.lru_cache(maxsize=256)
def loop_norms_of(k: float, k_b: float, w2: float) -> tuple:
    """L1 norms of the loop's impulse responses used by the bounded (worst-case) terms, as
    ``(name, norm)`` pairs (cached: a tolerance and its timing shifts share one loop)."""
    P = np.array([1.0, k, w2])
    # the five distinct responses over the one loop polynomial (w^2 / P serves lp and drift_rate)
    lp, gyro_rate, accel_tilt, accel_p, drift_tilt = l1_norms(
        (np.array([0.0, w2]), np.array([w2, 0.0]), np.array([k_b, 0.0]), np.array([k, w2]), np.array([1.0, k])), P)
    return tuple({
        "lp": lp,                                   # w^2 / P: gyro angle error -> tilt (low-pass part)
        "gyro_rate": gyro_rate,                     # w^2 s / P: gyro angle error -> control rate
        "accel_tilt": accel_tilt,                   # k_b s / P: velocity error -> tilt
        "accel_rate": k_b * (1.0 + accel_p),        # k_b s^2 / P: velocity error -> rate
        "drift_tilt": drift_tilt,                   # (s + k) / P: gyro drift -> tilt
        "drift_rate": lp,                           # w^2 / P: gyro drift -> control rate
    }.items())
