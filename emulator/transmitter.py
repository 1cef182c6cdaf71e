"""Frames on a python-can bus: the only emulator module that touches python-can.

:class:`Transmitter` turns each IMU sample of an :class:`~emulator.generator.ImuChunk` into the
frames of the wire contract's ``imu_sample`` stream (and, every status cycle, ``imu_status``),
by signal name, with E2E counters and CRCs filled by the dbc codec, so it works with either
layout. Two ways to drive it:

- lock-step (simulated time, the bench's in-process runner): ``frames_for_sample(chunk, i)``
  or ``iter_frames(chunk)``, then ``send(frames)``; as fast as the consumer goes;
- paced: ``run_paced(generator, duration_s, speed)`` on absolute deadlines of a monotonic
  clock (``due = start + n * period``: a late sample never delays the next deadline, so the
  rate never drifts); it measures lateness (p50/p99/max). A late sample is sent late, never
  skipped.

A full transmit queue (ENOBUFS on SocketCAN, a full queue on the virtual bus) shows up as
``can.CanOperationError``; the frame is retried until its deadline (the next sample's due
time when paced, ``retry_timeout_s`` after the first failure in lock-step) and then counted as
a transmit drop: nothing is dropped silently.

Fault hook: ``faults`` is a list of objects with
``apply(frames: list[can.Message], t_s: float, k: int) -> list[can.Message]`` (or plain
callables with that signature), applied in order to each sample's frames (status frame
included, when due) before sending. An object with a ``bind(transmitter)`` method gets it
called once, so it can reach ``transmitter.encoder`` (re-encode with a forced counter,
``encoder.reset()`` for a restart) and ``transmitter.contract``; the physics never knows.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any, Callable, Iterator, Protocol, Sequence, Union

import can

import dbc
from dbc import socketcan_io
from emulator.config import ConfigError, ImuConfig
from emulator.generator import ImuChunk, ImuGenerator
from emulator.timing import Clock, LatenessHistogram, RealClock

SAMPLE_STREAM = "imu_sample"
STATUS_STREAM = "imu_status"
SAMPLE_SIGNALS = ("SampleCounter", "GyroCountX", "GyroCountY", "GyroCountZ", "AccelCountX", "AccelCountY",
                  "AccelCountZ")
STATUS_SIGNALS = ("TimeTag", "GyroTemp", "AccelTemp", "WarmingUp", "GyroBitFail", "AccelBitFail", "DitherRaw")
COUNTER_MODULUS = 1 << 32
SAMPLE_COUNTER_MODULUS = 1 << 16
TIME_TAG_MODULUS = 1 << 24

_SEND_ERRORS = (can.CanOperationError, can.CanTimeoutError)


class FrameFault(Protocol):
    """What the fault hook accepts (``bind`` is optional)."""

    def apply(self, frames: list[can.Message], t_s: float, k: int) -> list[can.Message]: ...


FaultLike = Union[FrameFault, Callable[[list, float, int], list]]


@dataclass(frozen=True)
class TxStats:
    """What a transmitter did. Lateness is of the send start after each paced deadline (0 in
    lock-step); ``mean_period_s`` is measured between the first and last paced sample."""

    samples: int
    frames_sent: int
    tx_drops: int
    tx_retries: int
    lateness_p50_s: float
    lateness_p99_s: float
    lateness_max_s: float
    lateness_mean_s: float
    nominal_period_s: float
    mean_period_s: float
    wall_s: float
    last_error: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary_line(self) -> str:
        return (f"sent {self.frames_sent} frames ({self.samples} samples, {self.tx_drops} tx drops, "
                f"{self.tx_retries} retries), lateness p50 {self.lateness_p50_s * 1e3:.3f} ms "
                f"p99 {self.lateness_p99_s * 1e3:.3f} ms max {self.lateness_max_s * 1e3:.3f} ms")


class Transmitter:
    """Sends an IMU's samples as frames of a wire contract (either layout) on a ``can.BusABC``."""

    def __init__(self, bus: can.BusABC, contract: "dbc.Contract", config: ImuConfig, *, clock: Clock | None = None,
                 faults: Sequence[FaultLike] | None = None, retry_timeout_s: float = 0.5,
                 retry_interval_s: float = 2e-4) -> None:
        if not isinstance(config, ImuConfig):
            raise TypeError(f"config must be an ImuConfig, got {type(config).__name__}")
        self.bus = bus
        self.contract = contract
        self.config = config
        self.clock: Clock = clock if clock is not None else RealClock()
        self.retry_timeout_s = float(retry_timeout_s)
        self.retry_interval_s = float(retry_interval_s)
        for stream, needed in ((SAMPLE_STREAM, SAMPLE_SIGNALS), (STATUS_STREAM, STATUS_SIGNALS)):
            have = set(contract.stream_signals(stream))  # raises dbc.ContractError if the stream is missing
            missing = [s for s in needed if s not in have]
            if missing:
                raise dbc.ContractError(f"{contract.path.name}: stream {stream} lacks signal(s) {', '.join(missing)}")
        status_cycle_ms = contract.stream_messages(STATUS_STREAM)[0].cycle_time_ms
        per_status = config.rate_hz * status_cycle_ms / 1000.0
        if per_status < 1.0 or abs(per_status - round(per_status)) > 1e-9:
            raise ConfigError(
                f"rate_hz = {config.rate_hz!r} must give a whole number of samples per status cycle of "
                f"{status_cycle_ms} ms (IMU_STATUS cycle time in {contract.path.name}), got {per_status:g}")
        self.status_every = int(round(per_status))
        self.encoder = contract.encoder()
        self._faults: list[Callable[[list, float, int], list]] = []
        for f in faults or ():
            apply = getattr(f, "apply", None)
            if apply is None and not callable(f):
                raise TypeError(f"a fault must have apply(frames, t_s, k) or be callable, got {f!r}")
            if hasattr(f, "bind"):
                f.bind(self)
            self._faults.append(apply if apply is not None else f)
        self._dither_raw = int(config.dither.raw)
        self._cache_chunk: ImuChunk | None = None
        self._cache: tuple = ()
        # cumulative counters
        self.samples = 0
        self.frames_sent = 0
        self.tx_drops = 0
        self.tx_retries = 0
        self.last_error = ""
        # python-can's SocketCAN bus: a sample's frames in one system call (dbc.socketcan_io)
        self._send_batch = socketcan_io.batch_sender(bus)

    # -- frames -------------------------------------------------------------------------------

    def _rows(self, chunk: ImuChunk) -> tuple:
        if chunk is not self._cache_chunk:
            self._cache = (
                chunk.k.tolist(), chunk.t_s.tolist(),
                (chunk.gyro_counts % COUNTER_MODULUS).tolist(), (chunk.accel_counts % COUNTER_MODULUS).tolist(),
                chunk.gyro_temp_degC.tolist(), chunk.accel_temp_degC.tolist(), chunk.warming_up.tolist(),
            )
            self._cache_chunk = chunk
        return self._cache

    def sample_signals(self, chunk: ImuChunk, i: int) -> dict[str, int]:
        """The ``imu_sample`` signals of row i: counters mod 2**32, SampleCounter = k mod 65536."""
        k, _t, g, a, *_ = self._rows(chunk)
        gx, gy, gz = g[i]
        ax, ay, az = a[i]
        return {"SampleCounter": k[i] % SAMPLE_COUNTER_MODULUS, "GyroCountX": gx, "GyroCountY": gy,
                "GyroCountZ": gz, "AccelCountX": ax, "AccelCountY": ay, "AccelCountZ": az}

    def status_signals(self, chunk: ImuChunk, i: int) -> dict[str, float]:
        """The ``imu_status`` signals of row i: TimeTag in ms since power-on (mod 2**24)."""
        _k, t, _g, _a, tg, ta, warm = self._rows(chunk)
        return {"TimeTag": int(round(t[i] * 1000.0)) % TIME_TAG_MODULUS, "GyroTemp": tg[i], "AccelTemp": ta[i],
                "WarmingUp": int(warm[i]), "GyroBitFail": 0, "AccelBitFail": 0, "DitherRaw": self._dither_raw}

    def frames_for_sample(self, chunk: ImuChunk, i: int) -> list[can.Message]:
        """The frames of row i (and the status frame when ``k`` is a multiple of the status
        cycle), timestamped with the sample time ``t_s`` (the IMU time base), faults applied."""
        k = int(self._rows(chunk)[0][i])
        t = self._cache[1][i]
        self.samples += 1
        frames = self.encoder.encode_stream(SAMPLE_STREAM, self.sample_signals(chunk, i), timestamp=t)
        if k % self.status_every == 0:
            frames += self.encoder.encode_stream(STATUS_STREAM, self.status_signals(chunk, i), timestamp=t)
        for apply in self._faults:
            frames = list(apply(frames, t, k))
        return frames

    def iter_frames(self, chunk: ImuChunk) -> Iterator[tuple[float, list[can.Message]]]:
        """``(t_s, frames)`` for every sample of a chunk, in order (lock-step use)."""
        t = self._rows(chunk)[1]
        for i in range(len(chunk)):
            yield t[i], self.frames_for_sample(chunk, i)

    # -- sending ------------------------------------------------------------------------------

    def send(self, frames: Sequence[can.Message], deadline: float | None = None) -> int:
        """Send frames in order; returns how many went out. A failed send is retried until
        ``deadline`` (a ``clock.monotonic()`` time; ``None``: ``retry_timeout_s`` after the
        frame's first attempt), then counted in ``tx_drops``. ``bus.send`` gets the time left
        as its timeout, so a blocking interface never waits past the deadline either."""
        sent = 0
        clock = self.clock
        if self._send_batch is not None and frames:  # what the queue takes now; the rest as below
            sent = self._send_batch(frames)
            self.frames_sent += sent
            frames = frames[sent:]
        for frame in frames:
            now = clock.monotonic()
            dl = deadline if deadline is not None else now + self.retry_timeout_s
            while True:
                try:
                    self.bus.send(frame, timeout=max(0.0, dl - now))
                except _SEND_ERRORS as err:
                    now = clock.monotonic()
                    if now >= dl:
                        self.tx_drops += 1
                        self.last_error = f"{type(err).__name__}: {err}"
                        break
                    self.tx_retries += 1
                    clock.sleep(min(self.retry_interval_s, dl - now))
                    now = clock.monotonic()
                    continue
                self.frames_sent += 1
                sent += 1
                break
        return sent


    @property
    def stats(self) -> TxStats:
        """Cumulative counts: ``samples`` turned into frames, frames that went out through
        :meth:`send`, drops and retries (lateness fields: the last paced run, 0 otherwise)."""
        h = getattr(self, "_last_hist", None) or LatenessHistogram()
        return TxStats(samples=self.samples, frames_sent=self.frames_sent, tx_drops=self.tx_drops,
                       tx_retries=self.tx_retries, lateness_p50_s=h.quantile(0.5), lateness_p99_s=h.quantile(0.99),
                       lateness_max_s=h.max_s, lateness_mean_s=h.mean_s, nominal_period_s=self.config.dt_s,
                       mean_period_s=getattr(self, "_last_mean_period", 0.0), wall_s=getattr(self, "_last_wall", 0.0),
                       last_error=self.last_error)

    # -- paced --------------------------------------------------------------------------------

    def run_paced(self, generator: ImuGenerator, duration_s: float | None, speed: float = 1.0,
                  stop_event: Any = None) -> TxStats:
        """Send the generator's next samples on absolute deadlines at ``speed`` x real time.

        ``duration_s`` of IMU time (``round(duration_s * rate_hz)`` samples; ``None``: until
        ``stop_event.is_set()``). The first sample is due one period after the call (sample k is
        complete at ``k dt``). Returns the :class:`TxStats` of this run.
        """
        if not (isinstance(speed, (int, float)) and speed > 0.0 and speed == speed and speed != float("inf")):
            raise ConfigError(f"speed must be > 0 and finite, got {speed!r}")
        if duration_s is not None and not duration_s >= 0.0:
            raise ConfigError(f"duration_s must be >= 0, got {duration_s!r}")
        if duration_s is None and stop_event is None:
            raise ConfigError("run_paced needs duration_s or a stop_event, got neither")
        n_total = None if duration_s is None else int(round(duration_s * self.config.rate_hz))
        period = self.config.dt_s / float(speed)
        clock = self.clock
        hist = LatenessHistogram()
        base = (self.samples, self.frames_sent, self.tx_drops, self.tx_retries)
        wall0 = time.perf_counter()
        t_first = t_last = None
        done = 0
        t0 = clock.monotonic()
        stopped = False
        while not stopped and (n_total is None or done < n_total):
            m = self.status_every if n_total is None else min(self.status_every, n_total - done)
            chunk = generator.next_chunk(m)
            for i in range(len(chunk)):
                if stop_event is not None and stop_event.is_set():
                    stopped = True
                    break
                due = t0 + (done + 1) * period
                now = clock.monotonic()
                if due > now:
                    clock.sleep(due - now)
                    now = clock.monotonic()
                hist.add(now - due)
                if t_first is None:
                    t_first = now
                t_last = now
                self.send(self.frames_for_sample(chunk, i), deadline=due + period)
                done += 1
        self._last_hist = hist
        self._last_mean_period = (t_last - t_first) / (done - 1) if done > 1 else 0.0
        self._last_wall = time.perf_counter() - wall0
        return TxStats(samples=self.samples - base[0], frames_sent=self.frames_sent - base[1],
                       tx_drops=self.tx_drops - base[2], tx_retries=self.tx_retries - base[3],
                       lateness_p50_s=hist.quantile(0.5), lateness_p99_s=hist.quantile(0.99),
                       lateness_max_s=hist.max_s, lateness_mean_s=hist.mean_s, nominal_period_s=period,
                       mean_period_s=self._last_mean_period, wall_s=self._last_wall, last_error=self.last_error)
