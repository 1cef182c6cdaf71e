"""Run directories are owned, locked and never silently reused (issue 13, items 2 and 3).

- two real `imu-bench run` processes on one --out: the second is refused in one line (exit 2),
  the first finishes unaffected (its frames alone in its log); a killed run leaves no stale lock.
  The other cases call the CLI's main in process (``bench_here``): they are about the directory,
  not the process boundary;
- a directory holding a previous run is refused; --force replaces it without leaving a mix of
  the old run's files and the new one's; it never deletes what no run writes;
- default run directories are unique; artifacts are written whole or not at all.
"""

import hashlib
import json
import signal
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bench.store import rundir
from bench.run import runner
from bench.errors import InputError
from tests.bench.cli_in_process import bench_in_process

IMU_BENCH = str(Path(sys.executable).parent / "imu-bench")
# 60 s of IMU time in process: a few seconds of wall time, long enough for a second run to try
SCEN_A = '[site]\nlatitude_deg = 36.37\n[alignment]\ninitial = "given"\nfine_s = 60.0\n'
SCEN_B = 'name = "other"\n[site]\nlatitude_deg = -20.0\n[alignment]\ninitial = "given"\nfine_s = 3.0\n'


def _bench(*args, cwd=None, timeout=120):
    return subprocess.run([IMU_BENCH, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=cwd)


@pytest.fixture
def bench_here(capsys, monkeypatch):
    """``_bench`` in this process (tests/bench/cli_in_process.py), for the tests about what a run
    does to its directory; what only separate processes show (a lock held by another process, a
    killed run) keeps ``_bench`` and ``Popen``."""

    def call(*args, cwd=None):
        if cwd is not None:
            monkeypatch.chdir(cwd)
        return bench_in_process(capsys, *args)

    return call


def _digest(d: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir()) if p.is_file() and p.name != ".lock"}


def _one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def _log_lines(path: Path) -> int:
    return sum(1 for ln in path.read_text().splitlines() if ln.strip())


