"""`imu-bench gateway` as its own process: SIGINT / SIGTERM end it cleanly, the record complete.

The gateway runs between two python-can virtual channels of its own process (no other process can
reach them: the frames are the in-process tests'); what is tested here is the command's life: the
ready file once it forwards, the signal turned into a clean stop, the manifest finished, the
summary printed, the one line on stderr and the exit status.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

IMU_BENCH = str(Path(sys.executable).parent / "imu-bench")
STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


@pytest.mark.slow  # a process start (about 2 s of imports) per signal
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_gateway_with_the_record_complete(tmp_path, sig):
    ready, rec, summary = tmp_path / "gw.ready", tmp_path / "rec", tmp_path / "summary.json"
    p = subprocess.Popen([IMU_BENCH, "gateway", "--from-interface", "virtual", "--from", "gw-a", "--to-interface",
                          "virtual", "--to", "gw-b", "--record", str(rec), "--ready-file", str(ready),
                          "--summary", str(summary)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 60
    while not ready.exists():  # the ready file: both buses open, the threads forwarding
        assert p.poll() is None, p.communicate()
        assert time.monotonic() < t_end, "the gateway never became ready"
        time.sleep(0.005)
    assert ready.read_text() == f"{p.pid}\n"
    p.send_signal(sig)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == STATUS[sig], (p.returncode, stderr)
    assert "Traceback" not in stdout + stderr
    assert stderr.strip().splitlines() == [f"imu-bench: gateway stopped by {sig.name}; the record is complete"]
    man = json.loads((rec / "manifest.json").read_text())
    assert man["status"] == "interrupted" and man["summary"]["bus_errors"] == 0
    assert (rec / "from.log").exists() and (rec / "to.log").exists()
    assert json.loads(summary.read_text())["status"] == "interrupted"
    assert "gateway: IMU -> INS received 0, sent 0" in stdout
    assert not any(n.startswith(".") and n.endswith(".tmp") for n in os.listdir(rec))
