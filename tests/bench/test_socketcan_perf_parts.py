"""Pieces of case 6 (bench.perf.socketcan, socketcan_runs) that need no CAN: parsing strace's
summary, a scenario at another IMU rate, the python-can baseline of the system call breakdown,
and the guest's system call probe."""

from __future__ import annotations

import json
import subprocess
import sys

from bench.perf.socketcan import parse_strace_summary
from bench.perf.socketcan_runs import contract_frame_rate_hz, python_can_calls_per_sample, scenario_at_rate
from bench.scenario import load_scenario

STRACE_C = """strace: Process 714 attached
strace: Process 714 detached
% time     seconds  usecs/call     calls    errors syscall
------ ----------- ----------- --------- --------- ----------------
 33.33    0.010000          69       143           ioctl
  0.00    0.000000           0       624       389 recvmmsg
  0.00    0.000000           0       819           clock_gettime
------ ----------- ----------- --------- --------- ----------------
100.00    0.030000          19      1586       389 total
"""


def test_strace_summary_gives_calls_per_syscall_without_the_total():
    assert parse_strace_summary(STRACE_C) == {"ioctl": 143, "recvmmsg": 624, "clock_gettime": 819}
    assert parse_strace_summary("") == {}


def test_scenario_at_rate_changes_only_the_imu_rate(tmp_path):
    path = scenario_at_rate("paper-fig6-8", 400, tmp_path)
    fast, shipped = load_scenario(str(path)), load_scenario("paper-fig6-8")
    assert fast.imu.rate_hz == 400 and shipped.imu.rate_hz == 100
    assert fast.imu.layout == shipped.imu.layout and fast.site == shipped.site and fast.truth == shipped.truth


def test_python_can_baseline_counts_three_calls_per_frame_and_side():
    # classic at 100 Hz: 6 IMU frames per sample, IMU_STATUS at 10 Hz (0.1 per sample), each sent once and
    # read twice (DUT, bench); the DUT's INS messages (their share per sample) sent once, read once
    imu_status = 6 + 0.1
    ins = (contract_frame_rate_hz("classic") - 100 * imu_status) / 100
    assert abs(python_can_calls_per_sample("classic") - (9 * imu_status + 6 * ins)) < 1e-9


def test_probe_syscalls_prints_microseconds_per_call():
    r = subprocess.run([sys.executable, "-m", "bench.socketcan.guest", "probe-syscalls", "--count", "200"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["clock_gettime_us"] > 0  # on a host without CAN only the clock is timed
