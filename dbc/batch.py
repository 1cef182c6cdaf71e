"""Batch encoding: many rows of a stream's messages at once, byte for byte what :class:`dbc.Encoder` makes.

:class:`BatchEncoder` is a :class:`dbc.Encoder` (the same counters, the same per-frame methods)
that can also encode ``n`` rows of a stream in one go: each signal is a numpy column, the bit
fields are packed with vectorised shifts, the E2E counter runs on from the encoder's, and the CRC
is computed column-wise from the profiles' tables (P11's CRC-8, P05's CRC-16; another profile's
CRC row by row from its definition). The result is, for every message, an ``(n, length)`` array of
payload bytes equal to what ``encode_stream`` would have given row after row
(tests/dbc/test_batch.py compares them over random signals and their extremes, both layouts).

Exactness rules:

- a row the vectorised path cannot vouch for (a missing signal, a value out of range, a
  non-integer for an integer signal, NaN or infinity, a field wider than float64's 53 exact
  bits) ends the batch there: :attr:`RowBatch.n_ok` says how many leading rows are good, and the
  caller encodes from that row on with the per-frame methods (which raise the precise
  :class:`~dbc.errors.EncodeError`, or encode it);
- the counters are *planned*, not advanced, by :meth:`BatchEncoder.encode_rows`: the caller says
  how far it has consumed the batch (:attr:`BatchEncoder.position`), and every per-frame method
  that reads or changes the counters (``reset``, ``peek_counter``, ``encode`` / ``encode_bytes``
  without a forced counter or with ``advance``, ``encode_stream``) first settles them at that
  position and drops the plan (:attr:`BatchEncoder.planned` goes false): the caller then encodes
  the rest of its chunk frame by frame, from exactly the counters it would have had. A forced
  counter without ``advance`` (a fault re-encoding a frame) neither reads nor changes them.

Nothing here knows python-can; the caller makes the frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from dbc.codec import Encoder
from dbc.crc import J1850_TABLE, crc16_ccitt_false

if TYPE_CHECKING:
    from dbc.contract import Contract, MessageSpec

__all__ = ["BatchEncoder", "MessageRows", "RowBatch", "RowCheck", "check_rows", "field_values"]

_EXACT_BITS = 53  # a float64 holds every integer of up to 53 bits exactly
_T8 = np.array(J1850_TABLE, dtype=np.uint8)
# CRC-16/CCITT-FALSE's table from its definition (dbc.crc alone knows the polynomial): one zero
# byte after the state x << 8 leaves t[x]
_T16 = np.array([crc16_ccitt_false(b"\x00", x << 8) for x in range(256)], dtype=np.uint32)


@dataclass(frozen=True)
class MessageRows:
    """One message's rows: ``payload[i]`` is row i's frame data (counter and CRC filled)."""

    spec: "MessageSpec"
    payload: np.ndarray  # (n, spec.length) uint8


@dataclass(frozen=True)
class RowBatch:
    """A stream's rows: one :class:`MessageRows` per message of the stream, in stream order."""

    stream: str
    n: int
    n_ok: int  # the leading rows the vectorised path vouches for (n: all)
    messages: tuple[MessageRows, ...]


class _Field:
    """A payload signal's packing (the E2E counter and CRC are not payload)."""

    __slots__ = ("name", "start", "length", "mask", "signed", "scale", "offset", "is_int", "mn", "mx", "lo_raw",
                 "hi_raw", "bytes")

    def __init__(self, s):
        self.name, self.start, self.length, self.signed = s.name, s.start, s.length, s.signed
        self.mask = (1 << s.length) - 1
        self.scale, self.offset, self.is_int, self.mn, self.mx = s.scale, s.offset, s.is_integer, s.minimum, s.maximum
        self.lo_raw = -(1 << (s.length - 1)) if s.signed else 0
        self.hi_raw = (1 << (s.length - 1)) - 1 if s.signed else (1 << s.length) - 1
        self.bytes = _spans(s.start, s.length)


