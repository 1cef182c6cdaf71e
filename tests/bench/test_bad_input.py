"""Bad input through the console entry points: one line on stderr naming the problem, exit 2, no traceback.

Classes: scenario files (unknown key, wrong type, out of range, NaN, missing, not TOML, a bad
fault table), DBC files (missing, malformed, missing E2E attributes), logs (missing, truncated,
garbage lines named by number, not a log), command-line values, interfaces and channels that do
not exist (``-i nosuch``; ``-i socketcan -c vcan9``, which this kernel refuses with "Address
family not supported", elsewhere "no such device"), and the emulator's and the DUT shim's own
configuration files. The processes run concurrently (each takes a fraction of a second); the
imu-bench cases that only check an input (not a bus, not a program of their own) call the same
main in process, with the same assertions (``IN_A_PROCESS`` says which run as processes).
"""

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import can
import pytest

import dbc
from bench.run import wiring
from bench.scenario import load_scenario
from tests.bench.cli_in_process import bench_in_process

BIN = Path(sys.executable).parent
# one xdist group: under --dist loadgroup (make test) one worker makes the module's shared
# fixture (a whole run through the CLI, or the processes of the bad inputs), not both
pytestmark = pytest.mark.xdist_group("test_bad_input")
MINIMAL = '[site]\nlatitude_deg = 36.37\n[alignment]\ninitial = "given"\nfine_s = 2.0\n'
NO_SUCH_CHANNEL = ("Address family not supported", "no such device", "No such device")


def _files(d: Path) -> dict:
    """Every bad (and the few good) input files, written once."""
    f = {}

    def w(name, text):
        p = d / name
        p.write_text(text)
        f[name] = str(p)

    w("unknown_key.toml", MINIMAL + "[imu]\nrate_hzz = 100\n")
    w("wrong_type.toml", MINIMAL + '[imu]\nrate_hz = "fast"\n')
    w("out_of_range.toml", MINIMAL + "[imu]\nrate_hz = 5\n")
    w("nan.toml", MINIMAL.replace("36.37", "nan"))
    w("not_toml.toml", "this is [not toml\n")
    w("bad_fault.toml", MINIMAL + '[[faults]]\nkind = "dorp"\nstart_s = 1.0\n')
    w("rate55.toml", MINIMAL + "[imu]\nrate_hz = 55\n")  # issue 13: a 19-line traceback from the emulator before
    w("evil_name.toml", 'name = "../../../../tmp/x/evil"\n' + MINIMAL)
    w("deep.toml", "a = " + "[" * 5000 + "]" * 5000 + "\n")
    enc = dbc.load("classic").encoder()
    frames = enc.encode_stream("imu_sample", {"SampleCounter": 1, "GyroCountX": 1, "GyroCountY": 2, "GyroCountZ": 3,
                                              "AccelCountX": 4, "AccelCountY": 5, "AccelCountZ": 6}, timestamp=0.01)
    good = d / "good.log"
    wr = can.Logger(str(good))
    for m in frames:
        wr.on_message_received(m)
    wr.stop()
    f["good.log"] = str(good)
    (d / "self.log").write_bytes(good.read_bytes())
    f["self.log"] = str(d / "self.log")
    text = good.read_text()
    w("truncated.log", text[:-7])
    lines = text.splitlines(True)
    w("garbage.log", "".join(lines[:3] + ["(0.010000) vcan0 10Q#00\n"] + lines[3:]))
    w("not_a_log.csv", "hello,world\n1,2\n")
    src = Path(dbc.dbc_path("classic")).read_text()
    w("no_e2e.dbc", "\n".join(ln for ln in src.splitlines() if not ln.startswith('BA_ "E2EProfile" BO_ 256 ')) + "\n")
    w("malformed.dbc", "BO_ garbage here\nSG_ nothing\n")
    w("stim_bad.csv", "t_s,IMU_STATUS.TimeTagg\n0.1,1\n")
    s = load_scenario("paper-fig6-8")
    imu, shim = wiring.imu_config(s).to_dict(), wiring.shim_config(s).to_dict()
    w("imu.json", json.dumps(imu))
    w("shim.json", json.dumps(shim))
    w("imu_bad.json", json.dumps({**imu, "rate_hz": 5}))
    w("shim_bad.json", json.dumps({**shim, "rate_hz": 5}))
    w("not_json.json", "{not json\n")
    return f


