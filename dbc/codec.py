"""The generic E2E codec: encode by name with counter and CRC filled; decode and check.

Signals are little-endian bit fields (the contract loader refuses anything else), so a frame
is one Python integer: encoding ORs each signal's raw value in at its start bit, decoding
shifts and masks. cantools remains the reference: tests assert that this codec produces the
same bytes as ``cantools`` for every message.
"""

from __future__ import annotations

import enum
import math
from typing import Iterable, Mapping

import can

from dbc.contract import Contract, MessageSpec
from dbc.crc import J1850_TABLE
from dbc.errors import EncodeError


class Status(enum.IntEnum):
    """Result of checking one received frame (AUTOSAR E2E check status plus frame-level causes)."""

    OK = 0  # counter +1, CRC good
    OK_SOME_LOST = 1  # counter jumped by 2..max_delta_counter: frames lost within tolerance
    INITIAL = 2  # first frame of this message seen (or after a resynchronisation)
    REPEATED = 3  # counter unchanged: duplicate or frozen sender
    WRONG_SEQUENCE = 4  # counter jumped beyond tolerance, went backwards, or out of range
    BAD_CRC = 5  # CRC mismatch: corruption, wrong Data ID, masquerade
    WRONG_LENGTH = 6  # DLC / data length differs from the DBC, or FD flag mismatch
    UNKNOWN_ID = 7  # ID not in the contract
    ERROR_FRAME = 8  # an error frame: never decoded
    REMOTE_FRAME = 9  # a remote frame: carries no data


USABLE = frozenset({Status.OK, Status.OK_SOME_LOST, Status.INITIAL})


class Check:
    """What a receiver learns from one frame. ``signals`` is set only when the CRC is good."""

    __slots__ = ("status", "spec", "signals", "counter", "lost")

    def __init__(self, status: Status, spec: MessageSpec | None = None, signals: dict | None = None,
                 counter: int | None = None, lost: int = 0):
        self.status = status
        self.spec = spec
        self.signals = signals
        self.counter = counter
        self.lost = lost

    @property
    def usable(self) -> bool:
        return self.status in USABLE

    @property
    def name(self) -> str | None:
        return self.spec.name if self.spec is not None else None

    @property
    def stream(self) -> str | None:
        return self.spec.stream if self.spec is not None else None

    def __repr__(self) -> str:
        return f"Check({self.status.name}, {self.name}, counter={self.counter}, lost={self.lost})"


class _Compiled:
    """Per-message tables for the fast path."""

    __slots__ = ("spec", "fields", "counter_shift", "counter_mask", "crc_shift", "crc_mask", "modulus",
                 "crc_byte", "crc_len", "data_id", "compute", "length", "payload", "p11_pre", "body_idx")

    def __init__(self, spec: MessageSpec):
        self.spec = spec
        e = spec.e2e
        self.fields = []
        for s in spec.signals:
            if s.name in (e.counter_signal, e.crc_signal):
                continue
            lo_raw = -(1 << (s.length - 1)) if s.signed else 0
            hi_raw = (1 << (s.length - 1)) - 1 if s.signed else (1 << s.length) - 1
            self.fields.append((s.name, s.start, s.mask, s.signed, s.length, s.scale, s.offset, s.is_integer,
                                s.minimum, s.maximum, lo_raw, hi_raw))
        self.payload = tuple(f[0] for f in self.fields)
        cs = next(s for s in spec.signals if s.name == e.counter_signal)
        self.counter_shift, self.counter_mask = cs.start, cs.mask
        self.crc_byte = e.crc_byte
        self.crc_len = e.profile.crc_bits // 8
        self.crc_shift, self.crc_mask = e.crc_byte * 8, (1 << e.profile.crc_bits) - 1
        self.modulus = e.profile.counter_modulus
        self.data_id = e.data_id
        self.compute = e.profile.compute
        self.length = spec.length
        # the P11 CRC starts with the two Data ID bytes: precompute that prefix once
        self.body_idx = tuple(i for i in range(spec.length) if not self.crc_byte <= i < self.crc_byte + self.crc_len)
        self.p11_pre = None
        if e.profile.name == "P11":
            t = J1850_TABLE
            self.p11_pre = t[t[self.data_id & 0xFF] ^ ((self.data_id >> 8) & 0xFF)]

    def crc_of(self, data) -> int:
        pre = self.p11_pre
        if pre is not None:
            t = J1850_TABLE
            c = pre
            for i in self.body_idx:
                c = t[c ^ data[i]]
            return c
        return self.compute(bytes(data[: self.crc_byte]) + bytes(data[self.crc_byte + self.crc_len:]), self.data_id)


