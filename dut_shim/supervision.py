"""Receive supervision of one stream: the AUTOSAR-style E2E state machine on a fixed tick.

States NODATA, INIT, VALID, INVALID; only VALID means the data may be used. Between two checks
the receiver records what it saw: OK (a complete, in-sequence record with good CRCs), ERROR (a
frame with a bad CRC or length) and OTHER (repeated or wrong-sequence frames: they count as
neither). At each check (one per stream period, ``t0 + j period``) the recorded results enter
a sliding window of ``window`` entries, or NONEWDATA when nothing was recorded; REPEATED,
WRONG_SEQUENCE and NONEWDATA count toward neither OK nor ERROR, so a stalled or frozen sender
drains the OK count and falls to INVALID.

Transitions (one set of thresholds, as in the pre-R19 single-window E2E_SM):
NODATA -> INIT on the first result that is not ERROR; INIT -> INVALID if errors > max_error,
INIT -> VALID if ok >= min_ok; VALID -> INVALID if errors > max_error or ok < min_ok;
INVALID -> VALID if errors <= max_error and ok >= min_ok. Independently of the window, a stream
whose last OK is older than ``timeout_s`` (receive clock) is INVALID and ``timed_out``.
"""

from __future__ import annotations

import enum
import math
from collections import deque

OK, ERROR, OTHER, NONEWDATA = 1, -1, 0, 2
_ONE_OK = [OK]


class StreamState(enum.IntEnum):
    NODATA = 0
    INIT = 1
    VALID = 2
    INVALID = 3


class StreamMonitor:
    """E2E state machine of one stream (checked every ``period_s`` of the receive clock)."""

    def __init__(self, name: str, period_s: float, *, window: int, min_ok: int, max_error: int, timeout_s: float):
        self.name = name
        self.period_s = float(period_s)
        self.window = window
        self.min_ok = min_ok
        self.max_error = max_error
        self.timeout_s = float(timeout_s)
        self.reset()

    def reset(self) -> None:
        self.state = StreamState.NODATA
        self._win: deque[int] = deque()
        self.ok_count = 0
        self.error_count = 0
        self._pending: list[int] = []
        self._t0: float | None = None
        self._checks_done = 0
        self.last_ok_s: float | None = None
        self.timed_out = False
        self.since_s: float | None = None  # receive time of the last state change
        self.transitions = 0

    # the receiver's records between checks
    def record_ok(self, now_s: float) -> None:
        self._pending.append(OK)
        self.last_ok_s = now_s

    def record_error(self) -> None:
        self._pending.append(ERROR)

    def record_other(self) -> None:
        self._pending.append(OTHER)

    def _push(self, r: int) -> None:
        win = self._win
        win.append(r)
        if r == OK:
            self.ok_count += 1
        elif r == ERROR:
            self.error_count += 1
        while len(win) > self.window:
            old = win.popleft()
            if old == OK:
                self.ok_count -= 1
            elif old == ERROR:
                self.error_count -= 1

    def _set(self, state: StreamState, now_s: float) -> None:
        if state is not self.state:
            self.state = state
            self.since_s = now_s
            self.transitions += 1

    def _evaluate(self, results: list[int], now_s: float) -> None:
        if self.state is StreamState.NODATA:
            if all(r == ERROR or r == NONEWDATA for r in results):
                return
            self._set(StreamState.INIT, now_s)
        ok, err = self.ok_count, self.error_count
        if self.state is StreamState.INIT:
            if err > self.max_error:
                self._set(StreamState.INVALID, now_s)
            elif ok >= self.min_ok:
                self._set(StreamState.VALID, now_s)
        elif self.state is StreamState.VALID:
            if err > self.max_error or ok < self.min_ok:
                self._set(StreamState.INVALID, now_s)
        elif self.state is StreamState.INVALID:
            if err <= self.max_error and ok >= self.min_ok:
                self._set(StreamState.VALID, now_s)

    def tick(self, now_s: float) -> StreamState:
        """Run the checks due at ``now_s`` (``t0 + j period``, rounded to the nearest period)."""
        if self._t0 is None:
            self._t0 = now_s
            due = 1
        elif self._pending == _ONE_OK and self.state is StreamState.VALID and \
                -0.5 * self.period_s <= now_s - self._t0 - self._checks_done * self.period_s < 0.5 * self.period_s:
            # the common case: one check due (target == checks_done + 1) that saw one good record
            self._checks_done += 1
            self._pending = []
            win = self._win
            win.append(OK)
            self.ok_count += 1
            old = win.popleft() if len(win) > self.window else None
            if old == OK:
                self.ok_count -= 1
            elif old == ERROR:
                self.error_count -= 1
            if self.error_count > self.max_error or self.ok_count < self.min_ok:
                self._set(StreamState.INVALID, now_s)
            self.timed_out = False
            return self.state
        else:
            target = math.floor((now_s - self._t0) / self.period_s + 0.5) + 1
            due = target - self._checks_done
            if due > self.window + 1:  # a stalled caller: the window only holds `window` entries
                self._checks_done = target - (self.window + 1)
                due = self.window + 1
        for i in range(max(0, due)):
            self._checks_done += 1
            # what was recorded since the last tick belongs to the latest of the due checks;
            # the earlier ones saw nothing (NONEWDATA counts as neither OK nor ERROR)
            if i == due - 1 and self._pending:
                results, self._pending = self._pending, []
            else:
                results = [NONEWDATA]
            for r in results:
                self._push(r)
            self._evaluate(results, now_s)
        if self.last_ok_s is not None and now_s - self.last_ok_s > self.timeout_s:
            self.timed_out = True
            if self.state in (StreamState.INIT, StreamState.VALID):
                self._set(StreamState.INVALID, now_s)
        else:
            self.timed_out = False
        return self.state

    @property
    def valid(self) -> bool:
        return self.state is StreamState.VALID
