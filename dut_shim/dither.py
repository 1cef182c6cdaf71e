"""Stripping RLG dither from raw (un-stripped) rolling counts.

A mechanically dithered RLG's counts carry the dither angle ``A sin(2 pi f_d t + phi)`` on top of
the true angle. The shim strips it with a *double moving average* of the accumulated angle over
``N`` samples (a triangular window of ``2N - 1`` samples): the moving average of a sinusoid over
``N`` samples has the Dirichlet gain ``D(N) = |sin(pi N r) / (N sin(pi r))|``, ``r = f_d / rate``,
which is zero when ``N`` samples span a whole number of dither periods ("sum over whole dither
periods") and small near it. The cascade squares the gain. ``N`` is chosen in
``1 .. max_window_s * rate`` to minimise ``D(N)``; the residual dither on the attitude is at most
``A D(N)^2`` and its leak into a mean rate over ``tau`` at most ``2 A D(N)^2 / tau``.

The filter delays the gyro angle by ``N - 1`` samples (constant: harmless for a stationary
alignment, whose rates are constant) and starts from the first sample (its window pre-filled
with the first value). Samples lost within tolerance are filled by linear interpolation of the
accumulated counts, which is exact for the true (constant-rate) part.
"""

from __future__ import annotations

import math
from collections import deque


def dirichlet_gain(n: int, ratio: float) -> float:
    """Gain of an n-sample moving average at ``ratio`` = frequency / sample rate."""
    s = math.sin(math.pi * ratio)
    if abs(s) < 1e-12:
        return 0.0 if n >= 1 else 1.0
    return abs(math.sin(math.pi * n * ratio) / (n * s))


def choose_window(frequency_hz: float, rate_hz: float, max_window_s: float) -> tuple[int, float]:
    """(N, D(N)): the moving-average length with the smallest Dirichlet gain at the dither frequency."""
    ratio = frequency_hz / rate_hz
    n_max = max(1, int(math.floor(max_window_s * rate_hz + 1e-9)))
    best_n, best_g = 1, dirichlet_gain(1, ratio)
    for n in range(2, n_max + 1):
        g = dirichlet_gain(n, ratio)
        if g < best_g - 1e-15:
            best_n, best_g = n, g
    return best_n, best_g


class _MovingMean:
    __slots__ = ("n", "buf", "total")

    def __init__(self, n: int, first: float):
        self.n = n
        self.buf = deque([first] * n)
        self.total = first * n

    def push(self, v: float) -> float:
        self.total += v - self.buf.popleft()
        self.buf.append(v)
        return self.total / self.n


class DitherStripper:
    """Double moving average of three accumulated gyro angles (in counts), one sample at a time."""

    def __init__(self, n: int):
        if n < 1:
            raise ValueError(f"dither window must be >= 1 sample, got {n}")
        self.n = n
        self._stages = None
        self._last: tuple[float, float, float] | None = None

    def reset(self) -> None:
        self._stages = None
        self._last = None

    def start(self, acc) -> tuple[float, float, float]:
        """Begin at a reference sample; returns its stripped accumulated angle (= its raw value)."""
        a = tuple(float(v) for v in acc)
        self._stages = [(_MovingMean(self.n, v), _MovingMean(self.n, v)) for v in a]
        self._last = a
        return a

    def push(self, acc, span: int) -> tuple[float, float, float]:
        """Next sample's raw accumulated angle, ``span`` sample periods after the previous one."""
        last = self._last
        a = tuple(float(v) for v in acc)
        out = [0.0, 0.0, 0.0]
        # fill lost samples by linear interpolation; beyond 2N the window forgets them anyway
        first_j = max(1, span - 2 * self.n)
        for axis in range(3):
            m1, m2 = self._stages[axis]
            lo, hi = last[axis], a[axis]
            for j in range(first_j, span + 1):
                v = lo + (hi - lo) * (j / span)
                r = m2.push(m1.push(v))
            out[axis] = r
        self._last = a
        return out[0], out[1], out[2]