def _cases(f: dict, d: Path) -> dict:
    out = str(d / "out.log")
    run_dir = str(d / "run")
    b = lambda name: str(BIN / name)  # noqa: E731
    return {
        # scenario files
        "scenario unknown key": ([b("imu-bench"), "run", f["unknown_key.toml"], "--out", run_dir],
                                 "imu.rate_hzz: unknown key; did you mean rate_hz?"),
        "scenario wrong type": ([b("imu-bench"), "run", f["wrong_type.toml"], "--out", run_dir],
                                "imu.rate_hz must be a number, got 'fast'"),
        "scenario out of range": ([b("imu-bench"), "run", f["out_of_range.toml"], "--out", run_dir],
                                  "imu.rate_hz must be in 50..1000, got 5"),
        "scenario NaN": ([b("imu-bench"), "run", f["nan.toml"], "--out", run_dir], "site.latitude_deg must be finite"),
        "scenario missing": ([b("imu-bench"), "run", str(d / "missing.toml"), "--out", run_dir],
                             "scenario file not found"),
        "scenario not TOML": ([b("imu-bench"), "run", f["not_toml.toml"], "--out", run_dir], "not TOML"),
        # its own directory: it claims (locks) it, and the cases run concurrently
        "scenario bad fault": ([b("imu-bench"), "run", f["bad_fault.toml"], "--out", run_dir + "-fault"],
                               "faults[0].kind: unknown fault kind 'dorp'; did you mean 'drop'?"),
        # issue 13: validation at load time, outputs never clobber inputs
        "scenario rate rule": ([b("imu-bench"), "run", f["rate55.toml"], "--out", run_dir],
                               "imu.rate_hz must give a whole number of samples per 100 ms"),
        "scenario name is a path": ([b("imu-bench"), "run", f["evil_name.toml"]], "'../../../../tmp/x/evil'"),
        "scenario nested 5000 deep": ([b("imu-bench"), "run", f["deep.toml"], "--out", run_dir], "nested deeper"),
        "run --duration inf": ([b("imu-bench"), "run", "paper-fig6-8", "--duration", "inf", "--out", run_dir],
                               "--duration must be a finite number of seconds > 0, got inf"),
        "run -i virtual -c shared": ([b("imu-bench"), "run", "paper-fig6-8", "-i", "virtual", "-c", "shared",
                                      "--out", run_dir], "virtual interface does not cross processes"),
        "replay onto its source": ([b("imu-bench"), "replay", f["self.log"], "--asap", "--out", f["self.log"]],
                                   "is the same file as the replay source"),
        # DBC files
        "dbc missing": ([b("imu-bench"), "replay", f["good.log"], "--out", out, "--dbc", str(d / "none.dbc")],
                        "DBC file not found"),
        "dbc malformed": ([b("imu-bench"), "replay", f["good.log"], "--out", out, "--dbc", f["malformed.dbc"]],
                          "not a valid DBC file"),
        # issue 18: a replay takes any DBC; the DUT shim still needs the IMU/INS contract
        "dbc without E2E attributes": ([b("imu-bench"), "replay", f["good.log"], "--dut", "shim", "--scenario",
                                        "paper-fig6-8", "--dbc", f["no_e2e.dbc"]],
                                       "message IMU_GYRO_X: missing E2EProfile attribute"),
        # logs
        "log missing": ([b("imu-bench"), "replay", str(d / "none.log"), "--out", out], "replay source not found"),
        "log truncated": ([b("imu-bench"), "replay", f["truncated.log"], "--out", out], "line 6: truncated line"),
        "log garbage line": ([b("imu-bench"), "replay", f["garbage.log"], "--out", out], "line 4: not a candump frame line"),
        "log not a log": ([b("imu-bench"), "replay", f["not_a_log.csv"], "--out", out],
                          "line 1: not a python-can CSV log"),
        "stimulus bad column": ([b("imu-bench"), "replay", f["stim_bad.csv"], "--out", out],
                                "column 'IMU_STATUS.TimeTagg': message IMU_STATUS has no signal 'TimeTagg'"),
        "replay unsafe expression": ([b("imu-bench"), "replay", f["good.log"], "--out", out,
                                      "--set", "IMU_GYRO_X.GyroCountX=__import__('os')"], "not allowed in an expression"),
        "replay bad value": ([b("imu-bench"), "replay", f["good.log"], "--speed", "-1"], "--speed must be a number > 0"),
        # interfaces and channels
        "replay no such interface": ([b("imu-bench"), "replay", f["good.log"], "-i", "nosuch", "-c", "x"],
                                     "interface 'nosuch'"),
        "replay no such channel": ([b("imu-bench"), "replay", f["good.log"], "-i", "socketcan", "-c", "vcan9"],
                                   NO_SUCH_CHANNEL),
        "run no such interface": ([b("imu-bench"), "run", "paper-fig6-8", "-i", "nosuch", "-c", "x", "--out", run_dir],
                                  "interface 'nosuch'"),
        "record no such channel": ([b("imu-bench"), "record", "-i", "socketcan", "-c", "vcan9", "--out", out],
                                   NO_SUCH_CHANNEL),
        "emulator no such interface": ([b("imu-emulator"), "--config", f["imu.json"], "-i", "nosuch", "-c", "x"],
                                       "nosuch"),
        "emulator no such channel": ([b("imu-emulator"), "--config", f["imu.json"], "-i", "socketcan", "-c", "vcan9"],
                                     NO_SUCH_CHANNEL),
        "emulator config missing": ([b("imu-emulator"), "--config", str(d / "none.json"), "-i", "virtual", "-c", "x"],
                                    "none.json"),
        "emulator config not JSON": ([b("imu-emulator"), "--config", f["not_json.json"], "-i", "virtual", "-c", "x"],
                                     "not JSON"),
        "emulator config out of range": ([b("imu-emulator"), "--config", f["imu_bad.json"], "-i", "virtual", "-c", "x"],
                                         "rate_hz must be in 50..1000"),
        "shim no such interface": ([b("dut-shim"), "--config", f["shim.json"], "-i", "nosuch", "-c", "x"], "nosuch"),
        "shim no such channel": ([b("dut-shim"), "--config", f["shim.json"], "-i", "socketcan", "-c", "vcan9"],
                                 NO_SUCH_CHANNEL),
        "shim config missing": ([b("dut-shim"), "--config", str(d / "none.json"), "-i", "virtual", "-c", "x"],
                                "none.json"),
        "shim config not JSON": ([b("dut-shim"), "--config", f["not_json.json"], "-i", "virtual", "-c", "x"],
                                 "not valid JSON"),
        "shim config out of range": ([b("dut-shim"), "--config", f["shim_bad.json"], "-i", "virtual", "-c", "x"],
                                     "rate_hz must be in 50..1000"),
    }


