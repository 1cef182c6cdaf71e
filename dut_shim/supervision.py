"""Receive supervision of one stream: the AUTOSAR-style E2E state machine on a fixed tick.

States NODATA, INIT, VALID, INVALID; only VALID means the data may be used. Between two checks
the receiver records what it saw: OK (a complete, in-sequence record with good CRCs), error
frames (bad CRC or length) and OTHER (repeated or wrong-sequence frames: they count as neither).
At each check (one per stream period, ``t0 + j period``) the recorded OK and OTHER results enter
a sliding window of ``window`` entries, or NONEWDATA when nothing was recorded; REPEATED,
WRONG_SEQUENCE and NONEWDATA count toward neither OK nor ERROR, so a stalled or frozen sender
drains the OK count and falls to INVALID.

Errors are judged per check, as the E2E check of a receive cycle is: a check that saw error
frames and no good record (or whose receiver was overloaded, ``record_overload``) enters the
window as one ERROR; error frames in a check that also saw a good record do not (that cycle's
data arrived intact, the bad frames were discarded) but are summed over the window and compared
with the good records there: more than ``max_error_ratio`` error frames per OK record is as bad
as too many ERROR checks (``errors_exceeded``). So a second sender injecting occasional garbage
does not invalidate a stream that receives every sample, and a sustained error rate does.

Transitions (one set of thresholds, as in the pre-R19 single-window E2E_SM), with
"errors" = ``errors_exceeded``: NODATA -> INIT on the first result that is not ERROR;
INIT -> INVALID on errors, INIT -> VALID if ok >= min_ok; VALID -> INVALID on errors or
ok < min_ok; INVALID -> VALID if no errors and ok >= min_ok. Independently of the window, a
stream whose last OK is older than ``timeout_s`` (receive clock) is INVALID and ``timed_out``.
"""

from __future__ import annotations

import enum
import math
from collections import deque

OK, ERROR, OTHER, NONEWDATA = 1, -1, 0, 2
_NO_DATA = ((NONEWDATA, 0, 0),)
_OK_ENTRY = (OK, 0, 1)
_ONE_OK = [OK]


class StreamState(enum.IntEnum):
    NODATA = 0
    INIT = 1
    VALID = 2
    INVALID = 3


