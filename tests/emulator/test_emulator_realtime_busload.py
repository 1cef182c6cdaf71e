"""imu-emulator's --realtime and its bus-load check; the spin of emulator.pacing on a clock that spins."""

import json
import math
import os

import can
import pytest

from dbc import program
from emulator import ImuConfig
from emulator.cli import main
from emulator.pacing import SPIN_MARGIN_S, SPIN_MAX_FRACTION, spin_budget_s, wait_until
from emulator.timing import RealClock, SimulatedClock
from tests.schedstate import scheduling, scheduling_put_back


def _cfg(tmp_path, rate=100):
    p = tmp_path / "imu.json"
    p.write_text(json.dumps(ImuConfig(latitude_rad=math.radians(45), rate_hz=rate).to_dict()))
    return p


def _lines(text):
    return [ln for ln in text.splitlines() if ln.strip()]


def test_an_overloaded_wire_is_refused_before_any_frame(tmp_path, capsys):
    ch = f"emulator-busload-{os.getpid()}"
    rx = can.Bus(interface="virtual", channel=ch)
    try:
        # classic at 100 Hz is 700 frames/s of 135 bits (tests/dbc/test_busload_paced.py): 9.45 % of
        # 1 Mbit/s; at speed 11 that is 104 %
        rc = main(["--config", str(_cfg(tmp_path)), "-i", "virtual", "-c", ch, "-b", "1000000", "--speed", "11",
                   "--duration", "1"])
        assert rx.recv(0) is None  # nothing was sent
    finally:
        rx.shutdown()
    assert rc == 2
    (line,) = _lines(capsys.readouterr().err)
    assert line.startswith("imu-emulator: bus load 104% of 1,000,000 bit/s") and "exceeds the wire's capacity" in line


def test_a_loaded_wire_is_warned_about_and_runs(tmp_path, capsys):
    ch = f"emulator-busload-warn-{os.getpid()}"
    # speed 9: 85 % of the bus time; 0.05 s of IMU time at 100 Hz: 5 samples
    rc = main(["--config", str(_cfg(tmp_path)), "-i", "virtual", "-c", ch, "-b", "1000000", "--speed", "9",
               "--duration", "0.05"])
    assert rc == 0
    lines = _lines(capsys.readouterr().err)
    assert lines[0] == ("imu-emulator: bus load 85% of 1,000,000 bit/s at worst-case bit stuffing: 6,300 frames/s "
                        "(classic layout, 100 Hz, speed 9) is above 80%")
    assert lines[1].startswith("imu-emulator: sent 30 frames (5 samples")


def test_realtime_says_what_it_got_in_one_line(tmp_path, capsys):
    ch = f"emulator-rt-{os.getpid()}"
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    cpu = min(os.sched_getaffinity(0))
    try:
        rc = main(["--config", str(_cfg(tmp_path)), "-i", "virtual", "-c", ch, "--duration", "0.02", "--realtime",
                   "--cpu", str(cpu)])
    finally:  # main() runs in this test's thread: put it back whatever was granted
        os.sched_setscheduler(0, before[0], os.sched_param(0))
        os.sched_setaffinity(0, before[1])
    assert rc == 0
    lines = _lines(capsys.readouterr().err)
    assert len(lines) == 2 and lines[1].startswith("imu-emulator: sent")
    granted = f"imu-emulator: real-time mode: SCHED_FIFO priority {program.RT_PRIORITY}, pinned to CPU {cpu}"
    refused = "imu-emulator: real-time mode: SCHED_FIFO refused (EPERM): run as root or grant CAP_SYS_NICE; continuing without"
    assert lines[0] == granted or lines[0].startswith(refused), lines[0]


