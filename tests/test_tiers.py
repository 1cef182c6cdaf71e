"""The test tiers (tests/conftest.py, Makefile, pyproject markers) and the host probe (tests/hostprobe.py)."""

import re
import time
import tomllib
from pathlib import Path

import pytest

from tests import hostprobe
from tests.conftest import SOCKETCAN_GROUPS, calibration_asked, socketcan_group

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("expr,env,asked", [
    ("", {}, False),
    ("calibration", {}, True),
    ("slow or calibration", {}, True),
    ("not calibration", {}, False),
    ("not socketcan and not slow and not  calibration", {}, False),
    ("not socketcan", {"IMU_BENCH_CALIBRATE": "1"}, True),
    ("", {"IMU_BENCH_CALIBRATE": "no"}, False),
    ("", {"IMU_BENCH_SLOW": "1"}, True),
])
def test_calibration_runs_only_when_asked(expr, env, asked):
    assert calibration_asked(expr, env) is asked


def test_every_marker_the_tiers_use_is_registered_and_the_makefile_selects_them():
    ini = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    registered = {m.split(":")[0] for m in ini["markers"]}
    assert {"slow", "calibration", "socketcan"} <= registered
    make = (ROOT / "Makefile").read_text()
    rule = lambda target: re.search(rf"^{target}:.*\n\t(.*)$", make, re.M).group(1)  # noqa: E731
    assert "-m 'not socketcan and not slow'" in rule("check")
    assert "-m calibration" in rule("calibrate")
    assert " -m " not in rule("test").replace("python -m pytest", "")  # the whole suite (calibration: skipped)


def test_probe_measures_this_host():
    h = hostprobe.measure(period_s=1e-3, duration_s=0.02, work_n=3)
    assert h.sleeps == 20 and 0 <= h.late_mean_s <= h.late_max_s and 0 < h.work_best_s <= h.work_max_s
    assert "sleeps of 1 ms" in h.text() and f"on {h.cpus} CPUs" in h.text()


def test_a_value_over_its_bound_is_judged_again_by_a_second_probe(monkeypatch):
    figures = iter([0.001, 0.010, 0.001])  # the host's max lateness: before, after (busier), a third
    fake = lambda **kw: hostprobe.HostFigures(1e-3, 10, 0.0, 0.0, next(figures), 0.0, 0.0, 0.0, 0.5, 2)  # noqa: E731
    monkeypatch.setattr(hostprobe, "measure", fake)
    p = hostprobe.Probe()
    p.check("within the first bound", 0.002, lambda h: 3 * h.late_max_s)
    assert p.after is None  # no second probe needed
    p.check("within the second bound", 0.02, lambda h: 3 * h.late_max_s)
    assert p.after.late_max_s == 0.010
    with pytest.raises(AssertionError, match=r"over the bound: 0\.5 s > its bound 0\.03 s on this host "
                                             r"\(before the test: host: .*; after it: host: "):
        p.check("over the bound", 0.5, lambda h: 3 * h.late_max_s)


def test_the_watch_sees_a_stall_of_the_process_while_the_test_runs():
    p = hostprobe.Probe(period_s=1e-3, duration_s=0.02, work_n=3)
    with p:
        time.sleep(0.05)
        t_end = time.monotonic() + 0.2
        while time.monotonic() < t_end:  # the interpreter lock held in C for a moment: a stall
            bytes(50_000_000)
    assert p.during is not None and p.during.sleeps > 10
    assert p.figures().late_max_s >= p.during.late_max_s >= 0.0
    assert "during it (a watching thread)" in p.text()


def test_the_socketcan_tier_is_one_xdist_group_of_existing_modules():
    here = Path(__file__).resolve().parent / "socketcan"
    for module in SOCKETCAN_GROUPS:  # a renamed module would silently fall back to the one group
        assert (here / module).is_file(), module
    tier = {p.name for p in here.glob("test_tier_*.py")}
    assert len(tier) >= 5
    groups = {socketcan_group(f"tests/socketcan/{m}::t") for m in tier}
    assert groups == {"socketcan"} | set(SOCKETCAN_GROUPS.values())
    assert socketcan_group("tests/test_docs.py::test_z") == "socketcan"
