"""What the gateway injects: a fault file or a scenario's ``[[faults]]`` -> fault objects and triggers.

A fault file is TOML::

    seed = 7                  # optional: the faults' random generators (as a scenario's run.seed), default 0
    rate_hz = 100.0           # optional: the IMU's sample rate, default the DBC cycle time of imu_sample

    [trigger]                 # optional: every fault's window counted from a state read off the bus
    message = "INS_STATE"     # any DBC message, from either side
    signal = "AlignState"
    equals = "FINE"           # a value label of the signal in the DBC, or a number
    after_s = 10.0            # optional, default 0: the origin is this long after the trigger

    [[faults]]                # the tables of bench.faults, unchanged
    kind = "drop"
    target = "IMU_GYRO_X"
    start_s = 0.0             # from the origin (with a trigger), else from the first IMU frame
    count = 3

    [faults.trigger]          # optional, this fault only (overrides [trigger]; trigger = false: none)
    message = "INS_STATE"
    signal = "AlignState"
    equals = "ALIGNED"

A scenario (``--scenario``) gives its ``[[faults]]``, its rate and its seed, exactly as the
in-process run builds them (:func:`bench.faults.build_faults`): the same random streams.
Errors are :class:`bench.errors.ScenarioError` / ``InputError``, one line naming the key and value.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import dbc
from bench.errors import InputError, ScenarioError, did_you_mean
from bench.faults import Fault, fault_rng, parse_fault
from bench.faults.base import Param

__all__ = ["FILE_KEYS", "TRIGGER_KEYS", "GatewayPlan", "Trigger", "default_rate_hz", "load_plan", "parse_plan",
           "parse_trigger", "plan_from_scenario"]

FILE_KEYS = ("seed", "rate_hz", "trigger", "faults")
TRIGGER_KEYS = ("message", "signal", "equals", "after_s")


@dataclass(frozen=True)
class Trigger:
    """Fault windows counted from the first frame of ``message`` (CRC good) whose ``signal`` equals
    ``value``, plus ``after_s``; the moment is the IMU sample the frame names (its SampleCounter) or,
    for a message without one, the latest IMU sample seen."""

    message: str
    signal: str
    value: float
    label: str | None
    after_s: float
    frame_id: int
    is_extended_id: bool
    has_sample_counter: bool

    def describe(self) -> dict:
        return {"message": self.message, "signal": self.signal,
                "equals": self.label if self.label is not None else self.value, "after_s": self.after_s}


@dataclass
class GatewayPlan:
    """The faults (parsed, unbound), the trigger of each (or None), the rate and the seed."""

    faults: list[Fault] = field(default_factory=list)
    triggers: list[Trigger | None] = field(default_factory=list)
    rate_hz: float = 100.0
    seed: int = 0
    source: str = ""

    def describe(self) -> dict:
        return {"source": self.source, "rate_hz": self.rate_hz, "seed": self.seed,
                "faults": [{**f.describe(), "trigger": None if t is None else t.describe()}
                           for f, t in zip(self.faults, self.triggers)]}


def default_rate_hz(contract: dbc.Contract) -> float:
    """The IMU's sample rate from the DBC: the cycle time of the imu_sample stream's messages."""
    names = contract.streams.get("imu_sample", ())
    cycles = [contract.spec(n).cycle_time_ms for n in names if contract.spec(n).cycle_time_ms]
    return 1000.0 / min(cycles) if cycles else 100.0


def parse_trigger(where: str, raw: Any, contract: dbc.Contract) -> Trigger:
    """A trigger table -> :class:`Trigger`, checked against the DBC (message, signal, value label)."""
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{where} must be a table (message, signal, equals, after_s), got {raw!r}")
    for key in raw:
        if key not in TRIGGER_KEYS:
            hint = did_you_mean(key, TRIGGER_KEYS)
            raise ScenarioError(f"{where}.{key}: unknown key of a trigger" + (hint or f" (allowed: {', '.join(TRIGGER_KEYS)})"))
    for key in ("message", "signal", "equals"):
        if key not in raw:
            raise ScenarioError(f"{where}.{key}: missing (a trigger needs message, signal and equals)")
    names = [m.name for m in contract.messages]
    message = raw["message"]
    if not isinstance(message, str) or message not in names:
        raise ScenarioError(f"{where}.message: no message named {message!r} in {contract.path.name}"
                            + did_you_mean(message, names))
    spec = contract.spec(message)
    sigs = {s.name: s for s in spec.signals}
    signal = raw["signal"]
    if not isinstance(signal, str) or signal not in sigs:
        raise ScenarioError(f"{where}.signal: {message} has no signal {signal!r}" + did_you_mean(signal, sigs))
    sig = sigs[signal]
    equals = raw["equals"]
    label = None
    if isinstance(equals, str):
        choices = dict(getattr(sig, "value_table", ()) or ())
        value = sig.label_value(equals) if hasattr(sig, "label_value") else None
        if value is None:
            shown = ", ".join(repr(v) for v in choices.values()) if choices else "none: give a number"
            raise ScenarioError(f"{where}.equals: {message}.{signal} has no value label {equals!r} (labels: {shown})"
                                + did_you_mean(equals, choices.values()))
        label = equals
    elif isinstance(equals, bool) or not isinstance(equals, (int, float)) or not math.isfinite(equals):
        raise ScenarioError(f"{where}.equals must be a value label or a finite number, got {equals!r}")
    else:
        value = equals
        lo, hi = sig.minimum, sig.maximum
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ScenarioError(f"{where}.equals: {value!r} is outside {message}.{signal}'s range [{lo:g}, {hi:g}]")
    after_s = Param("float", 0.0, 0.0).check(f"{where}.after_s", raw.get("after_s", 0.0))
    return Trigger(message, signal, float(value), label, after_s, spec.frame_id, bool(spec.is_extended_id),
                   dbc.SAMPLE_COUNTER in sigs)


def _split(index: int, table: Any, default: Trigger | None, contract: dbc.Contract
           ) -> tuple[Any, Trigger | None]:
    """A fault table without its ``trigger`` key, and the trigger that applies to it."""
    if not isinstance(table, Mapping) or "trigger" not in table:
        return table, default
    rest = {k: v for k, v in table.items() if k != "trigger"}
    raw = table["trigger"]
    if raw is False:
        return rest, None
    return rest, parse_trigger(f"faults[{index}].trigger", raw, contract)


def parse_plan(data: Mapping[str, Any], contract: dbc.Contract, *, rate_hz: float | None = None,
               source: str = "") -> GatewayPlan:
    """A fault file's TOML data -> :class:`GatewayPlan` (every fault and trigger checked)."""
    for key in data:
        if key not in FILE_KEYS:
            hint = did_you_mean(key, FILE_KEYS)
            more = " (a scenario file: give it with --scenario)" if key in ("imu", "run", "alignment", "site") else ""
            raise ScenarioError(f"{key}: unknown key of a fault file" + (hint or f" (allowed: {', '.join(FILE_KEYS)})")
                                + more)
    seed = Param("int", 0, 0).check("seed", data.get("seed", 0))
    if rate_hz is None:
        rate_hz = Param("float", None, 0.0, 100000.0, lo_open=True).check("rate_hz", data["rate_hz"]) \
            if "rate_hz" in data else default_rate_hz(contract)
    default = parse_trigger("trigger", data["trigger"], contract) if "trigger" in data else None
    raw = data.get("faults", [])
    if not isinstance(raw, (list, tuple)):
        raise ScenarioError(f"faults must be an array of tables ([[faults]]), got {raw!r}")
    faults, triggers = [], []
    for i, table in enumerate(raw):
        rest, trig = _split(i, table, default, contract)
        if trig is not None and isinstance(rest, Mapping) and "start_s" not in rest:
            rest = {**rest, "start_s": 0.0}  # with a trigger, start_s counts from its origin
        faults.append(parse_fault(i, rest, contract, float(rate_hz), fault_rng(seed, i)))
        triggers.append(trig)
    return GatewayPlan(faults, triggers, float(rate_hz), int(seed), source)


def load_plan(path: Path, contract: dbc.Contract, *, rate_hz: float | None = None) -> GatewayPlan:
    """``--faults FILE``: read, parse and check the fault file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"--faults {path}: no such file") from None
    except OSError as err:
        raise InputError(f"--faults {path}: cannot read: {err.strerror or err}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"--faults {path}: not TOML: {str(err).splitlines()[0]}") from None
    return parse_plan(data, contract, rate_hz=rate_hz, source=str(path))


def plan_from_scenario(scenario, contract: dbc.Contract) -> GatewayPlan:
    """``--scenario S``: its faults with its rate and seed (the in-process run's random streams)."""
    rate_hz = float(scenario.imu.rate_hz)
    seed = int(scenario.run.seed)
    faults = [parse_fault(i, dict(t), contract, rate_hz, fault_rng(seed, i)) for i, t in enumerate(scenario.faults or ())]
    return GatewayPlan(faults, [None] * len(faults), rate_hz, seed, f"scenario {scenario.name}")
