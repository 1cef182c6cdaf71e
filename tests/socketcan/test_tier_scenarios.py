"""The paper's scenario across processes on a real kernel CAN stack, with can-utils as peers.

For each layout, one run of ``imu-bench run -i socketcan -c vcan0`` (emulator, DUT shim and the
bench's recorder as separate processes, where the provider's channels live) is recorded by an
independent ``candump -l``, and compared with the in-process run of the same scenario and seed.
The same recording is then replayed by ``canplayer`` into a fresh DUT shim. A third run has
``cangen`` traffic on another ID at a stated bus load. A missing channel is an input error.

Pacing: measured inside user-mode Linux on a 2-core machine (``imu-bench perf --only socketcan``),
the paper's scenario ran with zero lost frames and a passing verdict up to 8x (classic) and 16x
(FD); the emulator's transmitter held its pace (lateness p99 below one period) up to 3x classic
and beyond 16x FD. The tier runs at 3x and 6x: inside both limits, with a margin for a loaded
CI machine (native vcan is faster still).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import can
import pytest

import dbc
from bench.pytest_plugin import decode_ins_records, wrap_pi
from socketcan_helpers import read_json, spawn_receiver

pytestmark = pytest.mark.socketcan

SCENARIOS = {"classic": "paper-fig6-8", "fd": "paper-fd"}
SPEED = {"classic": 3.0, "fd": 6.0}
DURATION_S = 30.0  # IMU time per run: 25 x the loop's settling time (settle_s = 1.2 s); the oracle judges all of it
LSB_RAD = 1e-8  # INS attitude resolution on the wire (DBC scale of Roll/Pitch/Heading)
BACKGROUND_ID = 0x050  # not in the contract, and of higher priority than all of its messages
BACKGROUND_GAP_MS = 1.0
BUS_BITRATE = 500_000  # the bus load is stated against a 500 kbit/s classical CAN bus
WORST_CASE_FRAME_BITS = 135  # 8 data bytes, 11-bit ID, worst-case stuffing (55 + 10 * 8)
ANGLES = ("roll_rad", "pitch_rad", "heading_rad")


def _bench(*args: str) -> list[str]:
    return [sys.executable, "-m", "bench.cli", *args]


def _run_args(layout: str, out: Path, *, channel: str | None = None) -> list[str]:
    args = ["run", SCENARIOS[layout], "--duration", repr(DURATION_S), "--out", str(out / "run"),
            "--json", str(out / "result.json"), "--quiet", "--no-plot"]
    if channel is not None:
        args += ["-i", "socketcan", "-c", channel, "--speed", repr(SPEED[layout])]
    return _bench(*args)


def _run_timeout_s(layout: str) -> float:
    # the paced run takes DURATION_S / speed; 120 s more cover imports and start-up inside a guest
    return DURATION_S / SPEED[layout] + 120.0


@pytest.fixture(scope="module", params=["classic", "fd"])
def paired(request, socketcan_session, tmp_path_factory):
    """(layout, in-process result, SocketCAN result, candump log path, SocketCAN out dir)."""
    layout = request.param
    root = tmp_path_factory.mktemp(f"tier-{layout}")
    ref_dir, sc_dir, dump_dir = root / "inprocess", root / "socketcan", root / "candump"
    for d in (ref_dir, sc_dir, dump_dir):
        d.mkdir()
    ref = subprocess.run(_run_args(layout, ref_dir), capture_output=True, text=True, timeout=600)
    assert ref.returncode == 0, ref.stdout + ref.stderr
    ch = socketcan_session.channels[0]
    dump = spawn_receiver(socketcan_session, ["candump", "-l", ch], ch, cwd=dump_dir)
    try:
        run = socketcan_session.run(_run_args(layout, sc_dir, channel=ch), timeout_s=_run_timeout_s(layout))
    finally:
        dump.interrupt()  # candump closes its log on SIGINT
        dump.wait(30)
    assert run.returncode in (0, 1), run.stdout + run.stderr  # judged (the verdict is a test of its own)
    assert (sc_dir / "result.json").is_file(), f"status {run.returncode}: " + run.stdout + run.stderr
    logs = list(dump_dir.glob("candump-*.log"))
    assert len(logs) == 1
    return layout, read_json(ref_dir / "result.json"), read_json(sc_dir / "result.json"), logs[0], sc_dir


def test_verdict_passes_with_zero_loss_and_agrees_with_the_in_process_run(paired):
    layout, ref, res, _, _ = paired
    assert res["verdict"] == "pass" and ref["verdict"] == "pass"
    f = res["frames"]
    assert (f["imu_samples_lost"], f["crc_errors"], f["counter_errors"]) == (0, 0, 0)
    assert f["imu_samples_valid"] == ref["frames"]["imu_samples_valid"]  # every sample of the run arrived
    for axis in ANGLES:
        d = res["estimate"][axis] - ref["estimate"][axis]
        if axis == "heading_rad":
            d = wrap_pi(d)
        # Zero loss means the DUT shim saw the same seeded samples in the same order as in one
        # process, and the alignment depends only on them: the same estimate, to one LSB of the wire
        # (the last bit may differ where the two processes sum in a different order).
        assert abs(d) <= LSB_RAD, f"{layout} {axis}: SocketCAN {res['estimate'][axis]!r} vs in-process " \
                                  f"{ref['estimate'][axis]!r}"


def _frames(log: Path) -> list[tuple[int, bool, bytes, bool]]:
    return [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.is_fd) for m in can.LogReader(str(log))]


def test_candump_log_matches_the_bench_recording_frame_for_frame(paired):
    layout, _, res, candump_log, sc_dir = paired
    bench = _frames(Path(res["artifacts"]["log"]))
    peer = _frames(candump_log)
    assert len(bench) == res["frames"]["recorded"]
    # candump was listening before the bench opened its bus and stopped after it closed, so the
    # bench's recording is candump's log up to the bench's last frame: IDs, data and order
    assert peer[: len(bench)] == bench
    # what candump saw after the bench stopped can only be the DUT's last outputs (the IMU had ended)
    contract = dbc.load(layout)
    ins_ids = {s.frame_id for s in contract.messages if s.stream.startswith("ins_")}
    assert {f[0] for f in peer[len(bench):]} <= ins_ids


def _imu_only(candump_log: Path, layout: str, out: Path) -> Path:
    contract = dbc.load(layout)
    imu_ids = {s.frame_id for s in contract.messages if s.stream.startswith("imu_")}
    lines = [ln for ln in candump_log.read_text().splitlines()
             if ln.startswith("(") and int(ln.split()[2].split("#")[0], 16) in imu_ids]
    out.write_text("\n".join(lines) + "\n")
    return out


OUTPUT_EVERY_SAMPLES = 10  # INS messages have a 100 ms cycle time: one output per 10 IMU samples at 100 Hz


def test_canplayer_replay_into_a_dut_shim_aligns_as_in_the_run(paired, socketcan_session, tmp_path):
    layout, _, res, candump_log, sc_dir = paired
    src, dst = socketcan_session.channels[0], socketcan_session.channels[1]
    imu_log = _imu_only(candump_log, layout, tmp_path / "imu.log")
    # a fresh DUT shim on the other channel, with the run's own configuration, recorded by candump
    shim = [str(Path(sys.executable).with_name("dut-shim")), "--config", str(sc_dir / "run" / "dut-config.json"),
            "-i", "socketcan", "-c", dst, "--layout", layout, "--speed", repr(SPEED[layout])]
    shim += ["--fd"] if layout == "fd" else []
    dump = spawn_receiver(socketcan_session, ["candump", "-l", dst], dst, cwd=tmp_path)
    dut = spawn_receiver(socketcan_session, shim, dst)
    try:
        # canplayer keeps the log's timing (the original run's pace) and maps vcan0's frames to vcan1
        play = socketcan_session.run(["canplayer", "-I", str(imu_log), f"{dst}={src}"],
                                     timeout_s=_run_timeout_s(layout))
        assert play.returncode == 0, play.stderr
    finally:
        dut.stop(30, signal.SIGINT)
        dump.interrupt()
        dump.wait(30)
    original = decode_ins_records(candump_log)  # the DUT's outputs in the run, as candump saw them
    replay = decode_ins_records(next(tmp_path.glob("candump-*.log")))
    # The shim publishes on its own tick (INS cycle 100 ms / speed) with the latest sample, so which
    # samples get an output depends on scheduling; an output *for* a sample depends only on the
    # samples up to it. Where both runs published one, they must agree.
    common = sorted(set(original) & set(replay))
    n_samples = res["frames"]["imu_samples_valid"]
    assert common and common[-1] >= n_samples - OUTPUT_EVERY_SAMPLES, "the replayed shim reached the end"
    assert len(common) >= len(original) // 2, f"only {len(common)} of {len(original)} outputs in common"
    for sc_ in common:
        a, b = original[sc_], replay[sc_]
        assert b.align_state_name == a.align_state_name, f"sample {sc_}"
        for axis in ANGLES:
            d = wrap_pi(getattr(b, axis) - getattr(a, axis))
            # the same samples in the same order: the same output, to one LSB of the wire
            assert abs(d) <= LSB_RAD, f"{layout} sample {sc_} {axis}: replay {getattr(b, axis)!r} vs run " \
                                      f"{getattr(a, axis)!r}"


def test_cangen_background_traffic_does_not_disturb_the_alignment(socketcan_session, tmp_path):
    layout = "classic"  # one layout is enough: the load is on the bus, not in the layout
    (tmp_path / "ref").mkdir()
    r = subprocess.run(_run_args(layout, tmp_path / "ref"), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    ref = read_json(tmp_path / "ref" / "result.json")
    contract = dbc.load(layout)
    assert BACKGROUND_ID not in {s.frame_id for s in contract.messages}
    ch = socketcan_session.channels[0]
    gen = socketcan_session.spawn(["cangen", ch, "-g", repr(BACKGROUND_GAP_MS), "-I", f"{BACKGROUND_ID:03X}",
                                   "-L", "8", "-D", "r"])
    try:
        run = socketcan_session.run(_run_args(layout, tmp_path, channel=ch), timeout_s=_run_timeout_s(layout))
    finally:
        gen.stop(10, signal.SIGINT)
    assert run.returncode == 0, run.stdout + run.stderr
    res = read_json(tmp_path / "result.json")
    stamps = [m.timestamp for m in can.LogReader(res["artifacts"]["log"]) if m.arbitration_id == BACKGROUND_ID]
    load = len(stamps) * WORST_CASE_FRAME_BITS / (stamps[-1] - stamps[0]) / BUS_BITRATE
    print(f"background: {len(stamps)} frames, {load:.0%} of a {BUS_BITRATE // 1000} kbit/s bus")
    # cangen -g 1 sends at most 1000 frames/s = 27 % of the bus; below 15 % the test would not
    # be loading the bus as stated
    assert load >= 0.15
    f = res["frames"]
    assert res["verdict"] == "pass" and (f["imu_samples_lost"], f["crc_errors"], f["counter_errors"]) == (0, 0, 0)
    for axis in ANGLES:
        d = wrap_pi(res["estimate"][axis] - ref["estimate"][axis])
        assert abs(d) <= LSB_RAD, f"{axis}: with background traffic {res['estimate'][axis]!r} vs " \
                                  f"{ref['estimate'][axis]!r}"  # same samples, same estimate (see above)


def test_a_missing_channel_is_one_line_and_exit_status_2(socketcan_session, tmp_path):
    r = socketcan_session.run(_bench("run", "paper-fig6-8", "-i", "socketcan", "-c", "vcan9", "--out",
                                     str(tmp_path / "run")), timeout_s=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "vcan9" in r.stderr and "Traceback" not in r.stderr
