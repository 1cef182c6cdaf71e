"""Suite-wide collection rules. The tiers (Makefile, README "Tests"):

- ``make check``: ``-m 'not socketcan and not slow'``: the fast tier (about a minute on 2
  cores), every module covered by at least one fast test; the calibration studies are skipped.
- ``make test``: everything but ``calibration``: the fast tier, the ``slow`` tests (each over
  about 2 s: whole scenario runs, processes killed mid-run, long reference integrations) and the
  ``socketcan`` tier (native vcan or user-mode Linux).
- ``make calibrate``: ``-m calibration``: the long statistical studies (the 50-seed noise
  campaign, the full mutation grid, the 30-trial signal chaos: minutes each), of which
  ``make test`` runs the small regression versions (a handful of seeds, the quick mutant cells,
  the signal at each phase of tests/bench/test_interrupt.py).

``calibration`` tests are skipped unless asked for: a ``-m`` expression that names the marker
(not negated), or ``IMU_BENCH_CALIBRATE=1`` in the environment (``IMU_BENCH_SLOW=1``, its name
when the studies were marked ``slow``, still works).

Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``) every ``socketcan`` test is in
one group (``socketcan_group``), so one worker runs the SocketCAN tier in order on its one provider
(a user-mode Linux guest is booted once per worker that needs it) while the other takes the rest. The tier measures
the host before it runs (tests/socketcan/socketcan_helpers.py), so a busy neighbour is allowed
for; so do the paced tests elsewhere (tests/hostprobe.py).
"""

from __future__ import annotations

import os
import re

import pytest

CALIBRATION_ENV = "IMU_BENCH_CALIBRATE"
OLD_CALIBRATION_ENV = "IMU_BENCH_SLOW"


def calibration_asked(markexpr: str, env=os.environ) -> bool:
    """True when the ``-m`` expression names ``calibration`` other than as ``not calibration``, or
    ``IMU_BENCH_CALIBRATE`` (or its old name ``IMU_BENCH_SLOW``) is 1 / true / yes."""
    if re.search(r"(?<!not )\bcalibration\b", re.sub(r"\s+", " ", markexpr or "")):
        return True
    return any(env.get(k, "").strip().lower() in ("1", "true", "yes") for k in (CALIBRATION_ENV, OLD_CALIBRATION_ENV))


def pytest_collection_modifyitems(config, items):
    asked = calibration_asked(config.getoption("-m") or "")
    skip = pytest.mark.skip(reason=f"calibration study: run with make calibrate (pytest -m calibration) "
                                   f"or {CALIBRATION_ENV}=1")
    for item in items:
        if not asked and item.get_closest_marker("calibration") is not None:
            item.add_marker(skip)
        if item.get_closest_marker("socketcan") is not None:
            item.add_marker(pytest.mark.xdist_group(socketcan_group(item.nodeid)))


# The SocketCAN tier in one xdist group, one guest. Two groups with a guest each were tried: the
# suite is CPU-bound on 2 cores (16 min user + 9 min system for 14 min wall, the system time mostly
# the guests'), so a second guest added its boot and its own host probes and made both guests'
# paced runs late, without shortening the whole. A module named here gets a group of its own.
SOCKETCAN_GROUPS: dict[str, str] = {}


def socketcan_group(nodeid: str) -> str:
    """The xdist group of a ``socketcan`` test: the one named in SOCKETCAN_GROUPS for its module,
    else ``socketcan``."""
    module = nodeid.split("::", 1)[0].rsplit("/", 1)[-1]
    return SOCKETCAN_GROUPS.get(module, "socketcan")
