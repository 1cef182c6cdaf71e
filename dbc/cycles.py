"""The cycle times of a shipped layout's streams, read from its DBC text without cantools.

The oracle and the scenario checks need only these numbers (the IMU_STATUS and INS_DIAG cycles),
and ``imu-bench oracle`` / ``imu-bench scenarios`` must not pay for cantools and python-can. The
shipped files state every message's ``GenMsgCycleTime`` and ``Stream`` as ``BA_ "..." BO_ <id>
<value>;`` lines (dbc.contract requires both of every message); a message without one gets the
file's ``BA_DEF_DEF_`` default. tests/dbc/test_cycles.py holds the result equal to
``dbc.load(layout)``'s for both layouts. Standard library only.
"""

from __future__ import annotations

import functools
import re
from importlib import resources

__all__ = ["stream_cycles_ms"]

_LAYOUTS = ("classic", "fd")  # dbc.contract.LAYOUTS (tests/dbc/test_cycles.py keeps them equal)
_BO = re.compile(r"^BO_\s+(\d+)\s+(\w+)\s*:", re.M)
_ATTR = re.compile(r'^BA_\s+"(GenMsgCycleTime|Stream)"\s+BO_\s+(\d+)\s+("?)([^";]*)\3\s*;', re.M)
_DEFAULT = re.compile(r'^BA_DEF_DEF_\s+"(GenMsgCycleTime|Stream)"\s+("?)([^";]*)\2\s*;', re.M)


@functools.lru_cache(maxsize=None)
def stream_cycles_ms(layout: str) -> dict[str, tuple[int, ...]]:
    """``{stream: (cycle time in ms of each of its messages, in the file's order)}`` for a shipped
    layout; any other layout is refused by :func:`dbc.load` (its own error)."""
    if layout not in _LAYOUTS:
        from dbc.contract import load

        db = load(layout)  # raises the contract's error for an unknown layout
        return {s: tuple(m.cycle_time_ms for m in db.stream_messages(s)) for s in db.streams}
    text = resources.files("dbc.files").joinpath(f"imu_{layout}.dbc").read_text(encoding="utf-8")
    defaults = {"GenMsgCycleTime": "0", "Stream": ""}
    defaults.update({m[1]: m[3] for m in _DEFAULT.finditer(text)})
    attrs: dict[tuple[str, int], str] = {(m[1], int(m[2])): m[4] for m in _ATTR.finditer(text)}
    out: dict[str, list[int]] = {}
    for m in _BO.finditer(text):
        frame_id = int(m[1])
        stream = attrs.get(("Stream", frame_id), defaults["Stream"])
        if stream:
            out.setdefault(stream, []).append(int(attrs.get(("GenMsgCycleTime", frame_id), defaults["GenMsgCycleTime"])))
    return {k: tuple(v) for k, v in out.items()}
