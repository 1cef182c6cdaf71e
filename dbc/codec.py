"""The generic E2E codec: encode by name with counter and CRC filled; decode and check.

Signals are little-endian bit fields (the contract loader refuses anything else), so a frame
is one Python integer: encoding ORs each signal's raw value in at its start bit, decoding
shifts and masks. cantools remains the reference: tests assert that this codec produces the
same bytes as ``cantools`` for every message.

Fast paths (the bench checks every frame twice, in the DUT and in its monitor): each message
gets a decoder and an encoder generated once from its signal table (straight-line Python, no
per-signal loop), and a CRC unrolled over its payload bytes (P11: two bytes per table lookup;
P05: ``binascii.crc_hqx``, the C implementation of the same CRC-16, verified against
:func:`dbc.crc.crc16_ccitt_false` at import). The generated encoder only takes values it can
encode exactly as the reference loop would; anything else (a missing signal, a value out of
range, a non-integer for an integer signal, NaN) goes to the reference loop, which raises the
precise :class:`~dbc.errors.EncodeError`. tests/bench/test_perf.py checks the fast paths
against the reference paths on random frames.
"""

from __future__ import annotations

import binascii
import enum
import math
from typing import Iterable, Mapping

import can

from dbc.contract import Contract, MessageSpec
from dbc.crc import J1850_TABLE, crc16_ccitt_false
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


# ------------------------------------------------------------------------------ fast paths
# binascii.crc_hqx is CRC-16/CCITT (poly 0x1021, MSB first, no reflection, no xorout) in C; with
# init 0xFFFF it is CRC-16/CCITT-FALSE, the P05 CRC. Use it only if it agrees with dbc.crc.
_HQX_IS_CCITT_FALSE = all(
    binascii.crc_hqx(v, 0xFFFF) == crc16_ccitt_false(v) for v in (b"123456789", bytes(range(256)), b"\xff" * 33))
_PAIR_TABLE: tuple[int, ...] | None = None


def _pair_table() -> tuple[int, ...]:
    """``t2[(x << 8) | b] == t[t[x] ^ b]``: two bytes of the table-driven CRC-8 per lookup."""
    global _PAIR_TABLE
    if _PAIR_TABLE is None:
        t = J1850_TABLE
        _PAIR_TABLE = tuple(t[t[x] ^ b] for x in range(256) for b in range(256))
    return _PAIR_TABLE


def _literal(v) -> str | None:
    """A Python literal for a DBC number that is safe to inline (int, or finite float); else None."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return repr(v)


def _compile(src: str, name: str, namespace: dict):
    exec(compile(src, f"<dbc.codec generated {name}>", "exec"), namespace)  # noqa: S102 - generated from the DBC's numbers
    return namespace[name]


def _gen_crc(c: "_Compiled"):
    """The payload CRC of one message, unrolled over its byte positions; None: use the profile's."""
    body = c.body_idx
    if c.p11_pre is not None:
        t = J1850_TABLE
        if not body:
            pre = c.p11_pre
            return lambda d: pre
        lines = ["def crc(d, T2=T2, T=T):"]
        state = str(c.p11_pre)
        for j in range(0, len(body) - 1, 2):
            lines.append(f"    c = T2[(({state} ^ d[{body[j]}]) << 8) | d[{body[j + 1]}]]")
            state = "c"
        if len(body) % 2:
            lines.append(f"    c = T[{state} ^ d[{body[-1]}]]")
        lines.append("    return c")
        return _compile("\n".join(lines) + "\n", "crc", {"T2": _pair_table(), "T": t})
    if c.profile_name == "P05" and _HQX_IS_CCITT_FALSE:
        did = bytes((c.data_id & 0xFF, (c.data_id >> 8) & 0xFF))
        cb, n = c.crc_byte, c.crc_len
        inner = f"h(d[{cb + n}:], h(d[:{cb}], 0xFFFF))" if cb else f"h(d[{n}:], 0xFFFF)"
        return _compile(f"def crc(d, h=h, DID=DID):\n    return h(DID, {inner})\n", "crc",
                        {"h": binascii.crc_hqx, "DID": did})
    return None


