"""The monitor of an in-process run, a block at a time: the same results as :class:`~bench.run.monitor.Monitor`'s
frame-by-frame checks, with the IMU frames checked column-wise.

A lock-step run hands its frames over a block of samples at a time (``on_frames`` per step, then
``on_block_end``): :class:`BlockMonitor` keeps them and judges the block at its end, in bus order,
exactly as :meth:`Monitor.on_frame` would have one by one
(tests/bench/test_memory_transport.py compares the two over every shipped scenario, faults
included, and tests/bench/test_monitor_block.py over hand-made frames).

- The IMU frames that are well formed (an IMU message's ID and ID type, not an error or remote
  frame, the message's FD flag and length) are grouped by message and checked with
  :func:`dbc.batch.check_rows`: the CRC of every row at once, the E2E counter sequence from the
  receiver's state (kept here, per IMU message, exactly as :class:`dbc.Checker` keeps it), the
  ``SampleCounter`` of each one whose CRC is good.
- Every other frame (the DUT's, unknown IDs, error frames, malformed IMU frames, which the
  checker judges without touching its counter state) goes through :meth:`Monitor.on_frame` in
  its place, with the newest IMU sample index as it stood at that frame (an INS record's
  ``SampleCounter`` is unwrapped against it).

A frame's ID type and flags are matched by equality with python-can's bools (0, 1 and numpy's bools
are equal to them); an IMU frame with some other truthy object there would be judged frame by frame
against the checker's own counter state, not this one's: the one case not exactly Monitor's.

The output-lag measurement (``measure_output_lag``, across processes) needs every IMU frame's
receive time as it arrives: it is not offered here.
"""

from __future__ import annotations

from collections import defaultdict
from operator import attrgetter, itemgetter
from typing import Sequence

import numpy as np

from bench.run.monitor import _IMU_OTHER, _IMU_SAMPLE, Monitor, StreamCounts
from dbc.batch import check_rows, field_values

__all__ = ["BlockMonitor"]

_HEAD = attrgetter("arbitration_id", "is_extended_id", "is_error_frame", "is_remote_frame", "is_fd")
_DATA = attrgetter("data")


class BlockMonitor(Monitor):
    """A :class:`Monitor` judging a block of frames at a time (see the module docstring)."""

    def __init__(self, contract, rate_hz, truth_at, on_row=None):
        super().__init__(contract, rate_hz, truth_at, on_row)
        self._block: list = []
        self.on_frames = self._block.extend  # a lock-step observer: the frames of one step
        # well-formed IMU frames by their head (id, extended, error, remote, fd) -> message index
        self._imu = [m for m in contract.messages if self._kind[m.name] in (_IMU_SAMPLE, _IMU_OTHER)]
        # (any other head: -1, remembered; heads are few: IDs and flags, never payloads)
        self._head_of: defaultdict = defaultdict(lambda: -1, {
            (m.frame_id, bool(m.is_extended_id), False, False, bool(m.is_fd)): j for j, m in enumerate(self._imu)})
        self._imu_last: dict[str, int | None] = {m.name: None for m in self._imu}  # the receiver's counter state

    def on_block_end(self, step=None) -> None:
        """Judge the frames kept since the last block (a lock-step observer)."""
        frames = self._block
        if frames:
            try:
                self._judge(frames)
            finally:
                frames.clear()

    def flush(self) -> None:
        self.on_block_end()
        super().flush()

    def on_frame(self, frame) -> None:  # noqa: D102 - one frame is a block of one
        self._block.append(frame)

    def _judge(self, frames: Sequence) -> None:
        imu = self._imu
        which = np.fromiter(map(self._head_of.__getitem__, map(_HEAD, frames)), dtype=np.int64, count=len(frames))
        rest: list[int] = np.flatnonzero(which < 0).tolist()
        counts = self.counts
        sc_pos, sc_val = [], []
        for j in range(len(imu)):
            idx = np.flatnonzero(which == j).tolist()
            if not idx:
                continue
            spec = imu[j]
            n_len = spec.length
            datas = list(map(_DATA, itemgetter(*idx)(frames))) if len(idx) > 1 else [frames[idx[0]].data]
            try:
                same = set(map(len, datas)) == {n_len}
            except TypeError:  # a frame without data
                same = False
            if not same:
                # a wrong length: the checker judges it without its counter state, frame by frame
                bad = [q for q, d in enumerate(datas) if d is None or len(d) != n_len]
                rest.extend(idx[q] for q in bad)
                keep = sorted(set(range(len(idx))) - set(bad))
                idx = [idx[q] for q in keep]
                datas = [datas[q] for q in keep]
                if not idx:
                    continue
            d = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(len(idx), n_len)
            r = check_rows(spec, d, self._imu_last[spec.name])
            self._imu_last[spec.name] = r.last
            mc = counts.by_message.get(spec.name)
            if mc is None:
                mc = counts.by_message[spec.name] = StreamCounts()
            mc.frames += len(idx)
            mc.bad_crc += r.bad_crc
            mc.counter_errors += r.counter_errors
            mc.lost_frames += r.lost
            counts.imu_frames += len(idx)
            if self._kind[spec.name] is _IMU_SAMPLE:
                sc_pos.append(np.asarray(idx, dtype=np.int64)[r.crc_ok])
                sc_val.append(field_values(spec, d[r.crc_ok], "SampleCounter"))
        rest.sort()
        # the IMU sample index after each IMU sample frame with a good CRC, in bus order
        k_at = None
        if sc_pos:
            pos = np.concatenate(sc_pos)
            if len(pos):
                order = np.argsort(pos, kind="stable")
                kimu = self._unwrap(np.concatenate(sc_val)[order])
                last_before = np.searchsorted(pos[order], np.asarray(rest, dtype=np.int64)) - 1
                k_at = [int(kimu[i]) if i >= 0 else None for i in last_before.tolist()]
                k_end, sc_end = int(kimu[-1]), self._sc_end
        # the rest frame by frame, in bus order, with the IMU sample index as it stood
        on_frame = super().on_frame
        if k_at is None:
            for p in rest:
                on_frame(frames[p])
            return
        for p, k in zip(rest, k_at):
            if k is not None:
                self._k_imu = k
            on_frame(frames[p])
        self._k_imu, self._last_sample_sc = k_end, sc_end

    def _unwrap(self, sc: np.ndarray) -> np.ndarray:
        """:meth:`Monitor._note_imu_counter` over a sequence of SampleCounters (each called when
        it differs from the one before): the IMU sample index after each, the counts updated."""
        counts = self.counts
        last = self._last_sample_sc
        first_ever = last is None
        prev = np.empty_like(sc)
        prev[1:] = sc[:-1]
        prev[0] = -1 if first_ever else last  # -1: never equal, the first ever is a change
        ch = np.flatnonzero(sc != prev)
        st = (sc[ch] - prev[ch]) % 65536
        if first_ever:
            st[0] = 0  # the first ever sets the index to its counter: no step
        restart = st > 32768  # the counter went backwards: the IMU restarted; the index goes on by one
        st = np.where(restart, 1, st)
        counts.imu_samples_seen += len(ch)
        counts.imu_restarts += int(np.count_nonzero(restart))
        counts.imu_samples_missing += int(np.maximum(0, st - 1).sum())
        steps = np.zeros(len(sc), dtype=np.int64)
        steps[ch] = st
        k0 = int(sc[0]) if first_ever else self._k_imu
        self._sc_end = int(sc[-1])
        return k0 + np.cumsum(steps)
