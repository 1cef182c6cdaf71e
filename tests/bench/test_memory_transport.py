"""The in-memory transport is python-can's virtual bus, bit for bit (issue 19).

Every shipped scenario runs twice in process, over ``transport="memory"`` (the default: frames
encoded a chunk at a time by dbc.batch, no bus, the monitor and the recorder a block at a time)
and over ``transport="virtual"`` (python-can's virtual bus, frame by frame, as ``imu-bench run -i
virtual``), and what each wrote must be the same bytes: the recording (frames.log), timeline.csv,
truth.csv and result.json, once the wall-clock fields (``run.wall_s``, ``run.realtime_factor``)
are taken out and the run directory's path is written the same. The runs are cut with
``duration_s`` just past the DUT's last state change (wait, coarse, fine, the averaged heading:
``_duration_s``), and the fault runs carry every fault kind, each in its own window, so both
paths cross each kind's start and end.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.run import runner, wiring
from bench.scenario import load_scenario, override
from bench.scenario.shipped import __file__ as _shipped_init

SHIPPED = sorted(p.stem for p in Path(_shipped_init).parent.glob("*.toml"))
WALL_CLOCK = ("wall_s", "realtime_factor")  # result.json's run facts measured on the host's clock
LATE_START_S = 15.0  # late-start waits 1200 s before aligning: the same waiting, cut to 15 s

# every fault kind, each in its own window (times in s of IMU time), for both layouts
FAULTS = [
    {"kind": "drop", "start_s": 1.0, "count": 4},
    {"kind": "stall", "start_s": 1.5, "duration_s": 0.3},
    {"kind": "duplicate", "start_s": 2.2, "count": 3, "copies": 2},
    {"kind": "reorder", "start_s": 2.6, "count": 3},
    {"kind": "delay", "start_s": 3.0, "count": 3, "delay_samples": 2},
    {"kind": "jitter", "start_s": 3.4, "count": 6, "max_s": 0.05},
    {"kind": "corrupt", "start_s": 3.8, "count": 3},
    {"kind": "corrupt_valid_crc", "start_s": 4.2, "count": 3, "signal": "GyroCountX", "offset": 1000},
    {"kind": "freeze_counter", "start_s": 4.6, "count": 5},
    {"kind": "jump_counter", "start_s": 5.0, "count": 3},
    {"kind": "wrong_dlc", "start_s": 5.4, "count": 3},
    {"kind": "wrong_id", "start_s": 5.8, "count": 2, "as_id": 0x6F0},
    {"kind": "wrong_data_id", "start_s": 6.2, "count": 3},
    {"kind": "flood", "start_s": 6.6, "duration_s": 0.3, "load": 0.2},
    {"kind": "error_frames", "start_s": 7.0, "count": 4, "per_sample": 2},
    {"kind": "drop", "target": "imu_status", "start_s": 7.4, "count": 2},
    {"kind": "restart", "start_s": 8.0},
]
FAULTS_END_S = 10.0  # two seconds past the restart, the last fault


def _duration_s(s) -> float:
    """Just past the DUT's last state change: the fine alignment's start plus its settling time
    (when the averaged heading starts), plus 3 s."""
    cfg = wiring.shim_config(s).alignment
    return s.alignment.start_s + cfg.coarse_duration_s + cfg.settle_duration_s + 3.0


def _scenario(name: str):
    s = load_scenario(name)
    if name == "late-start":
        s = override(s, {"alignment.start_s": LATE_START_S})
    return s


def _run(s, out: Path, transport: str, duration_s: float, **kw) -> dict:
    opts = runner.RunOptions(out_dir=out, plot=False, duration_s=duration_s, transport=transport, **kw)
    return runner.run(s, opts).to_json()


def _comparable_json(out: Path) -> str:
    d = json.loads((out / "result.json").read_text())
    for key in WALL_CLOCK:
        d["run"].pop(key)
    return json.dumps(d, indent=2, sort_keys=True).replace(str(out), "RUN_DIR")


def assert_same_outputs(s, tmp_path: Path, duration_s: float, files=("frames.log", "timeline.csv", "truth.csv"), **kw):
    a, b = tmp_path / "memory", tmp_path / "virtual"
    ra = _run(s, a, "memory", duration_s, **kw)
    rb = _run(s, b, "virtual", duration_s, **kw)
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f"{s.name}: {f} differs between the transports"
    assert _comparable_json(a) == _comparable_json(b), f"{s.name}: result.json differs between the transports"
    return ra, rb


def test_memory_is_the_default_and_virtual_is_the_bus(tmp_path):
    assert runner.RunOptions(out_dir=tmp_path).transport == "memory"
    s = load_scenario("paper-fig6-8")
    ra, rb = assert_same_outputs(s, tmp_path, 2.0)
    assert ra["frames"]["recorded"] > 0 and ra["frames"]["imu_sent"] == rb["frames"]["imu_sent"]
    man = {t: json.loads((tmp_path / t / "manifest.json").read_text()) for t in ("memory", "virtual")}
    assert man["memory"]["interface"].startswith("memory") and man["virtual"]["interface"].startswith("virtual")


@pytest.mark.slow  # 18 runs of 4..48 s of IMU time (about 30 s of CPU)
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_same_bytes_over_both_transports(tmp_path, name):
    s = _scenario(name)
    ra, _ = assert_same_outputs(s, tmp_path, _duration_s(s))
    assert len(ra["states"]) >= 2, f"{name}: the run must cross a state change, got {ra['states']}"


@pytest.mark.slow  # 4 runs of 10 s of IMU time with every fault kind
@pytest.mark.parametrize("layout", ["classic", "fd"])
def test_every_fault_kind_same_bytes_over_both_transports(tmp_path, layout):
    s = override(load_scenario("paper-fig6-8"), {"imu.layout": layout, "faults": FAULTS})
    ra, _ = assert_same_outputs(s, tmp_path, FAULTS_END_S)
    fr = ra["frames"]
    # the faults did reach the monitor: bad CRCs, counter errors, unknown frames (flood), restarts
    assert fr["crc_errors"] > 0 and fr["counter_errors"] > 0, fr


def test_results_only_same_verdict_without_recording(tmp_path):
    s = load_scenario("paper-fig6-8")
    full = _run(s, tmp_path / "full", "memory", 3.0)
    lean = _run(s, tmp_path / "lean", "memory", 3.0, results_only=True)
    assert not (tmp_path / "lean" / "frames.log").exists() and not (tmp_path / "lean" / "plot.png").exists()
    assert lean["run"]["recording"] is False and lean["artifacts"]["log"] is None
    assert lean["frames"]["recorded"] == 0 and full["frames"]["recorded"] > 0
    assert lean["verdict"] == full["verdict"] and lean["error"] == full["error"]
    for key in ("imu_sent", "ins_received", "crc_errors", "counter_errors", "bench_imu_frames"):
        assert lean["frames"][key] == full["frames"][key], key
    assert (tmp_path / "lean" / "timeline.csv").read_bytes() == (tmp_path / "full" / "timeline.csv").read_bytes()


def test_an_unknown_transport_is_one_line(tmp_path):
    from bench.errors import InputError

    with pytest.raises(InputError, match="transport must be one of 'memory', 'virtual', got 'bogus'"):
        runner.run(load_scenario("paper-fig6-8"), runner.RunOptions(out_dir=tmp_path / "r", transport="bogus"))


@pytest.mark.slow  # three imu-bench processes
def test_cli_results_only_and_virtual(tmp_path):
    import subprocess
    import sys

    exe = Path(sys.executable).with_name("imu-bench")
    for flags, name in ((["--results-only"], "lean"), (["-i", "virtual", "--no-plot"], "virt")):
        p = subprocess.run([str(exe), "run", "paper-fig6-8", "--duration", "1", "-q", "--out", str(tmp_path / name),
                            *flags], capture_output=True, text=True, timeout=120)
        assert p.returncode in (0, 1, 3), p.stderr
    lean = json.loads((tmp_path / "lean" / "result.json").read_text())
    assert lean["run"]["recording"] is False and not (tmp_path / "lean" / "frames.log").exists()
    man = json.loads((tmp_path / "virt" / "manifest.json").read_text())
    assert man["interface"].startswith("virtual") and (tmp_path / "virt" / "frames.log").exists()
    p = subprocess.run([str(exe), "run", "paper-fig6-8", "--results-only", "-i", "socketcan", "-c", "vcan9"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--results-only" in p.stderr, p.stderr
