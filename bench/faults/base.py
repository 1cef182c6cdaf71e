"""The fault base class: the hook protocol, the time window, target matching and touch records.

Each fault object implements the emulator's fault hook: ``bind(transmitter)`` once (it gets the
contract, the sender's encoder and the rate), then ``apply(frames, t_s, k)`` for the frames of
every IMU sample (the status frame included when due), returning the frames to send. Faults act
on the wire only; the physics never knows. Times are compared on the IMU time base ``t_s = k dt``
of the sample being sent, so a fault does the same thing in a lock-step run and in a paced one:
a frame held back (``delay``, ``jitter``, ``reorder``) is released with a later sample and
restamped with that sample's time, i.e. in whole sample periods.

Every fault keeps a record of what it did: the frames it touched (sample k, its time t_s, the
frame ID and message, the action), capped at :data:`MAX_TOUCH_RECORDS` entries per fault with the
total count kept (``bench.faults.parse.fault_records`` gives them for the run's manifest).
Wire bits are read and rewritten through :mod:`dbc.wire` only.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import can
import numpy as np

import dbc
from dbc import wire
from bench.errors import ScenarioError, did_you_mean

__all__ = ["Fault", "IMU_STREAMS", "MAX_TOUCH_RECORDS", "Param", "PerFrame", "T_EPS", "copy_frame", "target_messages"]

MAX_TOUCH_RECORDS = 1000
"""Touched-frame entries kept per fault in the manifest (the total is always counted)."""
T_EPS = 1e-9  # s: sample times k dt compared with a scenario's start/end times
IMU_STREAMS = ("imu_sample", "imu_status")

@dataclass(frozen=True)
class Param:
    """One parameter of a fault kind: its type, range, default and meaning."""

    type: str  # "float", "int", "str", "bool", "id"
    default: Any = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple[str, ...] | None = None
    doc: str = ""

    def check(self, where: str, value: Any) -> Any:
        t = self.type
        if t in ("float", "int", "id"):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ScenarioError(f"{where} must be a number, got {value!r}")
            if t in ("int", "id") and (not isinstance(value, int) and not float(value).is_integer()):
                raise ScenarioError(f"{where} must be an integer, got {value!r}")
            if isinstance(value, float) and not math.isfinite(value):
                raise ScenarioError(f"{where} must be finite, got {value!r}")
            v = int(value) if t in ("int", "id") else float(value)
            lo, hi = (0, 0x1FFFFFFF) if t == "id" else (self.lo, self.hi)
            if (lo is not None and (v <= lo if self.lo_open else v < lo)) or (hi is not None and v > hi):
                if lo is not None and hi is not None:
                    rng = f"in {'(' if self.lo_open else '['}{lo:g}, {hi:g}]"
                elif lo is not None:
                    rng = f"{'>' if self.lo_open else '>='} {lo:g}"
                else:
                    rng = f"<= {hi:g}"
                raise ScenarioError(f"{where} must be {rng}, got {value!r}")
            return v
        if t == "bool":
            if not isinstance(value, bool):
                raise ScenarioError(f"{where} must be true or false, got {value!r}")
            return value
        if not isinstance(value, str):
            raise ScenarioError(f"{where} must be a string, got {value!r}")
        if self.choices is not None and value not in self.choices:
            raise ScenarioError(f"{where} must be one of {', '.join(map(repr, self.choices))}, got {value!r}"
                                + did_you_mean(value, self.choices))
        return value



class Fault(abc.ABC):
    """Base of every fault kind: window, target matching, touch records. See the module docstring."""

    KIND: ClassVar[str] = ""
    PARAMS: ClassVar[dict[str, Param]] = {}
    DEFAULT_TARGET: ClassVar[str] = "imu_sample"
    TARGETS_ALLOWED: ClassVar[bool] = True  # False: the fault has no target (flood, error frames)
    DURATION: ClassVar[str] = "optional"  # "optional", "required", "forbidden"
    COUNT: ClassVar[str] = "optional"
    COUNT_DOC: ClassVar[str] = "target frames touched"
    PER_SAMPLE: ClassVar[bool] = False  # True: acts once per sample, whatever the frames (a live gateway calls it so)

    def __init__(self, index: int, target: str, start_s: float, duration_s: float | None, count: int | None,
                 params: Mapping[str, Any], rng: np.random.Generator | None = None):
        self.index = index
        self.target = target
        self.start_s = float(start_s)
        self.duration_s = duration_s
        self.count = count
        self.params = dict(params)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.touched_total = 0
        self.touched: list[dict] = []
        self.contract: dbc.Contract | None = None
        self.encoder = None
        self.rate_hz: float | None = None
        self._ids: frozenset | None = None
        self._by_id: dict = {}
        self._sigs: dict = {}

    # ---------------------------------------------------------------- hook protocol
    def bind(self, transmitter) -> None:
        """Called once by the emulator's transmitter: the contract, the sender's encoder, the rate."""
        self.bind_parts(transmitter.contract, transmitter.encoder, float(transmitter.config.rate_hz))

    def bind_parts(self, contract: dbc.Contract, encoder, rate_hz: float) -> None:
        self.contract = contract
        self.encoder = encoder
        self.rate_hz = rate_hz
        self._by_id = {(s.frame_id, s.is_extended_id): s for s in contract.messages}
        self._sigs = {s.name: {g.name: g for g in s.signals} for s in contract.messages}
        names = target_messages(contract, self.target) if self.TARGETS_ALLOWED else ()
        self._ids = None if self.target == "all" else frozenset(
            (contract.spec(n).frame_id, contract.spec(n).is_extended_id) for n in names)
        self._bound()

    def _bound(self) -> None:
        """Kind-specific set-up once the contract is known."""

    def apply(self, frames: list[can.Message], t_s: float, k: int) -> list[can.Message]:
        if t_s + T_EPS < self.start_s:
            return frames
        return self._apply(frames, t_s, k)

    @abc.abstractmethod
    def _apply(self, frames: list[can.Message], t_s: float, k: int) -> list[can.Message]:
        """The kind's effect on the frames of one sample at or after ``start_s``."""

    # ---------------------------------------------------------------- helpers for kinds
    @property
    def end_s(self) -> float:
        return math.inf if self.duration_s is None else self.start_s + self.duration_s

    def in_window(self, t_s: float) -> bool:
        """The sample at t_s is in the fault's time window and the count is not used up."""
        return (self.start_s <= t_s + T_EPS and t_s + T_EPS < self.end_s
                and (self.count is None or self.touched_total < self.count))

    def matches(self, frame: can.Message) -> bool:
        if frame.is_error_frame:
            return False
        return self._ids is None or (frame.arbitration_id, bool(frame.is_extended_id)) in self._ids

    def spec_of(self, frame: can.Message) -> dbc.MessageSpec | None:
        return self._by_id.get((frame.arbitration_id, bool(frame.is_extended_id)))

    def touch(self, t_s: float, k: int, frame: can.Message | None, action: str, n: int = 1) -> None:
        self.touched_total += n
        if len(self.touched) < MAX_TOUCH_RECORDS:
            spec = self.spec_of(frame) if frame is not None else None
            self.touched.append({
                "t_s": round(float(t_s), 9), "k": int(k),
                "frame_id": None if frame is None or frame.is_error_frame else f"0x{frame.arbitration_id:X}",
                "message": spec.name if spec is not None else None,
                "action": action,
            })

    @staticmethod
    def counter_of(spec: dbc.MessageSpec, frame: can.Message) -> int:
        """The frame's E2E counter (dbc.wire; the CRC not consulted)."""
        return wire.e2e_counter(spec, bytes(frame.data))

    @staticmethod
    def payload_of(spec: dbc.MessageSpec, frame: can.Message) -> dict:
        """The frame's payload signals, physical values (dbc.wire; the CRC not consulted)."""
        return wire.decode_payload(spec, bytes(frame.data))

    def reencode(self, spec: dbc.MessageSpec, frame: can.Message, signals: Mapping[str, float], counter: int) -> can.Message:
        """The frame re-encoded with ``signals`` and a forced E2E counter (CRC recomputed); the
        sender's own counter is not advanced."""
        return self.encoder.encode(spec.name, signals, timestamp=frame.timestamp, counter=counter, advance=False,
                                   channel=frame.channel)

    def describe(self) -> dict:
        return {"index": self.index, "kind": self.KIND, "target": self.target, "start_s": self.start_s,
                "duration_s": self.duration_s, "count": self.count, "parameters": dict(self.params)}

    def record(self) -> dict:
        return {**self.describe(), "frames_touched": self.touched_total, "touched": list(self.touched),
                "touched_truncated": self.touched_total > len(self.touched) and len(self.touched) >= MAX_TOUCH_RECORDS,
                **self._extra_record()}

    def _extra_record(self) -> dict:
        return {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(#{self.index} {self.KIND} {self.target} at {self.start_s:g} s)"


def copy_frame(frame: can.Message, **changes) -> can.Message:
    kw = dict(timestamp=frame.timestamp, arbitration_id=frame.arbitration_id, is_extended_id=frame.is_extended_id,
              is_remote_frame=frame.is_remote_frame, is_error_frame=frame.is_error_frame, channel=frame.channel,
              data=bytes(frame.data), is_fd=frame.is_fd, bitrate_switch=frame.bitrate_switch,
              error_state_indicator=frame.error_state_indicator)
    kw.update(changes)
    if "data" in changes and "dlc" not in changes:
        kw["dlc"] = len(kw["data"])
    return can.Message(check=False, **kw)


class PerFrame(Fault):
    """A kind that acts on target frames one at a time.

    In the window, each frame that matches the target, while the count is not used up (and, with
    ``NEEDS_SPEC``, only a frame the contract knows), goes to :meth:`_frame`, which returns the
    frames to send in its place and the action recorded for it, or None to send it untouched.
    Every other frame is sent as it is, in its place."""

    NEEDS_SPEC: ClassVar[bool] = True  # False: unknown-ID frames (e.g. a flood's) are targets too with "all"

    def _apply(self, frames, t_s, k):
        if not self.in_window(t_s):
            return frames
        out = []
        for f in frames:
            spec = self.spec_of(f)
            if not self.matches(f) or (self.count is not None and self.touched_total >= self.count) \
                    or (self.NEEDS_SPEC and spec is None):
                out.append(f)
                continue
            done = self._frame(f, spec, t_s, k)
            if done is None:
                out.append(f)
                continue
            sent, action = done
            out.extend(sent)
            self.touch(t_s, k, f, action)
        return out

    @abc.abstractmethod
    def _frame(self, f: can.Message, spec: dbc.MessageSpec | None, t_s: float, k: int
               ) -> tuple[list[can.Message], str] | None:
        """(frames sent instead of target frame ``f``, action recorded), or None: ``f`` sent untouched."""


def target_messages(contract: dbc.Contract, target: str) -> tuple[str, ...]:
    """The IMU-side messages a target names: "all", a stream, or a message."""
    if target == "all":
        return tuple(n for s in IMU_STREAMS if s in contract.streams for n in contract.streams[s])
    if target in contract.streams:
        return contract.streams[target]
    return (contract.spec(target).name,)

