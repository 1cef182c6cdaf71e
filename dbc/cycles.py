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
from pathlib import Path

__all__ = ["stream_cycles_ms"]

_LAYOUTS = ("classic", "fd")  # dbc.contract.LAYOUTS (tests/dbc/test_cycles.py keeps them equal)
_NAMES = ("GenMsgCycleTime", "Stream")


def _value(text: str) -> str:
    """A DBC attribute value as text: a quoted string without its quotes, or a number."""
    text = text.strip().rstrip(";").strip()
    return text[1:-1] if len(text) >= 2 and text[0] == text[-1] == '"' else text


@functools.lru_cache(maxsize=None)
def stream_cycles_ms(layout: str) -> dict[str, tuple[int, ...]]:
    """``{stream: (cycle time in ms of each of its messages, in the file's order)}`` for a shipped
    layout; any other layout is refused by :func:`dbc.load` (its own error)."""
    if layout not in _LAYOUTS:
        from dbc.contract import load

        db = load(layout)  # raises the contract's error for an unknown layout
        return {s: tuple(m.cycle_time_ms for m in db.stream_messages(s)) for s in db.streams}
    path = Path(__file__).parent / "files" / f"imu_{layout}.dbc"  # where an install puts it (dbc.contract.dbc_path)
    if path.is_file():
        text = path.read_text(encoding="utf-8")
    else:  # not on a file system (a zip): through importlib.resources, as dbc.contract.dbc_path
        from importlib import resources

        text = resources.files("dbc.files").joinpath(f"imu_{layout}.dbc").read_text(encoding="utf-8")
    defaults = {"GenMsgCycleTime": "0", "Stream": ""}
    attrs: dict[tuple[str, int], str] = {}
    order: list[int] = []  # message IDs in the file's order
    for line in text.splitlines():  # line by line: the three kinds of line below, nothing else read
        words = line.split(None, 4)
        if not words:
            continue
        if words[0] == "BO_" and len(words) >= 3 and words[1].isdigit():
            order.append(int(words[1]))  # BO_ <id> <name>: <size> <node>
        elif words[0] == "BA_" and len(words) == 5 and words[2] == "BO_" and words[1].strip('"') in _NAMES:
            attrs[(words[1].strip('"'), int(words[3]))] = _value(words[4])  # BA_ "<name>" BO_ <id> <value>;
        elif words[0] == "BA_DEF_DEF_" and len(words) >= 3 and words[1].strip('"') in _NAMES:
            defaults[words[1].strip('"')] = _value(line.split(None, 2)[2])  # BA_DEF_DEF_ "<name>" <value>;
    out: dict[str, list[int]] = {}
    for frame_id in order:
        stream = attrs.get(("Stream", frame_id), defaults["Stream"])
        if stream:
            out.setdefault(stream, []).append(int(attrs.get(("GenMsgCycleTime", frame_id), defaults["GenMsgCycleTime"])))
    return {k: tuple(v) for k, v in out.items()}
