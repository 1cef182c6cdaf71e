"""The Linux kernel's CAN gateway (``can-gw``, can-utils ``cangw``): rules for the kinds it can do.

A ``cangw`` rule routes the frames a CAN filter selects from one SocketCAN interface to another,
inside the kernel (no copy to user space, no Python), and may modify them on the way: at most one
each of ``AND``, ``OR``, ``XOR``, ``SET`` on the ID, the length and the 8 data bytes (applied in
that order, the same constant to every frame of the rule), then a checksum: ``-x`` an XOR of
data bytes, ``-c from:to:result:init:xorout:table`` a table-driven CRC-8 over data bytes, with an
optional profile byte added at the end. It has no time window (a rule acts from ``cangw -A`` to
``cangw -D``), no counter, no state and no randomness.

So the kernel covers a fault only when it is one constant change to every frame of a message for
as long as the rule is installed (``start_s = 0``, no ``duration_s``, no ``count``, no trigger):

| kind | kernel rule |
|---|---|
| (no faults) | one route each way |
| ``drop`` (rate 1) | the route leaves the target IDs out (filters covering every other ID) |
| ``duplicate`` | ``copies`` extra routes for the target IDs |
| ``corrupt`` with ``bit`` | ``-m XOR:D`` of that bit; the CRC left stale |
| ``corrupt_valid_crc`` with ``value`` | ``-m AND:D`` + ``-m OR:D`` set the signal, ``-c`` re-signs (P11) |
| ``wrong_data_id`` | ``-c`` re-signs with the other Data ID (P11) |
| ``wrong_dlc`` | ``-m SET:L`` (shorter only: a classical frame has 8 bytes) |
| ``wrong_id`` | ``-m SET:I`` (``mode = "copy"``: the original routed too) |

Re-signing works for the classic layout's E2E P11: CRC-8 SAE J1850 over the Data ID's two bytes
and then the payload without the CRC byte. The kernel's CRC runs over data bytes only, from an
initial value, so the rule's initial value is the CRC state after the Data ID's two bytes (the
same table, ``crc = table[crc ^ byte]``): the kernel then computes exactly the P11 CRC
(tests/bench/test_gateway_kernel.py runs the kernel's algorithm against dbc.e2e; the printed rules
were also run in the user-mode Linux guest, Linux 6.1: the frames on the far channel checked as
intended). ``cangw`` takes ``-c`` only with a modification, so a re-signing rule alone carries an
``AND`` with all ones, which changes nothing. The FD layout's
P05 is a CRC-16, which the kernel cannot compute: FD rules (``-X``) are routes only.
Every other kind needs state (counters, held frames, random draws, a time base): the python
gateway is the general path, and ``--kernel`` refuses them with the reason.
"""

from __future__ import annotations

from typing import Iterable

import dbc
from dbc.crc import J1850_TABLE
from bench.errors import InputError

__all__ = ["COVERED", "kernel_rules", "p11_init", "route_filters"]

COVERED = ("drop", "duplicate", "corrupt", "corrupt_valid_crc", "wrong_data_id", "wrong_dlc", "wrong_id")
_WHY = {
    "stall": "a stall has a duration; a kernel rule has no time window (remove the route by hand instead)",
    "reorder": "holding a frame back needs a queue; a kernel rule forwards each frame at once",
    "delay": "holding a frame back needs a queue; a kernel rule forwards each frame at once",
    "jitter": "random hold times need a queue and a generator; a kernel rule has neither",
    "freeze_counter": "the frozen value is the first frame's counter: state a kernel rule does not keep",
    "jump_counter": "adding to the counter modulo its range is arithmetic; a kernel rule only ANDs, ORs, XORs, SETs",
    "flood": "a flood adds frames the IMU never sent; a kernel rule only routes frames it receives",
    "error_frames": "error frames are added frames; a kernel rule only routes frames it receives",
    "restart": "a restart rewrites counters and counts from a moment on: state and arithmetic",
}
_STD_ONLY = 0x80000000  # CAN_EFF_FLAG in a filter's mask with it clear in the ID: standard frames only
_EXACT_STD, _EXACT_EXT = 0xC00007FF, 0xDFFFFFFF  # EFF + RTR + the ID bits: one data frame ID


