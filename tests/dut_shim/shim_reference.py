"""The DUT shim's receive path written the straightforward way: the reference of the fast path.

:class:`ReferenceShim` is :class:`dut_shim.Shim` with ``on_frame`` and ``_assemble`` as they were
before the fast path (dut_shim at 91661b9): every frame through ``Checker.check_reference`` (the
step-by-step check: reference CRC loop, reference decoder, a :class:`dbc.Check` per frame), the
sample assembled from the decoded signal dict by name; its stream monitors and its fixed-gain
alignment are the 91661b9 code too (:class:`ReferenceMonitor`, :class:`ReferenceAlignment`: the
one-OK check through ``_push``, both quaternions through ``_rotvec_quat``). The sample chain and
publishing are the Shim's own.
"""

from __future__ import annotations

import dbc
from dut_shim import Shim
from dut_shim.shim import SAMPLE_SIGNALS
from dut_shim.streams import IMU_SAMPLE, IMU_STATUS

_S = dbc.Status


class ReferenceShim(Shim):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        # the stream monitors and (fixed-gain) the alignment as they were, too
        f = self._fc
        mon = dict(window=f.e2e_window, min_ok=f.e2e_min_ok, max_error=f.e2e_max_error,
                   max_error_ratio=f.e2e_max_error_ratio)
        self._mon_imu = ReferenceMonitor(IMU_SAMPLE, self.dt, timeout_s=self._mon_imu.timeout_s, **mon)
        self._mon_status = ReferenceMonitor(IMU_STATUS, self._mon_status.period_s, timeout_s=self._mon_status.timeout_s,
                                            **mon)
        if self.config.alignment.mode == "fixed-gain":
            self.alignment = ReferenceAlignment(self.config)
        self._tables = {}
        for i, spec in enumerate(self.contract.stream_messages(IMU_SAMPLE)):
            slots = tuple((s, SAMPLE_SIGNALS.index(s)) for s in spec.payload_signals if s in SAMPLE_SIGNALS)
            self._tables[spec.name] = (1 << i, slots)

    def on_frame(self, frame, now_s):
        c = self.counters
        c["frames_received"] += 1
        try:
            r = self._checker.check_reference(frame)
        except Exception as err:
            c["undecodable"] += 1
            self.last_decode_error = f"{type(err).__name__}: {err}"
            return
        st = r.status
        if st in dbc.USABLE:
            table = self._tables.get(r.spec.name)
            if st is _S.OK_SOME_LOST:
                c["e2e_frames_lost"] += r.lost
            if table is not None:
                c["imu_frames"] += 1
                self._assemble_signals(table, r.signals, now_s)
            elif r.spec.stream == IMU_STATUS:
                c["status_frames"] += 1
                self._on_status(r.signals, now_s)
            else:
                c["other_frames"] += 1
            return
        if st in (_S.BAD_CRC, _S.WRONG_LENGTH):
            c["crc_errors" if st is _S.BAD_CRC else "length_errors"] += 1
            if r.spec.stream == IMU_SAMPLE:
                self._mon_imu.record_error()
            elif r.spec.stream == IMU_STATUS:
                self._mon_status.record_error()
        elif st in (_S.REPEATED, _S.WRONG_SEQUENCE):
            c["repeated_frames" if st is _S.REPEATED else "counter_errors"] += 1
            if r.spec.stream == IMU_SAMPLE:
                self._mon_imu.record_other()
            elif r.spec.stream == IMU_STATUS:
                self._mon_status.record_other()
        elif st is _S.UNKNOWN_ID:
            c["unknown_ids"] += 1
        elif st is _S.ERROR_FRAME:
            c["error_frames"] += 1
        else:
            c["remote_frames"] += 1

    def _assemble_signals(self, table, sig, now_s):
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
            while len(asm) >= 3:
                del asm[next(iter(asm))]
                self.counters["imu_samples_incomplete"] += 1
            self._cur = cur
        vals = cur[1]
        if cur[0] & bit:
            if any(vals[i] != sig[n] for n, i in slots):
                cur[2] = True
                self.counters["conflicting_frames"] += 1
            return
        cur[0] |= bit
        for n, i in slots:
            vals[i] = sig[n]
        if cur[0] == self._full_mask:
            self._cur = None
            asm = self._assembly
            if asm:
                for old in [o for o in asm if (s - o) & 0xFFFF < 32768]:
                    del asm[old]
                    self.counters["imu_samples_incomplete"] += 1
            if cur[2]:
                self.counters["imu_samples_incomplete"] += 1
                self._mon_imu.record_error()
                return
            self.counters["imu_samples_complete"] += 1
            self._on_sample(s, vals, now_s)



