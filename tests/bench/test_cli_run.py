"""`imu-bench run` through the real console entry point: artifacts, fields, the log, the progress bar
(the file-system refusals: one through the console script, the others through its main in process)."""

import fcntl
import json
import os
import pty
import signal
import struct
import termios
import subprocess
import sys
from pathlib import Path

import can
import pytest

from tests.bench.cli_in_process import bench_in_process

BIN = Path(sys.executable).parent
IMU_BENCH = str(BIN / "imu-bench")
# one xdist group: under --dist loadgroup (make test) one worker makes the module's shared
# fixture (a whole run through the CLI, or the processes of the bad inputs), not both
pytestmark = pytest.mark.xdist_group("test_cli_run")

RESULT_KEYS = {"scenario", "verdict", "t_end_s", "alignment_state", "truth", "estimate", "error", "predicted",
               "tolerance", "frames", "artifacts"}
ANGLE_KEYS = {"roll_rad", "pitch_rad", "heading_rad"}
FRAME_KEYS = {"imu_sent", "imu_samples_valid", "imu_samples_lost", "crc_errors", "counter_errors", "ins_received"}
TIMELINE_COLS = ["t_s", "state", "roll_err_rad", "pitch_err_rad", "heading_err_rad", "heading_inst_err_rad",
                 "pred_roll_err_rad", "pred_pitch_err_rad", "pred_heading_err_rad"]


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    p = subprocess.run([IMU_BENCH, "run", "paper-fig6-8", "--out", str(out), "--json", str(out / "copy.json")],
                       capture_output=True, text=True, timeout=300)
    return out, p


@pytest.mark.slow  # the whole paper run through the CLI, with its plot
def test_run_writes_every_artifact(paper_run):
    out, p = paper_run
    assert p.returncode == 0, p.stdout + p.stderr
    assert "verdict: PASS" in p.stdout
    result = json.loads((out / "result.json").read_text())
    assert RESULT_KEYS <= set(result)
    for k in ("truth", "estimate", "error", "predicted", "tolerance"):
        assert ANGLE_KEYS <= set(result[k]), k
    assert FRAME_KEYS <= set(result["frames"])
    assert result["verdict"] == "pass" and result["alignment_state"] == "aligned"
    assert result["t_end_s"] == pytest.approx(300.0, abs=0.1)  # start 0 + coarse 0 + fine 300 s
    for name in ("log", "timeline", "plot", "manifest"):
        assert Path(result["artifacts"][name]).is_file(), name
    assert json.loads((out / "copy.json").read_text()) == result
    header = (out / "timeline.csv").read_text().splitlines()[0].split(",")
    assert all(c in header for c in TIMELINE_COLS)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["seed"] == 1
    assert set(manifest["dbc"]) == {"imu_classic.dbc"} and len(manifest["dbc"]["imu_classic.dbc"]) == 64
    assert {"python-can", "cantools", "numpy"} <= set(manifest["versions"])


@pytest.mark.slow  # the whole paper run through the CLI
def test_log_rereads_with_the_counts_the_result_states(paper_run):
    out, _ = paper_run
    result = json.loads((out / "result.json").read_text())
    sample_ids = set(range(0x100, 0x106))
    imu_ids = sample_ids | {0x110}  # the six sample frames and IMU_STATUS
    ins_ids = {0x200, 0x201, 0x202, 0x203, 0x210, 0x211, 0x212, 0x213, 0x214}
    n_imu = n_ins = n = n_sample = 0
    for m in can.LogReader(str(out / "frames.log")):
        n += 1
        n_imu += m.arbitration_id in imu_ids
        n_sample += m.arbitration_id in sample_ids
        n_ins += m.arbitration_id in ins_ids
    assert n_imu == result["frames"]["imu_sent"]
    # 300 s at 100 Hz, six frames per sample in the classic layout, IMU_STATUS every 100 ms
    assert n_sample == 300 * 100 * 6
    assert n_imu - n_sample == 300 * 10
    assert n_ins == result["frames"]["ins_received"]
    assert n == result["frames"]["recorded"]
    assert result["frames"]["imu_samples_lost"] == 0 and result["frames"]["crc_errors"] == 0


@pytest.mark.slow  # the whole paper run through the CLI
def test_no_progress_bar_without_a_tty(paper_run):
    _, p = paper_run
    assert "sample/s" not in p.stderr and "\r" not in p.stderr and "it/s" not in p.stderr


