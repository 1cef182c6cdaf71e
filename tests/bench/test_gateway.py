"""The gateway over python-can virtual buses: forwarding both ways, the record, bad input (issue 17).

The gateway runs in a thread through the command's own session code (tests/bench/gateway_harness.py);
the bad-input cases go through ``imu-bench``'s ``main`` in process (they fail before any bus is
used, so nothing needs a second process).
"""

from __future__ import annotations

import json

import can
import pytest

import dbc
from bench.cli.main import main
from bench.gateway import FROM_LOG, MANIFEST, TO_LOG
from tests.bench.gateway_harness import drain, imu_frames, key, running_gateway


def _ins_frames(n: int) -> list[can.Message]:
    c = dbc.load("classic")
    enc = c.encoder()
    sigs = {"SampleCounter": 0, "AlignState": 1, "ElapsedTime": 0.0, "FaultImuInvalid": 0, "FaultSampleLoss": 0,
            "FaultImplausible": 0, "FaultTimeout": 0, "FaultImuBit": 0, "HeadingAveraged": 0, "AlignMode": 0}
    return [enc.encode("INS_STATE", {**sigs, "SampleCounter": i}) for i in range(n)]


@pytest.mark.parametrize("layout", ["classic", "fd"])
def test_every_frame_is_forwarded_both_ways_in_order(tmp_path, layout):
    imu_out = imu_frames(layout, range(1, 201))
    ins_out = _ins_frames(50)
    extra = [can.Message(arbitration_id=0x7FF, data=b"\x01\x02"),  # unknown to the DBC: passes too
             can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=b""),
             can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4)]
    with running_gateway(tmp_path, layout=layout) as g:
        for m in imu_out + extra:
            g.imu.send(m)
        for m in ins_out:
            g.ins.send(m)
        at_ins = drain(g.ins, len(imu_out) + len(extra))
        at_imu = drain(g.imu, len(ins_out))
    assert [key(m) for m in at_ins] == [key(m) for m in imu_out + extra]
    assert at_ins[-1].is_remote_frame and at_ins[-1].dlc == 4
    assert [key(m) for m in at_imu] == [key(m) for m in ins_out]
    s = g.gateway.summary()
    assert s["imu_to_ins"]["received"] == s["imu_to_ins"]["sent"] == len(imu_out) + len(extra)
    assert s["ins_to_imu"]["received"] == s["ins_to_imu"]["sent"] == len(ins_out)
    assert s["bus_errors"] == 0


def test_error_frames_are_counted_not_forwarded(tmp_path):
    with running_gateway(tmp_path) as g:
        g.imu.send(can.Message(is_error_frame=True))
        g.imu.send(can.Message(arbitration_id=0x100, data=bytes(8)))
        got = drain(g.ins, 2)
    assert [m.is_error_frame for m in got] == [False]
    assert g.gateway.summary()["imu_to_ins"]["error_frames_received"] == 1


def test_the_record_holds_both_sides_and_a_complete_manifest(tmp_path):
    imu_out = imu_frames("classic", range(1, 21))
    ins_out = _ins_frames(5)
    rec = tmp_path / "rec"
    with running_gateway(tmp_path, record=rec) as g:
        for m in imu_out:
            g.imu.send(m)
        for m in ins_out:
            g.ins.send(m)
        drain(g.ins, len(imu_out))
        drain(g.imu, len(ins_out))
    frm = list(can.LogReader(rec / FROM_LOG))
    to = list(can.LogReader(rec / TO_LOG))
    # the IMU's bus: its frames as received, then (interleaved) the INS frames the gateway sent there
    assert [key(m) for m in frm if m.is_rx] == [key(m) for m in imu_out]
    assert [key(m) for m in frm if not m.is_rx] == [key(m) for m in ins_out]
    assert [key(m) for m in to if not m.is_rx] == [key(m) for m in imu_out]
    assert [key(m) for m in to if m.is_rx] == [key(m) for m in ins_out]
    man = json.loads((rec / MANIFEST).read_text())
    assert man["status"] == "complete" and man["kind"] == "gateway"
    assert man["frames_logged"] == {FROM_LOG: len(imu_out) + len(ins_out), TO_LOG: len(imu_out) + len(ins_out)}
    assert man["summary"]["imu_to_ins"]["sent"] == len(imu_out)


