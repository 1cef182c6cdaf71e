"""Load-time checks of a scenario that need more than one key: so a bad value is refused when the
file loads, in one line, and never crashes a run later.

- :func:`check_nesting`: tables and arrays nested at most :data:`MAX_NESTING` deep (a scenario
  needs 4; a hostile file nested thousands deep would exhaust Python's recursion).
- :func:`check_name`: the scenario name becomes the run directory ``runs/<name>-<stamp>/``, so
  it is a plain file name: :data:`NAME_RULE`.
- :func:`check_rate`: the emulator sends one IMU_STATUS frame every status cycle of the DBC
  (100 ms in both shipped layouts), so ``rate_hz`` must give a whole number of samples per
  cycle; the same rule as ``emulator.Transmitter``.
- :func:`check_faults`: every ``[[faults]]`` table parsed against the layout's DBC (payload
  lengths, CRC position) and inside the run window.
"""

from __future__ import annotations

import re
from typing import Any

from bench.errors import ScenarioError

MAX_NESTING = 8
"""Deepest nesting of tables and arrays accepted (the scenario itself is level 1; the schema
needs 4: ``imu.gyro.bias_dph = [...]``)."""
NAME_MAX = 64
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
NAME_RULE = (f"1..{NAME_MAX} characters of letters, digits and . _ + -, starting with a letter or digit, "
             f"without '..' (it names the run directory under runs/)")
_T_EPS = 1e-9  # s: a fault starting exactly at the last sample's time k dt is inside the run


def check_nesting(data: Any, limit: int = MAX_NESTING) -> None:
    """Refuse data nested deeper than ``limit`` tables/arrays, naming the key where it happens.

    Iterative (an explicit stack), so it cannot itself run out of recursion."""
    stack = [(data, 1, "")]
    while stack:
        node, depth, where = stack.pop()
        if depth > limit:
            raise ScenarioError(f"{where or 'scenario'}: tables and arrays nested {depth} levels deep; "
                                f"a scenario allows at most {limit}")
        if isinstance(node, dict):
            stack.extend((v, depth + 1, f"{where}.{k}" if where else str(k)) for k, v in node.items()
                         if isinstance(v, (dict, list)))
        elif isinstance(node, list):
            stack.extend((v, depth + 1, f"{where}[{i}]") for i, v in enumerate(node) if isinstance(v, (dict, list)))


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot name a run directory, or None when it can."""
    if not isinstance(name, str) or not name:
        return "empty"
    if len(name) > NAME_MAX:
        return f"longer than {NAME_MAX} characters"
    if "\x00" in name:
        return "contains a NUL byte"
    if "/" in name or "\\" in name:
        return "contains a path separator"
    if ".." in name:
        return "contains '..'"
    if name[0] in ".-":
        return f"starts with {name[0]!r}"
    if not NAME_RE.fullmatch(name):
        bad = next(c for c in name if not re.fullmatch(r"[A-Za-z0-9._+-]", c))
        return f"contains {bad!r}"
    return None


def check_name(name: str, from_stem: bool = False) -> str:
    why = name_problem(name)
    if why is None:
        return name
    if from_stem:
        shown = name if len(name) <= 80 else name[:77] + "..."
        raise ScenarioError(f"name: the file stem {shown!r} {why}, so it cannot name the run directory; "
                            f"give name = \"...\" ({NAME_RULE})")
    shown = name if not isinstance(name, str) or len(name) <= 80 else name[:77] + "..."
    raise ScenarioError(f"name must be {NAME_RULE}; {shown!r} {why}")


def status_cycle_ms(layout: str) -> float:
    from dbc.cycles import stream_cycles_ms  # the DBC's numbers without cantools (dbc.load on an unknown layout)

    return float(stream_cycles_ms(layout)["imu_status"][0])


def rate_ok(rate_hz: float, cycle_ms: float) -> bool:
    """The emulator's rule (emulator/transmitter.py): rate x cycle a whole number >= 1 (to 1e-9)."""
    per = rate_hz * cycle_ms / 1000.0
    return per >= 1.0 and abs(per - round(per)) <= 1e-9


def check_rate(rate_hz: float, layout: str) -> None:
    import dbc

    cycle = status_cycle_ms(layout)
    if not rate_ok(rate_hz, cycle):
        step = 1000.0 / cycle
        raise ScenarioError(f"imu.rate_hz must give a whole number of samples per {cycle:g} ms IMU_STATUS cycle "
                            f"({dbc.load(layout).path.name}): a multiple of {step:g} Hz, got {rate_hz:g}")


def check_faults(scenario, t_end_s: float | None = None, what: str | None = None) -> None:
    """Parse every fault against the layout's DBC and refuse one that starts after the run ends
    (``t_end_s``, default the scenario's end; ``what`` names where that end comes from)."""
    if not scenario.faults:
        return
    import dbc
    from bench.faults import parse_faults

    faults = parse_faults(list(scenario.faults), dbc.load(scenario.imu.layout), float(scenario.imu.rate_hz),
                          int(scenario.run.seed))
    if t_end_s is None:
        t_end_s, what = scenario.t_end_s, "the run's end (run.duration_s, else alignment.start_s + coarse_s + fine_s)"
    for f in faults:
        if f.start_s > t_end_s + _T_EPS:
            raise ScenarioError(f"faults[{f.index}].start_s must be <= {what} = {t_end_s:g} s (a later fault "
                                f"touches nothing), got {f.start_s:g}")