@pytest.mark.slow  # the paper run on a pseudo-terminal, until its bar shows (after tqdm's 2 s delay)
def test_progress_bar_on_a_tty(tmp_path):
    # a pseudo-terminal as stdout/stderr: tqdm shows up once the run lasts longer than its 2 s delay
    pid, fd = pty.fork()
    if pid == 0:
        # a real terminal has a size; a fresh pseudo-terminal says 0 x 0, where tqdm draws nothing
        fcntl.ioctl(1, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
        os.execv(IMU_BENCH, [IMU_BENCH, "run", "paper-fig6-8", "--out", str(tmp_path / "r"), "--no-plot"])
    chunks = []
    stopped = False
    while True:
        try:
            data = os.read(fd, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
        text = b"".join(chunks).decode(errors="replace")
        if not stopped and "sample" in text and "%" in text:  # the bar is up: the rest of the run proves nothing more
            os.kill(pid, signal.SIGTERM)  # the run stops at its next step (tests/bench/test_interrupt.py)
            stopped = True
    os.waitpid(pid, 0)
    text = b"".join(chunks).decode(errors="replace")
    assert "sample" in text and "%" in text, text[-2000:]


def test_bad_scenario_exit_2_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[site]\nlatitude_deg = 36.0\n[imu.accel]\nwarmup_us = [30.0, 30.0, 0.0]\n')
    p = subprocess.run([IMU_BENCH, "run", str(bad), "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "warmup_us" in lines[0] and "warmup_ug" in lines[0], p.stderr
    assert "Traceback" not in p.stderr


# ------------------------------------------------------------------ file-system problems (issue 13, item 6)
SHORT = '[site]\nlatitude_deg = 36.37\n[alignment]\ninitial = "given"\nfine_s = 3.0\n'


def _one_line_2(p):
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    return lines[0]


@pytest.mark.parametrize("case", ["out-is-a-file", "out-under-a-file", "out-in-proc", "json-is-a-directory",
                                  "json-in-proc", "json-under-a-file"])
def test_file_system_problems_are_refused_before_the_run(tmp_path, case, capsys):
    scen = tmp_path / "s.toml"
    scen.write_text(SHORT)
    afile = tmp_path / "afile"
    afile.write_text("not a directory\n")
    out = tmp_path / "out"
    args = {"out-is-a-file": ["--out", afile], "out-under-a-file": ["--out", afile / "sub"],
            "out-in-proc": ["--out", "/proc/imu-bench-test"],
            "json-is-a-directory": ["--out", out, "--json", tmp_path],
            "json-in-proc": ["--out", out, "--json", "/proc/imu-bench-test.json"],
            "json-under-a-file": ["--out", out, "--json", afile / "r.json"]}[case]
    argv = ["run", str(scen), "--no-plot", "-q", *map(str, args)]
    # one case through the console script (its exit status, its stderr), the others through its
    # main in this process (tests/bench/cli_in_process.py): what is refused, and that it is refused
    # before a run starts, is the same function's work either way
    if case == "out-is-a-file":
        p = subprocess.run([IMU_BENCH, *argv], capture_output=True, text=True, timeout=120)
    else:
        p = bench_in_process(capsys, *argv)
    line = _one_line_2(p)
    assert ("--out" if case.startswith("out") else "--json") in line
    assert not out.exists()  # refused up front: no run was started
    assert afile.read_text() == "not a directory\n"


def test_a_write_that_fails_after_the_run_keeps_the_run_and_exits_2(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(SHORT)
    out = tmp_path / "out"
    p = subprocess.run([IMU_BENCH, "run", str(scen), "--no-plot", "-q", "--out", str(out), "--json", "/dev/full"],
                       capture_output=True, text=True, timeout=120)
    line = _one_line_2(p)
    assert "--json /dev/full" in line and str(out) in line
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and json.loads((out / "result.json").read_text())["verdict"] == "pass"


def test_stdout_on_a_full_device_is_one_line_exit_2(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(SHORT)
    out = tmp_path / "out"
    with open("/dev/full", "w") as full:
        p = subprocess.run([IMU_BENCH, "run", str(scen), "--no-plot", "--out", str(out)], stdout=full,
                           stderr=subprocess.PIPE, text=True, timeout=120)
    p.stdout = ""
    assert "stdout" in _one_line_2(p)
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"  # the run is kept


@pytest.mark.parametrize("cmd", ["record", "replay"])
def test_record_and_replay_to_proc_are_one_line_exit_2(tmp_path, cmd):
    src = tmp_path / "a.log"
    src.write_text("(0.000000) vcan0 123#00 R\n")
    args = {"record": ["record", "-i", "virtual", "-c", "x", "--out", "/proc/x.log", "--duration", "0.1"],
            "replay": ["replay", str(src), "--asap", "--out", "/proc/x.log"]}[cmd]
    p = subprocess.run([IMU_BENCH, *args], capture_output=True, text=True, timeout=60)
    assert "/proc/x.log" in _one_line_2(p)


def test_record_refuses_to_overwrite_an_existing_log(tmp_path):
    out = tmp_path / "cap.log"
    out.write_text("(0.000000) vcan0 123#00 R\n")
    p = subprocess.run([IMU_BENCH, "record", "-i", "virtual", "-c", "x", "--out", str(out), "--duration", "0.1"],
                       capture_output=True, text=True, timeout=60)
    assert "already exists" in _one_line_2(p)
    assert out.read_text() == "(0.000000) vcan0 123#00 R\n"


@pytest.mark.parametrize("fmt", [".blf", ".asc", ".csv", ".trc", ".mf4"])  # a 3 s run each
def test_every_log_format_records_every_frame(tmp_path, fmt, capsys):
    # .blf numbers channels in 16 bits: the in-process bus's long unique name used to crash its
    # writer (struct.error); every frame must be in the log, read back by python-can's own reader.
    # .blf through the console script; the others through its main in this process (the recorder
    # and python-can's writers are the same either way)
    scen = tmp_path / "s.toml"
    scen.write_text(SHORT)
    out = tmp_path / "run"
    argv = ["run", str(scen), "--out", str(out), "--no-plot", "-q", "--log-format", fmt]
    if fmt == ".blf":
        p = subprocess.run([IMU_BENCH, *argv], capture_output=True, text=True, timeout=120)
    else:
        p = bench_in_process(capsys, *argv)
    assert p.returncode in (0, 1, 3) and "Traceback" not in p.stderr, p.stderr
    result = json.loads((out / "result.json").read_text())
    assert sum(1 for _ in can.LogReader(str(out / f"frames{fmt}"))) == result["frames"]["recorded"] > 0
