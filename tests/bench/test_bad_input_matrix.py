"""The bad-input matrix: well over 120 distinct bad inputs through the real CLI, in process.

Every case runs ``bench.cli.main.main(argv)`` (the function behind the ``imu-bench`` console script)
in a private working directory and asserts: exit status 2, exactly one line on stderr, that line
names the setting and the bad value (the needles), and no exception escaped (an escaped exception
is what a console user sees as a traceback). argparse's own refusals leave through SystemExit(2),
which the console script turns into status 2 without a traceback. The processes-level view (the
console entry points themselves, and those of its imu-bench cases that only check an input, in
process) is tests/bench/test_bad_input.py; the two sets do not repeat each other. ``test_figures`` reports the number of cases tried and tracebacks seen.

Classes: scenario files (rate rule, name as a path, nesting, non-finite values, fault
parameters against the DBC, the run window, size bounds, types and ranges), command-line values
of run, replay and record, outputs that would clobber inputs, DBC files, logs of every format,
run folders, stimulus files and DUT configurations.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import can
import pytest

import dbc
from bench.cli import main as cli
from bench.run import wiring
from bench.scenario import load_scenario

BASE = '[site]\nlatitude_deg = 36.37\n[alignment]\ninitial = "given"\nfine_s = 2.0\n'
FIGURES = {"tried": 0, "tracebacks": 0, "failed": []}


def fault(body: str) -> str:
    return BASE + "[[faults]]\n" + body + "\n"


# (case id, scenario text, needles): each runs `imu-bench run FILE --out DIR -q --no-plot`
SCENARIOS = [
    # the rate rule: whole samples per 100 ms IMU_STATUS cycle
    ("rate 55", BASE + "[imu]\nrate_hz = 55\n", ["imu.rate_hz", "got 55"]),
    ("rate 75", BASE + "[imu]\nrate_hz = 75\n", ["imu.rate_hz", "got 75"]),
    ("rate 99.5", BASE + "[imu]\nrate_hz = 99.5\n", ["imu.rate_hz", "got 99.5"]),
    ("rate 105", BASE + "[imu]\nrate_hz = 105\n", ["imu.rate_hz", "got 105"]),
    ("rate 55 fd", BASE + '[imu]\nrate_hz = 55\nlayout = "fd"\n', ["imu.rate_hz", "imu_fd.dbc", "got 55"]),
    ("rate 1005", BASE + "[imu]\nrate_hz = 1005\n", ["imu.rate_hz must be in 50..1000", "1005"]),
    ("rate bool", BASE + "[imu]\nrate_hz = true\n", ["imu.rate_hz must be a number", "True"]),
    # the name becomes the run directory
    ("name dotdot path", 'name = "../../../../tmp/x/evil"\n' + BASE, ["name", "../../../../tmp/x/evil"]),
    ("name absolute", 'name = "/tmp/abs"\n' + BASE, ["name", "/tmp/abs"]),
    ("name NUL", 'name = "a\\u0000b"\n' + BASE, ["name", "a\\x00b", "NUL"]),
    ("name leading dot", 'name = ".hidden"\n' + BASE, ["name", ".hidden"]),
    ("name leading dash", 'name = "-rf"\n' + BASE, ["name", "-rf"]),
    ("name backslash", 'name = "a\\\\b"\n' + BASE, ["name", "separator"]),
    ("name too long", f'name = "{"x" * 65}"\n' + BASE, ["name", "longer than 64"]),
    ("name space", 'name = "a b"\n' + BASE, ["name", "'a b'"]),
    ("name dotdot", 'name = ".."\n' + BASE, ["name", "'..'"]),
    ("name a..b", 'name = "a..b"\n' + BASE, ["name", "a..b"]),
    ("name colon", 'name = "a:b"\n' + BASE, ["name", "':'"]),
    ("name non-ascii", 'name = "caf\\u00e9"\n' + BASE, ["name", "caf"]),
    ("name newline", 'name = "a\\nb"\n' + BASE, ["name", "a\\nb"]),
    ("name number", "name = 3\n" + BASE, ["name must be a string", "3"]),
    ("name empty", 'name = ""\n' + BASE, ["name"]),
    # nesting
    ("nesting 5000 arrays", "a = " + "[" * 5000 + "]" * 5000 + "\n", ["nested", "8"]),
    ("nesting 5000 tables", "a = " + "{b = " * 5000 + "1" + "}" * 5000 + "\n", ["nested", "8"]),
    ("nesting 9 tables", "[" + ".".join("abcdefghi") + "]\nx = 1\n" + BASE, ["a.b.c.d.e.f.g.h", "nested 9 levels"]),
    ("nesting in a fault", fault('kind = "drop"\nstart_s = 1.0\nx = [[[[[[[[1]]]]]]]]'), ["faults[0].x", "nested"]),
    # non-finite values
    ("latitude nan", BASE.replace("36.37", "nan"), ["site.latitude_deg must be finite", "nan"]),
    ("latitude inf", BASE.replace("36.37", "inf"), ["site.latitude_deg must be finite", "inf"]),
    ("latitude -inf", BASE.replace("36.37", "-inf"), ["site.latitude_deg must be finite", "-inf"]),
    ("duration_s inf", BASE + "[run]\nduration_s = inf\n", ["run.duration_s must be finite", "inf"]),
    ("fine_s nan", BASE.replace("fine_s = 2.0", "fine_s = nan"), ["alignment.fine_s must be finite", "nan"]),
    ("bias inf", BASE + "[imu.gyro]\nbias_dph = [inf, 0, 0]\n", ["imu.gyro.bias_dph[0] must be finite", "inf"]),
    ("fault start inf", fault('kind = "drop"\nstart_s = inf'), ["faults[0].start_s must be finite", "inf"]),
    ("fault duration nan", fault('kind = "drop"\nstart_s = 1.0\nduration_s = nan'),
     ["faults[0].duration_s must be finite", "nan"]),
    # fault parameters against the payload and the CRC (from the DBC), the run window
    ("corrupt bit 500", fault('kind = "corrupt"\nstart_s = 1.0\ncount = 1\nbit = 500'), ["faults[0].bit must be < 64", "500"]),
    ("corrupt bit 64", fault('kind = "corrupt"\nstart_s = 1.0\ncount = 1\nbit = 64'), ["faults[0].bit must be < 64", "64"]),
    ("corrupt bit 0 in CRC", fault('kind = "corrupt"\nstart_s = 1.0\ncount = 1\nbit = 0'), ["faults[0].bit", "bit 0", "CRC"]),
    ("corrupt bit 7 in CRC", fault('kind = "corrupt"\nstart_s = 1.0\ncount = 1\nbit = 7'), ["faults[0].bit", "bit 7", "CRC"]),
    ("corrupt bit 8 fd CRC", fault('kind = "corrupt"\nstart_s = 1.0\ncount = 1\nbit = 8').replace(
        "[site]", '[imu]\nlayout = "fd"\n[site]'), ["faults[0].bit", "bit 8", "CRC", "imu_fd.dbc"]),
    ("corrupt bit 96 status fd", fault('kind = "corrupt"\ntarget = "IMU_STATUS"\nstart_s = 1.0\ncount = 1\nbit = 96').replace(
        "[site]", '[imu]\nlayout = "fd"\n[site]'), ["faults[0].bit must be < 96", "IMU_STATUS", "96"]),
    ("corrupt bits 57", fault('kind = "corrupt"\nstart_s = 1.0\ncount = 1\nbits = 57'), ["faults[0].bits must be <= 56", "57"]),
    ("corrupt bit -1", fault('kind = "corrupt"\nstart_s = 1.0\ncount = 1\nbit = -1'), ["faults[0].bit", "-1"]),
    ("fault start 1e12", fault('kind = "drop"\nstart_s = 1e12'), ["faults[0].start_s must be <=", "2 s", "1e+12"]),
    ("fault start after end", fault('kind = "stall"\nstart_s = 2.5\nduration_s = 0.1'), ["faults[0].start_s", "2.5"]),
    ("fault count and duration", fault('kind = "drop"\nstart_s = 1.0\ncount = 2\nduration_s = 0.5'),
     ["faults[0]", "count", "duration_s", "count = 2", "duration_s = 0.5"]),
    ("flood with a message target", fault('kind = "flood"\nload = 0.1\nstart_s = 1.0\ntarget = "IMU_GYRO_X"'),
     ["faults[0].target", "IMU_GYRO_X"]),
    ("error frames with a target", fault('kind = "error_frames"\nstart_s = 1.0\ntarget = "IMU_STATUS"'),
     ["faults[0].target", "IMU_STATUS"]),
    ("fault kind typo", fault('kind = "dorp"\nstart_s = 1.0'), ["faults[0].kind", "'dorp'"]),
    ("fault kind missing", fault("start_s = 1.0"), ["faults[0].kind", "missing"]),
    ("fault kind number", fault("kind = 3\nstart_s = 1.0"), ["faults[0].kind must be a string", "3"]),
    ("fault start missing", fault('kind = "drop"'), ["faults[0].start_s", "missing"]),
    ("fault start negative", fault('kind = "drop"\nstart_s = -1.0'), ["faults[0].start_s must be >= 0", "-1.0"]),
    ("fault count 0", fault('kind = "drop"\nstart_s = 1.0\ncount = 0'), ["faults[0].count must be >= 1", "0"]),
    ("fault count 1.5", fault('kind = "drop"\nstart_s = 1.0\ncount = 1.5'), ["faults[0].count must be an integer", "1.5"]),
    ("drop rate 0", fault('kind = "drop"\nstart_s = 1.0\nrate = 0.0'), ["faults[0].rate", "0.0"]),
    ("drop rate 2", fault('kind = "drop"\nstart_s = 1.0\nrate = 2.0'), ["faults[0].rate", "2.0"]),
    ("duplicate copies 0", fault('kind = "duplicate"\nstart_s = 1.0\ncopies = 0'), ["faults[0].copies", "0"]),
    ("reorder distance 0", fault('kind = "reorder"\nstart_s = 1.0\ndistance = 0'), ["faults[0].distance", "0"]),
    ("delay both", fault('kind = "delay"\nstart_s = 1.0\ndelay_s = 0.1\ndelay_samples = 2'),
     ["faults[0]", "delay_s", "delay_samples", "both"]),
    ("delay neither", fault('kind = "delay"\nstart_s = 1.0'), ["faults[0]", "delay_s", "neither"]),
    ("jitter without max_s", fault('kind = "jitter"\nstart_s = 1.0'), ["faults[0].max_s", "missing"]),
    ("cvc without signal", fault('kind = "corrupt_valid_crc"\nstart_s = 1.0\noffset = 1'), ["faults[0].signal", "missing"]),
    ("cvc unknown signal", fault('kind = "corrupt_valid_crc"\nstart_s = 1.0\noffset = 1\nsignal = "GyroCountQ"'),
     ["faults[0].signal", "GyroCountQ"]),
    ("wrong_id unknown message", fault('kind = "wrong_id"\nstart_s = 1.0\nas_message = "IMU_GYROX"'),
     ["faults[0].as_message", "IMU_GYROX"]),
    ("wrong_dlc DBC length", fault('kind = "wrong_dlc"\nstart_s = 1.0\nlength_bytes = 8'), ["faults[0].length_bytes", "8"]),
    ("wrong_dlc 9 classic", fault('kind = "wrong_dlc"\nstart_s = 1.0\nlength_bytes = 9'), ["faults[0].length_bytes", "9"]),
    ("wrong_data_id own", fault('kind = "wrong_data_id"\ntarget = "IMU_GYRO_X"\nstart_s = 1.0\ndata_id = 0x0100').replace(
        "0x0100", str(dbc.load("classic").spec("IMU_GYRO_X").e2e.data_id)), ["faults[0].data_id", "own Data ID"]),
    ("flood known id", fault('kind = "flood"\nload = 0.1\nstart_s = 1.0\nid = 0x100'), ["faults[0].id", "0x100"]),
    ("flood 11-bit overflow", fault('kind = "flood"\nload = 0.1\nstart_s = 1.0\nid = 0x800'), ["faults[0].id", "0x800"]),
    ("flood fd length 9", fault('kind = "flood"\nload = 0.1\nstart_s = 1.0\nfd = true\nlength_bytes = 9'),
     ["faults[0].length_bytes", "9"]),
    ("flood load missing", fault('kind = "flood"\nstart_s = 1.0'), ["faults[0].load", "missing"]),
    ("restart with a target", fault('kind = "restart"\nstart_s = 1.0\ntarget = "imu_sample"'), ["faults[0].target", "imu_sample"]),
    ("restart with a duration", fault('kind = "restart"\nstart_s = 1.0\nduration_s = 1.0'), ["faults[0].duration_s"]),
    ("stall without duration", fault('kind = "stall"\nstart_s = 1.0'), ["faults[0].duration_s", "missing"]),
    ("target INS_STATE", fault('kind = "drop"\nstart_s = 1.0\ntarget = "INS_STATE"'), ["faults[0].target", "INS_STATE"]),
    ("target unknown", fault('kind = "drop"\nstart_s = 1.0\ntarget = "IMU_GYRO_Q"'), ["faults[0].target", "IMU_GYRO_Q"]),
    ("fault unknown key", fault('kind = "drop"\nstart_s = 1.0\nrat = 0.5'), ["faults[0].rat", "unknown key"]),
    ("faults not tables", "faults = [1, 2]\n" + BASE, ["faults[0] must be a table", "1"]),
    ("faults a number", BASE.replace("[site]", "faults = 3\n[site]"), ["faults must be an array", "3"]),
    # size bounds
    ("fine_s 1e7", BASE.replace("fine_s = 2.0", "fine_s = 1e7"), ["1e+07 s", "5.0 GB", "--force"]),
    ("duration_s 1e9", BASE + "[run]\nduration_s = 1e9\n", ["1e+09 s", "run.duration_s", "--force"]),
    # types, ranges and consistency
    ("misalignment 5 values", BASE + "[imu.gyro]\nmisalignment_arcsec = [1, 2, 3, 4, 5]\n",
     ["imu.gyro.misalignment_arcsec", "list of 6"]),
    ("warmup_form up", BASE + '[imu.accel]\nwarmup_form = "up"\n', ["imu.accel.warmup_form", "'up'"]),
    ("seed negative", BASE + "[run]\nseed = -1\n", ["run.seed must be >= 0", "-1"]),
    ("seed float", BASE + "[run]\nseed = 1.5\n", ["run.seed must be an integer", "1.5"]),
    ("pitch 89", BASE + "[truth]\npitch_deg = 89.0\n", ["truth.pitch_deg", "89.0"]),
    ("heading 360", BASE + "[truth]\nheading_deg = 360.0\n", ["truth.heading_deg", "360.0"]),
    ("coarse_s with given", BASE + "coarse_s = 5.0\n", ["alignment.coarse_s", "5.0"]),
    ("settle_s after fine", BASE + "settle_s = 3.0\n", ["alignment.settle_s", "3.0"]),
    ("corner unstable", BASE + "corner_hz = 30.0\n", ["alignment.corner_hz", "30.0"]),
    ("sway too fast", BASE + "[imu.disturbance]\nsway_rph_amplitude_deg = 0.1\nsway_rph_frequency_hz = 20.0\n",
     ["imu.disturbance.sway_rph_frequency_hz[0]", "20.0"]),
    ("description number", "description = 3\n" + BASE, ["description must be a string", "3"]),
    ("site missing", "[imu]\nrate_hz = 100\n", ["site.latitude_deg", "missing"]),
    ("imu a number", "imu = 3\n" + BASE, ["imu must be a table", "3"]),
    ("warmup tau conflict", BASE + "[imu.temperature]\n[imu.gyro]\nwarmup_tau_s = 10.0\n",
     ["imu.gyro.warmup_tau_s", "10.0"]),
    ("unknown section", BASE + "[imu.gyros]\nbias_dph = 1\n", ["imu.gyros", "unknown key"]),
    ("layout can", BASE + '[imu]\nlayout = "can"\n', ["imu.layout", "'can'"]),
    ("gyro weight 0", BASE + "[imu]\ngyro_weight_arcsec = 0\n", ["imu.gyro_weight_arcsec", "0"]),
    ("max_lost 1001", BASE + "max_lost_samples = 1001\n", ["alignment.max_lost_samples", "1001"]),
    ("not TOML", "this is [not toml\n", ["not TOML"]),
    ("duplicate key", BASE + "[site]\nheight_m = 1\n", ["not TOML"]),
]

# raw byte files: (case id, file name, bytes, needles)
RAW_SCENARIOS = [
    ("not UTF-8", "latin1.toml", b'name = "caf\xe9"\n', ["not UTF-8"]),
    ("NUL byte in the file", "nul.toml", b"[site]\nlatitude_deg = 1\x00\n", ["not TOML"]),
]


def _good_frames():
    enc = dbc.load("classic").encoder()
    out = []
    for k in range(1, 5):
        out += enc.encode_stream("imu_sample", {"SampleCounter": k, "GyroCountX": k, "GyroCountY": 2, "GyroCountZ": 3,
                                                "AccelCountX": 4, "AccelCountY": 5, "AccelCountZ": 6}, timestamp=0.01 * k)
    return out


def _write_log(path: Path, frames) -> str:
    w = can.Logger(str(path))
    for m in frames:
        w.on_message_received(m)
    w.stop()
    return str(path)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Every input file of the matrix, written once; cases that could damage a file get their own copy."""
    d = tmp_path_factory.mktemp("matrix")
    f: dict[str, str] = {}

    def w(name, text, mode="w"):
        p = d / name
        p.write_bytes(text) if isinstance(text, bytes) else p.write_text(text)
        f[name] = str(p)
        return str(p)

    for i, (_cid, text, _n) in enumerate(SCENARIOS):
        w(f"s{i}.toml", text)
    for _cid, name, data, _n in RAW_SCENARIOS:
        w(name, data)
    w("ok.toml", BASE)
    w("fault3.toml", fault('kind = "drop"\nstart_s = 1.5\ncount = 1'))
    good = _write_log(d / "good.log", _good_frames())
    f["good.log"] = good
    text = Path(good).read_text()
    for name in ("same.log", "hard.log", "sym_src.log", "force_same.log"):
        shutil.copy(good, d / name)
        f[name] = str(d / name)
    os.link(d / "hard.log", d / "hard_link.log")
    os.symlink(d / "sym_src.log", d / "sym_link.log")
    w("exists.log", text)
    w("empty.log", "")
    w("truncated.log", text[:-7])
    lines = text.splitlines(True)
    w("garbage.log", "".join(lines[:3] + ["(0.010000) vcan0 10Q#00\n"] + lines[3:]))
    w("binary.log", bytes(range(256)) * 4)
    w("odd_hex.log", "(0.010000) vcan0 100#123\n")
    w("no_newline.log", text.rstrip("\n"))
    w("not_a_log.csv", "hello,world\n1,2\n")
    _write_log(d / "good.blf", _good_frames())
    w("truncated.blf", (d / "good.blf").read_bytes()[:100])
    w("garbage.trc", ";$FILEVERSION=2.1\n;$STARTTIME=0\n;$COLUMNS=N,O,T,B,I,d,R,L,D\n      1   xx  DT 1 0100 Rx -  8 00\n")
    src = Path(dbc.dbc_path("classic")).read_text()
    w("no_e2e.dbc", "\n".join(ln for ln in src.splitlines() if not ln.startswith('BA_ "E2EProfile" BO_ 256 ')) + "\n")
    w("malformed.dbc", "BO_ garbage here\nSG_ nothing\n")
    shutil.copy(dbc.dbc_path("classic"), d / "copy.dbc")
    f["copy.dbc"] = str(d / "copy.dbc")
    w("stim_bad_col.csv", "t_s,IMU_STATUS.TimeTagg\n0.1,1\n")
    w("stim_bad_msg.csv", "t_s,IMU_STATUSS.TimeTag\n0.1,1\n")
    w("stim_nan.csv", "t_s,IMU_STATUS.TimeTag\n0.1,abc\n")
    w("stim_back.csv", "t_s,IMU_STATUS.TimeTag,IMU_STATUS.GyroTemp,IMU_STATUS.AccelTemp,IMU_STATUS.WarmingUp,"
                       "IMU_STATUS.GyroBitFail,IMU_STATUS.AccelBitFail,IMU_STATUS.DitherRaw\n0.2,1,45,45,0,0,0,0\n"
                       "0.1,2,45,45,0,0,0,0\n")
    w("stim_range.csv", "t_s,IMU_STATUS.GyroTemp\n0.1,1e9\n")
    w("stim_crc.csv", "t_s,IMU_STATUS.E2E_CRC\n0.1,1\n")
    # run folders
    (d / "run_nomanifest").mkdir()
    (d / "run_badmanifest").mkdir()
    (d / "run_badmanifest" / "manifest.json").write_text("{not json")
    (d / "run_nolog").mkdir()
    (d / "run_nolog" / "manifest.json").write_text(json.dumps({"log": "frames.log"}))
    (d / "run_ok").mkdir()
    shutil.copy(good, d / "run_ok" / "frames.log")
    (d / "run_ok" / "manifest.json").write_text(json.dumps({"log": "frames.log", "layout": "classic"}))
    s = load_scenario("paper-fig6-8")
    shim = wiring.shim_config(s).to_dict()
    w("shim_bad.json", json.dumps({**shim, "rate_hz": 5}))
    w("not_json.json", "{not json\n")
    # a run folder whose result.json is a hard link to the scenario it runs
    (d / "hl_run").mkdir()
    w("hl_scenario.toml", BASE)
    os.link(d / "hl_scenario.toml", d / "hl_run" / "result.json")
    (d / "a_dir.log").mkdir()
    f["dir"] = str(d)
    return f