def test_realtime_is_left_before_the_summary_and_the_exit(tmp_path, monkeypatch):
    """SCHED_FIFO for the paced loop only: the summary and the exit at FIFO held off a DUT of the
    same priority on one CPU (measured in a user-mode Linux guest: the DUT's sleep overshot by
    70 ms while the emulator wrote its summary and exited). Checked where the summary is written."""
    ch = f"emulator-rt-leave-{os.getpid()}"
    cpu = min(os.sched_getaffinity(0))
    seen = []
    write = program.write_atomic
    monkeypatch.setattr(program, "write_atomic", lambda path, text: (seen.append(scheduling()), write(path, text)))
    with scheduling_put_back() as before:
        rc = main(["--config", str(_cfg(tmp_path)), "-i", "virtual", "-c", ch, "--duration", "0.02", "--realtime",
                   "--cpu", str(cpu), "--summary", str(tmp_path / "s.json")])
        after = scheduling()
    assert rc == 0 and (tmp_path / "s.json").exists()
    assert seen == [before] and after == before  # policy and CPUs back while the summary was written

def test_refused_fifo_is_one_line_and_goes_on(monkeypatch):
    def refuse(*_a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    rt = program.enter_realtime()
    assert not rt.fifo and rt.cpu is None
    assert rt.message == ("real-time mode: SCHED_FIFO refused (EPERM): run as root or grant CAP_SYS_NICE; "
                          "continuing without")


@pytest.mark.parametrize("args,text", [
    (["--cpu", "0"], "imu-emulator: --cpu 0 needs --realtime"),
    (["--realtime", "--cpu", "4096"], "imu-emulator: --cpu must be one of this process's CPUs"),
    (["--realtime", "--cpu", "x"], "imu-emulator: error: argument --cpu: --cpu must be a CPU number"),
    (["--spin-margin-us", "-1"], "imu-emulator: error: argument --spin-margin-us: --spin-margin-us must be >= 0"),
])
def test_realtime_flag_errors_are_one_line_with_status_2(tmp_path, capsys, args, text):
    with pytest.raises(SystemExit) if "error: argument" in text else _no_raise():
        rc = main(["--config", str(_cfg(tmp_path)), "-i", "virtual", "-c", f"emulator-rt-err-{os.getpid()}",
                   "--duration", "0.01", *args])
        assert rc == 2
    (line,) = _lines(capsys.readouterr().err)
    assert line.startswith(text), line


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class _SpinningClock(SimulatedClock):
    """A simulated clock that can spin: each read costs 1 us, so a spin loop makes progress."""

    can_spin = True

    def __init__(self, oversleep_s):
        super().__init__(oversleep=lambda s: oversleep_s)
        self.reads = 0

    def monotonic(self):
        self.reads += 1
        self.now_s += 1e-6
        return self.now_s


def test_wait_until_sleeps_to_the_margin_then_spins():
    # the sleep ends 300 us early and wakes 120 us late of that: 180 us before the deadline, then
    # about 180 reads of 1 us each; it returns at the first read at or after the deadline
    clock = _SpinningClock(oversleep_s=120e-6)
    now = wait_until(clock, 0.01, 300e-6)
    assert clock.sleeps == 1 and 0.01 <= now < 0.01 + 1e-6 + 1e-12
    assert 170 <= clock.reads <= 190
    # a wake-up later than the margin: no spin, late by the excess (400 - 300 us) plus the read after the sleep
    late = _SpinningClock(oversleep_s=400e-6)
    assert wait_until(late, 0.01, 300e-6) == pytest.approx(0.01 + 100e-6 + 1e-6, abs=1e-12)


def test_spin_budget():
    assert spin_budget_s(RealClock(), 0.01) == SPIN_MARGIN_S == 300e-6
    assert spin_budget_s(RealClock(), 0.0004) == pytest.approx(SPIN_MAX_FRACTION * 0.0004)  # a fast run: capped
    assert spin_budget_s(RealClock(), 0.01, 0.0) == 0.0
    assert spin_budget_s(SimulatedClock(), 0.01) == 0.0  # a clock that cannot spin only sleeps
