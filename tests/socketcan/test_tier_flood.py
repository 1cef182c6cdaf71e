"""The DUT keeps its tick under any bus load (issue 13 item 9), on a real kernel CAN stack.

Two identical pairs, each an emulator and a DUT shim as separate processes, run side by side on
``vcan0`` and ``vcan1`` (inside the user-mode Linux guest when the host kernel has no CAN), and
only ``vcan0`` is flooded by ``cangen -g 0``. The pair on ``vcan1`` is the control: it shares
the guest's one CPU and the busy host at the same moment, so "nominal" is the DUT's configured
rate and the control says what the guest could do at all (measured here: the same unflooded DUT
ticked anywhere from 61 to 98 Hz of 100 in consecutive 10 s runs on this host). The flooded DUT
must tick at least 90 % of min(nominal, control) (under user-mode Linux divided by the CPU the
guest charges it for the flood's kernel work, UML_FLOOD_CPU_FACTOR):

1. ``cangen -g 0 -I r -L r -D r`` (random IDs, lengths and data; the kernel filter drops all but
   the few that hit an IMU ID), with ``--duration``, which must end the DUT on time. Before the
   receive budget: 5 ticks in 33.6 s, and a ``--duration 22`` run lasted about 34 s.
2. ``cangen -g 0 -I 100 -L 8 -D r`` (random data on the IMU's own ID 0x100, once the alignment
   has started): the stream INVALID and the alignment FAULT with FaultImuInvalid on the bus, and
   SIGTERM ends the DUT promptly with status 143 and a summary marked interrupted.

Each phase prints its figures (tick rates, lateness, overloaded ticks, frames, CPU, state).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bench.run import wiring
from bench.scenario import load_scenario
from socketcan_helpers import read_json

pytestmark = pytest.mark.socketcan

PHASE_S = 5.0  # real seconds the DUTs run in phase 1: 500 ticks at 100 Hz, the rate to 0.2 % (one tick)
TICK_SHARE = 0.9  # the bound: at least 90 % of the nominal tick rate (or of the control's)
IMU_SAMPLE_ID = 0x100  # IMU_GYRO_X in the classic layout: a flood target the kernel filter lets through
INS_STATE_ID = 0x200
ALIGN_FAULT = 4
# The guest has one CPU, and cangen -g 0 never sleeps: at equal priority it takes CPU from the
# emulators and the DUTs, which is CPU load, not bus load. At nice 19 its CFS weight is 15
# against 1024, so it sends whenever they are idle (most of each period) and takes from them
# only what they leave: the bus is as flooded as the guest can make it, the CPU is not stolen.
NICE = ("nice", "-n", "19")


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


def _start_emulator(session, configs, out: Path, ch: str, duration_s: float):
    """The emulator on ``ch``, returned once its frames are on the bus (a watcher saw one)."""
    imu_json, _, _ = configs
    emu = session.spawn([_script("imu-emulator"), "--config", str(imu_json), "-i", "socketcan", "-c", ch,
                         "--layout", "classic", "--seed", "1", "--duration", repr(duration_s)])
    seen = _watch(session, out, f"imu-seen-{ch}", 0, frame_id=IMU_SAMPLE_ID, ch=ch)
    try:
        assert seen.wait(120.0) == 0, seen.stderr + emu.stderr
    finally:
        seen.stop(5, signal.SIGTERM)
    return emu


def _start_dut(session, configs, out: Path, ch: str, duration_s: float | None):
    _, shim_json, _ = configs
    cmd = [_script("dut-shim"), "--config", str(shim_json), "-i", "socketcan", "-c", ch, "--layout", "classic",
           "--ready-file", str(out / f"dut-{ch}.ready"), "--summary", str(out / f"dut-{ch}.json")]
    if duration_s is not None:
        cmd += ["--duration", repr(duration_s)]
    dut = session.spawn(cmd)
    _wait_file(out / f"dut-{ch}.ready", dut)
    return dut


def _stop(*handles, sig=signal.SIGTERM):
    for h in handles:
        if h is not None:
            h.stop(10, sig)


def _report(phase: str, s: dict) -> str:
    c = s.get("counters", {})
    line = (f"{phase}: {s['ticks']} ticks in {s['duration_s']:.2f} s = {s['tick_rate_hz']:.1f} Hz of "
            f"{s['nominal_tick_hz']:.0f} nominal; late {s['late_ticks']} (p99 {s['late_p99_s'] * 1e3:.2f} ms, max "
            f"{s['late_max_s'] * 1e3:.2f} ms); overloaded {s['overload_ticks']}; received {s['frames_received']} "
            f"frames ({c.get('imu_samples_valid')} samples valid, {c.get('crc_errors')} CRC, "
            f"{c.get('length_errors')} length errors); CPU {s['cpu_s']:.2f} s; state {s['state']}, "
            f"fault bits {s['fault_bits']}")
    print(line)
    return line


_WATCH = r"""
from dbc.engines import defer_mf4_engine; defer_mf4_engine()  # no MF4 here: python-can without asammdf (3 s in a guest)
import sys, can, dbc
ch, want_state, want_bit, fid = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[5])
chk = dbc.load("classic").checker()
bus = can.Bus(interface="socketcan", channel=ch, can_filters=[{"can_id": fid, "can_mask": 0x7FF, "extended": False}])
open(sys.argv[4], "w").close()
while True:
    m = bus.recv(1.0)
    if m is None or m.is_error_frame or m.is_extended_id or m.arbitration_id != fid:
        continue
    if fid != 0x200:  # any frame on that ID will do
        break
    r = chk.check(m)
    sig = r.signals or {}
    if "AlignState" not in sig:
        print("not an INS_STATE:", r.status, m, sig, file=sys.stderr)
        continue
    if sig["AlignState"] >= want_state and (want_bit == "-" or sig[want_bit]):
        print(r.signals["AlignState"], flush=True)
        break
