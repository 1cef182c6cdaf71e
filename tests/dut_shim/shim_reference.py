"""The DUT shim's receive path written the straightforward way: the reference of the fast path.

:class:`ReferenceShim` is :class:`dut_shim.Shim` with ``on_frame`` and ``_assemble`` as they were
before the fast path (dut_shim at 91661b9): every frame through ``Checker.check_reference`` (the
step-by-step check: reference CRC loop, reference decoder, a :class:`dbc.Check` per frame), the
sample assembled from the decoded signal dict by name. Everything after assembly (the chain, the
alignment, publishing) is the Shim's own, so a difference between the two shims on the same
frames can only come from the receive path.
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
