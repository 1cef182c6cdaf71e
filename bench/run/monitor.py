"""The bench's own view of the bus: INS outputs decoded by name, joined into timeline rows.

The monitor is an independent listener: it checks every frame with its own contract checker,
counts IMU frames and samples per stream, and assembles the INS attitude and diagnostic
records by their ``SampleCounter`` (the IMU sample they refer to) with dbc's one record assembler
(:class:`dbc.RecordAssembler`, its policy for incomplete records). One timeline row is made per
complete attitude record, joined with the diagnostic record of the same sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import can

import dbc

ALIGN_STATES = {0: "wait", 1: "coarse", 2: "fine", 3: "aligned", 4: "fault"}

_OK, _INITIAL, _OK_SOME_LOST = dbc.Status.OK, dbc.Status.INITIAL, dbc.Status.OK_SOME_LOST
_BAD_CRC, _REPEATED, _WRONG_SEQUENCE = dbc.Status.BAD_CRC, dbc.Status.REPEATED, dbc.Status.WRONG_SEQUENCE
_WRONG_LENGTH, _REMOTE_FRAME, _ERROR_FRAME = dbc.Status.WRONG_LENGTH, dbc.Status.REMOTE_FRAME, dbc.Status.ERROR_FRAME

# what the monitor does with a message, by its stream (small ints, compared by identity)
_IMU_SAMPLE, _IMU_OTHER, _INS_STATE, _INS_DIAG, _INS_ATTITUDE, _INS_OTHER = range(6)
_TS_RING_MASK = 65535  # IMU sample receive times kept for the output lag: the SampleCounter's range
_INS_KINDS = {"ins_state": _INS_STATE, "ins_diag": _INS_DIAG, "ins_attitude": _INS_ATTITUDE}


def _kind_of(stream: str, is_imu_sample_msg: bool) -> int:
    if stream.startswith("imu"):
        return _IMU_SAMPLE if is_imu_sample_msg else _IMU_OTHER
    return _INS_KINDS.get(stream, _INS_OTHER)


def wrap_pi(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    w = math.fmod(a + math.pi, 2 * math.pi)
    if w <= 0:
        w += 2 * math.pi
    return w - math.pi


def azimuth_from_control_rates(w_E_c: float, w_N_c: float) -> float:
    """Azimuth of the computed frame's North axis (clockwise from true North) from its control rates.

    In steady state the horizontal control rates carry the horizontal Earth rate, which points
    true North with magnitude Omega cos L (paper eq 22). The computed frame's East and North axes
    at azimuth alpha are (cos a, -sin a) and (sin a, cos a) in ENU, so the control rates are
    Omega cos L (-sin alpha, cos alpha): alpha = atan2(-w_E_c, w_N_c).
    """
    return math.atan2(-w_E_c, w_N_c)


@dataclass
class TimelineRow:
    k: int
    t_s: float
    state: str
    heading_averaged: bool
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    heading_inst_rad: float
    truth_roll_rad: float
    truth_pitch_rad: float
    truth_heading_rad: float
    w_E_c: float = math.nan
    w_N_c: float = math.nan

    @property
    def roll_err_rad(self) -> float:
        return self.roll_rad - self.truth_roll_rad

    @property
    def pitch_err_rad(self) -> float:
        return self.pitch_rad - self.truth_pitch_rad

    @property
    def heading_err_rad(self) -> float:
        return wrap_pi(self.heading_rad - self.truth_heading_rad)

    @property
    def heading_inst_err_rad(self) -> float:
        return wrap_pi(self.heading_inst_rad - self.truth_heading_rad)


@dataclass
class StreamCounts:
    frames: int = 0
    bad_crc: int = 0
    counter_errors: int = 0
    lost_frames: int = 0
    other: int = 0


@dataclass
class MonitorCounts:
    imu_frames: int = 0
    ins_frames: int = 0
    unknown_frames: int = 0
    error_frames: int = 0
    imu_samples_seen: int = 0
    imu_samples_missing: int = 0
    imu_restarts: int = 0
    by_message: dict = field(default_factory=dict)


class Monitor:
    """Decodes the bus for the bench. ``truth_at(k)`` gives the true (roll, pitch, heading) of sample k."""

    def __init__(self, contract: dbc.Contract, rate_hz: float, truth_at: Callable[[int], tuple[float, float, float]],
                 on_row: Callable[[TimelineRow], None] | None = None, *, measure_output_lag: bool = False):
        self.contract = contract
        self.rate_hz = float(rate_hz)
        self.truth_at = truth_at
        self.on_row = on_row
        self.checker = contract.checker()
        self.counts = MonitorCounts()
        self._imu_sample_msgs = set(contract.streams["imu_sample"])
        # per message name, what on_frame does with it (one dict lookup instead of string tests)
        self._kind = {m.name: _kind_of(m.stream, m.name in self._imu_sample_msgs) for m in contract.messages}
        self._has_diag = "ins_diag" in contract.streams
        self._check = self.checker.check
        self.records = dbc.RecordAssembler(contract, ("ins_attitude", "ins_diag") if self._has_diag else ("ins_attitude",))
        self._feed_record = self.records.feed
        self._ready_att: dict[int, dict] = {}  # complete attitude records waiting for their diagnostic record
        self._diag: dict[int, dict] = {}  # the latest complete diagnostic record
        self.last_state: dict | None = None
        self._k_imu: int | None = None
        self._last_sample_sc: int | None = None
        self.rows = 0
        self.last_row: TimelineRow | None = None
        self.states_seen: list[tuple[float, str]] = []
        # output lag (measure_output_lag): receive time of a DUT's complete attitude record minus
        # the receive time of the IMU sample it refers to, one entry per record, in the frames'
        # own time base (the kernel's receive clock on SocketCAN)
        self._sample_ts: list | None = [None] * (_TS_RING_MASK + 1) if measure_output_lag else None
        self.output_lags_s: list[float] = []
        self._frozen = False

    # --- sample counter unwrapping on the IMU time base
    def _note_imu_counter(self, sc: int) -> None:
        if self._last_sample_sc is None:
            self._k_imu = sc
            self.counts.imu_samples_seen += 1
        elif sc != self._last_sample_sc:
            step = (sc - self._last_sample_sc) % 65536
            self.counts.imu_samples_seen += 1
            if step > 32768:
                # the counter went backwards: the IMU restarted (its counters from zero); the
                # bench's time base goes on
                self.counts.imu_restarts += 1
                step = 1
            self._k_imu += step
            self.counts.imu_samples_missing += max(0, step - 1)
        self._last_sample_sc = sc

    def k_of(self, sc: int) -> int:
        """The full sample index of a 16-bit SampleCounter: the one closest to the IMU's latest.

        Usually the record refers to a sample at or before the latest IMU sample the bench read,
        but when the bench lost the newest IMU frames (a kernel receive-queue overflow) the DUT's
        output can refer to a sample the bench never saw: the nearest index, ahead or behind
        (within half the counter's range), not one 65536 samples back."""
        if self._k_imu is None:
            return sc
        return self._k_imu + ((sc - self._k_imu + 32768) % 65536) - 32768

    def freeze_outputs(self) -> None:
        """From now on INS frames are counted but no longer decoded (the run's judged part is over)."""
        self._frozen = True

    @property
    def k_imu_latest(self) -> int | None:
        """The full index of the newest IMU sample the bench has read (None before the first)."""
        return self._k_imu

    @property
    def sc_imu_latest(self) -> int | None:
        """The SampleCounter of the newest IMU sample the bench has read, as on the wire (a sender
        restart starts it again while :attr:`k_imu_latest` goes on)."""
        return self._last_sample_sc

    def on_frame(self, frame: can.Message) -> None:
        r = self._check(frame)
        spec = r.spec
        counts = self.counts
        if spec is None:  # only error frames and unknown IDs carry no message spec
            if r.status is _ERROR_FRAME:
                counts.error_frames += 1
            else:
                counts.unknown_frames += 1
            return
        st = r.status
        name = spec.name
        mc = counts.by_message.get(name)
        if mc is None:
            mc = counts.by_message[name] = StreamCounts()
        mc.frames += 1
        if st is not _OK:
            if st is _BAD_CRC:
                mc.bad_crc += 1
            elif st is _REPEATED or st is _WRONG_SEQUENCE:
                mc.counter_errors += 1
            elif st is _WRONG_LENGTH or st is _REMOTE_FRAME:
                mc.other += 1
            mc.lost_frames += r.lost
        kind = self._kind[name]
        if kind is _IMU_SAMPLE:
            counts.imu_frames += 1
            s = r.signals
            if s is not None:  # decoded: the CRC was good
                sc = s["SampleCounter"]
                if sc != self._last_sample_sc:
                    self._note_imu_counter(sc)
                    if self._sample_ts is not None:
                        self._sample_ts[self._k_imu & _TS_RING_MASK] = (self._k_imu, frame.timestamp)
            return
        if kind is _IMU_OTHER:
            counts.imu_frames += 1
            return
        counts.ins_frames += 1
        if self._frozen or (st is not _OK and st is not _INITIAL and st is not _OK_SOME_LOST):  # not usable
            return
        s = r.signals
        if kind is _INS_STATE:
            self.last_state = s
            state = ALIGN_STATES.get(s["AlignState"], f"state{s['AlignState']}")
            if not self.states_seen or self.states_seen[-1][1] != state:
                self.states_seen.append((self.k_of(s["SampleCounter"]) / self.rate_hz, state))
        elif kind is _INS_DIAG or kind is _INS_ATTITUDE:
            rec = self._feed_record(r)
            if rec is None:
                return
            sc = rec.sample_counter
            if kind is _INS_DIAG:
                self._diag = {sc: rec.signals}
            else:
                self._ready_att[sc] = rec.signals
                if self._sample_ts is not None:
                    self._note_output_lag(sc, frame.timestamp)
            self._emit_ready()

    def _note_output_lag(self, sc: int, t_rx: float) -> None:
        k = self.k_of(sc)
        seen = self._sample_ts[k & _TS_RING_MASK]
        if seen is not None and seen[0] == k:
            self.output_lags_s.append(t_rx - seen[1])

    def _emit_ready(self) -> None:
        ready = self._ready_att
        for sc in list(ready):
            if self._has_diag and sc not in self._diag and len(ready) + self.records.pending("ins_attitude") < 3:
                # wait for the diagnostic record of the same sample (it follows within the cycle)
                continue
            self._make_row(sc, ready.pop(sc), self._diag.get(sc))

    def flush(self) -> None:
        ready = self._ready_att
        for sc in list(ready):
            self._make_row(sc, ready.pop(sc), self._diag.get(sc))

    def _make_row(self, sc: int, att: dict, diag: dict | None) -> None:
        k = self.k_of(sc)
        state = self.last_state or {}
        averaged = bool(state.get("HeadingAveraged"))
        heading = att["Heading"]
        heading_inst = heading
        w_E = w_N = math.nan
        if diag is not None:
            w_E, w_N = diag["CtrlRateE"], diag["CtrlRateN"]
            if averaged and "AzimuthC" in diag:
                # published heading = yaw in c + AzimuthC (the averaged control rates); the
                # instantaneous heading swaps in the azimuth of this cycle's mean control rates
                heading_inst = heading - diag["AzimuthC"] + azimuth_from_control_rates(w_E, w_N)
        tr, tp, th = self.truth_at(k)
        row = TimelineRow(k=k, t_s=k / self.rate_hz, state=ALIGN_STATES.get(state.get("AlignState"), "unknown"),
                          heading_averaged=averaged, roll_rad=att["Roll"], pitch_rad=att["Pitch"], heading_rad=heading,
                          heading_inst_rad=heading_inst, truth_roll_rad=tr, truth_pitch_rad=tp, truth_heading_rad=th,
                          w_E_c=w_E, w_N_c=w_N)
        self.rows += 1
        self.last_row = row
        if self.on_row is not None:
            self.on_row(row)
