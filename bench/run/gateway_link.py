"""The fault gateway in a run across processes: the emulator on the IMU's channel (``-c``), the
DUT (shim or external) on its own channel (``--dut-channel``), and ``imu-bench gateway`` between
them, forwarding both directions and injecting the scenario's ``[[faults]]`` into the IMU -> DUT
direction (docs/faults.md).

- :func:`check_layout`: the refusals, one line each, before anything is opened (the same channel
  for both sides, ``[[faults]]`` without a second channel, a second channel on an interface that
  cannot cross processes);
- :func:`write_scenario` / :func:`gateway_command`: the scenario as the run sees it (overrides
  and ``--duration`` included) in a TOML file of the run directory, and the gateway's command line;
- :class:`ImuSide`: the bench's second reader, on the IMU's channel: every frame the emulator
  sent before the gateway touched it, recorded into its own log, so both sides are on record;
- :func:`gateway_report`: what the gateway says it did (its fault log: the same touch records
  as the in-process run's ``bench.faults.fault_records``; its forwarding counts).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from bench.errors import InputError
from bench.run.buses import BusSpec, open_recording_bus, rx_dropped_frames
from bench.run.recorder import Recorder

__all__ = ["GATEWAY_DIR", "ImuSide", "check_layout", "dut_spec", "fault_log", "gateway_command", "gateway_report",
           "imu_side_log_name", "side_args", "to_toml", "write_scenario"]

GATEWAY_DIR = "gateway"  # the gateway's --record directory inside the run directory
GATEWAY_MANIFEST = "manifest.json"  # in it: the gateway's summary and fault records (bench.gateway.record)
SCENARIO_FILE = "scenario-run.toml"  # the scenario the gateway reads (as run: overrides, --duration)


def check_layout(scenario, spec: BusSpec, dut_channel: str | None) -> None:
    """Refuse, in one line, a layout the run cannot have (before any process or bus exists)."""
    if dut_channel is None:
        if scenario.faults:
            raise InputError(f"{scenario.name}: [[faults]] across processes are injected by the bench's gateway "
                             f"between two channels: give --dut-channel CH (the DUT's channel; the emulator "
                             f"sends on -c {spec.channel})")
        return
    if spec.interface == "virtual":
        raise InputError(f"--dut-channel {dut_channel}: python-can's virtual interface does not cross processes")
    if str(dut_channel) == str(spec.channel):
        raise InputError(f"--dut-channel {dut_channel} is the IMU's channel (-c {spec.channel}): the gateway "
                         f"needs two channels, the IMU's and the DUT's")


def dut_spec(spec: BusSpec, dut_channel: str) -> BusSpec:
    """The DUT's bus: the IMU's interface, bit rates and options, on the DUT's channel."""
    return dataclasses.replace(spec, channel=str(dut_channel))


def imu_side_log_name(log_name: str) -> str:
    """``frames.log`` -> ``frames-imu-side.log``: the IMU's channel, before the gateway."""
    p = Path(log_name)
    return f"{p.stem}-imu-side{p.suffix}"


# ----------------------------------------------------------------------------- the scenario file

def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string (\uXXXX escapes included)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def to_toml(data: dict, prefix: str = "") -> str:
    """A scenario's table as TOML (None values left out: TOML has no null; arrays of tables as
    ``[[name]]``). ``bench.scenario.load_scenario`` reads it back to the same scenario."""
    plain, tables, arrays = [], [], []
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, (list, tuple)) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))
        else:
            plain.append(f"{_toml_key(k)} = {_toml_value(v)}")
    out = "\n".join(plain) + ("\n" if plain else "")
    for k, v in tables:
        name = f"{prefix}{_toml_key(k)}"
        out += f"\n[{name}]\n" + to_toml(v, name + ".")
    for k, items in arrays:
        name = f"{prefix}{_toml_key(k)}"
        for item in items:
            out += f"\n[[{name}]]\n" + to_toml(item, name + ".")
    return out


def write_scenario(scenario, out: Path, t_end_s: float) -> Path:
    """The scenario as this run has it, for the gateway (``--scenario FILE``): its overrides, and its
    end at ``t_end_s`` (``--duration``) so the gateway's fault windows are checked against the same run."""
    data = scenario.to_dict()
    data["name"] = scenario.name
    data.setdefault("run", {})
    data["run"] = {**(data["run"] or {}), "duration_s": float(t_end_s)}
    path = out / SCENARIO_FILE
    path.write_text(f"# the scenario of this run, as the bench ran it (written for the gateway)\n{to_toml(data)}")
    return path


