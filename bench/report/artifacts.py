"""Run outputs: timeline.csv, result.json, plot.png and the printed summary table."""

from __future__ import annotations

import csv
import json
import math
from array import array
from pathlib import Path

import numpy as np

TIMELINE_COLUMNS = (
    "t_s", "k", "state", "heading_averaged", "roll_rad", "pitch_rad", "heading_rad",
    "roll_err_rad", "pitch_err_rad", "heading_err_rad", "heading_inst_err_rad",
    "pred_roll_err_rad", "pred_pitch_err_rad", "pred_heading_err_rad", "pred_heading_inst_err_rad",
    "tol_roll_rad", "tol_pitch_rad", "tol_heading_rad", "ctrl_rate_e_radps", "ctrl_rate_n_radps",
)
ANGLES = ("roll", "pitch", "heading")


class Timeline:
    """The rows of one run as columns (numpy arrays at the end).

    Kept as one ``array('d')`` per numeric column (8 bytes a value) and a list of the state
    names (shared strings), so an hour's 36,000 rows take about 4 MB, not the 16 MB of tuples
    of Python floats.
    """

    NUMERIC = ("t_s", "k", "heading_averaged", "roll_rad", "pitch_rad", "heading_rad", "roll_err_rad",
               "pitch_err_rad", "heading_err_rad", "heading_inst_err_rad", "ctrl_rate_e_radps", "ctrl_rate_n_radps")
    NAMES = ("t_s", "k", "state", "heading_averaged", "roll_rad", "pitch_rad", "heading_rad", "roll_err_rad",
             "pitch_err_rad", "heading_err_rad", "heading_inst_err_rad", "ctrl_rate_e_radps", "ctrl_rate_n_radps")

    def __init__(self):
        self._num = {n: array("d") for n in self.NUMERIC}
        self._state: list[str] = []

    def add(self, row) -> None:
        c = self._num
        c["t_s"].append(row.t_s)
        c["k"].append(row.k)
        self._state.append(row.state)
        c["heading_averaged"].append(int(row.heading_averaged))
        c["roll_rad"].append(row.roll_rad)
        c["pitch_rad"].append(row.pitch_rad)
        c["heading_rad"].append(row.heading_rad)
        c["roll_err_rad"].append(row.roll_err_rad)
        c["pitch_err_rad"].append(row.pitch_err_rad)
        c["heading_err_rad"].append(row.heading_err_rad)
        c["heading_inst_err_rad"].append(row.heading_inst_err_rad)
        c["ctrl_rate_e_radps"].append(row.w_E_c)
        c["ctrl_rate_n_radps"].append(row.w_N_c)

    def __len__(self) -> int:
        return len(self._state)

    def columns(self) -> dict:
        if not self._state:
            return {n: np.array([]) for n in self.NAMES}
        out = {}
        for n in self.NAMES:
            if n == "state":
                out[n] = np.array(self._state, dtype=object)
            else:
                out[n] = np.array(self._num[n], dtype=float)
        return out


def write_timeline(path: Path, cols: dict, pred=None, tol=None) -> None:
    n = len(cols["t_s"])
    nan = np.full(n, np.nan)

    def p(obj, name):
        if obj is None:
            return nan
        v = getattr(obj, name)
        return np.broadcast_to(np.asarray(v, dtype=float), (n,))

    extra = {
        "pred_roll_err_rad": p(pred, "roll_err_rad"), "pred_pitch_err_rad": p(pred, "pitch_err_rad"),
        "pred_heading_err_rad": p(pred, "heading_err_rad"), "pred_heading_inst_err_rad": p(pred, "heading_inst_err_rad"),
        "tol_roll_rad": p(tol, "roll_rad"), "tol_pitch_rad": p(tol, "pitch_rad"), "tol_heading_rad": p(tol, "heading_rad"),
    }
    allc = {**cols, **extra}
    from bench.store.rundir import atomic_open

    text = {}  # each column formatted at once (the same text as one value at a time, row by row)
    for c in TIMELINE_COLUMNS:
        v = allc[c]
        if c == "state":
            text[c] = list(v)
        elif c in ("k", "heading_averaged"):
            text[c] = [int(x) for x in np.asarray(v, float).tolist()]
        elif c == "t_s":
            text[c] = [f"{x:.4f}" for x in np.asarray(v, float).tolist()]
        else:
            text[c] = ["" if x != x else f"{x:.6e}" for x in np.asarray(v, float).tolist()]
    with atomic_open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TIMELINE_COLUMNS)
        w.writerows(zip(*(text[c] for c in TIMELINE_COLUMNS)))


def read_timeline(path: Path) -> dict:
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        rows = list(r)
    out = {}
    for c in TIMELINE_COLUMNS:
        if c == "state":
            out[c] = np.array([x[c] for x in rows], dtype=object)
        else:
            out[c] = np.array([float(x[c]) if x[c] != "" else np.nan for x in rows])
    return out


def write_json(path: Path, result: dict) -> None:
    """Whole or not at all (temporary file, fsync, rename); a device such as /dev/stdout in place."""
    from bench.store.rundir import atomic_write_text

    atomic_write_text(Path(path), json.dumps(result, indent=2, default=_json_default) + "\n")


def _json_default(o):
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def verdict_line(result: dict) -> str:
    """The last line of the summary: the verdict, and what it means (docs/theory.md, "How a verdict is reached")."""
    v = str(result.get("verdict", "unjudged"))
    far = result.get("false_alarm_rate")
    if v == "pass" and far is not None:
        return f"verdict: PASS (every check inside its band; a correct DUT fails with probability {far * 100:g} %)"
    if v == "fail" and far is not None:
        return f"verdict: FAIL (a correct DUT fails with probability {far * 100:g} %)"
    if v == "inconclusive":
        return "verdict: INCONCLUSIVE (the bench could not judge the DUT; see the reasons above)"
    return f"verdict: {v.upper()}"


def summary_table(result: dict) -> str:
    def f(v, scale):
        return "   n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v * scale:9.3f}"

    lines = [f"scenario {result['scenario']}: t_end {result['t_end_s']:.1f} s, state {result['alignment_state']}",
             f"{'angle':8s} {'error':>9s} {'predicted':>9s} {'tolerance':>9s}  unit"]
    for a in ANGLES:
        scale, unit = (1e3, "mrad") if a == "heading" else (1e6, "urad")
        lines.append(f"{a:8s} {f((result.get('error') or {}).get(f'{a}_rad'), scale)} "
                     f"{f((result['predicted'] or {}).get(f'{a}_rad'), scale)}"
                     f" {f((result['tolerance'] or {}).get(f'{a}_rad'), scale)}  {unit}")
    fr = result["frames"]
    lines.append("frames: " + ", ".join(f"{k} {v}" for k, v in fr.items()))
    for reason in result.get("reasons", []):
        lines.append(f"  {reason}")
    lines.append(verdict_line(result))
    return "\n".join(lines)


def plot_run(path: Path, cols: dict, pred=None, tol=None, title: str = "", marks: dict | None = None,
             result: dict | None = None, keep=None) -> bool:
    """plot.png: the errors against time at their judged bands' scale, the verdict in the title when
    ``result`` (result.json's dict) is given; panels and bands: :mod:`bench.report.plot`. ``keep``:
    asked once the figure is drawn; False: the file is not written. True when it was written."""
    from bench.report.plot import draw_run
    from bench.store.rundir import atomic_open

    png = draw_run(cols, pred, tol, result=result, title=title, marks=marks)
    if keep is not None and not keep():
        return False
    with atomic_open(path, "wb") as f:  # a half-drawn plot never appears under its name
        f.write(png)
    return True
