"""The DUT keeps its tick under any bus load (issue 13 item 9), on a real kernel CAN stack.

The DUT shim and the emulator run as separate processes on ``vcan0`` (inside the user-mode Linux
guest when the host kernel has no CAN), with ``cangen -g 0`` flooding the bus as fast as the
guest can send:

1. baseline, no flood: the DUT's tick rate on this host as it is now (the host is shared, so
   "nominal" is the DUT's configured rate and the baseline says what the guest can do at all);
2. ``cangen -g 0 -I r -L r -D r`` (random IDs, lengths and data: the kernel filter drops all but
   the few that hit an IMU ID): the tick rate is at least 90 % of min(nominal, baseline) and
   ``--duration`` ends the DUT on time (before the receive budget: 5 ticks in 33.6 s, and a
   ``--duration 22`` run lasted about 34 s);
3. ``cangen -g 0 -I 100 -L 8 -D r`` (random data on the IMU's own ID 0x100, after the alignment
   has started): the same tick rate, the stream INVALID and the alignment FAULT with
   FaultImuInvalid on the bus, and SIGTERM ends the DUT promptly with status 143 and a summary
   marked interrupted.

Every phase prints its figures (tick rate, lateness, overloaded ticks, frames, state).
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import pytest

from bench import wiring
from bench.scenario import load_scenario
from socketcan_helpers import read_json, spawn_receiver

pytestmark = pytest.mark.socketcan

PHASE_S = 10.0  # real seconds the DUT runs in phases 1 and 2 (1,000 ticks at 100 Hz)
TICK_SHARE = 0.9  # the bound: at least 90 % of the nominal tick rate (or of the baseline)
IMU_SAMPLE_ID = 0x100  # IMU_GYRO_X in the classic layout: a flood target the kernel filter lets through
INS_STATE_ID = 0x200
ALIGN_FAULT = 4


def _script(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


@pytest.fixture(scope="module")
def configs(tmp_path_factory):
    root = tmp_path_factory.mktemp("flood-cfg")
    scenario = load_scenario("paper-fig6-8")
    (root / "imu.json").write_text(json.dumps(wiring.imu_config(scenario).to_dict()))
    shim_cfg = wiring.shim_config(scenario)
    (root / "shim.json").write_text(json.dumps(shim_cfg.to_dict()))
    return root / "imu.json", root / "shim.json", shim_cfg.rate_hz


def _wait_file(path: Path, handle, timeout_s: float = 120.0) -> None:
    """Until ``path`` exists (a ready file: the guest's Python takes seconds to import)."""
    t_end = time.monotonic() + timeout_s
    while not path.exists():
        assert handle.poll() is None, f"{handle.args[0]} exited ({handle.returncode}): {handle.stderr}"
        assert time.monotonic() < t_end, f"{path} did not appear in {timeout_s} s"
        time.sleep(0.05)


def _start_pair(session, configs, out: Path, *, dut_duration_s: float | None, imu_duration_s: float):
    imu_json, shim_json, _ = configs
    ch = session.channels[0]
    dut_cmd = [_script("dut-shim"), "--config", str(shim_json), "-i", "socketcan", "-c", ch, "--layout", "classic",
               "--ready-file", str(out / "dut.ready"), "--summary", str(out / "dut-summary.json")]
    if dut_duration_s is not None:
        dut_cmd += ["--duration", repr(dut_duration_s)]
    dut = session.spawn(dut_cmd)
    _wait_file(out / "dut.ready", dut)
    emu = session.spawn([_script("imu-emulator"), "--config", str(imu_json), "-i", "socketcan", "-c", ch,
                         "--layout", "classic", "--seed", "1", "--duration", repr(imu_duration_s),
                         "--ready-file", str(out / "imu.ready")])
    _wait_file(out / "imu.ready", emu)
    return dut, emu


def _report(phase: str, s: dict) -> str:
    c = s.get("counters", {})
    line = (f"{phase}: {s['ticks']} ticks in {s['duration_s']:.2f} s = {s['tick_rate_hz']:.1f} Hz of "
            f"{s['nominal_tick_hz']:.0f} nominal; late {s['late_ticks']} (p99 {s['late_p99_s'] * 1e3:.2f} ms, max "
            f"{s['late_max_s'] * 1e3:.2f} ms); overloaded {s['overload_ticks']}; received {s['frames_received']} "
            f"frames ({c.get('imu_samples_valid')} samples valid, {c.get('crc_errors')} CRC, "
            f"{c.get('length_errors')} length errors); state {s['state']}, fault bits {s['fault_bits']}")
    print(line)
    return line


_WATCH = r"""
import sys, can, dbc
ch, want_state, want_bit = sys.argv[1], int(sys.argv[2]), sys.argv[3]
chk = dbc.load("classic").checker()
bus = can.Bus(interface="socketcan", channel=ch, can_filters=[{"can_id": 0x200, "can_mask": 0x7FF}])
open(sys.argv[4], "w").close()
while True:
    m = bus.recv(1.0)
    if m is None or m.is_error_frame or m.is_extended_id or m.arbitration_id != 0x200:
        continue
    r = chk.check(m)
    sig = r.signals or {}
    if "AlignState" not in sig:
        print("not an INS_STATE:", r.status, m, sig, file=sys.stderr)
        continue
    if sig["AlignState"] >= want_state and (want_bit == "-" or sig[want_bit]):
        print(r.signals["AlignState"], flush=True)
        break
"""


def _watch(session, out: Path, name: str, state: int, bit: str = "-"):
    """A guest process that exits once INS_STATE shows AlignState >= state (and the fault bit)."""
    ready = out / f"{name}.ready"
    h = session.spawn([sys.executable, "-c", _WATCH, session.channels[0], str(state), bit, str(ready)])
    _wait_file(ready, h)
    return h


def _rate_floor(nominal_hz: float, baseline_hz: float) -> float:
    return TICK_SHARE * min(nominal_hz, baseline_hz)


@pytest.fixture(scope="module")
def baseline(socketcan_session, configs, tmp_path_factory):
    out = tmp_path_factory.mktemp("flood-baseline")
    dut, emu = _start_pair(socketcan_session, configs, out, dut_duration_s=PHASE_S, imu_duration_s=PHASE_S)
    try:
        assert dut.wait(PHASE_S + 60.0) == 0, dut.stderr
    finally:
        dut.stop(10, signal.SIGTERM)
        emu.stop(10, signal.SIGTERM)
    s = read_json(out / "dut-summary.json")
    _report("baseline (no flood)", s)
    assert s["complete"] and s["overload_ticks"] == 0
    return s


def test_random_id_flood_keeps_the_tick_and_the_duration(socketcan_session, configs, baseline, tmp_path):
    ch = socketcan_session.channels[0]
    gen = socketcan_session.spawn(["cangen", ch, "-g", "0", "-I", "r", "-L", "r", "-D", "r"])
    try:
        dut, emu = _start_pair(socketcan_session, configs, tmp_path, dut_duration_s=PHASE_S,
                               imu_duration_s=PHASE_S)
        try:
            status = dut.wait(PHASE_S + 60.0)
        finally:
            dut.stop(10, signal.SIGTERM)
            emu.stop(10, signal.SIGTERM)
    finally:
        gen.stop(10, signal.SIGINT)
    s = read_json(tmp_path / "dut-summary.json")
    _report("cangen -g 0 -I r -L r -D r", s)
    assert status == 0 and s["complete"], dut.stderr
    # --duration is checked between any two frames: the loop ends within one tick period of it
    # (a tick costs at most its budget of frames or half a period); 0.1 s allows a guest that is
    # descheduled for a few periods on a busy host
    assert s["duration_s"] <= PHASE_S + 0.1
    assert s["tick_rate_hz"] >= _rate_floor(s["nominal_tick_hz"], baseline["tick_rate_hz"]), \
        (s["tick_rate_hz"], baseline["tick_rate_hz"])


def test_imu_id_flood_keeps_the_tick_faults_and_sigterm_ends_it(socketcan_session, configs, baseline, tmp_path):
    ch = socketcan_session.channels[0]
    dut, emu = _start_pair(socketcan_session, configs, tmp_path, dut_duration_s=None, imu_duration_s=6 * PHASE_S)
    gen = None
    try:
        started = _watch(socketcan_session, tmp_path, "started", 1)  # COARSE or later: the alignment runs
        assert started.wait(60.0) == 0, started.stderr
        faulted = _watch(socketcan_session, tmp_path, "faulted", ALIGN_FAULT, "FaultImuInvalid")
        t_flood = time.monotonic()
        gen = socketcan_session.spawn(["cangen", ch, "-g", "0", "-I", f"{IMU_SAMPLE_ID:03X}", "-L", "8", "-D", "r"])
        # FAULT is due max_invalid_s (0.5 s) after the stream went INVALID, a few ticks into the
        # flood; 30 s covers the guest starting cangen and the watcher seeing the frame
        assert faulted.wait(30.0) == 0, faulted.stderr
        t_fault = time.monotonic() - t_flood
        time.sleep(PHASE_S / 2)  # a stretch of flood to measure the tick rate over (wall time is the point)
        t_sig = time.monotonic()
        dut.send_signal(signal.SIGTERM)
        status = dut.wait(30.0)
        t_stop = time.monotonic() - t_sig
    finally:
        if gen is not None:
            gen.stop(10, signal.SIGINT)
        dut.stop(10, signal.SIGTERM)
        emu.stop(10, signal.SIGTERM)
    s = read_json(tmp_path / "dut-summary.json")
    _report(f"cangen -g 0 -I {IMU_SAMPLE_ID:03X} -L 8 -D r (fault {t_fault:.1f} s after the flood started, "
            f"SIGTERM to exit {t_stop:.2f} s)", s)
    assert status == 143, dut.stderr
    assert s["interrupted"] is True and s["signal"] == "SIGTERM"
    assert s["state"] == "fault" and s["fault_bits"] & 1  # FaultImuInvalid is bit 0 of the fault bits
    assert s["overload_ticks"] > 0 and s["counters"]["crc_errors"] > 0
    # promptly: the signal is seen between two frames; the rest is the guest's Python writing the
    # summary and exiting (a guest Python starts in ~0.3 s; 5 s covers a loaded host)
    assert t_stop < 5.0
    assert s["tick_rate_hz"] >= _rate_floor(s["nominal_tick_hz"], baseline["tick_rate_hz"]), \
        (s["tick_rate_hz"], baseline["tick_rate_hz"])
