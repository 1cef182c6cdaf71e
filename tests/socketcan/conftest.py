"""The SocketCAN tier: every test here runs against the provider of ``bench.pytest_plugin``.

Natively the programs run on this host; on a kernel without CAN they run inside the one
user-mode Linux guest booted for the test session (same paths, the host's file system).
"""

from __future__ import annotations

import sys

import pytest


@pytest.fixture
def run_py(socketcan_session):
    """Run Python code where the channels are; returns the CompletedProcess (stdout parsed by the test)."""

    def run(code: str, *args: str, timeout_s: float = 120.0, check: bool = True):
        r = socketcan_session.run([sys.executable, "-c", code, *args], timeout_s=timeout_s)
        if check:
            assert r.returncode == 0, r.stderr
        return r

    return run
