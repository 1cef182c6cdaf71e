"""The SocketCAN provider's measurements, pytest plugin and command line without a kernel CAN stack: candump
parsing and period statistics (bench.perf.socketcan), the plugin's policies (bench.socketcan.fixtures) and
INS-frame assertions, and the `imu-bench vcan` command line. (Native vcan, the UML path and the guest's
command server: test_socketcan_native.py, test_socketcan_uml.py, test_socketcan_guest_server.py.)"""

from __future__ import annotations

import json
import math
import os
import stat
import subprocess
import sys
from pathlib import Path

import can
import pytest

import dbc
from bench import pytest_plugin as plugin
from bench import socketcan as sc
from bench.perf import socketcan as perf
from bench.socketcan import fixtures


IMU_BENCH = str(Path(sys.executable).parent / "imu-bench")


@pytest.fixture(autouse=True)
def _private_vcan_state(tmp_path, monkeypatch):
    """`imu-bench vcan` children of these tests keep state in tmp_path, never in the shared default."""
    from bench.socketcan import trust as socketcan_trust

    monkeypatch.setenv(socketcan_trust.ENV_STATE_DIR, str(tmp_path / "vcan-state"))


# ============================================================================= candump logs and periods
def test_parse_candump_log_classic_fd_and_empty_frames():
    text = ("(1700000000.000100) vcan0 123#DEADBEEF\n"
            "(1700000000.010200) vcan0 1ABCDEF0##1" + "00" * 12 + "\n"
            "(1700000000.020300) vcan1 7FF#\n"
            "garbage line\n")
    got = perf.parse_candump_log(text)
    assert got == [(1700000000.0001, "vcan0", 0x123, bytes.fromhex("DEADBEEF"), False),
                   (1700000000.0102, "vcan0", 0x1ABCDEF0, bytes(12), True),
                   (1700000000.0203, "vcan1", 0x7FF, b"", False)]


def test_period_stats_by_hand():
    # periods 10, 10, 12, 8 ms: mean 10, population std sqrt((0+0+4+4)/4) = sqrt(2)
    ts = [0.0, 0.010, 0.020, 0.032, 0.040]
    st = perf.period_stats(ts, 10.0)
    assert st.n == 4
    assert st.mean_ms == pytest.approx(10.0, abs=1e-9)  # float sums of ms: far below 1 ns
    assert st.std_ms == pytest.approx(math.sqrt(2.0), abs=1e-9)
    assert st.p50_ms == pytest.approx(10.0, abs=1e-9)  # nearest rank: 2nd of [8, 10, 10, 12]
    assert st.p99_ms == pytest.approx(12.0, abs=1e-9) and st.max_ms == pytest.approx(12.0, abs=1e-9)
    with pytest.raises(ValueError):
        perf.period_stats([0.0, 1.0], 1.0)


def test_rate_probe_sustained_needs_zero_loss_and_the_pace():
    base = dict(rate_hz=1000.0, fd=False, sent=3000, received=(3000, 3000), lost=(0, 0), sender_late_p99_ms=0.1,
                sender_late_max_ms=1.0, achieved_hz=999.0)
    assert perf.RateProbe(**base).sustained
    assert not perf.RateProbe(**{**base, "lost": (0, 1)}).sustained
    assert not perf.RateProbe(**{**base, "received": (3000, 2999)}).sustained
    assert not perf.RateProbe(**{**base, "achieved_hz": 900.0}).sustained  # below 98 % of the pace


# ============================================================================= the pytest plugin
class _Config:
    def __init__(self, **opts):
        self.opts = opts

    def getoption(self, name):
        return self.opts.get(name)


@pytest.mark.parametrize("ci, allow, outcome", [("", "", "skip"), ("true", "", "fail"), ("true", "1", "skip"),
                                                 ("false", "", "skip")])
def test_unavailable_skips_outside_ci_and_fails_in_ci(monkeypatch, ci, allow, outcome):
    monkeypatch.setenv(fixtures.ENV_CI, ci)
    monkeypatch.setenv(fixtures.ENV_ALLOW_NONE, allow)
    expected = pytest.fail.Exception if outcome == "fail" else pytest.skip.Exception
    with pytest.raises(expected, match="no vcan here"):
        fixtures._unavailable("no vcan here")