class Encoder:
    """Encodes messages by name; keeps one E2E counter per message (the sender's state)."""

    def __init__(self, contract: Contract):
        self.contract = contract
        self._compiled = {s.name: _Compiled(s) for s in contract.messages}
        self._counters = {name: 0 for name in self._compiled}

    def reset(self, name: str | None = None) -> None:
        """Counters from zero, as after a sender restart (one message, or all)."""
        for n in ([name] if name else list(self._counters)):
            self._counters[n] = 0

    def peek_counter(self, name: str) -> int:
        return self._counters[name]

    def encode_bytes(self, name: str, signals: Mapping[str, float], counter: int | None = None,
                     advance: bool = True) -> bytes:
        try:
            c = self._compiled[name]
        except KeyError:
            raise EncodeError(f"no message named {name!r} in {self.contract.path.name}") from None
        raw = 0
        for (sname, start, mask, signed, length, scale, offset, is_int, mn, mx, lo_raw, hi_raw) in c.fields:
            try:
                v = signals[sname]
            except KeyError:
                raise EncodeError(f"{name}.{sname}: missing signal value") from None
            if is_int:
                r = int(v)
                if r != v:
                    raise EncodeError(f"{name}.{sname}: integer signal got non-integer value {v!r}")
            else:
                if v != v or v in (math.inf, -math.inf):
                    raise EncodeError(f"{name}.{sname}: value must be finite, got {v!r}")
                r = round((v - offset) / scale)
            if (mn is not None and v < mn) or (mx is not None and v > mx) or r < lo_raw or r > hi_raw:
                raise EncodeError(f"{name}.{sname}: value {v!r} out of range [{mn}, {mx}]")
            raw |= (r & mask) << start
        if counter is None:
            counter = self._counters[name]
        elif not 0 <= counter <= c.counter_mask:
            raise EncodeError(f"{name}.{c.spec.e2e.counter_signal}: counter {counter} out of range")
        if advance:
            self._counters[name] = (counter + 1) % c.modulus
        raw |= (counter & c.counter_mask) << c.counter_shift
        raw |= c.crc_of(raw.to_bytes(c.length, "little")) << c.crc_shift
        return raw.to_bytes(c.length, "little")

    def encode(self, name: str, signals: Mapping[str, float], *, timestamp: float = 0.0,
               counter: int | None = None, advance: bool = True, channel=None) -> can.Message:
        """A frame with the counter (this message's next, or ``counter``) and the CRC filled in."""
        data = self.encode_bytes(name, signals, counter, advance)
        spec = self._compiled[name].spec
        return can.Message(timestamp=timestamp, arbitration_id=spec.frame_id, is_extended_id=spec.is_extended_id,
                           data=data, is_fd=spec.is_fd, bitrate_switch=spec.bitrate_switch, channel=channel,
                           check=False)

    def encode_stream(self, stream: str, signals: Mapping[str, float], *, timestamp: float = 0.0,
                      channel=None) -> list[can.Message]:
        """One frame per message of the stream, each taking its signals from ``signals``."""
        return [self.encode(n, signals, timestamp=timestamp, channel=channel) for n in self.contract.streams[stream]]


def decode_signals(c: _Compiled, raw: int) -> dict:
    out = {}
    for (sname, start, mask, signed, length, scale, offset, is_int, *_rest) in c.fields:
        v = (raw >> start) & mask
        if signed and v >> (length - 1):
            v -= 1 << length
        out[sname] = v if is_int else v * scale + offset
    return out


class Checker:
    """Checks received frames: CRC, length, counter continuity per message (the receiver's state).

    A bad frame (bad CRC, wrong length) updates nothing. REPEATED keeps the last counter;
    WRONG_SEQUENCE resynchronises on the received counter, so the next frame is judged against it.
    """

    def __init__(self, contract: Contract):
        self.contract = contract
        self._by_id = {(s.frame_id, s.is_extended_id): _Compiled(s) for s in contract.messages}
        self._last: dict[str, int] = {}

    def reset(self, name: str | None = None) -> None:
        if name is None:
            self._last.clear()
        else:
            self._last.pop(name, None)

    def check(self, frame: can.Message) -> Check:
        if frame.is_error_frame:
            return Check(Status.ERROR_FRAME)
        c = self._by_id.get((frame.arbitration_id, bool(frame.is_extended_id)))
        if c is None:
            return Check(Status.UNKNOWN_ID)
        spec = c.spec
        if frame.is_remote_frame:
            return Check(Status.REMOTE_FRAME, spec)
        data = frame.data
        if data is None or len(data) != c.length or bool(frame.is_fd) != spec.is_fd:
            return Check(Status.WRONG_LENGTH, spec)
        raw = int.from_bytes(data, "little")
        if c.crc_of(data) != (raw >> c.crc_shift) & c.crc_mask:
            return Check(Status.BAD_CRC, spec)
        counter = (raw >> c.counter_shift) & c.counter_mask
        signals = decode_signals(c, raw)
        name = spec.name
        if counter >= c.modulus:
            return Check(Status.WRONG_SEQUENCE, spec, signals, counter)
        last = self._last.get(name)
        self._last[name] = counter
        if last is None:
            return Check(Status.INITIAL, spec, signals, counter)
        delta = (counter - last) % c.modulus
        if delta == 1:
            return Check(Status.OK, spec, signals, counter)
        if delta == 0:
            return Check(Status.REPEATED, spec, signals, counter)
        if delta <= spec.e2e.max_delta_counter:
            return Check(Status.OK_SOME_LOST, spec, signals, counter, lost=delta - 1)
        return Check(Status.WRONG_SEQUENCE, spec, signals, counter, lost=delta - 1)

    def decode(self, frame: can.Message) -> dict | None:
        """Signals of a frame with a good CRC and length, without touching the counter state."""
        c = self._by_id.get((frame.arbitration_id, bool(frame.is_extended_id)))
        if c is None or frame.is_error_frame or frame.is_remote_frame or len(frame.data) != c.length:
            return None
        data = frame.data
        raw = int.from_bytes(data, "little")
        if c.crc_of(data) != (raw >> c.crc_shift) & c.crc_mask:
            return None
        return decode_signals(c, raw)


def frames_of(contract: Contract, frames: Iterable[can.Message]):
    """Pairs (frame, spec or None) for a frame stream: which contract message each frame is."""
    by_id = {(s.frame_id, s.is_extended_id): s for s in contract.messages}
    for f in frames:
        yield f, by_id.get((f.arbitration_id, bool(f.is_extended_id)))