def _spans(start: int, length: int) -> tuple[tuple[int, int], ...]:
    """(byte index, shift) for each byte a little-endian field touches: byte b gets the field's
    bits shifted right by ``shift`` (negative: left)."""
    return tuple((b, 8 * b - start) for b in range(start // 8, (start + length - 1) // 8 + 1))


class _Plan:
    """How a message packs, and whether the vectorised path can do it exactly."""

    __slots__ = ("spec", "fields", "counter", "modulus", "crc_byte", "crc_len", "body_idx", "profile", "data_id",
                 "vectorisable")

    def __init__(self, spec: "MessageSpec"):
        e = spec.e2e
        self.spec = spec
        self.fields = tuple(_Field(s) for s in spec.signals if s.name not in (e.counter_signal, e.crc_signal))
        cs = next(s for s in spec.signals if s.name == e.counter_signal)
        self.counter = (cs.start, (1 << cs.length) - 1, _spans(cs.start, cs.length))
        self.modulus = e.profile.counter_modulus
        self.crc_byte, self.crc_len = e.crc_byte, e.profile.crc_bits // 8
        self.body_idx = tuple(i for i in range(spec.length) if not self.crc_byte <= i < self.crc_byte + self.crc_len)
        self.profile, self.data_id = e.profile.name, e.data_id
        self.vectorisable = all(f.length <= _EXACT_BITS and (f.start + f.length) <= 8 * spec.length
                                for f in self.fields)

    def crc(self, d: np.ndarray) -> np.ndarray:
        """The CRC of every row of ``d`` (the CRC bytes are skipped), by the profile's definition."""
        n = len(d)
        if self.profile == "P11":  # CRC-8 J1850 (init 0, no xorout) over the Data ID low, high, then the body
            c = np.full(n, _T8[_T8[self.data_id & 0xFF] ^ ((self.data_id >> 8) & 0xFF)], dtype=np.uint8)
            for i in self.body_idx:
                c = _T8[c ^ d[:, i]]
            return c.astype(np.uint32)
        if self.profile == "P05":  # CRC-16/CCITT-FALSE over the body, then the Data ID low, high
            c = np.full(n, 0xFFFF, dtype=np.uint32)
            did = (self.data_id & 0xFF, (self.data_id >> 8) & 0xFF)
            for i in self.body_idx:
                c = ((c << 8) & 0xFFFF) ^ _T16[(c >> 8) ^ d[:, i]]
            for b in did:
                c = ((c << 8) & 0xFFFF) ^ _T16[(c >> 8) ^ b]
            return c
        e = self.spec.e2e  # any other profile: row by row, from its definition
        return np.array([e.crc(bytes(row)) for row in d], dtype=np.uint32)


def _raw_column(f: _Field, v, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(raw values as uint64 masked to the field, rows the per-frame encoder would take) for one field."""
    v = np.asarray(v)
    if v.ndim == 0:
        v = np.broadcast_to(v, (n,))
    if v.dtype.kind == "b":
        v = v.astype(np.int64)
    if v.dtype.kind not in "iuf":
        raise TypeError  # not numbers: the per-frame path judges
    if v.dtype.kind in "iu":
        big = (v >= (1 << _EXACT_BITS)) | (v <= -(1 << _EXACT_BITS))
    else:
        big = None
    if f.is_int:
        if v.dtype.kind == "f":
            with np.errstate(invalid="ignore"):
                r = np.trunc(v)
                ok = np.isfinite(v) & (r == v)
                r = np.where(ok, r, 0.0)
        else:
            r = v
            ok = ~big
    else:
        with np.errstate(invalid="ignore", over="ignore"):
            vf = v.astype(np.float64)
            ok = np.isfinite(vf) if big is None else ~big  # a wide integer: compared exactly row by row
            r = np.rint((vf - f.offset) / f.scale)  # round half to even, as Python's round()
            ok &= np.isfinite(r)
            r = np.where(ok, r, 0.0)
    with np.errstate(invalid="ignore"):
        ok &= (r >= f.lo_raw) & (r <= f.hi_raw)
        if f.mn is not None:
            ok &= v >= f.mn
        if f.mx is not None:
            ok &= v <= f.mx
    if r.dtype.kind == "f":
        r = np.where(ok, r, 0.0).astype(np.int64)
    r = np.where(ok, r, 0)
    raw = r.astype(np.int64).astype(np.uint64) & np.uint64(f.mask)  # two's complement for the signed
    return raw, ok


def _put(d: np.ndarray, raw: np.ndarray, spans) -> None:
    for b, sh in spans:
        part = (raw >> np.uint64(sh)) if sh >= 0 else (raw << np.uint64(-sh))
        d[:, b] |= (part & np.uint64(0xFF)).astype(np.uint8)


class BatchEncoder(Encoder):
    """An :class:`dbc.Encoder` that also encodes rows in batches (see the module docstring)."""

    def __init__(self, contract: "Contract"):
        super().__init__(contract)
        self._plans: dict[str, _Plan] = {}
        self._planned: list | None = None  # [(name, start counter, used per position), ...] while planned
        self.position = 0  # rows of the planned batch the caller has consumed

    # ------------------------------------------------------------------ batches
    def _plan(self, name: str) -> _Plan:
        p = self._plans.get(name)
        if p is None:
            p = self._plans[name] = _Plan(self.contract.spec(name))
        return p

    def encode_rows(self, stream: str, columns: Mapping[str, object], n: int) -> RowBatch:
        """Rows ``0 .. n-1`` of ``stream`` (``columns``: signal name -> array of n values or a scalar).

        Row j's counter of message m is m's current counter plus j (mod the profile's modulus).
        Nothing is advanced: see :meth:`plan`. The counters must be settled (no plan in force).
        """
        if self._planned is not None:
            raise RuntimeError("encode_rows while a plan is in force: settle() first")
        msgs = []
        n_ok = n
        for name in self.contract.streams[stream]:
            p = self._plan(name)
            d = np.zeros((n, p.spec.length), dtype=np.uint8)
            ok = np.ones(n, dtype=bool)
            if not p.vectorisable:
                ok[:] = False
            else:
                for f in p.fields:
                    if f.name not in columns:
                        ok[:] = False
                        break
                    try:
                        raw, fok = _raw_column(f, columns[f.name], n)
                    except (TypeError, ValueError):
                        ok[:] = False
                        break
                    ok &= fok
                    _put(d, raw, f.bytes)
            c0 = self.peek_counter(name)
            cnt = (c0 + np.arange(n, dtype=np.int64)) % p.modulus
            _put(d, cnt.astype(np.uint64) & np.uint64(p.counter[1]), p.counter[2])
            crc = p.crc(d)
            cb = p.crc_byte
            d[:, cb] = (crc & 0xFF).astype(np.uint8)
            if p.crc_len == 2:
                d[:, cb + 1] = (crc >> 8).astype(np.uint8)
            if not ok.all():
                n_ok = min(n_ok, int(np.argmin(ok)))
            msgs.append(MessageRows(p.spec, d))
        return RowBatch(stream, n, n_ok, tuple(msgs))

    def plan(self, used: Mapping[str, Sequence[int]]) -> None:
        """Put a plan in force: message ``name``'s counter at position p is its current counter
        plus ``used[name][p]`` (the frames of it in the first p rows). ``position`` starts at 0."""
        self._planned = [(name, self.peek_counter(name), u, self._plan(name).modulus) for name, u in used.items()]
        self.position = 0

    @property
    def planned(self) -> bool:
        """A plan is in force (no per-frame method has settled it since)."""
        return self._planned is not None

    def settle(self) -> None:
        """The counters at ``position`` of the plan in force, which ends (nothing without a plan)."""
        planned = self._planned
        if planned is None:
            return
        self._planned = None
        p = self.position
        counters = self._counters  # dbc.codec.Encoder's own counter table
        for name, c0, used, mod in planned:
            counters[name] = (c0 + int(used[p])) % mod

    # ------------------------------------------------------------------ per-frame methods: settle first
    def reset(self, name: str | None = None) -> None:
        self.settle()
        super().reset(name)

    def peek_counter(self, name: str) -> int:
        if self._planned is not None:
            self.settle()
        return super().peek_counter(name)

    def encode_bytes(self, name, signals, counter=None, advance=True):
        if counter is None or advance:
            self.settle()
        return super().encode_bytes(name, signals, counter, advance)

    def encode(self, name, signals, *, timestamp=0.0, counter=None, advance=True, channel=None):
        if counter is None or advance:
            self.settle()
        return super().encode(name, signals, timestamp=timestamp, counter=counter, advance=advance, channel=channel)

    def encode_stream(self, stream, signals, *, timestamp=0.0, channel=None):
        self.settle()
        return super().encode_stream(stream, signals, timestamp=timestamp, channel=channel)


@dataclass(frozen=True)
class RowCheck:
    """What :class:`dbc.Checker` would have said of a message's well-formed frames, in order (the
    right ID, flags and length: anything else the checker judges without its counter state).

    ``crc_ok[i]``: row i's CRC is good (its signals would be decoded); the counts are of rows by
    status: ``bad_crc`` (BAD_CRC), ``counter_errors`` (REPEATED and WRONG_SEQUENCE, a counter out of
    range included), ``lost`` (the sum of the checks' ``lost``); ``last`` is the receiver's counter
    state after the rows (None: still none)."""

    crc_ok: np.ndarray
    counters: np.ndarray
    bad_crc: int
    counter_errors: int
    lost: int
    last: int | None


_PLANS: dict = {}


def _plan_of(spec: "MessageSpec") -> _Plan:
    p = _PLANS.get(id(spec))
    if p is None or p.spec is not spec:
        p = _PLANS[id(spec)] = _Plan(spec)
    return p


def field_values(spec: "MessageSpec", d: np.ndarray, name: str) -> np.ndarray:
    """Signal ``name``'s raw integer in every row of ``d`` (sign-extended if signed; the
    physical value of an integer signal, scale 1 and offset 0)."""
    s = next(x for x in spec.signals if x.name == name)
    raw = np.zeros(len(d), dtype=np.uint64)
    for b, sh in _spans(s.start, s.length):
        col = d[:, b].astype(np.uint64)
        raw |= (col << np.uint64(sh)) if sh >= 0 else (col >> np.uint64(-sh))
    raw &= np.uint64((1 << s.length) - 1)
    v = raw.astype(np.int64)
    if s.signed:
        h = 1 << (s.length - 1)
        v = (v ^ h) - h
    return v


def check_rows(spec: "MessageSpec", d: np.ndarray, last: int | None) -> RowCheck:
    """Check well-formed frames of one message as :meth:`dbc.Checker.check` does, one after
    another from the receiver's counter state ``last`` (see :class:`RowCheck`)."""
    p = _plan_of(spec)
    n = len(d)
    cb, cl = p.crc_byte, p.crc_len
    got = d[:, cb].astype(np.uint32)
    if cl == 2:
        got |= d[:, cb + 1].astype(np.uint32) << 8
    crc_ok = p.crc(d) == got
    counters = field_values(spec, d, spec.e2e.counter_signal)
    good = crc_ok & (counters < p.modulus)
    out_of_range = int(np.count_nonzero(crc_ok & ~good))  # WRONG_SEQUENCE, the state untouched
    g = counters[good]
    bad_crc = n - int(np.count_nonzero(crc_ok))
    if len(g) == 0:
        return RowCheck(crc_ok, counters, bad_crc, out_of_range, 0, last)
    if last is None:
        prev, g_judged = g[:-1], g[1:]  # the first is INITIAL
    else:
        prev, g_judged = np.concatenate(([last], g[:-1])), g
    delta = (g_judged - prev) % p.modulus
    max_delta = spec.e2e.max_delta_counter
    repeated = delta == 0
    beyond = (delta != 1) & ~repeated & (delta > max_delta)
    some_lost = (delta != 1) & ~repeated & ~beyond
    counter_errors = out_of_range + int(np.count_nonzero(repeated)) + int(np.count_nonzero(beyond))
    lost = int((delta[some_lost | beyond] - 1).sum())
    return RowCheck(crc_ok, counters, bad_crc, counter_errors, lost, int(g[-1]))
