"""Kinds that add frames to the whole bus: an unknown-ID flood at a bus load, error frames."""

from __future__ import annotations

import can

from dbc.busload import classic_frame_bits, frame_time_s
from bench.faults.base import Fault, Param

__all__ = ["ErrorFrames", "Flood"]


class Flood(Fault):
    KIND = "flood"
    PER_SAMPLE = True
    TARGETS_ALLOWED = False
    DEFAULT_TARGET = "bus"
    COUNT_DOC = "flood frames sent"
    PARAMS = {"load": Param("float", None, 0.0, 1.0, lo_open=True, doc="fraction of the bus time taken by the flood"),
              "bitrate": Param("int", 500000, 1000, 10 ** 7, doc="nominal bit rate, bit/s"),
              "data_bitrate": Param("int", 2000000, 1000, 2 * 10 ** 7, doc="CAN FD data bit rate, bit/s"),
              "id": Param("id", 0x7FF, doc="the unknown ID"),
              "extended": Param("bool", False, doc="29-bit ID"),
              "length_bytes": Param("int", 8, 0, 64, doc="payload length of each flood frame"),
              "fd": Param("bool", False, doc="CAN FD flood frames")}

    def _bound(self):
        p = self.params
        t = frame_time_s(p["length_bytes"], p["fd"], p["bitrate"], p["data_bitrate"])
        if not p["fd"] and p["extended"]:
            t = classic_frame_bits(p["length_bytes"], extended=True) / p["bitrate"]
        self.frame_time_s = t
        self.frames_per_sample = p["load"] / (t * self.rate_hz)
        self._carry = 0.0
        self._seq = 0

    def _apply(self, frames, t_s, k):
        if not self.in_window(t_s):
            return frames
        self._carry += self.frames_per_sample
        n = int(self._carry)
        self._carry -= n
        if self.count is not None:
            n = min(n, self.count - self.touched_total)
        if n <= 0:
            return frames
        p = self.params
        out = list(frames)
        for _ in range(n):
            self._seq += 1
            data = bytes((self._seq + i) & 0xFF for i in range(p["length_bytes"]))
            out.append(can.Message(timestamp=t_s, arbitration_id=p["id"], is_extended_id=p["extended"], data=data,
                                   is_fd=p["fd"], bitrate_switch=p["fd"], check=False))
        self.touch(t_s, k, out[-1], f"inserted {n} unknown-ID frame(s)", n=n)
        return out

    def _extra_record(self):
        return {"frames_per_sample": self.frames_per_sample, "frame_time_s": self.frame_time_s}



# An error frame's ID is its error class (linux/can/error.h). SocketCAN delivers an error frame only
# to sockets whose error mask shares a class bit with it, so one of class 0 reaches no receiver on a
# real bus (the gateway's, on vcan1): the bench's carry a bus error, as python-can's log writer names them.
CAN_ERR_BUSERROR = 0x00000080


class ErrorFrames(Fault):
    KIND = "error_frames"
    PER_SAMPLE = True
    TARGETS_ALLOWED = False
    DEFAULT_TARGET = "bus"
    COUNT_DOC = "error frames sent"
    PARAMS = {"per_sample": Param("int", 1, 1, 1000, doc="error frames after each sample's frames")}

    def _apply(self, frames, t_s, k):
        if not self.in_window(t_s):
            return frames
        n = self.params["per_sample"]
        if self.count is not None:
            n = min(n, self.count - self.touched_total)
        if n <= 0:
            return frames
        out = list(frames)
        out.extend(can.Message(timestamp=t_s, arbitration_id=CAN_ERR_BUSERROR, is_error_frame=True, check=False)
                   for _ in range(n))
        self.touch(t_s, k, None, f"inserted {n} error frame(s)", n=n)
        return out

