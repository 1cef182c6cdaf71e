"""Suite-wide collection rules (the tiers are in the Makefile: check, test, slow).

- ``slow`` tests (the mutation grid, the 50-seed noise campaign, the 30-trial signal chaos:
  minutes each) run only when asked: ``pytest -m slow`` (``make slow``) or ``IMU_BENCH_SLOW=1``.
- Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``) every ``socketcan`` test is in
  one group, so one worker runs the SocketCAN tier in order on its one provider (a user-mode Linux
  guest is booted once per worker that needs it) while the other takes the rest. The tier measures
  the host before it runs (tests/socketcan/socketcan_helpers.py), so a busy neighbour is allowed for.
"""

from __future__ import annotations

import os

import pytest


def pytest_collection_modifyitems(config, items):
    asked = "slow" in (config.getoption("-m") or "") or \
        os.environ.get("IMU_BENCH_SLOW", "").strip().lower() in ("1", "true", "yes")
    skip = pytest.mark.skip(reason="slow test: run with make slow (pytest -m slow) or IMU_BENCH_SLOW=1")
    for item in items:
        if not asked and item.get_closest_marker("slow") is not None:
            item.add_marker(skip)
        if item.get_closest_marker("socketcan") is not None:
            item.add_marker(pytest.mark.xdist_group("socketcan"))
