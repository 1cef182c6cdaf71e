"""The INS computer: frames -> checked readings -> alignment -> INS frames.

``Shim(config, contract)`` is usable without a bus: feed it frames with ``on_frame(frame,
now_s)`` and call ``tick(now_s)`` once per IMU sample period; ``tick`` returns the INS frames
that are due (and sends them on ``tx_bus`` if one was given).

Receiving (see README.md in this package for the whole design):

- Every frame goes through the contract's checker; error frames, remote frames, unknown IDs,
  wrong lengths and bad CRCs are counted and update nothing. ``on_frame`` never raises.
- An IMU sample is assembled only from usable frames of stream ``imu_sample`` carrying the same
  ``SampleCounter``; a frame whose message is already present with different contents makes the
  whole sample void, so halves of two samples are never mixed. A sample with a missing frame is
  never used (no partial update).
- The 16-bit ``SampleCounter`` is unwrapped into the sample index k (the first reference takes
  its 65536-epoch from the status TimeTag when one has been seen, else epoch 0). Increments are
  rolling-counter differences ``d = (new - old) mod 2^32`` (minus 2^32 if >= 2^31), times the
  configured weights. Lost samples within tolerance are bridged: the difference over the gap is
  exact and is spread evenly over its sample periods.
- Plausibility: a reading whose rate exceeds ``faults.max_rate_rad_s`` or whose specific force
  differs from g by more than ``faults.max_accel_dev_mps2`` is counted, not used, and enters the
  E2E window as an error; the next good sample bridges over it.
- A forward SampleCounter gap larger than the receive time since the chain's reference allows
  (plus ``timeout_periods`` dt + ``max_invalid_s`` for queueing) is a counter jump
  (``counter_jumps``), not a loss: the chain re-references, so ``imu_samples_lost`` never
  exceeds ``imu_samples_expected`` (the sample indices the chains spanned).
- Each stream has an E2E state machine (supervision.py); bad-CRC and wrong-length frames beside
  an intact sample are judged by the error ratio, not as ERROR checks. Readings are used only while the
  ``imu_sample`` stream is VALID; readings that arrive while it is INIT or INVALID are held and
  used in order once it is VALID again (all of them passed CRC, sequence and plausibility
  checks), unless the hold lasts beyond ``faults.max_invalid_s``.

Faults (bits as in INS_STATE): more than ``faults.max_lost_samples`` consecutive samples lost
(SampleLoss) or implausible (Implausible), the IMU stream not VALID for longer than
``faults.max_invalid_s`` (ImuInvalid, plus Timeout if the deadline expired), a BIT failure or a
DitherRaw bit that contradicts ``dither.mode`` (ImuBit). Each makes the state FAULT; the held
readings are discarded, so an alignment whose input was invalid beyond tolerance never reaches
ALIGNED. Live conditions (stream not VALID, deadline expired, BIT) are published in the fault
bits also while they are within tolerance. Restart policy ``faults.restart``: "restart" starts
a fresh alignment (coarse again, or fine from the given attitude) once the IMU stream has been
VALID with no new fault event for ``faults.restart_valid_s`` (receive clock); "latch" stays in
FAULT until ``reset()``.

Publishing: each INS stream on its cycle time (``publish_period_ms`` or the DBC), on the IMU time
base: the output computed from sample k is published when ``k dt`` reaches the next multiple of
the period, with ``SampleCounter = k mod 65536``. While the IMU stream is not VALID (no data),
the state is published on the receive clock instead, with the last sample's counter.
"""

from __future__ import annotations

import math

import can

import dbc
from dut_shim.alignment import (
    FAULT_IMPLAUSIBLE, FAULT_IMU_BIT, FAULT_IMU_INVALID, FAULT_SAMPLE_LOSS, FAULT_SIGNALS, FAULT_TIMEOUT, AlignState,
    Alignment,
)
from dut_shim.config import ShimConfig
from dut_shim.dither import DitherStripper, choose_window
from dut_shim.supervision import StreamMonitor, StreamState

IMU_SAMPLE = "imu_sample"
IMU_STATUS = "imu_status"
INS_STATE = "ins_state"
INS_ATTITUDE = "ins_attitude"
INS_DIAG = "ins_diag"