def _gen_decoder(fields):
    """``raw -> {signal: value}`` as one dict display; None if a number cannot be inlined."""
    items = []
    for (sname, start, mask, signed, length, scale, offset, is_int, *_rest) in fields:
        x = f"((raw >> {start}) & {mask})" if start else f"(raw & {mask})"
        if signed:
            h = 1 << (length - 1)
            x = f"(({x} ^ {h}) - {h})"  # two's complement sign extension
        if not is_int:
            s, o = _literal(scale), _literal(offset)
            if s is None or o is None:
                return None
            x = f"{x} * {s} + {o}"
        items.append(f"{sname!r}: {x}")
    return _compile("def decode(raw):\n    return {" + ", ".join(items) + "}\n", "decode", {})


def _gen_encoder(fields):
    """``signals -> raw payload int``, or None for anything the reference loop must judge (which
    then raises the precise error); None itself if a number cannot be inlined."""
    lines = ["def enc(signals, INF=INF):", "    try:"]
    terms = []
    for j, (sname, start, mask, signed, length, scale, offset, is_int, mn, mx, lo_raw, hi_raw) in enumerate(fields):
        lim = [_literal(v) for v in (mn, mx)]
        if (mn is not None and lim[0] is None) or (mx is not None and lim[1] is None):
            return None
        lines.append(f"        v = signals[{sname!r}]")
        if is_int:
            lines.append(f"        r{j} = int(v)")
            lines.append(f"        if r{j} != v or not {lo_raw} <= r{j} <= {hi_raw}:")
            lines.append("            return None")
        else:
            s, o = _literal(scale), _literal(offset)
            if s is None or o is None:
                return None
            lines.append("        if not -INF < v < INF:")
            lines.append("            return None")
            lines.append(f"        r{j} = round((v - {o}) / {s})")
            lines.append(f"        if not {lo_raw} <= r{j} <= {hi_raw}:")
            lines.append("            return None")
        if mn is not None:
            lines.append(f"        if not {lim[0]} <= v:")
            lines.append("            return None")
        if mx is not None:
            lines.append(f"        if not v <= {lim[1]}:")
            lines.append("            return None")
        terms.append(f"((r{j} & {mask}) << {start})" if signed else f"(r{j} << {start})")
    lines.append("    except (LookupError, TypeError, ValueError, ArithmeticError):")
    lines.append("        return None")
    lines.append("    return " + (" | ".join(terms) if terms else "0"))
    return _compile("\n".join(lines) + "\n", "enc", {"INF": math.inf})


class FrameData(bytearray):
    """The payload of the frames the encoder makes: a ``bytearray`` that deep-copies cheaply.

    python-can's virtual bus deep-copies every frame for every receiver, and ``copy.deepcopy``
    of a plain ``bytearray`` goes the slow generic way (``__reduce_ex__`` and reconstruction,
    about 2 us). This subclass copies itself directly (about 0.2 us): the copy is a new,
    independent buffer with the same bytes, exactly what a deep copy must be. It pickles as a
    plain ``bytearray``, so nothing that unpickles a frame needs this package.
    """

    __slots__ = ()

    def __deepcopy__(self, memo) -> "FrameData":
        return FrameData(self)

    def __reduce_ex__(self, protocol):
        return (bytearray, (bytes(self),))


class _Compiled:
    """Per-message tables and generated functions for the fast path."""

    __slots__ = ("spec", "name", "fields", "counter_shift", "counter_mask", "crc_shift", "crc_mask", "modulus",
                 "crc_byte", "crc_len", "data_id", "compute", "length", "is_fd", "payload", "p11_pre", "body_idx",
                 "profile_name", "crc", "decode", "encode_raw")

    def __init__(self, spec: MessageSpec):
        self.spec = spec
        self.name = spec.name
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
        self.profile_name = e.profile.name
        self.length = spec.length
        self.is_fd = bool(spec.is_fd)
        # the P11 CRC starts with the two Data ID bytes: precompute that prefix once
        self.body_idx = tuple(i for i in range(spec.length) if not self.crc_byte <= i < self.crc_byte + self.crc_len)
        self.p11_pre = None
        if e.profile.name == "P11":
            t = J1850_TABLE
            self.p11_pre = t[t[self.data_id & 0xFF] ^ ((self.data_id >> 8) & 0xFF)]
        self.crc = _gen_crc(self) or self.crc_reference
        dec = _gen_decoder(self.fields)
        self.decode = dec if dec is not None else (lambda raw, _c=self: decode_signals(_c, raw))
        self.encode_raw = _gen_encoder(self.fields) or (lambda signals: None)

    def crc_reference(self, data) -> int:
        """The CRC by the profile's definition (the fast path's reference)."""
        pre = self.p11_pre
        if pre is not None:
            t = J1850_TABLE
            c = pre
            for i in self.body_idx:
                c = t[c ^ data[i]]
            return c
        return self.compute(bytes(data[: self.crc_byte]) + bytes(data[self.crc_byte + self.crc_len:]), self.data_id)

    def crc_of(self, data) -> int:
        return self.crc(data)

    def encode_reference(self, signals: Mapping[str, float]) -> int:
        """The payload bits by the reference loop: raises :class:`EncodeError` naming the signal."""
        name = self.name
        raw = 0
        for (sname, start, mask, signed, length, scale, offset, is_int, mn, mx, lo_raw, hi_raw) in self.fields:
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
        return raw


