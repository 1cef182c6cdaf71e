"""Forwarding between two python-can buses: one thread per direction, faults on the IMU -> INS one.

Each direction is a thread blocked in ``recv`` on its source bus; a frame is sent on the other bus
as soon as it arrives (no batching, no sleep), so the gateway adds one ``recv`` wake-up and one
``send`` to a frame's path. Frames keep their order within a direction; a frame is lost or reordered
only when a fault asks for it. IMU -> INS frames go through :class:`bench.gateway.live.LiveFaults`
(when there are faults); INS -> IMU frames pass untouched. Both directions feed the triggers.

- Error frames received are counted and not forwarded (an error frame is the bus's, not a
  sender's; the ``error_frames`` kind adds its own on the INS side).
- A send that fails (a full transmit queue, a bus gone) is retried to ``send_retry_s``, then
  counted as a send error and the frame is lost, counted; a receive error is counted and the
  thread goes on after a short pause. Neither ends the gateway; both are in the summary.
- ``recorder`` (optional) gets every frame each bus saw: ``(side, frame, timestamp, is_rx)``.
- The frame's ``channel`` is cleared before it is sent (python-can's socketcan sends a frame to
  its ``channel`` when one is set: the frame would go back where it came from).

The time a frame spends inside the gateway (``recv`` returned -> ``send`` done) is kept for
every 8th frame in a histogram per direction (:class:`LatencyHistogram`).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import can

from bench.gateway.live import LiveFaults

__all__ = ["Direction", "Gateway", "LatencyHistogram"]

RECV_TIMEOUT_S = 0.05  # how often a blocked thread looks at the stop flag
RECV_ERROR_PAUSE_S = 0.01  # after a receive error: no busy loop on a bus that is gone
TIMED_MASK = 7  # the time inside the gateway is taken for every 8th frame: two clock reads a frame cost
# a syscall each where the clock has no vDSO (user-mode Linux), and 1 in 8 gives the same percentiles


class LatencyHistogram:
    """Times in 1 us bins up to 100 ms (one overflow bin): percentiles without keeping every sample."""

    BIN_NS = 1000
    BINS = 100_000

    def __init__(self):
        self.counts = [0] * (self.BINS + 1)
        self.n = 0
        self.max_ns = 0

    def add(self, ns: int) -> None:
        i = ns // self.BIN_NS
        self.counts[i if i < self.BINS else self.BINS] += 1
        self.n += 1
        if ns > self.max_ns:
            self.max_ns = ns

    def percentile_us(self, q: float) -> float | None:
        """The upper edge of the bin holding the q-quantile (q in [0, 1]), in us; None when empty."""
        if self.n == 0:
            return None
        want = max(1, int(round(q * self.n + 0.5 - 1e-12)))
        acc = 0
        for i, c in enumerate(self.counts):
            acc += c
            if acc >= want:
                return min((i + 1) * self.BIN_NS, self.max_ns) / 1000.0 if i < self.BINS else self.max_ns / 1000.0
        return self.max_ns / 1000.0

    def summary(self) -> dict:
        return {"frames_timed": self.n, "p50_us": self.percentile_us(0.5), "p99_us": self.percentile_us(0.99),
                "max_us": self.max_ns / 1000.0 if self.n else None}


@dataclass
class Direction:
    """The counts of one direction."""

    name: str
    received: int = 0
    sent: int = 0
    error_frames_received: int = 0
    send_errors: int = 0
    recv_errors: int = 0
    last_error: str | None = None
    latency: LatencyHistogram = field(default_factory=LatencyHistogram)

    def to_json(self) -> dict:
        return {"received": self.received, "sent": self.sent, "error_frames_received": self.error_frames_received,
                "send_errors": self.send_errors, "recv_errors": self.recv_errors, "last_error": self.last_error,
                "latency_in_gateway": self.latency.summary()}


def _line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0]}" if text else type(err).__name__


class Gateway:
    """Two buses, two threads. ``start()``, then ``stop()`` (or ``wait(duration)``); ``summary()``.

    ``imu_bus`` is where the IMU is (frames from it get the faults), ``ins_bus`` the INS computer's.
    """

    def __init__(self, imu_bus: can.BusABC, ins_bus: can.BusABC, *, live: LiveFaults | None = None,
                 recorder: Callable | None = None, send_retry_s: float = 0.05):
        self.imu_bus, self.ins_bus = imu_bus, ins_bus
        self.live = live
        self.recorder = recorder
        self.send_retry_s = float(send_retry_s)
        self.to_ins = Direction("imu_to_ins")
        self.to_imu = Direction("ins_to_imu")
        self.stop_event = threading.Event()
        self.first_frame = threading.Event()  # set by the first frame from the IMU side
        self._threads: list[threading.Thread] = []
        self.started_s: float | None = None
        self.stopped_s: float | None = None
        self.crashed: list[str] = []

    # ------------------------------------------------------------------ life
    def start(self) -> "Gateway":
        self.started_s = time.monotonic()
        for name, fn in (("gateway-imu-to-ins", self._imu_to_ins), ("gateway-ins-to-imu", self._ins_to_imu)):
            t = threading.Thread(target=self._guard, args=(fn,), name=name, daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self.stop_event.set()
        for t in self._threads:
            t.join(timeout_s)
        if self.stopped_s is None:
            self.stopped_s = time.monotonic()

    def _guard(self, fn) -> None:
        try:
            fn()
        except Exception as err:  # noqa: BLE001 - a bug must not be a silent dead direction: reported, gateway stops
            self.crashed.append(f"{threading.current_thread().name}: {_line(err)}")
            self.stop_event.set()

    # ------------------------------------------------------------------ the loops
    def _send(self, bus: can.BusABC, frame: can.Message, d: Direction) -> bool:
        frame.channel = None
        deadline = None
        while True:
            try:
                bus.send(frame)
                return True
            except (can.CanError, OSError, ValueError, TypeError) as err:
                now = time.monotonic()
                if deadline is None:
                    deadline = now + self.send_retry_s
                if now >= deadline or self.stop_event.is_set() or isinstance(err, (ValueError, TypeError)):
                    d.send_errors += 1
                    d.last_error = _line(err)
                    return False
                time.sleep(0.0005)

    def _recv(self, bus: can.BusABC, d: Direction) -> can.Message | None:
        try:
            return bus.recv(RECV_TIMEOUT_S)
        except (can.CanError, OSError, ValueError) as err:
            d.recv_errors += 1
            d.last_error = _line(err)
            self.stop_event.wait(RECV_ERROR_PAUSE_S)
            return None

    def _imu_to_ins(self) -> None:
        src, dst, d, live, rec = self.imu_bus, self.ins_bus, self.to_ins, self.live, self.recorder
        stop = self.stop_event
        clock = time.perf_counter_ns
        wall = time.time
        first = self.first_frame
        while not stop.is_set():
            m = self._recv(src, d)
            if m is None:
                continue
            d.received += 1
            t0 = clock() if not d.received & TIMED_MASK else 0
            if rec is not None:
                rec("imu", m, m.timestamp, True)
            if m.is_error_frame:
                d.error_frames_received += 1
                continue
            if not first.is_set():
                first.set()
            if live is not None:
                if live.watches:
                    live.watch(m, wall())
                out = live.process(m)
            else:
                out = (m,)
            for f in out:
                if self._send(dst, f, d):
                    d.sent += 1
                    if rec is not None:
                        rec("ins", f, wall(), False)
            if t0:
                d.latency.add(clock() - t0)

    def _ins_to_imu(self) -> None:
        src, dst, d, live, rec = self.ins_bus, self.imu_bus, self.to_imu, self.live, self.recorder
        stop = self.stop_event
        clock = time.perf_counter_ns
        wall = time.time
        watch = live.watch if live is not None and live.watches else None
        while not stop.is_set():
            m = self._recv(src, d)
            if m is None:
                continue
            d.received += 1
            t0 = clock() if not d.received & TIMED_MASK else 0
            if rec is not None:
                rec("ins", m, m.timestamp, True)
            if m.is_error_frame:
                d.error_frames_received += 1
                continue
            if watch is not None:  # before the send: once the frame is on the IMU's bus, its trigger has fired
                watch(m, wall())
            if self._send(dst, m, d):
                d.sent += 1
                if rec is not None:
                    rec("imu", m, wall(), False)
            if t0:
                d.latency.add(clock() - t0)

    # ------------------------------------------------------------------ results
    def summary(self) -> dict:
        end = self.stopped_s if self.stopped_s is not None else time.monotonic()
        return {"wall_s": None if self.started_s is None else round(end - self.started_s, 6),
                "imu_to_ins": self.to_ins.to_json(), "ins_to_imu": self.to_imu.to_json(),
                "bus_errors": self.bus_errors(), "crashed": list(self.crashed),
                "frames_added_by_faults": None if self.live is None else self.live.frames_out - self.live.frames_in}

    def bus_errors(self) -> int:
        return sum(d.send_errors + d.recv_errors for d in (self.to_ins, self.to_imu))
