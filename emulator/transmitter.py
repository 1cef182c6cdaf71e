"""Frames on a python-can bus: the only emulator module that touches python-can.

:class:`Transmitter` turns each IMU sample of an :class:`~emulator.generator.ImuChunk` into the
frames of the wire contract's ``imu_sample`` stream (and, every status cycle, ``imu_status``),
by signal name, with E2E counters and CRCs filled by the dbc codec, so it works with either
layout. Two ways to drive it:

- lock-step (simulated time, the bench's in-process runner): ``frames_for_sample(chunk, i)``
  or ``iter_frames(chunk)``, then ``send(frames)`` (or ``count_sent(frames)`` for a transport
  that cannot refuse a frame); as fast as the consumer goes. With ``batch=True`` a chunk's
  frames are encoded at once (:mod:`dbc.batch`, the same bytes as frame by frame) and the
  faults still see each sample's frames;
- paced: ``run_paced(generator, duration_s, speed)`` on absolute deadlines of a monotonic
  clock (``due = start + n * period``: a late sample never delays the next deadline, so the
  rate never drifts); it measures lateness (p50/p99/max). A late sample is sent late, never
  skipped. A sample's frames are built before its deadline; the deadline is waited for by a
  sleep and then a short spin (:mod:`emulator.pacing`).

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
from emulator import pacing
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


_Message = can.Message
_new_message = object.__new__  # a frame without can.Message's keyword parsing: every slot set below


def _rows_of(m) -> tuple:
    """(id, extended, fd, bitrate switch, payload bytes, length) of a message's batch rows."""
    spec = m.spec
    n = spec.length
    return (spec.frame_id, spec.is_extended_id, spec.is_fd, spec.bitrate_switch,
            memoryview(m.payload.tobytes()), n)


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
                 retry_interval_s: float = 2e-4, batch: bool = False) -> None:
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
        # batch: a chunk's frames encoded at once (dbc.batch, the same bytes); the encoder is then a
        # dbc.batch.BatchEncoder, which a fault may use exactly as the per-frame one
        self.batch = bool(batch)
        if self.batch:
            from dbc.batch import BatchEncoder

            self.encoder = BatchEncoder(contract)
        else:
            self.encoder = contract.encoder()
        self._batch_chunk: ImuChunk | None = None
        self._batch_rows: tuple = ()
        self._batch_ok = 0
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
        cycle), timestamped with the sample time ``t_s`` (the IMU time base), faults applied.

        In batch mode the chunk's rows are encoded at once (:meth:`_encode_chunk`) and taken in
        order; anything else (a row out of order, a row the batch cannot vouch for, a fault that
        reset or advanced the encoder) goes frame by frame from the counters it would have had."""
        if self.batch:
            if chunk is not self._batch_chunk:
                self._encode_chunk(chunk)
            enc = self.encoder
            if i == enc.position and i < self._batch_ok and enc.planned:
                enc.position = i + 1
                k = self._batch_k[i]
                t = self._batch_t[i]
                self.samples += 1
                frames = []
                for fid, ext, fd, brs, buf, n in self._batch_rows:
                    m = _new_message(_Message)
                    m.timestamp = t
                    m.arbitration_id = fid
                    m.is_extended_id = ext
                    m.is_remote_frame = m.is_error_frame = m.error_state_indicator = False
                    m.channel = None
                    m.dlc = n
                    m.data = bytearray(buf[i * n:(i + 1) * n])
                    m.is_fd = fd
                    m.is_rx = True
                    m.bitrate_switch = brs
                    frames.append(m)
                if k % self.status_every == 0:
                    frames.extend(self._status_frames(i, t))
                for apply in self._faults:
                    frames = list(apply(frames, t, k))
                return frames
        k = int(self._rows(chunk)[0][i])
        t = self._cache[1][i]
        self.samples += 1
        frames = self.encoder.encode_stream(SAMPLE_STREAM, self.sample_signals(chunk, i), timestamp=t)
        if k % self.status_every == 0:
            frames += self.encoder.encode_stream(STATUS_STREAM, self.status_signals(chunk, i), timestamp=t)
        for apply in self._faults:
            frames = list(apply(frames, t, k))
        return frames

    def _encode_chunk(self, chunk: ImuChunk) -> None:
        """Encode every row of a chunk (and its status rows) at once and plan the counters."""
        import numpy as np

        enc = self.encoder
        enc.settle()
        k, t = chunk.k.tolist(), chunk.t_s.tolist()  # the per-frame path's Python numbers
        n = len(k)
        g = chunk.gyro_counts % COUNTER_MODULUS
        a = chunk.accel_counts % COUNTER_MODULUS
        cols = {"SampleCounter": chunk.k % SAMPLE_COUNTER_MODULUS, "GyroCountX": g[:, 0], "GyroCountY": g[:, 1],
                "GyroCountZ": g[:, 2], "AccelCountX": a[:, 0], "AccelCountY": a[:, 1], "AccelCountZ": a[:, 2]}
        rows = enc.encode_rows(SAMPLE_STREAM, cols, n)
        is_status = (chunk.k % self.status_every) == 0
        idx = np.flatnonzero(is_status)
        st_cols = {"TimeTag": np.rint(chunk.t_s[idx] * 1000.0).astype(np.int64) % TIME_TAG_MODULUS,
                   "GyroTemp": chunk.gyro_temp_degC[idx], "AccelTemp": chunk.accel_temp_degC[idx],
                   "WarmingUp": chunk.warming_up[idx].astype(np.int64), "GyroBitFail": 0, "AccelBitFail": 0,
                   "DitherRaw": self._dither_raw}
        st = enc.encode_rows(STATUS_STREAM, st_cols, len(idx))
        ok = rows.n_ok
        if st.n_ok < len(idx):
            ok = min(ok, int(idx[st.n_ok]))
        used = {m.spec.name: range(n + 1) for m in rows.messages}
        st_used = np.concatenate(([0], np.cumsum(is_status)))
        used.update({m.spec.name: st_used for m in st.messages})
        enc.plan(used)
        self._batch_rows = tuple(_rows_of(m) for m in rows.messages)
        self._batch_status = tuple(_rows_of(m) for m in st.messages)
        self._status_row = np.cumsum(is_status) - 1  # sample row -> its status row
        self._batch_ok = ok
        self._batch_k, self._batch_t = k, t
        self._batch_chunk = chunk

    def _status_frames(self, i: int, t: float) -> list[can.Message]:
        j = int(self._status_row[i])
        out = []
        for fid, ext, fd, brs, buf, n in self._batch_status:
            out.append(can.Message(timestamp=t, arbitration_id=fid, is_extended_id=ext,
                                   data=bytearray(buf[j * n:(j + 1) * n]), is_fd=fd,
                                   bitrate_switch=brs, channel=None, check=False))
        return out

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

    def count_sent(self, frames: Sequence[can.Message]) -> int:
        """Count frames handed to a transport that cannot refuse one (an in-memory lock-step bus)
        as :meth:`send` would have counted them; returns how many."""
        n = len(frames)
        self.frames_sent += n
        return n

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
                  stop_event: Any = None, spin_margin_s: float | None = None) -> TxStats:
        """Send the generator's next samples on absolute deadlines at ``speed`` x real time.

        ``duration_s`` of IMU time (``round(duration_s * rate_hz)`` samples; ``None``: until
        ``stop_event.is_set()``). The first sample is due one period after the call (sample k is
        complete at ``k dt``). Each sample's frames are built before its deadline, which is waited
        for by :func:`emulator.pacing.wait_until`: a sleep, then a spin of ``spin_margin_s``
        (default :data:`emulator.pacing.SPIN_MARGIN_S`; 0: no spin) on a clock that can spin.
        Returns the :class:`TxStats` of this run.
        """
        if not (isinstance(speed, (int, float)) and speed > 0.0 and speed == speed and speed != float("inf")):
            raise ConfigError(f"speed must be > 0 and finite, got {speed!r}")
        if duration_s is not None and not duration_s >= 0.0:
            raise ConfigError(f"duration_s must be >= 0, got {duration_s!r}")
        if duration_s is None and stop_event is None:
            raise ConfigError("run_paced needs duration_s or a stop_event, got neither")
        if spin_margin_s is not None and not (isinstance(spin_margin_s, (int, float)) and 0.0 <= spin_margin_s < 1.0):
            raise ConfigError(f"spin_margin_s must be in [0, 1) s, got {spin_margin_s!r}")
        n_total = None if duration_s is None else int(round(duration_s * self.config.rate_hz))
        period = self.config.dt_s / float(speed)
        clock = self.clock
        spin_s = pacing.spin_budget_s(clock, period, spin_margin_s)
        wait_until = pacing.wait_until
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
                frames = self.frames_for_sample(chunk, i)  # before the deadline: after it, only the sends
                due = t0 + (done + 1) * period
                now = wait_until(clock, due, spin_s)
                hist.add(now - due)
                if t_first is None:
                    t_first = now
                t_last = now
                self.send(frames, deadline=due + period)
                done += 1
        self._last_hist = hist
        self._last_mean_period = (t_last - t_first) / (done - 1) if done > 1 else 0.0
        self._last_wall = time.perf_counter() - wall0
        return TxStats(samples=self.samples - base[0], frames_sent=self.frames_sent - base[1],
                       tx_drops=self.tx_drops - base[2], tx_retries=self.tx_retries - base[3],
                       lateness_p50_s=hist.quantile(0.5), lateness_p99_s=hist.quantile(0.99),
                       lateness_max_s=hist.max_s, lateness_mean_s=hist.mean_s, nominal_period_s=period,
                       mean_period_s=self._last_mean_period, wall_s=self._last_wall, last_error=self.last_error)
