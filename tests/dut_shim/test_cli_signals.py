"""dut-shim and signals over its whole life: start-up, run and finalisation (issue 13).

SIGINT and SIGTERM each give one line on stderr and exit status 130 / 143; the summary file is
written atomically (temporary file, then rename) and says it was interrupted. No sleeps: the
start-up phase is held open by a FIFO given as --config (the child blocks reading it, with its
handlers installed, until the test opens the writing end), the run phase is entered when the
--ready-file appears, and finalisation is reached in-process by a summary write that signals.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid

import pytest

from dut_shim import cli
from test_bus import write_config
from tests.schedstate import scheduling, scheduling_put_back

STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


def channel():
    return f"dut-sig-{uuid.uuid4().hex[:10]}"


def spawn(*args):
    return subprocess.Popen([sys.executable, "-m", "dut_shim.cli", *args], stderr=subprocess.PIPE, text=True)


def wait_for(path, proc, timeout_s=60.0):
    """Until ``path`` exists (the child's ready file); fails if the child ends first."""
    t_end = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < t_end, f"{path} never appeared"
        time.sleep(0.01)


def finish(proc):
    try:
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    return err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_start_up(tmp_path, sig):
    fifo = tmp_path / "shim.json"
    os.mkfifo(fifo)
    summary = tmp_path / "dut-summary.json"
    proc = spawn("-i", "virtual", "-c", channel(), "--config", str(fifo), "--summary", str(summary))
    try:
        fd = os.open(fifo, os.O_WRONLY)  # returns once the child opened it to read: it is in start-up
        proc.send_signal(sig)
        err = finish(proc)
        os.close(fd)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == STATUS[sig], err
    lines = err.strip().splitlines()
    assert lines == [f"dut-shim: interrupted by {signal.Signals(sig).name} during start-up"]
    rep = json.loads(summary.read_text())
    assert rep["interrupted"] is True and rep["complete"] is False and rep["signal"] == signal.Signals(sig).name
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_the_run(tmp_path, sig):
    cfg = write_config(tmp_path)
    ready, summary = tmp_path / "dut.ready", tmp_path / "dut-summary.json"
    proc = spawn("-i", "virtual", "-c", channel(), "--config", str(cfg), "--ready-file", str(ready),
                 "--summary", str(summary))
    wait_for(ready, proc)
    proc.send_signal(sig)
    err = finish(proc)
    assert proc.returncode == STATUS[sig], err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"dut-shim: stopped by {signal.Signals(sig).name}: state=")
    assert "Traceback" not in err
    rep = json.loads(summary.read_text())
    assert rep["interrupted"] is True and rep["complete"] is False
    assert "counters" in rep and {"late_max_s", "late_p99_s", "late_ticks"} <= set(rep)


def test_a_complete_run_says_so_and_exits_0(tmp_path):
    summary = tmp_path / "dut-summary.json"
    proc = spawn("-i", "virtual", "-c", channel(), "--config", str(write_config(tmp_path)), "--duration", "0.5",
                 "--summary", str(summary))
    err = finish(proc)
    assert proc.returncode == 0, err
    rep = json.loads(summary.read_text())
    assert rep["interrupted"] is False and rep["complete"] is True and rep["signal"] is None
    assert rep["ticks"] > 0 and 0 <= rep["late_p99_s"] <= rep["late_max_s"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_finalisation_marks_the_summary_interrupted(tmp_path, monkeypatch, sig):
    # In-process: the first summary write raises the signal in this very process (the handler is
    # dut-shim's own); the file is then rewritten, marked interrupted, and main returns 130/143.
    summary = tmp_path / "dut-summary.json"
    real = cli.write_summary
    calls = []

    def write_and_signal(path, report):
        calls.append(report["interrupted"])
        if len(calls) == 1:
            os.kill(os.getpid(), sig)
        real(path, report)

    monkeypatch.setattr(cli, "write_summary", write_and_signal)
    status = cli.main(["-i", "virtual", "-c", channel(), "--config", str(write_config(tmp_path)),
                       "--duration", "0.2", "--summary", str(summary)])
    assert status == STATUS[sig]
    assert calls == [False, True]
    rep = json.loads(summary.read_text())
    assert rep["interrupted"] is True and rep["complete"] is False and rep["signal"] == signal.Signals(sig).name


def test_summary_is_replaced_atomically_and_never_half_written(tmp_path):
    # The write goes to a temporary file in the same directory, then os.replace: a reader sees the
    # old file or the new one, and a failed write leaves the old one and no temporary file.
    target = tmp_path / "s.json"
    target.write_text('{"old": true}\n')

    with pytest.raises(TypeError):
        cli.write_summary(target, {"bad": object()})
    assert json.loads(target.read_text()) == {"old": True}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json"]
    cli.write_summary(target, {"new": 1})
    assert json.loads(target.read_text()) == {"new": 1}


@pytest.mark.parametrize("value", ["inf", "nan", "0", "-1"])
def test_bad_duration_is_one_line_with_status_2(tmp_path, value):
    r = subprocess.run([sys.executable, "-m", "dut_shim.cli", "-i", "virtual", "-c", "x", "--config",
                        str(write_config(tmp_path)), "--duration", value], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        f"dut-shim: --duration must be a finite number of seconds > 0, got {float(value)!r}"]


def test_the_handlers_come_before_the_heavy_imports():
    # python-can, cantools and numpy take seconds to import in a guest: dut-shim must have its
    # handlers installed by then, so importing the command's module must not pull them in. It
    # imports dbc.program (the programs' edges, standard library only) and nothing of dbc's codec.
    heavy = ("can", "cantools", "numpy", "dbc.codec", "dbc.contract")
    code = f"import sys, dut_shim.cli; print(sorted(m for m in {heavy!r} if m in sys.modules), 'dbc.program' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "[] True", r.stdout + r.stderr


def test_realtime_is_left_before_the_summary(tmp_path, monkeypatch):
    """SCHED_FIFO for the loop only (dut_shim.cli): the summary and the exit run at the policy the
    process had, so they never hold off another real-time process of the bench on one CPU."""
    seen = []
    real = cli.write_summary
    monkeypatch.setattr(cli, "write_summary", lambda path, report: (seen.append(scheduling()), real(path, report)))
    with scheduling_put_back() as before:  # main() runs in this test's thread
        status = cli.main(["-i", "virtual", "-c", channel(), "--config", str(write_config(tmp_path)),
                           "--duration", "0.2", "--realtime", "--summary", str(tmp_path / "s.json")])
        after = scheduling()
    assert status == 0
    assert seen == [before] and after == before
