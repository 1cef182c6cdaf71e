"""Nothing lost: a real `imu-bench run` killed mid-way with SIGINT or SIGTERM.

The run (in process, lock-step, on python-can's virtual bus) is long enough (600 s of IMU
time) that it is still recording when the signal arrives. Afterwards:
- the frames log reads with python-can's LogReader to its last frame, and with the bench's
  strict reader, which refuses a truncated last line;
- the manifest says the run was interrupted, and by which signal;
- the number of frames in the log equals the recorder's own count (``frames_recorded``) and the
  count of the bench's independent listener, the monitor (IMU frames + INS frames it checked).
Across processes on SocketCAN the independent listener is another process (candump); that is the
SocketCAN tier's test.
"""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from bench.replay import read_log

IMU_BENCH = str(Path(sys.executable).parent / "imu-bench")
LONG = '[site]\nlatitude_deg = 36.37\n[alignment]\ninitial = "given"\nfine_s = 600.0\n'
RECORDED_BEFORE_SIGNAL = 200_000  # bytes of log (about 4000 frames): the run is well under way


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_killed_run_keeps_every_frame(tmp_path, sig):
    scen = tmp_path / "long.toml"
    scen.write_text(LONG)
    out = tmp_path / "run"
    p = subprocess.Popen([IMU_BENCH, "run", str(scen), "--out", str(out), "--no-plot", "-q"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = out / "frames.log"
    t0 = time.monotonic()
    while not (log.exists() and log.stat().st_size > RECORDED_BEFORE_SIGNAL):
        assert p.poll() is None, p.communicate()
        assert time.monotonic() - t0 < 60, "the run did not start recording"
        time.sleep(0.02)
    p.send_signal(sig)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode != 0  # an interrupted run is not a pass
    assert "Traceback" not in stdout + stderr
    assert stderr.strip() == f"imu-bench: run interrupted by {sig.name}; recording kept in {out}"

    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["interrupted_by"] == sig.name

    frames = list(can.LogReader(str(log)))
    assert len(list(read_log(log))) == len(frames)  # no truncated last line
    assert log.read_text().endswith("\n")
    result = json.loads((out / "result.json").read_text())
    assert result["verdict"] == "interrupted"
    fr = result["frames"]
    assert len(frames) == manifest["frames_recorded"] == fr["recorded"]
    assert len(frames) == fr["bench_imu_frames"] + fr["ins_received"]  # the monitor checked every frame
    # and the run was cut short: fewer samples than the scenario's 60000
    assert 0 < fr["imu_samples_valid"] < 60000
