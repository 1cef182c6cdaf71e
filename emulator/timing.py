"""Clocks for the transmitter, and a constant-memory lateness histogram.

A clock is any object with ``monotonic() -> float`` (seconds) and ``sleep(seconds)``. The
transmitter schedules on absolute deadlines over it (``due = start + k * period``), so a late
wake-up never shifts the following deadlines. :class:`RealClock` is the default;
:class:`SimulatedClock` makes unit tests deterministic and instant. How a deadline is waited for
(sleep, then spin on a clock with ``can_spin``) is :mod:`emulator.pacing`.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Protocol


class Clock(Protocol):
    def monotonic(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class RealClock:
    """``time.monotonic`` and ``time.sleep`` (which resumes after signal handlers, PEP 475).

    ``can_spin``: reading it in a loop makes progress, so the paced transmitter may spin the last
    few hundred microseconds before a deadline (:mod:`emulator.pacing`)."""

    can_spin = True

    def monotonic(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0.0:
            time.sleep(seconds)


class SimulatedClock:
    """A clock that only moves when slept on (or advanced); ``oversleep(requested_s)`` may add
    a late wake-up to every sleep, to test that lateness never accumulates into drift."""

    def __init__(self, start_s: float = 0.0, oversleep: Callable[[float], float] | None = None) -> None:
        self.now_s = float(start_s)
        self.oversleep = oversleep
        self.sleeps = 0

    def monotonic(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        self.sleeps += 1
        extra = self.oversleep(seconds) if self.oversleep is not None else 0.0
        self.now_s += max(seconds, 0.0) + extra

    def advance(self, seconds: float) -> None:
        """Time spent working (not sleeping)."""
        self.now_s += seconds


class LatenessHistogram:
    """Lateness of deadlines, in constant memory: exact count, mean and max; p50 and p99 from
    log-spaced bins (50 per decade from 0.1 us to 1000 s, so a quantile is reported as the upper
    edge of its bin: at most 4.7 % above the true value; values below 0.1 us count as 0)."""

    BINS_PER_DECADE = 50
    LOW_S = 1e-7
    DECADES = 10

    def __init__(self) -> None:
        self.n_bins = self.BINS_PER_DECADE * self.DECADES + 2  # [0, low), log bins, [high, inf)
        self.counts = [0] * self.n_bins
        self.n = 0
        self.total_s = 0.0
        self.max_s = 0.0

    def _bin(self, x: float) -> int:
        if x < self.LOW_S:
            return 0
        b = 1 + int(math.floor(math.log10(x / self.LOW_S) * self.BINS_PER_DECADE))
        return min(b, self.n_bins - 1)

    def _upper_edge(self, b: int) -> float:
        if b == 0:
            return 0.0
        if b == self.n_bins - 1:
            return self.max_s
        return self.LOW_S * 10.0 ** (b / self.BINS_PER_DECADE)

    def add(self, lateness_s: float) -> None:
        x = max(lateness_s, 0.0)
        self.counts[self._bin(x)] += 1
        self.n += 1
        self.total_s += x
        if x > self.max_s:
            self.max_s = x

    def quantile(self, q: float) -> float:
        """Upper bound of the q-quantile (0 < q <= 1); 0.0 when empty."""
        if self.n == 0:
            return 0.0
        rank = max(1, math.ceil(q * self.n))
        acc = 0
        for b, c in enumerate(self.counts):
            acc += c
            if acc >= rank:
                return min(self._upper_edge(b), self.max_s)
        return self.max_s

    @property
    def mean_s(self) -> float:
        return self.total_s / self.n if self.n else 0.0
