"""The shim's loop on a real bus (for a process of its own): receive, check, tick, send.

Absolute deadlines on an injectable monotonic clock: the tick is due every IMU sample period
(``due += period``); the loop sleeps until then (a stop event wakes it), reads what the kernel
queued since the last tick, ticks, and measures how late each tick ran. Frames are stamped with
the time they are read, so the receive clock has the tick's resolution. ``speed`` scales the shim's time for runs paced faster than real time: the
shim sees ``now_s = speed * (clock() - t0)`` and ticks every ``dt / speed`` of real time, so its
deadlines and timeouts stay in IMU-time units.

Receive budget (the DUT keeps its tick under any bus load): the loop reads frames against a
token bucket that refills at ``budget`` frames per tick period (:func:`receive_budget`) and holds
at most :func:`bucket_depth` of them (sender bursts and the DUT's own catch-up after the host
held it up), and the drain before a tick reads for at most half a period (``capped_ticks`` when
it had to stop: the host is slow, the rest waits for the next tick). So a flood delays a tick by
at most half a period. A tick before which the budget ran out while frames were still waiting is
*overloaded* (the bus carried more than twice the traffic the DUT expects): it is
counted (``RunSummary.overload_ticks``, the shim's ``overload_ticks``) and enters the IMU
stream's E2E window as an ERROR (``Shim.note_overload``), so a sustained overload makes the
stream INVALID and, after ``faults.max_invalid_s``, the alignment FAULT (FaultImuInvalid, plus
FaultTimeout when no sample gets through). The frame read to find out is kept for the next
tick, never dropped. The stop event and the duration are checked between any two frames.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import can

from dbc.socketcan_io import batch_receiver, batch_sender
from dut_shim.shim import Shim

JITTER_FACTOR = 2.0
"""The budget covers two sample periods' worth of traffic in one tick: a tick that ran one period
late, or a sender whose frames of consecutive samples bunch up, still reads everything."""


LATE_BIN_S = 50e-6
"""Resolution of the tick-lateness histogram behind ``late_p99_s``."""
_LATE_BINS = 40_000  # 2 s of 50 us bins; later ticks fall in the last bin (late_max_s is exact)


def receive_budget(shim: Shim) -> int:
    """Frames the loop reads per tick: JITTER_FACTOR x the traffic one tick may legitimately see.

    That traffic is one sample's frames, the status stream's share of a period, and the error
    frames the E2E supervision tolerates per good sample (``faults.e2e_max_error_ratio``): for
    the classic layout at the defaults 2 x (6 + 0.1 + 2) = 17 frames.
    """
    per_tick = shim.frames_per_sample + shim.status_frames_per_sample + shim.config.faults.e2e_max_error_ratio
    return max(2, math.ceil(JITTER_FACTOR * per_tick))


def bucket_depth(shim: Shim, budget: int) -> float:
    """Frames the budget may save up: ``faults.max_invalid_s`` (at least 10 periods) of budgets.

    The budget is a token bucket refilled at ``budget`` frames per period. A sender that was held
    up (the host is shared) sends its backlog in a burst, and a DUT that was held up finds the
    backlog in its queue; both are legitimate, and an outage of up to ``max_invalid_s`` is one
    the DUT tolerates anyway (it holds the samples), so the bucket holds that much. A flood
    empties it within a few periods and is then overload.
    """
    periods = max(10.0, shim.config.faults.max_invalid_s / shim.dt)
    return budget * periods


@dataclass
class RunSummary:
    """What the loop did: ticks run, frames received and sent, tick lateness (real seconds)."""

    ticks: int = 0
    frames_received: int = 0
    frames_sent: int = 0
    late_ticks: int = 0
    max_lag_s: float = 0.0
    skipped_ticks: int = 0
    duration_s: float = 0.0
    overload_ticks: int = 0
    capped_ticks: int = 0
    budget_frames: int = 0
    period_s: float = 0.0
    cpu_s: float = 0.0  # process CPU time during the loop
    stopped_by: str = "end"  # "end" (duration or stop event), "duration", "stop"
    _late_hist: list = field(default_factory=lambda: [0] * (_LATE_BINS + 1), repr=False)

    def _note_lag(self, lag_s: float) -> None:
        if lag_s > self.max_lag_s:
            self.max_lag_s = lag_s
        if lag_s > self.period_s:
            self.late_ticks += 1
        i = int(lag_s / LATE_BIN_S) if lag_s > 0 else 0
        self._late_hist[i if i < _LATE_BINS else _LATE_BINS] += 1

    @property
    def late_max_s(self) -> float:
        return self.max_lag_s

    @property
    def late_p99_s(self) -> float:
        """99th percentile of the tick lateness (upper edge of its 50 us bin; late_max_s above 2 s)."""
        n = sum(self._late_hist)
        if n == 0:
            return 0.0
        need = math.ceil(0.99 * n)
        acc = 0
        for i, c in enumerate(self._late_hist):
            acc += c
            if acc >= need:
                return self.max_lag_s if i == _LATE_BINS else min((i + 1) * LATE_BIN_S, self.max_lag_s)
        return self.max_lag_s

    @property
    def tick_rate_hz(self) -> float:
        return self.ticks / self.duration_s if self.duration_s > 0 else 0.0

    def as_dict(self) -> dict:
        """The loop's figures for the summary file (real seconds; rates in ticks per real second)."""
        return {"ticks": self.ticks, "duration_s": self.duration_s, "tick_rate_hz": self.tick_rate_hz,
                "nominal_tick_hz": 1.0 / self.period_s if self.period_s else 0.0,
                "late_ticks": self.late_ticks, "late_max_s": self.late_max_s, "late_p99_s": self.late_p99_s,
                "skipped_ticks": self.skipped_ticks, "overload_ticks": self.overload_ticks,
                "capped_ticks": self.capped_ticks, "cpu_s": self.cpu_s,
                "budget_frames": self.budget_frames, "frames_received": self.frames_received,
                "frames_sent": self.frames_sent}

    def line(self, shim: Shim) -> str:
        c = shim.counters
        return (f"state={shim.state.name} ran {self.duration_s:.1f} s, {self.ticks} ticks "
                f"({self.late_ticks} late, max lag {self.max_lag_s * 1e3:.2f} ms, {self.overload_ticks} overloaded), "
                f"received {self.frames_received} frames ({c['imu_samples_valid']} IMU samples valid, "
                f"{c['imu_samples_lost']} lost, {c['crc_errors']} CRC errors, {c['implausible']} implausible), "
                f"sent {self.frames_sent} INS frames")