def _scenario_cases():
    out = {}
    for i, (cid, _text, needles) in enumerate(SCENARIOS):
        out[f"scenario: {cid}"] = (lambda f, i=i: ["run", f[f"s{i}.toml"], "--out", f["dir"] + f"/run{i}", "-q", "--no-plot"],
                                   needles)
    for cid, name, _data, needles in RAW_SCENARIOS:
        out[f"scenario: {cid}"] = (lambda f, name=name: ["run", f[name], "--out", f["dir"] + "/raw", "-q"], needles)
    return out


def _cli_cases():
    R = lambda *a: (lambda f: ["run", f["ok.toml"], "--out", f["dir"] + "/cli", "-q", "--no-plot", *a])  # noqa: E731
    P = lambda *a: (lambda f: ["replay", f["good.log"], *a])  # noqa: E731
    O = lambda *a: (lambda f: ["replay", f["good.log"], "--out", f["dir"] + "/o.log", *a])  # noqa: E731
    return {
        # run
        "run --duration inf": (R("--duration", "inf"), ["--duration", "inf"]),
        "run --duration nan": (R("--duration", "nan"), ["--duration", "nan"]),
        "run --duration -1": (R("--duration", "-1"), ["--duration", "-1"]),
        "run --duration 0": (R("--duration", "0"), ["--duration", "0"]),
        "run --duration abc": (R("--duration", "abc"), ["--duration", "abc"]),
        "run --duration 1e300": (R("--duration", "1e300"), ["1e+300 s", "--duration", "--force"]),
        "run --duration before a fault": (lambda f: ["run", f["fault3.toml"], "--out", f["dir"] + "/fw", "-q",
                                                     "--duration", "1"], ["faults[0].start_s", "--duration", "1.5"]),
        "run --speed 0": (R("--speed", "0"), ["--speed", "'0'"]),
        "run --speed nan": (R("--speed", "nan"), ["--speed", "'nan'"]),
        "run --speed inf": (R("--speed", "inf"), ["--speed", "'inf'"]),
        "run --log-format .txt": (R("--log-format", ".txt"), ["--log-format", ".txt"]),
        "run --dut bogus": (R("--dut", "bogus"), ["--dut", "bogus"]),
        "run -i virtual -c shared": (R("-i", "virtual", "-c", "shared"), ["-c shared", "virtual"]),
        "run --dut external in process": (R("--dut", "external"), ["--dut external"]),
        "run unknown option": (R("--colour", "red"), ["--colour"]),
        "run shipped name typo": (lambda f: ["run", "paper-fig6-9", "-q"], ["paper-fig6-9", "paper-fig6-8"]),
        "run scenario is a directory": (lambda f: ["run", f["dir"] + "/run_ok", "-q"], ["run_ok", "directory"]),
        "run --json is the scenario": (lambda f: ["run", f["hl_scenario.toml"], "--json", f["hl_scenario.toml"], "-q",
                                                  "--duration", "1"], ["--json", "hl_scenario.toml", "same file"]),
        "run --out holds a hard link to the scenario": (
            lambda f: ["run", f["hl_scenario.toml"], "--out", f["dir"] + "/hl_run", "-q", "--duration", "1"],
            ["--out", "result.json", "hl_scenario.toml", "same file"]),
        "run no such interface": (R("-i", "nosuch", "-c", "x"), ["interface 'nosuch'"]),
        # replay: outputs that are inputs
        "replay --out is the source": (lambda f: ["replay", f["same.log"], "--asap", "--out", f["same.log"]],
                                       ["--out", "same.log", "same file"]),
        "replay --out is a hard link of the source": (
            lambda f: ["replay", f["hard.log"], "--asap", "--out", f["dir"] + "/hard_link.log"],
            ["--out", "hard_link.log", "hard.log", "same file"]),
        "replay --out is a symlink to the source": (
            lambda f: ["replay", f["dir"] + "/sym_link.log", "--asap", "--out", f["sym_src.log"]],
            ["--out", "sym_src.log", "same file"]),
        "replay --out is the source, --force": (
            lambda f: ["replay", f["force_same.log"], "--asap", "--force", "--out", f["force_same.log"]],
            ["--out", "force_same.log", "same file"]),
        "replay --out is the run folder's log": (
            lambda f: ["replay", f["dir"] + "/run_ok", "--asap", "--out", f["dir"] + "/run_ok/frames.log"],
            ["--out", "frames.log", "same file"]),
        "replay --out is the run folder's manifest": (
            lambda f: ["replay", f["dir"] + "/run_ok", "--asap", "--out", f["dir"] + "/run_ok/manifest.json"],
            ["--out", "manifest.json", "same file"]),
        "replay --out is the DBC": (lambda f: ["replay", f["good.log"], "--dbc", f["copy.dbc"], "--out", f["copy.dbc"]],
                                    ["--out", "copy.dbc", "--dbc", "same file"]),
        "replay --out exists": (lambda f: ["replay", f["good.log"], "--out", f["exists.log"]], ["--out", "exists.log", "--force"]),
        "replay --out is a directory": (lambda f: ["replay", f["good.log"], "--force", "--out", f["dir"] + "/a_dir.log"],
                                        ["--out", "a_dir.log", "directory"]),
        "replay --out suffix": (lambda f: ["replay", f["good.log"], "--out", f["dir"] + "/o.xyz"],
                                ["--out", ".xyz"]),
        # replay: values
        "replay --loop 0": (O("--loop", "0"), ["--loop", "'0'"]),
        "replay --loop abc": (O("--loop", "abc"), ["--loop", "'abc'"]),
        "replay --loop 10001": (O("--loop", "10001"), ["--loop 10001", "10,000", "--force"]),
        "replay --loop 1e9": (O("--loop", "1000000000"), ["--loop 1000000000", "--force"]),
        "replay --speed 0": (P("--speed", "0"), ["--speed", "'0'"]),
        "replay --speed nan": (P("--speed", "nan"), ["--speed", "'nan'"]),
        "replay --speed -1": (P("--speed", "-1"), ["--speed", "'-1'"]),
        "replay --start -1": (O("--start", "-1"), ["--start", "'-1'"]),
        "replay --start inf": (O("--start", "inf"), ["--start", "'inf'"]),
        "replay --stop 0": (O("--stop", "0"), ["--stop", "'0'"]),
        "replay --stop before --start": (O("--start", "2", "--stop", "1"), ["--stop", "1"]),
        "replay --asap and --speed": (O("--asap", "--speed", "2"), ["--asap", "--speed"]),
        "replay --compare without --dut": (O("--compare"), ["--compare", "--dut shim"]),
        "replay --dut shim with --out": (O("--dut", "shim"), ["--dut shim", "--out"]),
        "replay --scenario without --dut": (O("--scenario", "paper-fig6-8"), ["--scenario", "--dut shim"]),
        "replay --dut shim --loop 2": (P("--dut", "shim", "--scenario", "paper-fig6-8", "--loop", "2"), ["--loop"]),
        "replay --dut shim without config": (P("--dut", "shim"), ["--dut shim", "--scenario"]),
        "replay --remap garbage": (O("--remap", "100:yy"), ["--remap", "'yy'"]),
        "replay --remap no colon": (O("--remap", "100"), ["--remap", "100"]),
        "replay --channel-map no colon": (O("--channel-map", "vcan0"), ["--channel-map", "vcan0"]),
        "replay --only unknown": (O("--only", "IMU_GYRO_Q"), ["--only", "IMU_GYRO_Q"]),
        "replay --exclude unknown": (O("--exclude", "imu_samples"), ["--exclude", "imu_samples"]),
        "replay --set syntax": (O("--set", "IMU_GYRO_X.GyroCountX=x +"), ["--set", "x +"]),
        "replay --set unknown signal": (O("--set", "IMU_GYRO_X.GyroCountQ=1"), ["--set", "GyroCountQ"]),
        "replay --set unknown message": (O("--set", "IMU_GYRO_Q.GyroCountX=1"), ["--set", "IMU_GYRO_Q"]),
        "replay --set import": (O("--set", "IMU_GYRO_X.GyroCountX=__import__('os')"), ["--set", "__import__"]),
        "replay --set attribute": (O("--set", "IMU_GYRO_X.GyroCountX=x.real"), ["--set", "not allowed"]),
        "replay --set lambda": (O("--set", "IMU_GYRO_X.GyroCountX=(lambda: 1)()"), ["--set", "not allowed"]),
        "replay --set no equals": (O("--set", "IMU_GYRO_X.GyroCountX"), ["--set", "IMU_GYRO_X.GyroCountX"]),
        "replay --set E2E counter": (O("--set", "IMU_GYRO_X.E2E_Counter=1"), ["--set", "E2E_Counter"]),
        "replay --set unknown name": (O("--set", "IMU_GYRO_X.GyroCountX=y"), ["--set", "'y'"]),
        "replay --max-diff abc": (O("--max-diff", "abc"), ["--max-diff", "abc"]),
        "replay --layout can": (O("--layout", "can"), ["--layout", "can"]),
        "replay --layout and --dbc": (O("--layout", "fd", "--dbc", "x.dbc"), ["--dbc", "--layout"]),
        # replay: DBC files
        "replay dbc missing": (lambda f: ["replay", f["good.log"], "--out", f["dir"] + "/o1.log", "--dbc", f["dir"] + "/none.dbc"],
                               ["none.dbc", "not found"]),
        "replay dbc malformed": (lambda f: ["replay", f["good.log"], "--out", f["dir"] + "/o2.log", "--dbc", f["malformed.dbc"]],
                                 ["malformed.dbc", "not a valid DBC"]),
        "replay dbc without E2E": (lambda f: ["replay", f["good.log"], "--dut", "shim", "--scenario", "paper-fig6-8",
                                              "--dbc", f["no_e2e.dbc"]],
                                   ["IMU_GYRO_X", "E2EProfile"]),  # issue 18: only the DUT shim needs the contract
        "replay dbc is a log": (lambda f: ["replay", f["good.log"], "--out", f["dir"] + "/o4.log", "--dbc", f["good.log"]],
                                ["good.log"]),
        # replay: logs and run folders
        "log missing": (lambda f: ["replay", f["dir"] + "/none.log", "--out", f["dir"] + "/o5.log"], ["none.log", "not found"]),
        "log empty": (lambda f: ["replay", f["empty.log"], "--out", f["dir"] + "/o6.log"], ["empty.log", "no frames"]),
        "log truncated": (lambda f: ["replay", f["truncated.log"], "--out", f["dir"] + "/o7.log"], ["truncated.log", "line"]),
        "log garbage line": (lambda f: ["replay", f["garbage.log"], "--out", f["dir"] + "/o8.log"], ["garbage.log", "line 4"]),
        "log binary": (lambda f: ["replay", f["binary.log"], "--out", f["dir"] + "/o9.log"], ["binary.log"]),
        "log odd hex digits": (lambda f: ["replay", f["odd_hex.log"], "--out", f["dir"] + "/o10.log"], ["odd_hex.log", "line 1"]),
        "log without final newline": (lambda f: ["replay", f["no_newline.log"], "--out", f["dir"] + "/o11.log"],
                                      ["no_newline.log", "line"]),
        "log csv not a log": (lambda f: ["replay", f["not_a_log.csv"], "--out", f["dir"] + "/o12.log"], ["not_a_log.csv", "line 1"]),
        "log blf truncated": (lambda f: ["replay", f["truncated.blf"], "--out", f["dir"] + "/o13.log"], ["truncated.blf"]),
        "log trc garbage": (lambda f: ["replay", f["garbage.trc"], "--out", f["dir"] + "/o14.log"], ["garbage.trc"]),
        "run folder without manifest": (lambda f: ["replay", f["dir"] + "/run_nomanifest", "--out", f["dir"] + "/o15.log"],
                                        ["run_nomanifest", "manifest.json"]),
        "run folder manifest not JSON": (lambda f: ["replay", f["dir"] + "/run_badmanifest", "--out", f["dir"] + "/o16.log"],
                                         ["manifest.json"]),
        "run folder without its log": (lambda f: ["replay", f["dir"] + "/run_nolog", "--out", f["dir"] + "/o17.log"],
                                       ["run_nolog", "frames.log", "missing"]),
        "run folder without scenario for the shim": (lambda f: ["replay", f["dir"] + "/run_ok", "--dut", "shim"],
                                                     ["scenario_data"]),
        # stimulus files
        "stimulus bad column": (lambda f: ["replay", f["stim_bad_col.csv"], "--out", f["dir"] + "/o18.log"], ["TimeTagg"]),
        "stimulus bad message": (lambda f: ["replay", f["stim_bad_msg.csv"], "--out", f["dir"] + "/o19.log"], ["IMU_STATUSS"]),
        "stimulus not a number": (lambda f: ["replay", f["stim_nan.csv"], "--out", f["dir"] + "/o20.log"], ["line 2", "'abc'"]),
        "stimulus back in time": (lambda f: ["replay", f["stim_back.csv"], "--out", f["dir"] + "/o21.log"], ["line 3", "0.1"]),
        "stimulus out of range": (lambda f: ["replay", f["stim_range.csv"], "--out", f["dir"] + "/o22.log"], ["GyroTemp"]),
        "stimulus E2E column": (lambda f: ["replay", f["stim_crc.csv"], "--out", f["dir"] + "/o23.log"], ["E2E_CRC"]),
        # DUT configurations
        "dut-config missing": (P("--dut", "shim", "--dut-config", "/nonexistent/dut.json"), ["--dut-config", "dut.json"]),
        "dut-config not JSON": (lambda f: ["replay", f["good.log"], "--dut", "shim", "--dut-config", f["not_json.json"]],
                                ["--dut-config", "not JSON"]),
        "dut-config out of range": (lambda f: ["replay", f["good.log"], "--dut", "shim", "--dut-config", f["shim_bad.json"]],
                                    ["--dut-config", "rate_hz", "5"]),
        "replay --scenario bad": (lambda f: ["replay", f["good.log"], "--dut", "shim", "--scenario", f["s0.toml"]],
                                  ["imu.rate_hz", "55"]),
        # record
        "record --duration inf": (lambda f: ["record", "-i", "virtual", "-c", "x", "--out", f["dir"] + "/r1.log",
                                             "--duration", "inf"], ["--duration", "inf"]),
        "record --duration nan": (lambda f: ["record", "-i", "virtual", "-c", "x", "--out", f["dir"] + "/r2.log",
                                             "--duration", "nan"], ["--duration", "nan"]),
        "record --duration -1": (lambda f: ["record", "-i", "virtual", "-c", "x", "--out", f["dir"] + "/r3.log",
                                            "--duration", "-1"], ["--duration", "-1"]),
        "record --out suffix": (lambda f: ["record", "-i", "virtual", "-c", "x", "--out", f["dir"] + "/r4.xyz",
                                           "--duration", "0.1"], [".xyz"]),
        "record --layout can": (lambda f: ["record", "-i", "virtual", "-c", "x", "--out", f["dir"] + "/r5.log",
                                           "--layout", "can"], ["--layout", "can"]),
        "record no such interface": (lambda f: ["record", "-i", "nosuch", "-c", "x", "--out", f["dir"] + "/r6.log",
                                                "--duration", "0.1"], ["nosuch"]),
        "record without --out": (lambda f: ["record", "-i", "virtual", "-c", "x"], ["--out"]),
        # other commands
        "no command": (lambda f: [], ["COMMAND"]),
        "unknown command": (lambda f: ["runn"], ["runn"]),
    }