# ---- the per-sample arithmetic as it was (dut_shim at 91661b9): references for the unrolled code

import math  # noqa: E402

from dut_shim.alignment import Alignment, _rotvec_quat  # noqa: E402
from dut_shim.supervision import _NO_DATA, _OK_ENTRY, _ONE_OK, StreamMonitor, StreamState  # noqa: E402


class ReferenceAlignment(Alignment):
    """The fixed-gain loop with both quaternions by ``_rotvec_quat`` (nothing inlined)."""

    def _fine_step(self, gx, gy, gz, ax, ay, az) -> None:
        w, x, y, z = self.q
        dt = self.dt
        # dv_c = C_b_c dv_b (rows East and North of C(q))
        dvE = (1.0 - 2.0 * (y * y + z * z)) * ax + 2.0 * (x * y - w * z) * ay + 2.0 * (x * z + w * y) * az
        dvN = 2.0 * (x * y + w * z) * ax + (1.0 - 2.0 * (x * x + z * z)) * ay + 2.0 * (y * z - w * x) * az
        k = self.k
        vE = self.v_E + dvE - k * self.v_E * dt
        vN = self.v_N + dvN - k * self.v_N * dt
        self.v_E, self.v_N = vE, vN
        wE = -self.k_b * vN
        wN = self.k_b * vE
        self.w_E_c, self.w_N_c = wE, wN
        self._cyc_wE += wE
        self._cyc_wN += wN
        self._cyc_n += 1
        if self.k_last - 1 >= self.n_f + self.n_settle:
            self._sum_wE += wE
            self._sum_wN += wN
            self._n_avg += 1
        # q <- q(dtheta_c)* (x) q (x) q(dtheta_b)
        bw, bx, by, bz = _rotvec_quat(gx, gy, gz)
        # p = q (x) b
        pw = w * bw - x * bx - y * by - z * bz
        px = w * bx + x * bw + y * bz - z * by
        py = w * by - x * bz + y * bw + z * bx
        pz = w * bz + x * by - y * bx + z * bw
        cw, cx, cy, cz = _rotvec_quat(wE * dt, wN * dt, self.omega_up * dt)
        # r = conj(c) (x) p, conj(c) = (cw, -cx, -cy, -cz)
        rw = cw * pw + cx * px + cy * py + cz * pz
        rx = cw * px - cx * pw - cy * pz + cz * py
        ry = cw * py + cx * pz - cy * pw - cz * px
        rz = cw * pz - cx * py + cy * px - cz * pw
        n = 1.0 / math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
        self.q = (rw * n, rx * n, ry * n, rz * n)


class ReferenceMonitor(StreamMonitor):
    """The E2E state machine with its one-OK check through ``_push`` and ``errors_exceeded``."""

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
            self._push(_OK_ENTRY)
            if self.errors_exceeded or self.ok_count < self.min_ok:
                self._set(StreamState.INVALID, now_s)
            self.timed_out = False
            return self.state
        else:
            target = math.floor((now_s - self._t0) / self.period_s + 0.5) + 1
            due = target - self._checks_done
            if due > self.window + 1:  # a stalled caller: the window only holds `window` entries
                self._checks_done = target - (self.window + 1)
                due = self.window + 1
        for i in range(max(0, due)):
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