def test_real_channel_from_options_and_environment(monkeypatch):
    for v in (fixtures.ENV_INTERFACE, fixtures.ENV_CHANNEL, fixtures.ENV_BITRATE):
        monkeypatch.delenv(v, raising=False)
    assert fixtures.real_channel_from_config(_Config()) is None
    ch = fixtures.real_channel_from_config(_Config(can_interface="pcan", can_channel="PCAN_USBBUS1", can_bitrate=500000))
    assert ch.cli_args() == ["-i", "pcan", "-c", "PCAN_USBBUS1", "-b", "500000"] and not ch.from_provider
    monkeypatch.setenv(fixtures.ENV_INTERFACE, "kvaser")
    monkeypatch.setenv(fixtures.ENV_CHANNEL, "0")
    assert fixtures.real_channel_from_config(_Config()).bus_kwargs() == {"interface": "kvaser", "channel": "0"}
    monkeypatch.setenv(fixtures.ENV_BITRATE, "fast")
    with pytest.raises(pytest.UsageError, match="IMU_BENCH_CAN_BITRATE must be an integer bit rate, got 'fast'"):
        fixtures.real_channel_from_config(_Config())
    monkeypatch.delenv(fixtures.ENV_CHANNEL)
    monkeypatch.delenv(fixtures.ENV_BITRATE)
    with pytest.raises(pytest.UsageError, match="a channel is needed"):
        fixtures.real_channel_from_config(_Config())


def test_real_channel_from_python_can_configuration(monkeypatch, tmp_path):
    monkeypatch.setenv(fixtures.ENV_INTERFACE, "config")
    monkeypatch.delenv(fixtures.ENV_CHANNEL, raising=False)
    monkeypatch.delenv(fixtures.ENV_BITRATE, raising=False)
    monkeypatch.setenv("CAN_INTERFACE", "pcan")
    monkeypatch.setenv("CAN_CHANNEL", "PCAN_USBBUS2")
    monkeypatch.setenv("CAN_BITRATE", "250000")
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.canrc
    monkeypatch.chdir(tmp_path)  # no can.ini
    ch = fixtures.real_channel_from_config(_Config())
    assert (ch.interface, ch.channel, ch.bitrate) == ("pcan", "PCAN_USBBUS2", 250000)


def _ins_log(path: Path, layout: str, records, state=3) -> Path:
    """A recorded log with INS_STATE and ins_attitude frames for (SampleCounter, roll, pitch, heading)."""
    c = dbc.load(layout)
    enc = c.encoder()
    with can.Logger(str(path)) as log:
        for i, (k, roll, pitch, heading) in enumerate(records):
            t = 1.0 + 0.01 * i
            st = {n: 0 for n in c.stream_signals("ins_state")}
            st.update(SampleCounter=k, AlignState=state, ElapsedTime=0.01 * i)
            log(enc.encode_stream("ins_state", st, timestamp=t)[0])
            for f in enc.encode_stream("ins_attitude", {"SampleCounter": k, "Roll": roll, "Pitch": pitch,
                                                        "Heading": heading}, timestamp=t):
                log(f)
    return path


@pytest.mark.parametrize("layout", ["classic", "fd"])
def test_decode_ins_log_takes_the_last_complete_record(tmp_path, layout):
    log = _ins_log(tmp_path / "r.log", layout, [(1, 0.1, 0.2, 0.3), (2, 1e-4, -2e-4, 6.2)])
    final = plugin.decode_ins_log(log)
    assert final.layout == layout and final.sample_counter == 2 and final.align_state_name == "aligned"
    # the wire carries 1e-8 rad per LSB: decoding is exact to half an LSB
    assert final.roll_rad == pytest.approx(1e-4, abs=0.5e-8)
    assert final.pitch_rad == pytest.approx(-2e-4, abs=0.5e-8)
    assert final.heading_rad == pytest.approx(6.2, abs=0.5e-8)
    assert final.ins_attitude_records == 2 and final.ins_state_frames == 2


