"""Helpers of the SocketCAN tier: start receivers and wait until the kernel has their sockets,
so a sender never races a receiver that is still starting (a guest Python starts in ~0.3 s)."""

from __future__ import annotations

import json
import time
from pathlib import Path


def receivers_on(session, channel: str) -> int:
    """CAN_RAW receive registrations on ``channel`` (from /proc/net/can/rcvlist_*, where it lives)."""
    r = session.run(["sh", "-c", "cat /proc/net/can/rcvlist_all /proc/net/can/rcvlist_fil"], timeout_s=30)
    assert r.returncode == 0, r.stderr
    return sum(1 for line in r.stdout.splitlines() if line.split()[:1] == [channel] and line.rstrip().endswith("raw"))


def spawn_receiver(session, argv, channel: str, *, cwd=None, timeout_s: float = 60.0):
    """Start a receiving program and return once its socket is registered on ``channel``."""
    before = receivers_on(session, channel)
    h = session.spawn(argv, cwd=cwd)
    deadline = time.monotonic() + timeout_s
    while receivers_on(session, channel) <= before:
        assert h.poll() is None, f"{argv[0]} exited ({h.returncode}): {h.stderr.strip()}"
        assert time.monotonic() < deadline, f"{argv[0]} did not open a socket on {channel} in {timeout_s} s"
        time.sleep(0.05)
    return h


def read_json(path: Path):
    return json.loads(Path(path).read_text())
