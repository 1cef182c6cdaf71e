"""The paper's scenario across processes on a real kernel CAN stack, with can-utils as peers.

For each layout, one run of ``imu-bench run -i socketcan -c vcan0`` (emulator, DUT shim and the
bench's recorder as separate processes, where the provider's channels live) is recorded by an
independent ``candump -l``, and compared with the in-process run of the same scenario and seed.
The same recording is then replayed by ``canplayer`` into a fresh DUT shim. A third run has
``cangen`` traffic on another ID at a stated bus load. A missing channel is an input error.

Pacing: the runs go at a speed measured on this host once for the tier (the ``probes`` fixture of
tests/socketcan/conftest.py, ``socketcan_helpers.probe_host``: short paced runs at the rising speeds
that can change the outcome, half the highest one the host kept, never below 1x), because a fixed speed that a fast idle host keeps is more than a
slow or loaded one can. Every run's own facts (kernel drops, samples missing, transmitter and
DUT lateness: ``kept_up``) then decide what the test may expect: a run that kept up must pass
and agree with the in-process run; one that did not may not fail the DUT (its verdict must be
inconclusive, or pass on complete data), and the comparison is skipped with the host's figures.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

import dbc
from bench.pytest_plugin import decode_ins_records, wrap_pi
from socketcan_helpers import PROBE_EXTRA, TIER_SCENARIOS, host_figures, kept_up, read_json, spawn_receiver

pytestmark = pytest.mark.socketcan

SCENARIOS = TIER_SCENARIOS  # the probe runs the same scenarios
DURATION_S = 12.0  # IMU time per run: 10 x the loop's settling time (settle_s = 1.2 s); the oracle judges all of it
LSB_RAD = 1e-8  # INS attitude resolution on the wire (DBC scale of Roll/Pitch/Heading)
BACKGROUND_ID = 0x050  # not in the contract, and of higher priority than all of its messages
BACKGROUND_GAP_MS = 1.0
BUS_BITRATE = 500_000  # the bus load is stated against a 500 kbit/s classical CAN bus
WORST_CASE_FRAME_BITS = 135  # 8 data bytes, 11-bit ID, worst-case stuffing (55 + 10 * 8)
ANGLES = ("roll_rad", "pitch_rad", "heading_rad")


def _bench(*args: str) -> list[str]:
    return [sys.executable, "-m", "bench.cli.main", *args]


def _run_args(layout: str, out: Path, *, channel: str | None = None, speed: float = 1.0,
              duration_s: float = DURATION_S) -> list[str]:
    args = ["run", SCENARIOS[layout], "--duration", repr(duration_s), "--out", str(out / "run"),
            "--json", str(out / "result.json"), "--quiet", "--no-plot"]
    if channel is not None:  # in real-time mode, as a bench runs its emulator and DUT (PROBE_EXTRA)
        args += ["-i", "socketcan", "-c", channel, "--speed", repr(speed), *PROBE_EXTRA]
    return _bench(*args)


def _run_timeout_s(speed: float) -> float:
    # the paced run takes DURATION_S / speed (x 1.5: the runner's own hard deadline); 120 s more
    # cover imports and start-up inside a guest
    return 1.5 * DURATION_S / speed + 120.0


JUDGED = (0, 1, 3)  # pass, fail, inconclusive: exit statuses of a judged run


def _check_judged_as_the_facts_allow(layout, probe, res, ref) -> None:
    """A run that kept up (its own facts) must pass; one that did not may not blame the DUT."""
    ok, why = kept_up(res, probe.speed)
    figures = f"{probe.line()}; run: {host_figures(res)}"
    if ok:
        assert res["verdict"] == "pass" and ref["verdict"] == "pass", f"{res['reasons']}; {figures}"
        return
    # the host did not keep up: incomplete data can never pass, and a lagging host is not the DUT's fault
    complete = all(res["frames"].get(k) == 0 for k in ("rx_dropped_frames", "bench_imu_samples_missing",
                                                         "bench_imu_frames_missing"))
    allowed = ("inconclusive", "pass") if complete else ("inconclusive",)
    assert res["verdict"] in allowed, f"{layout}: the host did not keep up ({why}) and the verdict is " \
                                      f"{res['verdict']!r}: {res['reasons']}; {figures}"
    # a DUT whose ticks ran late holds or regroups samples (its timing supervision), so its estimate
    # need not be the in-process one: nothing more to compare
    pytest.skip(f"{layout}: the host did not keep up at {probe.speed:g}x ({why}); verdict {res['verdict']}, "
                f"as allowed; {figures}")


@pytest.fixture(scope="module", params=["classic", "fd"])
def paired(request, socketcan_session, tmp_path_factory, probes):
    """(layout, in-process result, SocketCAN result, candump log path, SocketCAN out dir, probe)."""
    layout = request.param
    probe = probes(layout)
    root = tmp_path_factory.mktemp(f"tier-{layout}")
    ref_dir, sc_dir, dump_dir = root / "inprocess", root / "socketcan", root / "candump"
    for d in (ref_dir, sc_dir, dump_dir):
        d.mkdir()
    ref = subprocess.run(_run_args(layout, ref_dir), capture_output=True, text=True, timeout=600)
    assert ref.returncode == 0, ref.stdout + ref.stderr
    ch = socketcan_session.channels[0]
    dump = spawn_receiver(socketcan_session, ["candump", "-l", ch], ch, cwd=dump_dir)
    try:
        run = socketcan_session.run(_run_args(layout, sc_dir, channel=ch, speed=probe.speed),
                                    timeout_s=_run_timeout_s(probe.speed))
    finally:
        dump.interrupt()  # candump closes its log on SIGINT
        dump.wait(30)
    assert run.returncode in JUDGED, run.stdout + run.stderr  # judged (the verdict is a test of its own)
    assert (sc_dir / "result.json").is_file(), f"status {run.returncode}: " + run.stdout + run.stderr
    logs = list(dump_dir.glob("candump-*.log"))
    assert len(logs) == 1
    return layout, read_json(ref_dir / "result.json"), read_json(sc_dir / "result.json"), logs[0], sc_dir, probe


def test_verdict_passes_with_zero_loss_and_agrees_with_the_in_process_run(paired):
    layout, ref, res, _, _, probe = paired
    _check_judged_as_the_facts_allow(layout, probe, res, ref)
    assert res["frames"]["rx_dropped_frames"] == 0 and res["frames"]["bench_imu_samples_missing"] == 0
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
    layout, _, res, candump_log, sc_dir, _ = paired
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
    layout, _, res, candump_log, sc_dir, probe = paired
    ok, why = kept_up(res, probe.speed)
    if not ok:  # the run's DUT outputs depend on how late its ticks ran: nothing to reproduce
        pytest.skip(f"{layout}: the run did not keep up at {probe.speed:g}x ({why}); {probe.line()}")
    src, dst = socketcan_session.channels[0], socketcan_session.channels[1]
    imu_log = _imu_only(candump_log, layout, tmp_path / "imu.log")
    # a fresh DUT shim on the other channel, with the run's own configuration, recorded by candump
    shim = [str(Path(sys.executable).with_name("dut-shim")), "--config", str(sc_dir / "run" / "dut-config.json"),
            "-i", "socketcan", "-c", dst, "--layout", layout, "--speed", repr(probe.speed)]
    shim += ["--fd"] if layout == "fd" else []
    dump = spawn_receiver(socketcan_session, ["candump", "-l", dst], dst, cwd=tmp_path)
    dut = spawn_receiver(socketcan_session, shim, dst)
    try:
        # canplayer keeps the log's timing (the original run's pace) and maps vcan0's frames to vcan1
        play = socketcan_session.run(["canplayer", "-I", str(imu_log), f"{dst}={src}"],
                                     timeout_s=_run_timeout_s(probe.speed))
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


def test_cangen_background_traffic_does_not_disturb_the_alignment(socketcan_session, tmp_path, probes):
    layout = "classic"  # one layout is enough: the load is on the bus, not in the layout
    probe = probes(layout)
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
        run = socketcan_session.run(_run_args(layout, tmp_path, channel=ch, speed=probe.speed),
                                    timeout_s=_run_timeout_s(probe.speed))
    finally:
        gen.stop(10, signal.SIGINT)
    assert run.returncode in JUDGED, run.stdout + run.stderr
    res = read_json(tmp_path / "result.json")
    stamps = [m.timestamp for m in can.LogReader(res["artifacts"]["log"]) if m.arbitration_id == BACKGROUND_ID]
    load = len(stamps) * WORST_CASE_FRAME_BITS / (stamps[-1] - stamps[0]) / BUS_BITRATE
    print(f"background: {len(stamps)} frames, {load:.0%} of a {BUS_BITRATE // 1000} kbit/s bus")
    _check_judged_as_the_facts_allow(layout, probe, res, ref)
    f = res["frames"]
    assert res["verdict"] == "pass" and (f["imu_samples_lost"], f["crc_errors"], f["counter_errors"]) == (0, 0, 0)
    for axis in ANGLES:
        d = wrap_pi(res["estimate"][axis] - ref["estimate"][axis])
        assert abs(d) <= LSB_RAD, f"{axis}: with background traffic {res['estimate'][axis]!r} vs " \
                                  f"{ref['estimate'][axis]!r}"  # same samples, same estimate (see above)
    # cangen -g 1 sends at most 1000 frames/s = 27 % of the bus; below 15 % the test did not load the
    # bus as stated (cangen itself is starved on a slow or loaded host): say so instead of passing
    if load < 0.15:
        pytest.skip(f"the alignment held, but cangen loaded the bus to only {load:.0%} (< 15 %) on this host; "
                    f"{probe.line()}")


def test_a_missing_channel_is_one_line_and_exit_status_2(socketcan_session, tmp_path):
    r = socketcan_session.run(_bench("run", "paper-fig6-8", "-i", "socketcan", "-c", "vcan9", "--out",
                                     str(tmp_path / "run")), timeout_s=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "vcan9" in r.stderr and "Traceback" not in r.stderr


DROP_READER = r"""
import json, os, sys, time
from dbc.engines import defer_mf4_engine; defer_mf4_engine()  # no MF4 here: python-can without asammdf (3 s in a guest)
import can
from bench.run.rx_socketcan import DropCountingReader
ch, go, rcvbuf = sys.argv[1], sys.argv[2], int(sys.argv[3])
r = DropCountingReader(ch, rcvbuf_bytes=rcvbuf)  # nothing drains the queue until it reads
print(json.dumps({"rcvbuf_bytes": r.rcvbuf_bytes}), flush=True)
while not os.path.exists(go):  # a recorder that falls behind: it reads only after the burst
    time.sleep(0.02)