def side_args(spec: BusSpec, prefix: str) -> list[str]:
    """One side's bus as the gateway's prefixed python-can flags (``--from-fd``, ``--to-bitrate`` ...):
    :meth:`BusSpec.cli_args` with ``-i/-c`` as ``--PREFIX-interface`` / ``--PREFIX``."""
    out, args = [], spec.cli_args()
    i = 0
    while i < len(args):
        a = args[i]
        flag = {"-i": f"--{prefix}-interface", "-c": f"--{prefix}", "-b": f"--{prefix}-bitrate"}.get(a)
        if flag is None:
            flag = f"--{prefix}-{a[2:]}"  # --fd, --data-bitrate, --timing ..., --bus-arg K=V
        if a == "--fd":
            out.append(flag)
            i += 1
            continue
        j = i + 1
        while j < len(args) and not args[j].startswith("-"):
            j += 1
        out += [flag, *args[i + 1:j]]
        i = j
    return out


def gateway_command(exe: list[str], spec: BusSpec, dut: BusSpec, layout: str, scenario_file: Path, out: Path,
                    extra: tuple[str, ...] | list[str] = ()) -> list[str]:
    """``imu-bench gateway`` between the IMU's channel and the DUT's: the run's scenario (its faults,
    rate and seed, the in-process run's random streams), recording into out/gateway; ``extra``:
    more of its flags (the run's real-time mode)."""
    return [*exe, "gateway", *side_args(spec, "from"), *side_args(dut, "to"), "--layout", layout,
            "--scenario", str(scenario_file), "--record", str(out / GATEWAY_DIR),
            "--ready-file", str(out / "gateway.ready"), *extra]


def gateway_report(out: Path) -> dict:
    """What the gateway wrote about its run: its ``--record`` directory's manifest (status, the
    summary: frames per direction, bus errors, latency; ``faults``: each fault's record). Empty
    when it wrote nothing (it died, or never started)."""
    from bench.run.children import read_json

    return read_json(out / GATEWAY_DIR / GATEWAY_MANIFEST)


def fault_log(report: dict) -> list[dict] | None:
    """The gateway's fault records (``bench.faults.fault_records`` format), None when it gave none."""
    recs = report.get("faults")
    if isinstance(recs, list):
        return [r for r in recs if isinstance(r, dict)]
    return None


# ----------------------------------------------------------------------------- the IMU's side

class ImuSide:
    """The bench's reader on the IMU's channel: every frame there (the emulator's, untouched, and the
    DUT's coming back through the gateway) into its own log; read in the run's own thread
    (bench.run.rx_socketcan: the kernel's receive buffer absorbs the time between drains)."""

    def __init__(self, spec: BusSpec, path: Path):
        """Opens the bus (a channel that does not exist fails here, before any file is written);
        the log is created by :meth:`start`."""
        self.bus = open_recording_bus(spec)
        self.recorder = None
        self.path = Path(path)
        self.imu_ids: frozenset = frozenset()
        self.imu_frames = 0
        self.rx_dropped: int | None = None
        self._closed = False

    def watch_ids(self, ids) -> None:
        """The frame IDs the IMU sends (counted separately: the emulator's frames before the gateway)."""
        self.imu_ids = frozenset(ids)

    def start(self) -> None:
        """Create the log (after the run's manifest)."""
        self.recorder = Recorder(self.path)

    def drain(self, limit: int = 10_000) -> int:
        """Read what is queued now (at most ``limit`` frames); the number read."""
        n = 0
        while n < limit:
            m = self.bus.recv(timeout=0)
            if m is None:
                break
            self.recorder.on_frame(m)
            if m.arbitration_id in self.imu_ids and not m.is_error_frame:
                self.imu_frames += 1
            n += 1
        return n

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self.recorder is not None:
                self.drain()
        finally:
            if self.recorder is not None:
                self.recorder.close()
            self.rx_dropped = rx_dropped_frames(self.bus)
            self.bus.shutdown()