def test_decode_ins_log_ignores_an_incomplete_classic_record(tmp_path):
    log = _ins_log(tmp_path / "r.log", "classic", [(1, 0.1, 0.2, 0.3), (2, 0.4, 0.5, 0.6)])
    frames = list(can.LogReader(str(log)))
    heading_id = dbc.load("classic").spec("INS_HEADING").frame_id
    with can.Logger(str(tmp_path / "cut.log")) as out:
        for f in frames[:-1]:
            assert f.arbitration_id != heading_id or f is not frames[-1]
            out(f)
    assert frames[-1].arbitration_id == heading_id  # the log ends with record 2's heading frame: now missing
    final = plugin.decode_ins_log(tmp_path / "cut.log")
    assert final.sample_counter == 1 and final.roll_rad == pytest.approx(0.1, abs=0.5e-8)


def test_decode_ins_records_keeps_the_first_output_of_each_sample(tmp_path):
    # sample 2 is published twice: computed as FINE, then held and re-sent as FAULT (IMU gone)
    log = _ins_log(tmp_path / "a.log", "classic", [(1, 0.1, 0.2, 0.3), (2, 0.4, 0.5, 0.6)], state=2)
    held = _ins_log(tmp_path / "b.log", "classic", [(2, 0.7, 0.8, 0.9)], state=4)
    with can.Logger(str(tmp_path / "both.log")) as out:
        for f in list(can.LogReader(str(log))) + list(can.LogReader(str(held))):
            out(f)
    recs = plugin.decode_ins_records(tmp_path / "both.log")
    assert sorted(recs) == [1, 2]
    assert recs[2].align_state_name == "fine" and recs[2].roll_rad == pytest.approx(0.4, abs=0.5e-8)
    assert plugin.decode_ins_log(tmp_path / "both.log").align_state_name == "fault"  # the last word
    # the run's output for its last sample: what it computed, not the repeat held after the IMU stopped
    final = plugin.decode_ins_log(tmp_path / "both.log", held_repeats=False)
    assert final.align_state_name == "fine" and final.sample_counter == 2
    assert final.roll_rad == pytest.approx(0.4, abs=0.5e-8)
    truth = {"roll_rad": 0.4, "pitch_rad": 0.5, "heading_rad": 0.6}
    plugin.check_ins(tmp_path / "both.log", truth=truth, roll_rad=1e-8, pitch_rad=1e-8, heading_rad=1e-8)
    # negative control: a DUT that computed FAULT from its last sample fails check_ins
    with pytest.raises(AssertionError, match="final AlignState 'fault'"):
        plugin.check_ins(held, truth=truth, roll_rad=1.0, pitch_rad=1.0, heading_rad=1.0)


def test_check_ins_passes_within_and_fails_beyond_tolerance(tmp_path):
    log = _ins_log(tmp_path / "r.log", "classic", [(5, 1e-5, -1e-5, 2e-3)])
    truth = {"roll_rad": 0.0, "pitch_rad": 0.0, "heading_rad": 0.0}
    plugin.check_ins(log, truth=truth, roll_rad=2e-5, pitch_rad=2e-5, heading_rad=3e-3)
    with pytest.raises(AssertionError, match=r"heading_rad error = \+2\.000e-03 exceeds 1\.000e-03"):
        plugin.check_ins(log, truth=truth, roll_rad=2e-5, pitch_rad=2e-5, heading_rad=1e-3)
    with pytest.raises(AssertionError, match="final AlignState 'aligned' \\(3\\), expected 'fine'"):
        plugin.check_ins(log, truth=truth, roll_rad=1, pitch_rad=1, heading_rad=1, state="fine")
    plugin.check_ins(log, truth=truth, roll_rad=1, pitch_rad=1, heading_rad=1, state=None)
    fault = _ins_log(tmp_path / "f.log", "classic", [(5, 0.0, 0.0, 0.0)], state=4)
    with pytest.raises(AssertionError, match="expected 'fine' or 'aligned'"):  # the default: converged
        plugin.check_ins(fault, truth=truth, roll_rad=1, pitch_rad=1, heading_rad=1)
    with pytest.raises(AssertionError, match="no tolerance for roll_rad"):
        plugin.check_ins(log, truth=truth)


