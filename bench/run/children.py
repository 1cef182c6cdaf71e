"""The child programs of a run across processes: start one with its output in a file, wait for
its ready file, stop it (SIGINT, then SIGKILL after a grace time), and read what it left behind
(its summary JSON, the last line of its output for a one-line error)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from bench.errors import BusError
from bench.run.options import signal_caught

__all__ = ["console_script", "last_line", "read_json", "spawn", "stop_process", "wait_ready"]


def spawn(cmd: list[str], log_path: Path) -> subprocess.Popen:
    """``cmd`` in its own session (a terminal's SIGINT reaches the bench only: the bench stops its
    children itself, in order), stdout and stderr to ``log_path``."""
    f = open(log_path, "w")
    try:
        return subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
    finally:
        f.close()


def console_script(name: str) -> str:
    exe = Path(sys.executable).with_name(name)
    return str(exe) if exe.exists() else name


def stop_process(p: subprocess.Popen, sig=signal.SIGINT, timeout_s: float = 10.0) -> int | None:
    if p.poll() is None:
        try:
            p.send_signal(sig)
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)
    return p.returncode


def read_json(path: Path) -> dict:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def last_line(path: Path) -> str:
    try:
        lines = [ln for ln in Path(path).read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "(no output)"
    return lines[-1] if lines else "(no output)"


def wait_ready(p: subprocess.Popen, ready: Path, log: Path, timeout_s: float, what: str) -> None:
    """Return once ``ready`` exists; a child that exits first, or a timeout, is a one-line BusError
    naming the child and its last line of output. A caught SIGINT/SIGTERM returns at once (the
    run then stops)."""
    t0 = time.monotonic()
    while not ready.exists() and signal_caught() is None:
        if p.poll() is not None:
            raise BusError(f"{what} exited with status {p.returncode}: {last_line(log)}")
        if time.monotonic() - t0 > timeout_s:
            raise BusError(f"{what} did not become ready within {timeout_s:.0f} s: {last_line(log)}")
        time.sleep(0.02)
