"""The SocketCAN provider on a real kernel CAN stack: channels, python-can between processes,
can-utils as independent peers, a missing channel, the FPU state of guest processes, and the
zero-loss guarantee at the bench's nominal frame rate."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from bench import socketcan as sc
from bench.perf import socketcan as perf
from socketcan_helpers import read_json, spawn_receiver

pytestmark = pytest.mark.socketcan


def test_channels_are_up_vcan_fd_capable(socketcan_session):
    for ch in socketcan_session.channels:
        r = socketcan_session.run(["ip", "-details", "-json", "link", "show", "dev", ch], timeout_s=30)
        assert r.returncode == 0, r.stderr
        info = json.loads(r.stdout)[0]
        assert info["linkinfo"]["info_kind"] == "vcan"
        assert info["mtu"] == sc.CANFD_MTU  # CANFD_MTU: the interface accepts 64-byte FD frames
        assert info["txqlen"] == sc.TXQUEUELEN
        assert "UP" in info["flags"]


def _expected_frames():
    """Classic, extended-ID and FD (with BRS) frames with payloads that differ frame to frame."""
    out = []
    for i in range(100):
        out.append({"id": 0x100 + i, "ext": False, "fd": False, "brs": False, "data": bytes([i, 255 - i] * 4).hex()})
        out.append({"id": 0x1800000 + i, "ext": True, "fd": False, "brs": False, "data": bytes([i] * (i % 9)).hex()})
        out.append({"id": 0x200 + i, "ext": False, "fd": True, "brs": i % 2 == 0,
                    "data": bytes((i + k) % 256 for k in range(64)).hex()})
    return out


RECEIVER = r"""
from dbc.engines import defer_mf4_engine; defer_mf4_engine()  # no MF4 here: python-can without asammdf (3 s in a guest)
import can, json, sys
n, out, ch = int(sys.argv[1]), sys.argv[2], sys.argv[3]
bus = can.Bus(interface="socketcan", channel=ch, fd=True)
got = []
while len(got) < n:  # the senders start after it, each a Python start in the guest: tens of s on a loaded host
    m = bus.recv(timeout=120)
    if m is None:
        break
    got.append({"id": m.arbitration_id, "ext": m.is_extended_id, "fd": m.is_fd, "brs": m.bitrate_switch,
                "data": bytes(m.data).hex()})
bus.shutdown()
json.dump(got, open(out, "w"))
"""

SENDER = r"""
from dbc.engines import defer_mf4_engine; defer_mf4_engine()  # no MF4 here: python-can without asammdf (3 s in a guest)
import can, json, sys
frames, ch = json.load(open(sys.argv[1])), sys.argv[2]
bus = can.Bus(interface="socketcan", channel=ch, fd=True)
for f in frames:
    bus.send(can.Message(arbitration_id=f["id"], is_extended_id=f["ext"], is_fd=f["fd"], bitrate_switch=f["brs"],
                         data=bytes.fromhex(f["data"])))
