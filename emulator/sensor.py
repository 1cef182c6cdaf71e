"""Sensor-error processes and the rolling-count quantiser, each exact over a sample interval.

Every class here carries its state across calls, so generating a time series in chunks of any
size gives bit-identical results to one call (tested): random numbers are drawn in sample order
from a stream owned by one process, and every recursion is computed on a fixed grid of blocks
aligned to the absolute sample index, never to a chunk boundary.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

FRACTION_BITS = 32
"""The quantiser accumulates each increment in fixed point with 2**-32 count resolution."""
_FRACTION_ONE = 1 << FRACTION_BITS
_FRACTION_MASK = _FRACTION_ONE - 1
MAX_CHUNK = 1 << 30
"""Largest chunk the fixed-point accumulators accept (cumsum of 2**30 fractions < 2**62)."""
GM_BLOCK = 64
"""Samples per block of the Gauss-Markov recursion grid (absolute-index aligned)."""


def warmup_integral(magnitude: np.ndarray, tau_s: float, form: str, t0: np.ndarray, dt: float,
                    lag_s: float = 0.0) -> np.ndarray:
    """Integral over ``[t0, t0 + dt]`` of the paper's eq (3) warm-up bias, per axis.

    ``decay``: ``b_v tau exp(-t0/tau) (1 - exp(-dt/tau))``;
    ``rise``: ``b_v dt - (the decay integral)``. ``t0`` (n,), magnitude (3,); returns (n, 3).
    ``1 - exp(-dt/tau)`` is ``-expm1(-dt/tau)``, exact for ``dt << tau``. With a thermal lag
    (``lag_s > 0``, see TemperatureModel) the decaying shape is ``(tau e^(-t/tau) - lag
    e^(-t/lag)) / (tau - lag)``, integrated term by term; ``lag_s = 0`` is the code path without it.
    """
    if lag_s > 0.0:
        t0 = np.asarray(t0)
        i_tau = np.exp(-t0 / tau_s) * (tau_s * -math.expm1(-dt / tau_s))
        i_lag = np.exp(-t0 / lag_s) * (lag_s * -math.expm1(-dt / lag_s))
        decay = ((tau_s * i_tau - lag_s * i_lag) / (tau_s - lag_s))[:, None] * magnitude
    else:
        decay = np.exp(-np.asarray(t0) / tau_s)[:, None] * (tau_s * -math.expm1(-dt / tau_s)) * magnitude
    if form == "decay":
        return decay
    return magnitude * dt - decay


def warmup_value(magnitude: np.ndarray, tau_s: float, form: str, t: np.ndarray, lag_s: float = 0.0) -> np.ndarray:
    """The warm-up bias itself at times t (for tests and the oracle), (n, 3)."""
    t = np.asarray(t)
    if lag_s > 0.0:
        e = ((tau_s * np.exp(-t / tau_s) - lag_s * np.exp(-t / lag_s)) / (tau_s - lag_s))[:, None]
    else:
        e = np.exp(-t / tau_s)[:, None]
    return magnitude * (e if form == "decay" else 1.0 - e)


def block_temperature(t: np.ndarray, ambient_degC: float, stable_degC: float, tau_s: float) -> np.ndarray:
    """First-order heating ``T(t) = T_s - (T_s - T_a) exp(-t/tau)``, degC, shape of t."""
    return stable_degC - (stable_degC - ambient_degC) * np.exp(-np.asarray(t) / tau_s)


def _ou_integral_var_factor(x: np.ndarray) -> np.ndarray:
    """``f(x) = x - 2 (1 - e^-x) + (1 - e^-2x) / 2`` without cancellation.

    For small x the terms cancel to ``x^3/3 - x^4/4 + ...``; there the Taylor series
    ``sum_{n>=3} (-1)^n (2 - 2^(n-1)) x^n / n!`` is used (20 terms: truncation < 1e-18 for x < 0.5).
    """
    x = np.asarray(x, dtype=float)
    direct = x - 2.0 * -np.expm1(-x) + 0.5 * -np.expm1(-2.0 * x)
    series = np.zeros_like(x)
    for n in range(3, 24):
        series += (-1) ** n * (2.0 - 2.0 ** (n - 1)) * x**n / math.factorial(n)
    return np.where(x < 0.5, series, direct)


class GaussMarkov:
    """First-order Gauss-Markov bias (Ornstein-Uhlenbeck), exactly discretised, and its integral.

    State at the sample instants: ``x[k] = a x[k-1] + sigma sqrt(1 - a^2) z1[k]``,
    ``a = exp(-dt/tau)``, initial ``x[0] ~ N(0, sigma^2)`` (stationary from power-on). The sensor
    integrates the bias over each interval; that integral is, exactly,
    ``I[k] = x[k-1] tau (1 - a) + e2[k]`` with ``e2`` jointly Gaussian with the state noise:
    ``var(e2) = 2 sigma^2 tau^2 f(dt/tau)``, ``cov(e1, e2) = sigma^2 tau (1 - a)^2``
    (``f`` in :func:`_ou_integral_var_factor`); drawn as ``c1 z1 + c2 z2``.

    The recursion is evaluated on blocks of :data:`GM_BLOCK` samples aligned to the absolute index:
    inside a block a zero-start recursion ``y`` runs (vectorised across blocks), the block start
    states follow ``s[j+1] = y[j, B-1] + a^B s[j]``, and ``x = y + a^(m+1) s``. The carried state is
    (s, y, x of the last sample), so any chunking yields the same floating-point operations.
    """

    def __init__(self, sigma: np.ndarray, tau_s: np.ndarray, dt: float, rng: np.random.Generator) -> None:
        self.sigma = np.asarray(sigma, dtype=float)
        self.tau = np.asarray(tau_s, dtype=float)
        self.dt = dt
        self.rng = rng
        self.enabled = bool(np.any(self.sigma > 0.0))
        x = dt / self.tau
        self.a = np.exp(-x)
        one_minus_a = -np.expm1(-x)
        self.q1 = self.sigma * np.sqrt(-np.expm1(-2.0 * x))
        self.gain_prev = self.tau * one_minus_a
        var_e2 = 2.0 * self.sigma**2 * self.tau**2 * _ou_integral_var_factor(x)
        cov12 = self.sigma**2 * self.tau * one_minus_a**2
        self.c1 = np.divide(cov12, self.q1, out=np.zeros(3), where=self.q1 > 0)
        self.c2 = np.sqrt(np.maximum(var_e2 - self.c1**2, 0.0))
        self.a_pow = self.a[None, :] ** np.arange(1, GM_BLOCK + 1)[:, None]  # (B, 3): a^(m+1)
        self._c12 = np.stack([self.c1, self.c2])  # (2, 3), to scale both normals of a sample at once
        # carried state
        x0 = self.sigma * rng.standard_normal(3) if self.enabled else np.zeros(3)
        self.s = x0.copy()  # state just before the current block (x[0] for block 0)
        self.y = np.zeros(3)  # zero-start recursion at the last generated sample
        self.x_last = x0.copy()  # x at the last generated sample (x[0] before any)
        self.next_k = 1

    def state(self) -> np.ndarray:
        """The bias at the last generated sample instant (x[0] before any sample)."""
        return self.x_last.copy()

    def integrals(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(I, x)`` for the next n samples: interval integrals (n, 3) and end states (n, 3)."""
        if not self.enabled or n == 0:
            self.next_k += n
            return np.zeros((n, 3)), np.zeros((n, 3))
        B = GM_BLOCK
        first = self.next_k - 1  # absolute 0-based index of the first sample of this chunk
        p0 = first % B
        nb = (p0 + n + B - 1) // B
        last_pos = (p0 + n - 1) % B
        z = self.rng.standard_normal((n, 2, 3))
        cz = z * self._c12  # c1 z1 and c2 z2 in one contiguous pass
        e2 = np.add(cz[:, 0], cz[:, 1])
        # the chunk laid out on its absolute blocks, position-major so each step is contiguous
        flat = np.empty((nb * B, 3))
        flat[:p0] = 0.0
        flat[p0 + n:] = 0.0
        np.multiply(self.q1, z[:, 0], out=flat[p0:p0 + n])  # e1
        if p0 > 0:
            flat[p0 - 1] = self.y  # y[p0-1] = a * 0 + y_carried: exactly the carried value
        Y = np.ascontiguousarray(flat.reshape(nb, B, 3).transpose(1, 0, 2))
        a = self.a
        m_lo = max(p0 - 1, 0) if nb == 1 else 0
        m_hi = last_pos if nb == 1 else B - 1
        for m in range(max(m_lo, 1), m_hi + 1):  # y[m] = a y[m-1] + e[m], per block
            Y[m] += a * Y[m - 1]
        # block start states s[j+1] = y[j, B-1] + a^B s[j], per axis in plain floats
        aB = self.a_pow[B - 1]
        S = np.empty((nb, 3))
        S[0] = self.s
        if nb > 1:  # per axis in plain floats, in block order: s' = end + a^B s
            for ax, (ends, a_b, s0) in enumerate(zip(Y[B - 1, :-1].T.tolist(), aB.tolist(), self.s.tolist())):
                S[1:, ax] = list(itertools.accumulate(ends, lambda s_prev, end, a_b=a_b: end + a_b * s_prev,
                                                      initial=s0))[1:]
        X_blocks = np.multiply(self.a_pow[None, :, :], S[:, None, :])  # (nb, B, 3): y + a^(m+1) s
        X_blocks += Y.transpose(1, 0, 2)
        X = X_blocks.reshape(nb * B, 3)[p0:p0 + n]
        I = np.empty((n, 3))  # x[k-1] tau (1 - a) + e2[k]
        I[0] = self.x_last * self.gain_prev
        np.multiply(X[:-1], self.gain_prev, out=I[1:])
        I += e2
        if last_pos == B - 1:
            self.s = Y[B - 1, nb - 1] + aB * S[nb - 1]
            self.y = np.zeros(3)
        else:
            self.s = S[nb - 1].copy()
            self.y = Y[last_pos, nb - 1].copy()
        self.x_last = X[-1].copy()
        self.next_k += n
        return I, X