@pytest.fixture
def scenarios(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(SCEN_A)
    b.write_text(SCEN_B)
    return a, b


@pytest.mark.slow  # two concurrent runs
def test_second_run_on_a_directory_in_use_is_refused(tmp_path, scenarios):
    a, b = scenarios
    out = tmp_path / "D"
    first = subprocess.Popen([IMU_BENCH, "run", str(a), "--out", str(out), "--no-plot", "-q"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # ready signal: the first run holds its lock and has written its manifest ("running")
        t0 = time.monotonic()
        while not ((out / ".lock").exists() and (out / "manifest.json").exists()):
            assert first.poll() is None, first.communicate()
            assert time.monotonic() - t0 < 120, "the first run never started"
            time.sleep(0.01)
        assert json.loads((out / "manifest.json").read_text())["status"] == "running"
        # held still while the others try (SIGSTOP keeps its lock): on any host, however slow the
        # others start, the first run is still in progress when they come
        first.send_signal(signal.SIGSTOP)
        try:
            second = _bench("run", b, "--out", out, "--no-plot", "-q")
            # and --force does not break in either: the lock is checked before anything else
            forced = _bench("run", b, "--out", out, "--no-plot", "-q", "--force")
        finally:
            first.send_signal(signal.SIGCONT)
        out1, err1 = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
    for p in (second, forced):
        assert p.returncode == 2, p.stdout + p.stderr
        line = _one_line(p.stderr)
        assert "another run is using this directory" in line and f"pid {first.pid}" in line
    # the first run is unaffected: its verdict, its manifest, its frames only
    assert first.returncode == 0, out1 + err1
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["scenario"] == "a"
    assert _log_lines(out / "frames.log") == manifest["frames_recorded"]
    assert json.loads((out / "result.json").read_text())["frames"]["recorded"] == manifest["frames_recorded"]
    assert not list(tmp_path.glob("D.replaced-*"))


def test_lock_is_per_open_file_so_a_second_claim_in_one_process_is_refused(tmp_path):
    d = rundir.claim(tmp_path / "D")
    try:
        with pytest.raises(InputError, match="another run is using this directory"):
            rundir.claim(tmp_path / "D")
    finally:
        d.release()
    rundir.claim(tmp_path / "D").release()  # released: free again (only the lock file is in it)


def test_a_refused_directory_keeps_nothing_of_the_claim(tmp_path):
    # a user's directory with files of its own: refused, with and without force, and no lock file
    # is left behind in it; a lock file that was there before the claim stays (a previous run's)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine\n")
    for force in (False, True):
        with pytest.raises(InputError):
            rundir.claim(mine, force=force)
        assert sorted(os.listdir(mine)) == ["notes.txt"]
    (mine / rundir.LOCK_NAME).write_text("")
    with pytest.raises(InputError, match="is not empty"):
        rundir.claim(mine)
    assert sorted(os.listdir(mine)) == [rundir.LOCK_NAME, "notes.txt"]


def test_a_previous_run_is_refused_and_left_as_it_was(tmp_path, scenarios, bench_here):
    a, b = scenarios
    out = tmp_path / "D"
    assert bench_here("run", b, "--out", out, "-q", "--no-plot").returncode == 0
    before = _digest(out)
    p = bench_here("run", a, "--out", out, "-q", "--no-plot")
    assert p.returncode == 2
    line = _one_line(p.stderr)
    assert "holds a previous run" in line and "--force" in line
    assert _digest(out) == before


def test_a_directory_with_other_files_is_refused_even_with_force(tmp_path, scenarios, bench_here):
    _, b = scenarios
    out = tmp_path / "D"
    (out / "sub").mkdir(parents=True)
    (out / "notes.txt").write_text("mine\n")
    p = bench_here("run", b, "--out", out, "-q", "--no-plot")
    assert p.returncode == 2 and "is not empty" in _one_line(p.stderr)
    p = bench_here("run", b, "--out", out, "-q", "--no-plot", "--force")
    assert p.returncode == 2 and "--force replaces a previous run only" in _one_line(p.stderr)
    assert (out / "notes.txt").read_text() == "mine\n" and (out / "sub").is_dir()


@pytest.mark.slow  # two whole runs, one with its plot (about 1.5 s in process)
def test_force_replaces_a_previous_run_without_a_mix(tmp_path, scenarios, bench_here):
    a, b = scenarios
    out = tmp_path / "D"
    assert bench_here("run", b, "--out", out, "-q").returncode == 0  # frames.log and plot.png
    assert (out / "frames.log").is_file() and (out / "plot.png").is_file()
    p = bench_here("run", b, "--out", out, "-q", "--force", "--log-format", ".asc", "--no-plot")
    assert p.returncode == 0, p.stdout + p.stderr
    # only the new run's files: no frames.log beside frames.asc, no plot of the old run
    names = {n for n in os.listdir(out)}
    assert "frames.asc" in names and "frames.log" not in names and "plot.png" not in names
    assert json.loads((out / "manifest.json").read_text())["log"] == "frames.asc"
    assert not list(tmp_path.glob("D.replaced-*"))  # the previous run is gone once the new one is committed


@pytest.mark.slow  # two runs through the CLI
def test_force_that_fails_before_writing_puts_the_previous_run_back(tmp_path, scenarios):
    _, b = scenarios
    out = tmp_path / "D"
    assert _bench("run", b, "--out", out, "-q", "--no-plot").returncode == 0
    before = _digest(out)
    faulty = tmp_path / "faulty.toml"
    faulty.write_text(SCEN_B + '[[faults]]\nkind = "drop"\ntarget = "IMU_GYRO_X"\nstart_s = 1.0\ncount = 1\n')
    # across processes a [[faults]] table is refused after the directory was claimed, before any file
    p = _bench("run", faulty, "--out", out, "-q", "--no-plot", "--force", "-i", "socketcan", "-c", "vcan9")
    assert p.returncode == 2 and "[[faults]]" in _one_line(p.stderr)
    assert _digest(out) == before
    assert not list(tmp_path.glob("D.replaced-*"))


def test_default_run_directories_are_unique_and_made_here(tmp_path):
    made = {runner.default_out_dir("x", root=tmp_path) for _ in range(5)}  # all within one second
    assert len(made) == 5 and all(p.is_dir() and p.parent == tmp_path for p in made)
    assert all(p.name.startswith("x-") for p in made)


def test_default_run_directory_through_the_cli(tmp_path, scenarios, bench_here):
    _, b = scenarios
    for _ in range(2):
        assert bench_here("run", b, "-q", "--no-plot", cwd=tmp_path).returncode == 0
    dirs = sorted((tmp_path / "runs").iterdir())
    assert len(dirs) == 2 and all((d / "manifest.json").is_file() for d in dirs)


class _Boom(Exception):
    pass


def test_atomic_write_keeps_the_old_file_when_the_write_fails(tmp_path):
    target = tmp_path / "result.json"
    target.write_text("old\n")
    with pytest.raises(_Boom):
        with rundir.atomic_open(target) as f:
            f.write("half of the new")
            raise _Boom()
    assert target.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["result.json"]  # no temporary file left behind
    rundir.atomic_write_text(target, "new\n")
    assert target.read_text() == "new\n" and os.listdir(tmp_path) == ["result.json"]


def test_a_run_refused_before_its_first_frame_leaves_nothing_to_force_away(tmp_path, scenarios, bench_here):
    _, b = scenarios
    bad = tmp_path / "bad.toml"
    # the fault table is checked by the runner once the manifest exists (it records the faults)
    bad.write_text(SCEN_B + '[[faults]]\nkind = "dorp"\nstart_s = 1.0\n')
    out = tmp_path / "D"
    p = bench_here("run", bad, "--out", out, "-q", "--no-plot")
    assert p.returncode == 2 and "dorp" in _one_line(p.stderr)
    assert not out.exists()
    kept = tmp_path / "E"
    kept.mkdir()  # an empty directory given by the user stays, with no run in it (the lock file is no run)
    assert bench_here("run", bad, "--out", kept, "-q", "--no-plot").returncode == 2
    assert kept.is_dir() and set(os.listdir(kept)) <= {".lock"}
    assert bench_here("run", b, "--out", out, "-q", "--no-plot").returncode == 0


@pytest.mark.slow  # a run killed, then another
def test_a_killed_run_leaves_no_stale_lock(tmp_path, scenarios):
    a, b = scenarios
    out = tmp_path / "D"
    p = subprocess.Popen([IMU_BENCH, "run", str(a), "--out", str(out), "--no-plot", "-q"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while not (out / "manifest.json").exists():
        assert p.poll() is None and time.monotonic() - t0 < 120
        time.sleep(0.01)
    p.kill()  # SIGKILL: no handler runs; the kernel drops the flock with the process
    p.wait(30)
    assert json.loads((out / "manifest.json").read_text())["status"] == "running"
    q = _bench("run", b, "--out", out, "-q", "--no-plot")
    assert q.returncode == 2 and "holds a previous run" in _one_line(q.stderr)  # not "in use"
    q = _bench("run", b, "--out", out, "-q", "--no-plot", "--force")
    assert q.returncode == 0, q.stdout + q.stderr
    assert json.loads((out / "manifest.json").read_text())["scenario"] == "other"