def p11_init(data_id: int) -> int:
    """The CRC-8 J1850 state after the Data ID's low and high byte from 0: the kernel rule's initial value."""
    c = 0
    for b in (data_id & 0xFF, (data_id >> 8) & 0xFF):
        c = J1850_TABLE[c ^ b]
    return c


def _exact(frame_id: int, ext: bool) -> str:
    return f"{frame_id | 0x80000000:08X}:{_EXACT_EXT:08X}" if ext else f"{frame_id:03X}:{_EXACT_STD:X}"


def route_filters(excluded: Iterable[tuple[int, bool]]) -> list[str | None]:
    """Filters whose routes together carry every frame except the ``excluded`` data frame IDs
    (aligned blocks of standard IDs, and all extended frames); ``[None]`` (no filter) when none."""
    ex = sorted({i for i, e in excluded if not e})
    ex_ext = sorted({i for i, e in excluded if e})
    if ex_ext:
        raise InputError("--kernel: dropping an extended-ID message needs a route per block of 2**29 IDs; "
                         "use the python gateway")
    if not ex:
        return [None]
    out: list[str | None] = []

    def cover(lo: int, size: int) -> None:
        inside = [i for i in ex if lo <= i < lo + size]
        if not inside:
            out.append(f"{lo:03X}:{_STD_ONLY | (0x7FF & ~(size - 1)):08X}")
        elif size > 1:
            cover(lo, size // 2)
            cover(lo + size // 2, size // 2)

    cover(0, 0x800)
    out.append("80000000:80000000")  # every extended frame
    return out


def _data(v: int) -> str:
    return v.to_bytes(8, "little").hex().upper()


def _crc_args(spec, data_id: int) -> list[str]:
    e = spec.e2e
    if e is None or e.profile.name != "P11" or e.crc_byte != 0 or spec.length != 8:
        raise InputError(f"--kernel: {spec.name} is not protected by P11 with its CRC in byte 0; the kernel's "
                         "CRC-8 cannot re-sign it")
    table = "".join(f"{b:02X}" for b in J1850_TABLE)
    return ["-c", f"1:{spec.length - 1}:0:{p11_init(data_id):02X}:00:{table}"]


def _refuse(f, why: str) -> InputError:
    return InputError(f"--kernel: faults[{f.index}] ({f.KIND}): {why}")


def _fault_rules(f, contract: dbc.Contract, head: list[str]) -> tuple[list[list[str]], set, list[str]]:
    """(the rules of one fault, the IDs its rules take over from the plain route, comment lines)."""
    from bench.faults.base import target_messages

    p = f.params
    specs = [contract.spec(n) for n in target_messages(contract, f.target)]
    ids = {(s.frame_id, bool(s.is_extended_id)) for s in specs}
    rules: list[list[str]] = []
    note = [f"# faults[{f.index}] {f.KIND} on {f.target}"]
    if f.KIND == "drop":
        if p["rate"] < 1.0:
            raise _refuse(f, "a drop rate below 1 is a random draw per frame; a kernel rule has no generator")
        return [], ids, note
    if f.KIND == "duplicate":
        for s in specs:
            rules += [head + ["-f", _exact(s.frame_id, s.is_extended_id)]] * int(p["copies"])
        return rules, set(), note
    if contract.is_fd:
        raise _refuse(f, "the FD layout's frames are 64-byte CAN FD with a CRC-16 (P05); kernel rules for it are "
                         "routes only")
    for s in specs:
        filt = ["-f", _exact(s.frame_id, s.is_extended_id)]
        if f.KIND == "corrupt":
            if p.get("bit") is None:
                raise _refuse(f, "random bits per frame; give bit = N for a fixed flip")
            rules.append(head + filt + ["-m", f"XOR:D:000.0.{_data(1 << p['bit'])}"])
        elif f.KIND == "corrupt_valid_crc":
            if p.get("value") is None:
                raise _refuse(f, "an offset is arithmetic on the frame's value; give value = V for a fixed value")
            sig = next(g for g in s.signals if g.name == p["signal"])
            raw = dbc.wire.raw_from_physical(sig, p["value"])
            field = sig.mask << sig.start
            rules.append(head + filt + ["-m", f"AND:D:000.0.{_data(~field & (2 ** 64 - 1))}",
                                        "-m", f"OR:D:000.0.{_data((raw & sig.mask) << sig.start)}"]
                         + _crc_args(s, s.e2e.data_id))
        elif f.KIND == "wrong_data_id":  # cangw takes -c only with a modification: AND with all ones changes nothing
            did = p.get("data_id")
            rules.append(head + filt + ["-m", f"AND:D:000.0.{_data(2 ** 64 - 1)}"]
                         + _crc_args(s, s.e2e.data_id ^ 1 if did is None else did))
        elif f.KIND == "wrong_dlc":
            n = p.get("length_bytes")
            n = s.length - 1 if n is None else n
            if n > s.length:
                raise _refuse(f, "a longer frame needs bytes the IMU never sent")
            rules.append(head + filt + ["-m", f"SET:L:000.{n:X}.{_data(0)}"])
        elif f.KIND == "wrong_id":
            if p.get("as_message") is not None:
                t = contract.spec(p["as_message"])
                new, ext = t.frame_id, bool(t.is_extended_id)
            else:
                new, ext = p["as_id"], p["as_id"] > 0x7FF
            ident = f"{new | 0x80000000:08X}" if ext else f"{new:03X}"
            rules.append(head + filt + ["-m", f"SET:I:{ident}.0.{_data(0)}"])
            if p["mode"] == "copy":
                rules.append(head + filt)
    return rules, ids, note


def kernel_rules(plan, contract: dbc.Contract, imu, ins) -> list[str]:
    """The ``cangw`` command lines (with ``#`` comments) for the plan, or :class:`InputError` naming
    the fault the kernel cannot do and why."""
    for spec, flag in ((imu, "--from-interface"), (ins, "--to-interface")):
        if spec.interface != "socketcan":
            raise InputError(f"{flag} {spec.interface}: the kernel's gateway routes between SocketCAN interfaces only")
    fd = ["-X"] if contract.is_fd else []
    to_ins = ["cangw", "-A", "-s", str(imu.channel), "-d", str(ins.channel), "-e", *fd]
    to_imu = ["cangw", "-A", "-s", str(ins.channel), "-d", str(imu.channel), "-e", *fd]
    lines = [f"# imu-bench gateway --kernel: {imu.channel} (IMU) <-> {ins.channel} (INS), layout {contract.layout}",
             "# add as root (modprobe can-gw); remove each again with the same line and -D instead of -A"]
    rules: list[list[str]] = []
    taken: dict[tuple[int, bool], int] = {}
    for f, trig in zip(plan.faults, plan.triggers):
        if f.KIND not in COVERED:
            raise _refuse(f, _WHY.get(f.KIND, "not a kind the kernel can do"))
        if trig is not None:
            raise _refuse(f, "a trigger is read off the bus by the python gateway; a kernel rule has none")
        if f.start_s > 0 or f.duration_s is not None or f.count is not None:
            raise _refuse(f, "a kernel rule has no time window: it acts from cangw -A to cangw -D "
                             "(give start_s = 0 and no duration_s or count, and add or remove the rule yourself)")
        r, out_ids, note = _fault_rules(f, contract, to_ins)
        for i in sorted(out_ids):
            if i in taken:
                raise _refuse(f, f"faults[{taken[i]}] already changes ID 0x{i[0]:X}: one kernel rule per message")
            taken[i] = f.index
        lines += note
        rules += r
    routes = route_filters(taken)
    plain = [to_ins + (["-f", flt] if flt is not None else []) for flt in routes]
    lines += ["# IMU -> INS: every frame but the ones a fault rule above takes over"] if taken else ["# IMU -> INS"]
    out = lines + [" ".join(r) for r in plain] + ["# the fault rules"] * bool(rules) + [" ".join(r) for r in rules]
    return out + ["# INS -> IMU: untouched", " ".join(to_imu)]