SAMPLE_SIGNALS = ("GyroCountX", "GyroCountY", "GyroCountZ", "AccelCountX", "AccelCountY", "AccelCountZ")


_HALF32 = 1 << 31
_OK = dbc.Status.OK
_INITIAL = dbc.Status.INITIAL
_OK_SOME_LOST = dbc.Status.OK_SOME_LOST
_BAD_CRC = dbc.Status.BAD_CRC
_WRONG_LENGTH = dbc.Status.WRONG_LENGTH
_REPEATED = dbc.Status.REPEATED
_WRONG_SEQUENCE = dbc.Status.WRONG_SEQUENCE
_UNKNOWN_ID = dbc.Status.UNKNOWN_ID
_ERROR_FRAME = dbc.Status.ERROR_FRAME
_VALID = StreamState.VALID
_FAULT = AlignState.FAULT
_BACKWARD_RESYNC = 3  # consecutive in-sequence samples behind the reference: the sender restarted

COUNTER_NAMES = (
    "frames_received", "imu_frames", "status_frames", "other_frames", "unknown_ids", "error_frames",
    "remote_frames", "crc_errors", "length_errors", "counter_errors", "repeated_frames", "e2e_frames_lost",
    "undecodable", "conflicting_frames", "imu_samples_complete", "imu_samples_valid", "imu_samples_lost",
    "imu_samples_incomplete", "imu_samples_repeated", "imu_samples_out_of_sequence", "implausible",
    "resyncs", "samples_held", "samples_discarded", "status_valid", "bit_failures", "dither_mismatch",
    "ins_sent", "ins_send_failed", "faults", "restarts", "imu_samples_expected", "counter_jumps", "overload_ticks",
)


def fault_names(bits: int) -> list[str]:
    """The INS_STATE signal names of the set fault bits."""
    return [name for bit, name in FAULT_SIGNALS if bits & bit]


class _Reading:
    """One validated IMU reading: sample index, periods spanned, increments in SI (body frame)."""

    __slots__ = ("k", "span", "g", "a")

    def __init__(self, k: int, span: int, g: tuple[float, float, float], a: tuple[float, float, float]):
        self.k, self.span, self.g, self.a = k, span, g, a


class _OutStream:
    __slots__ = ("stream", "period_s", "next_j", "pending", "last_pub_s")

    def __init__(self, stream: str, period_s: float):
        self.stream = stream
        self.period_s = period_s
        self.next_j = 0
        self.pending: dict | None = None  # signals of a due sample-driven publication
        self.last_pub_s: float | None = None


