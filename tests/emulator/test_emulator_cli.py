"""imu-emulator: runs from a JSON config, one-line errors with status 2, clean stop on SIGTERM."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from emulator import ImuConfig, TemperatureModel
from emulator.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _write_cfg(tmp_path, **kw):
    cfg = ImuConfig(latitude_rad=math.radians(36.37), rate_hz=400, temperature=TemperatureModel(enabled=True), **kw)
    p = tmp_path / "imu.json"
    p.write_text(json.dumps(cfg.to_dict()))
    return p


def _one_line(text):
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) == 1, text
    assert "Traceback" not in text
    return lines[0]


@pytest.mark.parametrize("layout,per_sample", [("classic", 6), ("fd", 1)])
def test_runs_for_a_duration_and_reports(tmp_path, capsys, layout, per_sample):
    cfg = _write_cfg(tmp_path)
    ch = f"emulator-cli-{os.getpid()}-{layout}"
    rx = can.Bus(interface="virtual", channel=ch)
    summary = tmp_path / "summary.json"
    try:
        rc = main(["--config", str(cfg), "-i", "virtual", "-c", ch, "--layout", layout, "--duration", "0.25",
                   "--speed", "5", "--seed", "7", "--summary", str(summary)])
        frames = []
        m = rx.recv(0)
        while m is not None:
            frames.append(m)
            m = rx.recv(0)
    finally:
        rx.shutdown()
    assert rc == 0
    n = 100  # 0.25 s at 400 Hz; status at 100 and 200 ms
    assert len(frames) == n * per_sample + 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"imu-emulator: sent {n * per_sample + 2} frames ({n} samples, 0 tx drops")
    assert "lateness p50" in line and "p99" in line and "max" in line and "seed 7" in line
    s = json.loads(summary.read_text())
    assert s["frames_sent"] == n * per_sample + 2 and s["samples"] == n and s["seed"] == 7
    assert s["layout"] == layout and s["interrupted"] is None
    assert s["nominal_period_s"] == pytest.approx(1 / 400 / 5)


def test_same_seed_gives_the_same_bytes(tmp_path, capsys):
    cfg = _write_cfg(tmp_path)
    runs = []
    for i in range(2):
        ch = f"emulator-cli-seed-{os.getpid()}-{i}"
        rx = can.Bus(interface="virtual", channel=ch)
        try:
            assert main(["--config", str(cfg), "-i", "virtual", "-c", ch, "--duration", "0.05", "--speed", "10",
                         "--seed", "3"]) == 0
            data = []
            m = rx.recv(0)
            while m is not None:
                data.append((m.arbitration_id, bytes(m.data)))
                m = rx.recv(0)
        finally:
            rx.shutdown()
        runs.append(data)
    assert runs[0] == runs[1] and len(runs[0]) == 20 * 6
    capsys.readouterr()


@pytest.mark.parametrize("args,text", [
    (["--config", "/nonexistent/imu.json", "-i", "virtual"], "--config /nonexistent/imu.json: cannot read"),
    (["--config", "{bad}", "-i", "virtual"], "not JSON"),
    (["--config", "{cfg}", "-i", "no-such-interface", "-c", "x"], "cannot open CAN bus, interface 'no-such-interface'"),
    (["--config", "{cfg}", "-i", "virtual", "--speed", "0"], "--speed must be > 0, got '0'"),
    (["--config", "{cfg}", "-i", "virtual", "--dbc", "/nonexistent.dbc"], "DBC file not found"),
    (["--config", "{wrong}", "-i", "virtual"], "rate_hz must be in 50..1000, got 5"),
])
def test_errors_are_one_line_with_status_2(tmp_path, capsys, args, text):
    cfg = _write_cfg(tmp_path)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    wrong = tmp_path / "wrong.json"
    d = json.loads(cfg.read_text())
    d["rate_hz"] = 5
    wrong.write_text(json.dumps(d))
    args = [a.format(cfg=cfg, bad=bad, wrong=wrong) for a in args]
    try:
        rc = main(args)
    except SystemExit as e:  # argparse rejects the command line itself
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err
    line = _one_line(err)
    assert line.startswith("imu-emulator") and text in line


def test_sigterm_stops_cleanly_with_a_summary(tmp_path):
    cfg = _write_cfg(tmp_path)
    summary = tmp_path / "s.json"
    ready = tmp_path / "ready"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "emulator.cli", "--config", str(cfg), "-i", "virtual", "-c", "sig",
                          "--seed", "1", "--summary", str(summary), "--ready-file", str(ready)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=str(ROOT))
    try:
        # the ready file appears once the signal handlers are in place; then let it send a while
        t_end = time.monotonic() + 60
        while not ready.exists() and p.poll() is None and time.monotonic() < t_end:
            time.sleep(0.02)
        assert ready.exists() and ready.read_text().strip() == "1"
        time.sleep(0.3)
        assert p.poll() is None, p.stderr.read()
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 143, err  # 128 + SIGTERM: stopped by the signal (issue 13)
    line = _one_line(err)
    assert line.startswith("imu-emulator: sent ") and "stopped by SIGTERM" in line
    s = json.loads(summary.read_text())
    assert s["interrupted"] == "SIGTERM" and s["samples"] > 0 and s["tx_drops"] == 0