def test_check_ins_wraps_heading_across_north(tmp_path):
    # estimate 2 pi - 1e-3 against truth 1e-3: the error is -2e-3, not ~2 pi
    log = _ins_log(tmp_path / "r.log", "fd", [(9, 0.0, 0.0, 2 * math.pi - 1e-3)])
    truth = {"roll_rad": 0.0, "pitch_rad": 0.0, "heading_rad": 1e-3}
    plugin.check_ins(log, truth=truth, roll_rad=1e-7, pitch_rad=1e-7, heading_rad=2.1e-3)
    with pytest.raises(AssertionError, match=r"heading_rad error = -2\.000e-03"):
        plugin.check_ins(log, truth=truth, roll_rad=1e-7, pitch_rad=1e-7, heading_rad=1.9e-3)


def test_check_ins_without_tolerances_is_the_oracles_check_around_the_prediction(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    # the estimate carries the predicted steady-state error (-21 urad roll) plus 0.3 urad
    _ins_log(out / "frames.log", "classic", [(3, -20.7e-6, 27e-6, 0.0)])
    result = {"truth": {"roll_rad": 0.0, "pitch_rad": 0.0, "heading_rad": 0.0},
              "predicted": {"roll_rad": -21e-6, "pitch_rad": 27e-6, "heading_rad": 0.0},
              "tolerance": {"roll_rad": 5e-7, "pitch_rad": 5e-7, "heading_rad": 1e-3},
              "artifacts": {"log": "frames.log"}}
    run = plugin.ScenarioRun(argv=[], returncode=0, stdout="", stderr="", out_dir=out, json_path=out / "r.json",
                             result=result)
    assert plugin.check_ins(run).sample_counter == 3  # 0.3 urad from the prediction: inside 0.5 urad
    plugin.check_ins(out / "frames.log", result=result)  # the same from a log path and the result
    with pytest.raises(AssertionError, match="roll_rad error = -2.070e-05 exceeds 1.000e-05"):
        plugin.check_ins(run, roll_rad=1e-5)  # an accuracy spec: against the truth, not the prediction
    tight = dict(result, tolerance={"roll_rad": 2e-7, "pitch_rad": 5e-7, "heading_rad": 1e-3})
    with pytest.raises(AssertionError, match=r"roll_rad error -2\.070e-05 minus the predicted -2\.100e-05 = "
                                             r"\+3\.000e-07 exceeds 2\.000e-07"):
        plugin.check_ins(out / "frames.log", result=tight)


@pytest.mark.slow  # inner pytest sessions (about 5 s of CPU)
def test_marked_test_skips_or_fails_with_the_reason(tmp_path):
    if sc.detect().kind == "native":
        pytest.skip("native vcan here: forcing an unavailable provider needs a machine without it")
    (tmp_path / "test_inner.py").write_text("import pytest\n\n@pytest.mark.socketcan\ndef test_x():\n    pass\n")
    base = {k: v for k, v in os.environ.items() if k not in (fixtures.ENV_CI, fixtures.ENV_ALLOW_NONE)}
    base[fixtures.ENV_PROVIDER] = "native"  # unavailable here: the marker's session must skip or fail
    argv = [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", str(tmp_path / "test_inner.py")]
    r = subprocess.run(argv, cwd=tmp_path, env=base, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "1 skipped" in r.stdout and "native vcan unavailable" in r.stdout, r.stdout
    r = subprocess.run(argv, cwd=tmp_path, env={**base, fixtures.ENV_CI: "true"}, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1 and "SocketCAN tier required in CI" in r.stdout, r.stdout
    r = subprocess.run(argv, cwd=tmp_path, env={**base, fixtures.ENV_CI: "true", fixtures.ENV_ALLOW_NONE: "1"},
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "1 skipped" in r.stdout, r.stdout


RECORDING_CONFTEST = """
import json, os
import bench.socketcan as socketcan
from bench.errors import SocketCANUnavailable

LOG = os.environ["RECORDED_SESSIONS"]

def note(**kw):
    with open(LOG, "a") as f:
        f.write(json.dumps(kw) + "\\n")

class Recorder:
    channels = ("vcan0", "vcan1")

    def __init__(self, channels, **kw):
        self.work_dir = kw.get("work_dir")
        note(event="init", work_dir=None if self.work_dir is None else str(self.work_dir))

    def start(self):
        note(event="start")
        if os.environ.get("FAIL_START"):
            raise SocketCANUnavailable("the guest did not boot (recorded)")
        return self

    def close(self):
        note(event="close")

socketcan.SocketCANSession = Recorder
"""

INNER_TESTS = """
import pytest

@pytest.mark.socketcan
def test_a(socketcan_session):
    assert socketcan_session.work_dir is not None

@pytest.mark.socketcan
def test_b(socketcan_session):
    pass
"""


@pytest.mark.slow  # an inner pytest session each (about 2 s of CPU)
@pytest.mark.parametrize("fail_start", [False, True])
def test_the_session_state_is_the_test_sessions_own_and_is_closed_at_its_end(tmp_path, fail_start):
    # hermetic: the provider's state directory is a fresh one of this test session (tmp_path_factory),
    # never the shared default where a guest left by anything else could be found; one session for
    # all tests, closed (the guest halted) when the test session ends, also after a failed start
    (tmp_path / "conftest.py").write_text(RECORDING_CONFTEST)
    (tmp_path / "test_inner.py").write_text(INNER_TESTS)
    log, basetemp = tmp_path / "sessions.jsonl", tmp_path / "basetemp"
    env = {k: v for k, v in os.environ.items() if k not in (fixtures.ENV_CI, fixtures.ENV_INTERFACE)}
    env.update(RECORDED_SESSIONS=str(log), FAIL_START="1" if fail_start else "")
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", f"--basetemp={basetemp}",
                        "test_inner.py"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and ("2 skipped" if fail_start else "2 passed") in r.stdout, r.stdout + r.stderr
    events = [json.loads(line) for line in log.read_text().splitlines()]
    assert [e["event"] for e in events] == ["init", "start", "close"], events
    state = Path(events[0]["work_dir"])
    assert state.parent == basetemp and state.name.startswith("vcan-state"), state
    assert stat.S_IMODE(state.stat().st_mode) == 0o700


# ============================================================================= imu-bench vcan
def _cli(*args, timeout=60):
    return subprocess.run([IMU_BENCH, "vcan", *args], capture_output=True, text=True, timeout=timeout)


def test_cli_status_names_the_provider_and_why():
    r = _cli("status")
    assert r.returncode in (0, 2)
    kind, _, reason = r.stdout.splitlines()[0].partition(": ")
    assert kind == sc.detect().kind and reason


@pytest.mark.parametrize("args, message", [
    (("exec",), "exec needs a command"),
    (("exec", "--"), "exec needs a command"),
    (("exec", "-c", "no/slash", "--", "true"), "--channel must be 1..15 characters"),
    (("exec", "--timeout", "0", "--", "true"), "--timeout must be > 0 s, got 0.0"),
    (("bench", "--rates", "3000,1000"), "--rates must be positive and ascending"),
    (("bench", "--receivers", "0"), "--receivers must be in 1..8, got 0"),
])
def test_cli_bad_input_is_one_line_and_status_2(args, message):
    r = _cli(*args)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and message in r.stderr and "Traceback" not in r.stderr


def test_the_operator_example_in_the_docs_uses_only_real_fixtures():
    # docs/hil-tests.md's example is meant to be copied: it must compile and ask only for fixtures
    # that the plugin (or pytest itself) provides. (Running it is what the SocketCAN tier does.)
    import ast
    import re

    text = (Path(__file__).resolve().parents[2] / "docs" / "hil-tests.md").read_text()
    code = re.search(r"```python\n(# tests/test_ins_alignment.py.*?)```", text, re.S).group(1)
    tree = ast.parse(code)
    provided = {"socketcan_session", "socketcan_channel", "run_scenario", "assert_ins", "tmp_path"}
    tests = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name.startswith("test_")]
    assert len(tests) == 2  # the run judged two ways, and candump as an independent peer
    for fn in tests:
        assert {a.arg for a in fn.args.args} <= provided, fn.name
    for name in provided - {"tmp_path"}:
        assert callable(getattr(plugin, name)), name