def run_on_bus(shim: Shim, bus: can.BusABC, *, clock: Callable[[], float] | None = None, stop_event=None,
               duration_s: float | None = None, speed: float = 1.0, budget: int | None = None,
               sleep: Callable[[float], None] | None = None, summary: RunSummary | None = None) -> RunSummary:
    """Run the shim on ``bus`` until ``stop_event.is_set()`` or ``duration_s`` (real seconds) elapses.

    Frames returned by ``shim.tick`` are sent on ``bus`` unless the shim has its own ``tx_bus``
    (which then already sent them). ``budget``: frames per tick (default :func:`receive_budget`).
    ``sleep`` waits for the next tick (default time.sleep; the stop event is looked at on waking).
    ``summary``: a RunSummary to fill in place (a caller interrupted mid-run still has the figures).
    """
    if not speed > 0:
        raise ValueError(f"speed must be > 0, got {speed!r}")
    clock = clock or time.monotonic
    if sleep is None:  # a signal handler's stop is seen at the next wake-up, within one tick period
        sleep = time.sleep
    period = shim.dt / speed
    budget = receive_budget(shim) if budget is None else int(budget)
    if budget < 1:
        raise ValueError(f"budget must be >= 1, got {budget!r}")
    summary = summary if summary is not None else RunSummary()
    summary.budget_frames, summary.period_s = budget, period
    depth = bucket_depth(shim, budget)
    rate = budget / period  # tokens (frames) per real second
    cpu0 = time.process_time()
    t0 = clock()
    due = t0
    end = None if duration_s is None else t0 + duration_s
    send_here = shim.tx_bus is None
    carry: can.Message | None = None  # read past the budget: the next tick's first frame
    tokens = float(budget)
    t_fill = t0
    overloaded = False
    # On python-can's SocketCAN bus the drain takes every queued frame in one system call
    # (dbc.socketcan_io: recvmmsg) instead of three per frame, and a tick's outputs go out in one
    # sendmmsg; received frames wait here instead of in the kernel's queue, in the same order,
    # under the same budget. Any other bus: bus.recv(0) and bus.send per frame, as before.
    batch = batch_receiver(bus)
    send_batch = batch_sender(bus) if send_here else None
    queued: deque = deque()

    def poll() -> can.Message | None:
        if not queued:
            if batch is None:
                return bus.recv(timeout=0.0)
            queued.extend(batch())
            if not queued:
                return None
        return queued.popleft()

    stamp = 0.0  # receive time of the frames of this drain: the tick's (the receiver reads on its tick)

    def take(msg: can.Message) -> None:
        summary.frames_received += 1
        shim.on_frame(msg, stamp)

    def refill(now: float) -> None:
        nonlocal tokens, t_fill
        tokens = min(depth, tokens + (now - t_fill) * rate)
        t_fill = now

    def next_frame():
        """The next frame if the budget allows one (None: none waiting, or the budget is spent)."""
        nonlocal tokens, carry, overloaded
        if tokens < 1.0:
            if not overloaded and carry is None:  # the budget is spent: is anything still waiting?
                carry = poll()
                overloaded = carry is not None
            return None
        if carry is not None:
            msg, carry = carry, None
        else:
            msg = poll()
        if msg is not None:
            tokens -= 1.0
        return msg

    try:
        while True:
            if stop_event is not None and stop_event.is_set():
                summary.stopped_by = "stop"
                break
            now = clock()
            if end is not None and now >= end:
                summary.stopped_by = "duration"
                break
            refill(now)
            if now < due:
                # the receiver works on its tick, as an ECU task polls its CAN FIFO: frames wait in
                # the kernel's queue until then (one wake-up per tick, whatever the bus load)
                sleep(min(due - now, 0.05))
                continue
            # drain what is already queued before the tick, within the budget and half a period
            cap = now + 0.5 * period
            stamp = speed * (now - t0)
            n = 0
            while (msg := next_frame()) is not None:
                take(msg)
                n += 1
                if n % 8 == 0 and clock() >= cap:  # the clock is a system call under user-mode Linux
                    summary.capped_ticks += 1  # the host is slow, not the bus busy: the rest waits
                    break
            now = clock()
            summary._note_lag(now - due)
            if overloaded:
                summary.overload_ticks += 1
                shim.note_overload()
            overloaded = False
            frames = shim.tick(speed * (now - t0))
            summary.ticks += 1
            if send_here:
                if send_batch is not None and frames:  # one system call for what the queue takes now
                    n_out = send_batch(frames)
                    summary.frames_sent += n_out
                    frames = frames[n_out:]
                for f in frames:
                    try:
                        bus.send(f, timeout=0.01)
                    except can.CanError:
                        try:
                            bus.send(f, timeout=0.01)
                        except can.CanError:
                            shim.counters["ins_send_failed"] += 1
                            continue
                    summary.frames_sent += 1
            else:
                summary.frames_sent += len(frames)
            due += period
            if now - due > 10 * period:  # far behind (suspended?): skip the missed ticks, keep the grid
                missed = int((now - due) / period)
                summary.skipped_ticks += missed
                due += missed * period
    finally:
        summary.duration_s = clock() - t0
        summary.cpu_s = time.process_time() - cpu0
    return summary
