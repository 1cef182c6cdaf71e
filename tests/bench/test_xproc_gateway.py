"""A run across processes through the fault gateway, on this host without a bus: the layouts it
refuses (one line, exit 2, before any process or bus), the scenario file it hands the gateway
(read back to the same scenario), and the fault records it takes from the gateway's log.

The runs themselves need two kernel CAN channels: tests/socketcan/test_tier_gateway.py.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from bench.errors import InputError
from bench.run import gateway_link, wiring
from bench.run.buses import BusSpec
from bench.scenario import list_scenarios, load_scenario, override

IMU_BENCH = str(Path(sys.executable).with_name("imu-bench"))
FAULTS = [{"kind": "drop", "target": "IMU_GYRO_X", "start_s": 1.0, "count": 1},
          {"kind": "stall", "start_s": 2.0, "duration_s": 0.03},
          {"kind": "corrupt", "target": "IMU_ACCEL_Y", "start_s": 3.0, "count": 1, "bit": 20},
          {"kind": "freeze_counter", "target": "IMU_GYRO_X", "start_s": 4.0, "duration_s": 0.5}]


def _bench(*args, cwd=None):
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}  # no python-can configuration
    return subprocess.run([IMU_BENCH, *map(str, args)], capture_output=True, text=True, timeout=120, cwd=cwd, env=env)


def _one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.fixture
def faulty(tmp_path):
    src = Path(load_scenario("paper-fig6-8").source).read_text()
    p = tmp_path / "faulty.toml"
    p.write_text(src + gateway_link.to_toml({"faults": FAULTS}))
    assert len(load_scenario(p).faults) == len(FAULTS)
    return p


@pytest.mark.parametrize("args, words", [
    # [[faults]] on one channel: the gateway needs the DUT's own channel
    (("-i", "socketcan", "-c", "vcan9"), ("[[faults]]", "--dut-channel")),
    # the same channel for both sides
    (("-i", "socketcan", "-c", "vcan9", "--dut-channel", "vcan9"), ("--dut-channel vcan9", "the IMU's channel")),
    # a second channel without a first: nothing crosses processes in process
    (("--dut-channel", "vcan8"), ("--dut-channel vcan8", "-i and -c")),
    (("-i", "socketcan", "-c", "vcan9", "--dut-channel", ""), ("--dut-channel must name a channel",)),
])
def test_bad_layouts_are_one_line_and_exit_2_before_anything_opens(tmp_path, faulty, args, words):
    out = tmp_path / "out"
    p = _bench("run", faulty, "--out", out, "-q", "--no-plot", *args)
    line = _one_line(p.stderr)
    assert p.returncode == 2, p.stdout + p.stderr
    for w in words:
        assert w in line, line
    # refused before anything was written: no manifest, no log, no child's output
    assert not out.exists() or not [n for n in os.listdir(out) if n != ".lock"]


def test_check_layout_in_the_library():
    s = override(load_scenario("paper-fig6-8"), {"faults": FAULTS})
    spec = BusSpec("socketcan", "vcan0")
    with pytest.raises(InputError, match=r"\[\[faults\]\] across processes .* --dut-channel"):
        gateway_link.check_layout(s, spec, None)
    with pytest.raises(InputError, match="is the IMU's channel"):
        gateway_link.check_layout(s, spec, "vcan0")
    with pytest.raises(InputError, match="virtual interface does not cross processes"):
        gateway_link.check_layout(s, BusSpec("virtual", "a"), "b")
    gateway_link.check_layout(s, spec, "vcan1")  # two channels: accepted
    gateway_link.check_layout(load_scenario("paper-fig6-8"), spec, None)  # no faults, one channel: as before
    d = gateway_link.dut_spec(BusSpec("socketcan", "vcan0", bitrate=500_000, fd=True, extra={"x": 1}), "vcan1")
    assert (d.interface, d.channel, d.bitrate, d.fd, d.extra) == ("socketcan", "vcan1", 500_000, True, {"x": 1})


@pytest.mark.parametrize("name", [n for n, _, _ in list_scenarios()])
def test_the_scenario_file_for_the_gateway_reads_back_to_the_same_scenario(tmp_path, name):
    s = load_scenario(name)
    if not s.faults:  # targets every layout has: the streams
        s = override(s, {"faults": [{**f, "target": "imu_sample"} if "target" in f else f for f in FAULTS]})
    path = gateway_link.write_scenario(s, tmp_path, 12.0)
    back = load_scenario(path)
    want = s.to_dict()
    want["run"] = {**want["run"], "duration_s": 12.0}  # the run's end as the bench runs it (--duration)
    assert back.name == s.name and back.to_dict() == want
    assert back.faults == s.faults


def test_the_gateways_fault_log_becomes_the_manifests_records(tmp_path):
    recs = [{"index": 0, "kind": "drop", "frames_touched": 1,
             "touched": [{"t_s": 1.0, "k": 100, "frame_id": "0x100", "message": "IMU_GYRO_X", "action": "dropped"}]}]
    assert wiring.fault_records(recs) == recs and wiring.fault_records(recs) is not recs
    (tmp_path / gateway_link.GATEWAY_DIR).mkdir()
    assert gateway_link.gateway_report(tmp_path) == {} and gateway_link.fault_log({}) is None
    (tmp_path / gateway_link.GATEWAY_DIR / "manifest.json").write_text('{"faults": [{"kind": "drop"}, 3]}')
    assert gateway_link.fault_log(gateway_link.gateway_report(tmp_path)) == [{"kind": "drop"}]


def test_imu_side_log_name():
    assert gateway_link.imu_side_log_name("frames.log") == "frames-imu-side.log"
    assert gateway_link.imu_side_log_name("frames.blf") == "frames-imu-side.blf"


def test_the_gateway_command_hands_on_every_bus_option(tmp_path):
    from bench.cli.main import build_parser

    spec = BusSpec("socketcan", "vcan0", bitrate=500_000, data_bitrate=2_000_000, fd=True, extra={"k": "v"})
    cmd = gateway_link.gateway_command(["imu-bench"], spec, gateway_link.dut_spec(spec, "vcan1"), "fd",
                                       tmp_path / "s.toml", tmp_path)
    args = build_parser().parse_args(cmd[1:])
    for side, ch in (("from", "vcan0"), ("to", "vcan1")):
        assert (getattr(args, f"{side}_interface"), getattr(args, f"{side}_channel"), getattr(args, f"{side}_bitrate"),
                getattr(args, f"{side}_fd"), getattr(args, f"{side}_data_bitrate"),
                getattr(args, f"{side}_bus_arg")) == ("socketcan", ch, 500_000, True, 2_000_000, ["k=v"])
    assert (args.layout, args.scenario, args.record) == ("fd", str(tmp_path / "s.toml"), tmp_path / "gateway")