bus.shutdown()
"""


def test_python_can_frames_cross_between_processes_exactly(socketcan_session, tmp_path):
    expected = _expected_frames()
    (tmp_path / "frames.json").write_text(json.dumps(expected))
    ch = socketcan_session.channels[0]
    rx = spawn_receiver(socketcan_session, [sys.executable, "-c", RECEIVER, str(len(expected)),
                                            str(tmp_path / "got.json"), ch], ch)
    tx = socketcan_session.run([sys.executable, "-c", SENDER, str(tmp_path / "frames.json"), ch], timeout_s=120)
    assert tx.returncode == 0, tx.stderr
    assert rx.wait(120) == 0, rx.stderr
    assert read_json(tmp_path / "got.json") == expected  # IDs, flags, data and order, frame for frame


def test_channels_are_separate_buses(socketcan_session, tmp_path):
    a, b = socketcan_session.channels[:2]
    rx = spawn_receiver(socketcan_session, [sys.executable, "-c", RECEIVER, "1", str(tmp_path / "got.json"), b], b)
    frames = [{"id": 0x10, "ext": False, "fd": False, "brs": False, "data": "aa"},
              {"id": 0x11, "ext": False, "fd": False, "brs": False, "data": "bb"}]
    (tmp_path / "on_a.json").write_text(json.dumps(frames[:1]))
    (tmp_path / "on_b.json").write_text(json.dumps(frames[1:]))
    for f, ch in (("on_a.json", a), ("on_b.json", b)):  # a's frame first: b must not see it
        assert socketcan_session.run([sys.executable, "-c", SENDER, str(tmp_path / f), ch], timeout_s=60).returncode == 0
    assert rx.wait(60) == 0, rx.stderr
    assert read_json(tmp_path / "got.json") == frames[1:]


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_candump_log_records_a_cangen_burst(socketcan_session, tmp_path, fd):
    ch = socketcan_session.channels[1]
    n, gap_ms = 200, 2.0
    dump = spawn_receiver(socketcan_session, ["candump", "-l", ch], ch, cwd=tmp_path)
    gen = ["cangen", ch, "-n", str(n), "-g", str(gap_ms), "-I", "321", "-D", "i"]
    gen += ["-f", "-b", "-L", "64"] if fd else ["-L", "8"]
    r = socketcan_session.run(gen, timeout_s=120)
    assert r.returncode == 0, r.stderr
    dump.interrupt()  # candump closes its log on SIGINT
    assert dump.wait(30) == 0, dump.stderr
    logs = list(tmp_path.glob("candump-*.log"))
    assert len(logs) == 1
    frames = perf.parse_candump_log(logs[0].read_text())
    assert len(frames) == n
    length = 64 if fd else 8
    for k, (t_s, chan, ident, data, is_fd) in enumerate(frames):
        assert (chan, ident, is_fd, len(data)) == (ch, 0x321, fd, length)
        # cangen -D i: the first payload byte counts frames (mod 256), the rest stay zero
        assert data == bytes([k % 256]) + bytes(length - 1)
    # python-can's reader of the candump format sees the same frames
    again = list(can.LogReader(str(logs[0])))
    assert [(m.arbitration_id, bytes(m.data), m.is_fd) for m in again] == [(f[2], f[3], f[4]) for f in frames]
    st = perf.period_stats([f[0] for f in frames], gap_ms)
    # cangen sleeps gap_ms after each frame, so no period can be shorter than the gap; the kernel
    # receive timestamps have 1 us resolution
    assert st.n == n - 1 and st.mean_ms >= gap_ms - 1e-3


PROBE_MISSING = r"""
from dbc.engines import defer_mf4_engine; defer_mf4_engine()  # no MF4 here: python-can without asammdf (3 s in a guest)
import can, sys
try:
    can.Bus(interface="socketcan", channel=sys.argv[1])
except OSError as e:
    print(type(e).__name__, e.errno)
else:
    print("opened")
"""


def test_a_missing_channel_is_enodev(run_py):
    r = run_py(PROBE_MISSING, "vcan9")
    assert r.stdout.split() == ["OSError", str(errno.ENODEV)]


FP_WORK = r"""
import numpy as np
x = np.sin(np.arange(200_000) * 1e-3)
for _ in range(120):
    x = np.sqrt(x * x + 1.0) - 0.5 + np.exp(-x * x) * 1e-3
