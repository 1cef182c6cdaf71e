"""`imu-bench perf` rows for what a user waits for outside the lock-step loop (issue 19).

- ``imu-bench --help`` and ``imu-bench oracle paper-fig6-8``: the whole process's wall time, best
  of N fresh processes, beside the same run's bare interpreter (``python -c pass``) and
  ``python -c "import numpy"`` (the oracle cannot start faster than numpy); target <= 0.3 s each.
- ``imu-bench run paper-fig6-8`` (plot included): the whole process's wall time, best of N;
  target <= 3 s. The note gives the split of the same kind of run, measured inside one instrumented
  process: startup (interpreter, imports, parser, scenario, wiring: everything before the loop and
  after it that is not finalisation), the loop (result.json's ``run.wall_s``), the finalisation
  (timeline, oracle, verdict, result.json, manifest) and, inside it, the plot.

Every child runs with bytecode caching as an ordinary install has it (``PYTHONDONTWRITEBYTECODE``
removed from its environment) after one warm-up run that writes it; in a temporary directory, so
nothing is left behind but the compiled bytecode.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.perf.rows import LOWER, row

__all__ = ["startup_rows", "TARGET_LIGHT_S", "TARGET_RUN_S"]

TARGET_LIGHT_S = 0.3  # issue 19: `imu-bench --help` and `imu-bench oracle` each <= 0.3 s
TARGET_RUN_S = 3.0    # issue 19: the whole `imu-bench run paper-fig6-8` process, plot included, <= 3 s
SCENARIO = "paper-fig6-8"
CASE = "9 startup"

# one instrumented run: the phases' wall times (the loop's from result.json), printed as JSON
_SPLIT = r"""
import json, sys, time
t0, c0 = time.perf_counter(), time.process_time()
import bench.run.finalise as F
spent = {"finalise_s": 0.0, "plot_s": 0.0, "finalise_cpu_s": 0.0, "plot_cpu_s": 0.0}
def timed(fn, key):
    def wrapper(*a, **kw):
        t, c = time.perf_counter(), time.process_time()
        try:
            return fn(*a, **kw)
        finally:
            spent[key + "_s"] += time.perf_counter() - t
            spent[key + "_cpu_s"] += time.process_time() - c
    return wrapper
F.finalise = timed(F.finalise, "finalise")
F.plot_run = timed(F.plot_run, "plot")
from bench.cli.main import main
status = main(sys.argv[1:])
spent["main_s"], spent["main_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
print(json.dumps({"status": status, **spent}))
"""


def _env() -> dict:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _bench_cmd() -> list[str]:
    return [sys.executable, "-m", "bench.cli.main"]


def best_process_s(argv: list[str], repeats: int, cwd: Path) -> tuple[float, int]:
    """Best wall time of ``repeats`` fresh processes (after one warm-up run), and the last status."""
    best, status = math.inf, 0
    for i in range(repeats + 1):
        t0 = time.perf_counter()
        p = subprocess.run(argv, cwd=cwd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=600)
        dt = time.perf_counter() - t0
        status = p.returncode
        if p.returncode != 0:
            raise RuntimeError(f"{' '.join(argv[2:])} exited {p.returncode}: {p.stderr.decode(errors='replace').strip()[-300:]}")
        if i:  # the first run is the warm-up (bytecode written)
            best = min(best, dt)
    return best, status


def _split(cwd: Path) -> dict | None:
    """The phases of one instrumented `imu-bench run` (None if the instrumentation does not fit)."""
    out = cwd / "split"
    p = subprocess.run([sys.executable, "-c", _SPLIT, "run", SCENARIO, "--out", str(out), "-q"], cwd=cwd, env=_env(),
                       capture_output=True, text=True, timeout=600)
    try:
        doc = json.loads(p.stdout.strip().splitlines()[-1])
        loop = json.loads((out / "result.json").read_text())["run"]["wall_s"]
    except (ValueError, IndexError, KeyError, OSError):
        return None
    return {"loop_s": float(loop), **{k: float(v) for k, v in doc.items() if k.endswith("_s")}}


def startup_rows(quick: bool) -> list[dict]:
    """The three rows; ``quick`` (a smoke test: fewer processes) judges no target."""
    n_light = 3 if quick else 7
    n_run = 1 if quick else 3
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="imu-bench-perf-startup-") as tmp:
        cwd = Path(tmp)
        bare, _ = best_process_s([sys.executable, "-c", "pass"], n_light, cwd)
        numpy_s, _ = best_process_s([sys.executable, "-c", "import numpy"], n_light, cwd)
        base_note = f"best of {n_light} processes; same run: python -c pass {bare:.3f} s, python -c 'import numpy' {numpy_s:.3f} s"
        help_s, _ = best_process_s([*_bench_cmd(), "--help"], n_light, cwd)
        rows.append(row(CASE, "imu-bench --help, whole process", help_s, "s", "python -c pass", bare, better=LOWER,
                        target=f"<= {TARGET_LIGHT_S:g} s", met=None if quick else help_s <= TARGET_LIGHT_S,
                        note=f"{base_note}; lower is better"))
        oracle_s, _ = best_process_s([*_bench_cmd(), "oracle", SCENARIO], n_light, cwd)
        rows.append(row(CASE, f"imu-bench oracle {SCENARIO}, whole process", oracle_s, "s",
                        "python -c 'import numpy'", numpy_s, better=LOWER, target=f"<= {TARGET_LIGHT_S:g} s",
                        met=None if quick else oracle_s <= TARGET_LIGHT_S, note=f"{base_note}; lower is better"))
        runs = [0]

        def run_argv() -> list[str]:
            runs[0] += 1
            return [*_bench_cmd(), "run", SCENARIO, "--out", str(cwd / f"run{runs[0]}"), "-q"]

        best = math.inf
        for i in range(n_run + 1):  # the first is the warm-up
            argv = run_argv()
            t0 = time.perf_counter()
            p = subprocess.run(argv, cwd=cwd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=600)
            dt = time.perf_counter() - t0
            if p.returncode not in (0, 1):  # 1: the verdict FAIL is still a whole run
                raise RuntimeError(f"imu-bench run exited {p.returncode}: {p.stderr.decode(errors='replace').strip()[-300:]}")
            if i:
                best = min(best, dt)
        sp = _split(cwd)
        if sp is None:
            split = "split not available (the instrumented run failed)"
        else:
            startup = max(sp["main_s"] - sp["loop_s"] - sp["finalise_s"], 0.0)
            split = (f"split of one instrumented run ({sp['main_s'] + bare:.2f} s): startup and set-up "
                     f"{startup + bare:.2f} s (interpreter {bare:.2f} s), loop {sp['loop_s']:.2f} s, finalisation "
                     f"{sp['finalise_s']:.2f} s of which plot {sp['plot_s']:.2f} s (matplotlib's import included); "
                     f"CPU: process {sp['main_cpu_s']:.2f} s, finalisation {sp['finalise_cpu_s']:.2f} s, plot "
                     f"{sp['plot_cpu_s']:.2f} s (CPU is less disturbed by a busy host than wall time)")
        rows.append(row(CASE, f"imu-bench run {SCENARIO}, whole process, plot included", best, "s",
                        "python -c pass", bare, better=LOWER, target=f"<= {TARGET_RUN_S:g} s", met=None if quick else best <= TARGET_RUN_S,
                        note=f"best of {n_run} processes; {split}; lower is better"))
    return rows