class StreamMonitor:
    """E2E state machine of one stream (checked every ``period_s`` of the receive clock)."""

    def __init__(self, name: str, period_s: float, *, window: int, min_ok: int, max_error: int, timeout_s: float,
                 max_error_ratio: float = math.inf):
        self.name = name
        self.period_s = float(period_s)
        self.window = window
        self.min_ok = min_ok
        self.max_error = max_error
        self.max_error_ratio = float(max_error_ratio)
        self.timeout_s = float(timeout_s)
        self.reset()

    def reset(self) -> None:
        self.state = StreamState.NODATA
        self._win: deque[tuple[int, int, int]] = deque()  # (result, error frames, OK records) per check
        self.ok_count = 0
        self.error_count = 0
        self.error_frames = 0  # error records (bad CRC / length frames) over the window's checks
        self.ok_records = 0  # OK records (complete good samples) over the window's checks
        self._pending: list[int] = []  # OK / OTHER records since the last check
        self._n_err = 0  # error frames since the last check
        self._overload = False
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
        self._n_err += 1

    def record_other(self) -> None:
        self._pending.append(OTHER)

    def record_overload(self) -> None:
        """The receiver could not read everything that arrived for this check: the check is an ERROR."""
        self._overload = True

    def _take(self) -> list[tuple[int, int, int]]:
        """The window entries of the check that closes now, from what was recorded since the last one.

        OK and OTHER records enter one entry each. Error frames enter as ONE ERROR entry only when
        the check saw no OK record (or the receiver was overloaded); otherwise they are judged by
        the ratio ``max_error_ratio`` only. The last entry carries the check's error-frame count.
        """
        recs, n_err = self._pending, self._n_err
        self._pending = []
        self._n_err = 0
        if self._overload or (n_err and OK not in recs):
            recs.append(ERROR)
        self._overload = False
        if not recs:
            return [(NONEWDATA, n_err, 0)]
        out = [(r, 0, 1 if r == OK else 0) for r in recs]
        if n_err:
            r, _, k = out[-1]
            out[-1] = (r, n_err, k)
        return out

    def _push(self, entry: tuple[int, int, int]) -> None:
        win = self._win
        win.append(entry)
        r = entry[0]
        if r == OK:
            self.ok_count += 1
        elif r == ERROR:
            self.error_count += 1
        self.error_frames += entry[1]
        self.ok_records += entry[2]
        while len(win) > self.window:
            old = win.popleft()
            if old[0] == OK:
                self.ok_count -= 1
            elif old[0] == ERROR:
                self.error_count -= 1
            self.error_frames -= old[1]
            self.ok_records -= old[2]

    @property
    def errors_exceeded(self) -> bool:
        """More ERROR checks than ``max_error``, or more error frames than ``max_error_ratio`` per OK record."""
        return self.error_count > self.max_error or self.error_frames > self.max_error_ratio * self.ok_records

    def _set(self, state: StreamState, now_s: float) -> None:
        if state is not self.state:
            self.state = state
            self.since_s = now_s
            self.transitions += 1

    def _evaluate(self, entries, now_s: float) -> None:
        if self.state is StreamState.NODATA:
            if all(e[0] == ERROR or e[0] == NONEWDATA for e in entries):
                return
            self._set(StreamState.INIT, now_s)
        bad = self.errors_exceeded
        ok = self.ok_count
        if self.state is StreamState.INIT:
            if bad:
                self._set(StreamState.INVALID, now_s)
            elif ok >= self.min_ok:
                self._set(StreamState.VALID, now_s)
        elif self.state is StreamState.VALID:
            if bad or ok < self.min_ok:
                self._set(StreamState.INVALID, now_s)
        elif self.state is StreamState.INVALID:
            if not bad and ok >= self.min_ok:
                self._set(StreamState.VALID, now_s)

    def tick(self, now_s: float) -> StreamState:
        """Run the checks due at ``now_s`` (``t0 + j period``, rounded to the nearest period)."""
        if self._t0 is None:
            self._t0 = now_s
            due = 1
        elif self._pending == _ONE_OK and not self._n_err and not self._overload and self.state is StreamState.VALID \
                and -0.5 * self.period_s <= now_s - self._t0 - self._checks_done * self.period_s < 0.5 * self.period_s:
            # the common case: one check due (target == checks_done + 1) that saw one good sample only
            self._checks_done += 1
            self._pending = []
            win = self._win  # _push(_OK_ENTRY), inlined
            win.append(_OK_ENTRY)
            self.ok_count += 1
            self.ok_records += 1
            while len(win) > self.window:
                old = win.popleft()
                if old[0] == OK:
                    self.ok_count -= 1
                elif old[0] == ERROR:
                    self.error_count -= 1
                self.error_frames -= old[1]
                self.ok_records -= old[2]
            if self.error_count > self.max_error or self.error_frames > self.max_error_ratio * self.ok_records \
                    or self.ok_count < self.min_ok:  # errors_exceeded, inlined
                self._set(StreamState.INVALID, now_s)
            self.timed_out = False
            return self.state
        else:
            target = math.floor((now_s - self._t0) / self.period_s + 0.5) + 1
            due = target - self._checks_done
            if due > self.window + 1:  # a stalled caller: the window only holds `window` entries
                self._checks_done = target - (self.window + 1)
                due = self.window + 1
        for i in range(due if due > 0 else 0):
            self._checks_done += 1
            # what was recorded since the last tick belongs to the latest of the due checks;
            # the earlier ones saw nothing (NONEWDATA counts as neither OK nor ERROR)
            entries = self._take() if i == due - 1 else _NO_DATA
            for entry in entries:
                self._push(entry)
            self._evaluate(entries, now_s)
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
