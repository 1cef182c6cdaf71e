"""The shim's loop on a real bus (for a process of its own): receive, check, tick, send.

Absolute deadlines on an injectable monotonic clock: the tick is due every IMU sample period
(``due += period``), the loop waits in ``bus.recv`` only for the remainder, and measures how
late each tick ran. ``speed`` scales the shim's time for runs paced faster than real time: the
shim sees ``now_s = speed * (clock() - t0)`` and ticks every ``dt / speed`` of real time, so its
deadlines and timeouts stay in IMU-time units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import can

from dut_shim.shim import Shim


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

    def line(self, shim: Shim) -> str:
        c = shim.counters
        return (f"state={shim.state.name} ran {self.duration_s:.1f} s, {self.ticks} ticks "
                f"({self.late_ticks} late, max lag {self.max_lag_s * 1e3:.2f} ms), "
                f"received {self.frames_received} frames ({c['imu_samples_valid']} IMU samples valid, "
                f"{c['imu_samples_lost']} lost, {c['crc_errors']} CRC errors, {c['implausible']} implausible), "
                f"sent {self.frames_sent} INS frames")


def run_on_bus(shim: Shim, bus: can.BusABC, *, clock: Callable[[], float] | None = None, stop_event=None,
               duration_s: float | None = None, speed: float = 1.0) -> RunSummary:
    """Run the shim on ``bus`` until ``stop_event.is_set()`` or ``duration_s`` (real seconds) elapses.

    Frames returned by ``shim.tick`` are sent on ``bus`` unless the shim has its own ``tx_bus``
    (which then already sent them). Returns a :class:`RunSummary`.
    """
    if not speed > 0:
        raise ValueError(f"speed must be > 0, got {speed!r}")
    clock = clock or time.monotonic
    period = shim.dt / speed
    summary = RunSummary()
    t0 = clock()
    due = t0
    end = None if duration_s is None else t0 + duration_s
    send_here = shim.tx_bus is None
    while True:
        if stop_event is not None and stop_event.is_set():
            break
        now = clock()
        if end is not None and now >= end:
            break
        if now < due:
            msg = bus.recv(timeout=min(due - now, 0.05))
            if msg is not None:
                summary.frames_received += 1
                shim.on_frame(msg, speed * (clock() - t0))
            continue
        # drain what is already queued before the tick, so the tick sees every frame received so far
        while True:
            msg = bus.recv(timeout=0.0)
            if msg is None:
                break
            summary.frames_received += 1
            shim.on_frame(msg, speed * (clock() - t0))
        now = clock()
        lag = now - due
        if lag > summary.max_lag_s:
            summary.max_lag_s = lag
        if lag > period:
            summary.late_ticks += 1
        frames = shim.tick(speed * (now - t0))
        summary.ticks += 1
        if send_here:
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
    summary.duration_s = clock() - t0
    return summary
