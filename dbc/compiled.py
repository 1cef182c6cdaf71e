"""The fast path of the codec: per-message code generated once from the signal table.

Each message gets a decoder and an encoder generated as straight-line Python (no per-signal
loop) and a CRC unrolled over its payload bytes (P11: one position-table lookup per byte, the
lookups independent of each other, as the CRC is linear; P05: ``binascii.crc_hqx``, the C
implementation of the same CRC-16); :func:`gen_check` folds length, CRC, counter and decoding of
one message into one function of the frame. The reference loops (:meth:`Compiled.encode_reference`,
:func:`decode_signals`, :meth:`Compiled.crc_reference`, :meth:`dbc.codec.Checker.check_reference`)
define what the generated code must give; :mod:`dbc.codec` uses both.
"""

from __future__ import annotations

import binascii
import functools
import math
from typing import TYPE_CHECKING, Mapping

from dbc.crc import J1850_TABLE, crc16_ccitt_false
from dbc.errors import EncodeError

if TYPE_CHECKING:
    from dbc.contract import MessageSpec

__all__ = ["Compiled", "FrameData", "decode_signals"]

# binascii.crc_hqx is CRC-16/CCITT (poly 0x1021, MSB first, no reflection, no xorout) in C; with
# init 0xFFFF it is CRC-16/CCITT-FALSE, the P05 CRC. Use it only if it agrees with dbc.crc.
_HQX_IS_CCITT_FALSE = all(
    binascii.crc_hqx(v, 0xFFFF) == crc16_ccitt_false(v) for v in (b"123456789", bytes(range(256)), b"\xff" * 33))
_POSITION_TABLES: list[tuple[int, ...]] = []


def _position_table(m: int) -> tuple[int, ...]:
    """``t[b]``: the CRC-8 (init 0) of byte b followed by m zero bytes, i.e. the table applied m + 1 times.

    The table-driven CRC is linear over GF(2) (``T[a ^ b] == T[a] ^ T[b]``), so the CRC of a body
    from a start value is ``T^n(start)`` xor the position tables of its bytes: one lookup per
    byte, with no dependency between the lookups.
    """
    t = J1850_TABLE
    while len(_POSITION_TABLES) <= m:
        prev = _POSITION_TABLES[-1] if _POSITION_TABLES else tuple(range(256))
        _POSITION_TABLES.append(tuple(t[v] for v in prev))
    return _POSITION_TABLES[m]


def _literal(v) -> str | None:
    """A Python literal for a DBC number that is safe to inline (int, or finite float); else None."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return repr(v)


@functools.cache
def _code(src: str, name: str):
    """The compiled source, once per process: ``compile`` is most of the cost of a new encoder or
    checker, and a code object is immutable (each ``exec`` makes new functions in its own namespace)."""
    return compile(src, f"<dbc.codec generated {name}>", "exec")


def _compile(src: str, name: str, namespace: dict):
    exec(_code(src, name), namespace)  # noqa: S102 - generated from the DBC's numbers
    return namespace[name]


def _crc_source(c: "Compiled") -> tuple[list[str], dict] | None:
    """Statements that set ``c`` to the payload CRC of ``d``, unrolled over the byte positions, and
    the names they use; None: the profile's own function must compute it."""
    body = c.body_idx
    if c.p11_pre is not None:
        z = c.p11_pre
        for _ in body:
            z = J1850_TABLE[z]  # the start value through the body's length of zero bytes
        n = len(body)
        terms = [str(z)] + [f"P{n - 1 - j}[d[{i}]]" for j, i in enumerate(body)]
        return ["c = " + " ^ ".join(terms)], {f"P{m}": _position_table(m) for m in range(n)}
    if c.profile_name == "P05" and _HQX_IS_CCITT_FALSE:
        did = bytes((c.data_id & 0xFF, (c.data_id >> 8) & 0xFF))
        cb, n = c.crc_byte, c.crc_len
        inner = f"h(d[{cb + n}:], h(d[:{cb}], 0xFFFF))" if cb else f"h(d[{n}:], 0xFFFF)"
        return [f"c = h(DID, {inner})"], {"h": binascii.crc_hqx, "DID": did}
    return None


def _gen_crc(c: "Compiled"):
    """The payload CRC of one message, unrolled over its byte positions; None: use the profile's."""
    src = _crc_source(c)
    if src is None:
        return None
    lines, ns = src
    head = "def crc(d" + "".join(f", {k}={k}" for k in ns) + "):"
    return _compile("\n    ".join([head, *lines, "return c"]) + "\n", "crc", dict(ns))


def _field_expr(start, mask, signed, length, scale, offset, is_int) -> str | None:
    """The decoding expression of one field of ``raw`` (the reference loop's arithmetic, in order)."""
    x = f"((raw >> {start}) & {mask})" if start else f"(raw & {mask})"
    if signed:
        h = 1 << (length - 1)
        x = f"(({x} ^ {h}) - {h})"  # two's complement sign extension
    if not is_int:
        s, o = _literal(scale), _literal(offset)
        if s is None or o is None:
            return None
        x = f"{x} * {s} + {o}"
    return x