CASES = {**_scenario_cases(), **_cli_cases()}


def _one(argv, capsys):
    """(exit status, stderr, the exception that escaped or None)."""
    capsys.readouterr()
    escaped = None
    try:
        rc = cli.main(argv)
    except SystemExit as e:  # argparse: status 2 and its one line, no traceback
        rc = e.code
    except BaseException as e:  # noqa: BLE001 - what a console user would see as a traceback
        rc, escaped = None, e
    return rc, capsys.readouterr().err, escaped


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input(world, case, capsys, monkeypatch):
    monkeypatch.chdir(world["dir"])  # default run folders (runs/...) stay in the test's directory
    make, needles = CASES[case]
    rc, err, escaped = _one(make(world), capsys)
    FIGURES["tried"] += 1
    if escaped is not None:
        FIGURES["tracebacks"] += 1
    ok = (escaped is None and rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
          and all(n in err for n in needles))
    if not ok:
        FIGURES["failed"].append(case)
    assert escaped is None, f"{case}: {type(escaped).__name__}: {escaped}"
    assert rc == 2, (case, rc, err)
    assert len(err.strip().splitlines()) == 1, err
    missing = [n for n in needles if n not in err]
    assert not missing, (missing, err)


def test_inputs_survive(world):
    """The same-file refusals wrote nothing: every source is intact, byte for byte."""
    good = Path(world["good.log"]).read_bytes()
    for name in ("same.log", "hard.log", "sym_src.log", "force_same.log"):
        assert Path(world[name]).read_bytes() == good, name
    assert Path(world["dir"], "run_ok", "frames.log").read_bytes() == good
    assert Path(world["hl_scenario.toml"]).read_text() == BASE
    assert Path(world["copy.dbc"]).read_bytes() == Path(dbc.dbc_path("classic")).read_bytes()