print(float(x.sum()).hex(), float(np.linalg.norm(x)).hex())
"""


def test_floating_point_state_survives_context_switches(socketcan_session):
    # Two FP-heavy processes at once force the guest's scheduler to switch between them, i.e. to save
    # and restore their vector registers (through the XSTATE shim where the host needs it). The
    # same numpy on the same CPU gives the same bits natively, so the comparison is exact.
    env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    host = subprocess_run([sys.executable, "-c", FP_WORK], env)
    hs = [socketcan_session.spawn([sys.executable, "-c", FP_WORK], env=env) for _ in range(2)]
    for h in hs:
        assert h.wait(300) == 0, h.stderr
        assert h.stdout == host


def subprocess_run(argv, env):
    import subprocess

    r = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_zero_loss_at_the_nominal_frame_rate(socketcan_session):
    # The classic layout at 100 Hz carries 6 IMU frames per sample plus IMU_STATUS and 8 INS
    # messages at 10 Hz: 690 frames/s at 1x, so 1500 frames/s covers the tier's runs at 2x.
    # Three receivers (DUT shim, recorder, candump) must see every frame of a 2 s burst.
    p = perf.measure_rate(socketcan_session, rate_hz=1500, duration_s=2.0, receivers=3)
    assert p.sent == 3000
    assert p.received == (3000, 3000, 3000) and p.lost == (0, 0, 0), p.line()


IMU_BENCH = str(Path(sys.executable).with_name("imu-bench"))


def _vcan(*args, timeout=120, **kw):
    return subprocess.run([IMU_BENCH, "vcan", *args], capture_output=True, text=True, timeout=timeout, **kw)


def test_cli_exec_runs_a_command_where_the_channels_are(socketcan_session, tmp_path):
    # a one-off provider of its own (natively: the same host channels)
    r = _vcan("exec", "--state-dir", str(tmp_path / "none"), "--",
              "sh", "-c", "ip -br link show dev vcan0 >/dev/null && echo out && echo err >&2 && exit 3")
    assert (r.returncode, r.stdout, r.stderr) == (3, "out\n", "err\n")


def test_cli_up_exec_down_share_one_set_of_channels(socketcan_session, tmp_path):
    if socketcan_session.kind == "native" and os.geteuid() != 0:
        pytest.skip("native 'vcan up' needs root")
    state = str(tmp_path / "state")
    chans = ["-c", "vcan5", "-c", "vcan6"]  # not the session's channels: 'down' deletes native ones
    up = _vcan("up", "--state-dir", state, *chans)
    assert up.returncode == 0, up.stderr
    try:
        # two separate exec calls see each other's frames: candump in one, cangen in another
        dump = subprocess.Popen([IMU_BENCH, "vcan", "exec", "--state-dir", state, "--", "candump", "-L", "-n", "5",
                                 "vcan6,333:7FF"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while True:  # wait until candump's socket is registered, then send
            n = _vcan("exec", "--state-dir", state, "--", "sh", "-c", "cat /proc/net/can/rcvlist_fil")
            if any(line.split()[:2] == ["vcan6", "333"] for line in n.stdout.splitlines()):
                break
            assert time.monotonic() < deadline and dump.poll() is None, dump.stderr.read() if dump.poll() else "?"
            time.sleep(0.1)
        gen = _vcan("exec", "--state-dir", state, "--", "cangen", "vcan6", "-n", "5", "-g", "2", "-I", "333",
                    "-L", "8", "-D", "i")
        assert gen.returncode == 0, gen.stderr
        out, err = dump.communicate(timeout=60)
        assert dump.returncode == 0, err
        frames = perf.parse_candump_log(out)
        assert [(f[1], f[2], f[3][0]) for f in frames] == [("vcan6", 0x333, k) for k in range(5)]
    finally:
        down = _vcan("down", "--state-dir", state, *chans)
    assert down.returncode == 0, down.stderr


def test_cli_up_boots_its_own_guest_over_a_planted_state_and_exec_keeps_secrets_out(socketcan_session, tmp_path):
    # issue 13: a state.json planted in the state directory, naming an unrelated process, made
    # `up` report "already running"; `exec` handed the guest (and its spool file) every variable
    if socketcan_session.kind != "uml":
        pytest.skip("the background guest is the user-mode Linux provider's")
    state = tmp_path / "state"
    state.mkdir(mode=0o700)
    stranger = subprocess.Popen(["sleep", "120"], start_new_session=True)
    chans = ["-c", "vcan7"]
    try:
        (state / "state.json").write_text(json.dumps({"uml_pid": stranger.pid, "binary": "/usr/bin/linux.uml",
                                                      "version": "6.1", "channels": ["vcan7"],
                                                      "python": sys.executable}))
        up = _vcan("up", "--state-dir", str(state), *chans)
        assert up.returncode == 0 and "booted in" in up.stdout and "already running" not in up.stdout, up
        assert "not trusting" in up.stderr and stranger.poll() is None
        env = {**os.environ, "IMU_TEST_SECRET_TOKEN": "hunter2", "IMU_BENCH_PASSED": "yes"}
        r = _vcan("exec", "--state-dir", str(state), "--", "sh", "-c",
                  'echo "${IMU_TEST_SECRET_TOKEN-unset} ${IMU_BENCH_PASSED-unset}"', env=env)
        assert (r.returncode, r.stdout) == (0, "unset yes\n"), r.stderr
    finally:
        down = _vcan("down", "--state-dir", str(state), *chans)
        stranger.kill()
        stranger.wait(10)
    assert down.returncode == 0 and "halted" in down.stdout, down
    assert sorted(p.name for p in state.iterdir() if not p.name.startswith("uml-xstate-")) == []


def test_the_sessions_guest_runs_at_its_host_niceness(socketcan_session):
    """The test session's guest runs at GUEST_HOST_NICE on the host where permitted (root), so its
    paced runs are served before the rest of the suite; elsewhere at the default."""
    from bench.socketcan.fixtures import GUEST_HOST_NICE

    if socketcan_session.kind != "uml":
        pytest.skip(f"a {socketcan_session.kind} provider has no guest")
    got = os.getpriority(os.PRIO_PROCESS, socketcan_session.guest.pid)
    assert got == (GUEST_HOST_NICE if os.geteuid() == 0 else os.getpriority(os.PRIO_PROCESS, 0)), got
