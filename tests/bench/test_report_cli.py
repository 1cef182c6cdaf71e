"""`imu-bench run --report FILE.html --junit FILE.xml` end to end; bad paths refused before the run."""

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_report_junit import validate  # noqa: E402
from tests.bench.cli_in_process import bench_in_process  # noqa: E402

IMU_BENCH = str(Path(sys.executable).parent / "imu-bench")
SHORT = '[site]\nlatitude_deg = 36.37\n[alignment]\ninitial = "given"\nfine_s = 3.0\n'
FAULTED = SHORT + '[[faults]]\nkind = "drop"\nstart_s = 1.0\nduration_s = 0.5\n'


def _run(*args, timeout=180):
    return subprocess.run([IMU_BENCH, "run", *map(str, args)], capture_output=True, text=True, timeout=timeout)


# one refusal through the console script itself (its exit status and stderr); the others call its
# main in process (tests/bench/cli_in_process.py): they are about which path is refused and when
IN_A_PROCESS = "report-in-proc"


def _one_line_2(p):
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1 and "Traceback" not in p.stderr, (p.returncode, p.stderr)
    return lines[0]


@pytest.mark.slow
def test_a_faulted_run_writes_both(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(FAULTED)
    rep, jx = tmp_path / "r" / "run.html", tmp_path / "run.xml"  # a missing folder is made
    p = _run(scen, "--out", tmp_path / "out", "-q", "--report", rep, "--junit", jx)
    assert p.returncode == 1, p.stdout + p.stderr  # the drop fails the run
    root = validate(jx.read_text())
    assert int(root.attrib["failures"]) >= 1
    text = rep.read_text()
    assert "data:image/png;base64," in text and "drop" in text and "FAIL" in text
    assert sorted(q.name for q in tmp_path.iterdir()) == ["out", "r", "run.xml", "s.toml"]  # no temporaries


@pytest.mark.parametrize("case", ["report-in-proc", "junit-is-a-directory", "junit-under-a-file",
                                  "report-is-the-scenario", "junit-is-the-json", "report-is-a-run-file"])
def test_bad_paths_are_refused_before_the_run(tmp_path, case, capsys):
    scen = tmp_path / "s.toml"
    scen.write_text(SHORT)
    afile = tmp_path / "afile"
    afile.write_text("x\n")
    out = tmp_path / "out"
    args = {"report-in-proc": ["--report", "/proc/imu-bench-test.html"],
            "junit-is-a-directory": ["--junit", tmp_path],
            "junit-under-a-file": ["--junit", afile / "j.xml"],
            "report-is-the-scenario": ["--report", scen],
            "junit-is-the-json": ["--json", tmp_path / "r.json", "--junit", tmp_path / "r.json"],
            "report-is-a-run-file": ["--report", out / "result.json"]}[case]
    argv = [scen, "--no-plot", "-q", "--out", out, *args]
    p = _run(*argv, timeout=120) if case == IN_A_PROCESS else bench_in_process(capsys, "run", *argv)
    line = _one_line_2(p)
    assert ("--report" if "report" in case else "--junit") in line, line
    assert not out.exists() and scen.read_text() == SHORT


def test_a_report_that_cannot_be_written_after_the_run_keeps_the_run(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(SHORT)
    out = tmp_path / "out"
    p = _run(scen, "--no-plot", "-q", "--out", out, "--junit", "/dev/full", "--report", tmp_path / "r.html")
    line = _one_line_2(p)
    assert "--junit /dev/full" in line and str(out) in line
    assert (out / "result.json").is_file() and (tmp_path / "r.html").is_file()  # the other one is written
    assert '<span class="verdict pass">PASS</span>' in (tmp_path / "r.html").read_text()
