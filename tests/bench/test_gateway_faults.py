"""Every fault kind on live frames through the gateway: the same frames and touch records as in process.

The reference is the in-process behaviour: the same fault table, the same seeded generator
(:func:`bench.faults.fault_rng`), applied one sample at a time as the emulator's transmitter does.
The gateway sees the frames one by one with no sample boundaries and reads the sample index off
the SampleCounter; it must send exactly the reference's frames, in the reference's order, and keep
the same touch records. The record then shows it: every IMU frame that is in from.log and not in
to.log is one the fault's touch record names (sample k, frame ID).
"""

from __future__ import annotations

import json

import can
import pytest

import dbc
from bench.faults import fault_rng, parse_fault
from bench.gateway import FROM_LOG, MANIFEST, TO_LOG
from tests.bench.gateway_harness import drain, imu_samples, key, running_gateway

C = dbc.load("classic")
RATE = 100.0
DT = 1.0 / RATE
N = 40  # samples sent
SEED = 3
START = 0.05  # s: sample k = 5

KINDS = {
    "drop": {"target": "IMU_GYRO_X", "count": 3},
    "drop_rate": {"kind": "drop", "rate": 0.5, "duration_s": 0.2},
    "stall": {"duration_s": 0.05},
    "duplicate": {"target": "IMU_ACCEL_Y", "copies": 2, "count": 2},
    "reorder": {"target": "IMU_GYRO_Z", "count": 3},
    "delay": {"target": "IMU_GYRO_X", "delay_samples": 2, "count": 3},
    "jitter": {"target": "imu_sample", "max_s": 0.03, "count": 8},
    "corrupt": {"target": "IMU_ACCEL_Z", "count": 4},
    "corrupt_valid_crc": {"target": "IMU_GYRO_X", "signal": "GyroCountX", "offset": 1000, "count": 3},
    "freeze_counter": {"target": "IMU_GYRO_Y", "count": 4},
    "jump_counter": {"target": "IMU_ACCEL_X", "by": 3, "count": 2},
    "wrong_dlc": {"target": "IMU_GYRO_X", "count": 2},
    "wrong_id": {"target": "IMU_GYRO_X", "as_message": "IMU_GYRO_Y", "count": 2},
    "wrong_data_id": {"target": "IMU_ACCEL_X", "count": 2},
    "flood": {"load": 0.1, "count": 20},
    "restart": {"target": "all"},
    "error_frames": {"count": 3},
}


def _table(name: str) -> dict:
    extra = dict(KINDS[name])
    return {"kind": extra.pop("kind", name), "start_s": START, **extra}


def _toml(table: dict) -> str:
    def v(x):
        return json.dumps(x)  # strings, numbers and booleans are the same in TOML
    return f"seed = {SEED}\n\n[[faults]]\n" + "".join(f"{k} = {v(x)}\n" for k, x in table.items())


def _reference(table: dict, groups: list):
    """The in-process behaviour: the transmitter's per-sample apply, the fault's own generator."""
    f = parse_fault(0, table, C, RATE, fault_rng(SEED, 0))
    f.bind_parts(C, C.encoder(), RATE)
    out = []
    for k, frames in enumerate(groups, start=1):
        out += f.apply(list(frames), k * DT, k)
    return out, f.record()


def test_every_kind_is_covered():
    from bench.faults import KINDS as ALL

    assert {_table(n)["kind"] for n in KINDS} == set(ALL)


@pytest.mark.parametrize("name", list(KINDS))
def test_each_kind_sends_the_in_process_frames_and_records_what_it_changed(tmp_path, name):
    table = _table(name)
    # kinds that act once a sample add their frames when the sample's last imu_sample frame has come,
    # before a status frame sent after it: without status frames the order is the in-process one
    per_sample = table["kind"] in ("flood", "error_frames")
    status_every = N + 1 if per_sample else 10
    groups = imu_samples("classic", range(1, N + 1), status_every=status_every)
    sent = [f for g in groups for f in g]
    ref_frames, ref_record = _reference(table, imu_samples("classic", range(1, N + 1), status_every=status_every))
    ff = tmp_path / "faults.toml"
    ff.write_text(_toml(table))
    rec = tmp_path / "rec"
    with running_gateway(tmp_path, faults=ff, record=rec) as g:
        for m in sent:
            g.imu.send(m)
        got = drain(g.ins, len(ref_frames))
    assert [key(m) for m in got] == [key(m) for m in ref_frames]
    man = json.loads((rec / MANIFEST).read_text())
    (live,) = man["faults"]
    assert live["frames_touched"] == ref_record["frames_touched"] > 0
    assert live["touched"] == ref_record["touched"]
    # the evidence: IMU frames on the IMU side that never reached the INS side as they were
    frm = [m for m in can.LogReader(rec / FROM_LOG) if m.is_rx]
    # candump's format gives an error frame no direction (read back as received); here only the gateway sends any
    to = [m for m in can.LogReader(rec / TO_LOG) if not m.is_rx or m.is_error_frame]
    assert [key(m) for m in frm] == [key(m) for m in sent]
    assert [key(m) for m in to] == [key(m) for m in ref_frames]
    arrived = {key(m) for m in to}
    missing = [m for m in frm if key(m) not in arrived]
    if table["kind"] == "restart":  # every frame from the restart on is rewritten (the record lists the first sample's)
        k0 = live["restart_sample_k"]
        assert k0 == round(START * RATE) and missing
        assert all(dbc.wire.raw_value(dbc.wire.signal_of(C.spec_of(m.arbitration_id, False), dbc.SAMPLE_COUNTER),
                                      bytes(m.data)) >= k0 for m in missing if m.arbitration_id != 0x110)
        return
    named = {(t["k"] % 65536, t["frame_id"]) for t in live["touched"]}
    sc = dbc.SAMPLE_COUNTER
    for m in missing:
        spec = C.spec_of(m.arbitration_id, m.is_extended_id)
        k = dbc.wire.raw_value(dbc.wire.signal_of(spec, sc), bytes(m.data))
        assert (k, f"0x{m.arbitration_id:X}") in named, (m, named)
    if table["kind"] in ("drop", "corrupt", "corrupt_valid_crc", "wrong_dlc", "wrong_id", "wrong_data_id",
                         "jump_counter", "stall"):
        assert len(missing) == live["frames_touched"]


