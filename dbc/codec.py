"""The generic E2E codec: encode by name with counter and CRC filled; decode and check.

Signals are little-endian bit fields (the contract loader refuses anything else), so a frame
is one Python integer: encoding ORs each signal's raw value in at its start bit, decoding
shifts and masks. cantools remains the reference: tests assert that this codec produces the
same bytes as ``cantools`` for every message.

Fast paths (the bench checks every frame twice, in the DUT and in its monitor; the generated code is in
:mod:`dbc.compiled`): each message
gets a decoder and an encoder generated once from its signal table (straight-line Python, no
per-signal loop), a CRC unrolled over its payload bytes (P11: one position-table lookup per
byte; P05: ``binascii.crc_hqx``, the C implementation of the same CRC-16, verified against
:func:`dbc.crc.crc16_ccitt_false` at import), and one generated check per message that does
length, CRC, counter and decoding in one call (:meth:`Checker.check`; :meth:`Checker.check_raw`
leaves the decoding to the caller). :meth:`Checker.check_reference` is the step-by-step check
the generated ones must agree with. The generated encoder only takes values it can
encode exactly as the reference loop would; anything else (a missing signal, a value out of
range, a non-integer for an integer signal, NaN) goes to the reference loop, which raises the
precise :class:`~dbc.errors.EncodeError`. tests/bench/test_perf.py checks the fast paths
against the reference paths on random frames.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING, Mapping

import can

from dbc.compiled import Compiled, FrameData, decode_signals, gen_check, gen_extract  # noqa: F401 - decode_signals: the reference decoder
from dbc.errors import EncodeError

if TYPE_CHECKING:
    from dbc.contract import Contract, MessageSpec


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


class Encoder:
    """Encodes messages by name; keeps one E2E counter per message (the sender's state)."""

    def __init__(self, contract: Contract):
        self.contract = contract
        self._compiled = {s.name: Compiled(s) for s in contract.messages}
        self._counters = {name: 0 for name in self._compiled}
        self._streams: dict[str, tuple] = {}

    def reset(self, name: str | None = None) -> None:
        """Counters from zero, as after a sender restart (one message, or all)."""
        for n in ([name] if name else list(self._counters)):
            self._counters[n] = 0

    def peek_counter(self, name: str) -> int:
        return self._counters[name]

    def _raw(self, c: "Compiled", signals: Mapping[str, float], counter: int | None, advance: bool) -> int:
        """The payload with the E2E counter, CRC bits still zero."""
        raw = c.encode_raw(signals)
        if raw is None:
            raw = c.encode_reference(signals)  # raises the precise EncodeError
        name = c.name
        if counter is None:
            counter = self._counters[name]
        elif not 0 <= counter <= c.counter_mask:
            raise EncodeError(f"{name}.{c.spec.e2e.counter_signal}: counter {counter} out of range")
        if advance:
            self._counters[name] = (counter + 1) % c.modulus
        return raw | (counter & c.counter_mask) << c.counter_shift

    def _data(self, c: "Compiled", signals: Mapping[str, float], counter: int | None, advance: bool) -> FrameData:
        data = FrameData(self._raw(c, signals, counter, advance).to_bytes(c.length, "little"))
        crc = c.crc(data)  # the CRC bytes are still zero: the CRC skips them
        cb = c.crc_byte
        data[cb] = crc & 0xFF
        if c.crc_len == 2:
            data[cb + 1] = crc >> 8
        return data

    def encode_bytes(self, name: str, signals: Mapping[str, float], counter: int | None = None,
                     advance: bool = True) -> bytes:
        c = self._compiled.get(name)
        if c is None:
            raise EncodeError(f"no message named {name!r} in {self.contract.path.name}")
        raw = self._raw(c, signals, counter, advance)
        n = c.length
        return (raw | c.crc(raw.to_bytes(n, "little")) << c.crc_shift).to_bytes(n, "little")

    def encode(self, name: str, signals: Mapping[str, float], *, timestamp: float = 0.0,
               counter: int | None = None, advance: bool = True, channel=None) -> can.Message:
        """A frame with the counter (this message's next, or ``counter``) and the CRC filled in."""
        c = self._compiled.get(name)
        if c is None:
            raise EncodeError(f"no message named {name!r} in {self.contract.path.name}")
        spec = c.spec
        return can.Message(timestamp=timestamp, arbitration_id=spec.frame_id, is_extended_id=spec.is_extended_id,
                           data=self._data(c, signals, counter, advance), is_fd=spec.is_fd,
                           bitrate_switch=spec.bitrate_switch, channel=channel, check=False)

    def encode_stream(self, stream: str, signals: Mapping[str, float], *, timestamp: float = 0.0,
                      channel=None) -> list[can.Message]:
        """One frame per message of the stream, each taking its signals from ``signals``."""
        out = []
        data_of = self._data
        for c in self._stream_compiled(stream):
            spec = c.spec
            out.append(can.Message(timestamp=timestamp, arbitration_id=spec.frame_id,
                                   is_extended_id=spec.is_extended_id, data=data_of(c, signals, None, True),
                                   is_fd=spec.is_fd, bitrate_switch=spec.bitrate_switch, channel=channel,
                                   check=False))
        return out

    def _stream_compiled(self, stream: str) -> tuple:
        try:
            return self._streams[stream]
        except KeyError:
            pass
        names = self.contract.streams[stream]  # KeyError for an unknown stream, as before
        t = self._streams[stream] = tuple(self._compiled[n] for n in names)
        return t


_OK, _OK_SOME_LOST, _INITIAL, _REPEATED, _WRONG_SEQUENCE, _BAD_CRC, _WRONG_LENGTH, _UNKNOWN_ID, _ERROR_FRAME, \
    _REMOTE_FRAME = (Status.OK, Status.OK_SOME_LOST, Status.INITIAL, Status.REPEATED, Status.WRONG_SEQUENCE,
                     Status.BAD_CRC, Status.WRONG_LENGTH, Status.UNKNOWN_ID, Status.ERROR_FRAME, Status.REMOTE_FRAME)
_ERROR_RAW = (_ERROR_FRAME, None, None, None, 0)
_UNKNOWN_RAW = (_UNKNOWN_ID, None, None, None, 0)


class Checker:
    """Checks received frames: CRC, length, counter continuity per message (the receiver's state).

    A bad frame (bad CRC, wrong length) updates nothing. REPEATED keeps the last counter;
    WRONG_SEQUENCE resynchronises on the received counter, so the next frame is judged against it.
    """

    def __init__(self, contract: Contract):
        self.contract = contract
        compiled = [Compiled(s) for s in contract.messages]
        self._by_id = {(c.spec.frame_id, c.spec.is_extended_id): c for c in compiled}
        self._std = {c.spec.frame_id: c for c in compiled if not c.spec.is_extended_id}
        self._ext = {c.spec.frame_id: c for c in compiled if c.spec.is_extended_id}
        self._by_name = {c.name: c for c in compiled}
        self._last: dict[str, int] = {}  # never rebound: the generated checks hold it
        st = {s.name: s for s in Status}
        self._std_fn = {i: gen_check(c, st, Check, self._last, False) for i, c in self._std.items()}
        self._ext_fn = {i: gen_check(c, st, Check, self._last, False) for i, c in self._ext.items()}
        self._std_raw = {i: gen_check(c, st, Check, self._last, True) for i, c in self._std.items()}
        self._ext_raw = {i: gen_check(c, st, Check, self._last, True) for i, c in self._ext.items()}

    def reset(self, name: str | None = None) -> None:
        if name is None:
            self._last.clear()
        else:
            self._last.pop(name, None)

    def check(self, frame: can.Message) -> Check:
        """The frame's status (and signals, counter, frames lost): :meth:`check_reference`'s result,
        by the message's generated check (:func:`dbc.compiled.gen_check`)."""
        if frame.is_error_frame:
            return Check(_ERROR_FRAME)
        f = (self._ext_fn if frame.is_extended_id else self._std_fn).get(frame.arbitration_id)
        if f is None:
            return Check(_UNKNOWN_ID)
        return f(frame)

    def check_raw(self, frame: can.Message) -> tuple:
        """:meth:`check` without building the result: ``(status, compiled, raw, counter, lost)``.

        ``compiled`` is the message's :class:`~dbc.compiled.Compiled` (None for error frames and
        unknown IDs), ``raw`` the payload as an int when the CRC and length were good (else None;
        ``compiled.decode(raw)`` gives the signals), ``counter`` the E2E counter then. The counter
        state is the same as :meth:`check`'s: the two may be mixed on one checker.
        """
        if frame.is_error_frame:
            return _ERROR_RAW
        f = (self._ext_raw if frame.is_extended_id else self._std_raw).get(frame.arbitration_id)
        if f is None:
            return _UNKNOWN_RAW
        return f(frame)

    def raw_checks(self) -> tuple[dict, dict]:
        """The generated checks behind :meth:`check_raw`, by frame ID: (standard IDs, extended IDs).

        For a receiver that dispatches itself: ``f = raw_checks()[frame.is_extended_id].get(id)``
        after testing ``frame.is_error_frame``; ``f(frame)`` is :meth:`check_raw`'s result.
        """
        return self._std_raw, self._ext_raw

    def compiled(self, name: str) -> Compiled:
        """The fast-path tables of one message (KeyError for a name not in the contract)."""
        return self._by_name[name]

    def extractor(self, name: str, signals: tuple[str, ...]):
        """``raw -> (value, ...)`` of the given payload signals of message ``name`` (as ``decode`` gives them)."""
        return gen_extract(self._by_name[name], tuple(signals))

    def check_reference(self, frame: can.Message) -> Check:
        """The straightforward check, step by step (what the generated checks must give)."""
        if frame.is_error_frame:
            return Check(_ERROR_FRAME)
        c = (self._ext if frame.is_extended_id else self._std).get(frame.arbitration_id)
        if c is None:
            return Check(_UNKNOWN_ID)
        spec = c.spec
        if frame.is_remote_frame:
            return Check(_REMOTE_FRAME, spec)
        data = frame.data
        if data is None or len(data) != c.length or bool(frame.is_fd) is not c.is_fd:
            return Check(_WRONG_LENGTH, spec)
        raw = int.from_bytes(data, "little")
        if c.crc_reference(data) != (raw >> c.crc_shift) & c.crc_mask:
            return Check(_BAD_CRC, spec)
        counter = (raw >> c.counter_shift) & c.counter_mask
        signals = decode_signals(c, raw)
        if counter >= c.modulus:
            return Check(_WRONG_SEQUENCE, spec, signals, counter)
        name = c.name
        last_by_name = self._last
        last = last_by_name.get(name)
        last_by_name[name] = counter
        if last is None:
            return Check(_INITIAL, spec, signals, counter)
        delta = (counter - last) % c.modulus
        if delta == 1:
            return Check(_OK, spec, signals, counter)
        if delta == 0:
            return Check(_REPEATED, spec, signals, counter)
        if delta <= spec.e2e.max_delta_counter:
            return Check(_OK_SOME_LOST, spec, signals, counter, lost=delta - 1)
        return Check(_WRONG_SEQUENCE, spec, signals, counter, lost=delta - 1)

    def decode(self, frame: can.Message) -> dict | None:
        """Signals of a frame with a good CRC and length, without touching the counter state."""
        c = (self._ext if frame.is_extended_id else self._std).get(frame.arbitration_id)
        if c is None or frame.is_error_frame or frame.is_remote_frame or len(frame.data) != c.length:
            return None
        data = frame.data
        raw = int.from_bytes(data, "little")
        if c.crc(data) != (raw >> c.crc_shift) & c.crc_mask:
            return None
        return c.decode(raw)