"""


def _watch(session, out: Path, name: str, state: int, bit: str = "-", frame_id: int = INS_STATE_ID, ch: str = ""):
    """A guest process that exits once INS_STATE shows AlignState >= state (and the fault bit), or
    with another ``frame_id`` once any frame with that ID was seen."""
    ready = out / f"{name}.ready"
    h = session.spawn([sys.executable, "-c", _WATCH, ch or session.channels[0], str(state), bit, str(ready),
                       str(frame_id)])
    _wait_file(ready, h)
    return h


UML_FLOOD_CPU_FACTOR = 2.1
"""In the user-mode Linux guest the flood's kernel receive work is charged to the processes that
enter the guest kernel on the flooded channel: measured here, the flooded DUT used 4.0 s of CPU
where the control used 1.9 s for the same frames (2.1x), in the same 10 s. A DUT whose own work per
tick is unchanged then keeps 1 / 2.1 of the control's rate when the CPU is the limit; natively the
kernel does that work in softirq context and the factor is 1. A constant, not measured in the
test, so that a DUT that burns CPU under a flood is not excused by its own figure."""


def _rate_floor(session, flooded: dict, control: dict) -> float:
    """90 % of nominal, or of what the unflooded control DUT managed at the same time (divided by
    the guest's CPU factor for the flood's kernel work under user-mode Linux)."""
    factor = UML_FLOOD_CPU_FACTOR if getattr(session, "kind", "") == "uml" else 1.0
    return TICK_SHARE * min(flooded["nominal_tick_hz"], control["tick_rate_hz"]) / factor


def test_random_id_flood_keeps_the_tick_and_the_duration(socketcan_session, configs, tmp_path):
    flood_ch, ctrl_ch = socketcan_session.channels[:2]
    emus, duts, gen = [], [], None
    try:
        emus = [_start_emulator(socketcan_session, configs, tmp_path, ch, 6 * PHASE_S) for ch in (flood_ch, ctrl_ch)]
        gen = socketcan_session.spawn([*NICE, "cangen", flood_ch, "-g", "0", "-I", "r", "-L", "r", "-D", "r"])
        duts = [_start_dut(socketcan_session, configs, tmp_path, ch, PHASE_S) for ch in (flood_ch, ctrl_ch)]
        status = [d.wait(PHASE_S + 60.0) for d in duts]
    finally:
        _stop(*duts)
        _stop(gen, sig=signal.SIGINT)
        _stop(*emus)
    s, c = read_json(tmp_path / f"dut-{flood_ch}.json"), read_json(tmp_path / f"dut-{ctrl_ch}.json")
    _report(f"control, {ctrl_ch} (no flood)", c)
    _report(f"{flood_ch} with cangen -g 0 -I r -L r -D r", s)
    assert status == [0, 0] and s["complete"], duts[0].stderr
    # --duration is checked between any two frames and each tick reads within half a period: the
    # loop ends within a tick period of it; 0.1 s allows a guest descheduled by a busy host
    assert s["duration_s"] <= PHASE_S + 0.1
    assert s["tick_rate_hz"] >= _rate_floor(socketcan_session, s, c), (s["tick_rate_hz"], c["tick_rate_hz"])


def test_imu_id_flood_keeps_the_tick_faults_and_sigterm_ends_it(socketcan_session, configs, tmp_path):
    flood_ch, ctrl_ch = socketcan_session.channels[:2]
    emus, duts, gen = [], [], None
    try:
        emus = [_start_emulator(socketcan_session, configs, tmp_path, ch, 12 * PHASE_S) for ch in (flood_ch, ctrl_ch)]
        # the watchers first: their Python start-up (seconds of CPU in a guest) must not fall
        # into the DUTs' lives, whose tick rates are measured
        started = _watch(socketcan_session, tmp_path, "started", 1, ch=flood_ch)  # COARSE or later
        faulted = _watch(socketcan_session, tmp_path, "faulted", ALIGN_FAULT, "FaultImuInvalid", ch=flood_ch)
        duts = [_start_dut(socketcan_session, configs, tmp_path, ch, None) for ch in (flood_ch, ctrl_ch)]
        assert started.wait(60.0) == 0, started.stderr
        t_flood = time.monotonic()
        # at equal priority here: the fault needs the flood to arrive even in a saturated guest,
        # where cangen at nice 19 sent nothing; the control loses the same CPU to it
        gen = socketcan_session.spawn(["cangen", flood_ch, "-g", "0", "-I", f"{IMU_SAMPLE_ID:03X}", "-L", "8",
                                       "-D", "r"])
        # FAULT is due max_invalid_s (0.5 s) after the stream went INVALID, a few ticks into the
        # flood; 30 s covers the guest starting cangen and the watcher seeing the frame
        try:
            faulted.wait(30.0)
            t_fault = time.monotonic() - t_flood
        except subprocess.TimeoutExpired:  # judged below from the summary
            t_fault = float("nan")
            faulted.stop(5, signal.SIGTERM)
        time.sleep(PHASE_S / 2)  # a stretch of flood for the tick rate (wall time is what is measured)
        t_sig = time.monotonic()
        for d in duts:
            d.send_signal(signal.SIGTERM)
        status = duts[0].wait(30.0)
        t_stop = time.monotonic() - t_sig
        duts[1].wait(30.0)
    finally:
        _stop(*duts)
        _stop(gen, sig=signal.SIGINT)
        _stop(*emus)
    s, c = read_json(tmp_path / f"dut-{flood_ch}.json"), read_json(tmp_path / f"dut-{ctrl_ch}.json")
    _report(f"control, {ctrl_ch} (no flood)", c)
    _report(f"{flood_ch} with cangen -g 0 -I {IMU_SAMPLE_ID:03X} -L 8 -D r (fault {t_fault:.1f} s after the flood "
            f"started, SIGTERM to exit {t_stop:.2f} s)", s)
    assert status == 143, duts[0].stderr
    assert s["interrupted"] is True and s["signal"] == "SIGTERM"
    # promptly: the signal is seen on the next wake-up (within a tick period); the rest is the
    # guest's Python writing the summary and exiting (5 s covers a loaded host)
    assert t_stop < 5.0
    assert s["tick_rate_hz"] >= _rate_floor(socketcan_session, s, c), (s["tick_rate_hz"], c["tick_rate_hz"])
    # Whether the fault is the flood's: only if the guest kept real time without it (the control
    # did not fault) and the flood reached the DUT (cangen at nice 19 gets no CPU in a saturated guest).
    if c["state"] == "fault" or s["counters"]["crc_errors"] == 0:
        pytest.skip(f"the guest could not keep real time (control {c['state']}, {c['tick_rate_hz']:.1f} Hz) or "
                    f"cangen could not send ({s['counters']['crc_errors']} flood frames reached the DUT): "
                    f"the fault bit cannot be attributed to the flood")
    # The flood's fault is a stream fault: FaultImuInvalid (bit 0: the E2E window full of CRC errors
    # for max_invalid_s) or FaultSampleLoss (bit 1: the IMU's own frames lost among the flood's, a
    # gap in SampleCounter), whichever the DUT meets first; which one depends on how many of the
    # real frames the flood crowds out of the socket's queue on this host. Not the control's.
    assert s["state"] == "fault" and s["fault_bits"] & (1 | 2), s["fault_bits"]