def _ins_state(enc, align_state: str, sample_counter: int) -> can.Message:
    sig = C.spec("INS_STATE")
    value = next(s for s in sig.signals if s.name == "AlignState").label_value(align_state)
    return enc.encode("INS_STATE", {"SampleCounter": sample_counter, "AlignState": value, "ElapsedTime": 0.0,
                                    "FaultImuInvalid": 0, "FaultSampleLoss": 0, "FaultImplausible": 0,
                                    "FaultTimeout": 0, "FaultImuBit": 0, "HeadingAveraged": 0, "AlignMode": 0})


@pytest.mark.parametrize("per_fault", [False, True], ids=["file trigger", "fault's own trigger"])
def test_a_trigger_read_off_the_bus_starts_the_window(tmp_path, per_fault):
    """start 0.05 s after INS_STATE reports FINE: the window opens on the IMU sample the INS frame
    names (its SampleCounter) + after_s + start_s, whenever the gateway happens to see it."""
    trigger = '{}message = "INS_STATE"\nsignal = "AlignState"\nequals = "FINE"\nafter_s = 0.05\n'
    fault = '[[faults]]\nkind = "drop"\ntarget = "IMU_GYRO_X"\nstart_s = 0.02\ncount = 3\n'
    text = (fault + trigger.format("[faults.trigger]\n")) if per_fault else (trigger.format("[trigger]\n") + fault)
    ff = tmp_path / "faults.toml"
    ff.write_text(text)
    groups = imu_samples("classic", range(1, N + 1), status_every=N + 1)
    enc = C.encoder()
    k_fine = 8  # the INS frame says: computed from IMU sample 8
    with running_gateway(tmp_path, faults=ff, record=tmp_path / "rec") as g:
        for frames in groups[:12]:  # the IMU is 4 samples ahead of the INS report when it arrives
            for m in frames:
                g.imu.send(m)
        before = drain(g.ins, 12 * 6)
        g.ins.send(_ins_state(enc, "COARSE", 7))  # not the trigger's value
        g.ins.send(_ins_state(enc, "FINE", k_fine))
        assert len(drain(g.imu, 2)) == 2  # on the IMU side: the gateway has seen it
        for frames in groups[12:]:
            for m in frames:
                g.imu.send(m)
        after = drain(g.ins, (N - 12) * 6)
    assert len(before) == 12 * 6  # nothing dropped before the trigger, though start_s + after_s < 0.12 s
    t_window = k_fine * DT + 0.05 + 0.02  # sample 15
    k_first = round(t_window * RATE)
    dropped = sorted(set(range(13, N + 1)) - {dbc.wire.raw_value(dbc.wire.signal_of(C.spec("IMU_GYRO_X"), "SampleCounter"),
                                                                 bytes(m.data)) for m in after if m.arbitration_id == 0x100})
    assert dropped == [k_first, k_first + 1, k_first + 2]
    (rec,) = json.loads((tmp_path / "rec" / MANIFEST).read_text())["faults"]
    assert rec["trigger"]["fired"] and rec["trigger"]["fired_k"] == k_fine
    assert rec["window_start_t_s"] == pytest.approx(t_window) and rec["start_s"] == pytest.approx(0.02)
    assert [t["k"] for t in rec["touched"]] == dropped


def test_a_trigger_that_never_fires_leaves_the_frames_alone(tmp_path):
    ff = tmp_path / "faults.toml"
    ff.write_text('[trigger]\nmessage = "INS_STATE"\nsignal = "AlignState"\nequals = "ALIGNED"\n'
                  '[[faults]]\nkind = "stall"\nduration_s = 1.0\n')
    sent = [f for g in imu_samples("classic", range(1, 21)) for f in g]
    with running_gateway(tmp_path, faults=ff, record=tmp_path / "rec") as g:
        g.ins.send(_ins_state(C.encoder(), "FINE", 1))
        for m in sent:
            g.imu.send(m)
        got = drain(g.ins, len(sent))
    assert [key(m) for m in got] == [key(m) for m in sent]
    (rec,) = json.loads((tmp_path / "rec" / MANIFEST).read_text())["faults"]
    assert rec["trigger"]["fired"] is False and rec["frames_touched"] == 0 and rec["window_start_t_s"] is None
