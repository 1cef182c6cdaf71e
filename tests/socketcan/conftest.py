"""The SocketCAN tier: every test here runs against the provider of ``bench.pytest_plugin``.

Natively the programs run on this host; on a kernel without CAN they run inside the one
user-mode Linux guest booted for the test session (same paths, the host's file system).
"""

from __future__ import annotations

import sys

import pytest

from socketcan_helpers import TIER_SCENARIOS, probe_host

from bench.socketcan import trust as socketcan_trust


@pytest.fixture(autouse=True)
def _private_vcan_state(tmp_path, monkeypatch):
    """`imu-bench vcan` children of the tier keep their state in tmp_path, never in the shared default."""
    monkeypatch.setenv(socketcan_trust.ENV_STATE_DIR, str(tmp_path / "vcan-state"))


@pytest.fixture
def run_py(socketcan_session):
    """Run Python code where the channels are; returns the CompletedProcess (stdout parsed by the test)."""

    def run(code: str, *args: str, timeout_s: float = 120.0, check: bool = True):
        r = socketcan_session.run([sys.executable, "-c", code, *args], timeout_s=timeout_s)
        if check:
            assert r.returncode == 0, r.stderr
        return r

    return run


@pytest.fixture(scope="session")
def probes(socketcan_session, tmp_path_factory):
    """The host probe per layout, measured once for the tier on first use (socketcan_helpers.probe_host):
    the tier's modules run in one xdist group, one after the other, on the one provider."""
    cache = {}

    def get(layout: str):
        if layout not in cache:
            # FD carries one frame per sample instead of six: what the host keeps in classic it keeps in FD
            kept = get("classic").best_kept if layout == "fd" else None
            cache[layout] = probe_host(socketcan_session, TIER_SCENARIOS[layout], layout,
                                       tmp_path_factory.mktemp(f"probe-{layout}"), kept_at=kept)
            print(cache[layout].line())
        return cache[layout]

    return get
