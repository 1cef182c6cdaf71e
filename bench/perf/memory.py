"""Case 5 of ``imu-bench perf``: memory, the peak RSS of a 1-hour 400 Hz run with recording.

Measured at 10 and at 60 min of IMU time, in a child process of its own (:func:`memory_child`):
the target is below 300 MB and flat (the peak at 60 min within 10 % of the peak at 10 min).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

from bench.perf.rows import LOWER, row

MEMORY_LIMIT_MB = 300.0
# "flat": peak RSS at 60 min within 10 % of the peak at 10 min (the timeline's 36,000 rows of an
# hour take about 4 MB, about 2 % of the ~170 MB the interpreter and the imports hold)
MEMORY_FLAT_RATIO = 1.10


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far, MB.

    Linux: ``VmHWM`` of /proc/self/status, which belongs to this program's address space only
    (``getrusage``'s ``ru_maxrss`` survives ``exec`` and so can hold the parent's size at
    ``fork``). Elsewhere ``ru_maxrss`` (KiB on Linux and BSD, bytes on macOS).
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    v = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return v / (1024.0 * 1024.0) if sys.platform == "darwin" else v / 1024.0


def rss_mb() -> float | None:
    """Current resident set size, MB (Linux ``VmRSS``; None elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def memory_child(rate_hz: int, minutes: float, marks_s: list[float]) -> dict:
    """Run the paper's scenario for ``minutes`` at ``rate_hz`` with recording; peak RSS at each mark.

    Runs in a child process of ``imu-bench perf`` (its own peak RSS). The marks are read in the DUT
    shim's tick (the runner's ``shim_factory`` hook), on the IMU time base.
    """
    import dut_shim
    from bench.run import runner
    from bench.scenario import load_scenario, override

    pending = sorted(marks_s)
    at: dict[str, tuple[float, float | None]] = {}

    class ProbedShim(dut_shim.Shim):
        def tick(self, now_s: float):
            if pending and now_s >= pending[0]:
                at[f"{pending.pop(0):g}"] = (peak_rss_mb(), rss_mb())
            return super().tick(now_s)

    s = override(load_scenario("paper-fig6-8"), {"imu.rate_hz": rate_hz, "alignment.fine_s": minutes * 60.0})
    before = peak_rss_mb()
    with tempfile.TemporaryDirectory(prefix="imu-bench-perf-mem-") as d:
        res = runner.run(s, runner.RunOptions(out_dir=Path(d), plot=False,
                                              shim_factory=lambda cfg, c, bus: ProbedShim(cfg, c, tx_bus=bus))).to_json()
        log_mb = Path(res["artifacts"]["log"]).stat().st_size / 1e6
    return {"imports_mb": before, "at": at, "end_mb": peak_rss_mb(), "frames": res["frames"]["recorded"],
            "log_mb": log_mb, "rtf": res["run"]["realtime_factor"], "timeline_rows": res["frames"]["ins_received"]}


def _span(t_s: float) -> str:
    return f"{t_s / 60:g} min" if t_s >= 60 else f"{t_s:g} s"


def memory_rows(quick: bool) -> list[dict]:
    rate = 400
    # quick (no target judged): 30 s of IMU time, the first mark at 10 s, the second at the end
    minutes, early_s = (0.5, 10.0) if quick else (60.0, 600.0)
    marks = sorted({early_s, *[m * 60.0 for m in range(10, int(minutes) + 1, 10)], minutes * 60.0})
    code = ("import json, sys\nfrom bench.perf.memory import memory_child\n"
            f"print(json.dumps(memory_child({rate}, {minutes!r}, {marks!r})))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=4 * 3600)
    if p.returncode != 0:
        last = p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit status {p.returncode}"
        raise RuntimeError(f"memory run failed: {last}")
    r = json.loads(p.stdout.strip().splitlines()[-1])
    at = r["at"]
    early, late = at[f"{early_s:g}"][0], at[f"{minutes * 60.0:g}"][0]
    span = _span(early_s)
    series = ", ".join(f"{_span(float(k))} {v[0]:.1f}" + (f" ({v[1]:.1f})" if v[1] is not None else "")
                       for k, v in sorted(at.items(), key=lambda kv: float(kv[0])))
    rows = [
        row("5 memory", f"peak RSS after {span} of a {minutes:g} min run at {rate} Hz, recording", early, "MB",
             "the same process after its imports, before the run", r["imports_mb"], better=LOWER,
             target=f"< {MEMORY_LIMIT_MB:.0f} MB", met=(early < MEMORY_LIMIT_MB) if not quick else None,
             note=f"peak RSS (current RSS) by IMU time: {series} MB"),
        row("5 memory", f"peak RSS after {minutes:g} min at {rate} Hz, recording", late, "MB",
             f"the same run after {span}", early, better=LOWER,
             target=f"< {MEMORY_LIMIT_MB:.0f} MB and flat (ratio <= {MEMORY_FLAT_RATIO})",
             met=(late < MEMORY_LIMIT_MB and late / early <= MEMORY_FLAT_RATIO) if not quick else None,
             note=f"{r['frames']:,} frames recorded ({r['log_mb']:.0f} MB of log), {r['timeline_rows']:,} INS frames, "
                  f"{r['rtf']:.1f} x real time"),
    ]
    return rows