# The cases run as real processes: every one that opens (or names) a bus, every case of the
# emulator's and the DUT shim's programs, and one of each input class of imu-bench (a scenario
# file, a DBC, a log), with the replay onto its source (test_the_source_survives_a_replay_onto_itself):
# the console scripts' own exit status and stderr, for each program and command. The other
# imu-bench cases are pure input checks; they call the same main in process (in_process below).
IN_A_PROCESS = {"scenario unknown key", "dbc malformed", "log garbage line", "replay onto its source",
                "replay no such interface", "replay no such channel", "run no such interface",
                "record no such channel", "run -i virtual -c shared"}


def _in_a_process(name: str, argv: list[str]) -> bool:
    return name in IN_A_PROCESS or Path(argv[0]).name != "imu-bench"


@pytest.fixture(scope="module")
def bad_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    return d, _cases(_files(d), d)


@pytest.fixture(scope="module")
def outcomes(bad_dir):
    d, cases = bad_dir

    def run(item):
        name, (argv, _) = item
        p = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=d)
        return name, p

    procs = {name: case for name, case in cases.items() if _in_a_process(name, case[0])}
    with ThreadPoolExecutor(max_workers=4) as pool:
        results = dict(pool.map(run, procs.items()))
    return {name: (results[name], expect) for name, (_argv, expect) in procs.items()}


class _AnyName(dict):
    def __missing__(self, key):
        return key


_NAMES_AND_ARGV = {name: argv for name, (argv, _e) in _cases(_AnyName(), Path(".")).items()}
CASE_NAMES = list(_NAMES_AND_ARGV)  # the names only; the files are written by the fixture
PROCESS_CASES = [n for n in CASE_NAMES if _in_a_process(n, _NAMES_AND_ARGV[n])]
IN_PROCESS_CASES = [n for n in CASE_NAMES if n not in PROCESS_CASES]

# Cases known to fail (strict xfail markers). The fault tables, once checked only when the run
# built its faults after opening its buses, are now validated when the scenario loads
# (bench.scenario.checks), so none is left.
KNOWN: dict = {}


def _check_one_line_exit_2(p, expect):
    err = p.stderr.strip()
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr + p.stdout
    assert len(err.splitlines()) == 1, err
    expected = expect if isinstance(expect, tuple) else (expect,)
    assert any(e in err for e in expected), err


def _params(names):
    return [pytest.param(n, marks=KNOWN[n]) if n in KNOWN else n for n in names]


@pytest.mark.slow  # 19 processes (about 6 s of CPU); check has the in-process matrix (test_bad_input_matrix.py)
@pytest.mark.parametrize("name", _params(PROCESS_CASES))
def test_one_line_exit_2_no_traceback(outcomes, name):
    _check_one_line_exit_2(*outcomes[name])


@pytest.mark.parametrize("name", _params(IN_PROCESS_CASES))
def test_one_line_exit_2_no_traceback_in_process(bad_dir, name, capsys, monkeypatch):
    d, cases = bad_dir
    argv, expect = cases[name]
    monkeypatch.chdir(d)  # as the processes run: a default run directory (runs/...) is made here
    _check_one_line_exit_2(bench_in_process(capsys, *argv[1:]), expect)


@pytest.mark.slow  # the processes of the fixture above; check: the in-process variant below
def test_the_source_survives_a_replay_onto_itself(outcomes, tmp_path_factory):
    """issue 13: `replay a.log --out a.log` left a.log at 0 bytes; now refused before anything is opened."""
    p, _ = outcomes["replay onto its source"]
    assert p.returncode == 2
    d = Path(p.args[2]).parent
    assert (d / "self.log").read_bytes() == (d / "good.log").read_bytes()


def test_the_source_survives_a_replay_onto_itself_in_process(tmp_path, capsys):
    """The fast tier's cover of the test above: the same command through ``bench.cli.main``."""
    from bench.cli import main as cli

    src = tmp_path / "self.log"
    src.write_text("".join(f"({k * 0.01:.6f}) vcan0 123#{k:02X} R\n" for k in range(10)))
    before = src.read_bytes()
    assert cli.main(["replay", str(src), "--asap", "--out", str(src)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert src.read_bytes() == before