n = 0
while r.recv(timeout=1.0) is not None:
    n += 1
print(json.dumps({"received": n, "dropped": r.rx_dropped_frames}), flush=True)
r.shutdown()
"""

BURST = r"""
import json, sys
from dbc.engines import defer_mf4_engine; defer_mf4_engine()  # no MF4 here: python-can without asammdf (3 s in a guest)
import can
ch, n = sys.argv[1], int(sys.argv[2])
bus = can.Bus(interface="socketcan", channel=ch)
sent = 0
for i in range(n):
    try:
        bus.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=i.to_bytes(4, "little") * 2), timeout=1.0)
        sent += 1
    except can.CanError:
        pass
bus.shutdown()
print(sent)
"""
BURST_FRAMES = 2000
TINY_RCVBUF_BYTES = 4096  # the kernel's floor is about this: a handful of frames, far below the burst


def test_a_recorder_that_falls_behind_counts_the_kernel_drops(socketcan_session, run_py, tmp_path):
    # Regression (issue 12, item 5): the bench's recorder lost 4,718 of 18,300 IMU frames in the
    # kernel's receive queue and nothing counted them. A reader with a tiny receive buffer that reads
    # only after a burst must count every frame it lost: received + dropped = sent, dropped > 0.
    ch = socketcan_session.channels[1]
    go = tmp_path / "go"
    reader = spawn_receiver(socketcan_session, [sys.executable, "-c", DROP_READER, ch, str(go),
                                                str(TINY_RCVBUF_BYTES)], ch)
    sent = int(run_py(BURST, ch, str(BURST_FRAMES)).stdout.strip())
    go.write_text("")
    assert reader.wait(120) == 0, reader.stderr
    lines = [json.loads(x) for x in reader.stdout.splitlines() if x.strip()]
    got = lines[-1]
    assert sent == BURST_FRAMES
    assert got["dropped"] > 0, f"{got} with a {lines[0]['rcvbuf_bytes']} byte receive buffer"
    assert got["received"] + got["dropped"] == sent, got


def _pid_of(session, argv0_name: str, marker: str) -> int:
    """The pid (where the channels are) of the one process run as argv0_name (directly or by its
    script's interpreter) with marker among its arguments."""
    code = ("import os, sys\n"
            "name, marker = sys.argv[1], sys.argv[2]\n"
            "for p in os.listdir('/proc'):\n"
            "    if p.isdigit():\n"
            "        try: a = open(f'/proc/{p}/cmdline', 'rb').read().split(b'\\0')\n"
            "        except OSError: continue\n"
            "        if any(x.decode(errors='replace').endswith(name) for x in a[:2]) and any(marker.encode() in x for x in a):\n"
            "            print(p)\n")
    r = session.run([sys.executable, "-c", code, argv0_name, marker], timeout_s=60)
    pids = [int(x) for x in r.stdout.split()]
    assert len(pids) == 1, f"{argv0_name} with {marker}: {pids}"
    return pids[0]


KILL_AFTER_SAMPLES = 150  # the emulator is killed once the bench's recording holds this many samples
# counted by their IMU_GYRO_X frames (one per sample, each with a new sample counter, so each is a
# sample the bench saw), not by lines: the DUT publishes from its start, and on a loaded host its
# INS frames alone can fill a line budget before the emulator's first sample arrives


def test_a_run_whose_emulator_dies_is_incomplete_and_does_not_pass(socketcan_session, tmp_path):
    # Regression (issue 12, item 6): a --duration 20 run ended at t_end 8.3 s with 8,661 of 12,200 IMU
    # frames and said PASS. Here the emulator is killed mid-run: result.json must still be written,
    # say how far the run got (t_end, samples seen of expected) and not pass.
    ch = socketcan_session.channels[0]
    out = tmp_path / "run"
    h = socketcan_session.spawn(_run_args("classic", tmp_path, channel=ch, speed=1.0))
    log = out / "frames.log"
    gyro_x = f" {ch} {dbc.load('classic').spec('IMU_GYRO_X').frame_id:03X}#".encode()
    deadline = time.monotonic() + 120
    while not (log.exists() and log.read_bytes().count(gyro_x) >= KILL_AFTER_SAMPLES):
        assert h.poll() is None, h.stderr
        assert time.monotonic() < deadline, "the run did not start recording in 120 s"
        time.sleep(0.1)
    pid = _pid_of(socketcan_session, "imu-emulator", str(out / "emulator-config.json"))
    socketcan_session.run(["kill", "-KILL", str(pid)], timeout_s=30)
    rc = h.wait(_run_timeout_s(1.0))
    res = read_json(tmp_path / "result.json")
    f = res["frames"]
    n_expected = int(DURATION_S * 100)  # 100 Hz IMU
    assert rc in JUDGED, h.stderr
    assert f["imu_samples_expected"] == n_expected
    assert KILL_AFTER_SAMPLES <= f["bench_imu_samples_seen"] < n_expected, f
    assert f["bench_imu_samples_missing"] == n_expected - f["bench_imu_samples_seen"]
    assert res["t_end_s"] < DURATION_S and res["run"]["imu_t_end_s"] < res["run"]["t_expected_s"] == DURATION_S
    assert res["run"]["emulator_exit_status"] == -9 and res["run"]["emulator_error"]
    assert res["verdict"] != "pass", res["reasons"]
    assert res["verdict"] == "inconclusive" and any("incomplete" in r for r in res["reasons"]), res["reasons"]
