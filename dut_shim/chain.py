"""The DUT shim's sample chain: from assembled IMU samples to readings the alignment uses.

The frames of one sample are assembled (``_assemble``, from each frame's raw payload); the
16-bit ``SampleCounter`` is unwrapped into the sample index k; increments are rolling-count
differences times the configured weights; lost samples within tolerance are bridged; a gap
larger than the receive time allows is a counter jump; readings that arrive while the IMU
stream is not VALID are held. See the module docstring of :mod:`dut_shim.shim` and README.md.
:class:`SampleChain` is the part of :class:`dut_shim.shim.Shim` that does this; it works on
the Shim's own state.
"""

from __future__ import annotations

from dut_shim.alignment import FAULT_IMPLAUSIBLE, FAULT_SAMPLE_LOSS, AlignState
from dut_shim.supervision import StreamState

__all__ = ["Reading", "SampleChain"]

_BACKWARD_RESYNC = 3  # consecutive in-sequence samples behind the reference: the sender restarted
_HALF32 = 1 << 31
_VALID = StreamState.VALID
_FAULT = AlignState.FAULT


class Reading:
    """One validated IMU reading: sample index, periods spanned, increments in SI (body frame)."""

    __slots__ = ("k", "span", "g", "a")

    def __init__(self, k: int, span: int, g: tuple[float, float, float], a: tuple[float, float, float]):
        self.k, self.span, self.g, self.a = k, span, g, a


class SampleChain:
    """The sample chain of :class:`dut_shim.shim.Shim` (a part of the Shim, on its state)."""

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
        self._held: list[Reading] = []
        if getattr(self, "_stripper", None) is not None:
            self._stripper.reset()

    def _assemble(self, plan, got: tuple, now_s: float) -> None:
        """Collect one usable frame of stream imu_sample into the sample with its SampleCounter.

        ``plan`` is the message's entry of ``_imu_plan``, ``got`` its extracted (SampleCounter,
        slot values...). The sample being assembled is kept in ``_cur`` (the in-order fast path,
        inlined in ``on_frame`` for all but a sample's last frame); samples whose frames
        interleave wait in ``_assembly`` (at most three; older ones can no longer complete).
        """
        bit, pairs, _ = plan
        s = got[0]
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
            for i, j in pairs:
                if vals[i] != got[j]:
                    cur[2] = True  # two different frames for one message: the sample is void
                    self.counters["conflicting_frames"] += 1
                    break
            return
        mask = cur[0] = cur[0] | bit
        for i, j in pairs:
            vals[i] = got[j]
        if mask == self._full_mask:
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
        r = self._ref_counts
        d = [((vals[0] - r[0] + _HALF32) & 0xFFFFFFFF) - _HALF32, ((vals[1] - r[1] + _HALF32) & 0xFFFFFFFF) - _HALF32,
             ((vals[2] - r[2] + _HALF32) & 0xFFFFFFFF) - _HALF32, ((vals[3] - r[3] + _HALF32) & 0xFFFFFFFF) - _HALF32,
             ((vals[4] - r[4] + _HALF32) & 0xFFFFFFFF) - _HALF32, ((vals[5] - r[5] + _HALF32) & 0xFFFFFFFF) - _HALF32]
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
            if delta == 1 and al.state is not _FAULT:  # the common case, without a Reading
                al.step(k, gx, gy, gz, ax, ay, az)
                self._k_used = k
                if k >= self._next_pub_k:
                    self._schedule(k)
            else:
                self._use(Reading(k, delta, (gx, gy, gz), (ax, ay, az)))
        else:
            self._held.append(Reading(k, delta, (gx, gy, gz), (ax, ay, az)))
            c["samples_held"] += 1
            if not self.alignment.active and len(self._held) > self._hold_cap():
                self._held.pop(0)
                c["samples_discarded"] += 1

    def _hold_cap(self) -> int:
        return int(self._fc.max_invalid_s * self.config.rate_hz) + 4 * self._fc.e2e_window + 1

    def _use(self, r: Reading) -> None:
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
