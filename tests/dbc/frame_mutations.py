"""Frame streams with every kind of damage a receiver must judge, for the fast-path equivalence tests.

``mutate(frames, rng, contract)`` returns one sample's frames changed by one damage drawn from
``rng`` (or unchanged): dropped, duplicated, swapped, a bit flipped (payload or CRC byte), the
length changed, the FD flag flipped, sent as a remote or an error frame, under an unknown or an
extended ID, re-encoded with a counter that jumps, repeats or is out of the profile's range, or
re-encoded (good CRC) with a payload signal changed: in place ("value") or as a second copy with
the next counter ("conflict": two different frames for one message of one sample).
Nothing here knows what the receiver should conclude: the tests compare two receivers.
"""

from __future__ import annotations

import random

import can

import dbc

KINDS = ("none", "drop", "duplicate", "swap", "bitflip", "crcflip", "shorter", "longer", "fdflag", "remote",
         "error", "unknown_id", "extended", "counter_jump", "counter_repeat", "counter_range", "garbage",
         "conflict", "value")


def _copy(f: can.Message, **kw) -> can.Message:
    d = dict(timestamp=f.timestamp, arbitration_id=f.arbitration_id, is_extended_id=f.is_extended_id,
             data=bytearray(f.data), is_fd=f.is_fd, bitrate_switch=f.bitrate_switch, is_remote_frame=f.is_remote_frame,
             is_error_frame=f.is_error_frame, dlc=len(f.data), check=False)
    d.update(kw)
    return can.Message(**d)


def _set_counter(contract: dbc.Contract, f: can.Message, counter: int, flip_bit: int | None = None) -> can.Message:
    """The frame with its E2E counter field replaced (and payload bit ``flip_bit`` flipped) and the
    CRC recomputed (a sender with a bad counter, or with other values)."""
    spec = next(m for m in contract.messages if m.frame_id == f.arbitration_id and m.is_extended_id == f.is_extended_id)
    cs = next(s for s in spec.signals if s.name == spec.e2e.counter_signal)
    raw = int.from_bytes(f.data, "little")
    raw = (raw & ~(cs.mask << cs.start)) | ((counter & cs.mask) << cs.start)
    if flip_bit is not None:
        raw ^= 1 << flip_bit
    data = bytearray(raw.to_bytes(len(f.data), "little"))
    crc = spec.e2e.crc(data)
    n = spec.e2e.profile.crc_bits // 8
    data[spec.e2e.crc_byte:spec.e2e.crc_byte + n] = crc.to_bytes(n, "little")
    return _copy(f, data=data)


def mutate(frames: list, rng: random.Random, contract: dbc.Contract, p_damage: float = 0.3) -> list:
    if not frames or rng.random() >= p_damage:
        return list(frames)
    kind = rng.choice(KINDS[1:])
    out = list(frames)
    i = rng.randrange(len(out))
    f = out[i]
    if kind == "drop":
        del out[i]
    elif kind == "duplicate":
        out.insert(i, _copy(f))
    elif kind == "swap" and len(out) > 1:
        j = rng.randrange(len(out))
        out[i], out[j] = out[j], out[i]
    elif kind in ("bitflip", "crcflip", "garbage"):
        data = bytearray(f.data)
        if kind == "garbage":
            data = bytearray(rng.randrange(256) for _ in data)
        else:
            pos = 0 if kind == "crcflip" else rng.randrange(len(data))
            data[pos] ^= 1 << rng.randrange(8)
        out[i] = _copy(f, data=data)
    elif kind == "shorter":
        out[i] = _copy(f, data=bytearray(f.data[:-1]))
    elif kind == "longer":
        out[i] = _copy(f, data=bytearray(f.data) + b"\0")
    elif kind == "fdflag":
        out[i] = _copy(f, is_fd=not f.is_fd)
    elif kind == "remote":
        out[i] = _copy(f, is_remote_frame=True, data=bytearray())
    elif kind == "error":
        out.insert(i, _copy(f, is_error_frame=True, data=bytearray()))
    elif kind == "unknown_id":
        out[i] = _copy(f, arbitration_id=0x7AB)
    elif kind == "extended":
        out[i] = _copy(f, is_extended_id=True)
    elif kind in ("conflict", "value"):
        spec = next(m for m in contract.messages if m.frame_id == f.arbitration_id)
        cs = next(s for s in spec.signals if s.name == spec.e2e.counter_signal)
        sig = rng.choice([s for s in spec.signals if s.name in spec.payload_signals and s.name != "SampleCounter"])
        now = (int.from_bytes(f.data, "little") >> cs.start) & cs.mask
        bit = sig.start + rng.randrange(sig.length)
        if kind == "value":
            out[i] = _set_counter(contract, f, now, bit)
        else:
            out.insert(i + 1, _set_counter(contract, f, (now + 1) % spec.e2e.profile.counter_modulus, bit))
    elif kind.startswith("counter"):
        spec = next(m for m in contract.messages if m.frame_id == f.arbitration_id)
        cs = next(s for s in spec.signals if s.name == spec.e2e.counter_signal)
        now = (int.from_bytes(f.data, "little") >> cs.start) & cs.mask
        modulus = spec.e2e.profile.counter_modulus
        c = {"counter_jump": (now + rng.randrange(2, 6)) % modulus, "counter_repeat": (now - 1) % modulus,
             "counter_range": cs.mask if cs.mask >= modulus else now}[kind]
        out[i] = _set_counter(contract, f, c)
    return out
