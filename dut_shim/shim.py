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

The sample chain (unwrapping, bridging, jumps, holding) is :mod:`dut_shim.chain`; publishing the
INS outputs is :mod:`dut_shim.publish`.
"""

from __future__ import annotations

import math

import can

import dbc
from dut_shim.alignment import (
    FAULT_IMU_BIT, FAULT_IMU_INVALID, FAULT_SIGNALS, FAULT_TIMEOUT, AlignState,
    Alignment,
)
from dut_shim.config import ShimConfig
from dut_shim.dither import DitherStripper, choose_window
from dut_shim.chain import SampleChain
from dut_shim.modes import make_alignment
from dut_shim.publish import OutStream, Publisher, signal_limits
from dut_shim.streams import IMU_SAMPLE, IMU_STATUS, INS_ATTITUDE, INS_DIAG, INS_STATE
from dut_shim.supervision import StreamMonitor, StreamState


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


class Shim(SampleChain, Publisher):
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
        self._raw_std, self._raw_ext = self._checker.raw_checks()
        self._encoder = contract.encoder()
        self.dt = config.sample_period_s
        f = config.faults
        self._fc = f
        self.counters: dict[str, int] = {name: 0 for name in COUNTER_NAMES}
        self.alignment = make_alignment(config)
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
        # the receive path's plan per message (keyed by the checker's Compiled): its bit in the
        # sample's mask, ((slot, position in the extracted tuple), ...) and the generated extractor
        # of (SampleCounter, slot signals...) from the raw payload
        self._imu_plan: dict = {}
        for name, (bit, slots) in self._imu_tables.items():
            extract = self._checker.extractor(name, ("SampleCounter",) + tuple(n for n, _ in slots))
            pairs = tuple((i, j + 1) for j, (_, i) in enumerate(slots))
            self._imu_plan[self._checker.compiled(name)] = (bit, pairs, extract)
        self._assembly: dict[int, list] = {}
        self._cur: list | None = None  # [mask, values, void, SampleCounter] of the sample in assembly
        # publishing
        self._out: list[OutStream] = []
        for stream in (INS_STATE, INS_ATTITUDE, INS_DIAG):
            if config.publish_period_ms is not None:
                period = config.publish_period_ms / 1000.0
            else:
                period = contract.stream_messages(stream)[0].cycle_time_ms / 1000.0
            self._out.append(OutStream(stream, period))
        self._limits = signal_limits(contract)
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
        try:  # dbc.Checker.check_raw, dispatched here
            if frame.is_error_frame:
                c["error_frames"] += 1
                return
            f = (self._raw_ext if frame.is_extended_id else self._raw_std).get(frame.arbitration_id)
            if f is None:
                c["unknown_ids"] += 1
                return
            st, comp, raw, _, lost = f(frame)
        except Exception as err:  # a frame the codec cannot even look at: discard it, keep the reason
            c["undecodable"] += 1
            self.last_decode_error = f"{type(err).__name__}: {err}"
            return
        if st is _OK or st is _INITIAL or st is _OK_SOME_LOST:  # dbc.USABLE, without Enum hashing
            plan = self._imu_plan.get(comp)
            if st is _OK_SOME_LOST:
                c["e2e_frames_lost"] += lost
            if plan is not None:
                c["imu_frames"] += 1
                bit, pairs, extract = plan
                got = extract(raw)
                cur = self._cur
                # the in-order case inline: this sample's next frame, not its last
                if cur is not None and cur[3] == got[0] and not cur[0] & bit and cur[0] | bit != self._full_mask:
                    cur[0] |= bit
                    vals = cur[1]
                    for i, j in pairs:
                        vals[i] = got[j]
                    return
                self._assemble(plan, got, now_s)
            elif comp.spec.stream == IMU_STATUS:
                c["status_frames"] += 1
                self._on_status(comp.decode(raw), now_s)
            else:
                c["other_frames"] += 1
            return
        if st is _BAD_CRC or st is _WRONG_LENGTH:
            c["crc_errors" if st is _BAD_CRC else "length_errors"] += 1
            stream = comp.spec.stream
            if stream == IMU_SAMPLE:
                self._mon_imu.record_error()
            elif stream == IMU_STATUS:
                self._mon_status.record_error()
        elif st is _REPEATED or st is _WRONG_SEQUENCE:
            c["repeated_frames" if st is _REPEATED else "counter_errors"] += 1
            stream = comp.spec.stream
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
        self.alignment.on_status(sig)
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
