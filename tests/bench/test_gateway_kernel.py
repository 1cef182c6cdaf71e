"""``imu-bench gateway --kernel``: the cangw rules, checked by running the kernel's own algorithms here.

The kernel (net/can/gw.c) applies a rule's modifications AND, OR, XOR, SET to the 8 data bytes,
then its CRC-8: ``crc = init; for i in from..to: crc = table[crc ^ data[i]]; data[result] = crc ^ xorout``.
:func:`_kernel` does exactly that to a frame from the rule's printed arguments, and the result
must be what dbc's independent checker accepts (or refuses) as the fault intends.
"""

from __future__ import annotations

import pytest

import dbc
from bench.cli.main import main
from bench.gateway.kernel import p11_init, route_filters
from tests.bench.gateway_harness import imu_frames

C = dbc.load("classic")


def _kernel(rule: str, data: bytes) -> bytes:
    a = rule.split()
    d = bytearray(data)
    mods = {a[i + 1].split(":")[0]: a[i + 1] for i in range(len(a)) if a[i] == "-m"}
    for op in ("AND", "OR", "XOR", "SET"):
        if op in mods:
            _, elems, val = mods[op].split(":")
            v = bytes.fromhex(val.split(".")[2])
            if "D" in elems:
                for i in range(8):
                    d[i] = {"AND": d[i] & v[i], "OR": d[i] | v[i], "XOR": d[i] ^ v[i], "SET": v[i]}[op]
    if "-c" in a:
        fr, to, res, init, xo, table = a[a.index("-c") + 1].split(":")
        t = bytes.fromhex(table)
        crc = int(init, 16)
        for i in range(int(fr), int(to) + 1):
            crc = t[crc ^ d[i]]
        d[int(res)] = crc ^ int(xo, 16)
    return bytes(d)


def _rules(tmp_path, capsys, toml: str) -> list[str]:
    p = tmp_path / "f.toml"
    p.write_text(toml)
    status = main(["gateway", "--from-interface", "socketcan", "--from", "vcan0", "--to-interface", "socketcan",
                   "--to", "vcan1", "--faults", str(p), "--kernel"])
    out = capsys.readouterr()
    assert status == 0, out.err
    return [ln for ln in out.out.splitlines() if ln.startswith("cangw")]


def test_the_p11_initial_value_makes_the_kernel_crc_the_e2e_crc():
    for f in imu_frames("classic", range(1, 4)):
        spec = C.spec_of(f.arbitration_id, False)
        table = "".join(f"{b:02X}" for b in dbc.crc.J1850_TABLE)
        rule = f"cangw -c 1:7:0:{p11_init(spec.e2e.data_id):02X}:00:{table}"
        assert _kernel(rule, bytes(f.data)) == bytes(f.data)  # re-signing a good frame changes nothing


def test_corrupt_valid_crc_rule_sets_the_signal_and_signs_it(tmp_path, capsys):
    rules = _rules(tmp_path, capsys, '[[faults]]\nkind = "corrupt_valid_crc"\ntarget = "IMU_GYRO_X"\n'
                                     'signal = "GyroCountX"\nvalue = 12345\nstart_s = 0.0\n')
    (rule,) = [r for r in rules if "-f 100:" in r]
    chk = C.checker()
    for f in imu_frames("classic", range(1, 6)):
        if f.arbitration_id == 0x100:
            f.data = bytearray(_kernel(rule, bytes(f.data)))
            c = chk.check(f)
            assert c.usable and c.signals["GyroCountX"] == 12345


def test_wrong_data_id_and_corrupt_bit_rules_are_refused_by_the_receiver(tmp_path, capsys):
    rules = _rules(tmp_path, capsys, '[[faults]]\nkind = "wrong_data_id"\ntarget = "IMU_GYRO_Y"\nstart_s = 0.0\n'
                                     '[[faults]]\nkind = "corrupt"\ntarget = "IMU_GYRO_Z"\nbit = 40\nstart_s = 0.0\n')
    by_id = {0x101: next(r for r in rules if "-f 101:C" in r), 0x102: next(r for r in rules if "-f 102:C" in r)}
    for f in imu_frames("classic", range(1, 3)):
        if f.arbitration_id in by_id:
            changed = _kernel(by_id[f.arbitration_id], bytes(f.data))
            assert changed != bytes(f.data)
            f.data = bytearray(changed)
            assert C.checker().check(f).status == dbc.Status.BAD_CRC


def test_the_plain_route_leaves_out_exactly_the_dropped_ids():
    def routed(frame_id: int, filters) -> int:
        n = 0
        for flt in filters:
            if flt is None:
                n += 1
                continue
            fid, mask = (int(x, 16) for x in flt.split(":"))
            n += (frame_id & mask) == (fid & mask)  # a standard data frame: EFF and RTR bits clear
        return n

    out = {0x100, 0x105, 0x7FF}
    filters = route_filters({(i, False) for i in out})
    assert all(routed(i, filters) == (0 if i in out else 1) for i in range(0x800))  # each other ID exactly once


@pytest.mark.parametrize("toml, words", [
    ('[[faults]]\nkind = "stall"\nstart_s = 0.0\nduration_s = 1.0\n', "time window"),
    ('[[faults]]\nkind = "freeze_counter"\nstart_s = 0.0\n', "state"),
    ('[[faults]]\nkind = "drop"\nstart_s = 2.0\n', "no time window"),
    ('[[faults]]\nkind = "corrupt"\nstart_s = 0.0\n', "bit = N"),
])
def test_kinds_the_kernel_cannot_do_are_refused_in_one_line(tmp_path, capsys, toml, words):
    p = tmp_path / "f.toml"
    p.write_text(toml)
    status = main(["gateway", "--from-interface", "socketcan", "--from", "vcan0", "--to-interface", "socketcan",
                   "--to", "vcan1", "--faults", str(p), "--kernel"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and words in err[0] and "--kernel" in err[0], err