def _decode_display(fields) -> str | None:
    """``{signal: expression of raw, ...}`` as one dict display; None if a number cannot be inlined."""
    items = []
    for (sname, start, mask, signed, length, scale, offset, is_int, *_rest) in fields:
        x = _field_expr(start, mask, signed, length, scale, offset, is_int)
        if x is None:
            return None
        items.append(f"{sname!r}: {x}")
    return "{" + ", ".join(items) + "}"


def _gen_decoder(fields):
    """``raw -> {signal: value}`` as one dict display; None if a number cannot be inlined."""
    display = _decode_display(fields)
    if display is None:
        return None
    return _compile(f"def decode(raw):\n    return {display}\n", "decode", {})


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


class Compiled:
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


def decode_signals(c: Compiled, raw: int) -> dict:
    """The signals of a payload by the reference loop (the generated decoders' reference)."""
    out = {}
    for (sname, start, mask, signed, length, scale, offset, is_int, *_rest) in c.fields:
        v = (raw >> start) & mask
        if signed and v >> (length - 1):
            v -= 1 << length
        out[sname] = v if is_int else v * scale + offset
    return out


def gen_check(c: Compiled, status, check_cls, last: dict, raw_result: bool):
    """The whole receive check of one message as one generated function of the frame.

    ``status`` maps the names OK, OK_SOME_LOST, INITIAL, REPEATED, WRONG_SEQUENCE, BAD_CRC,
    WRONG_LENGTH and REMOTE_FRAME to :class:`dbc.codec.Status` members; ``last`` is the checker's
    counter state (message name -> last counter), shared by all its messages. The steps and their
    order are :meth:`dbc.codec.Checker.check_reference`'s, with the CRC unrolled, the signal table
    inlined and every constant of the message folded in. ``raw_result``: return ``(status,
    compiled, raw payload int or None, counter or None, lost)`` instead of a
    :class:`dbc.codec.Check` (the signals are then not decoded: ``compiled.decode(raw)``).
    """
    ns = {"L": last, "S": c.spec, "C": c, "K": check_cls, "fb": int.from_bytes, "NAME": c.name,
          "DEC": c.decode, "CRC": c.crc}
    ns.update({k: v for k, v in status.items()})
    crc = _crc_source(c)
    if crc is None:
        crc_lines = ["c = CRC(d)"]
    else:
        crc_lines, more = crc
        ns.update(more)
    display = _decode_display(c.fields)
    decode = display if display is not None else "DEC(raw)"

    def ret(st: str, signals: bool = False, lost: str = "0") -> str:
        if raw_result:
            return f"return ({st}, C, {'raw' if signals else 'None'}, {'counter' if signals else 'None'}, {lost})"
        if not signals:
            return f"return K({st}, S)"
        return f"return K({st}, S, sig, counter{'' if lost == '0' else ', ' + lost})"

    fd_bad = "not frame.is_fd" if c.is_fd else "frame.is_fd"
    crc_val = f"(raw >> {c.crc_shift}) & {c.crc_mask}" if c.crc_shift else f"raw & {c.crc_mask}"
    counter = f"(raw >> {c.counter_shift}) & {c.counter_mask}" if c.counter_shift else f"raw & {c.counter_mask}"
    mod = c.modulus
    body = [
        "if frame.is_remote_frame:", "    " + ret("REMOTE_FRAME"),
        "d = frame.data",
        f"if d is None or len(d) != {c.length} or {fd_bad}:", "    " + ret("WRONG_LENGTH"),
        "raw = fb(d, 'little')",
        *crc_lines,
        f"if c != {crc_val}:", "    " + ret("BAD_CRC"),
        f"counter = {counter}",
    ]
    if not raw_result:
        body.append(f"sig = {decode}")
    body += [
        f"if counter >= {mod}:", "    " + ret("WRONG_SEQUENCE", True),
        "last = L.get(NAME)",
        "L[NAME] = counter",
        "if last is None:", "    " + ret("INITIAL", True),
        f"delta = (counter - last) % {mod}",
        "if delta == 1:", "    " + ret("OK", True),
        "if delta == 0:", "    " + ret("REPEATED", True),
        f"if delta <= {int(c.spec.e2e.max_delta_counter)}:", "    " + ret("OK_SOME_LOST", True, "delta - 1"),
        ret("WRONG_SEQUENCE", True, "delta - 1"),
    ]
    head = "def check(frame" + "".join(f", {k}={k}" for k in ns) + "):"
    return _compile("\n    ".join([head, *body]) + "\n", "check", ns)


def gen_extract(c: Compiled, names: tuple[str, ...]):
    """``raw -> (value of each of names, ...)``: the decoder's arithmetic for just those signals."""
    by_name = {f[0]: f for f in c.fields}
    exprs = []
    for n in names:
        sname, start, mask, signed, length, scale, offset, is_int, *_rest = by_name[n]  # KeyError: not a payload signal
        x = _field_expr(start, mask, signed, length, scale, offset, is_int)
        if x is None:
            return lambda raw, _c=c, _n=names: tuple(decode_signals(_c, raw)[k] for k in _n)
        exprs.append(x)
    return _compile(f"def extract(raw):\n    return ({', '.join(exprs)},)\n", "extract", {})
