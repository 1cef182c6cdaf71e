"""The fault kinds on a live frame stream: each IMU frame as it arrives, its sample index read off the wire.

The kinds (:mod:`bench.faults`) act on the frames of one IMU sample at a time, ``apply(frames, t_s,
k)``, on the IMU time base ``t_s = k dt``. Live there is no transmitter to say which sample a frame
belongs to, so :class:`LiveFaults` reads it off the frame:

- ``k`` is the frame's ``SampleCounter`` (16 bits), unwrapped: the first IMU sample frame seen
  keeps its value, every later one is taken within half the counter's range of the latest;
  a frame without a SampleCounter (IMU_STATUS) belongs to the latest sample;
- ``t_s = (k - k_first + 1) dt``: zero one sample period before the first IMU sample frame
  seen. For an IMU powered on after the gateway started (SampleCounter from 1), that is the
  IMU's own time base and the windows fall on the same samples as in an in-process run;
- each frame goes through the faults in their order as a one-frame ``apply([frame], t_s, k)``
  as soon as it arrives (no frame waits for the rest of its sample); the kinds that act once
  per sample (``PER_SAMPLE``: flood, error frames) are called once a sample, ``apply([], t_s,
  k)``, when its last imu_sample message has arrived (or the next sample began), and what they
  add goes through the faults after them;
- frames that arrive before the first IMU sample frame pass untouched;
- a fault with a :class:`~bench.gateway.plan.Trigger` is held (window start at infinity) until
  its trigger fires; its window then starts ``after_s + start_s`` after the trigger's sample.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

import dbc
from dbc import wire
from bench.faults import Fault
from bench.gateway.plan import Trigger

if TYPE_CHECKING:  # frames are python-can's; this module only reads them
    import can

__all__ = ["LiveFaults", "TriggerWatch"]

_SC_MODULUS = 1 << 16
_HALF = _SC_MODULUS // 2


class TriggerWatch:
    """Watches the frames of both directions for one trigger; remembers the sample it fired at."""

    def __init__(self, trigger: Trigger, contract: dbc.Contract):
        self.trigger = trigger
        self.key = (trigger.frame_id, trigger.is_extended_id)
        self._checker = contract.checker()  # decode() only: the CRC checked, no counter state
        self.fired = False
        self.fired_k: int | None = None  # the IMU sample it names (None: before any IMU sample)
        self.fired_wall_s: float | None = None

    def on_frame(self, frame: can.Message, live: "LiveFaults", wall_s: float) -> None:
        if self.fired or frame.is_error_frame or frame.is_remote_frame:
            return
        signals = self._checker.decode(frame)
        if signals is None or self.trigger.signal not in signals:
            return
        if not math.isclose(float(signals[self.trigger.signal]), self.trigger.value, rel_tol=0.0, abs_tol=1e-9):
            return
        k = live.latest_k
        if self.trigger.has_sample_counter and k is not None and dbc.SAMPLE_COUNTER in signals:
            k = live.nearest_k(int(signals[dbc.SAMPLE_COUNTER]), k)
        self.fired_k, self.fired_wall_s = k, wall_s
        self.fired = True  # last: the IMU side reads fired first, then fired_k

    def record(self, live: "LiveFaults") -> dict:
        t = None if not self.fired else (0.0 if self.fired_k is None else live.t_of(self.fired_k))
        return {**self.trigger.describe(), "fired": self.fired, "fired_k": self.fired_k,
                "fired_t_s": None if t is None else round(t, 9)}


class LiveFaults:
    """Bound faults applied to live IMU frames (see the module docstring); one thread calls :meth:`process`."""

    def __init__(self, faults: Sequence[Fault], contract: dbc.Contract, rate_hz: float,
                 triggers: Sequence[Trigger | None] | None = None):
        self.contract = contract
        self.faults = list(faults)
        self.rate_hz = float(rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        encoder = contract.encoder()  # the kinds re-encode with a forced counter; its own counters are not used
        for f in self.faults:
            f.bind_parts(contract, encoder, self.rate_hz)
        self._per_sample = [bool(getattr(f, "PER_SAMPLE", False)) for f in self.faults]
        self._frame_faults = [f for f, ps in zip(self.faults, self._per_sample) if not ps]
        triggers = list(triggers) if triggers is not None else [None] * len(self.faults)
        self.watches: list[TriggerWatch] = []
        self._held: list[tuple[Fault, TriggerWatch, float]] = []  # (fault, its watch, start_s from the origin)
        by_trigger: dict[Trigger, TriggerWatch] = {}
        self.fault_watch: list[TriggerWatch | None] = []
        for f, t in zip(self.faults, triggers):
            if t is None:
                self.fault_watch.append(None)
                continue
            w = by_trigger.get(t)
            if w is None:
                w = by_trigger[t] = TriggerWatch(t, contract)
                self.watches.append(w)
            self.fault_watch.append(w)
            self._held.append((f, w, f.start_s))
            f.start_s = math.inf
        self._watch_keys = {w.key: [x for x in self.watches if x.key == w.key] for w in self.watches}
        sample = contract.streams.get("imu_sample", ())
        self._sc: dict[tuple[int, bool], tuple[str, object]] = {}
        for n in sample:
            spec = contract.spec(n)
            self._sc[(spec.frame_id, bool(spec.is_extended_id))] = (n, wire.signal_of(spec, dbc.SAMPLE_COUNTER))
        self._n_sample = len(sample)
        self.k_first: int | None = None
        self.latest_k: int | None = None
        self._open_k: int | None = None
        self._seen: set[str] = set()
        self._closed = True
        self.frames_in = 0
        self.frames_out = 0

    # ------------------------------------------------------------------ time base
    def nearest_k(self, sc: int, near: int) -> int:
        """The sample index with SampleCounter ``sc`` nearest to ``near`` (within half the range)."""
        d = (sc - near) % _SC_MODULUS
        return near + d if d < _HALF else near - (_SC_MODULUS - d)

    def t_of(self, k: int) -> float:
        return (k - (self.k_first if self.k_first is not None else k) + 1) * self.dt_s

    # ------------------------------------------------------------------ triggers
    def watch(self, frame: can.Message, wall_s: float) -> None:
        """A frame of either direction: fire the triggers it satisfies (cheap for every other frame)."""
        ws = self._watch_keys.get((frame.arbitration_id, bool(frame.is_extended_id)))
        if ws:
            for w in ws:
                w.on_frame(frame, self, wall_s)

    def _arm(self) -> None:
        still = []
        for f, w, start_s in self._held:
            if w.fired:
                origin_s = 0.0 if w.fired_k is None else self.t_of(w.fired_k)
                f.start_s = origin_s + w.trigger.after_s + start_s
            else:
                still.append((f, w, start_s))
        self._held = still

    # ------------------------------------------------------------------ frames
    def _chain(self, frames: list, t_s: float, k: int, start: int) -> list:
        for i in range(start, len(self.faults)):
            if not self._per_sample[i]:
                frames = self.faults[i].apply(frames, t_s, k)
        return frames

    def _close(self, k: int) -> list:
        """The sample k is complete: the once-a-sample kinds act, their frames through the later faults."""
        self._closed = True
        out: list = []
        t_s = self.t_of(k)
        for i, f in enumerate(self.faults):
            if self._per_sample[i]:
                out.extend(self._chain(f.apply([], t_s, k), t_s, k, i + 1))
        return out

    def process(self, frame: can.Message) -> list[can.Message]:
        """One frame from the IMU side -> the frames to send on the INS side, in order."""
        self.frames_in += 1
        if self._held:
            self._arm()
        entry = self._sc.get((frame.arbitration_id, bool(frame.is_extended_id)))
        out: list = []
        if entry is not None and not frame.is_error_frame and not frame.is_remote_frame \
                and len(frame.data) * 8 >= entry[1].start + entry[1].length:
            sc = wire.raw_value(entry[1], bytes(frame.data))  # read without the CRC: it may be the fault under test
            if self.latest_k is None:
                k = self.k_first = self.latest_k = sc
            else:
                k = self.nearest_k(sc, self.latest_k)
            if self._open_k is None or k > self._open_k:
                if self._open_k is not None and not self._closed and self._per_sample.count(True):
                    out.extend(self._close(self._open_k))
                self._open_k, self._seen, self._closed = k, set(), False
                self.latest_k = k
            if k == self._open_k:
                self._seen.add(entry[0])
        elif self.latest_k is None:
            self.frames_out += 1
            return [frame]
        else:
            k = self.latest_k
        out.extend(self._chain([frame], self.t_of(k), k, 0) if self._frame_faults else [frame])
        if not self._closed and len(self._seen) >= self._n_sample:
            if any(self._per_sample):
                out.extend(self._close(self._open_k))
            self._closed = True
        self.frames_out += len(out)
        return out

    # ------------------------------------------------------------------ records
    def records(self) -> list[dict]:
        """What each fault did (its touch records), with its trigger and the window it got."""
        out = []
        held = {id(f): s for f, _w, s in self._held}
        for f, w in zip(self.faults, self.fault_watch):
            if w is None:
                out.append(f.record())
                continue
            rec = f.record()
            from_origin = held.get(id(f))
            if from_origin is not None:  # never fired: the window never opened
                rec.update(start_s=from_origin, window_start_t_s=None)
            else:
                rec.update(window_start_t_s=round(f.start_s, 9),
                           start_s=round(f.start_s - w.trigger.after_s
                                         - (0.0 if w.fired_k is None else self.t_of(w.fired_k)), 9))
            rec["trigger"] = w.record(self)
            out.append(rec)
        return out
