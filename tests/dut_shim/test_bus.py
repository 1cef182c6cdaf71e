"""Over a python-can virtual bus: the shim's own loop (run_on_bus) and the dut-shim command."""

import json
import math
import subprocess
import sys
import threading
import time
import uuid

import can
import numpy as np
import pytest

import dbc
from dut_helpers import Run, Scene, decode_outputs, run_lockstep, sample_signals, status_signals
from dut_shim import AlignState, AlignmentConfig, FaultConfig, Shim, ShimConfig, run_on_bus

RATE = 50.0
SCENE = Scene(lat=math.radians(52.0), heading=math.radians(170.0), roll=-0.01, pitch=0.015, rate_hz=RATE)


def config():
    return ShimConfig(latitude_rad=SCENE.lat, rate_hz=RATE, gyro_weight_rad=SCENE.gyro_weight,
                      accel_weight_mps=SCENE.accel_weight,
                      alignment=AlignmentConfig(coarse_s=1.0, fine_s=2.0, settle_s=1.0),
                      # the paced run shares 2 CPU cores with other work: allow holds of 2 s (IMU time)
                      faults=FaultConfig(max_invalid_s=2.0))


def channel():
    return f"dut-shim-{uuid.uuid4().hex[:10]}"


def test_paced_run_on_a_virtual_bus_gives_the_lock_step_numbers():
    speed = 4.0
    n = int(3.4 * RATE)
    ch = channel()
    shim_bus = can.Bus(interface="virtual", channel=ch)
    imu_bus = can.Bus(interface="virtual", channel=ch)
    mon_bus = can.Bus(interface="virtual", channel=ch)
    contract = dbc.load("classic")
    shim = Shim(config(), contract)
    stop = threading.Event()
    result = {}
    loop = threading.Thread(target=lambda: result.setdefault("summary", run_on_bus(shim, shim_bus, stop_event=stop,
                                                                                    speed=speed)))
    try:
        loop.start()
        enc = contract.encoder()
        counts = SCENE.counts(np.arange(1, n + 1))
        t0 = time.monotonic()
        for k in range(1, n + 1):
            due = t0 + k / RATE / speed
            while (d := due - time.monotonic()) > 0:
                time.sleep(d)
            frames = enc.encode_stream("imu_sample", sample_signals(k, counts[k - 1]))
            if k % 5 == 0:
                frames.append(enc.encode("IMU_STATUS", status_signals(k / RATE)))
            for f in frames:
                imu_bus.send(f)
        # the ready signal: the shim has taken the last sample (its loop then finishes that tick,
        # publishing its outputs, before it looks at the stop event)
        t_end = time.monotonic() + 30.0
        # and has used it: a sample that arrived while the stream was not VALID (a slow host) is
        # held and used at a later tick, after imu_samples_valid has counted it
        while (shim.counters["imu_samples_valid"] < n or shim.alignment.k_last != n) and loop.is_alive():
            assert time.monotonic() < t_end, f"the shim took {shim.counters['imu_samples_valid']} of {n} samples"
            time.sleep(0.005)
    finally:
        stop.set()
        loop.join(timeout=5)
        got = []
        while (m := mon_bus.recv(timeout=0.05)) is not None:
            got.append(m)
        for b in (shim_bus, imu_bus, mon_bus):
            b.shutdown()
    summary = result["summary"]
    # (tick counts vary with the machine's load; what must not vary is below: every tick period of
    # the run is a tick or a counted skip, but for the up to 10 periods the loop may be behind at its end)
    assert shim.counters["imu_samples_valid"] == n
    assert summary.ticks > 0 and summary.ticks + summary.skipped_ticks >= summary.duration_s / summary.period_s - 11, \
        summary.line(shim)
    paced = Run()
    decode_outputs(contract, got, paced)
    assert paced.states[-1]["AlignState"] == AlignState.ALIGNED
    # the same frames in lock-step: every output computed from the same sample is identical
    ref = Shim(config(), contract)
    lock = run_lockstep(ref, contract, SCENE, n, status_every=5)
    by_k = {a["SampleCounter"]: a for a in lock.attitudes}
    common = [a for a in paced.attitudes if a["SampleCounter"] in by_k and a["SampleCounter"] % 5 == 0]
    # under load a replay after a hold can cover two publication times, of which the later is sent
    assert len(common) > 0.5 * len(lock.attitudes)
    for a in common:
        assert a == by_k[a["SampleCounter"]]
    assert ref.attitude() == shim.attitude()


def write_config(tmp_path):
    p = tmp_path / "shim.json"
    p.write_text(json.dumps(config().to_dict()))
    return p


def cli(*args, timeout=30):
    return subprocess.run([sys.executable, "-m", "dut_shim.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_cli_runs_and_summarises(tmp_path):
    r = cli("-i", "virtual", "-c", channel(), "--config", str(write_config(tmp_path)), "--duration", "0.3")
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dut-shim: state=WAIT") and "ticks" in lines[0]


@pytest.mark.parametrize("args,needle", [
    (["-i", "no_such_interface", "-c", "x"], "cannot open CAN bus, interface 'no_such_interface' channel 'x'"),
    (["-i", "virtual", "-c", "x", "--speed", "0"], "--speed must be > 0"),
])
def test_cli_errors_are_one_line_with_status_2(tmp_path, args, needle):
    r = cli(*args, "--config", str(write_config(tmp_path)))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr


def test_cli_bad_config_is_one_line_with_status_2(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("latitude_rad = 0.5\nrate_hz = 5\ngyro_weight_rad = 1e-8\naccel_weight_mps = 1e-6\n")
    r = cli("-i", "virtual", "-c", "x", "--config", str(p))
    assert r.returncode == 2
    assert r.stderr.strip() == f"dut-shim: {p}: rate_hz must be in 50..1000, got 5.0"