class Encoder:
    """Encodes messages by name; keeps one E2E counter per message (the sender's state)."""

    def __init__(self, contract: Contract):
        self.contract = contract
        self._compiled = {s.name: _Compiled(s) for s in contract.messages}
        self._counters = {name: 0 for name in self._compiled}
        self._streams: dict[str, tuple] = {}

    def reset(self, name: str | None = None) -> None:
        """Counters from zero, as after a sender restart (one message, or all)."""
        for n in ([name] if name else list(self._counters)):
            self._counters[n] = 0

    def peek_counter(self, name: str) -> int:
        return self._counters[name]

    def _raw(self, c: "_Compiled", signals: Mapping[str, float], counter: int | None, advance: bool) -> int:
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

    def _data(self, c: "_Compiled", signals: Mapping[str, float], counter: int | None, advance: bool) -> FrameData:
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


def decode_signals(c: _Compiled, raw: int) -> dict:
    """The signals of a payload by the reference loop (the generated decoders' reference)."""
    out = {}
    for (sname, start, mask, signed, length, scale, offset, is_int, *_rest) in c.fields:
        v = (raw >> start) & mask
        if signed and v >> (length - 1):
            v -= 1 << length
        out[sname] = v if is_int else v * scale + offset
    return out


_OK, _OK_SOME_LOST, _INITIAL, _REPEATED, _WRONG_SEQUENCE, _BAD_CRC, _WRONG_LENGTH, _UNKNOWN_ID, _ERROR_FRAME, \
    _REMOTE_FRAME = (Status.OK, Status.OK_SOME_LOST, Status.INITIAL, Status.REPEATED, Status.WRONG_SEQUENCE,
                     Status.BAD_CRC, Status.WRONG_LENGTH, Status.UNKNOWN_ID, Status.ERROR_FRAME, Status.REMOTE_FRAME)


class Checker:
    """Checks received frames: CRC, length, counter continuity per message (the receiver's state).

    A bad frame (bad CRC, wrong length) updates nothing. REPEATED keeps the last counter;
    WRONG_SEQUENCE resynchronises on the received counter, so the next frame is judged against it.
    """

    def __init__(self, contract: Contract):
        self.contract = contract
        compiled = [_Compiled(s) for s in contract.messages]
        self._by_id = {(c.spec.frame_id, c.spec.is_extended_id): c for c in compiled}
        self._std = {c.spec.frame_id: c for c in compiled if not c.spec.is_extended_id}
        self._ext = {c.spec.frame_id: c for c in compiled if c.spec.is_extended_id}
        self._last: dict[str, int] = {}

    def reset(self, name: str | None = None) -> None:
        if name is None:
            self._last.clear()
        else:
            self._last.pop(name, None)

    def check(self, frame: can.Message) -> Check:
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
        if c.crc(data) != (raw >> c.crc_shift) & c.crc_mask:
            return Check(_BAD_CRC, spec)
        counter = (raw >> c.counter_shift) & c.counter_mask
        signals = c.decode(raw)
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


def frames_of(contract: Contract, frames: Iterable[can.Message]):
    """Pairs (frame, spec or None) for a frame stream: which contract message each frame is."""
    by_id = {(s.frame_id, s.is_extended_id): s for s in contract.messages}
    for f in frames:
        yield f, by_id.get((f.arbitration_id, bool(f.is_extended_id)))
