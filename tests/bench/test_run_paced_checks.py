"""`imu-bench run` across processes: the wire's bus-load check and the emulator's real-time mode.

The bus-load figure is derived by hand in tests/dbc/test_busload_paced.py; here only the wiring is
tested: the refusal comes before any run directory or process exists, and --realtime reaches the
emulator's command line.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from bench.run.options import RunOptions
from bench.run.processes import _realtime_args


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bench.cli", "run", "paper-fig6-8", *args],
                          capture_output=True, text=True, timeout=120)


def test_a_speed_the_wire_cannot_carry_is_refused_before_anything_exists(tmp_path: Path):
    # classic layout at 100 Hz: 7 frames per sample (6 IMU + the status frame's share + the DUT's INS
    # frames) -> ~700 frames/s at 1x; x50 = ~35,000 frames/s against 125,000 / 135 = ~926 frames/s
    out = tmp_path / "run"
    r = _run("-i", "socketcan", "-c", "vcan0", "-b", "125000", "--speed", "50", "--out", str(out))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "speed 50" in lines[0] and "bus load" in lines[0] and "125,000 bit/s" in lines[0]
    assert not out.exists()


def test_realtime_is_refused_for_an_in_process_run(tmp_path: Path):
    out = tmp_path / "run"
    r = _run("--realtime", "--out", str(out))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--realtime" in r.stderr
    assert not out.exists()


def test_realtime_reaches_the_emulator_command_line(tmp_path: Path):
    assert _realtime_args(RunOptions(out_dir=tmp_path)) == []
    assert _realtime_args(RunOptions(out_dir=tmp_path, realtime=True)) == ["--realtime"]
    assert _realtime_args(RunOptions(out_dir=tmp_path, realtime=True, cpu=1)) == ["--realtime", "--cpu", "1"]
    # the DUT shim: real-time too, but not pinned to the emulator's CPU
    assert _realtime_args(RunOptions(out_dir=tmp_path, realtime=True, cpu=1), dut=True) == ["--realtime"]


def test_the_dut_shim_takes_realtime_and_refuses_cpu_without_it(tmp_path: Path):
    cfg = tmp_path / "dut.json"
    cfg.write_text("{}")
    r = subprocess.run([sys.executable, "-m", "dut_shim", "--config", str(cfg), "--cpu", "0", "-i", "virtual",
                        "-c", "x"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--cpu 0 needs --realtime" in r.stderr and "Traceback" not in r.stderr