class Shim:
    """The DUT shim's core. See the module docstring; ``tx_bus`` is optional."""

    def __init__(self, config: ShimConfig, contract: dbc.Contract, *, tx_bus: can.BusABC | None = None):
        if not isinstance(config, ShimConfig):
            raise TypeError(f"config must be a ShimConfig, got {type(config).__name__}")
        self.config = config
        self.contract = contract
        self.tx_bus = tx_bus
        self._check_contract(contract)
        self._checker = contract.checker()
        self._check = self._checker.check
        self._encoder = contract.encoder()
        self.dt = config.sample_period_s
        f = config.faults
        self._fc = f
        self.counters: dict[str, int] = {name: 0 for name in COUNTER_NAMES}
        self.alignment = Alignment(config)
        self._w_g = config.gyro_weight_rad
        self._w_a = config.accel_weight_mps
        g = config.gravity
        # plausibility bounds on squared per-period rate / specific-force magnitude
        self._max_rate = f.max_rate_rad_s
        self._f_lo = max(0.0, g - f.max_accel_dev_mps2)
        self._f_hi = g + f.max_accel_dev_mps2
        d = config.dither
        self.dither_window, self.dither_residual_gain = (1, 0.0)
        self._stripper: DitherStripper | None = None
        self._dither_allowance = 0.0
        if d.mode == "raw":
            self.dither_window, self.dither_residual_gain = choose_window(d.frequency_hz, config.rate_hz, d.max_window_s)
            self.dither_residual_gain = self.dither_residual_gain ** 2  # double moving average
            self._stripper = DitherStripper(self.dither_window)
            self._dither_allowance = 2.0 * d.amplitude_rad * math.sqrt(3.0)
        self._lim1 = ((self._max_rate * self.dt + self._dither_allowance) ** 2,
                      (self._f_lo * self.dt) ** 2, (self._f_hi * self.dt) ** 2)
        # stream supervision
        status_period = contract.stream_messages(IMU_STATUS)[0].cycle_time_ms / 1000.0
        mon = dict(window=f.e2e_window, min_ok=f.e2e_min_ok, max_error=f.e2e_max_error,
                   max_error_ratio=f.e2e_max_error_ratio)
        self._mon_imu = StreamMonitor(IMU_SAMPLE, self.dt, timeout_s=f.timeout_periods * self.dt, **mon)
        self._mon_status = StreamMonitor(IMU_STATUS, status_period, timeout_s=f.timeout_periods * status_period, **mon)
        # assembly tables
        self._imu_tables: dict[str, tuple[int, tuple[tuple[str, int], ...]]] = {}
        for i, spec in enumerate(contract.stream_messages(IMU_SAMPLE)):
            slots = tuple((s, SAMPLE_SIGNALS.index(s)) for s in spec.payload_signals if s in SAMPLE_SIGNALS)
            self._imu_tables[spec.name] = (1 << i, slots)
        self._full_mask = (1 << len(self._imu_tables)) - 1
        self._assembly: dict[int, list] = {}
        self._cur: list | None = None  # [mask, values, void, SampleCounter] of the sample in assembly
        # publishing
        self._out: list[_OutStream] = []
        for stream in (INS_STATE, INS_ATTITUDE, INS_DIAG):
            if config.publish_period_ms is not None:
                period = config.publish_period_ms / 1000.0
            else:
                period = contract.stream_messages(stream)[0].cycle_time_ms / 1000.0
            self._out.append(_OutStream(stream, period))
        self._limits = self._signal_limits(contract)
        self._next_pub_k = 0
        self._reset_chain()
        self._status_signals: dict | None = None
        self._status_bad = 0  # live ImuBit condition from the last valid status
        self._time_tag_ms: int | None = None
        self._k_latest: int | None = None  # newest good sample index
        self._k_used: int | None = None  # newest sample the alignment has used (for publishing)
        self._invalid_since_s: float | None = None
        self._valid_since_s: float | None = None
        self._last_fault_event_s: float | None = None
        self.last_decode_error: str | None = None
        self._k_start_cfg = self.alignment.n_start_min
        # a SampleCounter gap may exceed the receive time since the chain's reference by the
        # queueing a receiver can see: the deadline plus the tolerated invalid time
        self._jump_slack_s = f.timeout_periods * self.dt + f.max_invalid_s

    # ------------------------------------------------------------ contract glue
    @staticmethod
    def _check_contract(contract) -> None:
        need = {
            IMU_SAMPLE: ("SampleCounter",) + SAMPLE_SIGNALS,
            IMU_STATUS: ("TimeTag", "GyroBitFail", "AccelBitFail", "DitherRaw"),
            INS_STATE: ("SampleCounter", "AlignState", "HeadingAveraged", "ElapsedTime") + tuple(n for _, n in FAULT_SIGNALS),
            INS_ATTITUDE: ("SampleCounter", "Roll", "Pitch", "Heading"),
            INS_DIAG: ("SampleCounter", "CtrlRateE", "CtrlRateN", "VelE", "VelN", "AzimuthC"),
        }
        for stream, signals in need.items():
            have = contract.stream_signals(stream)
            for s in signals:
                if s not in have:
                    raise dbc.ContractError(f"{contract.path.name}: stream {stream!r} lacks signal {s!r} the DUT shim needs")
        for spec in contract.stream_messages(IMU_SAMPLE):
            if "SampleCounter" not in spec.payload_signals:
                raise dbc.ContractError(f"{contract.path.name}: {spec.name} carries no SampleCounter")

    @staticmethod
    def _signal_limits(contract) -> dict[str, tuple[float, float, float]]:
        out = {}
        for stream in (INS_STATE, INS_ATTITUDE, INS_DIAG):
            for spec in contract.stream_messages(stream):
                for s in spec.signals:
                    if s.name in spec.payload_signals:
                        lo_raw = -(1 << (s.length - 1)) if s.signed else 0
                        hi_raw = (1 << (s.length - 1)) - 1 if s.signed else (1 << s.length) - 1
                        lo = lo_raw * s.scale + s.offset
                        hi = hi_raw * s.scale + s.offset
                        if s.minimum is not None:
                            lo = max(lo, s.minimum)
                        if s.maximum is not None:
                            hi = min(hi, s.maximum)
                        out[s.name] = (lo, hi, s.scale)
        return out

    # -------------------------------------------------------------- public view
    @property
    def state(self) -> AlignState:
        return self.alignment.state

    @property
    def stream_states(self) -> dict[str, StreamState]:
        return {IMU_SAMPLE: self._mon_imu.state, IMU_STATUS: self._mon_status.state}

    @property
    def fault_bits(self) -> int:
        """Published fault bits: the latched causes of a FAULT plus the live conditions."""
        return self.alignment.fault_bits | self._live_bits()

    @property
    def imu_time_s(self) -> float | None:
        """IMU time of the newest good sample (k dt), None before the first."""
        return None if self._k_latest is None else self._k_latest * self.dt

    @property
    def status(self) -> dict | None:
        """Signals of the last usable IMU_STATUS frame."""
        return self._status_signals

    def attitude(self) -> tuple[float, float, float]:
        """Current (roll, pitch, heading) estimate, rad; heading in [0, 2 pi)."""
        return self.alignment.attitude()

    def diag(self) -> tuple[float, float, float, float]:
        """(w_E_c, w_N_c, v_E, v_N) of the fine loop's last step."""
        return self.alignment.diag()

    @property
    def frames_per_sample(self) -> int:
        """Frames of stream imu_sample that carry one sample."""
        return len(self._imu_tables)

    @property
    def status_frames_per_sample(self) -> float:
        """IMU_STATUS frames per sample period (its cycle time from the DBC)."""
        return len(self.contract.stream_messages(IMU_STATUS)) * self.dt / self._mon_status.period_s

    @property
    def receive_ids(self) -> list[tuple[int, bool]]:
        """(frame ID, extended) of every message the shim reads: the IMU's sample and status frames."""
        return [(m.frame_id, m.is_extended_id) for st in (IMU_SAMPLE, IMU_STATUS) for m in self.contract.stream_messages(st)]

    def note_overload(self) -> None:
        """The receiver could not read all that arrived before this tick: an E2E error for the check."""
        self.counters["overload_ticks"] += 1
        self._mon_imu.record_overload()

    def reset(self) -> None:
        """Operator reset: leave FAULT (or any state) and start a fresh alignment at the next sample."""
        self._restart_alignment()

    def _live_bits(self) -> int:
        """Conditions published while they last: the receive deadline expired, the IMU's BIT."""
        bits = self._status_bad
        if self._mon_imu.timed_out:
            bits |= FAULT_TIMEOUT
        return bits

    # ----------------------------------------------------------------- receive
    def on_frame(self, frame: can.Message, now_s: float) -> None:
        """Check one received frame and use it if it is good; never raises on any frame."""
        c = self.counters
        c["frames_received"] += 1
        try:
            r = self._check(frame)
        except Exception as err:  # a frame the codec cannot even look at: discard it, keep the reason
            c["undecodable"] += 1
            self.last_decode_error = f"{type(err).__name__}: {err}"
            return
        st = r.status
        if st is _OK or st is _INITIAL or st is _OK_SOME_LOST:  # dbc.USABLE, without Enum hashing
            spec = r.spec
            table = self._imu_tables.get(spec.name)
            if st is _OK_SOME_LOST:
                c["e2e_frames_lost"] += r.lost
            if table is not None:
                c["imu_frames"] += 1
                self._assemble(table, r.signals, now_s)
            elif spec.stream == IMU_STATUS:
                c["status_frames"] += 1
                self._on_status(r.signals, now_s)
            else:
                c["other_frames"] += 1
            return
        if st is _BAD_CRC or st is _WRONG_LENGTH:
            c["crc_errors" if st is _BAD_CRC else "length_errors"] += 1
            stream = r.spec.stream
            if stream == IMU_SAMPLE:
                self._mon_imu.record_error()
            elif stream == IMU_STATUS:
                self._mon_status.record_error()
        elif st is _REPEATED or st is _WRONG_SEQUENCE:
            c["repeated_frames" if st is _REPEATED else "counter_errors"] += 1
            stream = r.spec.stream
            if stream == IMU_SAMPLE:
                self._mon_imu.record_other()
            elif stream == IMU_STATUS:
                self._mon_status.record_other()
        elif st is _UNKNOWN_ID:
            c["unknown_ids"] += 1
        elif st is _ERROR_FRAME:
            c["error_frames"] += 1
        else:
            c["remote_frames"] += 1

    def _on_status(self, sig: dict, now_s: float) -> None:
        self._mon_status.record_ok(now_s)
        self.counters["status_valid"] += 1
        self._status_signals = sig
        self._time_tag_ms = sig["TimeTag"]
        bad = 0
        if sig["GyroBitFail"] or sig["AccelBitFail"]:
            bad = FAULT_IMU_BIT
            self.counters["bit_failures"] += 1
        if bool(sig["DitherRaw"]) != (self.config.dither.mode == "raw"):
            bad = FAULT_IMU_BIT
            self.counters["dither_mismatch"] += 1
        self._status_bad = bad
        if bad:
            self._last_fault_event_s = now_s
            if self.alignment.state is not AlignState.FAULT:
                self._enter_fault(bad)

    def _assemble(self, table, sig: dict, now_s: float) -> None:
        """Collect one usable frame of stream imu_sample into the sample with its SampleCounter.

        The sample being assembled is kept in ``_cur`` (the in-order fast path); samples whose
        frames interleave wait in ``_assembly`` (at most three; older ones can no longer complete).
        """
        s = sig["SampleCounter"]
        bit, slots = table
        cur = self._cur
        if cur is None or cur[3] != s:
            asm = self._assembly
            if cur is not None:
                asm[cur[3]] = cur
            cur = asm.pop(s, None)
            if cur is None:
                cur = [0, [None] * 6, False, s]
            while len(asm) >= 3:  # keep the newest few: the oldest will never complete
                del asm[next(iter(asm))]
                self.counters["imu_samples_incomplete"] += 1
            self._cur = cur
        vals = cur[1]
        if cur[0] & bit:
            if any(vals[i] != sig[n] for n, i in slots):
                cur[2] = True  # two different frames for one message: the sample is void
                self.counters["conflicting_frames"] += 1
            return
        cur[0] |= bit
        for n, i in slots:
            vals[i] = sig[n]
        if cur[0] == self._full_mask:
            self._cur = None
            asm = self._assembly
            if asm:  # older incomplete samples can no longer complete in order: drop them
                for old in [o for o in asm if (s - o) & 0xFFFF < 32768]:
                    del asm[old]
                    self.counters["imu_samples_incomplete"] += 1
            if cur[2]:
                self.counters["imu_samples_incomplete"] += 1
                self._mon_imu.record_error()
                return
            self.counters["imu_samples_complete"] += 1
            self._on_sample(s, vals, now_s)

    # ------------------------------------------------------------ sample chain
    def _reset_chain(self) -> None:
        self._ref_s: int | None = None  # SampleCounter of the chain tail (last good sample)
        self._ref_k = 0
        self._ref_counts: list[int] | None = None
        self._ref_acc_g = [0, 0, 0]  # unwrapped accumulated gyro counts (raw dither mode)
        self._ref_strip: tuple[float, float, float] | None = None
        self._bad_run = 0  # implausible samples since the tail
        self._back_run = 0
        self._back_last: int | None = None
        self._base_k: int | None = None  # sample index and receive time of the chain's latest reference
        self._base_t = 0.0
        self._held: list[_Reading] = []
        if getattr(self, "_stripper", None) is not None:
            self._stripper.reset()

    def _epoch_index(self, s: int) -> int:
        """Absolute sample index for a fresh reference: the 65536-epoch from the status TimeTag."""
        if self._time_tag_ms is None:
            return s
        k_est = self._time_tag_ms * self.config.rate_hz / 1000.0
        epoch = max(0, round((k_est - s) / 65536.0))
        return s + 65536 * epoch

    def _set_reference(self, s: int, vals: list, k: int, now_s: float) -> None:
        self._base_k, self._base_t = k, now_s
        self._ref_s = s
        self._ref_k = k
        self._ref_counts = list(vals)
        self._bad_run = 0
        self._back_run = 0
        if self._stripper is not None:
            self._ref_acc_g = [0, 0, 0]
            self._ref_strip = self._stripper.start((0, 0, 0))
        self._k_latest = k

    def _on_sample(self, s: int, vals: list, now_s: float) -> None:
        c = self.counters
        mon = self._mon_imu
        virtual = False
        if self._ref_s is None:
            k_abs = self._epoch_index(s)
            if not 1 <= k_abs <= 1 + self._fc.max_lost_samples:
                mon.record_ok(now_s)
                c["imu_samples_expected"] += 1
                self._set_reference(s, vals, k_abs, now_s)
                return
            # The counters are accumulated since power-on (the contract): sample 0 had all-zero
            # counts, so the very first samples need no reference of their own. Used only if the
            # increment from zero is plausible (an IMU that does not start at zero is caught).
            self._set_reference((s - k_abs) & 0xFFFF, [0] * 6, 0, now_s)
            virtual = True
        delta = (s - self._ref_s) & 0xFFFF
        if delta == 0:
            c["imu_samples_repeated"] += 1
            mon.record_other()
            return
        if delta >= 32768:
            c["imu_samples_out_of_sequence"] += 1
            mon.record_other()
            if self._back_last is not None and ((s - self._back_last) & 0xFFFF) == 1:
                self._back_run += 1
            else:
                self._back_run = 1
            self._back_last = s
            if self._back_run >= _BACKWARD_RESYNC:  # the sender restarted: a new time base
                self._discontinuity(FAULT_SAMPLE_LOSS, now_s)
                c["resyncs"] += 1
                c["imu_samples_expected"] += 1
                mon.record_ok(now_s)
                self._set_reference(s, vals, self._epoch_index(s), now_s)
            return
        self._back_run = 0
        k = self._ref_k + delta
        if delta > 1 and (k - self._base_k) * self.dt > now_s - self._base_t + self._jump_slack_s:
            # More samples skipped than the sender can have produced since the chain's reference
            # (receive clock, plus the allowance for queueing): not a loss but a counter that jumped
            # (a foreign or restarted sender). Counting it as lost gave absurd counts (issue 12 item 7).
            c["counter_jumps"] += 1
            c["resyncs"] += 1
            mon.record_other()
            c["imu_samples_expected"] += 1
            self._discontinuity(FAULT_SAMPLE_LOSS, now_s)
            self._set_reference(s, vals, self._epoch_index(s), now_s)
            return
        # signed 32-bit difference of rolling counters: ((new - old + 2^31) mod 2^32) - 2^31
        d = [((v - r + _HALF32) & 0xFFFFFFFF) - _HALF32 for v, r in zip(vals, self._ref_counts)]
        wg, wa = self._w_g, self._w_a
        gx, gy, gz = d[0] * wg, d[1] * wg, d[2] * wg
        ax, ay, az = d[3] * wa, d[4] * wa, d[5] * wa
        # plausibility on squared magnitudes: |dtheta| <= max_rate span + 2 A sqrt(3) (raw dither),
        # f_lo span <= |dv| <= f_hi span
        g2 = gx * gx + gy * gy + gz * gz
        a2 = ax * ax + ay * ay + az * az
        if delta == 1:
            lim_g2, lo2, hi2 = self._lim1
        else:
            span_t = delta * self.dt
            lim_g2 = (self._max_rate * span_t + self._dither_allowance) ** 2
            lo2, hi2 = (self._f_lo * span_t) ** 2, (self._f_hi * span_t) ** 2
        if g2 > lim_g2 or not lo2 <= a2 <= hi2:
            if virtual:  # the IMU's counters did not start at zero: this sample is the reference
                mon.record_ok(now_s)
                c["imu_samples_expected"] += 1
                self._set_reference(s, vals, k, now_s)
                return
            c["implausible"] += 1
            mon.record_error()
            self._bad_run += 1
            self._last_fault_event_s = now_s
            if delta > self._fc.max_lost_samples:  # more consecutive unusable samples than tolerated
                c["imu_samples_expected"] += delta
                self._discontinuity(FAULT_IMPLAUSIBLE, now_s)
                self._set_reference(s, vals, k, now_s)
            return
        lost = 0 if virtual else delta - 1
        c["imu_samples_expected"] += lost + 1
        if lost:
            c["imu_samples_lost"] += lost - self._bad_run
        if lost > self._fc.max_lost_samples:
            mon.record_ok(now_s)
            self._discontinuity(FAULT_IMPLAUSIBLE if self._bad_run else FAULT_SAMPLE_LOSS, now_s)
            c["imu_samples_valid"] += 1
            self._set_reference(s, vals, k, now_s)
            return
        if self._stripper is not None:
            acc = self._ref_acc_g
            acc = [acc[0] + d[0], acc[1] + d[1], acc[2] + d[2]]
            strip = self._stripper.push(acc, delta)
            prev = self._ref_strip
            gx, gy, gz = (strip[0] - prev[0]) * wg, (strip[1] - prev[1]) * wg, (strip[2] - prev[2]) * wg
            self._ref_acc_g = acc
            self._ref_strip = strip
        mon.record_ok(now_s)
        c["imu_samples_valid"] += 1
        self._ref_s = s
        self._ref_k = k
        self._ref_counts = vals
        self._bad_run = 0
        self._k_latest = k
        if mon.state is _VALID and not self._held:
            al = self.alignment
            if delta == 1 and al.state is not _FAULT:  # the common case, without a _Reading
                al.step(k, gx, gy, gz, ax, ay, az)
                self._k_used = k
                if k >= self._next_pub_k:
                    self._schedule(k)
            else:
                self._use(_Reading(k, delta, (gx, gy, gz), (ax, ay, az)))
        else:
            self._held.append(_Reading(k, delta, (gx, gy, gz), (ax, ay, az)))
            c["samples_held"] += 1
            if not self.alignment.active and len(self._held) > self._hold_cap():
                self._held.pop(0)
                c["samples_discarded"] += 1

    def _hold_cap(self) -> int:
        return int(self._fc.max_invalid_s * self.config.rate_hz) + 4 * self._fc.e2e_window + 1

    def _use(self, r: _Reading) -> None:
        """Feed a reading to the alignment (a bridged gap as equal single-period steps)."""
        al = self.alignment
        if al.state is AlignState.FAULT:
            al.k_last = r.k
        elif r.span == 1:
            al.step(r.k, r.g[0], r.g[1], r.g[2], r.a[0], r.a[1], r.a[2])
        else:
            n = r.span
            gx, gy, gz = r.g[0] / n, r.g[1] / n, r.g[2] / n
            ax, ay, az = r.a[0] / n, r.a[1] / n, r.a[2] / n
            for j in range(n - 1, -1, -1):
                al.step(r.k - j, gx, gy, gz, ax, ay, az)
        self._k_used = r.k
        if r.k >= self._next_pub_k:
            self._schedule(r.k)

    def _discontinuity(self, bits: int, now_s: float) -> None:
        """The chain of good samples broke beyond tolerance: held readings are lost."""
        self._last_fault_event_s = now_s
        if self._held:
            self.counters["samples_discarded"] += len(self._held)
            self._held = []
        if self.alignment.active:
            self._enter_fault(bits)
        else:
            self.counters["resyncs"] += 1
        if self._stripper is not None:
            self._stripper.reset()

    def _enter_fault(self, bits: int) -> None:
        if self._held:
            self.counters["samples_discarded"] += len(self._held)
            self._held = []
        self.alignment.fault(bits)
        self.counters["faults"] += 1

    def _restart_alignment(self) -> None:
        k_now = self._k_latest if self._k_latest is not None else 0
        self.alignment.restart(max(k_now, self._k_start_cfg))
        self.counters["restarts"] += 1
        if self._held:
            self.counters["samples_discarded"] += len(self._held)
            self._held = []

    # -------------------------------------------------------------------- tick
    def tick(self, now_s: float) -> list[can.Message]:
        """The fixed-tick work: stream supervision, held readings, fault policy, due INS frames."""
        mon = self._mon_imu
        was_valid = mon.state is StreamState.VALID
        mon.tick(now_s)
        self._mon_status.tick(now_s)
        valid = mon.state is StreamState.VALID
        if valid and not was_valid:
            self._valid_since_s = now_s
        if not valid:
            self._valid_since_s = None
            if self._invalid_since_s is None:
                self._invalid_since_s = now_s
        else:
            self._invalid_since_s = None
        al = self.alignment
        if valid and self._held:
            held, self._held = self._held, []
            for r in held:
                self._use(r)
        if not valid and al.active and self._invalid_since_s is not None \
                and mon.state is not StreamState.NODATA \
                and now_s - self._invalid_since_s > self._fc.max_invalid_s:
            self._last_fault_event_s = now_s
            self._enter_fault(FAULT_IMU_INVALID | (FAULT_TIMEOUT if mon.timed_out else 0))
        if al.state is AlignState.FAULT and self._fc.restart == "restart" and valid and not self._status_bad:
            since = self._valid_since_s if self._valid_since_s is not None else now_s
            if self._last_fault_event_s is not None:
                since = max(since, self._last_fault_event_s)
            if now_s - since >= self._fc.restart_valid_s:
                self._restart_alignment()
        return self._publish(now_s, valid)

    # ----------------------------------------------------------------- publish
    def _schedule(self, k: int) -> None:
        """Mark the outputs due at sample k (k dt reached the stream's next multiple of its period)."""
        t = k * self.dt
        nxt = None
        for o in self._out:
            if t >= o.next_j * o.period_s - 1e-9:
                o.pending = self._signals(o.stream, k)  # the output computed from sample k, now
                o.next_j = math.floor(t / o.period_s + 1e-9) + 1
            # first sample index whose time reaches the next publication time of this stream
            kk = math.ceil((o.next_j * o.period_s - 1e-9) / self.dt - 1e-9)
            nxt = kk if nxt is None or kk < nxt else nxt
        self._next_pub_k = nxt

    def _publish(self, now_s: float, valid: bool) -> list[can.Message]:
        frames: list[can.Message] = []
        for o in self._out:
            sig = o.pending
            if sig is None:
                if valid or (o.last_pub_s is not None and now_s - o.last_pub_s < o.period_s - 1e-9):
                    continue
                sig = self._signals(o.stream, self._k_used if self._k_used is not None else 0)
            o.pending = None
            o.last_pub_s = now_s
            frames.extend(self._encoder.encode_stream(o.stream, sig, timestamp=now_s))
        if frames:
            self.counters["ins_sent"] += len(frames)
            if self.tx_bus is not None:
                for fr in frames:
                    self._send(fr)
        return frames

    def _send(self, frame: can.Message) -> None:
        try:
            self.tx_bus.send(frame, timeout=0.01)
        except can.CanError:
            try:  # one retry to the deadline, then count it: never drop silently
                self.tx_bus.send(frame, timeout=0.01)
            except can.CanError:
                self.counters["ins_send_failed"] += 1

    def _clamp(self, name: str, v: float) -> float:
        lo, hi, _ = self._limits[name]
        return lo if v < lo else hi if v > hi else v

    def _signals(self, stream: str, k: int) -> dict:
        al = self.alignment
        sc = k & 0xFFFF
        if stream == INS_STATE:
            bits = self.fault_bits
            sig = {"SampleCounter": sc, "AlignState": int(al.state),
                   "HeadingAveraged": 1 if al.heading_averaged else 0,
                   "ElapsedTime": self._clamp("ElapsedTime", al.elapsed_s())}
            for bit, name in FAULT_SIGNALS:
                sig[name] = 1 if bits & bit else 0
            return sig
        if stream == INS_ATTITUDE:
            roll, pitch, heading = al.attitude()
            scale = self._limits["Heading"][2]
            if round(heading / scale) * scale >= 2.0 * math.pi:
                heading = 0.0  # 2 pi - tiny rounds to 2 pi on the wire: publish 0 (same direction)
            return {"SampleCounter": sc, "Roll": self._clamp("Roll", roll), "Pitch": self._clamp("Pitch", pitch),
                    "Heading": self._clamp("Heading", heading)}
        _, _, vE, vN = al.diag()
        wE, wN = al.take_cycle_mean() if al._fine_started else (0.0, 0.0)
        azimuth = al.azimuth_c() if al._fine_started else 0.0
        return {"SampleCounter": sc, "CtrlRateE": self._clamp("CtrlRateE", wE),
                "CtrlRateN": self._clamp("CtrlRateN", wN),
                "VelE": self._clamp("VelE", vE), "VelN": self._clamp("VelN", vN),
                "AzimuthC": self._clamp("AzimuthC", azimuth)}