def test_figures(capsys):
    """The closing figures: at least 120 distinct cases through the CLI, no traceback."""
    with capsys.disabled():
        print(f"\nbad-input matrix: {FIGURES['tried']} cases tried, {FIGURES['tracebacks']} tracebacks, "
              f"{len(FIGURES['failed'])} failed")
    assert len(CASES) >= 120
    assert FIGURES["tracebacks"] == 0


def test_summary_table_without_an_error_block():
    """issue 13: `run -i virtual -c shared` ended in a TypeError in the summary table when the run
    had no estimate (result["error"] None); the table now shows n/a."""
    from bench.report.artifacts import summary_table

    result = {"scenario": "x", "t_end_s": 0.0, "alignment_state": "none", "error": None, "predicted": None,
              "tolerance": None, "frames": {"imu": 0}, "reasons": ["no INS frame received"], "verdict": "inconclusive"}
    text = summary_table(result)
    assert "n/a" in text and "verdict: INCONCLUSIVE" in text


def test_wiredoc_never_writes_over_its_dbc(tmp_path, capsys, monkeypatch):
    """`imu-bench wiredoc --out` pointed at a DBC file it reads is refused (a copy stands in for the
    shipped file, so a failure cannot damage the repository's DBC)."""
    from bench.cli import wiredoc as cmd_wiredoc

    copy = tmp_path / "imu_classic.dbc"
    shutil.copy(dbc.dbc_path("classic"), copy)
    monkeypatch.setattr(cmd_wiredoc, "_inputs", lambda: [("the DBC file", copy)])
    link = tmp_path / "link.md"
    os.link(copy, link)
    before = copy.read_bytes()
    rc, err, escaped = _one(["wiredoc", "--out", str(link)], capsys)
    assert escaped is None and rc == 2 and "same file" in err and len(err.strip().splitlines()) == 1, err
    assert copy.read_bytes() == before