class RollingQuantiser:
    """Turns per-sample increments into accumulated integer counts, carrying the remainder.

    ``counts[k] = floor(sum_{j<=k} increment[j] / weight)``: the sum is kept in fixed point
    (integer counts plus a 32-bit fraction, both int64), so it is exact and associative: the
    quantisation error never accumulates and the long-run mean of the counts is exact, up to the
    rounding of each increment to 2**-32 count (at most ``k * 2**-33`` counts after k samples).
    Counts are unwrapped int64; the wire takes them modulo 2**32.
    """

    def __init__(self, weight: float) -> None:
        self.weight = float(weight)
        self.counts = np.zeros(3, dtype=np.int64)
        self.frac = np.zeros(3, dtype=np.int64)

    def step(self, increments: np.ndarray, what: str = "increment") -> np.ndarray:
        """Accumulate (n, 3) increments (SI) and return the (n, 3) int64 counts after each."""
        n = increments.shape[0]
        if n == 0:
            return np.zeros((0, 3), dtype=np.int64)
        x = increments / self.weight
        if not (x.max() < 2.0**31 and -x.min() < 2.0**31):  # NaN fails both
            peak = float(np.max(np.abs(x)))
            raise OverflowError(
                f"{what} of {peak:.4g} counts in one sample reaches 2**31: the 32-bit rolling counter "
                f"would wrap ambiguously (or the value is not finite)")
        x *= float(_FRACTION_ONE)
        X = np.rint(x, out=x).astype(np.int64)
        whole = np.cumsum(X >> FRACTION_BITS, axis=0)
        X &= _FRACTION_MASK
        frac = np.cumsum(X, axis=0, out=X)
        whole += self.counts
        frac += self.frac
        out = whole + (frac >> FRACTION_BITS)
        self.counts = out[-1].copy()
        self.frac = frac[-1] & _FRACTION_MASK
        return out