def test_the_record_refuses_a_directory_with_data_it_did_not_create(tmp_path, capsys):
    d = tmp_path / "rec"
    d.mkdir()
    (d / "notes.txt").write_text("mine")
    status = main(["gateway", "--from-interface", "virtual", "--from", "a", "--to-interface", "virtual", "--to", "b",
                   "--record", str(d), "--duration", "0.1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and "--record" in err[0] and "not empty" in err[0], err
    # the user's file untouched, nothing of the gateway's written (bench.store's lock file aside: it is the claim's)
    assert (d / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in d.iterdir() if p.name != ".lock") == ["notes.txt"]


def _fault_file(tmp_path, text: str):
    p = tmp_path / "faults.toml"
    p.write_text(text)
    return p


BAD = [
    ("same channel", ["--to", "a"], None, "same channel"),
    ("unknown message", [], '[[faults]]\nkind = "drop"\ntarget = "IMU_GYRO_Q"\nstart_s = 1.0\n', "IMU_GYRO_Q"),
    ("bus that cannot be opened", ["--to-interface", "no-such-interface"], None, "cannot open CAN bus"),
    ("trigger: unknown message", [], '[trigger]\nmessage = "INS_STAT"\nsignal = "AlignState"\nequals = "FINE"\n'
     '[[faults]]\nkind = "drop"\nstart_s = 0.0\n', "INS_STAT"),
    ("trigger: unknown label", [], '[trigger]\nmessage = "INS_STATE"\nsignal = "AlignState"\nequals = "FINAL"\n',
     "FINAL"),
    ("trigger: unknown signal", [], '[trigger]\nmessage = "INS_STATE"\nsignal = "AlignStat"\nequals = "FINE"\n',
     "AlignStat"),
    ("trigger: negative delay", [], '[trigger]\nmessage = "INS_STATE"\nsignal = "AlignState"\nequals = 2\n'
     'after_s = -1\n', "after_s"),
    ("not TOML", [], "[[faults]\n", "not TOML"),
    ("bad rate", ["--rate", "0"], None, "--rate"),
    ("bad duration", ["--duration", "-1"], None, "--duration"),
    ("no such fault file", ["--faults", "/nonexistent/faults.toml"], None, "no such file"),
    ("unknown file key", [], "seeds = 3\n", "seeds"),
    ("--cpu without --realtime", ["--cpu", "0"], None, "--cpu 0 needs --realtime"),
]


@pytest.mark.parametrize("what, flags, toml, words", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_one_line_and_exit_2_before_any_frame(tmp_path, capsys, what, flags, toml, words):
    argv = ["gateway", "--from-interface", "virtual", "--from", "a", "--to-interface", "virtual", "--to", "b",
            "--duration", "5", "--ready-file", str(tmp_path / "ready")]
    if toml is not None:
        argv += ["--faults", str(_fault_file(tmp_path, toml))]
    # later flags win in argparse: the case's own --to / --to-interface replace the good ones
    status = main(argv + flags)
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2, (status, err)
    assert len(err) == 1 and words in err[0] and "Traceback" not in err[0], err
    assert not (tmp_path / "ready").exists()  # it never got as far as forwarding


def test_the_log_lines_are_python_cans_candump_format(tmp_path):
    """The record's line builder against python-can's own writer, frame for frame (every frame type)."""
    from bench.gateway.record import candump_line

    frames = imu_frames("classic", range(1, 3)) + imu_frames("fd", range(1, 3)) + [
        can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\x01"),
        can.Message(arbitration_id=0x123, is_extended_id=False, is_remote_frame=True, dlc=3),
        can.Message(is_error_frame=True, data=b"")]
    for i, f in enumerate(frames):
        f.timestamp = 100.0 + i
        f.is_rx = i % 2 == 0
    ref = tmp_path / "ref.log"
    w = can.CanutilsLogWriter(ref, channel="can7")
    for f in frames:
        f.channel = None
        w.on_message_received(f)
    w.stop()
    assert "".join(candump_line(f, f.timestamp, "can7", f.is_rx) for f in frames) == ref.read_text()


def test_the_latency_histogram_gives_the_percentiles_of_known_times():
    from bench.gateway import LatencyHistogram

    h = LatencyHistogram()
    for us in range(1, 101):  # 1 .. 100 us, one each
        h.add(us * 1000 - 500)  # the middle of each 1 us bin
    s = h.summary()
    # the q-quantile of 100 values is the ceil(100 q)-th; reported as its bin's upper edge (1 us bins)
    assert (s["frames_timed"], s["p50_us"], s["p99_us"], s["max_us"]) == (100, 50.0, 99.0, 99.5)
    h.add(10 ** 9)  # 1 s: beyond the last bin, still the max
    assert h.summary()["max_us"] == 10 ** 6


def test_the_raw_socket_packs_frames_as_python_can_does():
    """bench.gateway.rawcan writes the kernel's can_frame / canfd_frame; python-can's own builder is the reference."""
    from can.interfaces.socketcan.socketcan import build_can_frame

    from bench.gateway.rawcan import pack_frame

    frames = imu_frames("classic", range(1, 3)) + imu_frames("fd", range(1, 3)) + [
        can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\x01\x02"),
        can.Message(arbitration_id=0x123, is_extended_id=False, is_remote_frame=True, dlc=3),
        can.Message(arbitration_id=0x100, is_extended_id=False, data=b"\x01\x02\x03"),  # a wrong DLC
        can.Message(arbitration_id=0x7FF, is_extended_id=False, is_fd=True, bitrate_switch=False,
                    error_state_indicator=True, data=bytes(range(12)))]
    for f in frames:
        assert pack_frame(f) == build_can_frame(f), f
